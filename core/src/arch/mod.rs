//! Target-specific kernels: the one module of the core where `unsafe` is allowed.
//!
//! On Arm the `unsafe` is `core::arch::asm!`, in two kinds of blocks, plus one cast on every
//! target; each documents why it is sound in its `SAFETY` comment:
//!
//! * [`insn`]: one DSP instruction per block (`SMLAD`, `SXTB16`, `SXTAB16`), register
//!   operands only. These blocks do not access memory or the stack and are declared
//!   `pure, nomem, nostack`.
//! * [`dsp`] and [`stem`]: loops that **do access memory** through raw pointers taken from
//!   slices. The multiply-accumulate loops of four (or three) output pixels *load* the
//!   weights (`LDR`) and the im2col buffer (`LDRD`) and write only registers (`readonly,
//!   nostack`). The all-channel blocks (`pack_channels_asm` in both modules) run every output
//!   channel of a four-pixel run: they load the weights, the buffer or the ring of widened
//!   rows (immediate offsets from one pointer) and each channel's requantization entry,
//!   *store* one packed word per channel into a caller's buffer, and (in [`dsp`]) keep their
//!   loop state in 16 bytes of stack that they pop before they end. The split convolution's
//!   side pass (`side_offsets_asm`) loads the side buffer and weights and *stores* each
//!   channel's four offsets into its record. The widening loops *load* four int8 inputs per
//!   group (`LDR`) and *store* the two widened q15 words into the im2col buffer (`STRD`,
//!   `nostack`). All run only after the slice lengths were checked against their loop counts
//!   right before the block, so every load and store stays inside those slices; everything
//!   else in the kernels (im2col of other channel counts, the depth tail, runs of one or two
//!   pixels, other requantizations, the transposed store of the packed words) is plain Rust
//!   on checked slices.
//! * `init_prefix` (all targets): the kernels' stack buffers are `MaybeUninit` arrays sized
//!   for the largest layer; it initializes the prefix a layer uses and casts that prefix to
//!   a slice of `T` (same layout).
//!
//! | module | what |
//! |---|---|
//! | [`insn`] | `SMLAD`, `SXTB16`, `SXTAB16` as register-only `asm!` on Armv7E-M, bit-exact Rust models elsewhere |
//! | [`dsp`] | CMSIS-NN-style int8 convolution: im2col to q15 (whole kernel rows for windows inside the input), one output channel x four pixels per step, every channel of a run with its requantization in one `asm!` block, `asm!` load/store loops |
//! | [`stem`] | single-input-channel convolution (the depth stem) without im2col: input rows widened once into q15 pairs, shared by overlapping windows; one `asm!` block for every channel of a run of 5 x 5 stride-2 kernels, safe Rust around [`insn::smlad`] otherwise |
//! | `x86` (x86_64 only) | AVX2 int8 convolution and residual add for hosts, chosen at run time by CPUID: im2col to i16, `vpmaddwd`, two output channels x four pixels per step, vector requantization; the add's tables gathered eight at a time |
//!
//! On x86_64 the `unsafe` is in `x86`: calls of its `#[target_feature(enable = "avx2")]`
//! functions after AVX2 was detected, unaligned vector loads and stores from and to
//! fixed-size arrays of exactly the vector's size, and gathers from 256-entry tables with
//! byte indices.
//!
//! [`DSP_ENABLED`] says whether the real instructions are used on this target
//! (`cfg(yopo_arm_dsp)`, set by `core/build.rs` for `thumbv7em-*` and `thumbv8m.main-*`;
//! set the environment variable `YOPO_NO_DSP` at build time to turn it off). Only then does
//! [`crate::nn::fast::conv2d`] dispatch to [`stem::conv2d`] and [`dsp::conv2d`]; elsewhere
//! the portable kernel runs and both are compiled with the instruction models, so the host
//! tests check their logic bit for bit against the reference.

