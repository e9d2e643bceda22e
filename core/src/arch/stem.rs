//! Single-input-channel convolution (the depth stem) with `SMLAD`, without im2col.
//!
//! The general kernel ([`super::dsp`]) builds an im2col column of `kernel_h * kernel_w *
//! in_c` values per output pixel. With one input channel that column is only 25 values (5 x
//! 5), gathered value by value, and serves few output channels: its cost per MAC is several
//! times the multiply-accumulate's. This kernel shares the widening instead:
//!
//! 1. **Widened rows.** Each input row is widened once into q15 pairs of adjacent padded
//!    columns, `[x(2k) - zp, x(2k + 1) - zp]` (padding columns are 0, the real zero). A stride
//!    of 1 needs a second copy shifted by one column (`[x(2k + 1), x(2k + 2)]`) so that every
//!    pixel's window starts on a word. Rows live in a ring of `kernel_h` slots keyed by input
//!    row, so consecutive output rows reuse them.
//! 2. **Weights in pairs.** Each output channel's kernel row is packed once per call into
//!    `words = ceil(kernel_w / 2)` q15 pairs `[w(2j), w(2j + 1)]`, the last one padded with a
//!    zero weight (which multiplies whatever pixel lies there: exact, `0 * x = 0`). The stem's
//!    weights are 400 bytes, so this costs a few hundred instructions per inference.
//! 3. **One output channel x four pixels.** For each valid kernel row, `words` weight pairs
//!    against each pixel's `words` input pairs: with stride 2 the four windows overlap, and
//!    the row's `words + 3` input words feed all four (a 5-wide row: 3 weight loads, 6 input
//!    loads, 12 `SMLAD` for 20 MACs). Then requantize with [`Requant`], exactly as
//!    [`conv_output`] does.
//!
//! Exact for the same reason as the im2col kernel: `SMLAD` sums `(x - zp) * w` products
//! (each at most `255 * 128`) modulo `2^32`, and wrapping addition does not depend on the
//! order. The host tests run it with the instruction models against
//! [`crate::nn::reference::conv2d`]; the firmware `kernels` binary with the real instruction.
//!
//! **The fused path.** 5 x 5 (and 5 x 6) kernels at stride 2 (both shipped stems) of layers
//! with the full int8 clamp whose requantization folds ([`Requant::fold`]) run every channel
//! of a four-pixel run in one `asm!` block (`pack_channels_asm`). Each padded input row is
//! widened once into a ring of 96-word slots, twice (slots `v % 5` and `v % 5 + 5`), so the
//! five kernel rows of an output row are five consecutive slots and a run's windows are one
//! span of the ring: the block reads every row at immediate offsets from one pointer. Per
//! kernel row one `LDM` of the 3 weight pairs, 6 input words, 12 `SMLAD` (19 instructions
//! for 20 MACs), then the four outputs' requantization of [`super::dsp`]'s fused block, read
//! from the channel's entry right after its weights, and one store of the packed outputs per
//! channel. The block reads memory through pointers taken from the ring span and the weight
//! table, whose lengths are checked before it, and stores only the packed words (its
//! `SAFETY` comment). Everything else here is safe Rust on checked slices around [`smlad`].

use super::dsp::{channel_params, requant};
use super::insn::smlad;
use crate::nn::fast::clip;
use crate::nn::graph::ParamTable;
use crate::nn::reference::{ConvGeometry, ConvQuant, KernelError, SideOperand};
use crate::nn::requantize::{max_abs_acc, Requant};

/// Widest kernel row this kernel accepts (4 weight pairs).
pub const MAX_KERNEL_W: usize = 8;

/// Tallest kernel (ring slots).
pub const MAX_KERNEL_H: usize = 8;

/// The ring of widened input rows, in words: 4 KiB of stack, 160-wide rows for kernels up
/// to 5 x 5 at stride 1 (two copies) or 12 rows at stride 2.
pub const RING_WORDS: usize = 1024;

/// Packed kernel rows (`out_c * kernel_h`), up to 4 KiB of stack (16 channels of 5 x 5 use
/// 80 rows of 3 words).
pub const WEIGHT_ROWS: usize = 256;

/// Zero words after each widened copy, so that every run reads a fixed-size window of
/// [`WINDOW`] words (the last run's window reaches past the row into them).
const SLACK: usize = WINDOW;

/// Words of one kernel row a run reads from its first pixel on: at most `LANES + 4 - 1`.
const WINDOW: usize = 8;

/// Output pixels per multiply-accumulate step.
const LANES: usize = 4;

