//! Frame round trips, corruption, truncation, garbage, resynchronisation, random streams.
use super::frame::{decode, encode, Decoder};
use super::message::*;
use super::*;
use crate::config::PlannerConfig;
use crate::decode::RAW_LEN;
use crate::plan::{plan_from_head, Guidance, Manoeuvre, Plan, PlanFlags};
use postcard::experimental::max_size::MaxSize;
use proptest::prelude::*;
extern crate std;

fn state_msg() -> StateMsg {
    StateMsg {
        seq: 0xDEAD_BEEF,
        timestamp_us: 1_234_567_890_123,
        vel: [4.0, -0.5, 0.25],
        acc: [0.5, 0.0, -1.0],
        goal: [25.0, 3.0, -0.5],
        pose: Some(PoseMsg {
            position: [-120.5, 48.25, 3.0],
            attitude: [0.5, -0.5, 0.5, 0.5],
        }),
    }
}

#[test]
fn the_link_pose_and_the_memory_pose_convert_bit_for_bit() {
    let p = state_msg().pose.unwrap();
    assert_eq!(PoseMsg::from(p.pose()), p);
    assert_eq!(state_msg().pose().map(PoseMsg::from), Some(p));
}

fn plan_msg() -> PlanMsg {
    let cfg = PlannerConfig::UPSTREAM;
    let mut raw = [0.0f32; RAW_LEN];
    for (i, v) in raw.iter_mut().enumerate() {
        *v = ((i * 37 % 101) as f32 / 50.0) - 1.0;
    }
    let s = state_msg();
    let plan = Plan {
        guidance: Guidance {
            manoeuvre: Manoeuvre::Detour,
            yaw: -0.25,
        },
        ..plan_from_head(&cfg, &s.state(), &raw, None, PlanFlags::default())
    };
    PlanMsg::from_plan(u32::MAX, &s, &plan)
}

/// One message of each kind, with extreme field values where they change the size.
fn all_messages() -> [Message; 6] {
    [
        Message::State(state_msg()),
        Message::State(StateMsg {
            seq: u32::MAX,
            timestamp_us: u64::MAX,
            vel: [f32::MAX, f32::MIN_POSITIVE, -0.0],
            pose: Some(PoseMsg {
                position: [f32::MAX; 3],
                attitude: [f32::MIN; 4],
            }),
            ..StateMsg::default()
        }),
        Message::Plan(plan_msg()),
        Message::Heartbeat(Heartbeat {
            seq: 77,
            role: Role::Planner,
            health: Health::Degraded,
            uptime_ms: 3_600_000,
            rx_frames: u32::MAX,
            rx_errors: 12,
        }),
        Message::Fault(Fault {
            seq: 1,
            code: FaultCode::StateTimeout,
            detail: 150,
            timestamp_us: 99,
        }),
        Message::Fault(Fault {
            seq: u32::MAX,
            code: FaultCode::LinkErrors,
            detail: u32::MAX,
            timestamp_us: u64::MAX,
        }),
    ]
}

fn frame(msg: &Message) -> ([u8; MAX_ENCODED_FRAME], usize) {
    let mut out = [0u8; MAX_ENCODED_FRAME];
    let n = encode(msg, &mut out).unwrap();
    (out, n)
}

/// A raw frame with a valid CRC around arbitrary version, id and payload, COBS-encoded
/// (without the closing delimiter).
fn forge(version: u8, id: u8, payload: &[u8]) -> ([u8; 512], usize) {
    let mut raw = [0u8; 300];
    raw[0] = version;
    raw[1] = id;
    raw[2..2 + payload.len()].copy_from_slice(payload);
    let end = 2 + payload.len();
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI).checksum(&raw[..end]);
    raw[end..end + 4].copy_from_slice(&crc.to_le_bytes());
    let mut out = [0u8; 512];
    let n = cobs::try_encode(&raw[..end + 4], &mut out).unwrap();
    (out, n)
}

#[test]
fn every_message_round_trips_within_its_compile_time_size() {
    for m in &all_messages() {
        let (out, n) = frame(m);
        assert!(n <= max_frame_len(m.id()), "{:?}: {n}", m.id());
        assert_eq!(out[n - 1], 0, "closing delimiter");
        assert!(!out[..n - 1].contains(&0), "COBS leaves no zero inside");
        assert_eq!(decode(&out[..n - 1]), Ok(*m));
    }
    // The plan keeps every bit of the planner's plan.
    let Message::Plan(p) = all_messages()[2] else {
        panic!()
    };
    let (out, n) = frame(&Message::Plan(p));
    let Ok(Message::Plan(back)) = decode(&out[..n - 1]) else {
        panic!()
    };
    assert_eq!(back.plan(), p.plan());
}

