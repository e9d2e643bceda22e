//! CMSIS-NN-style int8 convolution for Armv7E-M: `SXTB16` + `SMLAD` on q15 pairs, one output
//! channel x four output pixels per inner-loop step.
//!
//! # Structure
//!
//! For each run of up to four consecutive output pixels (HWC order, so a run may straddle a
//! row):
//!
//! 1. **im2col to q15.** The receptive field of each pixel, `depth = kernel_h * kernel_w *
//!    in_c` values, is written to a stack buffer as `x - zp` in 16 bits (exact: `x` and `zp`
//!    are int8, so `x - zp` is in `[-255, 255]`); padded taps are 0, the real zero. The
//!    values are *reordered* in groups of four, `[x0, x2] [x1, x3]` (two 16-bit lanes per
//!    word), to match what `SXTB16` makes of four int8 weights: `SXTB16 w = [w0, w2]`,
//!    `SXTB16 w, ROR #8 = [w1, w3]`. So the weights are used straight from the blob (OHWI,
//!    in flash), with no reordered copy. When `in_c % 4 == 0` a group is one input word and
//!    the conversion is two `SXTAB16` (sign-extend and add `-zp` to both lanes at once);
//!    other channel counts (the 1-channel stem, the 9-channel observation) go value by value.
//!    The pixels are interleaved group by group, `[p0 even, p0 odd, p1 even, p1 odd, ..]`,
//!    so the inner loop walks one buffer pointer with `LDRD`. The depth is zero-padded to a
//!    multiple of 8. Runs of four pixels whose windows lie inside the input skip the zero
//!    fill and widen whole kernel rows (`widen_window`).
//! 2. **1 channel x 4 pixels multiply-accumulate**, one `asm!` loop ([`BUF_WORDS`] bounds the
//!    run length: 4 pixels up to depth 1152, 2 up to 2304, 1 up to [`MAX_DEPTH`]). Per 4
//!    depth values: 1 weight word, 2 `SXTB16`, 4 `LDRD`, 8 `SMLAD`; the loop takes 16 values
//!    per iteration, so with its `SUBS`/`BNE` it is 62 instructions for 64 MACs (an odd
//!    8-value block runs first). The weights are widened once per four
//!    pixels, the im2col buffer once per pixel for all output channels. The weight tail
//!    (`depth % 8` values) is one more step in Rust (the channel's last 8 weight bytes
//!    shifted down, zero-filled); runs of 1-2 pixels use the same step in Rust, runs of 3 a
//!    three-lane `asm!` loop.
//! 3. **Requantize.** Once per call every channel's [`Rescale`] is prepared (the bias and
//!    the output zero point folded into the 64-bit rounding term where [`Requant::fold`]
//!    shows that exact). For layers whose clamp is the whole int8 range (linear, and ReLU
//!    with zero point -128: every shipped layer) with a depth of `8n` or `8n + 4`
//!    (`pack_channels`) one `asm!` block runs every output channel of a four-pixel run: the
//!    multiply-accumulate loop (its first group by `SMUAD`, which starts the accumulators),
//!    the four accumulators' requantization (`SMLAL`, `ASR`, `SSAT`, `BFI`: 20 instructions
//!    for four outputs, the sequence of [`Rescale::packed4`]) and one store of
//!    the packed outputs per channel, which `store_packed` then transposes into the pixel
//!    rows; other layers use [`Rescale::outputs`] or [`Requant::outputs`]. All are
//!    bit-identical to the reference's [`conv_output`] (unit-tested on extreme operands).
//!
//! The split head convolution (side input) gets its own im2col region and its own
//! accumulators, as in [`crate::nn::reference::conv2d`]. Where [`Requant::fold_pair`] shows
//! it exact, the side accumulators become each pixel's offset ([`Rescale::with_side`]) in
//! per-channel records prepared once per call (one `asm!` block per run, `side_offsets_asm`)
//! and the main part runs through the same block (`channels_side_fused`); otherwise it calls
//! [`conv_output`] itself.
//!
//! The stack buffers (im2col, rescale table, packed outputs, side records) are sized for the
//! largest layer; only the part a layer uses is initialized, once per call
//! (`init_prefix` of [`super`]).
//!
//! # Why it is exact
//!
//! `SMLAD` adds two 16 x 16-bit products to a 32-bit accumulator modulo `2^32`; each product
//! is at most `255 * 128`, so the lanes never overflow, and the accumulator is the same
//! wrapping `i32` sum of `(x - zp) * w` over the window as the reference, in another order.
//! Wrapping addition is associative and commutative, so the order changes no bit; padded and
//! zero-padded values contribute `0 * w = 0`. The bias is added and the result requantized
//! with the reference's arithmetic. The host tests run this file with the Rust models of the
//! instructions ([`super::insn::emulated`]); the firmware `kernels` binary runs it with the
//! real instructions in QEMU. Both compare every output byte with the reference kernel.
//!
//! # Bounds
//!
//! [`ConvGeometry::check`] validates all slices once; afterwards every access is a checked
//! slice, an iterator or a fixed-size chunk (`as_chunks`), so no index can go out of bounds.
//! The `asm!` blocks (DSP targets only) read and write memory themselves, through pointers
//! taken from slices: the multiply-accumulate loops *load* weights (`LDR`) and im2col words
//! (`LDRD`) and store nothing (`options(readonly, nostack)`); the all-channel blocks also
//! load each channel's requantization entry and *store* one packed word per channel; the
//! side pass *stores* each channel's offsets into its record; the im2col widening loops
//! *load* int8 input groups (`LDR`) and *store* the widened words into the im2col buffer
//! (`STRD`, `options(nostack)`). Each accesses only the slices whose lengths
//! are checked against its loop count right before it; their `SAFETY` comments give the
//! arithmetic. Off DSP targets both loops are plain Rust.

use super::init_prefix;
use super::insn::{smlad, sxtb16, sxtb16_ror8};
use crate::nn::fast::clip;
use crate::nn::graph::{ChannelParams, I32Table, ParamTable};
use crate::nn::reference::{conv_output, ConvGeometry, ConvQuant, KernelError, SideOperand};
use crate::nn::requantize::{max_abs_acc, OutputClamp, Requant, Rescale};
use core::mem::MaybeUninit;

/// Largest im2col depth per output pixel this kernel accepts: main plus side depth
/// (`kernel_h * kernel_w * in_c`), each rounded up to a multiple of 8. 4608 = 3 x 3 x 512,
/// the deepest window of the upstream ResNet-18.
pub const MAX_DEPTH: usize = 4608;

/// The im2col buffer, in words (two q15 values each): 9 KiB of stack. It holds 4 pixels of
/// depth up to 1152 (every layer of the compact model), 2 pixels up to 2304, 1 up to
/// [`MAX_DEPTH`].
pub const BUF_WORDS: usize = 2304;

/// Most output pixels per im2col buffer (the width of the multiply-accumulate step).
pub const MAX_LANES: usize = 4;

#[inline(always)]
fn pad8(n: usize) -> usize {
    n.div_ceil(8) * 8
}

/// Pixels per buffer for a padded per-pixel depth `depth` (values): 4, 2 or 1.
#[inline(always)]
fn lanes_for(depth: usize) -> usize {
    let mut lanes = MAX_LANES;
    while lanes > 1 && lanes * depth > 2 * BUF_WORDS {
        lanes /= 2;
    }
    lanes
}

/// Whether [`conv2d`] accepts this convolution (its im2col depth fits [`MAX_DEPTH`]).
/// [`crate::nn::fast::conv2d`] uses the portable kernel for the others.
pub fn supports(g: &ConvGeometry, side: Option<&SideOperand<'_>>) -> bool {
    // The buffer layout (lanes within words) assumes little-endian words, as on every Arm
    // Cortex-M and x86 target.
    if cfg!(target_endian = "big") {
        return false;
    }
    let taps = g.kernel_h.saturating_mul(g.kernel_w);
    let main = pad8(taps.saturating_mul(g.in_c).min(MAX_DEPTH + 1));
    let side = side.map_or(0, |s| pad8(taps.saturating_mul(s.in_c).min(MAX_DEPTH + 1)));
    main.saturating_add(side) <= MAX_DEPTH
}

/// `SMLAD` twice: one group of four depth values, `[x0, x2] [x1, x3]` against
/// `[w0, w2] [w1, w3]`.
#[inline(always)]
fn group(acc: i32, x_even: u32, x_odd: u32, w_even: u32, w_odd: u32) -> i32 {
    smlad(x_odd, w_odd, smlad(x_even, w_even, acc))
}

/// Eight int8 weights as two little-endian words.
#[inline(always)]
fn words(w: &[i8; 8]) -> [u32; 2] {
    bytemuck::must_cast(*w)
}

/// The last `w.len() % 8` weights of a channel (`tail`, non-empty) as two words, zero-padded:
/// for channels of at least 8 weights, the last 8 bytes shifted down (no copy loop).
#[inline(always)]
fn tail_words(w: &[i8], tail: &[i8]) -> [u32; 2] {
    let v = match w.last_chunk::<8>() {
        // Callers pass a tail of 1..=7 values (shift 8..=56); `wrapping_shr` only keeps the
        // function total.
        Some(last) => u64::from_le_bytes(bytemuck::must_cast(*last))
            .wrapping_shr(8 * (8 - (tail.len() % 8) as u32)),
        None => {
            let mut t = [0i8; 8];
            for (d, &s) in t.iter_mut().zip(tail) {
                *d = s;
            }
            u64::from_le_bytes(bytemuck::must_cast(t))
        }
    };
    [v as u32, (v >> 32) as u32]
}

/// The tail block: like [`block`], skipping the second group when the tail has at most
/// four values (its weights are zero).
#[inline(always)]
fn tail_block<const P: usize>(acc: &mut [i32; P], xs: &[u32], w: [u32; 2], tail_len: usize) {
    if tail_len <= 4 {
        let (g0, _) = xs.split_at(xs.len() / 2);
        let (we, wo) = (sxtb16(w[0]), sxtb16_ror8(w[0]));
        for (a, pair) in acc.iter_mut().zip(g0.chunks_exact(2)) {
            if let [e, o] = *pair {
                *a = group(*a, e, o, we, wo);
            }
        }
    } else {
        block(acc, xs, w);
    }
}