/// Geometry the kernel derives once per call.
#[derive(Clone, Copy)]
struct Layout {
    /// Weight pairs per kernel row, `ceil(kernel_w / 2)`.
    words: usize,
    /// Widened copies of a row: 1 for even strides, 2 (column offsets 0 and 1) for odd.
    copies: usize,
    /// Words per widened copy: covers every pixel's window, plus [`SLACK`].
    row_words: usize,
}

fn layout(g: &ConvGeometry) -> Option<Layout> {
    let words = g.kernel_w.div_ceil(2);
    let copies = if g.stride.is_multiple_of(2) { 1 } else { 2 };
    // The last pixel's window starts at padded column `(out_w - 1) * stride`, word
    // `start / 2`, and spans `words` words.
    let last_start = g.out_w.checked_sub(1)?.checked_mul(g.stride)?;
    let row_words = (last_start / 2).checked_add(words)?.checked_add(SLACK)?;
    Some(Layout {
        words,
        copies,
        row_words,
    })
}

/// Whether [`conv2d`] takes this convolution: one input channel, no side input, stride 1 or
/// 2, a kernel of at most [`MAX_KERNEL_H`] x [`MAX_KERNEL_W`], at most [`MAX_OUT_C`] output
/// channels, and the ring and the weight pairs within their stack buffers. [`crate::nn::fast::conv2d`] dispatches here on DSP
/// targets.
pub fn supports(g: &ConvGeometry, side: Option<&SideOperand<'_>>) -> bool {
    if side.is_some()
        || g.in_c != 1
        || !(1..=2).contains(&g.stride)
        || g.kernel_w == 0
        || g.kernel_w > MAX_KERNEL_W
        || g.kernel_h == 0
        || g.kernel_h > MAX_KERNEL_H
    {
        return false;
    }
    let Some(l) = layout(g) else {
        return false;
    };
    let ring = g
        .kernel_h
        .saturating_mul(l.copies)
        .saturating_mul(l.row_words);
    ring <= RING_WORDS && g.out_c <= MAX_OUT_C && g.out_c.saturating_mul(g.kernel_h) <= WEIGHT_ROWS
}

/// Two q15 lanes, `lo` in bits 0..16.
#[inline(always)]
fn pack(lo: i32, hi: i32) -> u32 {
    (lo as u16 as u32) | ((hi as u16 as u32) << 16)
}

/// Widens input row `row` (`in_w` int8 values) into `dst` (`copies * row_words` words):
/// copy `c`, word `k` = `[q(2k + c), q(2k + c + 1)]` with `q(col) = x(col - pad_left) - zp`
/// inside the row and 0 in the padding.
fn widen_row(row: &[i8], pad_left: usize, zp: i32, lay: &Layout, dst: &mut [u32]) {
    let q = |col: usize| -> i32 {
        col.checked_sub(pad_left)
            .and_then(|i| row.get(i))
            .map_or(0, |&x| x as i32 - zp)
    };
    for (c, copy) in dst.chunks_exact_mut(lay.row_words).enumerate() {
        // Words whose two columns are both inside the row: `2k + c >= pad_left` and
        // `2k + c + 1 < pad_left + row.len()`; they take adjacent input values, pairwise.
        let first = (pad_left.saturating_sub(c)).div_ceil(2);
        let start = (2 * first + c).saturating_sub(pad_left);
        let inner = row.get(start..).unwrap_or(&[]).len() / 2;
        let inner = inner.min(copy.len().saturating_sub(first));
        for (k, w) in copy.iter_mut().enumerate().take(first) {
            *w = pack(q(2 * k + c), q(2 * k + c + 1));
        }
        let src = row.get(start..start + 2 * inner).unwrap_or(&[]);
        let mid = copy.get_mut(first..first + inner).unwrap_or(&mut []);
        widen_pairs(src, mid, zp);
        // Then the word that straddles the row's end, if any, and zeros: every later word's
        // two columns are past the row (`2k + c >= pad_left + row.len()`).
        let zeros = (pad_left + row.len()).saturating_sub(c).div_ceil(2);
        let zeros = zeros.clamp(first + inner, copy.len());
        for (k, w) in copy.iter_mut().enumerate().take(zeros).skip(first + inner) {
            *w = pack(q(2 * k + c), q(2 * k + c + 1));
        }
        copy.get_mut(zeros..).unwrap_or(&mut []).fill(0);
    }
}

/// Word `k` of `dst` = `[src(2k) - zp, src(2k + 1) - zp]` (`src` is `2 * dst.len()` values).
#[cfg(not(yopo_arm_dsp))]
#[inline(always)]
fn widen_pairs(src: &[i8], dst: &mut [u32], zp: i32) {
    for (w, xs) in dst.iter_mut().zip(src.chunks_exact(2)) {
        if let [a, b] = *xs {
            *w = pack(a as i32 - zp, b as i32 - zp);
        }
    }
}

