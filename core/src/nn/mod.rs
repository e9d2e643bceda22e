//! The int8 inference engine: graph format, requantization, kernels, arena planning.
//!
//! # The int8 scheme (TFLite's, with single rounding)
//!
//! A real tensor value is `real = (q - zp) * scale`.
//!
//! * **Activations**: int8 in `[-128, 127]`, one `scale` and `zero_point` per tensor
//!   (asymmetric), HWC layout. Padding uses the input zero point, i.e. real 0.
//! * **Weights**: int8 in `[-127, 127]`, symmetric (zero point 0), one scale `s_w[c]` per
//!   output channel, OHWI layout.
//! * **Bias**: int32 at the accumulator scale `s_in * s_w[c]`, zero point 0.
//!
//! A convolution output is then, per output channel `c`,
//!
//! ```text
//! acc = bias[c] + sum (x - zp_in) * w[c, ..]                  // exact, i32
//! y   = clamp(requantize(acc, M[c], shift[c]) + zp_out, act_min, act_max)
//! ```
//!
//! where `M[c] * 2^(shift[c] - 31) ~= s_in * s_w[c] / s_out` and [`requantize`] is the
//! single-rounding `(acc * M + 2^(30 - shift)) >> (31 - shift)` (round half up). A fused ReLU
//! is the clamp `act_min = zp_out`.
//!
//! # The observation map keeps its own scale
//!
//! Upstream concatenates the 9-channel observation map (normalised velocity, acceleration,
//! goal, values in about `[-1, 1]`) with the 64 image-feature channels before the head. A
//! plain int8 concat would force both onto one scale, the features' range, and quantize the
//! observation about 5.6x too coarsely. Here the first head
//! convolution is *split*: the features are its main input, the observation map a
//! [`graph::SideInput`] at its own scale, with its own weights. Both accumulators are summed
//! after scaling by their own multipliers and one shared shift, with one rounding
//! ([`requantize::requantize_pair`]). This is exactly the concat convolution in real
//! arithmetic, without the concat's precision loss.
//!
//! # Modules
//!
//! | module | what |
//! |---|---|
//! | [`graph`] | the versioned op list and its validation |
//! | [`requantize`] | fixed-point multiplier arithmetic |
//! | [`reference`](mod@reference) | plain scalar kernels (the definition) |
//! | [`fast`] | blocked portable kernels, bit-exact with `reference` |
//! | [`arena`] | tensor lifetime planning |
//! | [`exec`] | the executor over the caller's arena |
//! | [`synth`] | a seeded synthetic model with the full contract, for tests and benchmarks |
//!
//! [`requantize`]: requantize::requantize

pub mod arena;
pub mod exec;
pub mod fast;
pub mod graph;
pub mod reference;
pub mod requantize;
pub mod synth;

#[cfg(test)]
mod tests;
