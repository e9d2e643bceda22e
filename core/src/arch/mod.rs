//! Target-specific kernels: the one module of the core where `unsafe` is allowed.
//!
//! The only `unsafe` here is `core::arch::asm!` around single register-only DSP
//! instructions ([`insn`]); each block documents why it is sound. Memory is never touched
//! from assembly: the kernels load and store through checked slices in plain Rust, after the
//! operands were validated once.
//!
//! | module | what |
//! |---|---|
//! | [`insn`] | `SMLAD`, `SXTB16`, `SXTAB16` as `asm!` on Armv7E-M, bit-exact Rust models elsewhere |
//! | [`dsp`] | CMSIS-NN-style int8 convolution (im2col to q15, 2 channels x 2 pixels) |
//!
//! [`DSP_ENABLED`] says whether the real instructions are used on this target
//! (`cfg(yopo_arm_dsp)`, set by `core/build.rs` for `thumbv7em-*` and `thumbv8m.main-*`;
//! set the environment variable `YOPO_NO_DSP` at build time to turn it off). Only then does
//! [`crate::nn::fast::conv2d`] dispatch to [`dsp::conv2d`]; elsewhere the portable kernel
//! runs and [`dsp`] is compiled with the instruction models, so the host tests check its
//! logic bit for bit against the reference.

pub mod dsp;
pub mod insn;

/// `true` where [`insn`] are the real DSP instructions and [`crate::nn::fast::conv2d`] uses
/// [`dsp::conv2d`].
pub const DSP_ENABLED: bool = cfg!(yopo_arm_dsp);

#[cfg(test)]
mod tests;