/// One block of 8 depth values for `P` pixels: `xs` is `4 * P` buffer words (two groups of
/// `2 * P`), `w` the 8 weights of the channel.
#[inline(always)]
fn block<const P: usize>(acc: &mut [i32; P], xs: &[u32], w: [u32; 2]) {
    let (g0, g1) = xs.split_at(xs.len() / 2);
    for (g, w) in [g0, g1].into_iter().zip(w) {
        let (we, wo) = (sxtb16(w), sxtb16_ror8(w));
        for (a, pair) in acc.iter_mut().zip(g.chunks_exact(2)) {
            if let [e, o] = *pair {
                *a = group(*a, e, o, we, wo);
            }
        }
    }
}

/// One output channel for `P` pixels, in Rust (with the instruction functions): the whole
/// depth on the host, the tail block on the DSP target. `x` is the `P`-pixel buffer
/// (`pad8(depth) * P / 2` words), `w` the channel's `depth` weights.
#[inline(always)]
fn mac_rust<const P: usize>(x: &[u32], w: &[i8]) -> [i32; P] {
    let mut acc = [0i32; P];
    let (w8, tail) = w.as_chunks::<8>();
    let mut xs = x.chunks_exact(4 * P);
    // `w8` first: `zip` then stops without taking a buffer block for the tail.
    for (wb, xb) in w8.iter().zip(xs.by_ref()) {
        block(&mut acc, xb, words(wb));
    }
    if !tail.is_empty() {
        if let Some(xb) = xs.next() {
            tail_block(&mut acc, xb, tail_words(w, tail), tail.len());
        }
    }
    acc
}

/// An im2col buffer with its 8-value blocks split once per run of pixels (so the channel
/// loop does not repeat it): `blocks` covers `depth / 8` blocks, `tail` is the next block
/// (if any), for the 4-pixel `asm!` loop.
#[derive(Clone, Copy)]
struct Prepared<'a> {
    x: &'a [u32],
    #[cfg_attr(not(yopo_arm_dsp), allow(dead_code))]
    blocks: &'a [[u32; 16]],
    #[cfg_attr(not(yopo_arm_dsp), allow(dead_code))]
    tail: Option<&'a [u32; 16]>,
}

impl<'a> Prepared<'a> {
    fn new(x: &'a [u32], depth: usize) -> Self {
        let (x16, _) = x.as_chunks::<16>();
        let n = depth / 8;
        Prepared {
            x,
            blocks: x16.get(..n).unwrap_or(&[]),
            tail: x16.get(n),
        }
    }
}

/// One output channel for 4 pixels: the hot loop.
#[cfg(not(yopo_arm_dsp))]
#[inline(always)]
fn mac_4(x: &Prepared<'_>, w: &[i8]) -> [i32; 4] {
    mac_rust::<4>(x.x, w)
}

/// Four depth values of the multiply-accumulate loop for the pixels whose accumulators are
/// named: one weight word, its two `SXTB16`, and per pixel one `LDRD` of its group and two
/// `SMLAD`.
#[cfg(yopo_arm_dsp)]
#[rustfmt::skip]
macro_rules! mac_group {
    ($($a:literal),+) => {
        concat!(
            "ldr {w}, [{wp}], #4\n",
            "sxtb16 {we}, {w}\n",
            "sxtb16 {w}, {w}, ror #8\n",
            $(
                "ldrd {xe}, {xo}, [{xp}], #8\n",
                "smlad {", $a, "}, {xe}, {we}, {", $a, "}\n",
                "smlad {", $a, "}, {xo}, {w}, {", $a, "}\n",
            )+
        )
    };
}

/// [`mac_group!`] that starts the accumulators: the first product pair by `SMUAD`.
#[cfg(yopo_arm_dsp)]
#[rustfmt::skip]
macro_rules! mac_group_first {
    ($($a:literal),+) => {
        concat!(
            "ldr {w}, [{wp}], #4\n",
            "sxtb16 {we}, {w}\n",
            "sxtb16 {w}, {w}, ror #8\n",
            $(
                "ldrd {xe}, {xo}, [{xp}], #8\n",
                "smuad {", $a, "}, {xe}, {we}\n",
                "smlad {", $a, "}, {xo}, {w}, {", $a, "}\n",
            )+
        )
    };
}

/// The multiply-accumulate loop of [`mac_4`], [`mac_3`] and [`pack_channels_asm`] over `{n}`
/// blocks of 8 depth values for the pixels whose accumulators are named: the loop body takes
/// two blocks (four [`mac_group!`]s), so `SUBS`/`BNE` cost 2 instructions per 16 values; an
/// odd block runs first. `LSRS` halves the count and moves the odd bit into the carry; no
/// instruction of the groups sets the flags, so `BEQ` after the odd block still sees the
/// halved count (zero: the loop is skipped). 3 instructions per call.
#[cfg(yopo_arm_dsp)]
macro_rules! mac_loop {
    ($($a:literal),+) => {
        concat!(
            "lsrs {n}, {n}, #1\n",
            "bcc 3f\n",
            mac_group!($($a),+),
            mac_group!($($a),+),
            "3:\n",
            "beq 4f\n",
            "2:\n",
            mac_group!($($a),+),
            mac_group!($($a),+),
            mac_group!($($a),+),
            mac_group!($($a),+),
            "subs {n}, {n}, #1\n",
            "bne 2b\n",
            "4:\n"
        )
    };
}

/// The start of the all-channel blocks' channel loop (`pack_channels_asm`,
/// `side_offsets_asm`): `{a0}` and `{a1}` (the end and one more word of the block's), the
/// buffer start `{xp}` and the loop count `{n}` (the channel's blocks after the first) pushed
/// as 16 bytes of stack; then per channel (label `1`) the buffer pointer and count reloaded
/// and [`mac_4`]'s multiply-accumulate over all blocks, the first group by `SMUAD`, which
/// starts the accumulators.
#[cfg(yopo_arm_dsp)]
macro_rules! channel_mac_head {
    () => {
        concat!(
            "str {a0}, [sp, #-16]!\n",
            "str {a1}, [sp, #4]\n",
            "strd {xp}, {n}, [sp, #8]\n",
            "1:\n",
            "ldrd {xp}, {n}, [sp, #8]\n",
            mac_group_first!("a0", "a1", "a2", "a3"),
            mac_group!("a0", "a1", "a2", "a3"),
            mac_loop!("a0", "a1", "a2", "a3"),
        )
    };
}

/// One output channel for 4 pixels: the hot loop as one `asm!` block ([`mac_loop!`]), 64
/// MACs in 62 instructions per iteration (per 4 depth values: `LDR` of the weights, 2
/// `SXTB16`, 4 `LDRD` of the four pixels' groups, 8 `SMLAD`; then `SUBS`, `BNE`).
#[cfg(yopo_arm_dsp)]
#[inline(always)]
fn mac_4(x: &Prepared<'_>, w: &[i8]) -> [i32; 4] {
    let (w8, tail) = w.as_chunks::<8>();
    let (xb, x_tail) = (x.blocks, x.tail);
    let n = w8.len();
    if xb.len() != n {
        // `Prepared::new` was given this depth; keep a safe answer regardless.
        return mac_rust::<4>(x.x, w);
    }
    let mut acc = [0i32; 4];
    if n > 0 {
        let [mut a0, mut a1, mut a2, mut a3] = acc;
        // SAFETY: `mac_loop!` runs `n >= 1` blocks (the odd one, then `n / 2` iterations of
        // two; `subs`/`bne` on a nonzero count, skipped when it is zero). Each
        // block reads 8 bytes through `wp` (`ldr` post-incremented by 4, twice; unaligned
        // `ldr` is architectural on Armv7-M) and 64 bytes through `xp` (`ldrd` post-
        // incremented by 8, eight times; `xp` is 4-aligned as a `u32` slice, which `ldrd`
        // needs). So it reads exactly `n * 8` bytes of `w8` (n chunks of 8 `i8`) and `n * 64`
        // bytes of `xb` (n chunks of 16 `u32`), both in bounds, and writes no memory. The
        // pointer, count and temporary registers are declared as clobbered outputs; the
        // stack is not used; the flags are clobbered (`lsrs`, `subs`), which is the default.
        unsafe {
            core::arch::asm!(
                mac_loop!("a0", "a1", "a2", "a3"),
                wp = inout(reg) w8.as_ptr() => _,
                xp = inout(reg) xb.as_ptr() => _,
                n = inout(reg) n => _,
                w = out(reg) _,
                we = out(reg) _,
                xe = out(reg) _,
                xo = out(reg) _,
                a0 = inout(reg) a0,
                a1 = inout(reg) a1,
                a2 = inout(reg) a2,
                a3 = inout(reg) a3,
                options(readonly, nostack),
            );
        }
        acc = [a0, a1, a2, a3];
    }
    if !tail.is_empty() {
        if let Some(xb) = x_tail {
            tail_block(&mut acc, xb, tail_words(w, tail), tail.len());
        }
    }
    acc
}

/// What [`pack_channels`] requantizes with.
#[derive(Clone, Copy)]
enum Requants<'a> {
    /// The layer's [`Rescale`] per channel.
    Folded(&'a [Rescale]),
    /// A split convolution's [`SideRecord`]s, the four pixels' offsets filled for this run.
    Lanes(&'a [SideRecord]),
}

impl Requants<'_> {
    fn len(&self) -> usize {
        match self {
            Requants::Folded(t) => t.len(),
            Requants::Lanes(t) => t.len(),
        }
    }
}

/// [`Rescale::packed4`] of one [`Requants::Lanes`] record: pixel `l` with its own offset.
#[cfg(not(yopo_arm_dsp))]
#[inline(always)]
fn lanes_packed4(rec: &SideRecord, acc: [i32; 4]) -> u32 {
    let [o0l, o0h, o1l, o1h, o2l, o2h, o3l, o3h, m, sz, ..] = *rec;
    let offsets = [[o0l, o0h], [o1l, o1h], [o2l, o2h], [o3l, o3h]];
    let mut packed = 0;
    for (l, ([lo, hi], a)) in offsets.into_iter().zip(acc).enumerate() {
        let r = Rescale::from_words([lo, hi, m, sz]);
        packed |= (r.packed4([a; 4]) & 0xFF) << (8 * l);
    }
    packed
}

