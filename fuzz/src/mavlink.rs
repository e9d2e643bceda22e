//! Target `mavlink`: the MAVLink endpoint's receive path (`link::mavlink`), with and without
//! signing.
//!
//! Input: one flags byte, then
//! * bit 1 clear (**stream**): the rest is the byte stream from the autopilot, fed to
//!   [`MavlinkEndpoint::receive`] one byte at a time;
//! * bit 1 set (**built**): the rest is records `[message, sender, length, payload..]` that the
//!   harness turns into frames with a right checksum (and, with signing on, a right signature
//!   and a fresh timestamp), so mutations reach the payload decoders and the frame conversion.
//!   `message` picks one of the five messages the endpoint reads, `sender` the autopilot, the
//!   ground station or another system.
//!
//! Bit 0 turns signing on.
//!
//! Invariants: each completed frame gets one verdict and the counters add up; a refused frame
//! changes nothing (estimate, goal, autopilot heartbeat); with signing on, no frame the harness
//! did not sign is ever taken; an accepted estimate is finite with a unit attitude, and the
//! state made from it is finite; setpoints from it are finite and their frames check.
use mavlink::dialects::common::{MavFrame, PositionTargetTypemask};
use mavlink::dialects::common::{
    ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, ODOMETRY_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavlinkVersion, MessageData};
use yopo_core::link::mavlink::signing::SigningState;
use yopo_core::link::mavlink::{
    MavlinkConfig, MavlinkEndpoint, Pose, Received, SecretKey, Signing, MAX_FRAME,
};
use yopo_core::link::PlanMsg;
use yopo_core::minco::{Pva, Trajectory};
use yopo_core::plan::{Guidance, Manoeuvre, Plan, PlanFlags};

use crate::bytes::Reader;

/// The key the harness signs with, and the endpoint's key in built mode.
pub const KEY: Signing = Signing {
    key: SecretKey([0xA5; 32]),
    link_id: 2,
    initial_timestamp: 1_000,
};

/// The endpoint's key in stream mode: no input is signed with it, so with signing on nothing in
/// a stream may be taken (frames signed with [`KEY`] included).
pub const STREAM_KEY: Signing = Signing {
    key: SecretKey([0x3C; 32]),
    ..KEY
};

/// `(id, CRC extra)` of the messages the endpoint reads, in the order `message` picks them.
pub const MESSAGES: [(u32, u8); 5] = [
    (HEARTBEAT_DATA::ID, HEARTBEAT_DATA::EXTRA_CRC),
    (ODOMETRY_DATA::ID, ODOMETRY_DATA::EXTRA_CRC),
    (
        LOCAL_POSITION_NED_DATA::ID,
        LOCAL_POSITION_NED_DATA::EXTRA_CRC,
    ),
    (
        ATTITUDE_QUATERNION_DATA::ID,
        ATTITUDE_QUATERNION_DATA::EXTRA_CRC,
    ),
    (
        SET_POSITION_TARGET_LOCAL_NED_DATA::ID,
        SET_POSITION_TARGET_LOCAL_NED_DATA::EXTRA_CRC,
    ),
];

/// Senders `sender % 3` picks: the autopilot, the ground station, another system.
pub const SENDERS: [(u8, u8); 3] = [(1, 1), (255, 190), (7, 1)];

const X25: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_MCRF4XX);

/// The frame of message `id` (CRC extra `extra`) from `from` with `payload` (at most 255
/// bytes used), signed by `signer` when given.
pub fn build(
    id: u32,
    extra: u8,
    from: (u8, u8),
    seq: u8,
    payload: &[u8],
    signer: Option<&mut SigningState>,
) -> Vec<u8> {
    let payload = &payload[..payload.len().min(255)];
    let signed = signer.is_some();
    let mut f = vec![
        0xFD,
        payload.len() as u8,
        u8::from(signed),
        0,
        seq,
        from.0,
        from.1,
    ];
    f.extend_from_slice(&id.to_le_bytes()[..3]);
    f.extend_from_slice(payload);
    let mut crc = X25.digest();
    crc.update(&f[1..]);
    crc.update(&[extra]);
    f.extend_from_slice(&crc.finalize().to_le_bytes());
    if let Some(s) = signer {
        let n = f.len();
        f.resize(n + 13, 0);
        let m = s.sign(&KEY, &mut f, n, 0).expect("room for the signature");
        f.truncate(m);
    }
    f
}

