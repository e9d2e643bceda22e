//! The planner as a MAVLink companion of an autopilot, over UDP: what
//! `yopo link-peer --protocol mavlink` serves.
//!
//! The core's [`MavlinkEndpoint`] reads the autopilot's estimate and a goal; every
//! `frame_period` the companion renders the simulator camera's depth frame at the estimated
//! pose in a generated world, plans with the int8 core and streams setpoints sampled from the
//! plan at the endpoint's rate, with a heartbeat every second. It answers the address the
//! autopilot's datagrams come from, as MAVLink UDP endpoints do.
//!
//! World frames: the autopilot's local NED (x north, y east, z down) is the simulator world
//! with x north, y west, z up (`(x, -y, -z)`); an FRD -> NED attitude `(w, x, y, z)` is the
//! FLU -> world attitude `(w, x, -y, -z)`.
use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use glam::{Quat, Vec3};
use yopo_core::link::mavlink::{
    MavlinkConfig, MavlinkEndpoint, Pose, Received, SecretKey, MAX_FRAME,
};
use yopo_core::link::{PlanMsg, StateMsg};

use crate::sim::planners::{Int8Planner, RecoveringPlanner};
use crate::world::camera::{CoreFrame, DepthCamera, SIM_ENCODING};
use crate::world::World;

/// What the companion serves.
#[derive(Clone, Debug)]
pub struct CompanionOptions {
    /// Endpoint identities and setpoint rate.
    pub mavlink: MavlinkConfig,
    /// Time between planned frames.
    pub frame_period: Duration,
    /// Stop after this long.
    pub duration: Duration,
    /// Stop when the autopilot's heartbeat is older than this (once it has been seen).
    pub autopilot_timeout: Duration,
    /// Write one JSON line per setpoint sent (the plan's body-frame sample and the pose it is
    /// turned into local NED with) to this file.
    pub log: Option<PathBuf>,
}

/// What the companion did.
#[derive(Clone, Debug, Default)]
pub struct CompanionReport {
    /// Frames accepted and refused by the endpoint.
    pub rx_frames: u32,
    /// See [`CompanionReport::rx_frames`].
    pub rx_errors: u32,
    /// Of the refused: unsigned, badly signed and replayed frames (signing on).
    pub rx_unsigned: u32,
    /// See [`CompanionReport::rx_unsigned`].
    pub rx_bad_signature: u32,
    /// See [`CompanionReport::rx_unsigned`].
    pub rx_replayed: u32,
    /// Estimates, goals and autopilot heartbeats received.
    pub estimates: u32,
    /// See [`CompanionReport::estimates`].
    pub goals: u32,
    /// See [`CompanionReport::estimates`].
    pub heartbeats_in: u32,
    /// Plans made, setpoints and heartbeats sent.
    pub plans: u32,
    /// See [`CompanionReport::plans`].
    pub setpoints: u32,
    /// See [`CompanionReport::plans`].
    pub heartbeats_out: u32,
}

/// A MAVLink signing key from a file of 64 hexadecimal digits (the format of QGroundControl's
/// and MAVProxy's `signing setup`: the SHA-256 of a passphrase, printed as hex).
pub fn load_key(path: &std::path::Path) -> anyhow::Result<SecretKey> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the signing key {}", path.display()))?;
    parse_key(text.trim()).with_context(|| format!("signing key {}", path.display()))
}

/// A key of 64 hexadecimal digits.
pub fn parse_key(hex: &str) -> anyhow::Result<SecretKey> {
    anyhow::ensure!(
        hex.len() == 64 && hex.bytes().all(|b| b.is_ascii_hexdigit()),
        "a signing key is 64 hexadecimal digits (32 bytes), got {} characters",
        hex.len()
    );
    let mut key = [0u8; 32];
    for (i, b) in key.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)?;
    }
    Ok(SecretKey(key))
}

/// The signing clock now (10 µs units since 2015-01-01 00:00:00 UTC), from the host's clock.
pub fn signing_timestamp_now() -> u64 {
    const MAVLINK_EPOCH_UNIX_S: u64 = 1_420_070_400;
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| {
            (d.as_micros() as u64).saturating_sub(MAVLINK_EPOCH_UNIX_S * 1_000_000) / 10
        })
}