/// Every output channel of a run of four pixels of a layer with the full int8 clamp
/// ([`OutputClamp::is_full`]), whose depth is `8n` (`FOUR` false) or `8n + 4` and whose
/// channels all folded: channel `c`'s four
/// int8 outputs packed little-endian into `packed[c]` ([`Rescale::packed4`]). `weights` are
/// the channels' `depth` weights back to back (OHWI); `packed` and `table` are `out_c` long.
/// On DSP targets one `asm!` block for all channels ([`pack_channels_asm`]).
#[inline(always)]
fn pack_channels<const FOUR: bool>(
    x: &Prepared<'_>,
    weights: &[i8],
    depth: usize,
    table: Requants<'_>,
    packed: &mut [u32],
) -> Result<(), KernelError> {
    // The callers route only shapes the block takes (a depth of at least 8, tables of
    // `out_c`); anything else is a shape error, not a slower path.
    #[cfg(yopo_arm_dsp)]
    return pack_channels_asm::<FOUR>(x, weights, depth, table, packed).ok_or(KernelError::Shape);
    #[cfg(not(yopo_arm_dsp))]
    pack_channels_rust(x, weights, depth, table, packed)
}

/// [`pack_channels`] in Rust, with the instruction models (the host's path).
#[cfg(not(yopo_arm_dsp))]
fn pack_channels_rust(
    x: &Prepared<'_>,
    weights: &[i8],
    depth: usize,
    table: Requants<'_>,
    packed: &mut [u32],
) -> Result<(), KernelError> {
    if packed.len() != table.len() || weights.len() < packed.len() * depth {
        return Err(KernelError::Shape);
    }
    let channels = packed.iter_mut().zip(weights.chunks_exact(depth));
    match table {
        Requants::Folded(t) => {
            for ((p, wc), r) in channels.zip(t) {
                *p = r.packed4(mac_4(x, wc));
            }
        }
        Requants::Lanes(t) => {
            for ((p, wc), rec) in channels.zip(t) {
                *p = lanes_packed4(rec, mac_4(x, wc));
            }
        }
    }
    Ok(())
}

/// [`pack_channels`] as one `asm!` block: per channel the loop of [`mac_4`] (for a depth of
/// `8n + 4` one more [`mac_group!`]), `requant4_tail!`, one `STR` of the packed outputs and
/// 12 instructions of channel bookkeeping (the buffer pointer, the depth count, the
/// requantization pointer and the end are kept in four words of stack). [`Requants::Lanes`]
/// records are read with their per-pixel offsets (`requant4_tail_at!`), for a depth of `8n`
/// only. `None` (nothing written) where the shapes do not fit.
#[cfg(yopo_arm_dsp)]
#[inline(always)]
fn pack_channels_asm<const FOUR: bool>(
    x: &Prepared<'_>,
    weights: &[i8],
    depth: usize,
    table: Requants<'_>,
    packed: &mut [u32],
) -> Option<()> {
    let n = depth / 8;
    let out_c = packed.len();
    // With a 4-value tail each channel reads 4 more weight bytes (its tail, right after its
    // 8n) and the first 8 words of the buffer block after `x.blocks` (`x.tail`).
    let depth_ok = if FOUR {
        depth % 8 == 4 && x.tail.is_some()
    } else {
        depth.is_multiple_of(8)
    };
    if n == 0
        || out_c == 0
        || x.blocks.len() != n
        || !depth_ok
        || table.len() != out_c
        || weights.len() < out_c.checked_mul(depth)?
    {
        return None;
    }
    let end = packed.as_mut_ptr().wrapping_add(out_c);
    let lanes = matches!(table, Requants::Lanes(_));
    if lanes && FOUR {
        return None;
    }
    // The requantization pointer's stack word: a `Folded` entry is found from the output
    // pointer (`rq + 16 c = k + 4 op` for `op = packed + 4 c`, so `k = rq - 4 packed`, modulo
    // `2^32`), a `Lanes` record pointer is stepped 52 bytes per channel.
    let rq_word = match table {
        Requants::Folded(t) => {
            (t.as_ptr() as usize).wrapping_sub((packed.as_ptr() as usize).wrapping_mul(4))
        }
        Requants::Lanes(t) => t.as_ptr() as usize,
    };
    macro_rules! fused {
        ($tail:expr, $rq_at:expr, $requant:expr, $rq_next:expr) => {
            // SAFETY: the outer loop runs once per channel, `out_c >= 1` times: it stops when
            // `op`, advanced by one word per channel from `packed`'s start, reaches `end =
            // packed + out_c` (checked nonzero above). Channel `c`'s multiply-accumulate is
            // `mac_4`'s loop (its SAFETY comment) after one block of two groups (the first by
            // `SMUAD`, which starts the accumulators): `n >= 1` blocks from the buffer's start
            // (reloaded from the stack per channel with the count `n - 1` of the loop) read
            // `n * 64` bytes of `x.blocks` (`n` blocks, checked), and `n * 8` bytes through
            // `wp`; with `FOUR` one more group reads 4 bytes through `wp` and the first 32
            // bytes of `x.tail` (checked present; the block right after `x.blocks` in the same
            // buffer). So `wp` advances `depth` bytes per channel, and over all channels reads
            // `weights[..out_c * depth]` (checked in bounds). The requantization reads
            // `table[c]` (`ldrd` at offsets below its size; `Rescale` is `repr(C)`, 16 bytes,
            // 8-aligned; a `Lanes` record 52 bytes, 4-aligned, as `ldrd` needs; `table.len()
            // == out_c`, checked) through `xp`: for `Folded` the stack word plus `4 * op`,
            // which is `table + 16 c` (`rq_word` above); for `Lanes` the stack word, stepped
            // 52 bytes per channel from `table`'s start. The only stores are `packed[c]`
            // (`str` post-incremented from `packed`'s start, `out_c` words) and the block's
            // own 16 bytes below `sp`, which it pops before it ends. Every register written is
            // a declared output; flags clobbered (`lsrs`, `subs`, `cmp`, the sticky Q flag).
            unsafe {
                core::arch::asm!(
                    channel_mac_head!(),
                    $tail,
                    "ldr {xp}, [sp, #4]",
                    $rq_at,
                    $requant,
                    $rq_next,
                    "str {a0}, [{op}], #4",
                    "ldr {n}, [sp]",
                    "cmp {op}, {n}",
                    "bne 1b",
                    "add sp, sp, #16",
                    wp = inout(reg) weights.as_ptr() => _,
                    xp = inout(reg) x.blocks.as_ptr() => _,
                    n = inout(reg) n - 1 => _,
                    op = inout(reg) packed.as_mut_ptr() => _,
                    w = out(reg) _,
                    we = out(reg) _,
                    xe = out(reg) _,
                    xo = out(reg) _,
                    a0 = inout(reg) end => _,
                    a1 = inout(reg) rq_word => _,
                    a2 = out(reg) _,
                    a3 = out(reg) _,
                );
            }
        };
    }
    match (FOUR, lanes) {
        (false, false) => fused!(
            "",
            "add {xp}, {xp}, {op}, lsl #2",
            requant4_tail!("{xp}", "{we}", "{w}", "{xe}", "{xo}"),
            ""
        ),
        (true, _) => fused!(
            mac_group!("a0", "a1", "a2", "a3"),
            "add {xp}, {xp}, {op}, lsl #2",
            requant4_tail!("{xp}", "{we}", "{w}", "{xe}", "{xo}"),
            ""
        ),
        (false, true) => fused!(
            "",
            "",
            requant4_tail_at!(
                "{xp}", "{we}", "{w}", "{xe}", "{xo}", "#32", "#0", "#8", "#16", "#24"
            ),
            "add {xp}, {xp}, #52\nstr {xp}, [sp, #4]"
        ),
    }
    Some(())
}

/// Stores `packed[c]` (channel `c`'s outputs of four pixels, pixel `l` in byte `l`) into
/// the four pixel rows (`out` is `4 * out_c`, `packed` `out_c` long): four channels at a
/// time as a 4 x 4 byte transpose, one word store per pixel. (Out of line: one copy for
/// every caller.)
#[inline(never)]
fn store_packed(packed: &[u32], out: &mut [i8], out_c: usize) -> Result<(), KernelError> {
    let (r0, rest) = out.split_at_mut_checked(out_c).ok_or(KernelError::Shape)?;
    let (r1, rest) = rest.split_at_mut_checked(out_c).ok_or(KernelError::Shape)?;
    let (r2, r3) = rest.split_at_mut_checked(out_c).ok_or(KernelError::Shape)?;
    if packed.len() != out_c || r3.len() != out_c {
        return Err(KernelError::Shape);
    }
    let (p4, p_rest) = packed.as_chunks::<4>();
    let (q0, q0_rest) = r0.as_chunks_mut::<4>();
    let (q1, q1_rest) = r1.as_chunks_mut::<4>();
    let (q2, q2_rest) = r2.as_chunks_mut::<4>();
    let (q3, q3_rest) = r3.as_chunks_mut::<4>();
    transpose4(p4, [q0, q1, q2, q3]);
    let rests = [q0_rest, q1_rest, q2_rest, q3_rest];
    for (lane, row) in rests.into_iter().enumerate() {
        for (y, &p) in row.iter_mut().zip(p_rest) {
            *y = (p >> (8 * lane)) as u8 as i8;
        }
    }
    Ok(())
}

/// Stores a run's packed words into its pixels (`out` is `pixels * out_c`, up to four
/// pixels): [`store_packed`] for four, [`store_packed_short`] for a shorter run (the end of
/// a row, or a short run computed in four lanes).
pub(super) fn store_run(packed: &[u32], out: &mut [i8], out_c: usize) -> Result<(), KernelError> {
    if out.len() == MAX_LANES * out_c {
        store_packed(packed, out, out_c)
    } else {
        store_packed_short(packed, out, out_c)
    }
}

/// [`store_packed`] for a run of fewer than four pixels (`out` is `pixels * out_c`): byte `l`
/// of every packed word into pixel `l`, for the run's own pixels.
fn store_packed_short(packed: &[u32], out: &mut [i8], out_c: usize) -> Result<(), KernelError> {
    if packed.len() != out_c || out_c == 0 || out.len() > MAX_LANES * out_c {
        return Err(KernelError::Shape);
    }
    for (lane, row) in out.chunks_exact_mut(out_c).enumerate() {
        for (y, &p) in row.iter_mut().zip(packed) {
            *y = (p >> (8 * lane)) as u8 as i8;
        }
    }
    Ok(())
}

