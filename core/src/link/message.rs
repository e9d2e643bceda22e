//! The four messages of protocol version [`PROTOCOL_VERSION`](super::PROTOCOL_VERSION).
//!
//! | id | message | direction | rate |
//! |---|---|---|---|
//! | `0x01` | [`StateMsg`] | flight controller -> planner | 100 Hz (every estimator update the FC wants to share) |
//! | `0x02` | [`PlanMsg`] | planner -> flight controller | one per depth frame (about 30 Hz) |
//! | `0x03` | [`Heartbeat`] | both ways | 10 Hz |
//! | `0x04` | [`Fault`] | both ways | on each occurrence |
//!
//! Every vector is in the **FLU body frame** at the state's timestamp (x forward, y left,
//! z up; m, m/s, m/s^2). Flight controllers that keep NED or ENU world estimates build a
//! [`StateMsg`] with [`StateMsg::from_world`](super::convert).
//!
//! The payload is the postcard encoding of the message struct (varint integers, little-endian
//! `f32`, `bool` as one byte 0/1, enums as a varint variant index). Field order is part of
//! the protocol version: a new field, a reordering or a new enum variant bumps it.
use crate::memory::{Pose, Quaternion};
use crate::minco::Trajectory;
use crate::observe::State;
use crate::plan::{Guidance, Manoeuvre, Plan, PlanFlags};
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// Message identifiers (the byte after the version byte of every frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum MessageId {
    /// [`StateMsg`].
    State = 0x01,
    /// [`PlanMsg`].
    Plan = 0x02,
    /// [`Heartbeat`].
    Heartbeat = 0x03,
    /// [`Fault`].
    Fault = 0x04,
}

impl MessageId {
    /// The id of a message id byte, `None` for an unknown one.
    pub const fn from_byte(b: u8) -> Option<MessageId> {
        match b {
            0x01 => Some(MessageId::State),
            0x02 => Some(MessageId::Plan),
            0x03 => Some(MessageId::Heartbeat),
            0x04 => Some(MessageId::Fault),
            _ => None,
        }
    }

    /// Largest postcard payload of this message (bytes), from `MaxSize`.
    pub const fn max_payload(self) -> usize {
        match self {
            MessageId::State => StateMsg::POSTCARD_MAX_SIZE,
            MessageId::Plan => PlanMsg::POSTCARD_MAX_SIZE,
            MessageId::Heartbeat => Heartbeat::POSTCARD_MAX_SIZE,
            MessageId::Fault => Fault::POSTCARD_MAX_SIZE,
        }
    }
}

/// The vehicle state the planner plans from: flight controller -> planner.
///
/// Vectors in the FLU body frame at `timestamp_us` (x forward, y left, z up).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct StateMsg {
    /// Sequence number of the sender, +1 per state (wrapping).
    pub seq: u32,
    /// Flight-controller clock at which the state was valid (µs, monotonic). A plan made from
    /// this state has its `t = 0` here.
    pub timestamp_us: u64,
    /// Velocity (m/s), FLU body frame.
    pub vel: [f32; 3],
    /// Kinematic acceleration, gravity removed (m/s^2), FLU body frame; upstream feeds the
    /// last commanded acceleration.
    pub acc: [f32; 3],
    /// Goal position relative to the vehicle (m), FLU body frame.
    pub goal: [f32; 3],
    /// The estimate's pose at `timestamp_us`, for the planner's obstacle memory
    /// ([`crate::memory`]); `None` when the flight controller shares none (the planner then
    /// plans without the memory).
    pub pose: Option<PoseMsg>,
}

impl StateMsg {
    /// The planner's state input.
    pub fn state(&self) -> State {
        State {
            vel: self.vel,
            acc: self.acc,
            goal: self.goal,
        }
    }

    /// The obstacle memory's pose of this state, when it carries one.
    pub fn pose(&self) -> Option<Pose> {
        self.pose.map(|p| p.pose())
    }

    /// Whether every field is finite (the pose too, when there is one).
    pub fn is_finite(&self) -> bool {
        let pose = self
            .pose
            .is_none_or(|p| p.position.iter().chain(&p.attitude).all(|v| v.is_finite()));
        pose && self
            .vel
            .iter()
            .chain(&self.acc)
            .chain(&self.goal)
            .all(|v| v.is_finite())
    }
}

/// Where the vehicle is: position and attitude in the flight controller's local world frame
/// (any right-handed frame fixed to the ground, e.g. local NED or ENU; only its consistency
/// from state to state matters). [`StateMsg::from_world`](super::convert) fills it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct PoseMsg {
    /// Position (m), world frame.
    pub position: [f32; 3],
    /// Attitude quaternion `[w, x, y, z]` rotating FLU body vectors into the world frame; any
    /// non-zero norm (the planner normalises it, and refuses a degenerate one).
    pub attitude: [f32; 4],
}

impl PoseMsg {
    /// The obstacle memory's pose.
    pub fn pose(&self) -> Pose {
        let [w, x, y, z] = self.attitude;
        Pose {
            position: self.position,
            attitude: Quaternion::new(w, x, y, z),
        }
    }
}