/// [`widen_pairs`] with one `asm!` loop for two words at a time (`LDR` of four values, two
/// `SXTAB16` with `-zp`, `PKHBT`/`PKHTB` back into adjacent pairs, `STRD`: 8 instructions for
/// two words); an odd last word in Rust.
#[cfg(yopo_arm_dsp)]
#[inline(always)]
fn widen_pairs(src: &[i8], dst: &mut [u32], zp: i32) {
    let (d2, d_rest) = dst.as_chunks_mut::<2>();
    let (s4, s_rest) = src.as_chunks::<4>();
    let n = d2.len();
    if n > 0 && s4.len() >= n {
        let neg_zp = ((-zp) as u16 as u32) * 0x1_0001;
        // SAFETY: the loop runs `n >= 1` times; iteration `i` reads the 4 bytes `s4[i]`
        // (`ldr` post-incremented; unaligned `ldr` is architectural on Armv7-M) and writes the
        // two words `d2[i]` (`strd` post-incremented by 8; `d2` is a `u32` slice, 4-aligned as
        // `strd` needs). `s4.len() >= n == d2.len()` is checked above; the slices do not
        // overlap (`&` and `&mut`). Registers written are declared outputs; no stack; flags
        // clobbered (`subs`).
        unsafe {
            core::arch::asm!(
                "2:",
                "ldr {v}, [{s}], #4",
                "sxtab16 {e}, {off}, {v}",
                "sxtab16 {o}, {off}, {v}, ror #8",
                "pkhbt {v}, {e}, {o}, lsl #16",
                "pkhtb {o}, {o}, {e}, asr #16",
                "strd {v}, {o}, [{d}], #8",
                "subs {n}, {n}, #1",
                "bne 2b",
                s = inout(reg) s4.as_ptr() => _,
                d = inout(reg) d2.as_mut_ptr() => _,
                n = inout(reg) n => _,
                off = in(reg) neg_zp,
                v = out(reg) _,
                e = out(reg) _,
                o = out(reg) _,
                options(nostack),
            );
        }
    }
    // The odd last word: values `4n` and `4n + 1`.
    if let ([w], [a, b, ..]) = (d_rest, s_rest) {
        *w = pack(*a as i32 - zp, *b as i32 - zp);
    }
}

/// The ring of widened rows: slot `iy % kernel_h` holds input row `iy` once widened.
struct Ring<'a> {
    words: &'a mut [u32],
    tags: [usize; MAX_KERNEL_H],
    slot_words: usize,
}

impl Ring<'_> {
    /// Makes sure input row `iy` is widened in its slot.
    fn load(
        &mut self,
        iy: usize,
        g: &ConvGeometry,
        lay: &Layout,
        input: &[i8],
        zp: i32,
    ) -> Result<(), KernelError> {
        let slot = iy % g.kernel_h;
        let tag = self.tags.get_mut(slot).ok_or(KernelError::Shape)?;
        if *tag == iy {
            return Ok(());
        }
        let start = iy.checked_mul(g.in_w).ok_or(KernelError::Shape)?;
        let row = input.get(start..start + g.in_w).ok_or(KernelError::Shape)?;
        let s = slot * self.slot_words;
        let dst = self
            .words
            .get_mut(s..s + self.slot_words)
            .ok_or(KernelError::Shape)?;
        widen_row(row, g.pad_left, zp, lay, dst);
        *tag = iy;
        Ok(())
    }

    /// The [`WINDOW`] words of copy `copy` of the row in `slot` from word `k` on.
    fn window(
        &self,
        slot: usize,
        copy: usize,
        row_words: usize,
        k: usize,
    ) -> Option<&[u32; WINDOW]> {
        let s = slot * self.slot_words + copy * row_words;
        self.words
            .get(s + k..s + row_words)?
            .first_chunk::<WINDOW>()
    }
}

