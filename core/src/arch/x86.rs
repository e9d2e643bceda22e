//! AVX2 int8 convolution for x86_64 hosts, chosen at run time: the host's closed loop, replay,
//! calibration and fuzzing run the network through it.
//!
//! # Structure
//!
//! For each run of up to [`PIXELS`] consecutive output pixels (HWC order):
//!
//! 1. **im2col to i16.** Each pixel's receptive field, `depth = kernel_h * kernel_w * in_c`
//!    values, is written to a stack buffer as `x - zp` in 16 bits (exact: `x` and `zp` are
//!    int8, so `x - zp` is in `[-255, 255]`); padded taps are 0, the real zero, and the depth
//!    is zero-padded to a multiple of 16. The side input of a split convolution gets a region
//!    of its own after the main one.
//! 2. **Multiply-accumulate, 2 output channels x 4 pixels per step.** Per 16 depth values:
//!    each channel's 16 int8 weights are loaded once and sign-extended to i16 (`vpmovsxbw`);
//!    each pixel's 16 i16 values are loaded once, multiplied with both channels' weights and
//!    summed in pairs into eight i32 lanes (`vpmaddwd`), and added to that channel and pixel's
//!    accumulator (`vpaddd`): 128 MACs for two weight loads, four input loads, eight
//!    `vpmaddwd` and eight `vpaddd`, the eight accumulators in registers. An odd last channel
//!    (and the split head's side operand) runs the one-channel step. The weight tail
//!    (`depth % 16`) is copied into a zero-filled 16-byte block. Each accumulator's eight lanes
//!    are summed at the end, four accumulators at a time (`vphaddd` twice, then the two
//!    128-bit halves).
//! 3. **Requantize** with [`Requant`], prepared once per channel and pixel run, four pixels at a
//!    time in vector registers ([`requant4`], the same steps as [`Requant::output`]; the split
//!    head's two accumulators use the reference's [`conv_output`] itself).
//!
//! The residual add ([`add`]) gathers its two operand tables eight elements at a time and
//! requantizes the sums with [`requant4`].
//!
//! # Why it is exact
//!
//! `vpmaddwd` forms two 16 x 16-bit products and adds them into a 32-bit lane; each product is
//! at most `255 * 128` in magnitude, so a lane never overflows, and `vpaddd` and `vphaddd` add
//! modulo `2^32`: the accumulator is the same wrapping `i32` sum of `(x - zp) * w` as the reference's,
//! in another order, and wrapping addition is associative and commutative. Padded values
//! contribute `0 * w = 0`.
//!
//! # Safety and dispatch
//!
//! The `unsafe` here is of three kinds, each with its `SAFETY` comment: calling the
//! `#[target_feature(enable = "avx2")]` functions, which [`conv2d`] and [`add`] do only after
//! [`available`] detected AVX2 on this CPU (CPUID, through the `cpufeatures` crate, cached);
//! the unaligned vector loads and stores (`_mm_loadu_si128`, `_mm_loadl_epi64`,
//! `_mm256_loadu_si256`, `_mm_storeu_si128`), each from or to a fixed-size array reference of
//! exactly the vector's size, so every byte they touch is inside that array; and the residual
//! add's gathers (`_mm256_i32gather_epi32`) from 256-entry tables with indices that are bytes
//! zero-extended, so in `0..=255`. Everything else (the im2col, the geometry, the
//! requantization's arithmetic) is plain Rust or intrinsics on values, over checked slices.

use core::arch::x86_64::{
    __m128i, __m256i, _mm256_add_epi32, _mm256_add_epi64, _mm256_castsi256_si128,
    _mm256_cvtepi32_epi64, _mm256_cvtepi8_epi16, _mm256_cvtepu8_epi32, _mm256_extracti128_si256,
    _mm256_hadd_epi32, _mm256_i32gather_epi32, _mm256_loadu_si256, _mm256_madd_epi16,
    _mm256_mul_epi32, _mm256_permutevar8x32_epi32, _mm256_set1_epi64x, _mm256_setr_epi32,
    _mm256_setzero_si256, _mm_add_epi32, _mm_cvtsi128_si32, _mm_cvtsi32_si128, _mm_loadl_epi64,
    _mm_loadu_si128, _mm_max_epi32, _mm_min_epi32, _mm_packs_epi16, _mm_packs_epi32,
    _mm_set1_epi32, _mm_setzero_si128, _mm_sra_epi32, _mm_storeu_si128,
};