/// What a refused frame must leave as it was.
fn snapshot(ep: &MavlinkEndpoint) -> (Option<Pose>, Option<[f32; 3]>, Option<u64>) {
    (ep.pose(), ep.goal(), ep.autopilot_age_us(u64::MAX))
}

/// Feeds `bytes` one at a time at `now`, checking each verdict; `trusted` says whether the
/// harness signed these frames. Returns the verdicts. (Public for the harness's own tests in
/// `tests/tests/fuzz_corpora.rs`.)
pub fn feed(ep: &mut MavlinkEndpoint, bytes: &[u8], now: u64, trusted: bool) -> u32 {
    let mut verdicts = 0u32;
    for &b in bytes {
        let before = snapshot(ep);
        let stats = ep.stats();
        let mut got = None;
        ep.receive(&[b], now, |r| {
            assert!(got.is_none(), "two verdicts for one byte");
            got = Some(r);
        });
        let after = ep.stats();
        let Some(r) = got else {
            assert_eq!(after, stats, "counters moved without a frame");
            continue;
        };
        verdicts += 1;
        assert_eq!(
            after.rx_frames.wrapping_add(after.rx_errors),
            stats
                .rx_frames
                .wrapping_add(stats.rx_errors)
                .wrapping_add(1),
            "one frame, one count"
        );
        match r {
            Err(e) => {
                assert_eq!(
                    snapshot(ep),
                    before,
                    "refused frame ({e:?}) changed the endpoint"
                );
            }
            Ok(Received::Ignored { .. }) => {
                assert_eq!((ep.pose(), ep.goal()), (before.0, before.1));
            }
            Ok(taken) => {
                if ep.config().signing.is_some() {
                    assert!(trusted, "an unsigned-by-us frame was taken: {taken:?}");
                }
                if let Some(p) = ep.pose() {
                    let f = |v: [f32; 3]| v.iter().all(|x| x.is_finite());
                    assert!(f(p.position.to_array()) && f(p.velocity.to_array()));
                    let q = p.attitude.to_array();
                    let n = q.iter().map(|x| x * x).sum::<f32>();
                    assert!((n - 1.0).abs() < 1e-3, "attitude not unit: {q:?}");
                }
            }
        }
    }
    verdicts
}

/// A plan 4 m ahead from the endpoint's state, and the setpoint invariants on it.
fn setpoints(ep: &mut MavlinkEndpoint, now: u64) {
    let Some(state) = ep.state() else { return };
    let Ok(state) = state else { return };
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    // Every field finite, and the pose the obstacle memory gets there with a unit attitude.
    assert!(state.is_finite(), "{state:?}");
    let pose = state.pose.expect("the endpoint's states carry its pose");
    let norm: f32 = pose.attitude.iter().map(|x| x * x).sum();
    assert!((norm - 1.0).abs() < 1e-3, "{state:?}");
    let head = Pva {
        p: [0.0; 3],
        v: state.vel,
        a: [0.0; 3],
    };
    let tail = Pva {
        p: [4.0, 0.0, 0.0],
        v: [0.0; 3],
        a: [0.0; 3],
    };
    let Ok(trajectory) = Trajectory::solve(&head, [2.0, 0.0, 0.0], &tail, [1.0, 1.0]) else {
        return;
    };
    for (flags, manoeuvre) in [
        (PlanFlags::NONE, Manoeuvre::Track),
        (PlanFlags::BRAKING, Manoeuvre::Track),
        (PlanFlags::NONE, Manoeuvre::Detour),
        (PlanFlags::BRAKING, Manoeuvre::Scan),
        (PlanFlags::BRAKING, Manoeuvre::GiveUp),
    ] {
        let plan = Plan {
            anchor: 7,
            trajectory,
            score: 1.0,
            flags,
            guidance: Guidance {
                manoeuvre,
                yaw: 0.5,
            },
        };
        let msg = PlanMsg::from_plan(0, &state, &plan);
        let mut out = [0u8; MAX_FRAME];
        for dt in [0, 300_000, 5_000_000] {
            let Some((sp, n)) = ep.setpoint(&msg, now + dt, &mut out) else {
                continue;
            };
            assert!(finite(&sp.position) && finite(&sp.velocity) && sp.yaw.is_finite());
            assert!(n <= MAX_FRAME);
            let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(out);
            assert!(raw.has_valid_crc_with_extra_crc(SET_POSITION_TARGET_LOCAL_NED_DATA::EXTRA_CRC));
        }
    }
}

