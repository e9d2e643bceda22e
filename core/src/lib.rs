//! # yopo-core
//!
//! The `no_std`, heap-free firmware core of the YOPO-MINCO planner, for a Cortex-M7-class
//! co-processor beside a flight controller.
//!
//! One depth image plus the body-frame velocity, acceleration and goal go in; out come 15
//! candidate trajectories, one per homotopy anchor (a 3x5 grid of frustums over the camera's
//! field of view), each a two-piece minimum-jerk MINCO trajectory with a score and a predicted
//! safe corridor. The planner picks one and hands it to the flight controller.
//!
//! ## Data flow
//!
//! The modules follow the data, one way:
//!
//! ```text
//! frame -> preprocess -> backbone -> head -> decode -> minco -> select -> plan -> link
//! ```
//!
//! | stage | module | what it does |
//! |---|---|---|
//! | configuration | [`config`] | upstream defaults, deploy-speed scaling |
//! | anchors | [`anchor`] | the 3x5 lattice of homotopy anchors, their rotations |
//! | observation | [`observe`] | normalised state rotated into each anchor's frame (9x3x5) |
//! | decode | [`decode`] | 35 raw head channels per anchor -> [`decode::Candidate`] |
//! | MINCO | [`minco`] | two-piece minimum-jerk trajectory from a candidate |
//! | select | [`select`] | corridor admission, argmax score, braking fallback |
//! | plan | [`plan`] | what the flight controller receives |
//! | link | [`link`] | messages, frames and transports to the flight controller |
//!
//! ## Frames and units
//!
//! Everything is in the FLU body frame at plan time (x forward, y left, z up), metres,
//! seconds, radians, unless a type says otherwise.
//!
//! ## Guarantees
//!
//! * `#![no_std]`, no `alloc`: all memory is fixed at compile time or passed in by the caller.
//! * No panics reachable from the public API: `unwrap`, `expect`, `panic!` and slice indexing
//!   are denied by clippy in this crate; every input is validated and answered with a typed
//!   error.
//! * Deterministic: integer network arithmetic; float math through `libm` only, so the same
//!   inputs give the same bits on x86_64 and on thumbv7em.
#![no_std]
#![cfg_attr(
    test,
    allow(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

pub mod anchor;
// The one module where `unsafe` is allowed (single DSP instructions in `asm!`, issue 6).
#[allow(unsafe_code)]
pub mod arch;
pub mod blob;
pub mod config;
pub mod decode;
pub mod link;
pub mod minco;
pub mod nn;
pub mod observe;
pub mod plan;
pub mod planner;
pub mod preprocess;
pub mod select;