/// The `asm!` text of the Arm kernels' fused blocks, shared by [`dsp`] and [`stem`].
///
/// `requant4_tail!(rq, m, sz, lo, hi)` requantizes the four accumulators `{a0}`..`{a3}` of
/// one channel into four int8 bytes packed in `{a0}`: register `rq` (operand text such as
/// `"{xp}"` or `"r0"`) points to the channel's
/// [`crate::nn::requantize::Rescale`] (whose offset carries the bias, the rounding and the
/// output zero point), `m`, `sz`, `lo`, `hi` are scratch registers of the block. Per pixel:
/// `LDRD` of the offset, `SMLAL`, `ASR` by the shift word, `SSAT #8` (the full int8 clamp),
/// `BFI` (19 instructions for the four, after one `LDRD` of the multiplier and shift word).
/// Its Rust model is [`crate::nn::requantize::Rescale::packed4`].
// (rustfmt would put every piece of these `concat!`s on its own line.)
#[cfg(yopo_arm_dsp)]
#[rustfmt::skip]
macro_rules! requant4_tail {
    ($rq:literal, $m:literal, $sz:literal, $lo:literal, $hi:literal) => {
        requant4_tail_at!($rq, $m, $sz, $lo, $hi, "#8", "#0", "#0", "#0", "#0")
    };
}

/// [`requant4_tail!`] with the multiplier and shift word at offset `$moff` of `{rq}` and each
/// pixel's 64-bit offset at its own offset `$o0`..`$o3` (the split convolution's per-pixel
/// offsets, which carry the side input's part).
#[cfg(yopo_arm_dsp)]
#[rustfmt::skip]
macro_rules! requant4_tail_at {
    ($rq:literal, $m:literal, $sz:literal, $lo:literal, $hi:literal,
     $moff:literal, $o0:literal, $o1:literal, $o2:literal, $o3:literal) => {
        concat!(
            "ldrd ", $m, ", ", $sz, ", [", $rq, ", ", $moff, "]\n",
            requant4_lane!("a0", $o0, $rq, $m, $sz, $lo, $hi),
            "ssat {a0}, #8, ", $hi, "\n",
            requant4_insert!("a1", "#8", $o1, $rq, $m, $sz, $lo, $hi),
            requant4_insert!("a2", "#16", $o2, $rq, $m, $sz, $lo, $hi),
            requant4_insert!("a3", "#24", $o3, $rq, $m, $sz, $lo, $hi),
        )
    };
}

/// One pixel of [`requant4_tail!`] after the first: its byte inserted into `{a0}` at bit
/// `$pos`.
#[cfg(yopo_arm_dsp)]
#[rustfmt::skip]
macro_rules! requant4_insert {
    ($acc:literal, $pos:literal, $off:literal, $rq:literal, $m:literal, $sz:literal, $lo:literal, $hi:literal) => {
        concat!(
            requant4_lane!($acc, $off, $rq, $m, $sz, $lo, $hi),
            "ssat ", $hi, ", #8, ", $hi, "\n",
            "bfi {a0}, ", $hi, ", ", $pos, ", #8\n",
        )
    };
}

/// One pixel of [`requant4_tail!`] up to the clamp: the scaled value (zero point included)
/// in `{hi}`; its offset is read at `$off` of `{rq}`.
#[cfg(yopo_arm_dsp)]
#[rustfmt::skip]
macro_rules! requant4_lane {
    ($acc:literal, $off:literal, $rq:literal, $m:literal, $sz:literal, $lo:literal, $hi:literal) => {
        concat!(
            "ldrd ", $lo, ", ", $hi, ", [", $rq, ", ", $off, "]\n",
            "smlal ", $lo, ", ", $hi, ", {", $acc, "}, ", $m, "\n",
            "asr ", $hi, ", ", $hi, ", ", $sz, "\n",
        )
    };
}

/// The first `len` elements of a buffer, initialized to `value`; `None` past its end. The
/// kernels' stack buffers are sized for the largest layer, and initializing all of them on
/// every call costs more than a small layer's own work.
#[inline(always)]
pub(crate) fn init_prefix<T: Copy, const N: usize>(
    buf: &mut [core::mem::MaybeUninit<T>; N],
    len: usize,
    value: T,
) -> Option<&mut [T]> {
    let region = buf.get_mut(..len)?;
    for slot in region.iter_mut() {
        slot.write(value);
    }
    // SAFETY: every element of `region` was initialized just above; `MaybeUninit<T>` has the
    // size, alignment and layout of `T`, so the slice of one is a slice of the other; the
    // returned borrow is `region`'s (it keeps `buf` borrowed).
    Some(unsafe { &mut *(region as *mut [core::mem::MaybeUninit<T>] as *mut [T]) })
}

pub mod dsp;
pub mod insn;
pub mod stem;
#[cfg(target_arch = "x86_64")]
pub mod x86;

/// `true` where [`insn`] are the real DSP instructions and [`crate::nn::fast::conv2d`] uses
/// [`dsp::conv2d`].
pub const DSP_ENABLED: bool = cfg!(yopo_arm_dsp);

#[cfg(test)]
mod tests;