use crate::nn::fast::clip;
use crate::nn::graph::ParamTable;
use crate::nn::reference::{conv_output, ConvGeometry, ConvQuant, KernelError, SideOperand};
use crate::nn::requantize::Requant;

/// Output pixels per multiply-accumulate step.
pub const PIXELS: usize = 4;
/// Largest im2col depth per output pixel (main plus side, each padded to 16) this kernel takes.
pub const MAX_DEPTH: usize = 4608;
/// Depth values per vector step.
const STEP: usize = 16;

cpufeatures::new!(avx2_cpuid, "avx2");

/// Whether this CPU has AVX2 (detected once, then cached).
pub fn available() -> bool {
    avx2_cpuid::get()
}

fn pad16(n: usize) -> usize {
    n.div_ceil(STEP).saturating_mul(STEP)
}

/// Whether [`conv2d`] runs this convolution here: AVX2 present and the im2col depth within
/// [`MAX_DEPTH`].
pub fn supports(g: &ConvGeometry, side: Option<&SideOperand<'_>>) -> bool {
    let taps = g.kernel_h.saturating_mul(g.kernel_w);
    let main = pad16(taps.saturating_mul(g.in_c).min(MAX_DEPTH + 1));
    let side = side.map_or(0, |s| pad16(taps.saturating_mul(s.in_c).min(MAX_DEPTH + 1)));
    main.saturating_add(side) <= MAX_DEPTH && available()
}

/// One operand (main or side input) of the convolution.
#[derive(Clone, Copy)]
struct Operand<'a> {
    input: &'a [i8],
    in_c: usize,
    zp: i16,
    weights: &'a [i8],
    depth: usize,
}

/// Writes the receptive field of output pixel `pixel` of `op` into `dst` (`pad16(depth)`
/// values) as `x - zp`, zeros for padded taps and the depth padding.
fn im2col(
    g: &ConvGeometry,
    op: &Operand<'_>,
    pixel: usize,
    dst: &mut [i16],
) -> Result<(), KernelError> {
    dst.fill(0);
    let (oy, ox) = (pixel / g.out_w, pixel % g.out_w);
    let (ky_lo, ky_hi, iy0) = clip(oy, g.stride, g.pad_top, g.kernel_h, g.in_h);
    let (kx_lo, kx_hi, ix0) = clip(ox, g.stride, g.pad_left, g.kernel_w, g.in_w);
    let span = (kx_hi - kx_lo) * op.in_c;
    if span == 0 {
        return Ok(());
    }
    for ky in ky_lo..ky_hi {
        let iy = iy0 + ky - g.pad_top;
        let ix = ix0 + kx_lo - g.pad_left;
        let src_at = (iy * g.in_w + ix) * op.in_c;
        let src = op
            .input
            .get(src_at..src_at + span)
            .ok_or(KernelError::Shape)?;
        let dst_at = (ky * g.kernel_w + kx_lo) * op.in_c;
        let out = dst
            .get_mut(dst_at..dst_at + span)
            .ok_or(KernelError::Shape)?;
        for (d, &x) in out.iter_mut().zip(src) {
            *d = i16::from(x) - op.zp;
        }
    }
    Ok(())
}

/// The wrapping sums of the eight lanes of each of four accumulators, in order: two rounds of
/// pairwise `vphaddd` (wrapping 32-bit adds) leave each accumulator's low and high four lanes
/// summed in the two 128-bit halves, one `vpaddd` adds those.
#[target_feature(enable = "avx2")]
#[inline]
fn sum4(a0: __m256i, a1: __m256i, a2: __m256i, a3: __m256i) -> __m128i {
    let s = _mm256_hadd_epi32(_mm256_hadd_epi32(a0, a1), _mm256_hadd_epi32(a2, a3));
    _mm_add_epi32(_mm256_castsi256_si128(s), _mm256_extracti128_si256::<1>(s))
}

