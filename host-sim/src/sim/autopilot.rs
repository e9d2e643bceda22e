//! The closed loop over MAVLink: a simulated PX4-like autopilot and the planner's MAVLink
//! endpoint, every state and every setpoint passing through MAVLink bytes on a serial line
//! (`yopo sim --fc mavlink`).
//!
//! One [`MavlinkLoop`] per episode holds both ends and the two directions of the line
//! ([`super::channel`], clean, at the link's baud rate):
//!
//! * the **autopilot** streams `ODOMETRY` (its estimate: local NED, velocity in the FRD body
//!   frame, as PX4 does) at each 50 Hz control step and `HEARTBEAT` at 1 Hz; a ground station
//!   on the same line sends the goal (`SET_POSITION_TARGET_LOCAL_NED` to the planner's
//!   component) when it changes and once a second;
//! * the **co-processor** ([`MavlinkEndpoint`]) turns the latest estimate into the planner's
//!   state at each planned frame, holds the active plan (a valid but unadmitted candidate keeps
//!   the previous plan, as the native flight controller does), and streams setpoints sampled
//!   from it at 50 Hz, half a control period before the autopilot's control steps, and its
//!   heartbeat at 1 Hz;
//! * the autopilot flies the latest setpoint as PX4's position controller does: position and
//!   velocity feedback with acceleration feed-forward ([`super::control::acc_command`], which
//!   is the cascade `v_sp = v_ff + kp_pos e_p`, `a = a_ff + kp_vel (v_sp - v)` with
//!   `kp_pos = kp / kd`, `kp_vel = kd`), the yaw towards the setpoint's at the yaw policy's
//!   rate limit. Without a setpoint for [`OFFBOARD_LOSS_US`] (PX4's `COM_OF_LOSS_T`, 1 s) it
//!   leaves offboard control for good and holds its position, as PX4's offboard-loss failsafe
//!   does without a pilot; before the first setpoint it holds the start.
//!
//! Frames: local NED is the simulator world `(x, -y, -z)` (x north, y west, z up); an FRD ->
//! NED attitude `(w, x, y, z)` is the FLU -> world attitude `(w, x, -y, -z)`; a NED yaw is the
//! world yaw negated. The autopilot's clock runs [`AUTOPILOT_BOOT_US`] ahead of the
//! co-processor's, which starts with the episode.
use glam::{Quat, Vec3};
use serde::Serialize;
use yopo_core::link::convert::Quaternion;
use yopo_core::link::mavlink::signing::{SigningState, SIGNATURE_BLOCK};
use yopo_core::link::mavlink::{
    MavlinkConfig, MavlinkEndpoint, Received, SecretKey, Signing, COMP_ID_ONBOARD_COMPUTER,
    MAX_FRAME,
};
use yopo_core::link::message::flag_bits;
use yopo_core::link::{PlanMsg, StateMsg};

use mavlink::dialects::common::{
    MavAutopilot, MavFrame, MavState, MavType, PositionTargetTypemask, HEARTBEAT_DATA,
    ODOMETRY_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, MessageData};

use super::channel::{Channel, FaultModel};
use super::control::RefPoint;

/// The autopilot's clock at the episode's start (µs since its boot).
pub const AUTOPILOT_BOOT_US: u64 = 20_000_000;
/// Setpoints missing this long make the autopilot leave offboard control (µs).
pub const OFFBOARD_LOSS_US: u64 = 1_000_000;
/// The ground station's system and component ids.
const GCS: (u8, u8) = (255, 190);
/// The key of `--mavlink-signing` flights (a simulator key, not for vehicles).
pub const SIM_KEY: SecretKey = SecretKey(*b"yopo simulator key, not a secret");

/// What the MAVLink line carried in one episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LinkFigures {
    /// Line rate (bit/s, 8N1).
    pub baud: u32,
    /// Whether both ends signed their frames.
    pub signed: bool,
    /// Seconds of flight.
    pub seconds: f32,
    /// Bytes from the autopilot (estimates, heartbeats, goals).
    pub up_bytes: u64,
    /// Bytes from the co-processor (setpoints, heartbeats).
    pub down_bytes: u64,
    /// Setpoints the autopilot received.
    pub setpoints: u32,
    /// Estimates the endpoint accepted.
    pub estimates: u32,
    /// Frames the endpoint refused.
    pub refused: u32,
    /// Whether the autopilot left offboard control (setpoints stopped for a second).
    pub failsafe: bool,
}