/// Runs the target on `data`.
pub fn check(data: &[u8]) {
    let mut r = Reader::new(data);
    let flags = r.u8();
    let signing = flags & 1 != 0;
    let built = flags & 2 != 0;
    let key = if built { KEY } else { STREAM_KEY };
    let mut ep = MavlinkEndpoint::new(MavlinkConfig {
        signing: signing.then_some(key),
        ..MavlinkConfig::DEFAULT
    });
    let mut now = 0u64;
    if !built {
        feed(&mut ep, r.rest(), now, false);
        setpoints(&mut ep, now);
        return;
    }
    let mut signer = SigningState::new();
    let mut rest = r.rest();
    let mut seq = 0u8;
    while let [message, sender, len, tail @ ..] = rest {
        let n = usize::from(*len).min(tail.len());
        let (payload, next) = tail.split_at(n);
        rest = next;
        let (id, extra) = MESSAGES[usize::from(*message) % MESSAGES.len()];
        let from = SENDERS[usize::from(*sender) % SENDERS.len()];
        let frame = build(
            id,
            extra,
            from,
            seq,
            payload,
            signing.then_some(&mut signer),
        );
        seq = seq.wrapping_add(1);
        let verdicts = feed(&mut ep, &frame, now, true);
        // A frame with its length right always completes; only a non-V2 start would not, and
        // the harness writes one.
        assert_eq!(verdicts, 1, "a built frame of {} bytes", frame.len());
        now += 20_000;
        setpoints(&mut ep, now);
    }
}

/// The MAVLink 2 payload of `d` (trailing zeros cut, as on the wire).
pub fn payload<D: MessageData>(d: &D) -> Vec<u8> {
    let mut buf = [0u8; 255];
    let n = d.ser(MavlinkVersion::V2, &mut buf);
    buf[..n].to_vec()
}

/// A flight's worth of what an autopilot and a ground station send: `(message index in
/// [`MESSAGES`], sender index in [`SENDERS`], payload)`.
fn flight() -> Vec<(u8, u8, Vec<u8>)> {
    let hb = HEARTBEAT_DATA::default();
    let goal = SET_POSITION_TARGET_LOCAL_NED_DATA {
        target_system: 1,
        target_component: 191,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE,
        x: 20.0,
        y: 3.0,
        z: -2.0,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
    };
    let odometry = |i: u64, child| ODOMETRY_DATA {
        time_usec: 5_000_000 + i * 20_000,
        x: 0.05 * i as f32,
        z: -2.0,
        q: [0.9239, 0.0, 0.0, 0.3827],
        vx: 2.5,
        vy: 0.1,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: child,
        ..ODOMETRY_DATA::default()
    };
    let att = ATTITUDE_QUATERNION_DATA {
        time_boot_ms: 5_100,
        q1: 1.0,
        ..ATTITUDE_QUATERNION_DATA::default()
    };
    let lpn = LOCAL_POSITION_NED_DATA {
        time_boot_ms: 5_100,
        x: 1.0,
        z: -2.0,
        vx: 2.0,
        ..LOCAL_POSITION_NED_DATA::default()
    };
    vec![
        (0, 0, payload(&hb)),
        (4, 1, payload(&goal)),
        (1, 0, payload(&odometry(0, MavFrame::MAV_FRAME_BODY_FRD))),
        (1, 0, payload(&odometry(1, MavFrame::MAV_FRAME_LOCAL_NED))),
        (3, 0, payload(&att)),
        (2, 0, payload(&lpn)),
        (1, 2, payload(&odometry(2, MavFrame::MAV_FRAME_BODY_FRD))),
        (1, 0, payload(&odometry(3, MavFrame::MAV_FRAME_BODY_FRD))),
    ]
}

/// Seed inputs: `(name, bytes)`, a stream and built records, each unsigned and signed.
pub fn seeds() -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for signed in [false, true] {
        let tag = if signed { "signed" } else { "unsigned" };
        let mut signer = SigningState::new();
        let mut stream = vec![u8::from(signed)];
        let mut records = vec![u8::from(signed) | 2];
        for (seq, (m, from, p)) in flight().into_iter().enumerate() {
            let (id, extra) = MESSAGES[usize::from(m)];
            let frame = build(
                id,
                extra,
                SENDERS[usize::from(from)],
                seq as u8,
                &p,
                signed.then_some(&mut signer),
            );
            stream.extend_from_slice(&frame);
            records.extend_from_slice(&[m, from, p.len() as u8]);
            records.extend_from_slice(&p);
        }
        out.push((format!("stream-{tag}"), stream));
        out.push((format!("built-{tag}"), records));
    }
    out
}