/// `acc[l] += sum_j x[copy(l)][base(l) + j] * w[j]` over one kernel row for `L` pixels; `x`
/// are the row's copies from the run's first pixel's word on. Stride 2: pixel `l` reads copy
/// 0 from word `l`, so the windows overlap and each input word is loaded once for every
/// pixel that uses it. Stride 1: with an even run start, even pixels read copy 0 and odd
/// pixels copy 1, both from word `l / 2`. (Constant indices into fixed-size arrays once
/// unrolled.)
#[inline(always)]
fn row_step<const L: usize, const W: usize, const S: usize>(
    acc: &mut [i32; L],
    x: &RowWords<'_>,
    w: &[u32; W],
) {
    if S == 2 {
        let [xs, _] = *x;
        // Word `e` feeds pixel `l` with weight pair `e - l`.
        for e in 0..L + W - 1 {
            if let Some(&xv) = xs.get(e) {
                for (l, a) in acc.iter_mut().enumerate() {
                    if let Some(&wv) = e.checked_sub(l).and_then(|j| w.get(j)) {
                        *a = smlad(xv, wv, *a);
                    }
                }
            }
        }
    } else {
        for (l, a) in acc.iter_mut().enumerate() {
            let (copy, base) = (l % 2, l / 2);
            if let Some(xs) = x.get(copy) {
                for (j, &wv) in w.iter().enumerate() {
                    if let Some(&xv) = xs.get(base + j) {
                        *a = smlad(xv, wv, *a);
                    }
                }
            }
        }
    }
}

/// Most output channels: the requantizers prepared once per call (2 KiB of stack).
pub const MAX_OUT_C: usize = 64;

/// The input words of one kernel row for a run of pixels, per copy.
type RowWords<'a> = [&'a [u32; WINDOW]; 2];

/// The window of an absent copy (stride 2 reads only copy 0).
const ZEROS: [u32; WINDOW] = [0; WINDOW];

