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
//! Everything here is safe Rust on checked slices; the only target instruction is [`smlad`].

use super::dsp::{channel_params, requant};
use super::insn::smlad;
use crate::nn::fast::clip;
use crate::nn::graph::ParamTable;
use crate::nn::reference::{ConvGeometry, ConvQuant, KernelError, SideOperand};
use crate::nn::requantize::Requant;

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
        for (k, w) in copy.iter_mut().enumerate() {
            let col = 2 * k + c;
            *w = pack(q(col), q(col + 1));
        }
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
        for (j, d) in dst.iter_mut().enumerate() {
            let at = |i: usize| src.get(i).map_or(0, |&v| v as i32);
            *d = pack(at(2 * j), at(2 * j + 1));
        }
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

    // 1. The ring of widened rows.
    let mut ring_buf = [0u32; RING_WORDS];
    let slot_words = lay.copies * lay.row_words;
    let mut ring = Ring {
        words: &mut ring_buf,
        tags: [usize::MAX; MAX_KERNEL_H],
        slot_words,
    };

    // 3. Output rows, runs of up to four pixels.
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
            for (r, ky) in (ky_lo..ky_hi).enumerate() {
                let slot = (start_y + ky - g.pad_top) % g.kernel_h;
                let dst = rows.get_mut(r).ok_or(KernelError::Shape)?;
                for (c, d) in dst.iter_mut().enumerate().take(lay.copies) {
                    *d = ring
                        .window(slot, c, lay.row_words, k)
                        .ok_or(KernelError::Shape)?;
                }
            }
            let rows = rows.get(..ky_hi - ky_lo).ok_or(KernelError::Shape)?;
            if g.stride == 2 {
                channels::<W, 2>(rows, ky_lo, wq, g.kernel_h, rq, run_out)?;
            } else {
                channels::<W, 1>(rows, ky_lo, wq, g.kernel_h, rq, run_out)?;
            }
            ox += lanes;
        }
    }
    Ok(())
}
