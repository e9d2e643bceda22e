//! # Closed-loop simulator and benchmark
//!
//! A planner is judged by how it flies. This module closes the loop around any
//! [`planner::Planner`]:
//!
//! ```text
//!   world (SDF) --camera--> depth frame ----+
//!        ^                                  v
//!        |     30 Hz, + latency      planner::Planner::plan  (body frame at frame time)
//!   quad::QuadState <-- 50 Hz control::acc_command <-- active plan (world frame)
//!        600 Hz physics                 yaw::YawPolicy
//! ```
//!
//! * [`quad`]: point-mass quadrotor with thrust-vector attitude, tilt-rate and thrust limits.
//! * [`control`]: feed-forward + PD tracking of the plan's p/v/a at 50 Hz.
//! * [`yaw`]: the upstream yaw policy.
//! * [`episode`]: one flight from start to arrival, collision or timeout.
//! * [`planner`]: the interface every planner flies through.
//! * [`baseline`]: the privileged sampling planner (true SDF, the paper's costs): our ceiling.
//! * [`suite`]: the benchmark grid (maze type x seed x goal scenario x speed), in parallel.
//! * [`metrics`], [`plot`]: per-episode metrics, aggregation, top-down pictures.
//! * [`soak`]: the loop flown through the link over faulty serial lines ([`channel`]).
//! * [`autopilot`]: the loop flown over MAVLink to a simulated PX4-like autopilot.
//! * [`companion`]: the planner as a MAVLink companion of an autopilot, over UDP.
//! * [`firmware`]: the real Cortex-M7 image in QEMU as a planner (firmware in the loop).
//!
//! World frame: right-handed, z up, metres, seconds. Body frame FLU.

pub mod autopilot;
pub mod baseline;
pub mod channel;
pub mod companion;
pub mod control;
pub mod episode;
pub mod firmware;
pub mod metrics;
pub mod planner;
pub mod planners;
pub mod plot;
pub mod quad;
pub mod report;
pub mod sensing;
pub mod soak;
pub mod split;
pub mod suite;
pub mod timing;
pub mod yaw;