/// Multiply-accumulate, requantize and store every output channel of a run of up to
/// [`LANES`] pixels. `rows[r]` are the widened words of valid kernel row `ky0 + r` from the
/// run's first pixel's word on; `out` is the run's `pixels * out_c` outputs. A shorter run
/// (the end of an output row) still computes four lanes, inside the windows' slack, and
/// stores only its own. (Not inlined: one small function per `W` and stride keeps its
/// accumulators in registers.)
#[inline(never)]
fn channels<const W: usize, const S: usize>(
    rows: &[RowWords<'_>],
    ky0: usize,
    wq: &[[u32; W]],
    kernel_h: usize,
    rq: &[Requant],
    out: &mut [i8],
) -> Result<(), KernelError> {
    let out_c = rq.len();
    let mut pixels = out.chunks_exact_mut(out_c);
    let mut lanes: [&mut [i8]; LANES] = core::array::from_fn(|_| pixels.next().unwrap_or(&mut []));
    for (co, r) in rq.iter().enumerate() {
        let w0 = co * kernel_h + ky0;
        let wc = wq.get(w0..w0 + rows.len()).ok_or(KernelError::Shape)?;
        let mut acc = [0i32; LANES];
        for (w, x) in wc.iter().zip(rows) {
            row_step::<LANES, W, S>(&mut acc, x, w);
        }
        for (lane, y) in lanes.iter_mut().zip(r.outputs(acc)) {
            // Absent lanes of a short run are empty slices.
            if let Some(slot) = lane.get_mut(co) {
                *slot = y;
            }
        }
    }
    Ok(())
}

/// Kernel rows of the fused path.
const FUSED_KH: usize = 5;

/// Words per channel of the fused path: [`FUSED_KH`] rows of 3 weight pairs, then the
/// channel's [`crate::nn::requantize::Rescale::words`] (read by the `asm!` block right after
/// the weights).
const FUSED_STRIDE: usize = FUSED_KH * 3 + 4;

/// Words per slot of the fused path's ring: widened rows of at most this many words (input
/// rows up to 170 values at stride 2). The `asm!` block reads kernel row `r` at byte offset
/// `r * 4 * SLOT_WORDS` from the run's first word, as immediates ([`stem_row!`]).
const SLOT_WORDS: usize = 96;
const _: () = assert!(
    SLOT_WORDS * 4 == 384,
    "stem_row! offsets assume 384-byte slots"
);

/// The fused path's ring of widened rows: [`FUSED_KH`] slots, each row stored twice (slots `s`
/// and `s + FUSED_KH`), so that the five kernel rows of every output row are five consecutive
/// slots (3.75 KiB of stack).
const FUSED_RING_WORDS: usize = 2 * FUSED_KH * SLOT_WORDS;

/// The words of the ring one run reads: from the run's first word in its first kernel row's
/// slot to the end of its window in the fifth.
const RUN_SPAN: usize = (FUSED_KH - 1) * SLOT_WORDS + WINDOW;

/// Every output channel of a run of four pixels of a 5 x 5 (or 5 x 6), stride-2 kernel of a
/// layer with the full int8 clamp: `packed[c]` = channel `c`'s four int8 outputs packed
/// little-endian ([`crate::nn::requantize::Rescale::packed4`]). `span` is the ring from the
/// run's first word on (kernel row `r`'s window at `r * SLOT_WORDS`), `wf` holds the channels'
/// [`FUSED_STRIDE`] words back to back, `packed` is `out_c` long. On DSP targets one `asm!`
/// block ([`pack_channels_asm`]).
#[inline(always)]
fn pack_channels(
    span: &[u32; RUN_SPAN],
    wf: &[u32],
    packed: &mut [u32],
) -> Result<(), KernelError> {
    // [`run_fused`] routes only shapes the block takes (at least one channel, the weight table
    // of all of them).
    #[cfg(yopo_arm_dsp)]
    return pack_channels_asm(span, wf, packed).ok_or(KernelError::Shape);
    #[cfg(not(yopo_arm_dsp))]
    pack_channels_rust(span, wf, packed)
}

/// [`pack_channels`] in Rust, with the instruction models (the host's path).
#[cfg(not(yopo_arm_dsp))]
fn pack_channels_rust(
    span: &[u32; RUN_SPAN],
    wf: &[u32],
    packed: &mut [u32],
) -> Result<(), KernelError> {
    if wf.len() < packed.len() * FUSED_STRIDE {
        return Err(KernelError::Shape);
    }
    let mut rows = [&ZEROS; FUSED_KH];
    for (r, row) in rows.iter_mut().enumerate() {
        *row = span
            .get(r * SLOT_WORDS..)
            .and_then(|w| w.first_chunk::<WINDOW>())
            .ok_or(KernelError::Shape)?;
    }
    for (p, wc) in packed.iter_mut().zip(wf.chunks_exact(FUSED_STRIDE)) {
        let mut acc = [0i32; LANES];
        let (w, r) = wc.split_at(FUSED_KH * 3);
        for (&x, wr) in rows.iter().zip(w.as_chunks::<3>().0) {
            row_step::<LANES, 3, 2>(&mut acc, &[x, &ZEROS], wr);
        }
        let words = r.first_chunk::<4>().copied().ok_or(KernelError::Shape)?;
        *p = crate::nn::requantize::Rescale::from_words(words).packed4(acc);
    }
    Ok(())
}

/// One kernel row of [`pack_channels_asm`]: `LDM` of its 3 weight pairs into `r0`-`r2`, 6
/// `LDR` of input words at the row's byte offsets `$o0`..`$o5` from `{xp}`, 12
/// multiply-accumulates (the first row's first product per pixel by `SMUAD`, which starts
/// the accumulator): 19 instructions for 20 MACs.
#[cfg(yopo_arm_dsp)]
#[rustfmt::skip]
macro_rules! stem_row {
    ($kind:ident, $o0:literal, $o1:literal, $o2:literal, $o3:literal, $o4:literal, $o5:literal) => {
        concat!(
            "ldmia {wp}!, {{r0, r1, r2}}\n",
            "ldr {x}, [{xp}, #", $o0, "]\n",
            stem_first!($kind, "a0"),
            "ldr {x}, [{xp}, #", $o1, "]\n",
            "smlad {a0}, {x}, r1, {a0}\n",
            stem_first!($kind, "a1"),
            "ldr {x}, [{xp}, #", $o2, "]\n",
            "smlad {a0}, {x}, r2, {a0}\n",
            "smlad {a1}, {x}, r1, {a1}\n",
            stem_first!($kind, "a2"),
            "ldr {x}, [{xp}, #", $o3, "]\n",
            "smlad {a1}, {x}, r2, {a1}\n",
            "smlad {a2}, {x}, r1, {a2}\n",
            stem_first!($kind, "a3"),
            "ldr {x}, [{xp}, #", $o4, "]\n",
            "smlad {a2}, {x}, r2, {a2}\n",
            "smlad {a3}, {x}, r1, {a3}\n",
            "ldr {x}, [{xp}, #", $o5, "]\n",
            "smlad {a3}, {x}, r2, {a3}\n",
        )
    };
}

/// The first product of a pixel in a kernel row of [`stem_row!`]: `SMUAD` in the first
/// row (it starts the accumulator), `SMLAD` in the others.
#[cfg(yopo_arm_dsp)]
macro_rules! stem_first {
    (first, $a:literal) => {
        concat!("smuad {", $a, "}, {x}, r0\n")
    };
    (next, $a:literal) => {
        concat!("smlad {", $a, "}, {x}, r0, {", $a, "}\n")
    };
}

/// [`pack_channels`] as one `asm!` block: per channel five [`stem_row!`]s, `requant4_tail!`,
/// the `STR` of the packed outputs and 3 instructions of channel bookkeeping. `None`
/// (nothing written) where the shapes do not fit.
#[cfg(yopo_arm_dsp)]
#[inline(always)]
fn pack_channels_asm(span: &[u32; RUN_SPAN], wf: &[u32], packed: &mut [u32]) -> Option<()> {
    let out_c = packed.len();
    if out_c == 0 || wf.len() < out_c.checked_mul(FUSED_STRIDE)? {
        return None;
    }
    let end = packed.as_mut_ptr().wrapping_add(out_c);
    // SAFETY: the loop runs once per channel, `out_c >= 1` times: it stops when `op`, advanced
    // one word per channel from `packed`'s start, reaches `end = packed + out_c` (checked
    // nonzero). Each channel reads through `xp = span` 6 words of each of the 5 kernel rows,
    // at byte offsets `384 r + 4 j` (`r < 5`, `j < 6`): at most word 390 of `span`, a `&[u32;
    // RUN_SPAN]` of 392 words (`SLOT_WORDS` is 96, asserted at compile time); and its
    // `FUSED_STRIDE` words of `wf` through `wp` (15 weight words by `ldmia` post-incremented,
    // then the 4 requantization words by `ldrd` at 0 and 8, then `wp` steps over them), so all
    // channels read `wf[..out_c * FUSED_STRIDE]` (checked in bounds). `wf` is a `u32` slice,
    // 4-aligned as `ldrd` and `ldmia` need. The only stores are `packed[c]` (`str`
    // post-incremented, `out_c` words). Every register written is a declared output (`r0`-`r2`
    // explicitly, for `ldmia`'s ascending register list); no stack; flags clobbered (`cmp`, the
    // sticky Q flag).
    unsafe {
        core::arch::asm!(
            "1:",
            stem_row!(first, "0", "4", "8", "12", "16", "20"),
            stem_row!(next, "384", "388", "392", "396", "400", "404"),
            stem_row!(next, "768", "772", "776", "780", "784", "788"),
            stem_row!(next, "1152", "1156", "1160", "1164", "1168", "1172"),
            stem_row!(next, "1536", "1540", "1544", "1548", "1552", "1556"),
            requant4_tail!("{wp}", "r0", "r1", "r2", "{x}"),
            "add {wp}, {wp}, #16",
            "str {a0}, [{op}], #4",
            "cmp {op}, {end}",
            "bne 1b",
            xp = in(reg) span.as_ptr(),
            wp = inout(reg) wf.as_ptr() => _,
            op = inout(reg) packed.as_mut_ptr() => _,
            end = in(reg) end,
            x = out(reg) _,
            a0 = out(reg) _,
            a1 = out(reg) _,
            a2 = out(reg) _,
            a3 = out(reg) _,
            out("r0") _,
            out("r1") _,
            out("r2") _,
            options(nostack),
        );
    }
    Some(())
}

/// The fused path of a run: [`pack_channels`] for the run's span of the ring, then the packed
/// outputs into the run's pixels (`out`: `pixels * out_c`; a short run at the end of an
/// output row computes four lanes and stores its own).
#[inline(always)]
fn channels_fused(
    span: &[u32; RUN_SPAN],
    wf: &[u32],
    packed: &mut [u32],
    out: &mut [i8],
) -> Result<(), KernelError> {
    pack_channels(span, wf, packed)?;
    super::dsp::store_run(packed, out, packed.len())
}

/// The output rows of the fused path. Padded input row `v` (input row `v - pad_top`, or a
/// zero row in the padding) is widened once, into slot `v % 5` and again into slot `v % 5 +
/// 5` of the ring; output row `oy` reads rows `2 oy .. 2 oy + 5`, which are then the five
/// consecutive slots from `(2 oy) % 5` on, so a run's windows are one span of the ring.
fn fused_rows(
    g: &ConvGeometry,
    lay: &Layout,
    quant: &ConvQuant,
    input: &[i8],
    wf: &[u32],
    packed: &mut [u32],
    output: &mut [i8],
) -> Result<(), KernelError> {
    let mut ring = [0u32; FUSED_RING_WORDS];
    let row_words = lay.row_words;
    let row_len = g.out_w * g.out_c;
    // The next padded row to widen: rows below it are in the ring.
    let mut next = 0;
    for (oy, out_row) in output.chunks_exact_mut(row_len).enumerate() {
        let v0 = oy * g.stride;
        while next < v0 + FUSED_KH {
            let s = (next % FUSED_KH) * SLOT_WORDS;
            let (first, second) = ring.split_at_mut(s + FUSED_KH * SLOT_WORDS);
            let dst = first.get_mut(s..s + row_words).ok_or(KernelError::Shape)?;
            match next.checked_sub(g.pad_top).filter(|&iy| iy < g.in_h) {
                Some(iy) => {
                    let row = input
                        .get(iy * g.in_w..(iy + 1) * g.in_w)
                        .ok_or(KernelError::Shape)?;
                    widen_row(row, g.pad_left, quant.in_zp, lay, dst);
                }
                None => dst.fill(0),
            }
            // Copied eight words at a time (`LDM`/`STM` pairs, where `memcpy` takes a word
            // per step); the odd rest word by word.
            let copy = second.get_mut(..row_words).ok_or(KernelError::Shape)?;
            let (c8, c_rest) = copy.as_chunks_mut::<8>();
            let (d8, d_rest) = dst.as_chunks::<8>();
            for (c, d) in c8.iter_mut().zip(d8) {
                *c = *d;
            }
            c_rest.copy_from_slice(d_rest);
            next += 1;
        }
        let base = (v0 % FUSED_KH) * SLOT_WORDS;
        // Run `r` starts at output column `4r`, word `4r` of each row (stride 2).
        for (r, run_out) in out_row.chunks_mut(LANES * g.out_c).enumerate() {
            let span = ring
                .get(base + r * LANES..)
                .and_then(|w| w.first_chunk::<RUN_SPAN>())
                .ok_or(KernelError::Shape)?;
            channels_fused(span, wf, packed, run_out)?;
        }
    }
    Ok(())
}

/// Single-input-channel 2-D convolution; same contract and same output bytes as
/// [`crate::nn::reference::conv2d`], for the shapes [`supports`] accepts
/// ([`KernelError::Shape`] for the others).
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
    let lay = layout(g).ok_or(KernelError::Shape)?;
    if lay.words == 3 && g.stride == 2 && g.kernel_h == FUSED_KH {
        if let Some(r) = run_fused(g, &lay, quant, input, weights, &params, output) {
            return r;
        }
    }
    match lay.words {
        1 => run::<1>(g, &lay, quant, input, weights, &params, output),
        2 => run::<2>(g, &lay, quant, input, weights, &params, output),
        3 => run::<3>(g, &lay, quant, input, weights, &params, output),
        _ => run::<4>(g, &lay, quant, input, weights, &params, output),
    }
}