/// The simulator world's position of a local NED position.
fn world_of(ned: [f32; 3]) -> Vec3 {
    Vec3::new(ned[0], -ned[1], -ned[2])
}

/// The simulator camera's attitude (FLU -> world) of an FRD -> NED pose.
fn attitude_of(p: &Pose) -> Quat {
    let [w, x, y, z] = p.attitude.to_array();
    Quat::from_xyzw(x, -y, -z, w).normalize()
}

/// Serves the autopilot that sends to `socket` until `options.duration` has passed or its
/// heartbeats stop. Planning runs on a thread of its own, as on the co-processor a timer keeps
/// the setpoints going while the network runs.
pub fn serve(
    socket: &UdpSocket,
    planner: &mut Int8Planner<'_>,
    world: &World,
    options: &CompanionOptions,
) -> anyhow::Result<CompanionReport> {
    socket.set_read_timeout(Some(Duration::from_millis(2)))?;
    let (to_planner, jobs) = std::sync::mpsc::channel::<(StateMsg, Pose)>();
    let (to_loop, plans) = std::sync::mpsc::channel::<Option<PlanMsg>>();
    std::thread::scope(|scope| {
        scope.spawn(move || {
            let camera = DepthCamera::upstream();
            let mut seq = 0u32;
            for (state, pose) in jobs {
                let depth = camera.render(
                    world,
                    world_of(pose.position.to_array()),
                    attitude_of(&pose),
                );
                // A refused frame or state: no plan, so the setpoint stream stops and the
                // autopilot's offboard-loss failsafe takes over.
                let plan = CoreFrame::from_raw(&depth, SIM_ENCODING)
                    .and_then(|f| planner.plan_at(state.timestamp_us, &f.frame(), &state.state()));
                let msg = match plan {
                    Ok(p) => {
                        seq = seq.wrapping_add(1);
                        Some(PlanMsg::from_plan(seq - 1, &state, &p))
                    }
                    Err(e) => {
                        eprintln!("companion: state {}: {e:#}", state.seq);
                        None
                    }
                };
                if to_loop.send(msg).is_err() {
                    return;
                }
            }
        });
        let r = run_loop(socket, options, &to_planner, &plans);
        drop(to_planner);
        r
    })
}

