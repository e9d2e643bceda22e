//! The MAVLink endpoint's costs on the Cortex-M7 (QEMU mps2-an500, `-icount shift=0`).
//!
//! An autopilot's stream is built here with rust-mavlink (the crate the endpoint decodes
//! with): `HEARTBEAT`, a goal from a ground station and 100 `ODOMETRY` frames at 50 Hz, once
//! unsigned and once signed (MAVLink 2 signing, the core's [`SigningState`]). For each, the
//! endpoint ([`MavlinkEndpoint`], in a static as a firmware would hold it) receives the stream;
//! the image measures the instructions per estimate received, per state handed to the planner
//! and per setpoint sent, and checks what the endpoint made of it: every estimate accepted, a
//! state from each, setpoints that decode, and in the signed run an unsigned estimate refused.
//!
//! `FW mavlink_*` lines: the budget table's "other binaries". Exit code 0 only if every check
//! holds. Run it with `run-qemu.sh`.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use mavlink::dialects::common::{
    MavAutopilot, MavFrame, MavModeFlag, MavState, MavType, HEARTBEAT_DATA, ODOMETRY_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MessageData};
use yopo_core::link::mavlink::signing::{SigningState, SIGNATURE_BLOCK};
use yopo_core::link::mavlink::{
    MavlinkConfig, MavlinkEndpoint, Received, SecretKey, Signing, COMP_ID_ONBOARD_COMPUTER,
    MAX_FRAME,
};
use yopo_core::link::{PlanMsg, StateMsg};
use yopo_core::minco::{Pva, Trajectory};
use yopo_core::plan::{Plan, PlanFlags};
use yopo_fw::board::{self, Counter};

/// Estimates in each run (2 s at 50 Hz).
const ESTIMATES: u32 = 100;
const KEY: Signing = Signing {
    key: SecretKey([0x5A; 32]),
    link_id: 0,
    initial_timestamp: 0,
};

static mut ENDPOINT: MavlinkEndpoint = MavlinkEndpoint::new(MavlinkConfig::DEFAULT);

/// The autopilot's side: frames from `(system, component)`, signed when `signer` is set.
struct Autopilot {
    seq: u8,
    signer: Option<SigningState>,
}

impl Autopilot {
    fn frame<D: MessageData>(
        &mut self,
        from: (u8, u8),
        data: &D,
        out: &mut [u8; MAX_FRAME],
    ) -> usize {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_data(
            MavHeader {
                system_id: u32::from(from.0),
                component_id: from.1,
                sequence: self.seq,
            },
            data,
        );
        self.seq = self.seq.wrapping_add(1);
        let bytes = raw.raw_bytes();
        let n = bytes.len();
        out[..n].copy_from_slice(bytes);
        match &mut self.signer {
            None => n,
            Some(s) => s.sign_frame(&KEY, out, n, D::EXTRA_CRC, 0).unwrap_or(n),
        }
    }
}

fn odometry(i: u32) -> ODOMETRY_DATA {
    ODOMETRY_DATA {
        time_usec: 10_000_000 + u64::from(i) * 20_000,
        x: 0.04 * i as f32,
        y: 0.0,
        z: -2.0,
        q: [1.0, 0.0, 0.0, 0.0],
        vx: 2.0,
        vy: 0.0,
        vz: 0.0,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        ..ODOMETRY_DATA::default()
    }
}

/// A plan 6 m ahead from `state`, as the planner would hand it.
fn plan_from(state: &StateMsg) -> Option<PlanMsg> {
    let head = Pva {
        p: [0.0; 3],
        v: state.vel,
        a: [0.0; 3],
    };
    let tail = Pva {
        p: [6.0, 0.0, 0.0],
        v: [0.0; 3],
        a: [0.0; 3],
    };
    let trajectory = Trajectory::solve(&head, [3.0, 0.0, 0.0], &tail, [1.5, 1.5]).ok()?;
    let plan = Plan {
        anchor: 7,
        trajectory,
        score: 1.0,
        flags: PlanFlags::NONE,
        guidance: yopo_core::plan::Guidance::TRACK,
    };
    Some(PlanMsg::from_plan(0, state, &plan))
}

/// Sums of instructions over a run.
#[derive(Default)]
struct Costs {
    receive: u64,
    state: u64,
    setpoint: u64,
    heartbeat: u64,
    estimates: u32,
    states: u32,
    setpoints: u32,
    odometry_bytes: usize,
    setpoint_bytes: usize,
}