/// [`conv2d`] with `W` weight pairs per kernel row.
fn run<const W: usize>(
    g: &ConvGeometry,
    lay: &Layout,
    quant: &ConvQuant,
    input: &[i8],
    weights: &[i8],
    params: &ParamTable<'_>,
    output: &mut [i8],
) -> Result<(), KernelError> {
    // 2. Weight pairs: channel `co`, row `ky` at index `co * kernel_h + ky`.
    let mut wbuf = [[0u32; W]; WEIGHT_ROWS];
    let n_rows = g.out_c * g.kernel_h;
    let wq = wbuf.get_mut(..n_rows).ok_or(KernelError::Shape)?;
    for (dst, src) in wq.iter_mut().zip(weights.chunks_exact(g.kernel_w)) {
        pack_row(src, dst);
    }
    let wq: &[[u32; W]] = wq;
    // 3. (prepared) The requantizer of every output channel.
    let mut rq_buf = [Requant::new(0, 0, 0, 0, (0, 0)); MAX_OUT_C];
    let rq = rq_buf.get_mut(..g.out_c).ok_or(KernelError::Shape)?;
    let (entries, _) = params.0.as_chunks::<12>();
    if entries.len() < g.out_c {
        return Err(KernelError::Shape);
    }
    for (r, entry) in rq.iter_mut().zip(entries) {
        *r = requant(&channel_params(entry), quant);
    }
    let rq: &[Requant] = rq;

    // 1. The ring of widened rows, 3. output rows in runs of up to four pixels.
    for_each_run(g, lay, quant, input, output, |run| {
        let rows = run
            .rows
            .get(run.ky_lo..run.ky_hi)
            .ok_or(KernelError::Shape)?;
        if g.stride == 2 {
            channels::<W, 2>(rows, run.ky_lo, wq, g.kernel_h, rq, run.out)
        } else {
            channels::<W, 1>(rows, run.ky_lo, wq, g.kernel_h, rq, run.out)
        }
    })
}