impl LinkFigures {
    /// Fraction of the line's capacity used towards the co-processor.
    pub fn up_load(&self) -> f64 {
        self.load(self.up_bytes)
    }

    /// Fraction of the line's capacity used towards the autopilot.
    pub fn down_load(&self) -> f64 {
        self.load(self.down_bytes)
    }

    fn load(&self, bytes: u64) -> f64 {
        bytes as f64 * 10.0 / (f64::from(self.baud) * f64::from(self.seconds).max(1e-6))
    }

    /// Setpoints per second at the autopilot.
    pub fn setpoint_hz(&self) -> f64 {
        f64::from(self.setpoints) / f64::from(self.seconds).max(1e-6)
    }
}

fn ned(v: Vec3) -> [f32; 3] {
    [v.x, -v.y, -v.z]
}

fn world(v: [f32; 3]) -> Vec3 {
    Vec3::new(v[0], -v[1], -v[2])
}

/// FRD -> NED `(w, x, y, z)` of a FLU -> world attitude.
fn frd_ned(q: Quat) -> [f32; 4] {
    [q.w, q.x, -q.y, -q.z]
}

/// FLU -> world of an FRD -> NED attitude.
fn flu_world(q: Quaternion) -> Quat {
    let [w, x, y, z] = q.to_array();
    Quat::from_xyzw(x, -y, -z, w).normalize()
}

/// A setpoint as the autopilot decoded it (world frame).
#[derive(Clone, Copy, Debug)]
struct Decoded {
    reference: RefPoint,
    /// World yaw (rad), when the setpoint carries one.
    yaw: Option<f32>,
    arrived_us: u64,
}

/// The simulated autopilot's MAVLink side.
struct Autopilot {
    seq: u8,
    signing: Option<(Signing, SigningState)>,
    rx: Vec<u8>,
    setpoint: Option<Decoded>,
    setpoints: u32,
    /// Where it holds after leaving offboard control.
    failsafe: Option<Vec3>,
    goal_sent: Option<(Vec3, u64)>,
    next_heartbeat_us: u64,
}

impl Autopilot {
    /// `data` from `from` as a MAVLink 2 frame (signed when configured).
    fn frame<D: MessageData>(&mut self, from: (u8, u8), data: &D, now_us: u64) -> Vec<u8> {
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
        let mut out = raw.raw_bytes().to_vec();
        if let Some((key, state)) = &mut self.signing {
            let n = out.len();
            out.resize(n + SIGNATURE_BLOCK, 0);
            let m = state.sign_frame(key, &mut out, n, D::EXTRA_CRC, now_us);
            out.truncate(m.unwrap_or(n));
        }
        out
    }

    /// Takes setpoint bytes that arrived by `now_us`.
    fn receive(&mut self, bytes: &[u8], now_us: u64) {
        self.rx.extend_from_slice(bytes);
        loop {
            let Some(start) = self.rx.iter().position(|&b| b == 0xFD) else {
                self.rx.clear();
                return;
            };
            self.rx.drain(..start);
            if self.rx.len() < 10 {
                return;
            }
            let signed = self.rx[2] & 0x01 != 0;
            let n = 12 + usize::from(self.rx[1]) + if signed { 13 } else { 0 };
            if self.rx.len() < n {
                return;
            }
            let frame: Vec<u8> = self.rx.drain(..n).collect();
            let mut buf = [0u8; MAX_FRAME];
            buf[..n].copy_from_slice(&frame);
            let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
            if raw.message_id() != SET_POSITION_TARGET_LOCAL_NED_DATA::ID
                || !raw.has_valid_crc_with_extra_crc(SET_POSITION_TARGET_LOCAL_NED_DATA::EXTRA_CRC)
            {
                continue;
            }
            if let Some((key, state)) = &mut self.signing {
                if !signed || state.verify(key, &frame, now_us).is_err() {
                    continue;
                }
            }
            let Ok(m) =
                SET_POSITION_TARGET_LOCAL_NED_DATA::deser(MavlinkVersion::V2, raw.payload())
            else {
                continue;
            };
            if m.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
                continue;
            }
            let ignore_acc = m
                .type_mask
                .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE);
            let ignore_yaw = m
                .type_mask
                .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE);
            self.setpoint = Some(Decoded {
                reference: RefPoint {
                    pos: world([m.x, m.y, m.z]),
                    vel: world([m.vx, m.vy, m.vz]),
                    acc: if ignore_acc {
                        Vec3::ZERO
                    } else {
                        world([m.afx, m.afy, m.afz])
                    },
                    jerk: Vec3::ZERO,
                },
                yaw: (!ignore_yaw).then_some(-m.yaw),
                arrived_us: now_us,
            });
            self.setpoints += 1;
        }
    }
}