#[test]
fn frame_sizes_are_the_documented_ones() {
    // docs/INTEGRATION.md and the transports' timing notes quote these.
    assert_eq!(StateMsg::POSTCARD_MAX_SIZE, 5 + 10 + 36 + 1 + 28);
    assert_eq!(
        PlanMsg::POSTCARD_MAX_SIZE,
        5 + 5 + 10 + 1 + 1 + 4 + 8 + 144 + 1 + 4
    );
    assert_eq!(max_frame_len(MessageId::State), 88);
    assert_eq!(max_frame_len(MessageId::Plan), 191);
    assert_eq!(max_frame_len(MessageId::Heartbeat), 30);
    assert_eq!(max_frame_len(MessageId::Fault), 29);
    assert_eq!(MAX_ENCODED_FRAME, 191);
    assert_eq!(DECODER_BUFFER_LEN, 190);
}

#[test]
fn plan_age_and_staleness_on_the_fc_clock() {
    let p = plan_msg();
    let t0 = p.state_timestamp_us;
    assert_eq!(p.age_s(t0 - 5), 0.0);
    assert!((p.age_s(t0 + 250_000) - 0.25).abs() < 1e-6);
    assert!(p.is_current(t0));
    let end_us = t0 + ((p.durations[0] + p.durations[1]) * 1e6) as u64;
    assert!(p.is_current(end_us - 1000));
    assert!(!p.is_current(end_us + 1000));
}

#[test]
fn flags_pack_and_unpack() {
    // The canonical flag names are in wire-bit order: entry `i` is bit `i`.
    for (i, (flag, _)) in PlanFlags::NAMES.iter().enumerate() {
        assert_eq!(flags_to_byte(flag), 1 << i);
    }
    for b in 0..0x80u8 {
        assert_eq!(flags_to_byte(&flags_from_byte(b)), b);
    }
}

#[test]
fn every_single_bit_flip_is_a_typed_error() {
    for m in &all_messages() {
        let (out, n) = frame(m);
        for i in 0..n - 1 {
            for bit in 0..8 {
                let mut bad = out;
                bad[i] ^= 1 << bit;
                let r = decode(&bad[..n - 1]);
                assert!(r.is_err(), "flip {i}.{bit} of {:?} accepted", m.id());
                // A flip that made a zero splits the frame: both halves are refused.
                if bad[i] == 0 {
                    assert!(decode(&bad[..i]).is_err());
                    assert!(decode(&bad[i + 1..n - 1]).is_err());
                }
            }
        }
    }
}

#[test]
fn truncated_frames_are_typed_errors() {
    let (out, n) = frame(&Message::Plan(plan_msg()));
    for cut in 0..n - 1 {
        let r = decode(&out[..cut]);
        assert!(r.is_err(), "cut at {cut}");
        if cut < 6 {
            assert!(
                matches!(r, Err(LinkError::Truncated | LinkError::Cobs)),
                "{cut}: {r:?}"
            );
        }
    }
    // A COBS block that runs past the end.
    assert_eq!(decode(&[0x05, 1, 2]), Err(LinkError::Cobs));
    assert_eq!(decode(&[]), Err(LinkError::Truncated));
    assert_eq!(decode(&[0x02, 1, 0x02, 2]), Err(LinkError::Truncated));
}

