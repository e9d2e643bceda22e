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
//! [`planner::Planner::plan`] runs one step in this order (the [`planner::Stage`] hooks of
//! [`planner::Planner::plan_staged`] mark the three stages):
//!
//! ```text
//! frame -> preprocess -> observe -> nn (backbone, head) -> decode -> select -> minco -> plan -> recovery
//! ```
//!
//! ```text
//! [Preprocess] DepthFrame --preprocess--> i8 96x160 depth --> nn: backbone --+
//! [Backbone]   State --observe--> 3x5x9 observation map ----> nn: head <-----+
//!                                                                 |
//!                                                        f32 3x5x35 head output
//!                                                                 v
//! [Decode]     decode (15 candidates) -> select (one) -> minco (the chosen one) -> Plan
//! ```
//!
//! 1. **Preprocess** ([`preprocess`]): the depth frame is resampled, validated, normalised,
//!    quantized to the model's input scale and hole-filled into the first
//!    [`planner::DEPTH_BYTES`] of the caller's arena; too many invalid pixels set
//!    `degraded_input`.
//! 2. **Backbone** ([`observe`], [`nn`] via [`blob::Model::run`]): the state is turned into
//!    the 3x5x9 observation map (checked and normalised, rotated into each anchor's frame),
//!    *then* the one int8 graph runs: the backbone on the depth image and the head, whose
//!    first convolution takes the observation map as a side input at its own scale; the
//!    3x5x35 head output is dequantized to `f32`.
//! 3. **Decode** ([`plan::plan_from_head`]): all 15 cells are decoded into candidates
//!    ([`decode`]), one is selected ([`select`]: corridor admission, argmax score, braking
//!    fallback, top-k continuity against the previous plan), and only then is the two-piece
//!    MINCO trajectory of the chosen candidate solved ([`minco`], in
//!    [`plan::plan_from_selection`]); with no candidate, an invalid state or configuration or
//!    a failed solve, a stop trajectory is planned instead. The result is the [`plan::Plan`],
//!    which the planner also keeps for the next step's continuity.
//!
//!    With an obstacle memory ([`memory`], optional,
//!    [`planner::Planner::plan_remembering`]), the preprocessed frame is also remembered in the
//!    flight controller's odometry frame, and a chosen trajectory that passes a remembered
//!    obstacle now outside the view is refused for the next admitted candidate
//!    ([`plan::plan_with_veto`]).
//!
//! 4. **Recovery** ([`recovery`], optional, run by the caller around the planner): the state's
//!    goal is steered before planning, and the plan is passed through the recovery after it,
//!    which turns a dead end (no admitted candidate for a while) into a scan in place, a
//!    detour along the obstacle, or a clean give-up, and sets the plan's
//!    [`plan::Guidance`] (manoeuvre and heading) for the flight controller.
//!
//! The planner never touches the link: the firmware reads the state from a
//! [`link::StateMsg`] (and the memory's pose from [`link::StateMsg::pose`], when the flight
//! controller sends one) and sends the plan as [`link::PlanMsg::from_plan`] over its
//! transport.
//!
//! ## Modules
//!
//! Every module of the crate, nested ones under their parent:
//!
//! | module | what it holds |
//! |---|---|
//! | [`anchor`] | the 3x5 lattice of homotopy anchors, their angles and rotations |
//! | [`arch`] | target-specific kernels; the only module where `unsafe` (inline assembly) is allowed |
//! | [`arch::insn`] | `SMLAD`, `SXTB16`, `SXTAB16`: one register-only `asm!` each on Armv7E-M, Rust models elsewhere |
//! | [`arch::insn::emulated`] | the bit-exact Rust models of those instructions |
//! | `arch::insn::dsp_asm` | (private, DSP targets only) the `asm!` versions |
//! | [`arch::dsp`] | CMSIS-NN-style int8 convolution; its two `asm!` loops load from and store to checked slices |
//! | `arch::tests` | (tests only) the DSP kernel against the reference kernel, byte for byte |
//! | [`blob`] | the weights blob: validated zero-copy [`blob::Model`], blob writer, model builder |
//! | [`camera`] | the depth camera (intrinsics, depth unit, pitch) and its [`camera::Reprojection`] into the network's camera |
//! | [`config`] | [`config::PlannerConfig`]: upstream defaults, deploy-speed scaling, validation; contract sizes |
//! | [`decode`] | 35 raw head channels per anchor -> [`decode::Candidate`] |
//! | [`link`] | the flight-controller link: versions, sizes, [`link::LinkError`] |
//! | [`memory`] | the obstacle memory: recent depth points in the odometry frame, the veto of trajectories through them |
//! | [`link::message`] | the four messages (state, plan, heartbeat, fault) and the plan-flag bits |
//! | [`link::message::flag_bits`] | the wire bit of each [`plan::PlanFlags`] flag |
//! | [`link::frame`] | framing (version, id, postcard, CRC-32C, COBS) and the streaming decoder |
//! | [`link::uart`] | the link over an `embedded-io` byte stream (UART, USB CDC, TCP) |
//! | [`link::spi`] | the link over SPI: controller (flight controller) and peripheral (co-processor) ends |
//! | [`link::convert`] | NED/ENU world estimates and attitude to the FLU body [`link::StateMsg`] |
//! | [`link::watch`] | watchdogs: stale, backwards or jumping states ([`link::watch::StateWatch`]), a peer's lost heartbeats |
//! | `link::tests` | (tests only) round trips, corruption, resynchronisation, random streams |
//! | [`minco`] | two-piece minimum-jerk MINCO trajectories: solve, sample, bounds, re-timing |
//! | [`nn`] | the int8 inference engine |
//! | [`nn::graph`] | the versioned op list and its validation |
//! | [`nn::requantize`] | fixed-point multipliers, TFLite single rounding |
//! | [`nn::reference`] | plain scalar kernels, the definition of the arithmetic |
//! | [`nn::fast`] | blocked portable kernels, bit-exact with the reference |
//! | [`nn::arena`] | tensor lifetimes and their placement in the caller's arena |
//! | [`nn::exec`] | the executor: quantize the observation, run the ops, dequantize the head |
//! | [`nn::synth`] | a seeded synthetic model with the full contract, for tests and benchmarks |
//! | `nn::tests` | (tests only) fast against reference kernels, the executor, hostile blobs |
//! | [`observe`] | the state normalised and rotated into each anchor's frame (3x5x9) |
//! | [`plan`] | [`plan::Plan`], [`plan::PlanFlags`] and [`plan::Guidance`]: decode, select, MINCO of the chosen candidate |
//! | [`planner`] | [`planner::Planner`]: frame and state in, plan out, in one caller-owned arena |
//! | [`preprocess`] | a raw depth frame to the network's 96x160 input |
//! | [`recovery`] | the dead-end recovery around the planner: stall, scan, detour, give-up, in a fixed-size bearing memory |
//! | [`select`] | corridor admission, argmax score, braking fallback, top-k continuity |
//! | [`self_test`] | the boot self-test: a known input through the network against the blob's known answer |
//! | `error_messages` | (tests only) every error variant prints a readable sentence |
//!
//! Most modules also have an inline `#[cfg(test)] mod tests` with their unit tests.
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
// The one module where `unsafe` is allowed: inline assembly of the DSP instructions and of
// the convolution's load/store loops (see its module docs).
#[allow(unsafe_code)]
pub mod arch;
pub mod blob;
pub mod camera;
pub mod config;
pub mod decode;
pub mod link;
pub mod memory;
pub mod minco;
pub mod nn;
pub mod observe;
pub mod plan;
pub mod planner;
pub mod preprocess;
pub mod recovery;
pub mod select;
pub mod self_test;

#[cfg(test)]
mod error_messages;
