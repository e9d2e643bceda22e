//! MAVLink 2 on the co-processor: the planner as an onboard companion of a stock PX4 or
//! ArduPilot autopilot, over the same byte stream as the native link.
//!
//! The autopilot streams its estimate and its heartbeat; the planner streams setpoints sampled
//! from its active plan and its own heartbeat. Messages of the `common` dialect, encoded and
//! decoded by the `mavlink` crate (rust-mavlink); frames are assembled here, in a caller-owned
//! [`MavlinkEndpoint`], so nothing blocks and nothing allocates.
//!
//! | message | direction | what the endpoint does |
//! |---|---|---|
//! | `HEARTBEAT` (0) | autopilot -> planner | notes the autopilot alive ([`MavlinkEndpoint::autopilot_age_us`]) |
//! | `ODOMETRY` (331), `frame_id` `LOCAL_NED`, `child_frame_id` `BODY_FRD` or `LOCAL_NED` | autopilot -> planner | the estimate: position, attitude, velocity (PX4 streams it) |
//! | `LOCAL_POSITION_NED` (32) + `ATTITUDE_QUATERNION` (31) | autopilot -> planner | the same estimate in two messages (ArduPilot streams these); the position message completes it |
//! | `SET_POSITION_TARGET_LOCAL_NED` (84) addressed to the planner's system and component | ground station -> planner | the goal: its `x, y, z` (local NED, m) |
//! | `SET_POSITION_TARGET_LOCAL_NED` (84) to the autopilot, `MAV_FRAME_LOCAL_NED` | planner -> autopilot | a setpoint: position, velocity, acceleration and yaw sampled from the plan ([`MavlinkEndpoint::setpoint`]) |
//! | `HEARTBEAT` (0), `MAV_TYPE_ONBOARD_CONTROLLER` | planner -> autopilot | [`MavlinkEndpoint::heartbeat`], 1 Hz or faster |
//!
//! Frames: the estimate becomes a [`StateMsg`] (FLU body frame at the estimate's
//! `time_usec`, through [`super::convert`]; the acceleration is the last commanded setpoint's,
//! as upstream feeds it), and a plan made from it is turned back into local NED with the very
//! pose it was made from (the endpoint keeps the last [`POSES`] of them by state sequence).
//!
//! What the setpoints say (PX4 offboard mode engages only while setpoints arrive at more than
//! 2 Hz and drops out about a second after they stop; ArduPilot guided mode follows them
//! likewise):
//!
//! | plan | setpoint |
//! |---|---|
//! | current, not braking | the plan at the autopilot's time now: position, velocity, acceleration, and the upstream planner's yaw (along the velocity, turning towards the goal as the velocity points away from it; held within 0.5 m of the goal), or the recovery's heading ([`crate::plan::Guidance`]) when the plan sets one |
//! | `braking` alone (a valid candidate whose corridor was not admitted, a stale state, a recovery scan or give-up) | hold: the position of the latest estimate, zero velocity, the current yaw or the recovery's heading |
//! | `braking` with `all_invalid`, `state_invalid`, `solve_failed` or `invalid_config`, or no longer current | none: streaming stops, and the autopilot's own offboard-loss failsafe takes over |
//!
//! Only MAVLink 2 frames are read (a MAVLink 1 frame is skipped as noise); frames with
//! incompatibility flags other than signing are refused. With [`MavlinkConfig::signing`] set
//! (see [`signing`]) every frame this endpoint reads must be signed with the key, fresh, and
//! every frame it sends is signed; without it, signed frames are refused (a key mismatch
//! between the two sides is a configuration error, better loud). Every refusal is a typed
//! [`MavlinkError`] and counted in [`MavlinkStats`]; nothing in this module panics.
pub mod signing;

use super::convert::{
    body_from_world, normalized, pose_from_world, ConvertError, F32x3, Quaternion, WorldFrame,
};
use super::message::{flag_bits, PlanMsg, StateMsg};
use mavlink::dialects::common::{
    MavAutopilot, MavFrame, MavModeFlag, MavState, MavType, PositionTargetTypemask,
    ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, ODOMETRY_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, MessageData};
use signing::SigningState;
pub use signing::{SecretKey, SignatureError, Signing};

/// Largest MAVLink 2 frame this endpoint reads or writes: 10 header bytes, 255 payload, 2 CRC,
/// 13 signature (280); the buffer is the crate's raw frame (which leaves room for the 32-bit
/// system ids this endpoint refuses).
pub const MAX_FRAME: usize = mavlink::consts::MAX_FRAME_SIZE;
/// Header bytes of a MAVLink 2 frame, start marker included.
const HEADER: usize = 10;
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;
const SIGNATURE: usize = 13;

/// `MAV_COMP_ID_AUTOPILOT1`.
pub const COMP_ID_AUTOPILOT: u8 = 1;
/// `MAV_COMP_ID_ONBOARD_COMPUTER`.
pub const COMP_ID_ONBOARD_COMPUTER: u8 = 191;
/// Poses kept for turning plans back into local NED (one per state handed out).
pub const POSES: usize = 8;

/// Identities and rates of the endpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MavlinkConfig {
    /// The planner's system id (the vehicle's, as a companion computer's).
    pub system_id: u8,
    /// The planner's component id.
    pub component_id: u8,
    /// The autopilot's system id: estimates come from it, setpoints go to it.
    pub autopilot_system: u8,
    /// The autopilot's component id.
    pub autopilot_component: u8,
    /// Period of the setpoint stream (µs); 20 000 is 50 Hz.
    pub setpoint_period_us: u64,
    /// Message signing of the link (off: `None`).
    pub signing: Option<Signing>,
}