/// The four-channel groups of [`store_packed`]: group `g` of `p4` (channels `4g..4g + 4`,
/// pixel `l` in byte `l` of each) to `rows[l][g]` (pixel `l`'s four channels).
#[cfg(not(yopo_arm_dsp))]
#[inline(always)]
fn transpose4(p4: &[[u32; 4]], rows: [&mut [[i8; 4]]; 4]) {
    let [q0, q1, q2, q3] = rows;
    let rows = q0
        .iter_mut()
        .zip(q1.iter_mut())
        .zip(q2.iter_mut())
        .zip(q3.iter_mut());
    const LO: u32 = 0x00ff_00ff;
    for (&[c0, c1, c2, c3], (((y0, y1), y2), y3)) in p4.iter().zip(rows) {
        // Bytes (channel, pixel): t01 = (0,0) (1,0) (0,2) (1,2), u01 = (0,1) (1,1) (0,3) (1,3).
        let t01 = (c0 & LO) | ((c1 & LO) << 8);
        let u01 = ((c0 >> 8) & LO) | (c1 & !LO);
        let t23 = (c2 & LO) | ((c3 & LO) << 8);
        let u23 = ((c2 >> 8) & LO) | (c3 & !LO);
        *y0 = bytemuck::must_cast((t01 & 0xffff) | (t23 << 16));
        *y1 = bytemuck::must_cast((u01 & 0xffff) | (u23 << 16));
        *y2 = bytemuck::must_cast((t01 >> 16) | (t23 & 0xffff_0000));
        *y3 = bytemuck::must_cast((u01 >> 16) | (u23 & 0xffff_0000));
    }
}

/// [`transpose4`] as one `asm!` loop: per group 2 `LDRD`, the byte transpose in 12 `AND`/
/// `BIC`/`ORR` and 4 `PKHBT`/`PKHTB`, 4 `STR` (unaligned `STR` is architectural on Armv7-M).
#[cfg(yopo_arm_dsp)]
#[inline(always)]
fn transpose4(p4: &[[u32; 4]], rows: [&mut [[i8; 4]]; 4]) {
    let [q0, q1, q2, q3] = rows;
    let n = p4.len();
    if n == 0 || q0.len() < n || q1.len() < n || q2.len() < n || q3.len() < n {
        return transpose4_short(p4, [q0, q1, q2, q3]);
    }
    // SAFETY: the loop runs `n >= 1` times; iteration `g` reads the 16 bytes `p4[g]` (`ldrd`
    // twice, post-incremented; `p4` is a `u32` array slice, 4-aligned as `ldrd` needs) and
    // writes 4 bytes to each of `q0[g]`..`q3[g]` (`str` post-incremented by 4); every row
    // holds at least `n` groups (checked above), and the five slices do not overlap (`&` and
    // four disjoint `&mut`). Registers written are declared outputs; no stack; flags clobbered
    // (`subs`).
    unsafe {
        core::arch::asm!(
            "2:",
            "ldrd {c0}, {c1}, [{p}], #8",
            "ldrd {c2}, {c3}, [{p}], #8",
            "and {t}, {c0}, #0x00ff00ff",
            "and {u}, {c1}, #0x00ff00ff",
            "orr {t}, {t}, {u}, lsl #8",
            "and {c0}, {c0}, #0xff00ff00",
            "bic {c1}, {c1}, #0x00ff00ff",
            "orr {c1}, {c1}, {c0}, lsr #8",
            "and {c0}, {c2}, #0x00ff00ff",
            "and {u}, {c3}, #0x00ff00ff",
            "orr {c0}, {c0}, {u}, lsl #8",
            "and {c2}, {c2}, #0xff00ff00",
            "bic {c3}, {c3}, #0x00ff00ff",
            "orr {c3}, {c3}, {c2}, lsr #8",
            "pkhbt {u}, {t}, {c0}, lsl #16",
            "str {u}, [{o0}], #4",
            "pkhbt {u}, {c1}, {c3}, lsl #16",
            "str {u}, [{o1}], #4",
            "pkhtb {u}, {c0}, {t}, asr #16",
            "str {u}, [{o2}], #4",
            "pkhtb {u}, {c3}, {c1}, asr #16",
            "str {u}, [{o3}], #4",
            "subs {n}, {n}, #1",
            "bne 2b",
            p = inout(reg) p4.as_ptr() => _,
            o0 = inout(reg) q0.as_mut_ptr() => _,
            o1 = inout(reg) q1.as_mut_ptr() => _,
            o2 = inout(reg) q2.as_mut_ptr() => _,
            o3 = inout(reg) q3.as_mut_ptr() => _,
            n = inout(reg) n => _,
            c0 = out(reg) _,
            c1 = out(reg) _,
            c2 = out(reg) _,
            c3 = out(reg) _,
            t = out(reg) _,
            u = out(reg) _,
            options(nostack),
        );
    }
}

/// [`transpose4`] byte by byte (on DSP targets only for rows shorter than the groups, which
/// [`store_packed`] never passes).
#[cfg(yopo_arm_dsp)]
fn transpose4_short(p4: &[[u32; 4]], rows: [&mut [[i8; 4]]; 4]) {
    for (lane, row) in rows.into_iter().enumerate() {
        for (y, g) in row.iter_mut().zip(p4) {
            *y = g.map(|p| (p >> (8 * lane)) as u8 as i8);
        }
    }
}

/// One output channel for 3 pixels (the last run of a 15-pixel layer): [`mac_4`]'s loop for
/// three lanes, 24 MACs in 26 instructions per iteration; the depth tail in Rust.
#[cfg(yopo_arm_dsp)]
#[inline(always)]
fn mac_3(x: &[u32], w: &[i8]) -> [i32; 3] {
    let (w8, tail) = w.as_chunks::<8>();
    let (x12, _) = x.as_chunks::<12>();
    let n = w8.len();
    let (Some(xb), x_tail) = (x12.get(..n), x12.get(n)) else {
        return mac_rust::<3>(x, w);
    };
    let [mut a0, mut a1, mut a2] = [0i32; 3];
    if n > 0 {
        // SAFETY: as `mac_4`'s loop with three pixels: `n >= 1` blocks read exactly
        // `n * 8` bytes of `w8` through `wp` and `n * 48` bytes (12 words) of `xb` (`n`
        // chunks of 12 `u32`, checked above) through `xp` (`ldrd`, 4-aligned), and write no
        // memory; no stack; flags clobbered (`lsrs`, `subs`).
        unsafe {
            core::arch::asm!(
                mac_loop!("a0", "a1", "a2"),
                wp = inout(reg) w8.as_ptr() => _,
                xp = inout(reg) xb.as_ptr() => _,
                n = inout(reg) n => _,
                w = out(reg) _,
                we = out(reg) _,
                xe = out(reg) _,
                xo = out(reg) _,
                a0 = inout(reg) a0,
                a1 = inout(reg) a1,
                a2 = inout(reg) a2,
                options(readonly, nostack),
            );
        }
    }
    let mut acc = [a0, a1, a2];
    if !tail.is_empty() {
        if let Some(xb) = x_tail {
            tail_block(&mut acc, xb, tail_words(w, tail), tail.len());
        }
    }
    acc
}

/// One output channel for `L` (1 to 4) pixels: the `asm!` loops for 4 and 3, Rust otherwise.
#[inline(always)]
fn mac<const L: usize>(x: &Prepared<'_>, w: &[i8]) -> [i32; L] {
    if L == MAX_LANES {
        let a = mac_4(x, w);
        return core::array::from_fn(|i| a.get(i).copied().unwrap_or(0));
    }
    #[cfg(yopo_arm_dsp)]
    if L == 3 {
        let a = mac_3(x.x, w);
        return core::array::from_fn(|i| a.get(i).copied().unwrap_or(0));
    }
    mac_rust::<L>(x.x, w)
}

/// One output channel's requantization, prepared once per channel and run of pixels
/// (bit-identical to [`conv_output`] without a side input; see [`Requant`]).
#[inline(always)]
pub(super) fn requant(p: &ChannelParams, quant: &ConvQuant) -> Requant {
    Requant::new(
        p.bias,
        p.multiplier,
        p.shift,
        quant.out_zp,
        (quant.act_min, quant.act_max),
    )
}

/// Channel `c`'s parameters from the 12-byte table entry.
#[inline(always)]
pub(super) fn channel_params(entry: &[u8; 12]) -> ChannelParams {
    let [bias, multiplier, shift]: [[u8; 4]; 3] = bytemuck::must_cast(*entry);
    ChannelParams {
        bias: i32::from_le_bytes(bias),
        multiplier: i32::from_le_bytes(multiplier),
        shift: i32::from_le_bytes(shift),
    }
}

/// The side operand of a split convolution, as the channel loop sees it.
#[derive(Clone, Copy)]
struct SideRun<'a> {
    buf: &'a [u32],
    weights: &'a [i8],
    depth: usize,
    multipliers: &'a I32Table<'a>,
}

/// The `L` output pixel rows of a run (`out` is `L * out_c`).
#[inline(always)]
fn rows<const L: usize>(out: &mut [i8], out_c: usize) -> [&mut [i8]; L] {
    let mut it = out.chunks_exact_mut(out_c);
    core::array::from_fn(|_| it.next().unwrap_or(&mut []))
}

/// How [`channels`] requantizes: the layer's [`Rescale`] table where every channel folded,
/// else each channel's parameters (prepared per channel and run).
#[derive(Clone, Copy)]
enum Outputs<'a> {
    Folded(&'a [Rescale], OutputClamp),
    Params(&'a ParamTable<'a>, &'a ConvQuant),
}

/// The outputs of channel `co` from its `L` accumulators (`None` past the table).
#[inline(always)]
fn outputs<const L: usize>(rq: Outputs<'_>, co: usize, acc: [i32; L]) -> Option<[i8; L]> {
    match rq {
        Outputs::Folded(table, clamp) => table.get(co).map(|r| r.outputs(acc, clamp)),
        Outputs::Params(params, quant) => {
            let (entries, _) = params.0.as_chunks::<12>();
            entries
                .get(co)
                .map(|e| requant(&channel_params(e), quant).outputs(acc))
        }
    }
}

/// Most output channels whose [`Rescale`] table [`conv2d`] prepares (4 KiB of stack); wider
/// layers requantize from their parameters.
pub const RESCALE_MAX: usize = 256;

/// Fills `table` with the [`Rescale`] of every output channel for windows of `depth` values:
/// `Some` if all of them fold (see [`Requant::fold`]) and fit the table.
fn fold_all<'t>(
    params: &ParamTable<'_>,
    quant: &ConvQuant,
    out_c: usize,
    depth: usize,
    table: &'t mut [Rescale],
) -> Option<&'t [Rescale]> {
    let (entries, _) = params.0.as_chunks::<12>();
    let table = table.get_mut(..out_c)?;
    let bound = max_abs_acc(depth);
    for (r, e) in table.iter_mut().zip(entries.get(..out_c)?) {
        *r = requant(&channel_params(e), quant).fold(bound)?;
    }
    Some(table)
}