fn run(counter: &Counter, ep: &mut MavlinkEndpoint, signed: bool) -> Option<Costs> {
    *ep = MavlinkEndpoint::new(MavlinkConfig {
        signing: signed.then_some(KEY),
        ..MavlinkConfig::DEFAULT
    });
    let mut ap = Autopilot {
        seq: 0,
        signer: signed.then(SigningState::new),
    };
    let mut frame = [0u8; MAX_FRAME];
    let mut out = [0u8; MAX_FRAME];
    let mut c = Costs::default();
    let hb = HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    };
    let goal = SET_POSITION_TARGET_LOCAL_NED_DATA {
        target_system: 1,
        target_component: COMP_ID_ONBOARD_COMPUTER,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        x: 20.0,
        z: -2.0,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
    };
    let mut accepted = 0u32;
    let n = ap.frame((1, 1), &hb, &mut frame);
    ep.receive(&frame[..n], 0, |r| accepted += u32::from(r.is_ok()));
    let n = ap.frame((255, 190), &goal, &mut frame);
    ep.receive(&frame[..n], 0, |r| accepted += u32::from(r.is_ok()));
    let mut plan: Option<PlanMsg> = None;
    for i in 0..ESTIMATES {
        let now = u64::from(i) * 20_000;
        let n = ap.frame((1, 1), &odometry(i), &mut frame);
        c.odometry_bytes = n;
        let t = counter.instructions();
        ep.receive(&frame[..n], now, |r| {
            c.estimates += u32::from(r == Ok(Received::Estimate));
        });
        c.receive += counter.instructions() - t;
        let t = counter.instructions();
        let state = ep.state();
        c.state += counter.instructions() - t;
        if let Some(Ok(s)) = state {
            c.states += 1;
            // A new plan every seventh estimate, as a 7 Hz planner makes them.
            if i % 7 == 0 {
                plan = plan_from(&s);
            }
        }
        let Some(p) = &plan else { continue };
        let t = counter.instructions();
        let sp = ep.setpoint(p, now + 10_000, &mut out);
        c.setpoint += counter.instructions() - t;
        if let Some((_, m)) = sp {
            c.setpoints += 1;
            c.setpoint_bytes = m;
            let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(out);
            if !raw.has_valid_crc_with_extra_crc(SET_POSITION_TARGET_LOCAL_NED_DATA::EXTRA_CRC)
                || (out[2] & 1 != 0) != signed
            {
                hprintln!("setpoint {} does not check", i);
                return None;
            }
        }
    }
    let t = counter.instructions();
    let hb_len = ep.heartbeat(true, 3_000_000, &mut out);
    c.heartbeat = counter.instructions() - t;
    if accepted != 2 || hb_len.is_none() {
        hprintln!("heartbeat or goal refused ({} accepted)", accepted);
        return None;
    }
    if signed {
        // An unsigned estimate is refused and changes nothing.
        let before = ep.pose();
        let mut plain = Autopilot {
            seq: 0,
            signer: None,
        };
        let n = plain.frame((1, 1), &odometry(ESTIMATES + 5), &mut frame);
        let mut refused = false;
        ep.receive(&frame[..n], 3_000_000, |r| refused = r.is_err());
        if !refused || ep.pose() != before || ep.stats().rx_unsigned != 1 {
            hprintln!("an unsigned estimate was taken with signing on");
            return None;
        }
    }
    Some(c)
}

#[entry]
fn main() -> ! {
    let Some(cp) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = Counter::start(cp.SYST);
    // SAFETY: the only reference to ENDPOINT, taken once, in `main`, which never returns.
    let ep = unsafe { &mut *core::ptr::addr_of_mut!(ENDPOINT) };
    hprintln!(
        "FW mavlink_endpoint_bytes {}",
        core::mem::size_of::<MavlinkEndpoint>()
    );
    let mut ok = true;
    for signed in [false, true] {
        let tag = if signed { "signed" } else { "unsigned" };
        let Some(c) = run(&counter, ep, signed) else {
            hprintln!("{} run failed", tag);
            ok = false;
            continue;
        };
        let all = c.estimates == ESTIMATES && c.states == ESTIMATES && c.setpoints > 90;
        hprintln!(
            "{}: {} estimates, {} states, {} setpoints; ODOMETRY frame {} bytes, setpoint frame {} bytes (signature block {})",
            tag,
            c.estimates,
            c.states,
            c.setpoints,
            c.odometry_bytes,
            c.setpoint_bytes,
            SIGNATURE_BLOCK
        );
        ok &= all;
        let per = |sum: u64, n: u32| sum / u64::from(n.max(1));
        hprintln!(
            "FW mavlink_{}_receive_odometry_instructions {}",
            tag,
            per(c.receive, c.estimates)
        );
        hprintln!(
            "FW mavlink_{}_state_instructions {}",
            tag,
            per(c.state, c.states)
        );
        hprintln!(
            "FW mavlink_{}_setpoint_instructions {}",
            tag,
            per(c.setpoint, c.setpoints)
        );
        hprintln!("FW mavlink_{}_heartbeat_instructions {}", tag, c.heartbeat);
    }
    let (stack, _) = board::stack_high_water();
    hprintln!("FW mavlink_stack_high_water {}", stack);
    hprintln!("FW verdict {}", if ok { "PASS" } else { "FAIL" });
    board::exit(ok)
}
