//! The interface every planner flies through.
//!
//! Once per depth frame the simulator hands a [`PlannerInput`] to [`Planner::plan`] and gets a
//! [`Plan`] back: a trajectory in the **body frame at frame time** (FLU, origin at the drone,
//! `t = 0` at the frame), the anchor it came from, a score and flags. The simulator converts it
//! to the world frame with the pose at frame time and makes it active after the configured
//! latency.
//!
//! What a deployable planner may use: the depth frame and the body-frame velocity,
//! acceleration and goal (exactly what the firmware sees), and its previous plan. The pose and
//! the world are in the input too, marked *privileged*: only the [`super::baseline`] reads
//! them (it is the ceiling, not a deployable planner).

use crate::world::World;
use glam::{Quat, Vec3};
use yopo_core::minco::Trajectory;

/// Flags of a plan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlanFlags {
    /// No candidate could be admitted: bring the drone to rest.
    pub braking: bool,
    /// The input frame was degraded (too many invalid pixels).
    pub degraded_input: bool,
}

/// What the flight controller receives (mirrors `yopo_core::plan::Plan`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// Index `k = r*5 + c` (image order) of the chosen anchor.
    pub anchor: u8,
    /// The trajectory, body frame at frame time.
    pub trajectory: Trajectory,
    /// Score of the chosen candidate (higher is better).
    pub score: f32,
    /// Flags.
    pub flags: PlanFlags,
}

/// Pose of the drone at frame time (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Position (m).
    pub position: Vec3,
    /// Attitude, body FLU -> world.
    pub attitude: Quat,
}

/// Everything a planner gets for one frame.
pub struct PlannerInput<'a> {
    /// Frame time since the start of the episode (s).
    pub time: f32,
    /// Velocity, body frame at frame time (m/s).
    pub vel: [f32; 3],
    /// Last commanded acceleration, body frame at frame time (m/s^2).
    pub acc: [f32; 3],
    /// Goal relative to the drone, body frame at frame time (m), unclipped.
    pub goal: [f32; 3],
    /// The depth frame of the camera, when the planner asked for one
    /// ([`Planner::needs_depth`]). Metres, row-major `width x height`.
    pub depth: Option<&'a [f32]>,
    /// The previous plan of this episode, if any.
    pub previous: Option<&'a Plan>,
    /// Privileged: the pose at frame time.
    pub pose: Pose,
    /// Privileged: the world.
    pub world: &'a World,
}

/// A planner the simulator can fly.
pub trait Planner: Send {
    /// Short name for tables (`baseline`, `int8`, `float`).
    fn name(&self) -> &str;
    /// Whether [`PlannerInput::depth`] must be rendered (the baseline does not need it).
    fn needs_depth(&self) -> bool;
    /// Forgets any state of the previous episode.
    fn reset(&mut self) {}
    /// Plans from one frame.
    fn plan(&mut self, input: &PlannerInput<'_>) -> Plan;
}