impl MavlinkConfig {
    /// System 1, the onboard-computer component, autopilot 1/1, setpoints at 50 Hz, unsigned.
    pub const DEFAULT: MavlinkConfig = MavlinkConfig {
        system_id: 1,
        component_id: COMP_ID_ONBOARD_COMPUTER,
        autopilot_system: 1,
        autopilot_component: COMP_ID_AUTOPILOT,
        setpoint_period_us: 20_000,
        signing: None,
    };
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        MavlinkConfig::DEFAULT
    }
}

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MavlinkError {
    /// The checksum (with the message's CRC extra) does not match.
    BadCrc {
        /// Message id of the frame.
        msg_id: u32,
    },
    /// Incompatibility flags this endpoint does not support.
    IncompatFlags(u8),
    /// A signed frame while signing is off.
    Signed,
    /// Signing is on and the frame is unsigned, badly signed or replayed.
    Signature(SignatureError),
    /// The payload does not decode as its message (an enum value out of range).
    Payload {
        /// Message id of the frame.
        msg_id: u32,
    },
    /// An estimate from a system or component other than the configured autopilot.
    NotTheAutopilot {
        /// Sender system id.
        system: u8,
        /// Sender component id.
        component: u8,
    },
    /// An estimate in frames the endpoint does not read (see the module documentation).
    UnsupportedFrame {
        /// Message id of the frame.
        msg_id: u32,
    },
    /// A value is NaN or infinite, or the attitude is no rotation.
    Convert(ConvertError),
}

impl core::fmt::Display for MavlinkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MavlinkError::BadCrc { msg_id } => {
                write!(f, "MAVLink frame of message {msg_id} has a bad checksum")
            }
            MavlinkError::IncompatFlags(b) => {
                write!(
                    f,
                    "MAVLink frame has unsupported incompatibility flags {b:#04x}"
                )
            }
            MavlinkError::Signed => {
                f.write_str("signed MAVLink frame refused: signing is not configured here")
            }
            MavlinkError::Signature(SignatureError::Unsigned) => {
                f.write_str("unsigned MAVLink frame refused: signing is on")
            }
            MavlinkError::Signature(SignatureError::BadSignature) => {
                f.write_str("MAVLink frame refused: its signature does not match the key")
            }
            MavlinkError::Signature(SignatureError::Replayed) => {
                f.write_str("MAVLink frame refused: its signing timestamp is not fresh (a replay)")
            }
            MavlinkError::Payload { msg_id } => {
                write!(f, "MAVLink payload of message {msg_id} does not decode")
            }
            MavlinkError::NotTheAutopilot { system, component } => write!(
                f,
                "estimate from system {system} component {component}, not the configured autopilot"
            ),
            MavlinkError::UnsupportedFrame { msg_id } => write!(
                f,
                "MAVLink message {msg_id} is in a coordinate frame the planner does not read"
            ),
            MavlinkError::Convert(e) => write!(f, "MAVLink estimate refused: {e}"),
        }
    }
}

impl core::error::Error for MavlinkError {}

impl From<ConvertError> for MavlinkError {
    fn from(e: ConvertError) -> Self {
        MavlinkError::Convert(e)
    }
}

/// What an accepted frame was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Received {
    /// The autopilot's heartbeat.
    Heartbeat,
    /// A complete estimate: [`MavlinkEndpoint::state`] has a new state.
    Estimate,
    /// A new goal.
    Goal,
    /// A valid frame the planner has no use for (another message, or one addressed elsewhere).
    Ignored {
        /// Its message id.
        msg_id: u32,
    },
}

/// Frames accepted and refused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MavlinkStats {
    /// Frames accepted (wrapping).
    pub rx_frames: u32,
    /// Frames refused (wrapping).
    pub rx_errors: u32,
    /// Frames sent (wrapping).
    pub tx_frames: u32,
    /// Of the refused: unsigned frames while signing is on (wrapping).
    pub rx_unsigned: u32,
    /// Of the refused: frames whose signature does not match the key (wrapping).
    pub rx_bad_signature: u32,
    /// Of the refused: authentic frames that are not fresh (wrapping).
    pub rx_replayed: u32,
}

/// The autopilot's estimate (local NED, FRD body).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Autopilot time of the estimate (µs since its boot).
    pub time_us: u64,
    /// Position (m), local NED.
    pub position: F32x3,
    /// Attitude, FRD body -> NED, unit.
    pub attitude: Quaternion,
    /// Velocity (m/s), local NED.
    pub velocity: F32x3,
}

/// Assembles MAVLink 2 frames from a byte stream.
#[derive(Clone, Debug)]
struct Framer {
    buf: [u8; MAX_FRAME],
    len: usize,
}

impl Framer {
    const fn new() -> Self {
        Framer {
            buf: [0; MAX_FRAME],
            len: 0,
        }
    }

    /// Length of the frame in the buffer, once its header is in (`None` before).
    fn frame_len(&self) -> Option<usize> {
        if self.len < HEADER {
            return None;
        }
        let payload = usize::from(*self.buf.get(1)?);
        let signed = self.buf.get(2)? & IFLAG_SIGNED != 0;
        Some(HEADER + payload + 2 + if signed { SIGNATURE } else { 0 })
    }

    /// Takes one byte; the complete frame when this byte closes one.
    fn push(&mut self, b: u8) -> Option<&[u8]> {
        if self.len == 0 && b != STX_V2 {
            return None;
        }
        *self.buf.get_mut(self.len)? = b;
        self.len += 1;
        let n = self.frame_len()?;
        if self.len < n {
            return None;
        }
        self.len = 0;
        self.buf.get(..n)
    }
}

/// The MAVLink side of the planner (see the module documentation).
#[derive(Clone, Debug)]
pub struct MavlinkEndpoint {
    config: MavlinkConfig,
    framer: Framer,
    tx_seq: u8,
    stats: MavlinkStats,
    /// The latest estimate and the local time it arrived (µs).
    pose: Option<(Pose, u64)>,
    fresh: bool,
    /// The attitude of `ATTITUDE_QUATERNION`, waiting for its `LOCAL_POSITION_NED`.
    attitude: Option<Quaternion>,
    goal: Option<F32x3>,
    /// Acceleration of the last setpoint sent (m/s^2, local NED).
    commanded_acc: F32x3,
    poses: [Option<(u32, Pose)>; POSES],
    state_seq: u32,
    autopilot_seen_us: Option<u64>,
    signing: SigningState,
}

const ZERO: F32x3 = F32x3 {
    x: 0.0,
    y: 0.0,
    z: 0.0,
};

fn v3(x: f32, y: f32, z: f32) -> F32x3 {
    F32x3 { x, y, z }
}

/// FLU body -> FRD body.
fn frd(v: [f32; 3]) -> F32x3 {
    v3(v[0], -v[1], -v[2])
}