/// [`fold_all`] for a split convolution: every channel's [`Requant::fold_pair`] for main
/// windows of `depth` and side windows of `side_depth` values.
fn fold_all_pair<'t>(
    params: &ParamTable<'_>,
    quant: &ConvQuant,
    out_c: usize,
    (depth, side_depth): (usize, usize),
    multipliers: &I32Table<'_>,
    table: &'t mut [Rescale],
) -> Option<&'t [Rescale]> {
    let (entries, _) = params.0.as_chunks::<12>();
    let table = table.get_mut(..out_c)?;
    let (bound, side_bound) = (max_abs_acc(depth), max_abs_acc(side_depth));
    for (c, (r, e)) in table.iter_mut().zip(entries.get(..out_c)?).enumerate() {
        let m = multipliers.get(c)?;
        *r = requant(&channel_params(e), quant).fold_pair(bound, side_bound, m)?;
    }
    Some(table)
}

/// Multiply-accumulate and requantize every output channel of a run of `L` pixels whose
/// im2col buffer is `main_buf`. `out`: the `L` output pixels, `L * out_c`. (Without a
/// side input: kept apart from [`channels_side`] so the hot loop stays small.)
fn channels<const L: usize>(
    main_buf: &[u32],
    weights: &[i8],
    depth: usize,
    rq: Outputs<'_>,
    out_c: usize,
    out: &mut [i8],
    packed: &mut [u32],
) -> Result<(), KernelError> {
    let x = Prepared::new(main_buf, depth);
    // The fused blocks take a depth of at least 8 ([`pack_channels`]).
    if let (MAX_LANES, Outputs::Folded(table, clamp), true) = (L, rq, depth >= 8) {
        if clamp.is_full() {
            match depth % 8 {
                0 => return channels_fused::<false>(&x, weights, depth, table, out_c, out, packed),
                4 => return channels_fused::<true>(&x, weights, depth, table, out_c, out, packed),
                _ => {}
            }
        }
    }
    channels_rust::<L>(&x, weights, depth, rq, out_c, out)
}

/// [`channels`] for four pixels of a layer with the full int8 clamp and a depth of `8n`
/// (`FOUR` false) or `8n + 4`, every channel folded: [`pack_channels`] into `buf`, then
/// [`store_packed`].
#[inline(always)]
fn channels_fused<const FOUR: bool>(
    x: &Prepared<'_>,
    weights: &[i8],
    depth: usize,
    table: &[Rescale],
    out_c: usize,
    out: &mut [i8],
    buf: &mut [u32],
) -> Result<(), KernelError> {
    let packed = buf.get_mut(..out_c).ok_or(KernelError::Shape)?;
    let table = table.get(..out_c).ok_or(KernelError::Shape)?;
    pack_channels::<FOUR>(x, weights, depth, Requants::Folded(table), packed)?;
    store_packed(packed, out, out_c)
}

/// [`channels`] with [`mac`] and [`outputs`]: runs of 1-3 pixels, layers without a fused
/// clamp or whose channels did not all fold.
#[inline(always)]
fn channels_rust<const L: usize>(
    x: &Prepared<'_>,
    weights: &[i8],
    depth: usize,
    rq: Outputs<'_>,
    out_c: usize,
    out: &mut [i8],
) -> Result<(), KernelError> {
    for (co, wc) in weights.chunks_exact(depth).take(out_c).enumerate() {
        let acc = mac::<L>(x, wc);
        let ys = outputs(rq, co, acc).ok_or(KernelError::Shape)?;
        // Channel `co` of the `L` pixels: `out[co]`, `out[co + out_c]`, ...
        for (lane, y) in ys.into_iter().enumerate() {
            let slot = out.get_mut(lane * out_c + co).ok_or(KernelError::Shape)?;
            *slot = y;
        }
    }
    Ok(())
}

/// [`channels`] for a split convolution: main and side accumulators, one rounding
/// ([`conv_output`] with the side part). Runs of four pixels take [`channels_side_fused`]
/// where [`conv2d`] prepared the channels' records (`records`, else empty: see
/// [`split_records`]).
#[allow(clippy::too_many_arguments)]
fn channels_side<const L: usize>(
    main_buf: &[u32],
    weights: &[i8],
    depth: usize,
    side: SideRun<'_>,
    params: &ParamTable<'_>,
    quant: &ConvQuant,
    out_c: usize,
    out: &mut [i8],
    packed: &mut [u32],
    records: &mut [SideRecord],
) -> Result<(), KernelError> {
    let x = Prepared::new(main_buf, depth);
    let sx = Prepared::new(side.buf, side.depth);
    if L == MAX_LANES && !records.is_empty() && records.len() == out_c {
        let (w, d) = (weights, depth);
        return channels_side_fused(&x, w, d, side, &sx, records, out, packed);
    }
    let mut rows = rows::<L>(out, out_c);
    let (entries, _) = params.0.as_chunks::<12>();
    let main_w = weights.chunks_exact(depth);
    let side_w = side.weights.chunks_exact(side.depth);
    for (co, ((wc, ws), entry)) in main_w.zip(side_w).zip(entries).enumerate() {
        let p = channel_params(entry);
        let acc = mac::<L>(&x, wc);
        let side_acc = mac::<L>(&sx, ws);
        let m = side.multipliers.get(co).ok_or(KernelError::Shape)?;
        for ((row, a), sa) in rows.iter_mut().zip(acc).zip(side_acc) {
            let slot = row.get_mut(co).ok_or(KernelError::Shape)?;
            *slot = conv_output(p.bias.wrapping_add(a), Some((sa, m)), p, quant);
        }
    }
    Ok(())
}

/// A split convolution's per-channel record for the fused block ([`Requants::Lanes`]): words
/// 0..8 the four pixels' offsets of the current run (little-endian `i64`s, the side input's
/// part included: [`Rescale::with_side`]), 8 and 9 the multiplier and shift of the channel's
/// [`Rescale`], 10 and 11 its offset, 12 the side multiplier. Words 8..13 are prepared once
/// per call ([`side_records`]), words 0..8 per run ([`side_offsets`]).
type SideRecord = [u32; 13];

/// The [`SideRecord`]s of a split convolution (side multipliers `multipliers`) whose
/// four-pixel runs take the fused block: every channel folded, the full int8 clamp, a main
/// depth of `8n` and four-pixel runs; an empty slice for every other convolution.
fn split_records<'r>(
    mem: &'r mut [MaybeUninit<SideRecord>; RESCALE_MAX],
    rq: Outputs<'_>,
    multipliers: Option<&I32Table<'_>>,
    depth: usize,
    max_lanes: usize,
) -> Result<&'r mut [SideRecord], KernelError> {
    let (Outputs::Folded(table, clamp), Some(m)) = (rq, multipliers) else {
        return Ok(&mut []);
    };
    if !clamp.is_full() || depth < 8 || !depth.is_multiple_of(8) || max_lanes != MAX_LANES {
        return Ok(&mut []);
    }
    let records = init_prefix(mem, table.len(), [0; 13]).ok_or(KernelError::Shape)?;
    side_records(table, m, records).ok_or(KernelError::Shape)?;
    Ok(records)
}

/// Fills words 8..13 of every channel's [`SideRecord`] from the folded table and the side
/// multipliers (`None` where a multiplier is missing).
fn side_records(
    table: &[Rescale],
    multipliers: &I32Table<'_>,
    records: &mut [SideRecord],
) -> Option<()> {
    for (c, (rec, r)) in records.iter_mut().zip(table).enumerate() {
        let [lo, hi, m, sz] = r.words();
        let side_m = multipliers.get(c)? as u32;
        let [.., w8, w9, w10, w11, w12] = rec;
        (*w8, *w9, *w10, *w11, *w12) = (m, sz, lo, hi, side_m);
    }
    Some(())
}

/// The four pixels' offsets of one channel from its side accumulators (words 0..8 of its
/// record).
#[inline(always)]
fn record_offsets(rec: &mut SideRecord, side_acc: [i32; 4]) {
    let [.., m, sz, lo, hi, side_m] = *rec;
    let r = Rescale::from_words([lo, hi, m, sz]);
    let (offsets, _) = rec.as_chunks_mut::<2>();
    for (o, a) in offsets.iter_mut().zip(side_acc) {
        let v = r.with_side(a, side_m as i32);
        *o = [v as u32, (v >> 32) as u32];
    }
}

/// Words 0..8 of every channel's record for this run: the side accumulators of the four
/// pixels (`sx`, side depth `side_depth`, weights `side_weights` back to back) as offsets. On
/// DSP targets one `asm!` block ([`side_offsets_asm`]) for the channels whose last block of
/// weights lies inside `side_weights`; the rest (the last channel or so) here.
fn side_offsets(
    sx: &Prepared<'_>,
    side_buf: &[u32],
    side_weights: &[i8],
    side_depth: usize,
    records: &mut [SideRecord],
) -> Result<(), KernelError> {
    #[cfg(yopo_arm_dsp)]
    let done = side_offsets_asm(side_buf, side_weights, side_depth, records).unwrap_or(0);
    #[cfg(not(yopo_arm_dsp))]
    let done = {
        let _ = side_buf;
        0
    };
    let rest = records.get_mut(done..).ok_or(KernelError::Shape)?;
    let weights = side_weights.get(done * side_depth..).unwrap_or(&[]);
    if weights.len() < rest.len() * side_depth {
        return Err(KernelError::Shape);
    }
    for (rec, wc) in rest.iter_mut().zip(weights.chunks_exact(side_depth)) {
        record_offsets(rec, mac::<4>(sx, wc));
    }
    Ok(())
}