impl From<Pose> for PoseMsg {
    /// The link's pose of an obstacle-memory pose (the inverse of [`PoseMsg::pose`]).
    fn from(p: Pose) -> Self {
        PoseMsg {
            position: p.position,
            attitude: p.attitude.to_array(),
        }
    }
}

/// Bit positions of [`PlanFlags`] in [`PlanMsg::flags`]; bit 7 is reserved (zero).
pub mod flag_bits {
    /// `braking`.
    pub const BRAKING: u8 = 1 << 0;
    /// `all_invalid`.
    pub const ALL_INVALID: u8 = 1 << 1;
    /// `degraded_input`.
    pub const DEGRADED_INPUT: u8 = 1 << 2;
    /// `state_invalid`.
    pub const STATE_INVALID: u8 = 1 << 3;
    /// `solve_failed`.
    pub const SOLVE_FAILED: u8 = 1 << 4;
    /// `continuity`.
    pub const CONTINUITY: u8 = 1 << 5;
    /// `invalid_config`.
    pub const INVALID_CONFIG: u8 = 1 << 6;
    /// Bits a sender of this version never sets; a frame with any of them is refused.
    pub const RESERVED: u8 = 1 << 7;
}

/// Packs plan flags into their wire byte.
pub const fn flags_to_byte(f: &PlanFlags) -> u8 {
    use flag_bits::*;
    (f.braking as u8 * BRAKING)
        | (f.all_invalid as u8 * ALL_INVALID)
        | (f.degraded_input as u8 * DEGRADED_INPUT)
        | (f.state_invalid as u8 * STATE_INVALID)
        | (f.solve_failed as u8 * SOLVE_FAILED)
        | (f.continuity as u8 * CONTINUITY)
        | (f.invalid_config as u8 * INVALID_CONFIG)
}

/// Unpacks the wire byte of plan flags (reserved bits ignored).
pub const fn flags_from_byte(b: u8) -> PlanFlags {
    use flag_bits::*;
    PlanFlags {
        braking: b & BRAKING != 0,
        all_invalid: b & ALL_INVALID != 0,
        degraded_input: b & DEGRADED_INPUT != 0,
        state_invalid: b & STATE_INVALID != 0,
        solve_failed: b & SOLVE_FAILED != 0,
        continuity: b & CONTINUITY != 0,
        invalid_config: b & INVALID_CONFIG != 0,
    }
}

/// One plan: planner -> flight controller.
///
/// The trajectory is in the FLU body frame of the state it was planned from (`state_seq`),
/// with `t = 0` at that state's `state_timestamp_us`: the flight controller transforms it
/// with the pose it had then and samples it at `t = now - state_timestamp_us`
/// ([`PlanMsg::plan`] then [`Plan::sample`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct PlanMsg {
    /// Sequence number of the planner, +1 per plan (wrapping).
    pub seq: u32,
    /// `seq` of the state the plan was made from.
    pub state_seq: u32,
    /// `timestamp_us` of that state: the plan's `t = 0` on the flight-controller clock.
    pub state_timestamp_us: u64,
    /// Image index of the chosen anchor, or [`crate::plan::NO_ANCHOR`].
    pub anchor: u8,
    /// [`PlanFlags`] as bits ([`flag_bits`]).
    pub flags: u8,
    /// Score of the chosen candidate.
    pub score: f32,
    /// Piece durations `[T0, T1]` (s).
    pub durations: [f32; 2],
    /// Bernstein control points `[piece][axis][i]` (m), FLU body frame at plan time.
    pub control: [[[f32; 6]; 3]; 2],
    /// What to do beyond tracking the trajectory ([`Guidance::manoeuvre`]).
    pub manoeuvre: Manoeuvre,
    /// Heading to turn to for `scan` and `detour` (rad about body z at plan time, FLU,
    /// positive left; [`Guidance::yaw`]).
    pub yaw: f32,
}

impl PlanMsg {
    /// The message of `plan`, made from `state`.
    pub fn from_plan(seq: u32, state: &StateMsg, plan: &Plan) -> PlanMsg {
        PlanMsg {
            seq,
            state_seq: state.seq,
            state_timestamp_us: state.timestamp_us,
            anchor: plan.anchor,
            flags: flags_to_byte(&plan.flags),
            score: plan.score,
            durations: plan.trajectory.durations,
            control: plan.trajectory.control,
            manoeuvre: plan.guidance.manoeuvre,
            yaw: plan.guidance.yaw,
        }
    }

    /// Time since the plan's `t = 0` at flight-controller clock `now_us` (s; 0 before it).
    pub fn age_s(&self, now_us: u64) -> f32 {
        now_us.saturating_sub(self.state_timestamp_us) as f32 * 1e-6
    }

    /// Whether the plan still covers `now_us`: its age is within its duration (a stale plan
    /// is no longer a trajectory to track; fall back to the flight controller's failsafe).
    pub fn is_current(&self, now_us: u64) -> bool {
        self.age_s(now_us) <= self.durations[0] + self.durations[1]
    }