/// Packs one kernel row's weights into `dst.len()` q15 pairs `[w(2j), w(2j + 1)]`, the last
/// padded with a zero weight.
fn pack_row(krow: &[i8], dst: &mut [u32]) {
    let at = |i: usize| krow.get(i).map_or(0, |&v| v as i32);
    for (j, d) in dst.iter_mut().enumerate() {
        *d = pack(at(2 * j), at(2 * j + 1));
    }
}

/// One run of up to [`LANES`] output pixels as [`for_each_run`] hands it out.
struct Run<'w, 'o> {
    /// The windows of every kernel row (`kernel_h` entries, copy 0 and 1 from the run's first
    /// pixel's word on); rows outside the image are [`ZEROS`].
    rows: &'w [RowWords<'w>],
    /// The kernel rows inside the image, `ky_lo..ky_hi`.
    ky_lo: usize,
    ky_hi: usize,
    /// The run's `pixels * out_c` outputs.
    out: &'o mut [i8],
}

/// Widens the input rows into a ring as the output rows need them and calls `f` for every
/// run of up to [`LANES`] output pixels.
fn for_each_run(
    g: &ConvGeometry,
    lay: &Layout,
    quant: &ConvQuant,
    input: &[i8],
    output: &mut [i8],
    mut f: impl FnMut(Run<'_, '_>) -> Result<(), KernelError>,
) -> Result<(), KernelError> {
    let mut ring_buf = [0u32; RING_WORDS];
    let mut ring = Ring {
        words: &mut ring_buf,
        tags: [usize::MAX; MAX_KERNEL_H],
        slot_words: lay.copies * lay.row_words,
    };
    let row_len = g.out_w * g.out_c;
    for (oy, out_row) in output.chunks_exact_mut(row_len).enumerate() {
        let (ky_lo, ky_hi, start_y) = clip(oy, g.stride, g.pad_top, g.kernel_h, g.in_h);
        for ky in ky_lo..ky_hi {
            ring.load(start_y + ky - g.pad_top, g, lay, input, quant.in_zp)?;
        }
        let mut ox = 0;
        for run_out in out_row.chunks_mut(LANES * g.out_c) {
            let lanes = run_out.len() / g.out_c;
            // The run's first pixel starts at padded column `ox * stride`: word `k`, copy
            // `ox * stride % 2` (0: runs start at even `ox` with stride 1).
            let k = ox * g.stride / 2;
            let mut rows: [RowWords<'_>; MAX_KERNEL_H] = [[&ZEROS, &ZEROS]; MAX_KERNEL_H];
            for ky in ky_lo..ky_hi {
                let slot = (start_y + ky - g.pad_top) % g.kernel_h;
                let dst = rows.get_mut(ky).ok_or(KernelError::Shape)?;
                for (c, d) in dst.iter_mut().enumerate().take(lay.copies) {
                    *d = ring
                        .window(slot, c, lay.row_words, k)
                        .ok_or(KernelError::Shape)?;
                }
            }
            let rows = rows.get(..g.kernel_h).ok_or(KernelError::Shape)?;
            f(Run {
                rows,
                ky_lo,
                ky_hi,
                out: run_out,
            })?;
            ox += lanes;
        }
    }
    Ok(())
}

/// Most words of the fused path's weight table (`out_c * FUSED_STRIDE`): 64 channels (4.75
/// KiB of stack).
const FUSED_WORDS: usize = MAX_OUT_C * FUSED_STRIDE;

/// [`conv2d`] of a 5 x 5 (or 5 x 6), stride-2 kernel through [`channels_fused`], where the
/// layer is ReLU or linear and every channel's requantization folds ([`Requant::fold`]);
/// `None` (nothing written) otherwise.
fn run_fused(
    g: &ConvGeometry,
    lay: &Layout,
    quant: &ConvQuant,
    input: &[i8],
    weights: &[i8],
    params: &ParamTable<'_>,
    output: &mut [i8],
) -> Option<Result<(), KernelError>> {
    if !requant(&Default::default(), quant).clamp().is_full() {
        return None;
    }
    if g.kernel_h != FUSED_KH
        || g.stride != 2
        || g.out_c == 0
        || lay.copies != 1
        || lay.row_words > SLOT_WORDS
    {
        return None;
    }
    let mut wbuf = [0u32; FUSED_WORDS];
    let wf = wbuf.get_mut(..g.out_c.checked_mul(FUSED_STRIDE)?)?;
    let (entries, _) = params.0.as_chunks::<12>();
    let bound = max_abs_acc(g.kernel_h * g.kernel_w);
    let kernels = weights.chunks_exact(g.kernel_h * g.kernel_w);
    for ((dst, src), e) in wf.chunks_exact_mut(FUSED_STRIDE).zip(kernels).zip(entries) {
        let (w, r) = dst.split_at_mut(FUSED_STRIDE - 4);
        for (d, krow) in w.chunks_exact_mut(3).zip(src.chunks_exact(g.kernel_w)) {
            pack_row(krow, d);
        }
        r.copy_from_slice(&requant(&channel_params(e), quant).fold(bound)?.words());
    }
    let wf: &[u32] = wf;
    let mut pbuf = [0u32; MAX_OUT_C];
    let packed = pbuf.get_mut(..g.out_c)?;
    Some(fused_rows(g, lay, quant, input, wf, packed, output))
}