fn run_loop(
    socket: &UdpSocket,
    options: &CompanionOptions,
    to_planner: &std::sync::mpsc::Sender<(StateMsg, Pose)>,
    plans: &std::sync::mpsc::Receiver<Option<PlanMsg>>,
) -> anyhow::Result<CompanionReport> {
    let mut ep = MavlinkEndpoint::new(options.mavlink);
    let mut log = match &options.log {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let mut report = CompanionReport::default();
    let t0 = Instant::now();
    let now_us = || t0.elapsed().as_micros() as u64;
    let mut peer: Option<SocketAddr> = None;
    let mut active: Option<PlanMsg> = None;
    let (mut busy, mut last_plan_us, mut next_sp_us, mut next_hb_us) = (false, None, 0u64, 0u64);
    let mut buf = [0u8; 2048];
    let mut out = [0u8; MAX_FRAME];
    loop {
        let now = now_us();
        if now > options.duration.as_micros() as u64 {
            break;
        }
        if ep
            .autopilot_age_us(now)
            .is_some_and(|a| a > options.autopilot_timeout.as_micros() as u64)
        {
            break;
        }
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => {
                peer = Some(from);
                ep.receive(buf.get(..n).unwrap_or(&[]), now, |r| match r {
                    Ok(Received::Estimate) => report.estimates += 1,
                    Ok(Received::Goal) => report.goals += 1,
                    Ok(Received::Heartbeat) => report.heartbeats_in += 1,
                    Ok(Received::Ignored { .. }) => {}
                    Err(_) => {}
                });
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => return Err(e).context("receiving from the autopilot"),
        }
        if let Ok(plan) = plans.try_recv() {
            busy = false;
            report.plans += u32::from(plan.is_some());
            active = plan;
        }
        let due = last_plan_us
            .is_none_or(|t: u64| now.saturating_sub(t) >= options.frame_period.as_micros() as u64);
        if due && !busy {
            if let Some(state) = ep.state() {
                let state = state.context("the autopilot's estimate")?;
                let pose = ep.pose_of(state.seq).context("the state's pose")?;
                to_planner
                    .send((state, pose))
                    .map_err(|_| anyhow::anyhow!("the planner thread ended"))?;
                busy = true;
                last_plan_us = Some(now);
            }
        }
        let Some(to) = peer else { continue };
        let now = now_us();
        if now >= next_sp_us {
            // On a fixed grid, so the mean rate is the configured one.
            next_sp_us = (next_sp_us + options.mavlink.setpoint_period_us).max(now);
            if let Some(plan) = &active {
                if let Some((sp, n)) = ep.setpoint(plan, now, &mut out) {
                    socket.send_to(out.get(..n).unwrap_or(&[]), to)?;
                    report.setpoints += 1;
                    if let Some(log) = log.as_mut() {
                        let origin = ep.pose_of(plan.state_seq);
                        let t = sp.time_us.saturating_sub(plan.state_timestamp_us) as f32 * 1e-6;
                        let (pva, _) = plan.plan().sample(t);
                        let line = serde_json::json!({
                            "time_boot_ms": sp.time_us / 1000,
                            "mav_seq": out.get(4),
                            "plan_seq": plan.seq,
                            "hold": sp.hold,
                            "t": t,
                            "body_p": pva.p, "body_v": pva.v, "body_a": pva.a,
                            "origin_p": origin.map(|o| o.position.to_array()),
                            "origin_q": origin.map(|o| o.attitude.to_array()),
                            "position": sp.position, "velocity": sp.velocity,
                            "acceleration": sp.acceleration, "yaw": sp.yaw,
                        });
                        writeln!(log, "{line}")?;
                    }
                }
            }
        }
        if now >= next_hb_us {
            next_hb_us = now + 1_000_000;
            if let Some(n) = ep.heartbeat(true, now, &mut out) {
                socket.send_to(out.get(..n).unwrap_or(&[]), to)?;
                report.heartbeats_out += 1;
            }
        }
    }
    if let Some(mut log) = log {
        log.flush()?;
    }
    let s = ep.stats();
    report.rx_frames = s.rx_frames;
    report.rx_errors = s.rx_errors;
    report.rx_unsigned = s.rx_unsigned;
    report.rx_bad_signature = s.rx_bad_signature;
    report.rx_replayed = s.rx_replayed;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use yopo_core::link::convert::{F32x3, Quaternion};

    #[test]
    fn keys_are_64_hex_digits() {
        let k = parse_key(&"0f".repeat(32)).unwrap();
        assert_eq!(k.0, [0x0f; 32]);
        assert!(parse_key("0f").is_err());
        assert!(parse_key(&"zz".repeat(32)).is_err());
        // 2026 is about 3.7e10 units after 2015.
        assert!(signing_timestamp_now() > 3_000_000_000_000 / 100);
    }

    #[test]
    fn ned_poses_map_to_the_simulator_world() {
        let v = |x, y, z| F32x3 { x, y, z };
        assert_eq!(world_of([1.0, 2.0, -3.0]), Vec3::new(1.0, -2.0, 3.0));
        // Facing east in NED (90 degrees about down) is facing -y (east) in the world, body x
        // forward along it.
        let h = core::f32::consts::FRAC_1_SQRT_2;
        let pose = Pose {
            time_us: 0,
            position: v(0.0, 0.0, 0.0),
            attitude: Quaternion::new(h, 0.0, 0.0, h),
            velocity: v(0.0, 0.0, 0.0),
        };
        let fwd = attitude_of(&pose) * Vec3::X;
        assert!((fwd - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-6, "{fwd}");
        let left = attitude_of(&pose) * Vec3::Y;
        // Facing east, left is north: world +x.
        assert!((left - Vec3::X).length() < 1e-6, "{left}");
    }
}