impl MavlinkEndpoint {
    /// An endpoint that has received nothing yet.
    pub const fn new(config: MavlinkConfig) -> Self {
        MavlinkEndpoint {
            config,
            framer: Framer::new(),
            tx_seq: 0,
            stats: MavlinkStats {
                rx_frames: 0,
                rx_errors: 0,
                tx_frames: 0,
                rx_unsigned: 0,
                rx_bad_signature: 0,
                rx_replayed: 0,
            },
            pose: None,
            fresh: false,
            attitude: None,
            goal: None,
            commanded_acc: ZERO,
            poses: [None; POSES],
            state_seq: 0,
            autopilot_seen_us: None,
            signing: SigningState::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &MavlinkConfig {
        &self.config
    }

    /// Frames accepted, refused and sent.
    pub fn stats(&self) -> MavlinkStats {
        self.stats
    }

    /// The goal (m, local NED), once one has been received.
    pub fn goal(&self) -> Option<[f32; 3]> {
        self.goal.map(|g| [g.x, g.y, g.z])
    }

    /// The latest estimate.
    pub fn pose(&self) -> Option<Pose> {
        self.pose.map(|(p, _)| p)
    }

    /// The pose the state numbered `seq` was made from, while it is kept (the last [`POSES`]).
    pub fn pose_of(&self, seq: u32) -> Option<Pose> {
        self.poses
            .iter()
            .flatten()
            .find(|(s, _)| *s == seq)
            .map(|(_, p)| *p)
    }

    /// How long ago (µs, local clock) the autopilot's last heartbeat arrived.
    pub fn autopilot_age_us(&self, now_us: u64) -> Option<u64> {
        self.autopilot_seen_us.map(|t| now_us.saturating_sub(t))
    }

    /// Takes bytes received at `now_us` (local clock); calls `on` with each frame's verdict.
    pub fn receive(
        &mut self,
        bytes: &[u8],
        now_us: u64,
        mut on: impl FnMut(Result<Received, MavlinkError>),
    ) {
        for &b in bytes {
            let Some(frame) = self.framer.push(b) else {
                continue;
            };
            let mut raw = [0u8; MAX_FRAME];
            let len = frame.len();
            if let Some(dst) = raw.get_mut(..len) {
                dst.copy_from_slice(frame);
            }
            let r = self.accept(&raw, len, now_us);
            let s = &mut self.stats;
            match r {
                Ok(_) => s.rx_frames = s.rx_frames.wrapping_add(1),
                Err(e) => {
                    s.rx_errors = s.rx_errors.wrapping_add(1);
                    if let MavlinkError::Signature(why) = e {
                        let counter = match why {
                            SignatureError::Unsigned => &mut s.rx_unsigned,
                            SignatureError::BadSignature => &mut s.rx_bad_signature,
                            SignatureError::Replayed => &mut s.rx_replayed,
                        };
                        *counter = counter.wrapping_add(1);
                    }
                }
            }
            on(r);
        }
    }

    fn accept(
        &mut self,
        raw: &[u8; MAX_FRAME],
        len: usize,
        now_us: u64,
    ) -> Result<Received, MavlinkError> {
        let incompat = raw.get(2).copied().unwrap_or(0);
        if incompat & !IFLAG_SIGNED != 0 {
            return Err(MavlinkError::IncompatFlags(incompat));
        }
        let msg = MAVLinkV2MessageRaw::from_bytes_unparsed(*raw);
        let msg_id = msg.message_id();
        let extra = match msg_id {
            HEARTBEAT_DATA::ID => HEARTBEAT_DATA::EXTRA_CRC,
            ODOMETRY_DATA::ID => ODOMETRY_DATA::EXTRA_CRC,
            LOCAL_POSITION_NED_DATA::ID => LOCAL_POSITION_NED_DATA::EXTRA_CRC,
            ATTITUDE_QUATERNION_DATA::ID => ATTITUDE_QUATERNION_DATA::EXTRA_CRC,
            SET_POSITION_TARGET_LOCAL_NED_DATA::ID => SET_POSITION_TARGET_LOCAL_NED_DATA::EXTRA_CRC,
            // No CRC extra known: the frame cannot be checked, so nothing is read from it.
            _ => return Ok(Received::Ignored { msg_id }),
        };
        if !msg.has_valid_crc_with_extra_crc(extra) {
            return Err(MavlinkError::BadCrc { msg_id });
        }
        let signed = incompat & IFLAG_SIGNED != 0;
        match (&self.config.signing, signed) {
            (None, false) => {}
            (None, true) => return Err(MavlinkError::Signed),
            (Some(_), false) => return Err(MavlinkError::Signature(SignatureError::Unsigned)),
            (Some(key), true) => self
                .signing
                .verify(key, raw.get(..len).unwrap_or(&[]), now_us)
                .map_err(MavlinkError::Signature)?,
        }
        let (system, component) = (msg.system_id() as u8, msg.component_id());
        let from_autopilot =
            system == self.config.autopilot_system && component == self.config.autopilot_component;
        let payload = msg.payload();
        let bad = MavlinkError::Payload { msg_id };
        let estimate_from = |ok: bool| {
            if ok {
                Ok(())
            } else {
                Err(MavlinkError::NotTheAutopilot { system, component })
            }
        };
        match msg_id {
            HEARTBEAT_DATA::ID => {
                HEARTBEAT_DATA::deser(MavlinkVersion::V2, payload).map_err(|_| bad)?;
                if !from_autopilot {
                    return Ok(Received::Ignored { msg_id });
                }
                self.autopilot_seen_us = Some(now_us);
                Ok(Received::Heartbeat)
            }
            ODOMETRY_DATA::ID => {
                let m = ODOMETRY_DATA::deser(MavlinkVersion::V2, payload).map_err(|_| bad)?;
                estimate_from(from_autopilot)?;
                let [w, x, y, z] = m.q;
                let attitude = normalized(Quaternion::new(w, x, y, z))?;
                let twist = v3(m.vx, m.vy, m.vz);
                let velocity = match (m.frame_id, m.child_frame_id) {
                    (MavFrame::MAV_FRAME_LOCAL_NED, MavFrame::MAV_FRAME_LOCAL_NED) => twist,
                    (MavFrame::MAV_FRAME_LOCAL_NED, MavFrame::MAV_FRAME_BODY_FRD) => {
                        attitude.rotate(twist)
                    }
                    _ => return Err(MavlinkError::UnsupportedFrame { msg_id }),
                };
                self.set_pose(m.time_usec, v3(m.x, m.y, m.z), attitude, velocity, now_us)?;
                Ok(Received::Estimate)
            }
            ATTITUDE_QUATERNION_DATA::ID => {
                let m = ATTITUDE_QUATERNION_DATA::deser(MavlinkVersion::V2, payload)
                    .map_err(|_| bad)?;
                estimate_from(from_autopilot)?;
                self.attitude = Some(normalized(Quaternion::new(m.q1, m.q2, m.q3, m.q4))?);
                Ok(Received::Ignored { msg_id })
            }
            LOCAL_POSITION_NED_DATA::ID => {
                let m =
                    LOCAL_POSITION_NED_DATA::deser(MavlinkVersion::V2, payload).map_err(|_| bad)?;
                estimate_from(from_autopilot)?;
                let Some(attitude) = self.attitude else {
                    return Ok(Received::Ignored { msg_id });
                };
                let time_us = u64::from(m.time_boot_ms) * 1000;
                self.set_pose(
                    time_us,
                    v3(m.x, m.y, m.z),
                    attitude,
                    v3(m.vx, m.vy, m.vz),
                    now_us,
                )?;
                Ok(Received::Estimate)
            }
            SET_POSITION_TARGET_LOCAL_NED_DATA::ID => {
                let m = SET_POSITION_TARGET_LOCAL_NED_DATA::deser(MavlinkVersion::V2, payload)
                    .map_err(|_| bad)?;
                if m.target_system != self.config.system_id
                    || m.target_component != self.config.component_id
                {
                    return Ok(Received::Ignored { msg_id });
                }
                if m.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED {
                    return Err(MavlinkError::UnsupportedFrame { msg_id });
                }
                let goal = v3(m.x, m.y, m.z);
                if !(goal.x.is_finite() && goal.y.is_finite() && goal.z.is_finite()) {
                    return Err(MavlinkError::Convert(ConvertError::NonFinite));
                }
                self.goal = Some(goal);
                Ok(Received::Goal)
            }
            _ => Ok(Received::Ignored { msg_id }),
        }
    }

    fn set_pose(
        &mut self,
        time_us: u64,
        position: F32x3,
        attitude: Quaternion,
        velocity: F32x3,
        now_us: u64,
    ) -> Result<(), MavlinkError> {
        let finite = |v: &F32x3| v.x.is_finite() && v.y.is_finite() && v.z.is_finite();
        if !finite(&position) || !finite(&velocity) {
            return Err(MavlinkError::Convert(ConvertError::NonFinite));
        }
        self.pose = Some((
            Pose {
                time_us,
                position,
                attitude,
                velocity,
            },
            now_us,
        ));
        self.fresh = true;
        Ok(())
    }

    /// The planner's state from the latest estimate, once per estimate (`None` before a goal and
    /// an estimate, or when this estimate was handed out already). Its `seq` counts the states
    /// handed out; its pose is kept to turn the plan made from it back into local NED.
    pub fn state(&mut self) -> Option<Result<StateMsg, ConvertError>> {
        let ((pose, _), goal) = (self.pose?, self.goal?);
        if !self.fresh {
            return None;
        }
        self.fresh = false;
        let q = pose.attitude;
        let rel = v3(
            goal.x - pose.position.x,
            goal.y - pose.position.y,
            goal.z - pose.position.z,
        );
        let body = |v| body_from_world(WorldFrame::Ned, q, v).map(|b| b.to_array());
        let state = (|| {
            Ok(StateMsg {
                seq: self.state_seq,
                timestamp_us: pose.time_us,
                vel: body(pose.velocity)?,
                acc: body(self.commanded_acc)?,
                goal: body(rel)?,
                pose: Some(pose_from_world(WorldFrame::Ned, q, pose.position)),
            })
        })();
        if let Ok(s) = &state {
            let slot = (s.seq as usize) % POSES;
            if let Some(p) = self.poses.get_mut(slot) {
                *p = Some((s.seq, pose));
            }
            self.state_seq = self.state_seq.wrapping_add(1);
        }
        Some(state)
    }

    /// The autopilot's clock now (µs), from the latest estimate and the local time since.
    pub fn autopilot_now_us(&self, now_us: u64) -> Option<u64> {
        self.pose
            .map(|(p, at)| p.time_us.saturating_add(now_us.saturating_sub(at)))
    }

    fn header(&mut self) -> MavHeader {
        let h = MavHeader {
            system_id: u32::from(self.config.system_id),
            component_id: self.config.component_id,
            sequence: self.tx_seq,
        };
        self.tx_seq = self.tx_seq.wrapping_add(1);
        self.stats.tx_frames = self.stats.tx_frames.wrapping_add(1);
        h
    }

    fn frame<D: MessageData>(&mut self, data: &D, now_us: u64, out: &mut [u8]) -> Option<usize> {
        let mut raw = MAVLinkV2MessageRaw::new();
        let header = self.header();
        raw.serialize_message_data(header, data);
        let bytes = raw.raw_bytes();
        let n = bytes.len();
        out.get_mut(..n)?.copy_from_slice(bytes);
        match &self.config.signing {
            None => Some(n),
            Some(key) => self.signing.sign_frame(key, out, n, D::EXTRA_CRC, now_us),
        }
    }

    /// The planner's `HEARTBEAT` (`MAV_TYPE_ONBOARD_CONTROLLER`; `MAV_STATE_ACTIVE` when
    /// `healthy`, else `MAV_STATE_CRITICAL`) sent at `now_us` (local clock, for the signing
    /// timestamp) into `out`; its length (`None` if `out` is too short for it).
    pub fn heartbeat(&mut self, healthy: bool, now_us: u64, out: &mut [u8]) -> Option<usize> {
        let hb = HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: if healthy {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_CRITICAL
            },
            mavlink_version: 3,
        };
        self.frame(&hb, now_us, out)
    }

    /// The setpoint of `plan` at `now_us` (local clock), or `None` when streaming must stop
    /// (see the module documentation): the setpoint, and its frame in `out` with its length.
    pub fn setpoint(
        &mut self,
        plan: &PlanMsg,
        now_us: u64,
        out: &mut [u8],
    ) -> Option<(Setpoint, usize)> {
        let sp = self.setpoint_of(plan, now_us)?;
        let type_mask = if sp.hold {
            // Position and velocity only: bits 6-8 ignore the acceleration, 11 the yaw rate.
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        } else {
            PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        };
        let m = SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: (sp.time_us / 1000) as u32,
            target_system: self.config.autopilot_system,
            target_component: self.config.autopilot_component,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            type_mask,
            x: sp.position[0],
            y: sp.position[1],
            z: sp.position[2],
            vx: sp.velocity[0],
            vy: sp.velocity[1],
            vz: sp.velocity[2],
            afx: sp.acceleration[0],
            afy: sp.acceleration[1],
            afz: sp.acceleration[2],
            yaw: sp.yaw,
            yaw_rate: 0.0,
        };
        self.commanded_acc = v3(sp.acceleration[0], sp.acceleration[1], sp.acceleration[2]);
        let n = self.frame(&m, now_us, out)?;
        Some((sp, n))
    }