/// [`side_offsets`] as one `asm!` block for the first channels: per channel `nb = pad8(depth)
/// / 8` blocks of the side buffer (zero past the depth, so the weight bytes read past the
/// channel's own, which belong to the next channel, add nothing), the weight pointer stepped
/// back to the next channel, then per pixel `LDRD` of the channel's offset, `SMLAL` with the
/// side multiplier, `STRD`: 53 instructions per channel for a depth of 9. Returns how many
/// channels it did: those whose `8 nb` weight bytes lie inside `side_weights`; `None` where
/// the buffer has fewer than `nb` blocks.
#[cfg(yopo_arm_dsp)]
#[inline(always)]
fn side_offsets_asm(
    side_buf: &[u32],
    side_weights: &[i8],
    side_depth: usize,
    records: &mut [SideRecord],
) -> Option<usize> {
    let nb = pad8(side_depth) / 8;
    let read = nb * 8;
    let blocks = side_buf.as_chunks::<16>().0.get(..nb)?;
    if nb == 0 || side_weights.len() < read {
        return None;
    }
    let k = ((side_weights.len() - read) / side_depth + 1).min(records.len());
    let recs = records.get_mut(..k)?;
    if recs.is_empty() {
        return Some(0);
    }
    let end = recs.as_mut_ptr().wrapping_add(k);
    let rewind = read - side_depth;
    // SAFETY: the loop runs once per record, `k >= 1` times: it stops when `rp`, advanced 52
    // bytes (one `SideRecord`) per channel from `recs`' start, reaches `end = recs + k`.
    // Channel `c` reads `nb` blocks of 64 bytes from `blocks`' start (reloaded from the stack;
    // `blocks` has `nb` blocks, checked; 4-aligned for `ldrd`) and `8 nb` weight bytes through
    // `wp` (`ldr` post-incremented), which then steps back `rewind` bytes: so channel `c` reads
    // `side_weights[c d .. c d + 8 nb]`, inside the slice for `c < k` by the choice of `k`.
    // It reads words 10..13 of `recs[c]` (`ldrd` at 40, `ldr` at 48) and writes words 0..8
    // (`strd` at 0, 8, 16, 24); records are `[u32; 13]`, 4-aligned. The block's own 16 bytes
    // below `sp` hold the end, `rewind`, the buffer pointer and the loop count, popped before
    // it ends. Every register written is a declared output; flags clobbered (`lsrs`, `subs`,
    // `cmp`, the sticky Q flag).
    unsafe {
        core::arch::asm!(
            channel_mac_head!(),
            "ldr {w}, [sp, #4]",
            "sub {wp}, {wp}, {w}",
            "ldr {xo}, [{rp}, #48]",
            "ldrd {w}, {we}, [{rp}, #40]",
            "smlal {w}, {we}, {a0}, {xo}",
            "strd {w}, {we}, [{rp}, #0]",
            "ldrd {w}, {we}, [{rp}, #40]",
            "smlal {w}, {we}, {a1}, {xo}",
            "strd {w}, {we}, [{rp}, #8]",
            "ldrd {w}, {we}, [{rp}, #40]",
            "smlal {w}, {we}, {a2}, {xo}",
            "strd {w}, {we}, [{rp}, #16]",
            "ldrd {w}, {we}, [{rp}, #40]",
            "smlal {w}, {we}, {a3}, {xo}",
            "strd {w}, {we}, [{rp}, #24]",
            "add {rp}, {rp}, #52",
            "ldr {w}, [sp]",
            "cmp {rp}, {w}",
            "bne 1b",
            "add sp, sp, #16",
            wp = inout(reg) side_weights.as_ptr() => _,
            xp = inout(reg) blocks.as_ptr() => _,
            n = inout(reg) nb - 1 => _,
            rp = inout(reg) recs.as_mut_ptr() => _,
            w = out(reg) _,
            we = out(reg) _,
            xe = out(reg) _,
            xo = out(reg) _,
            a0 = inout(reg) end => _,
            a1 = inout(reg) rewind => _,
            a2 = out(reg) _,
            a3 = out(reg) _,
        );
    }
    Some(k)
}

/// [`channels_side`] for four pixels of a layer with the full int8 clamp, every channel
/// folded: the side accumulators become the pixels' offsets in the channels' records
/// ([`side_offsets`]), then [`pack_channels`] runs the main part with them;
/// [`store_packed`] stores all channels.
#[allow(clippy::too_many_arguments)]
fn channels_side_fused(
    x: &Prepared<'_>,
    weights: &[i8],
    depth: usize,
    side: SideRun<'_>,
    sx: &Prepared<'_>,
    records: &mut [SideRecord],
    out: &mut [i8],
    buf: &mut [u32],
) -> Result<(), KernelError> {
    let out_c = records.len();
    let packed = buf.get_mut(..out_c).ok_or(KernelError::Shape)?;
    side_offsets(sx, side.buf, side.weights, side.depth, records)?;
    pack_channels::<false>(x, weights, depth, Requants::Lanes(records), packed)?;
    store_run(packed, out, out_c)
}

/// One operand of the convolution (main or side input) as the im2col step sees it.
#[derive(Clone, Copy)]
struct Operand<'a> {
    input: &'a [i8],
    in_c: usize,
    zp: i32,
    /// `kernel_h * kernel_w * in_c`.
    depth: usize,
}

/// Group `i` of `src` (four int8 values) to the word pair `dst[i * stride .. i * stride + 2]`
/// as `[x0 - zp, x2 - zp] [x1 - zp, x3 - zp]` (`neg_zp` = `-zp` in both lanes).
#[inline(always)]
fn widen_groups(
    src: &[[i8; 4]],
    dst: &mut [u32],
    stride: usize,
    neg_zp: u32,
) -> Result<(), KernelError> {
    let Some(last) = src.len().checked_sub(1) else {
        return Ok(());
    };
    let dst = dst.get_mut(..last * stride + 2).ok_or(KernelError::Shape)?;
    widen_groups_checked(src, dst, stride, neg_zp);
    Ok(())
}

/// [`widen_groups`] after the length check: `src` is not empty and `dst.len() ==
/// (src.len() - 1) * stride + 2`.
#[cfg(not(yopo_arm_dsp))]
#[inline(always)]
fn widen_groups_checked(src: &[[i8; 4]], dst: &mut [u32], stride: usize, neg_zp: u32) {
    use super::insn::{sxtab16, sxtab16_ror8};
    for (d, s) in dst.chunks_mut(stride).zip(src) {
        let v: u32 = bytemuck::must_cast(*s);
        if let [even, odd, ..] = d {
            *even = sxtab16(neg_zp, v);
            *odd = sxtab16_ror8(neg_zp, v);
        }
    }
}

/// [`widen_groups`] after the length check, as one `asm!` loop: `LDR`, 2 `SXTAB16`, `STRD`,
/// pointer step, `SUBS`, `BNE` = 7 instructions per group.
#[cfg(yopo_arm_dsp)]
#[inline(always)]
fn widen_groups_checked(src: &[[i8; 4]], dst: &mut [u32], stride: usize, neg_zp: u32) {
    let n = src.len();
    if n == 0 || dst.len() != (n - 1) * stride + 2 {
        return;
    }
    // SAFETY: the loop runs `n >= 1` times. Iteration `i` reads the 4 bytes of `src[i]`
    // (`ldr` post-incremented by 4; unaligned `ldr` is architectural on Armv7-M) and writes
    // the two words `dst[i * stride]`, `dst[i * stride + 1]` (`strd` at a 4-aligned address,
    // as `dst` is a `u32` slice; then the pointer advances by `stride` words). The last pair
    // ends at word `(n - 1) * stride + 2 == dst.len()`, checked above, so every access is
    // inside the two slices, which do not overlap (`&` and `&mut`). The registers written
    // are declared outputs; no stack; flags clobbered (`subs`), the default.
    unsafe {
        core::arch::asm!(
            "2:",
            "ldr {v}, [{sp_}], #4",
            "sxtab16 {e}, {off}, {v}",
            "sxtab16 {o}, {off}, {v}, ror #8",
            "strd {e}, {o}, [{dp}]",
            "add {dp}, {dp}, {step}",
            "subs {n}, {n}, #1",
            "bne 2b",
            sp_ = inout(reg) src.as_ptr() => _,
            dp = inout(reg) dst.as_mut_ptr() => _,
            n = inout(reg) n => _,
            step = in(reg) stride * 4,
            off = in(reg) neg_zp,
            v = out(reg) _,
            e = out(reg) _,
            o = out(reg) _,
            options(nostack),
        );
    }
}

/// The first input pixel (`iy * in_w + ix`) of output pixel `pixel`'s window where it lies
/// wholly inside the input (no padded tap), else `None`.
#[inline(always)]
fn inner_window(g: &ConvGeometry, pixel: usize) -> Option<usize> {
    let (oy, ox) = (pixel / g.out_w, pixel % g.out_w);
    let iy = (oy * g.stride).checked_sub(g.pad_top)?;
    let ix = (ox * g.stride).checked_sub(g.pad_left)?;
    if iy + g.kernel_h > g.in_h || ix + g.kernel_w > g.in_w {
        return None;
    }
    Some(iy * g.in_w + ix)
}

/// Zeros lane `lane` of a four-lane buffer: both words of every group.
#[inline(always)]
fn zero_lane(buf: &mut [u32], lane: usize) {
    for group in buf.chunks_exact_mut(2 * MAX_LANES) {
        if let Some(pair) = group.get_mut(2 * lane..2 * lane + 2) {
            pair.fill(0);
        }
    }
}