    /// The plan, bit for bit as the planner made it.
    pub fn plan(&self) -> Plan {
        Plan {
            anchor: self.anchor,
            trajectory: Trajectory {
                control: self.control,
                durations: self.durations,
            },
            score: self.score,
            flags: flags_from_byte(self.flags),
            guidance: Guidance {
                manoeuvre: self.manoeuvre,
                yaw: self.yaw,
            },
        }
    }
}

/// Which end of the link a heartbeat comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum Role {
    /// The flight controller.
    #[default]
    FlightController,
    /// The planner co-processor.
    Planner,
}

/// What the sender of a heartbeat can do right now.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum Health {
    /// Booting or not configured (planner: no valid model yet); send nothing to act on.
    #[default]
    Starting,
    /// Working normally.
    Ok,
    /// Working, but its output is degraded (planner: depth frames degraded or late, states
    /// late); the last [`Fault`] says why.
    Degraded,
    /// Not working; the last [`Fault`] says why. A flight controller stops using plans.
    Failed,
}

/// Liveness and link health: both ways, 10 Hz.
///
/// A flight controller that has not received a planner heartbeat for 3 periods (300 ms) treats
/// the planner as lost (its own failsafe: hold or brake); a planner that has not received a
/// state for 50 ms flags its plans and reports [`FaultCode::StateTimeout`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct Heartbeat {
    /// Sequence number of the sender's heartbeats (wrapping).
    pub seq: u32,
    /// Sender.
    pub role: Role,
    /// Sender's health.
    pub health: Health,
    /// Time since the sender booted (ms, wrapping).
    pub uptime_ms: u32,
    /// Frames the sender accepted since boot (wrapping).
    pub rx_frames: u32,
    /// Frames the sender rejected since boot (bad CRC, framing, version...; wrapping).
    pub rx_errors: u32,
}

impl Heartbeat {
    /// The heartbeat numbered `seq` of `role`, saying `health`, its uptime (ms) and what its
    /// receiver has accepted and refused.
    pub const fn new(
        seq: u32,
        role: Role,
        health: Health,
        uptime_ms: u32,
        stats: super::LinkStats,
    ) -> Heartbeat {
        Heartbeat {
            seq,
            role,
            health,
            uptime_ms,
            rx_frames: stats.rx_frames,
            rx_errors: stats.rx_errors,
        }
    }
}

/// Why a [`Fault`] was sent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum FaultCode {
    /// Unspecified.
    #[default]
    Other,
    /// No state for longer than the timeout; `detail`: age of the last state (ms).
    StateTimeout,
    /// A state was not finite; `detail`: its `seq`.
    StateInvalid,
    /// No depth frame for longer than the timeout; `detail`: age of the last frame (ms).
    DepthTimeout,
    /// A depth frame was refused by preprocessing; `detail`: frame counter.
    DepthRejected,
    /// The model is not fit to fly; `detail`: 0 the blob did not validate, 1 the boot
    /// self-test failed ([`crate::self_test`]).
    ModelInvalid,
    /// The planner returned an error; `detail`: the state's `seq`.
    PlannerError,
    /// Received frames are being rejected; `detail`: rejected frames since the last report.
    LinkErrors,
    /// An inference took longer than the planner's budget; `detail`: its length (µs).
    InferenceOverrun,
    /// The dead-end recovery found no way on and hovers ([`crate::recovery`]); `detail`:
    /// how long it searched (ms).
    NoWayOn,
}

/// A fault event: both ways, on each occurrence (a sender may rate-limit repeats to its
/// heartbeat rate). The current condition is the heartbeat's [`Health`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct Fault {
    /// Sequence number of the sender's faults (wrapping).
    pub seq: u32,
    /// What happened.
    pub code: FaultCode,
    /// Code-specific detail (see [`FaultCode`]).
    pub detail: u32,
    /// Sender's clock at the event (µs).
    pub timestamp_us: u64,
}

/// Any message of the protocol.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    /// Vehicle state, flight controller -> planner.
    State(StateMsg),
    /// Plan, planner -> flight controller.
    Plan(PlanMsg),
    /// Liveness, both ways.
    Heartbeat(Heartbeat),
    /// Fault event, both ways.
    Fault(Fault),
}

impl Message {
    /// The message's id byte.
    pub const fn id(&self) -> MessageId {
        match self {
            Message::State(_) => MessageId::State,
            Message::Plan(_) => MessageId::Plan,
            Message::Heartbeat(_) => MessageId::Heartbeat,
            Message::Fault(_) => MessageId::Fault,
        }
    }
}

impl From<StateMsg> for Message {
    fn from(m: StateMsg) -> Self {
        Message::State(m)
    }
}
impl From<PlanMsg> for Message {
    fn from(m: PlanMsg) -> Self {
        Message::Plan(m)
    }
}
impl From<Heartbeat> for Message {
    fn from(m: Heartbeat) -> Self {
        Message::Heartbeat(m)
    }
}
impl From<Fault> for Message {
    fn from(m: Fault) -> Self {
        Message::Fault(m)
    }
}