    /// The setpoint values of `plan` at `now_us` (see [`MavlinkEndpoint::setpoint`]).
    pub fn setpoint_of(&self, plan: &PlanMsg, now_us: u64) -> Option<Setpoint> {
        let (latest, _) = self.pose?;
        let now = self.autopilot_now_us(now_us)?;
        let flags = plan.flags;
        let failed = flag_bits::ALL_INVALID
            | flag_bits::STATE_INVALID
            | flag_bits::SOLVE_FAILED
            | flag_bits::INVALID_CONFIG;
        if flags & flag_bits::BRAKING != 0 && flags & failed != 0 {
            return None;
        }
        let current_yaw = yaw_of(latest.attitude);
        // The recovery's heading: FLU yaw (positive left) about the plan's body frame, NED yaw
        // (positive right) about the pose the plan was made from.
        let guided = plan.plan().guidance.yaw_target().and_then(|y| {
            let origin = self
                .pose_of(plan.state_seq)
                .filter(|p| p.time_us == plan.state_timestamp_us)?;
            Some(wrap(yaw_of(origin.attitude) - y))
        });
        if flags & flag_bits::BRAKING != 0 {
            return Some(Setpoint {
                time_us: now,
                position: [latest.position.x, latest.position.y, latest.position.z],
                velocity: [0.0; 3],
                acceleration: [0.0; 3],
                yaw: guided.unwrap_or(current_yaw),
                hold: true,
            });
        }
        if !plan.is_current(now) {
            return None;
        }
        let origin = self
            .pose_of(plan.state_seq)
            .filter(|p| p.time_us == plan.state_timestamp_us)?;
        let t = now.saturating_sub(plan.state_timestamp_us) as f32 * 1e-6;
        let (pva, _) = plan.plan().sample(t);
        let q = origin.attitude;
        let p = q.rotate(frd(pva.p));
        let v = q.rotate(frd(pva.v));
        let a = q.rotate(frd(pva.a));
        let position = [
            origin.position.x + p.x,
            origin.position.y + p.y,
            origin.position.z + p.z,
        ];
        let to_goal = self.goal.map(|g| {
            v3(
                g.x - latest.position.x,
                g.y - latest.position.y,
                g.z - latest.position.z,
            )
        });
        let yaw = guided
            .or_else(|| to_goal.and_then(|g| heading(v, g)))
            .unwrap_or(current_yaw);
        let sp = Setpoint {
            time_us: now,
            position,
            velocity: [v.x, v.y, v.z],
            acceleration: [a.x, a.y, a.z],
            yaw,
            hold: false,
        };
        sp.finite().then_some(sp)
    }
}