/// The four `i32` lanes of `v`.
#[target_feature(enable = "avx2")]
#[inline]
fn lanes(v: __m128i) -> [i32; PIXELS] {
    let mut out = [0i32; PIXELS];
    // SAFETY: `out` is 4 `i32`, exactly the 128 bits written.
    unsafe { _mm_storeu_si128(out.as_mut_ptr().cast::<__m128i>(), v) };
    out
}

/// [`Requant::output`] of four accumulators at once, for `total_shift >= 32` (every
/// `shift <= -1`: real multipliers below 0.5, the case of every layer the quantizer writes;
/// the caller checks it and takes the scalar path otherwise).
///
/// The same steps as the scalar code: `bias + acc` wrapping (`vpaddd`); the product with the
/// multiplier exact in 64 bits (`vpmuldq` of the sign-extended lanes); plus the rounding term
/// (`vpaddq`; no overflow, as [`Requant`] shows); the high 32-bit word of each 64-bit lane is
/// the product shifted right by 32 (an arithmetic shift by 32 of a two's-complement value),
/// then `vpsrad` by `total_shift - 32`; plus the zero point (no overflow: the shifted value
/// is below `2^31 - 2^30`); clamp to `[lo, hi]` (`vpmaxsd`, `vpminsd`); the values are in
/// `[-128, 127]`, so the two saturating packs to 8 bits change none of them.
#[target_feature(enable = "avx2")]
#[inline]
fn requant4(rq: &Requant, acc: __m128i) -> [i8; PIXELS] {
    let x = _mm_add_epi32(acc, _mm_set1_epi32(rq.bias));
    let p = _mm256_mul_epi32(
        _mm256_cvtepi32_epi64(x),
        _mm256_set1_epi64x(i64::from(rq.multiplier)),
    );
    let v = _mm256_add_epi64(p, _mm256_set1_epi64x(rq.round));
    let high = _mm256_permutevar8x32_epi32(v, _mm256_setr_epi32(1, 3, 5, 7, 1, 3, 5, 7));
    let shift = _mm_cvtsi32_si128(rq.total_shift.saturating_sub(32) as i32);
    let y = _mm_sra_epi32(_mm256_castsi256_si128(high), shift);
    let y = _mm_add_epi32(y, _mm_set1_epi32(rq.out_zp));
    let y = _mm_min_epi32(
        _mm_max_epi32(y, _mm_set1_epi32(rq.lo)),
        _mm_set1_epi32(rq.hi),
    );
    let bytes = _mm_packs_epi16(_mm_packs_epi32(y, y), _mm_setzero_si128());
    _mm_cvtsi128_si32(bytes).to_le_bytes().map(|b| b as i8)
}

/// The int8 outputs of four accumulators: [`requant4`] where it applies, else
/// [`Requant::output`] lane by lane.
#[target_feature(enable = "avx2")]
#[inline]
fn output4(rq: &Requant, acc: __m128i) -> [i8; PIXELS] {
    if rq.total_shift >= 32 && rq.lo <= rq.hi {
        requant4(rq, acc)
    } else {
        lanes(acc).map(|a| rq.output(a))
    }
}

/// One output channel's weights as whole 16-value blocks and the tail (`depth % 16`) copied
/// into a zero-filled block.
fn blocks(w: &[i8]) -> (&[[i8; STEP]], Option<[i8; STEP]>) {
    let (blocks, tail) = w.as_chunks::<STEP>();
    let mut last = [0i8; STEP];
    if let Some(dst) = last.get_mut(..tail.len()) {
        dst.copy_from_slice(tail);
    }
    (blocks, (!tail.is_empty()).then_some(last))
}

/// 16 `i8` weights sign-extended to `i16`. Callable only where AVX2 is present.
#[target_feature(enable = "avx2")]
#[inline]
fn widen(w: &[i8; STEP]) -> __m256i {
    // SAFETY: `w` is exactly the 128 bits loaded; unaligned loads need no alignment.
    _mm256_cvtepi8_epi16(unsafe { _mm_loadu_si128(w.as_ptr().cast::<__m128i>()) })
}