#[test]
fn well_formed_frames_with_bad_contents_get_their_own_errors() {
    // A peer of an earlier version (1: no `InferenceOverrun`; 2: plans without guidance; 3:
    // states without a pose) or of a later one is refused, whatever its payload, before the
    // payload is read.
    for v in [0, 1, 2, 3, PROTOCOL_VERSION + 1, 0xFF] {
        let (f, n) = forge(v, 0x01, &[0; 10]);
        assert_eq!(decode(&f[..n]), Err(LinkError::BadVersion(v)));
    }
    // A version-2 plan (the same fields without `manoeuvre` and `yaw`): refused by its
    // version; with this version's byte, its payload is a plan cut short.
    let p = plan_msg();
    let mut pl = [0u8; 256];
    let k = postcard::to_slice(&p, &mut pl).unwrap().len();
    let v2 = &pl[..k - 5];
    let (f, n) = forge(2, 0x02, v2);
    assert_eq!(decode(&f[..n]), Err(LinkError::BadVersion(2)));
    let (f, n) = forge(PROTOCOL_VERSION, 0x02, v2);
    assert!(matches!(decode(&f[..n]), Err(LinkError::Postcard(_))));
    // A version-3 state (no pose): refused by its version; with this version's byte, a state
    // cut short. A pose tag other than 0 / 1 does not decode.
    let s = StateMsg {
        pose: None,
        ..state_msg()
    };
    let mut sl = [0u8; 128];
    let k3 = postcard::to_slice(&s, &mut sl).unwrap().len() - 1;
    let (f, n) = forge(3, 0x01, &sl[..k3]);
    assert_eq!(decode(&f[..n]), Err(LinkError::BadVersion(3)));
    let (f, n) = forge(PROTOCOL_VERSION, 0x01, &sl[..k3]);
    assert!(matches!(decode(&f[..n]), Err(LinkError::Postcard(_))));
    sl[k3] = 2;
    let (f, n) = forge(PROTOCOL_VERSION, 0x01, &sl[..=k3]);
    assert!(matches!(decode(&f[..n]), Err(LinkError::Postcard(_))));
    // A manoeuvre this version does not know, and a NaN yaw.
    let (f, n) = forge(
        PROTOCOL_VERSION,
        0x02,
        &[&pl[..k - 5], &[4, 0, 0, 0, 0]].concat(),
    );
    assert!(matches!(decode(&f[..n]), Err(LinkError::Postcard(_))));
    let nan = PlanMsg {
        yaw: f32::NAN,
        ..plan_msg()
    };
    let k = postcard::to_slice(&nan, &mut pl).unwrap().len();
    let (f, n) = forge(PROTOCOL_VERSION, 0x02, &pl[..k]);
    assert_eq!(decode(&f[..n]), Err(LinkError::Invalid));
    let overrun = Message::Fault(Fault {
        seq: 1,
        code: FaultCode::InferenceOverrun,
        detail: 151_000,
        timestamp_us: 9,
    });
    let mut wire = [0u8; MAX_ENCODED_FRAME];
    let n = encode(&overrun, &mut wire).unwrap();
    assert_eq!(decode(&wire[..n - 1]), Ok(overrun));
    let (f, n) = forge(PROTOCOL_VERSION, 0x7F, &[1, 2, 3]);
    assert_eq!(decode(&f[..n]), Err(LinkError::UnknownMessage(0x7F)));
    // Payload too short for a state.
    let (f, n) = forge(PROTOCOL_VERSION, 0x01, &[1, 2, 3]);
    assert!(matches!(decode(&f[..n]), Err(LinkError::Postcard(_))));
    // A fault with an unknown code variant.
    let (f, n) = forge(PROTOCOL_VERSION, 0x04, &[1, 99, 0, 0]);
    assert!(matches!(decode(&f[..n]), Err(LinkError::Postcard(_))));
    // A heartbeat with one byte too many.
    let mut hb = [0u8; 64];
    let ok = postcard::to_slice(&Heartbeat::default(), &mut hb)
        .unwrap()
        .len();
    let (f, n) = forge(PROTOCOL_VERSION, 0x03, &hb[..ok + 1]);
    assert_eq!(decode(&f[..n]), Err(LinkError::TrailingBytes));
    // Seq 0 as an over-long varint (0x80 0x00) decodes in postcard but is not canonical.
    let mut long = [0u8; 64];
    long[0] = 0x80;
    long[1..ok + 1].copy_from_slice(&hb[..ok]);
    let (f, n) = forge(PROTOCOL_VERSION, 0x03, &long[..ok + 1]);
    assert_eq!(decode(&f[..n]), Err(LinkError::NonCanonical));
    // A plan with the reserved flag bit.
    let mut p = plan_msg();
    p.flags |= flag_bits::RESERVED;
    let mut pl = [0u8; 256];
    let k = postcard::to_slice(&p, &mut pl).unwrap().len();
    let (f, n) = forge(PROTOCOL_VERSION, 0x02, &pl[..k]);
    assert_eq!(decode(&f[..n]), Err(LinkError::Invalid));
    // Longer than any frame.
    assert_eq!(decode(&[1u8; MAX_ENCODED_FRAME]), Err(LinkError::Oversize));
    let (f, n) = forge(PROTOCOL_VERSION, 0x02, &[7u8; 250]);
    assert!(n < 512);
    assert_eq!(decode(&f[..n]), Err(LinkError::Oversize));
}