/// Goal distance below which the yaw is held (m).
pub const YAW_HOLD_RADIUS: f32 = 0.5;
/// Horizontal speed below which the velocity heading is not used (m/s).
pub const YAW_MIN_SPEED: f32 = 0.3;

/// The upstream planner's heading (rad, NED) for velocity `v` and the vector to the goal `g`:
/// along the velocity when it points at the goal, turning towards the goal as the velocity
/// points away from it (fully at 90 degrees off); the goal's heading when slower than
/// [`YAW_MIN_SPEED`]; `None` (hold the yaw) within [`YAW_HOLD_RADIUS`] of the goal.
fn heading(v: F32x3, g: F32x3) -> Option<f32> {
    use core::f32::consts::PI;
    let goal_xy = libm::sqrtf(g.x * g.x + g.y * g.y);
    if libm::sqrtf(goal_xy * goal_xy + g.z * g.z) < YAW_HOLD_RADIUS || goal_xy < 1e-6 {
        return None;
    }
    let psi_g = libm::atan2f(g.y, g.x);
    if libm::sqrtf(v.x * v.x + v.y * v.y) < YAW_MIN_SPEED {
        return Some(psi_g);
    }
    let psi_v = libm::atan2f(v.y, v.x);
    let d = wrap(psi_g - psi_v);
    let w = (2.0 * libm::fabsf(d) / PI).min(1.0);
    Some(wrap(psi_v + w * d))
}

/// `a` wrapped into (-pi, pi].
fn wrap(a: f32) -> f32 {
    use core::f32::consts::PI;
    let r = libm::remainderf(a, 2.0 * PI);
    if r <= -PI {
        r + 2.0 * PI
    } else {
        r
    }
}

/// Yaw (rad, NED: 0 north, positive east) of an FRD -> NED attitude.
fn yaw_of(q: Quaternion) -> f32 {
    let [w, x, y, z] = q.to_array();
    libm::atan2f(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
}

/// One setpoint, local NED.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    /// Autopilot time it is for (µs).
    pub time_us: u64,
    /// Position (m).
    pub position: [f32; 3],
    /// Velocity (m/s).
    pub velocity: [f32; 3],
    /// Acceleration (m/s^2); zero and ignored when holding.
    pub acceleration: [f32; 3],
    /// Yaw (rad).
    pub yaw: f32,
    /// A hold (braking): position and velocity only.
    pub hold: bool,
}