/// 16 `i16` im2col values. Callable only where AVX2 is present.
#[target_feature(enable = "avx2")]
#[inline]
fn load(x: &[i16; STEP]) -> __m256i {
    // SAFETY: `x` is exactly the 256 bits loaded; unaligned loads need no alignment.
    unsafe { _mm256_loadu_si256(x.as_ptr().cast::<__m256i>()) }
}

/// `sum (x - zp) * w` of one output channel's weights `w` (`depth` values) against the
/// im2col rows of four pixels (`pad16(depth)` values each). Callable only where AVX2 is
/// present (`unsafe` at the call).
#[target_feature(enable = "avx2")]
#[inline]
fn mac4(rows: [&[[i16; STEP]]; PIXELS], w: &[i8]) -> __m128i {
    let [r0, r1, r2, r3] = rows;
    let (whole, tail) = blocks(w);
    let z = _mm256_setzero_si256();
    let mut a = [z; PIXELS];
    let mut step = |wv: &[i8; STEP], i: usize| {
        let wv = widen(wv);
        for (a, r) in a.iter_mut().zip([r0, r1, r2, r3]) {
            if let Some(x) = r.get(i) {
                *a = _mm256_add_epi32(*a, _mm256_madd_epi16(load(x), wv));
            }
        }
    };
    // One step per 16 depth values; the rows are as long as the padded depth.
    for (i, wv) in whole.iter().enumerate() {
        step(wv, i);
    }
    if let Some(wv) = &tail {
        step(wv, whole.len());
    }
    let [a0, a1, a2, a3] = a;
    sum4(a0, a1, a2, a3)
}

/// [`mac4`] for two output channels at once (`w0`, `w1`, the same depth): each im2col load
/// feeds two `vpmaddwd`, each weight load four.
#[target_feature(enable = "avx2")]
#[inline]
fn mac2x4(rows: [&[[i16; STEP]]; PIXELS], w0: &[i8], w1: &[i8]) -> [__m128i; 2] {
    let [r0, r1, r2, r3] = rows;
    let ((whole0, tail0), (whole1, tail1)) = (blocks(w0), blocks(w1));
    let z = _mm256_setzero_si256();
    let (mut a, mut b) = ([z; PIXELS], [z; PIXELS]);
    let mut step = |wa: &[i8; STEP], wb: &[i8; STEP], x: [&[i16; STEP]; PIXELS]| {
        let (wa, wb) = (widen(wa), widen(wb));
        for ((a, b), x) in a.iter_mut().zip(b.iter_mut()).zip(x) {
            let x = load(x);
            *a = _mm256_add_epi32(*a, _mm256_madd_epi16(x, wa));
            *b = _mm256_add_epi32(*b, _mm256_madd_epi16(x, wb));
        }
    };
    let rows = r0.iter().zip(r1).zip(r2).zip(r3);
    let mut rows = whole0.iter().zip(whole1).zip(rows);
    for ((wa, wb), (((x0, x1), x2), x3)) in rows.by_ref() {
        step(wa, wb, [x0, x1, x2, x3]);
    }
    let n = whole0.len();
    if let (Some(wa), Some(wb), Some(x0), Some(x1), Some(x2), Some(x3)) =
        (&tail0, &tail1, r0.get(n), r1.get(n), r2.get(n), r3.get(n))
    {
        step(wa, wb, [x0, x1, x2, x3]);
    }
    let [a0, a1, a2, a3] = a;
    let [b0, b1, b2, b3] = b;
    [sum4(a0, a1, a2, a3), sum4(b0, b1, b2, b3)]
}