/// Writes the `x - zp` window of an output pixel whose taps all lie inside the input
/// (`first`: its first input pixel, from [`inner_window`]) into lane `lane` of a four-lane
/// buffer, for `in_c % 4 == 0`: `kernel_h` spans of `kernel_w * in_c` contiguous values,
/// `in_w * in_c` apart, widened group by group. It writes every word of the lane's `depth / 4`
/// groups; the depth padding of a depth of `8n + 4` (the second half of the last block) is
/// left as it is, since no kernel reads it (their 4-value tails read the first half only).
fn widen_window(
    g: &ConvGeometry,
    op: &Operand<'_>,
    first: usize,
    lane: usize,
    buf: &mut [u32],
) -> Result<(), KernelError> {
    let span = g.kernel_w * op.in_c;
    let row = g.in_w * op.in_c;
    let groups = span / 4;
    let start = first * op.in_c;
    let len = g.kernel_h.checked_sub(1).ok_or(KernelError::Shape)? * row + span;
    let src = op.input.get(start..start + len).ok_or(KernelError::Shape)?;
    let total = g.kernel_h * groups;
    if groups == 0 || row < span || total != op.depth / 4 {
        return Err(KernelError::Shape);
    }
    let lane_words = 2 * lane;
    let dst = buf
        .get_mut(lane_words..lane_words + (total - 1) * 2 * MAX_LANES + 2)
        .ok_or(KernelError::Shape)?;
    let neg_zp = ((-op.zp) as u16 as u32) * 0x1_0001;
    widen_rows(src, row, groups, g.kernel_h, dst, neg_zp);
    Ok(())
}

/// [`widen_window`] after its checks: `rows` spans of `groups` groups, the span of row `r` at
/// `src[r * row..]`, group `k` of the window (`r * groups + j`) to words `dst[8k]`,
/// `dst[8k + 1]`. `src` is `(rows - 1) * row + 4 * groups` values, `dst` `8 * (rows *
/// groups - 1) + 2` words, `rows` and `groups` are at least 1.
#[cfg(not(yopo_arm_dsp))]
#[inline(always)]
fn widen_rows(src: &[i8], row: usize, groups: usize, rows: usize, dst: &mut [u32], neg_zp: u32) {
    use super::insn::{sxtab16, sxtab16_ror8};
    let spans = (0..rows).filter_map(|r| src.get(r * row..r * row + 4 * groups));
    let values = spans.flat_map(|s| s.as_chunks::<4>().0);
    for (d, v) in dst.chunks_mut(2 * MAX_LANES).zip(values) {
        let v: u32 = bytemuck::must_cast(*v);
        if let [even, odd, ..] = d {
            *even = sxtab16(neg_zp, v);
            *odd = sxtab16_ror8(neg_zp, v);
        }
    }
}

/// [`widen_rows`] as one `asm!` block: per row one group alone if `groups` is odd, then two
/// groups per step (2 `LDR`, 4 `SXTAB16`, 2 `STRD`, `SUBS`, `BNE`: 5 instructions per 4
/// values).
#[cfg(yopo_arm_dsp)]
#[inline(always)]
fn widen_rows(src: &[i8], row: usize, groups: usize, rows: usize, dst: &mut [u32], neg_zp: u32) {
    if rows == 0
        || groups == 0
        || row < 4 * groups
        || src.len() != (rows - 1) * row + 4 * groups
        || dst.len() != 2 * MAX_LANES * (rows * groups - 1) + 2
    {
        return;
    }
    // SAFETY: the outer loop runs `rows >= 1` times, the inner steps `groups >= 1` groups per
    // row. Row `r` reads the `4 * groups` bytes `src[r * row..r * row + 4 * groups]` (`ldr`
    // post-incremented by 4; unaligned `ldr` is architectural on Armv7-M; then `s` skips
    // `row - 4 * groups` bytes to the next row), in bounds as `src.len() == (rows - 1) * row
    // + 4 * groups` (checked). Group `k` of the window writes `dst[8k]` and `dst[8k + 1]`
    // (`strd` post-incremented by 32 bytes; `dst` is a `u32` slice, 4-aligned as `strd`
    // needs); the last, `k = rows * groups - 1`, ends at `dst.len()` (checked). The slices do
    // not overlap (`&` and `&mut`). Every register written is a declared output; no stack;
    // flags clobbered (`tst`, `lsrs`, `subs`).
    unsafe {
        core::arch::asm!(
            "1:",
            "mov {n}, {groups}",
            "tst {n}, #1",
            "beq 3f",
            "ldr {v}, [{s}], #4",
            "sxtab16 {e}, {off}, {v}",
            "sxtab16 {o}, {off}, {v}, ror #8",
            "strd {e}, {o}, [{d}], #32",
            "3:",
            "lsrs {n}, {n}, #1",
            "beq 4f",
            "2:",
            "ldr {v}, [{s}], #4",
            "ldr {v2}, [{s}], #4",
            "sxtab16 {e}, {off}, {v}",
            "sxtab16 {o}, {off}, {v}, ror #8",
            "strd {e}, {o}, [{d}], #32",
            "sxtab16 {e}, {off}, {v2}",
            "sxtab16 {o}, {off}, {v2}, ror #8",
            "strd {e}, {o}, [{d}], #32",
            "subs {n}, {n}, #1",
            "bne 2b",
            "4:",
            "add {s}, {s}, {skip}",
            "subs {rows}, {rows}, #1",
            "bne 1b",
            s = inout(reg) src.as_ptr() => _,
            d = inout(reg) dst.as_mut_ptr() => _,
            rows = inout(reg) rows => _,
            groups = in(reg) groups,
            skip = in(reg) row - 4 * groups,
            off = in(reg) neg_zp,
            n = out(reg) _,
            v = out(reg) _,
            v2 = out(reg) _,
            e = out(reg) _,
            o = out(reg) _,
            options(nostack),
        );
    }
}

/// Writes the reordered `x - zp` window of output pixel `pixel` into lane `lane` of `buf`,
/// whose groups of four depth values are `2 * lanes` words apart. `buf` must be zeroed
/// (padded taps are left at 0).
fn im2col(
    g: &ConvGeometry,
    op: &Operand<'_>,
    pixel: usize,
    lane: usize,
    lanes: usize,
    buf: &mut [u32],
) -> Result<(), KernelError> {
    let (oy, ox) = (pixel / g.out_w, pixel % g.out_w);
    let (ky_lo, ky_hi, sy) = clip(oy, g.stride, g.pad_top, g.kernel_h, g.in_h);
    let (kx_lo, kx_hi, sx) = clip(ox, g.stride, g.pad_left, g.kernel_w, g.in_w);
    let span = (kx_hi - kx_lo) * op.in_c;
    if span == 0 {
        return Ok(());
    }
    let stride_words = 2 * lanes;
    // -zp in both 16-bit lanes: SXTAB16 adds it to the sign-extended bytes.
    let neg_zp = ((-op.zp) as u16 as u32) * 0x1_0001;
    for ky in ky_lo..ky_hi {
        let iy = sy + ky - g.pad_top;
        let ix = sx + kx_lo - g.pad_left;
        let src_start = (iy * g.in_w + ix) * op.in_c;
        let src = op
            .input
            .get(src_start..src_start + span)
            .ok_or(KernelError::Shape)?;
        // Depth index of the first value of this row span.
        let k0 = (ky * g.kernel_w + kx_lo) * op.in_c;
        if op.in_c.is_multiple_of(4) {
            // Whole groups: k0 and span are multiples of 4.
            let (src4, _) = src.as_chunks::<4>();
            let first = (k0 / 4) * stride_words + 2 * lane;
            let dst = buf.get_mut(first..).ok_or(KernelError::Shape)?;
            widen_groups(src4, dst, stride_words, neg_zp)?;
        } else {
            let halves: &mut [i16] = bytemuck::must_cast_slice_mut(buf);
            for (j, &x) in src.iter().enumerate() {
                let k = k0 + j;
                let (grp, r) = (k / 4, k % 4);
                // Value r of a group sits in word r & 1 (even / odd), lane r >> 1.
                let h = ((grp * stride_words + 2 * lane + (r & 1)) << 1) | (r >> 1);
                let slot = halves.get_mut(h).ok_or(KernelError::Shape)?;
                *slot = (x as i16).wrapping_sub(op.zp as i16);
            }
        }
    }
    Ok(())
}

/// The residual add's loop on DSP targets, for a ReLU or linear output of a requantization
/// with `total_shift >= 32`: the same bytes as [`crate::nn::fast::add`]'s Rust loop (each
/// element `out.output(ta[a].saturating_add(tb[b]))`). `false` (nothing written) for other
/// requantizations or unequal lengths.
///
/// The requantization without the 64-bit product: with `e = total_shift - 32 >= 1`,
/// `floor((s * M + 2^(total_shift - 1)) / 2^32) = floor(s * M / 2^32) + 2^(e - 1)`, which is
/// `SMMLA` with `2^(e - 1)` as the accumulator, then `ASR #e`; with `e = 0` it is `SMMLAR` (the
/// rounding high word) with 0.
/// The clamp is the fused blocks' `USAT #8` / `SSAT #9`, add the zero point, `SSAT #8`.
/// 15 instructions per element.
#[cfg(yopo_arm_dsp)]
pub fn add(
    ta: &[i32; 256],
    tb: &[i32; 256],
    out: &Requant,
    a: &[i8],
    b: &[i8],
    output: &mut [i8],
) -> bool {
    let n = output.len();
    if n == 0 || a.len() != n || b.len() != n || out.total_shift < 32 || out.bias != 0 {
        return false;
    }
    use crate::nn::requantize::Activation;
    let relu = match out.clamp().activation() {
        Activation::Relu => true,
        Activation::Linear => false,
        Activation::Other => return false,
    };
    // Both tables in one, `tb` 1024 bytes after `ta`.
    let mut table = [0i32; 512];
    let (t0, t1) = table.split_at_mut(256);
    t0.copy_from_slice(ta);
    t1.copy_from_slice(tb);
    let e = out.total_shift - 32;
    let r = if e == 0 { 0 } else { 1i32 << (e - 1) };
    macro_rules! add_loop {
        ($sat:literal, $bits:literal, $scale:literal) => {
            // SAFETY: the loop runs `n >= 1` times; iteration `i` reads `a[i]` and `b[i]`
            // (`ldrb` post-incremented; `a.len() == b.len() == n`, checked) and the table words
            // `table[a[i] as u8]` and `table[256 + b[i] as u8]` (byte indices, so below 512:
            // the table is 512 words), and writes `output[i]` (`strb` post-incremented;
            // `output.len() == n`). The slices do not overlap (`&` and `&mut`). Registers
            // written are declared outputs; no stack; flags clobbered (`subs`, the sticky Q
            // flag of `QADD`/`SSAT`/`USAT`).
            unsafe {
                core::arch::asm!(
                    "2:",
                    "ldrb {x}, [{pa}], #1",
                    "ldrb {y}, [{pb}], #1",
                    "ldr {x}, [{t}, {x}, lsl #2]",
                    "add {y}, {t}, {y}, lsl #2",
                    "ldr {y}, [{y}, #1024]",
                    "qadd {x}, {x}, {y}",
                    $scale,
                    "asr {x}, {x}, {e}",
                    concat!($sat, " {x}, ", $bits, ", {x}"),
                    "add {x}, {x}, {zp}",
                    "ssat {x}, #8, {x}",
                    "strb {x}, [{po}], #1",
                    "subs {n}, {n}, #1",
                    "bne 2b",
                    pa = inout(reg) a.as_ptr() => _,
                    pb = inout(reg) b.as_ptr() => _,
                    po = inout(reg) output.as_mut_ptr() => _,
                    n = inout(reg) n => _,
                    t = in(reg) table.as_ptr(),
                    m = in(reg) out.multiplier,
                    r = in(reg) r,
                    e = in(reg) e,
                    zp = in(reg) out.out_zp,
                    x = out(reg) _,
                    y = out(reg) _,
                    options(nostack),
                );
            }
        };
    }
    match (relu, e == 0) {
        (true, false) => add_loop!("usat", "#8", "smmla {x}, {x}, {m}, {r}"),
        (true, true) => add_loop!("usat", "#8", "smmlar {x}, {x}, {m}, {r}"),
        (false, false) => add_loop!("ssat", "#9", "smmla {x}, {x}, {m}, {r}"),
        (false, true) => add_loop!("ssat", "#9", "smmlar {x}, {x}, {m}, {r}"),
    }
    true
}