impl Setpoint {
    fn finite(&self) -> bool {
        self.position
            .iter()
            .chain(&self.velocity)
            .chain(&self.acceleration)
            .all(|v| v.is_finite())
            && self.yaw.is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::minco::Pva;
    use crate::plan::{Plan, PlanFlags};
    use core::f32::consts::FRAC_1_SQRT_2;

    /// Facing east: FRD -> NED is 90 degrees about down.
    const EAST: [f32; 4] = [FRAC_1_SQRT_2, 0.0, 0.0, FRAC_1_SQRT_2];

    fn frame<D: MessageData>(system: u8, component: u8, data: &D) -> ([u8; MAX_FRAME], usize) {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_data(
            MavHeader {
                system_id: u32::from(system),
                component_id: component,
                sequence: 7,
            },
            data,
        );
        let b = raw.raw_bytes();
        let mut out = [0u8; MAX_FRAME];
        out[..b.len()].copy_from_slice(b);
        (out, b.len())
    }

    fn odometry(time_usec: u64, pos: [f32; 3], q: [f32; 4], vel_frd: [f32; 3]) -> ODOMETRY_DATA {
        ODOMETRY_DATA {
            time_usec,
            x: pos[0],
            y: pos[1],
            z: pos[2],
            q,
            vx: vel_frd[0],
            vy: vel_frd[1],
            vz: vel_frd[2],
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            ..ODOMETRY_DATA::default()
        }
    }

    fn goal_to(system: u8, component: u8, goal: [f32; 3]) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            target_system: system,
            target_component: component,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            x: goal[0],
            y: goal[1],
            z: goal[2],
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
        }
    }

    fn feed(
        ep: &mut MavlinkEndpoint,
        bytes: &[u8],
        now: u64,
    ) -> heapless::Vec<Result<Received, MavlinkError>, 8> {
        let mut got = heapless::Vec::new();
        ep.receive(bytes, now, |r| {
            let _ = got.push(r);
        });
        got
    }

    fn send<D: MessageData>(
        ep: &mut MavlinkEndpoint,
        sys: u8,
        comp: u8,
        d: &D,
        now: u64,
    ) -> Result<Received, MavlinkError> {
        let (f, n) = frame(sys, comp, d);
        let got = feed(ep, &f[..n], now);
        assert_eq!(got.len(), 1);
        got[0]
    }

    fn close(a: [f32; 3], b: [f32; 3]) {
        assert!(
            a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4),
            "{a:?} != {b:?}"
        );
    }

    /// An endpoint that has an estimate (at (10, 20, -2) NED, facing east, 2 m/s forward) and a
    /// goal 20 m east of it.
    fn flying() -> MavlinkEndpoint {
        let mut ep = MavlinkEndpoint::new(MavlinkConfig::DEFAULT);
        let hb = HEARTBEAT_DATA::default();
        assert_eq!(send(&mut ep, 1, 1, &hb, 0), Ok(Received::Heartbeat));
        let g = goal_to(1, COMP_ID_ONBOARD_COMPUTER, [10.0, 40.0, -2.0]);
        assert_eq!(send(&mut ep, 255, 190, &g, 0), Ok(Received::Goal));
        let o = odometry(5_000_000, [10.0, 20.0, -2.0], EAST, [2.0, 0.0, 0.0]);
        assert_eq!(send(&mut ep, 1, 1, &o, 1_000), Ok(Received::Estimate));
        ep
    }

    #[test]
    fn an_estimate_and_a_goal_become_a_body_frame_state() {
        let mut ep = flying();
        let s = ep.state().unwrap().unwrap();
        assert_eq!((s.seq, s.timestamp_us), (0, 5_000_000));
        // Forward 2 m/s, the goal 20 m straight ahead (FLU).
        close(s.vel, [2.0, 0.0, 0.0]);
        close(s.goal, [20.0, 0.0, 0.0]);
        close(s.acc, [0.0; 3]);
        // Once per estimate.
        assert!(ep.state().is_none());
        assert_eq!(ep.autopilot_age_us(3_000), Some(3_000));
    }

    fn plan_msg(ep: &mut MavlinkEndpoint, end_flu: [f32; 3], flags: PlanFlags) -> PlanMsg {
        let s = ep.state().unwrap().unwrap();
        let head = Pva {
            p: [0.0; 3],
            v: s.vel,
            a: [0.0; 3],
        };
        let tail = Pva {
            p: end_flu,
            v: [0.0; 3],
            a: [0.0; 3],
        };
        let inner = [end_flu[0] / 2.0, end_flu[1] / 2.0, end_flu[2] / 2.0];
        let trajectory = crate::minco::Trajectory::solve(&head, inner, &tail, [1.0, 1.0]).unwrap();
        let plan = Plan {
            anchor: 7,
            trajectory,
            score: 1.0,
            flags,
            guidance: crate::plan::Guidance::TRACK,
        };
        PlanMsg::from_plan(3, &s, &plan)
    }

    #[test]
    fn a_recovery_heading_becomes_the_setpoint_yaw() {
        use crate::plan::Manoeuvre;
        // Facing east (NED yaw +pi/2): a FLU yaw of +pi/4 (left) is north-east, NED +pi/4.
        let mut ep = flying();
        let mut detour = plan_msg(&mut ep, [4.0, 0.0, 0.0], PlanFlags::default());
        detour.manoeuvre = Manoeuvre::Detour;
        detour.yaw = core::f32::consts::FRAC_PI_4;
        let sp = ep.setpoint_of(&detour, 501_000).unwrap();
        assert!(!sp.hold);
        assert!(
            (sp.yaw - core::f32::consts::FRAC_PI_4).abs() < 1e-5,
            "{}",
            sp.yaw
        );
        // The position still follows the plan.
        let track = PlanMsg {
            manoeuvre: Manoeuvre::Track,
            ..detour
        };
        let plain = ep.setpoint_of(&track, 501_000).unwrap();
        close(sp.position, plain.position);
        assert!(
            (plain.yaw - core::f32::consts::FRAC_PI_2).abs() < 1e-3,
            "{}",
            plain.yaw
        );
        // A scan is a hold that turns: right by pi/2 from east is south (NED pi).
        let mut ep = flying();
        let mut scan = plan_msg(&mut ep, [0.0; 3], PlanFlags::BRAKING);
        scan.manoeuvre = Manoeuvre::Scan;
        scan.yaw = -core::f32::consts::FRAC_PI_2;
        let sp = ep.setpoint_of(&scan, 101_000).unwrap();
        assert!(sp.hold);
        close(sp.position, [10.0, 20.0, -2.0]);
        assert!(
            (sp.yaw.abs() - core::f32::consts::PI).abs() < 1e-5,
            "{}",
            sp.yaw
        );
        // Giving up holds with the current yaw.
        scan.manoeuvre = Manoeuvre::GiveUp;
        let sp = ep.setpoint_of(&scan, 101_000).unwrap();
        assert!(sp.hold && (sp.yaw - core::f32::consts::FRAC_PI_2).abs() < 1e-5);
    }

    #[test]
    fn setpoints_are_the_plan_in_local_ned_with_the_signs_right() {
        // Facing east: forward is +east (NED y), left is north (+x), up is -z.
        for (flu, ned) in [
            ([4.0, 0.0, 0.0], [0.0, 4.0, 0.0]),
            ([0.0, 4.0, 0.0], [4.0, 0.0, 0.0]),
            ([0.0, 0.0, 4.0], [0.0, 0.0, -4.0]),
        ] {
            let mut ep = flying();
            let msg = plan_msg(&mut ep, flu, PlanFlags::default());
            // 0.5 s after the state, on the local clock (the estimate came at local 1 000 µs).
            let mut out = [0u8; MAX_FRAME];
            let (sp, n) = ep.setpoint(&msg, 501_000, &mut out).unwrap();
            assert_eq!(sp.time_us, 5_500_000);
            let (pva, _) = msg.plan().sample(0.5);
            let want = |v: [f32; 3]| {
                let q = Quaternion::new(EAST[0], EAST[1], EAST[2], EAST[3]);
                let r = q.rotate(frd(v));
                [r.x, r.y, r.z]
            };
            let p = want(pva.p);
            close(sp.position, [10.0 + p[0], 20.0 + p[1], -2.0 + p[2]]);
            close(sp.velocity, want(pva.v));
            // At the end of the plan the displacement is the plan's end, in NED.
            let end = ep.setpoint_of(&msg, 2_001_000).unwrap();
            close(end.position, [10.0 + ned[0], 20.0 + ned[1], -2.0 + ned[2]]);
            // The frame decodes as the setpoint, addressed to the autopilot.
            let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(out);
            assert!(raw.has_valid_crc_with_extra_crc(SET_POSITION_TARGET_LOCAL_NED_DATA::EXTRA_CRC));
            assert_eq!(raw.raw_bytes().len(), n);
            let m = SET_POSITION_TARGET_LOCAL_NED_DATA::deser(MavlinkVersion::V2, raw.payload())
                .unwrap();
            assert_eq!((m.target_system, m.target_component), (1, 1));
            assert_eq!(m.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
            close([m.x, m.y, m.z], sp.position);
        }
    }

    #[test]
    fn braking_holds_and_failures_or_stale_plans_stop_the_stream() {
        let mut ep = flying();
        let msg = plan_msg(&mut ep, [4.0, 0.0, 0.0], PlanFlags::BRAKING);
        let hold = ep.setpoint_of(&msg, 100_000).unwrap();
        assert!(hold.hold);
        close(hold.position, [10.0, 20.0, -2.0]);
        close(hold.velocity, [0.0; 3]);
        assert!((hold.yaw - core::f32::consts::FRAC_PI_2).abs() < 1e-5);
        let mut failed = msg;
        failed.flags |= flag_bits::ALL_INVALID;
        assert!(ep.setpoint_of(&failed, 100_000).is_none());
        let mut ep = flying();
        let ok = plan_msg(&mut ep, [4.0, 0.0, 0.0], PlanFlags::default());
        assert!(ep.setpoint_of(&ok, 100_000).is_some());
        // Past its duration (2 s): no longer current.
        assert!(ep.setpoint_of(&ok, 2_500_000).is_none());
        // A plan made from a state this endpoint never handed out.
        let mut other = ok;
        other.state_seq = 99;
        assert!(ep.setpoint_of(&other, 100_000).is_none());
    }

    #[test]
    fn bad_frames_are_refused_and_change_nothing() {
        let mut ep = MavlinkEndpoint::new(MavlinkConfig::DEFAULT);
        let o = odometry(1, [0.0; 3], EAST, [1.0, 0.0, 0.0]);
        let (f, n) = frame(1, 1, &o);
        // Every single bit flip after the start marker is refused or ignored, never an estimate.
        for bit in 8..n * 8 {
            let mut g = f;
            g[bit / 8] ^= 1 << (bit % 8);
            // A fresh endpoint per flip: a flipped length may leave a frame half assembled.
            let mut e = MavlinkEndpoint::new(MavlinkConfig::DEFAULT);
            for r in feed(&mut e, &g[..n], 0) {
                assert!(!matches!(r, Ok(Received::Estimate)), "bit {bit}: {r:?}");
            }
            assert!(e.pose().is_none(), "bit {bit}");
        }
        // From another component, signed, unknown incompatibility flags.
        assert!(matches!(
            send(&mut ep, 1, 42, &o, 0),
            Err(MavlinkError::NotTheAutopilot {
                system: 1,
                component: 42
            })
        ));
        let mut signed = f;
        signed[2] = IFLAG_SIGNED;
        let mut buf = [0u8; MAX_FRAME + 16];
        buf[..n].copy_from_slice(&signed[..n]);
        let r = feed(&mut ep, &buf[..n + SIGNATURE], 0);
        assert_eq!(r.len(), 1);
        assert!(matches!(
            r[0],
            Err(MavlinkError::BadCrc { .. }) | Err(MavlinkError::Signed)
        ));
        let mut flags = f;
        flags[2] = 0x04;
        assert_eq!(
            feed(&mut ep, &flags[..n], 0)[0],
            Err(MavlinkError::IncompatFlags(0x04))
        );
        // A goal for another component is ignored; a non-finite one refused.
        let g = goal_to(1, 5, [1.0, 2.0, 3.0]);
        assert!(matches!(
            send(&mut ep, 255, 190, &g, 0),
            Ok(Received::Ignored { msg_id: 84 })
        ));
        let g = goal_to(1, COMP_ID_ONBOARD_COMPUTER, [f32::NAN, 2.0, 3.0]);
        assert!(send(&mut ep, 255, 190, &g, 0).is_err());
        assert_eq!(ep.goal(), None);
        // A degenerate attitude.
        let z = odometry(1, [0.0; 3], [0.0; 4], [1.0, 0.0, 0.0]);
        assert!(matches!(
            send(&mut ep, 1, 1, &z, 0),
            Err(MavlinkError::Convert(_))
        ));
        assert!(ep.pose().is_none());
        assert!(ep.stats().rx_errors >= 4);
        // Noise and a MAVLink 1 start marker before a good frame: the frame still gets through.
        let mut stream = [0u8; 2 * MAX_FRAME];
        stream[..5].copy_from_slice(&[0x00, 0xFE, 0x09, 0x33, 0x10]);
        stream[5..5 + n].copy_from_slice(&f[..n]);
        let got = feed(&mut ep, &stream[..5 + n], 0);
        assert_eq!(got.last(), Some(&Ok(Received::Estimate)));
    }

    #[test]
    fn the_yaw_blends_velocity_and_goal_headings_as_upstream() {
        use core::f32::consts::{FRAC_PI_2, FRAC_PI_8, PI};
        let near = |a: Option<f32>, b: f32| assert!((a.unwrap() - b).abs() < 1e-6, "{a:?} {b}");
        let north = v3(2.0, 0.0, 0.0);
        near(heading(north, v3(10.0, 0.0, 0.0)), 0.0);
        // 45 degrees off: half way between; 90 or more: the goal's heading.
        near(heading(north, v3(10.0, 10.0, 0.0)), FRAC_PI_8);
        near(heading(north, v3(0.0, 10.0, 0.0)), FRAC_PI_2);
        near(heading(north, v3(-10.0, -0.001, 0.0)), -PI + 1e-4);
        // Slow: the goal's heading; at the goal: hold.
        near(heading(v3(0.1, 0.0, 0.0), v3(0.0, -5.0, 0.0)), -FRAC_PI_2);
        assert_eq!(heading(north, v3(0.3, 0.0, 0.2)), None);
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-6 && (wrap(-PI) - PI).abs() < 1e-6);
    }

    fn keyed(byte: u8) -> Signing {
        Signing {
            key: SecretKey([byte; 32]),
            link_id: 0,
            initial_timestamp: 1_000_000,
        }
    }

    /// `d` from `system`/`component`, signed with `signing` by `signer`.
    fn signed<D: MessageData>(
        signer: &mut SigningState,
        signing: &Signing,
        system: u8,
        component: u8,
        d: &D,
    ) -> ([u8; MAX_FRAME], usize) {
        let (mut f, n) = frame(system, component, d);
        let m = signer
            .sign_frame(signing, &mut f, n, D::EXTRA_CRC, 0)
            .unwrap();
        (f, m)
    }

    #[test]
    fn with_signing_only_fresh_frames_signed_with_the_key_count() {
        let key = keyed(7);
        let mut ep = MavlinkEndpoint::new(MavlinkConfig {
            signing: Some(key),
            ..MavlinkConfig::DEFAULT
        });
        let mut autopilot = SigningState::new();
        let mut gcs = SigningState::new();
        let g = goal_to(1, COMP_ID_ONBOARD_COMPUTER, [10.0, 40.0, -2.0]);
        let o = odometry(5_000_000, [10.0, 20.0, -2.0], EAST, [2.0, 0.0, 0.0]);
        // Unsigned: refused, counted, nothing changes.
        assert_eq!(
            send(&mut ep, 255, 190, &g, 0),
            Err(MavlinkError::Signature(SignatureError::Unsigned))
        );
        // Signed with another key: a spoofed goal.
        let (f, n) = signed(&mut gcs, &keyed(8), 255, 190, &g);
        assert_eq!(
            feed(&mut ep, &f[..n], 0)[0],
            Err(MavlinkError::Signature(SignatureError::BadSignature))
        );
        assert_eq!(ep.goal(), None);
        // Signed with the key: taken.
        let (f, n) = signed(&mut gcs, &key, 255, 190, &g);
        assert_eq!(feed(&mut ep, &f[..n], 0)[0], Ok(Received::Goal));
        let (e, m) = signed(&mut autopilot, &key, 1, 1, &o);
        assert_eq!(feed(&mut ep, &e[..m], 1_000)[0], Ok(Received::Estimate));
        assert!(ep.state().is_some());
        // The same estimate replayed: refused, and no new state.
        assert_eq!(
            feed(&mut ep, &e[..m], 2_000)[0],
            Err(MavlinkError::Signature(SignatureError::Replayed))
        );
        assert!(ep.state().is_none());
        let s = ep.stats();
        assert_eq!(
            (
                s.rx_frames,
                s.rx_errors,
                s.rx_unsigned,
                s.rx_bad_signature,
                s.rx_replayed
            ),
            (2, 3, 1, 1, 1)
        );
        // What the endpoint sends is signed, and verifies with the key at the autopilot.
        let mut out = [0u8; MAX_FRAME];
        let n = ep.heartbeat(true, 10_000, &mut out).unwrap();
        assert_eq!(out[2], IFLAG_SIGNED);
        let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(out);
        assert!(raw.has_valid_crc_with_extra_crc(HEARTBEAT_DATA::EXTRA_CRC));
        assert_eq!(autopilot.verify(&key, &out[..n], 0), Ok(()));
        assert!(SigningState::new().verify(&keyed(8), &out[..n], 0).is_err());
        // Without signing configured, a signed frame is refused.
        let mut plain = MavlinkEndpoint::new(MavlinkConfig::DEFAULT);
        let (e, m) = signed(&mut autopilot, &key, 1, 1, &o);
        assert_eq!(feed(&mut plain, &e[..m], 0)[0], Err(MavlinkError::Signed));
    }

    #[test]
    fn the_heartbeat_says_onboard_controller() {
        let mut ep = MavlinkEndpoint::new(MavlinkConfig::DEFAULT);
        let mut out = [0u8; MAX_FRAME];
        let n = ep.heartbeat(true, 0, &mut out).unwrap();
        let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(out);
        assert_eq!(raw.raw_bytes().len(), n);
        assert!(raw.has_valid_crc_with_extra_crc(HEARTBEAT_DATA::EXTRA_CRC));
        assert_eq!(
            (raw.system_id(), raw.component_id()),
            (1, COMP_ID_ONBOARD_COMPUTER)
        );
        let hb = HEARTBEAT_DATA::deser(MavlinkVersion::V2, raw.payload()).unwrap();
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
        assert_eq!(hb.system_status, MavState::MAV_STATE_ACTIVE);
        let n2 = ep.heartbeat(false, 0, &mut out).unwrap();
        assert_eq!(n2, n);
        assert_eq!(out[4], 1, "sequence counts up");
        assert!(ep.heartbeat(true, 0, &mut [0u8; 4]).is_none());
    }
}
