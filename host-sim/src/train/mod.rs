//! # Training
//!
//! Trains the planner network with the report's dense, differentiable trajectory costs: the
//! network's 35 head channels are decoded (frustum-bounded waypoints, two-piece MINCO) inside
//! the autodiff graph, sampled, and scored against the simulator world's signed distance and a
//! cost-to-go to the goal. No demonstrations, no rewards.
//!
//! Data flows: [`data`] (seeded samples from the simulator, cached) and [`env`] (samples and
//! the fields the costs read: [`fmm`] goal cost-to-go) -> [`model`] (the architecture of
//! `weights/arch/*.json` as a burn module, [`qat`] fake quantization) -> [`diff`]
//! (differentiable decode and two-piece MINCO) -> [`cost`] and [`loss`] ([`objective`]) ->
//! [`trainer`] (optimizer steps, checkpoints, [`log`] and [`plot`]) -> [`calib`] (the trained
//! network measured on dataset frames for its int8 blob). The commands that drive it are
//! `yopo dataset`, `yopo train` and `yopo export` (`host-sim/src/cli/`).

pub mod calib;
pub mod cost;
pub mod data;
pub mod device;
pub mod diff;
pub mod env;
pub mod fmm;
pub mod log;
pub mod loss;
pub mod model;
pub mod objective;
pub mod plot;
pub mod qat;
pub mod trainer;