/// Regression (fuzz target `link`, fuzz/regressions/link/): `cobs::decode` stops at the first
/// `0x00` and ignores the rest, so a slice holding a delimiter and a valid frame before or
/// after it was accepted, with the other bytes silently dropped.
#[test]
fn one_shot_decoding_refuses_slices_with_a_delimiter() {
    let (out, n) = frame(&Message::State(state_msg()));
    let body = &out[..n - 1];
    assert!(decode(body).is_ok());
    let mut led = std::vec![0u8];
    led.extend_from_slice(body);
    assert_eq!(decode(&led), Err(LinkError::Cobs));
    let mut trailing = body.to_vec();
    trailing.extend_from_slice(&[0, 9, 9, 9]);
    assert_eq!(decode(&trailing), Err(LinkError::Cobs));
    assert_eq!(decode(&out[..n]), Err(LinkError::Cobs));
}

#[test]
fn decoder_resynchronises_after_garbage_corruption_and_oversize() {
    let msgs = all_messages();
    let mut stream = [0u8; 4096];
    let mut len = 0;
    let mut put = |bytes: &[u8], len: &mut usize| {
        stream[*len..*len + bytes.len()].copy_from_slice(bytes);
        *len += bytes.len();
    };
    // garbage without a delimiter, then a delimiter, then the first message
    put(&[0x13, 0x37, 0xFF, 0x01], &mut len);
    put(&[0], &mut len);
    let (f0, n0) = frame(&msgs[0]);
    put(&f0[..n0], &mut len);
    // a corrupted copy of the plan, then the plan
    let (f2, n2) = frame(&msgs[2]);
    let mut bad = f2;
    bad[40] ^= 0x04;
    put(&bad[..n2], &mut len);
    put(&f2[..n2], &mut len);
    // an endless run of non-zero bytes (longer than the buffer), then a heartbeat
    put(&[0xAB; 600], &mut len);
    put(&[0, 0, 0], &mut len);
    let (f3, n3) = frame(&msgs[3]);
    put(&f3[..n3], &mut len);
    // a truncated fault (the line dropped out) followed directly by a fault
    let (f4, n4) = frame(&msgs[4]);
    put(&f4[..n4 / 2], &mut len);
    put(&[0], &mut len);
    put(&f4[..n4], &mut len);

    let mut buf = [0u8; DECODER_BUFFER_LEN];
    let mut d = Decoder::new(&mut buf);
    let mut results = [const { None }; 16];
    let mut k = 0;
    let mut rest = &stream[..len];
    while !rest.is_empty() {
        let (r, tail) = d.feed(rest);
        if let Some(r) = r {
            results[k] = Some(r);
            k += 1;
        }
        rest = tail;
    }
    assert_eq!(d.pending(), 0);
    let got: &[Option<Result<Message, LinkError>>] = &results[..k];
    assert_eq!(k, 8, "{got:?}");
    assert!(matches!(got[0], Some(Err(_))), "garbage");
    assert_eq!(got[1], Some(Ok(msgs[0])));
    assert!(matches!(got[2], Some(Err(_))), "corrupted plan");
    assert_eq!(got[3], Some(Ok(msgs[2])));
    assert_eq!(got[4], Some(Err(LinkError::Oversize)));
    assert_eq!(got[5], Some(Ok(msgs[3])));
    assert!(matches!(got[6], Some(Err(_))), "truncated fault");
    assert_eq!(got[7], Some(Ok(msgs[4])));
}

#[test]
fn byte_by_byte_and_sliced_feeding_agree() {
    let mut stream = [0u8; 1024];
    let mut len = 0;
    for m in &all_messages() {
        let (f, n) = frame(m);
        stream[len..len + n].copy_from_slice(&f[..n]);
        len += n;
    }
    let mut buf = [0u8; DECODER_BUFFER_LEN];
    let mut d = Decoder::new(&mut buf);
    let mut k = 0;
    for &b in &stream[..len] {
        if let Some(r) = d.push(b) {
            assert_eq!(r, Ok(all_messages()[k]));
            k += 1;
        }
    }
    assert_eq!(k, 6);
    let mut n = 0;
    d.feed_all(&stream[..len], |r| {
        assert_eq!(r, Ok(all_messages()[n]));
        n += 1;
    });
    assert_eq!(n, 6);
}