/// Both ends of the MAVLink line of one episode (see the module documentation).
pub struct MavlinkLoop {
    endpoint: MavlinkEndpoint,
    autopilot: Autopilot,
    up: Channel,
    down: Channel,
    active: Option<PlanMsg>,
    plans: u32,
    bytes: Vec<u8>,
    out: [u8; MAX_FRAME],
    estimates: u32,
    refused: u32,
    next_heartbeat_us: u64,
    start: Vec3,
    figures: LinkFigures,
}

impl MavlinkLoop {
    /// A line at `baud`, signed with [`SIM_KEY`] when `signed`, for an episode starting at
    /// `start` (world, m).
    pub fn new(baud: u32, signed: bool, start: Vec3) -> MavlinkLoop {
        let signing = signed.then_some(Signing {
            key: SIM_KEY,
            link_id: 0,
            initial_timestamp: 0,
        });
        let line = FaultModel::clean(baud);
        MavlinkLoop {
            endpoint: MavlinkEndpoint::new(MavlinkConfig {
                signing,
                ..MavlinkConfig::DEFAULT
            }),
            autopilot: Autopilot {
                seq: 0,
                signing: signing.map(|s| {
                    (
                        Signing {
                            link_id: 1,
                            initial_timestamp: AUTOPILOT_BOOT_US / 10,
                            ..s
                        },
                        SigningState::new(),
                    )
                }),
                rx: Vec::new(),
                setpoint: None,
                setpoints: 0,
                failsafe: None,
                goal_sent: None,
                next_heartbeat_us: 0,
            },
            up: Channel::new(line, 0),
            down: Channel::new(line, 1),
            active: None,
            plans: 0,
            bytes: Vec::new(),
            out: [0; MAX_FRAME],
            estimates: 0,
            refused: 0,
            next_heartbeat_us: 0,
            start,
            figures: LinkFigures {
                baud,
                signed,
                ..LinkFigures::default()
            },
        }
    }

    /// Moves the bytes that have arrived by `now_us` (episode time) to both ends.
    pub fn deliver(&mut self, now_us: u64) {
        self.bytes.clear();
        self.up.recv(now_us, &mut self.bytes);
        let (estimates, refused) = (&mut self.estimates, &mut self.refused);
        self.endpoint.receive(&self.bytes, now_us, |r| match r {
            Ok(Received::Estimate) => *estimates += 1,
            Ok(_) => {}
            Err(_) => *refused += 1,
        });
        self.bytes.clear();
        self.down.recv(now_us, &mut self.bytes);
        self.autopilot
            .receive(&self.bytes, now_us + AUTOPILOT_BOOT_US);
    }

