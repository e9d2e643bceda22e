//! The interface every planner flies through.
//!
//! Once per depth frame the simulator hands a [`PlannerInput`] to [`Planner::plan`] and gets a
//! [`Plan`] (`yopo_core::plan::Plan`, what the firmware hands the flight controller) back: a trajectory in the **body frame at frame time** (FLU, origin at the drone,
//! `t = 0` at the frame), the anchor it came from, a score and flags. The simulator converts it
//! to the world frame with the pose at frame time and makes it active after the configured
//! latency. How the simulator treats the plan's flags (as the upstream controller does):
//!
//! * no braking flag: fly the trajectory;
//! * `braking` alone (a valid candidate whose corridor was not admitted): keep flying the
//!   previous plan (upstream republishes the last command), unless there is none;
//! * `braking` with `all_invalid`, `state_invalid`, `solve_failed` or `invalid_config`: fly
//!   the plan's stop trajectory.
//!
//! What a deployable planner may use: the depth frame and the body-frame velocity,
//! acceleration and goal (exactly what the firmware sees), and its previous plan. The pose and
//! the world are in the input too, marked *privileged*: only the [`super::baseline`] reads
//! them (it is the ceiling, not a deployable planner).

use crate::world::camera::RawDepth;
use crate::world::World;
use glam::{Quat, Vec3};
pub use yopo_core::plan::{Plan, PlanFlags, NO_ANCHOR};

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
    /// The raw depth frame of the camera (16UC1 and 32FC1), when the planner asked for one
    /// ([`Planner::needs_depth`]).
    pub depth: Option<&'a RawDepth>,
    /// The previous plan of this episode, if any.
    pub previous: Option<&'a Plan>,
    /// The flight controller's estimate of the pose at the state's time (odometry frame):
    /// what an obstacle memory is kept in.
    pub estimate: Pose,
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
    /// Instructions the last plan cost on the planner's own processor, when it counts them
    /// (the firmware image in QEMU): a co-processor timing model then makes that plan active
    /// after them instead of its fixed budget.
    fn instructions(&self) -> Option<u64> {
        None
    }
    /// Instructions the last plan cost beyond the timing model's per-plan figure (the
    /// obstacle memory's work, [`super::timing::MemoryCost`]); 0 without.
    fn extra_instructions(&self) -> u64 {
        0
    }
}