#[test]
fn a_small_decoder_buffer_reports_oversize_and_recovers() {
    let mut buf = [0u8; 40];
    let mut d = Decoder::new(&mut buf);
    let (plan, np) = frame(&Message::Plan(plan_msg()));
    let (hb, nh) = frame(&all_messages()[3]);
    let mut got = [const { None }; 2];
    let mut k = 0;
    d.feed_all(&plan[..np], |r| {
        got[k] = Some(r);
        k += 1;
    });
    d.feed_all(&hb[..nh], |r| {
        got[k] = Some(r);
        k += 1;
    });
    assert_eq!(got[0], Some(Err(LinkError::Oversize)));
    assert_eq!(got[1], Some(Ok(all_messages()[3])));
}

#[test]
fn encoding_into_a_short_buffer_is_an_error() {
    let mut out = [0u8; 20];
    assert_eq!(
        encode(&Message::Plan(plan_msg()), &mut out),
        Err(LinkError::BufferTooSmall)
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// Random bytes never panic, and every frame the decoder accepts re-encodes to exactly
    /// the bytes it came from.
    #[test]
    fn random_streams_never_panic_and_accepted_frames_re_encode(
        bytes in proptest::collection::vec(any::<u8>(), 0..600),
        buf_len in 0usize..200,
    ) {
        let mut buf = [0u8; 200];
        let mut d = Decoder::new(&mut buf[..buf_len]);
        let mut start = 0;
        for (i, &b) in bytes.iter().enumerate() {
            if let Some(Ok(m)) = d.push(b) {
                let (f, n) = frame(&m);
                prop_assert_eq!(&f[..n], &bytes[start..=i]);
            }
            if b == 0 {
                start = i + 1;
            }
        }
    }

    /// Frames with a valid CRC around mutated payloads (the case a CRC cannot catch: a buggy
    /// or hostile sender): refused with a typed error, or accepted and then re-encoded to the
    /// very same bytes.
    #[test]
    fn forged_frames_with_a_valid_crc_are_refused_or_canonical(
        k in 0usize..6,
        id in proptest::option::of(0u8..6),
        edits in proptest::collection::vec(
            (any::<u8>(), prop_oneof![Just(0x80u8), Just(0x00), Just(0xFF), any::<u8>()], 0u8..3),
            0..4,
        ),
    ) {
        let m = all_messages()[k];
        let mut payload = std::vec::Vec::new();
        let mut tmp = [0u8; 256];
        payload.extend_from_slice(match m {
            Message::State(x) => postcard::to_slice(&x, &mut tmp).unwrap(),
            Message::Plan(x) => postcard::to_slice(&x, &mut tmp).unwrap(),
            Message::Heartbeat(x) => postcard::to_slice(&x, &mut tmp).unwrap(),
            Message::Fault(x) => postcard::to_slice(&x, &mut tmp).unwrap(),
        });
        for (pos, byte, op) in edits {
            let at = usize::from(pos) % (payload.len() + 1);
            match op {
                0 if at < payload.len() => payload[at] = byte,
                1 => payload.insert(at, byte),
                _ if at < payload.len() => { payload.remove(at); }
                _ => {}
            }
        }
        let id = id.unwrap_or(m.id() as u8);
        let (f, n) = forge(PROTOCOL_VERSION, id, &payload);
        match decode(&f[..n]) {
            Ok(got) => {
                prop_assert_eq!(got.id() as u8, id);
                let (again, len) = frame(&got);
                prop_assert_eq!(&again[..len - 1], &f[..n]);
            }
            Err(LinkError::UnknownMessage(x)) => {
                prop_assert!(x == id && MessageId::from_byte(id).is_none())
            }
            Err(
                LinkError::Postcard(_)
                | LinkError::TrailingBytes
                | LinkError::NonCanonical
                | LinkError::Invalid
                | LinkError::Oversize,
            ) => {}
            Err(e) => prop_assert!(false, "{:?}", e),
        }
    }

    /// Valid frames with random bytes spliced in: the decoder never panics, accepted frames
    /// re-encode, and every intact frame after a delimiter is recovered.
    #[test]
    fn frames_in_noise_are_recovered(
        picks in proptest::collection::vec((0usize..6, proptest::collection::vec(any::<u8>(), 0..40)), 1..12),
    ) {
        let msgs = all_messages();
        let mut stream = std::vec::Vec::new();
        let mut expected = std::vec::Vec::new();
        for (k, noise) in &picks {
            stream.extend_from_slice(noise);
            stream.push(0);
            let (f, n) = frame(&msgs[*k]);
            stream.extend_from_slice(&f[..n]);
            expected.push(msgs[*k]);
        }
        let mut buf = [0u8; DECODER_BUFFER_LEN];
        let mut d = Decoder::new(&mut buf);
        let mut accepted = std::vec::Vec::new();
        d.feed_all(&stream, |r| if let Ok(m) = r { accepted.push(m) });
        // Noise may itself be a valid frame only by forging a CRC-32C: not in 40 random bytes.
        prop_assert_eq!(accepted, expected);
    }

    /// Any plan round-trips bit for bit, its guidance included; reserved flag bits and a
    /// non-finite yaw are refused.
    #[test]
    fn arbitrary_plans_round_trip(
        seq in any::<u32>(), state_seq in any::<u32>(), ts in any::<u64>(), anchor in any::<u8>(),
        flags in any::<u8>(), words in proptest::collection::vec(any::<u32>(), 40),
        manoeuvre in 0usize..4,
    ) {
        let f = |i: usize| f32::from_bits(words[i]);
        let mut control = [[[0.0f32; 6]; 3]; 2];
        for (i, c) in control.iter_mut().flatten().flatten().enumerate() {
            *c = f(3 + i);
        }
        let m = PlanMsg {
            seq, state_seq, state_timestamp_us: ts, anchor, flags,
            score: f(0), durations: [f(1), f(2)], control,
            manoeuvre: Manoeuvre::ALL[manoeuvre], yaw: f(39),
        };
        let (out, n) = frame(&Message::Plan(m));
        prop_assert!(n <= max_frame_len(MessageId::Plan));
        match decode(&out[..n - 1]) {
            Ok(Message::Plan(back)) => {
                prop_assert_eq!(flags & flag_bits::RESERVED, 0);
                prop_assert!(f(39).is_finite());
                prop_assert_eq!(back.plan().guidance.manoeuvre, Manoeuvre::ALL[manoeuvre]);
                prop_assert_eq!(back.plan().guidance.yaw.to_bits(), words[39]);
                let (again, k) = frame(&Message::Plan(back));
                prop_assert_eq!(&again[..k], &out[..n]);
            }
            Err(LinkError::Invalid) => prop_assert!(
                flags & flag_bits::RESERVED != 0 || !f(39).is_finite()
            ),
            other => prop_assert!(false, "{:?}", other),
        }
    }

    /// Any state or heartbeat content round-trips (NaN payloads bit for bit).
    #[test]
    fn arbitrary_states_round_trip(
        seq in any::<u32>(), ts in any::<u64>(), v in any::<[u32; 16]>(), posed in any::<bool>(),
    ) {
        let f = |i: usize| f32::from_bits(v[i]);
        let pose = posed.then(|| PoseMsg {
            position: [f(9), f(10), f(11)],
            attitude: [f(12), f(13), f(14), f(15)],
        });
        let m = Message::State(StateMsg {
            seq, timestamp_us: ts,
            vel: [f(0), f(1), f(2)], acc: [f(3), f(4), f(5)], goal: [f(6), f(7), f(8)],
            pose,
        });
        let (out, n) = frame(&m);
        let Ok(Message::State(back)) = decode(&out[..n - 1]) else { panic!() };
        let bits = |s: &StateMsg| {
            let mut a = [0u32; 16];
            let pose = s.pose.iter().flat_map(|p| p.position.iter().chain(&p.attitude));
            for (i, x) in s.vel.iter().chain(&s.acc).chain(&s.goal).chain(pose).enumerate() {
                a[i] = x.to_bits();
            }
            a
        };
        let mut want = v;
        if !posed {
            want[9..].fill(0);
        }
        prop_assert_eq!(back.pose.is_some(), posed);
        prop_assert_eq!((back.seq, back.timestamp_us, bits(&back)), (seq, ts, want));
    }
}