    /// The autopilot's control step at `now_us`: sends its estimate (world frame: position,
    /// velocity, FLU -> world attitude), its heartbeat and the goal as due.
    pub fn autopilot_sends(&mut self, now_us: u64, pos: Vec3, vel: Vec3, att: Quat, goal: Vec3) {
        let ap_us = now_us + AUTOPILOT_BOOT_US;
        let ap = &mut self.autopilot;
        if now_us >= ap.next_heartbeat_us {
            ap.next_heartbeat_us = now_us + 1_000_000;
            let hb = HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: mavlink::dialects::common::MavModeFlag::empty(),
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            };
            let f = ap.frame((1, 1), &hb, ap_us);
            self.up.send(now_us, &f);
        }
        let resend = match ap.goal_sent {
            Some((g, at)) => g != goal || now_us >= at + 1_000_000,
            None => true,
        };
        if resend {
            let g = ned(goal);
            let m = SET_POSITION_TARGET_LOCAL_NED_DATA {
                target_system: 1,
                target_component: COMP_ID_ONBOARD_COMPUTER,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                x: g[0],
                y: g[1],
                z: g[2],
                ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
            };
            let f = ap.frame(GCS, &m, ap_us);
            self.up.send(now_us, &f);
            ap.goal_sent = Some((goal, now_us));
        }
        let q = frd_ned(att);
        let body = att.inverse() * vel;
        let o = ODOMETRY_DATA {
            time_usec: ap_us,
            x: ned(pos)[0],
            y: ned(pos)[1],
            z: ned(pos)[2],
            q,
            // FLU -> FRD.
            vx: body.x,
            vy: -body.y,
            vz: -body.z,
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            ..ODOMETRY_DATA::default()
        };
        let f = ap.frame((1, 1), &o, ap_us);
        self.up.send(now_us, &f);
    }

    /// The planner's state from the latest estimate, with the FLU -> world pose it was made
    /// from and the episode time of the estimate (s); `None` without a fresh estimate.
    pub fn state(&mut self) -> Option<(StateMsg, Vec3, Quat, f32)> {
        let state = self.endpoint.state()?.ok()?;
        let pose = self.endpoint.pose_of(state.seq)?;
        let t = state.timestamp_us.saturating_sub(AUTOPILOT_BOOT_US) as f32 * 1e-6;
        Some((
            state,
            world(pose.position.to_array()),
            flu_world(pose.attitude),
            t,
        ))
    }

    /// A plan made from `state` becomes the co-processor's active plan (a valid but unadmitted
    /// candidate keeps the previous one).
    pub fn activate(&mut self, state: &StateMsg, plan: &yopo_core::plan::Plan) {
        let msg = PlanMsg::from_plan(self.plans, state, plan);
        self.plans = self.plans.wrapping_add(1);
        let f = msg.flags;
        let failed = flag_bits::ALL_INVALID
            | flag_bits::STATE_INVALID
            | flag_bits::SOLVE_FAILED
            | flag_bits::INVALID_CONFIG;
        if f & flag_bits::BRAKING != 0 && f & failed == 0 && self.active.is_some() {
            return;
        }
        self.active = Some(msg);
    }

    /// The co-processor's setpoint step at `now_us` (and its heartbeat when due).
    pub fn coprocessor_sends(&mut self, now_us: u64) {
        if now_us >= self.next_heartbeat_us {
            self.next_heartbeat_us = now_us + 1_000_000;
            if let Some(n) = self.endpoint.heartbeat(true, now_us, &mut self.out) {
                self.down.send(now_us, &self.out[..n]);
            }
        }
        let Some(plan) = self.active else { return };
        if let Some((_, n)) = self.endpoint.setpoint(&plan, now_us, &mut self.out) {
            self.down.send(now_us, &self.out[..n]);
        }
    }

    /// What the autopilot flies at `now_us` from its estimated position `pos`: the reference
    /// and the yaw to turn to (`None`: keep the yaw).
    pub fn autopilot_reference(&mut self, now_us: u64, pos: Vec3) -> (RefPoint, Option<f32>) {
        let ap = &mut self.autopilot;
        let hold = |p: Vec3| {
            (
                RefPoint {
                    pos: p,
                    ..RefPoint::default()
                },
                None,
            )
        };
        if let Some(p) = ap.failsafe {
            return hold(p);
        }
        match ap.setpoint {
            None => hold(self.start),
            Some(sp) if now_us + AUTOPILOT_BOOT_US > sp.arrived_us + OFFBOARD_LOSS_US => {
                ap.failsafe = Some(pos);
                self.figures.failsafe = true;
                hold(pos)
            }
            Some(sp) => (sp.reference, sp.yaw),
        }
    }

    /// The line's figures after `seconds` of flight.
    pub fn figures(&self, seconds: f32) -> LinkFigures {
        LinkFigures {
            seconds,
            up_bytes: self.up.stats().bytes_sent,
            down_bytes: self.down.stats().bytes_sent,
            setpoints: self.autopilot.setpoints,
            estimates: self.estimates,
            refused: self.refused,
            ..self.figures
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_map_between_the_world_and_ned() {
        assert_eq!(ned(Vec3::new(1.0, 2.0, 3.0)), [1.0, -2.0, -3.0]);
        assert_eq!(
            world(ned(Vec3::new(1.0, 2.0, 3.0))),
            Vec3::new(1.0, 2.0, 3.0)
        );
        // Yawed 30 degrees left (world, about up) is 30 degrees west of north in NED.
        let a = Quat::from_rotation_z(0.5);
        let [w, x, y, z] = frd_ned(a);
        let back = flu_world(Quaternion::new(w, x, y, z));
        assert!(back.angle_between(a) < 1e-5);
        let ned_yaw = 2.0 * z.atan2(w);
        assert!((ned_yaw + 0.5).abs() < 1e-5, "{ned_yaw}");
    }

    /// An autopilot hovering at the start with a goal 10 m ahead, for `ms`; the co-processor
    /// plans a straight line once it has a state.
    fn hover(signed: bool, ms: u64) -> MavlinkLoop {
        let start = Vec3::new(0.0, 0.0, 2.0);
        let mut l = MavlinkLoop::new(460_800, signed, start);
        let goal = Vec3::new(10.0, 0.0, 2.0);
        for step in 0..ms / 10 {
            let now = step * 10_000;
            l.deliver(now);
            if step % 2 == 0 {
                l.autopilot_sends(now, start, Vec3::ZERO, Quat::IDENTITY, goal);
            } else {
                if l.active.is_none() {
                    if let Some((s, _, _, _)) = l.state() {
                        let plan = straight(&s);
                        l.activate(&s, &plan);
                    }
                }
                l.coprocessor_sends(now);
            }
        }
        l
    }

    fn straight(s: &StateMsg) -> yopo_core::plan::Plan {
        use yopo_core::minco::{Pva, Trajectory};
        let head = Pva {
            p: [0.0; 3],
            v: s.vel,
            a: [0.0; 3],
        };
        let tail = Pva {
            p: [6.0, 0.0, 0.0],
            v: [0.0; 3],
            a: [0.0; 3],
        };
        yopo_core::plan::Plan {
            anchor: 7,
            trajectory: Trajectory::solve(&head, [3.0, 0.0, 0.0], &tail, [1.5, 1.5]).unwrap(),
            score: 1.0,
            flags: Default::default(),
            guidance: yopo_core::plan::Guidance::TRACK,
        }
    }

    #[test]
    fn setpoints_come_back_through_the_bytes_at_50_hz_in_the_world_frame() {
        for signed in [false, true] {
            let mut l = hover(signed, 2_000);
            let f = l.figures(2.0);
            assert_eq!(f.refused, 0, "signed {signed}");
            // ODOMETRY at 50 Hz; setpoints at 50 Hz once the plan is active.
            assert!((95..=100).contains(&f.estimates), "{f:?}");
            assert!((90..=100).contains(&f.setpoints), "{f:?}");
            let (r, yaw) = l.autopilot_reference(2_000_000, Vec3::new(0.0, 0.0, 2.0));
            // Forward along world +x, climbing nothing, the yaw at the goal (north).
            assert!(r.pos.x > 0.5 && r.pos.y.abs() < 1e-4 && (r.pos.z - 2.0).abs() < 1e-4);
            assert!(r.vel.x > 0.5, "{r:?}");
            assert!(yaw.unwrap().abs() < 1e-6);
            // Signing costs 13 bytes a frame.
            if signed {
                assert!(f.up_bytes > hover(false, 2_000).figures(2.0).up_bytes);
            }
            assert!(f.up_load() > 0.0 && f.up_load() < 0.5 && f.down_load() < 0.1);
        }
    }

    #[test]
    fn setpoints_that_stop_for_a_second_end_offboard_control() {
        let mut l = hover(false, 1_000);
        let here = Vec3::new(0.0, 0.0, 2.0);
        assert!(l.autopilot_reference(1_000_000, here).0.vel.x > 0.0);
        // The plan is failed: streaming stops.
        l.active.as_mut().unwrap().flags |= flag_bits::BRAKING | flag_bits::ALL_INVALID;
        for step in 0..150u64 {
            let now = 1_000_000 + step * 10_000;
            l.deliver(now);
            l.coprocessor_sends(now);
        }
        let (r, _) = l.autopilot_reference(2_500_000, Vec3::new(1.0, 0.0, 2.0));
        assert_eq!(r.pos, Vec3::new(1.0, 0.0, 2.0));
        assert_eq!(r.vel, Vec3::ZERO);
        assert!(l.figures(2.5).failsafe);
        // Offboard stays off: a new plan does not take the vehicle back.
        let mut again = hover(false, 1_000);
        again.autopilot.failsafe = Some(here);
        assert_eq!(again.autopilot_reference(1_000_000, here).0.pos, here);
    }
}
