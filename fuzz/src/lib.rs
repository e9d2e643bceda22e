//! Fuzz harness of `yopo-core`: one module per decoder, each with the byte layout its fuzz
//! target reads and a `check(data)` that runs the decoder and asserts its invariants.
//!
//! | target | what the bytes are | invariants (besides "no panic") |
//! |---|---|---|
//! | [`blob`] | a weights blob (also re-checksummed, so mutations reach the header parser) | a validated blob re-encodes to an equal model; it runs with its stated arena, reference and fast kernels agree bit for bit, outputs finite; a short arena is a typed error |
//! | [`link`] | wire bytes, one frame, and a raw frame to checksum and COBS-encode | an accepted frame re-encodes to the very bytes received; the streaming decoder agrees with one-shot decoding |
//! | [`mavlink`] | MAVLink bytes from the autopilot, or records the harness frames with a right checksum and signature | one verdict per frame, counters add up; a refused frame changes nothing; with signing on only frames signed with the key are taken; estimates, states and setpoints finite |
//! | [`head`] | configuration, state and 525 raw head values (any `f32`: NaN, infinities, subnormals) | candidates finite, inner waypoints inside their frustum, the selection rule or the braking flag, plans finite and starting at the state |
//! | [`preprocess`] | frame geometry, encoding, byte order, configuration and pixels | supported frames are accepted, others refused with the right error; int8 equals the quantized float path; statistics consistent |
//! | [`planner`] | a frame and a state for the shipped model | the plan equals decoding its own head output; deterministic; the [`head`] invariants |
//! | [`memory`] | a memory configuration, a quantization and a stream of clock steps, poses, depth images and trajectories | bad poses refused with nothing changed; at most 60 points a frame, the ring and the gathered list within their capacities; an empty list clears everything; deterministic |
//! | [`recovery`] | a recovery configuration and a stream of clock steps, states and admission masks | tracking passes plans through; scans and give-ups are braking stops; a detour's heading keeps the steered goal or the motion in view; steering keeps the goal's distance |
//!
//! Every check is a plain function, so the committed corpora (`fuzz/corpus/<target>/`) also run
//! as ordinary tests on stable (`tests/tests/fuzz_corpora.rs`); the fuzz targets in
//! `fuzz_targets/` only call them. A check panics exactly when an invariant is broken.
#![forbid(unsafe_code)]

pub mod blob;
pub mod bytes;
pub mod head;
pub mod invariants;
pub mod link;
#[cfg(feature = "mavlink")]
pub mod mavlink;
pub mod memory;
pub mod planner;
pub mod preprocess;
pub mod recovery;

/// A target's check: runs the decoder on fuzz input, panics when an invariant breaks.
pub type Check = fn(&[u8]);

/// The fuzz targets, by name (`cargo fuzz run <name>`), with their checks (`mavlink` with the
/// cargo feature of that name).
pub const TARGETS: &[(&str, Check)] = &[
    ("blob", blob::check),
    ("link", link::check),
    #[cfg(feature = "mavlink")]
    ("mavlink", mavlink::check),
    ("head", head::check),
    ("preprocess", preprocess::check),
    ("planner", planner::check),
    ("recovery", recovery::check),
    ("memory", memory::check),
];