/// The residual add's elements from its operand tables (`ta[x]`, `tb[y]`:
/// [`crate::nn::reference::add_operand`] of every int8 value) and its prepared output
/// requantization, eight at a time: the table values gathered (`vpgatherdd`, indices the bytes
/// as `u8`), summed, [`requant4`] on each half; the tail as [`crate::nn::fast::add`] does it.
/// Returns `false`, writing nothing, where this path does not apply: no AVX2, an output
/// multiplier of 0.5 or more (`total_shift < 32`), or table values above `2^30` in magnitude
/// (there the sum could saturate, which `vpaddd` does not model), or unequal lengths.
pub fn add(
    ta: &[i32; 256],
    tb: &[i32; 256],
    rq: &Requant,
    a: &[i8],
    b: &[i8],
    output: &mut [i8],
) -> bool {
    let small = |t: &[i32; 256]| t.iter().all(|v| v.unsigned_abs() <= 1 << 30);
    let ok = available()
        && rq.total_shift >= 32
        && rq.lo <= rq.hi
        && small(ta)
        && small(tb)
        && a.len() == output.len()
        && b.len() == output.len();
    if ok {
        // SAFETY: AVX2 detected just above.
        unsafe { add_avx2(ta, tb, rq, a, b, output) };
    }
    ok
}

#[target_feature(enable = "avx2")]
fn add_avx2(ta: &[i32; 256], tb: &[i32; 256], rq: &Requant, a: &[i8], b: &[i8], output: &mut [i8]) {
    let (a8, a_tail) = a.as_chunks::<8>();
    let (b8, b_tail) = b.as_chunks::<8>();
    let (o8, o_tail) = output.as_chunks_mut::<8>();
    let gather = |t: &[i32; 256], x: &[i8; 8]| {
        // SAFETY: `x` is exactly the 64 bits loaded.
        let bytes = unsafe { _mm_loadl_epi64(x.as_ptr().cast::<__m128i>()) };
        // SAFETY: each index is a byte zero-extended (`vpmovzxbd`), so in 0..=255, and `t`
        // holds 256 `i32`: every gathered element is inside `t`.
        unsafe { _mm256_i32gather_epi32::<4>(t.as_ptr(), _mm256_cvtepu8_epi32(bytes)) }
    };
    for ((o, x), y) in o8.iter_mut().zip(a8).zip(b8) {
        // No saturation: both table values are at most 2^30 in magnitude.
        let sum = _mm256_add_epi32(gather(ta, x), gather(tb, y));
        let lo = requant4(rq, _mm256_castsi256_si128(sum));
        let hi = requant4(rq, _mm256_extracti128_si256::<1>(sum));
        for (d, &v) in o.iter_mut().zip(lo.iter().chain(&hi)) {
            *d = v;
        }
    }
    let at = |t: &[i32; 256], x: i8| t.get(usize::from(x as u8)).copied().unwrap_or(0);
    for ((o, &x), &y) in o_tail.iter_mut().zip(a_tail).zip(b_tail) {
        *o = rq.output(at(ta, x).saturating_add(at(tb, y)));
    }
}

/// One run of up to [`PIXELS`] output pixels, its im2col rows written.
struct Tile<'a, 'b> {
    pixel: usize,
    lanes: usize,
    main: &'b Operand<'a>,
    main_rows: [&'b [[i16; STEP]]; PIXELS],
    side: Option<Side<'a, 'b>>,
}

/// The side operand of a split convolution, its im2col rows and its multipliers.
type Side<'a, 'b> = (
    &'b Operand<'a>,
    [&'b [[i16; STEP]]; PIXELS],
    &'b SideOperand<'a>,
);

/// Every output channel of one pixel run: two channels per multiply-accumulate step (an odd
/// last one alone), requantized and stored. Callable only where AVX2 is present.
#[target_feature(enable = "avx2")]
fn channels(
    g: &ConvGeometry,
    quant: &ConvQuant,
    params: &ParamTable<'_>,
    t: &Tile<'_, '_>,
    output: &mut [i8],
) -> Result<(), KernelError> {
    let mut co = 0;
    while co < g.out_c {
        let pair = co + 1 < g.out_c;
        let w0 = channel(t.main, co)?;
        let accs = if pair {
            mac2x4(t.main_rows, w0, channel(t.main, co + 1)?)
        } else {
            [mac4(t.main_rows, w0), _mm_setzero_si128()]
        };
        for (c, acc) in (co..co + 1 + usize::from(pair)).zip(accs) {
            let p = params.get(c).ok_or(KernelError::Shape)?;
            let out: [i8; PIXELS] = match t.side {
                None => {
                    // Bit-identical to `conv_output` without a side operand, prepared once.
                    let (range, zp) = ((quant.act_min, quant.act_max), quant.out_zp);
                    output4(&Requant::new(p.bias, p.multiplier, p.shift, zp, range), acc)
                }
                Some((op, rows, s)) => {
                    let side_acc = lanes(mac4(rows, channel(op, c)?));
                    let m = s.multipliers.get(c).ok_or(KernelError::Shape)?;
                    let mut out = [0i8; PIXELS];
                    for ((o, &a), &sa) in out.iter_mut().zip(&lanes(acc)).zip(&side_acc) {
                        *o = conv_output(p.bias.wrapping_add(a), Some((sa, m)), p, quant);
                    }
                    out
                }
            };
            for (lane, &v) in out.iter().enumerate().take(t.lanes) {
                let slot = output
                    .get_mut((t.pixel + lane) * g.out_c + c)
                    .ok_or(KernelError::Shape)?;
                *slot = v;
            }
        }
        co += 1 + usize::from(pair);
    }
    Ok(())
}

/// Output channel `c`'s weights of `op`.
fn channel<'a>(op: &Operand<'a>, c: usize) -> Result<&'a [i8], KernelError> {
    op.weights
        .get(c * op.depth..(c + 1) * op.depth)
        .ok_or(KernelError::Shape)
}