/// DSP 2-D convolution; same contract and same output bytes as
/// [`crate::nn::reference::conv2d`]. Returns [`KernelError::Shape`] also when the window is
/// deeper than [`MAX_DEPTH`] (see [`supports`]).
pub fn conv2d(
    g: &ConvGeometry,
    quant: &ConvQuant,
    input: &[i8],
    weights: &[i8],
    params: ParamTable<'_>,
    side: Option<&SideOperand<'_>>,
    output: &mut [i8],
) -> Result<(), KernelError> {
    g.check(quant, input, weights, &params, side, output)?;
    if !supports(g, side) {
        return Err(KernelError::Shape);
    }
    // `check` bounded `out_c * taps * in_c` by the weight slice length: no overflow below.
    let taps = g.kernel_h * g.kernel_w;
    let main = Operand {
        input,
        in_c: g.in_c,
        zp: quant.in_zp,
        depth: taps * g.in_c,
    };
    let side_op = side.map(|s| {
        let op = Operand {
            input: s.input,
            in_c: s.in_c,
            zp: s.in_zp,
            depth: taps * s.in_c,
        };
        (op, s.weights, &s.multipliers)
    });
    let main_pad = pad8(main.depth);
    let side_pad = side_op.map_or(0, |(s, _, _)| pad8(s.depth));
    let max_lanes = lanes_for(main_pad + side_pad);
    // The stack buffers are sized for the largest layer; only what this layer uses is
    // initialized (`init_prefix`), once per call.
    let mut buf_mem = [const { MaybeUninit::<u32>::uninit() }; BUF_WORDS];
    let used_max = (main_pad + side_pad) * max_lanes / 2;
    let buf = init_prefix(&mut buf_mem, used_max, 0).ok_or(KernelError::Shape)?;
    // 3. (prepared) The requantization of every channel, once per call (layers wider than
    // the table requantize from their parameters).
    let mut table_mem = [const { MaybeUninit::<Rescale>::uninit() }; RESCALE_MAX];
    let kept = g.out_c.min(RESCALE_MAX);
    let table = init_prefix(&mut table_mem, kept, Rescale::default()).ok_or(KernelError::Shape)?;
    // The packed outputs of a run's channels (see [`channels_fused`]).
    let mut packed_mem = [const { MaybeUninit::<u32>::uninit() }; RESCALE_MAX];
    let packed = init_prefix(&mut packed_mem, kept, 0).ok_or(KernelError::Shape)?;
    let folded = match side_op {
        None => fold_all(&params, quant, g.out_c, main.depth, table),
        Some((s, _, m)) => fold_all_pair(&params, quant, g.out_c, (main.depth, s.depth), m, table),
    };
    let rq = match folded {
        Some(t) => Outputs::Folded(t, requant(&ChannelParams::default(), quant).clamp()),
        None => Outputs::Params(&params, quant),
    };
    // A split convolution's records where its four-pixel runs take the fused block (13 KiB
    // of stack); empty otherwise.
    let mut rec_mem = [const { MaybeUninit::<SideRecord>::uninit() }; RESCALE_MAX];
    let records = split_records(
        &mut rec_mem,
        rq,
        side_op.map(|(_, _, m)| m),
        main.depth,
        max_lanes,
    )?;
    let split_fused = !records.is_empty();

    // Runs of four pixels whose windows lie inside the input skip the zero fill and widen
    // whole kernel rows (`widen_window`).
    let inner_ok = side_op.is_none() && main.in_c.is_multiple_of(4) && max_lanes == MAX_LANES;
    let out_c = g.out_c;
    let pixels_total = g.out_h * g.out_w;
    let mut pixel = 0;
    let mut rest: &mut [i8] = output;
    while pixel < pixels_total {
        let pixels = max_lanes.min(pixels_total - pixel);
        let (this, tail) = rest
            .split_at_mut_checked(pixels * out_c)
            .ok_or(KernelError::Shape)?;
        rest = tail;
        // A folded split convolution's short run (the last three pixels of a 3 x 5 head)
        // goes through the four-pixel block with an empty lane: its side pass and
        // requantization cost less than the per-output Rust path saves in MACs.
        let lanes = if pixels == 3 && split_fused {
            MAX_LANES
        } else {
            pixels
        };

        // 1. im2col of the main (and side) operand for `pixels` pixels in `lanes` lanes.
        let used = (main_pad + side_pad) * lanes / 2;
        let region = buf.get_mut(..used).ok_or(KernelError::Shape)?;
        let (main_buf, side_buf) = region
            .split_at_mut_checked(main_pad * lanes / 2)
            .ok_or(KernelError::Shape)?;
        if lanes == MAX_LANES && inner_ok {
            // Pixels whose windows lie inside the input widen whole rows; the others (at the
            // image's border) zero their lane and gather their taps.
            for lane in 0..MAX_LANES {
                match inner_window(g, pixel + lane) {
                    Some(first) => widen_window(g, &main, first, lane, main_buf)?,
                    None => {
                        zero_lane(main_buf, lane);
                        im2col(g, &main, pixel + lane, lane, lanes, main_buf)?;
                    }
                }
            }
        } else {
            main_buf.fill(0);
            side_buf.fill(0);
            for lane in 0..pixels {
                im2col(g, &main, pixel + lane, lane, lanes, main_buf)?;
                if let Some((s, _, _)) = &side_op {
                    im2col(g, s, pixel + lane, lane, lanes, side_buf)?;
                }
            }
        }
        let (main_buf, side_buf): (&[u32], &[u32]) = (main_buf, side_buf);

        // 2. Multiply-accumulate per output channel, 3. requantize.
        let side_run = side_op.map(|(s, w, m)| SideRun {
            buf: side_buf,
            weights: w,
            depth: s.depth,
            multipliers: m,
        });
        let (w, d, pr) = (weights, main.depth, &params);
        match (lanes, side_run) {
            (4, None) => channels::<4>(main_buf, w, d, rq, out_c, this, packed),
            (3, None) => channels::<3>(main_buf, w, d, rq, out_c, this, packed),
            (2, None) => channels::<2>(main_buf, w, d, rq, out_c, this, packed),
            (_, None) => channels::<1>(main_buf, w, d, rq, out_c, this, packed),
            (4, Some(s)) => {
                channels_side::<4>(main_buf, w, d, s, pr, quant, out_c, this, packed, records)
            }
            (3, Some(s)) => {
                channels_side::<3>(main_buf, w, d, s, pr, quant, out_c, this, packed, records)
            }
            (2, Some(s)) => {
                channels_side::<2>(main_buf, w, d, s, pr, quant, out_c, this, packed, records)
            }
            (_, Some(s)) => {
                channels_side::<1>(main_buf, w, d, s, pr, quant, out_c, this, packed, records)
            }
        }?;
        pixel += pixels;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::requantize::{SHIFT_MAX, SHIFT_MIN};

    /// `Requant` against the reference's `conv_output` on random and extreme operands: every
    /// shift, any multiplier sign, accumulators at the `i32` ends, bounds inside and outside
    /// the `i8` range.
    #[test]
    fn requant_equals_conv_output() {
        let mut rng = fastrand::Rng::with_seed(0x5EED);
        let pick = |rng: &mut fastrand::Rng| match rng.u8(0..6) {
            0 => i32::MIN,
            1 => i32::MAX,
            2 => 0,
            3 => rng.i32(-1000..1000),
            _ => rng.i32(..),
        };
        for i in 0..200_000 {
            let p = ChannelParams {
                bias: pick(&mut rng),
                multiplier: if i % 3 == 0 {
                    pick(&mut rng)
                } else {
                    rng.i32((1 << 30)..=i32::MAX)
                },
                shift: if i % 5 == 0 {
                    rng.i32(-40..40)
                } else {
                    rng.i32(SHIFT_MIN..=SHIFT_MAX)
                },
            };
            let a = rng.i32(-300..300);
            let b = a + rng.i32(0..300);
            let q = ConvQuant {
                in_zp: 0,
                out_zp: rng.i32(-128..=127),
                act_min: a,
                act_max: b,
            };
            let acc = pick(&mut rng);
            let want = conv_output(p.bias.wrapping_add(acc), None, p, &q);
            let rq = requant(&p, &q);
            assert_eq!(rq.output(acc), want, "{p:?} {q:?} acc {acc}");
            // The run form, with this accumulator in every lane position.
            let others = [pick(&mut rng), pick(&mut rng), pick(&mut rng)];
            let lanes = [acc, others[0], others[1], others[2]];
            let got = rq.outputs(lanes);
            for (l, (&a, y)) in lanes.iter().zip(got).enumerate() {
                assert_eq!(y, rq.output(a), "lane {l} {p:?} {q:?} acc {a}");
            }
            assert_eq!(rq.outputs([acc]), [want]);
        }
    }
}
