//! # Training (issue 5)
//!
//! Trains the planner network with the report's dense, differentiable trajectory costs: the
//! network's 35 head channels are decoded (frustum-bounded waypoints, two-piece MINCO) inside
//! the autodiff graph, sampled, and scored against the simulator world's signed distance and a
//! cost-to-go to the goal. No demonstrations, no rewards.
//!
//! Data flows: [`env`] (samples and the fields the costs read) -> model (the architecture of
//! `weights/arch/*.json` as a burn module) -> differentiable decode and MINCO -> costs and
//! losses -> optimizer step -> checkpoint -> export (safetensors the float reference loads).

pub mod cli;
pub mod cost;
pub mod data;
pub mod diff;
pub mod env;
pub mod fmm;
pub mod loss;
pub mod model;
pub mod plot;
pub mod qat;
pub mod trainer;