/// im2col buffer: [`PIXELS`] rows of up to [`MAX_DEPTH`] values (36 KiB of stack).
const BUF: usize = PIXELS * MAX_DEPTH;

/// AVX2 2-D convolution; same contract and same output bytes as
/// [`crate::nn::reference::conv2d`]. A convolution it does not [`supports`] (no AVX2, or too
/// deep) is [`KernelError::Shape`]; [`crate::nn::fast::conv2d`] only calls it when it does.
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
    if g.out_c == 0 {
        return Ok(());
    }
    let taps = g.kernel_h * g.kernel_w;
    let main = Operand {
        input,
        in_c: g.in_c,
        zp: quant.in_zp as i16,
        weights,
        depth: taps * g.in_c,
    };
    let side_op = side.map(|s| Operand {
        input: s.input,
        in_c: s.in_c,
        zp: s.in_zp as i16,
        weights: s.weights,
        depth: taps * s.in_c,
    });
    let main_pad = pad16(main.depth);
    let row = main_pad + side_op.map_or(0, |s| pad16(s.depth));
    let mut buf = [0i16; BUF];
    let pixels = g.out_h * g.out_w;
    let mut pixel = 0;
    while pixel < pixels {
        let lanes = PIXELS.min(pixels - pixel);
        for lane in 0..PIXELS {
            let r = buf
                .get_mut(lane * row..(lane + 1) * row)
                .ok_or(KernelError::Shape)?;
            if lane >= lanes {
                r.fill(0);
                continue;
            }
            let (m, s) = r.split_at_mut(main_pad);
            im2col(g, &main, pixel + lane, m)?;
            if let Some(op) = &side_op {
                im2col(g, op, pixel + lane, s)?;
            }
        }
        let rows = |offset: usize, len: usize| -> Result<[&[[i16; STEP]]; PIXELS], KernelError> {
            let mut out: [&[[i16; STEP]]; PIXELS] = [&[]; PIXELS];
            for (lane, o) in out.iter_mut().enumerate() {
                let at = lane * row + offset;
                // `len` is a multiple of 16: no remainder.
                *o = buf
                    .get(at..at + len)
                    .ok_or(KernelError::Shape)?
                    .as_chunks()
                    .0;
            }
            Ok(out)
        };
        let main_rows = rows(0, main_pad)?;
        let side_rows = match &side_op {
            Some(op) => Some(rows(main_pad, pad16(op.depth))?),
            None => None,
        };
        let tile = Tile {
            pixel,
            lanes,
            main: &main,
            main_rows,
            side: match (&side_op, side_rows, side) {
                (Some(op), Some(rows), Some(s)) => Some((op, rows, s)),
                _ => None,
            },
        };
        // SAFETY: `supports` returned true, so this CPU has AVX2.
        unsafe { channels(g, quant, &params, &tile, output) }?;
        pixel += lanes;
    }
    Ok(())
}
