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
//! 2. **Multiply-accumulate, 1 output channel x 4 pixels per step.** Per 16 depth values: the
//!    channel's 16 int8 weights are loaded once and sign-extended to i16 (`vpmovsxbw`); each
//!    pixel's 16 i16 values are multiplied with them and summed in pairs into eight i32 lanes
//!    (`vpmaddwd`) and added to that pixel's accumulator (`vpaddd`): 64 MACs for one weight
//!    load, four input loads, four `vpmaddwd` and four `vpaddd`. The weight tail
//!    (`depth % 16`) is copied into a zero-filled 16-byte block. The eight lanes are summed at
//!    the end.
//! 3. **Requantize** with the reference's [`conv_output`], bit for bit.
//!
//! # Why it is exact
//!
//! `vpmaddwd` forms two 16 x 16-bit products and adds them into a 32-bit lane; each product is
//! at most `255 * 128` in magnitude, so a lane never overflows, and `vpaddd` adds modulo
//! `2^32`: the accumulator is the same wrapping `i32` sum of `(x - zp) * w` as the reference's,
//! in another order, and wrapping addition is associative and commutative. Padded values
//! contribute `0 * w = 0`.
//!
//! # Safety and dispatch
//!
//! The `unsafe` here is of two kinds, each with its `SAFETY` comment: calling the
//! `#[target_feature(enable = "avx2")]` function, which [`conv2d`] does only after
//! [`available`] detected AVX2 on this CPU (CPUID, through the `cpufeatures` crate, cached);
//! and the unaligned vector loads and stores (`_mm_loadu_si128`, `_mm256_loadu_si256`,
//! `_mm256_storeu_si256`), each from or to a fixed-size array reference of exactly the
//! vector's size, so every byte they touch is inside that array. Everything else (the im2col,
//! the geometry, the requantization) is plain Rust on checked slices.

use core::arch::x86_64::{
    __m128i, __m256i, _mm256_add_epi32, _mm256_cvtepi8_epi16, _mm256_loadu_si256,
    _mm256_madd_epi16, _mm256_setzero_si256, _mm256_storeu_si256, _mm_loadu_si128,
};

use crate::nn::fast::clip;
use crate::nn::graph::ParamTable;
use crate::nn::reference::{conv_output, ConvGeometry, ConvQuant, KernelError, SideOperand};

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

/// `sum (x - zp) * w` of one output channel's weights `w` (`depth` values) against the
/// im2col rows of four pixels (`pad16(depth)` values each). Callable only where AVX2 is
/// present (`unsafe` at the call).
#[target_feature(enable = "avx2")]
#[inline]
fn mac4(rows: [&[[i16; STEP]]; PIXELS], w: &[i8]) -> [i32; PIXELS] {
    let [r0, r1, r2, r3] = rows;
    let (blocks, tail) = w.as_chunks::<STEP>();
    let mut last = [0i8; STEP];
    if let Some(dst) = last.get_mut(..tail.len()) {
        dst.copy_from_slice(tail);
    }
    let weights = blocks.iter().chain((!tail.is_empty()).then_some(&last));
    let (mut a0, mut a1, mut a2, mut a3) = (
        _mm256_setzero_si256(),
        _mm256_setzero_si256(),
        _mm256_setzero_si256(),
        _mm256_setzero_si256(),
    );
    // One step per 16 depth values; the rows are as long as the padded depth, so the zip ends
    // with the weights.
    for ((((wv, x0), x1), x2), x3) in weights.zip(r0).zip(r1).zip(r2).zip(r3) {
        // SAFETY: every pointer below comes from a reference to an array of exactly the
        // vector's size (16 `i8` = 128 bits, 16 `i16` = 256 bits); unaligned loads need no
        // alignment.
        let (wv, v0, v1, v2, v3) = unsafe {
            (
                _mm_loadu_si128(wv.as_ptr().cast::<__m128i>()),
                _mm256_loadu_si256(x0.as_ptr().cast::<__m256i>()),
                _mm256_loadu_si256(x1.as_ptr().cast::<__m256i>()),
                _mm256_loadu_si256(x2.as_ptr().cast::<__m256i>()),
                _mm256_loadu_si256(x3.as_ptr().cast::<__m256i>()),
            )
        };
        let wv = _mm256_cvtepi8_epi16(wv);
        a0 = _mm256_add_epi32(a0, _mm256_madd_epi16(v0, wv));
        a1 = _mm256_add_epi32(a1, _mm256_madd_epi16(v1, wv));
        a2 = _mm256_add_epi32(a2, _mm256_madd_epi16(v2, wv));
        a3 = _mm256_add_epi32(a3, _mm256_madd_epi16(v3, wv));
    }
    let sum = |a: __m256i| {
        let mut lanes = [0i32; 8];
        // SAFETY: `lanes` is 8 `i32`, exactly the 256 bits written.
        unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast::<__m256i>(), a) };
        lanes.iter().fold(0i32, |s, &v| s.wrapping_add(v))
    };
    [sum(a0), sum(a1), sum(a2), sum(a3)]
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
        for co in 0..g.out_c {
            let w = main
                .weights
                .get(co * main.depth..(co + 1) * main.depth)
                .ok_or(KernelError::Shape)?;
            // SAFETY: `supports` returned true, so this CPU has AVX2.
            let acc = unsafe { mac4(main_rows, w) };
            let side_acc = match (&side_op, side_rows, side) {
                (Some(op), Some(sr), Some(s)) => {
                    let ws = op
                        .weights
                        .get(co * op.depth..(co + 1) * op.depth)
                        .ok_or(KernelError::Shape)?;
                    // SAFETY: as above.
                    let sa = unsafe { mac4(sr, ws) };
                    let m = s.multipliers.get(co).ok_or(KernelError::Shape)?;
                    Some((sa, m))
                }
                _ => None,
            };
            let p = params.get(co).ok_or(KernelError::Shape)?;
            for lane in 0..lanes {
                let a = acc.get(lane).copied().ok_or(KernelError::Shape)?;
                let side_part = match &side_acc {
                    Some((sa, m)) => Some((sa.get(lane).copied().ok_or(KernelError::Shape)?, *m)),
                    None => None,
                };
                let slot = output
                    .get_mut((pixel + lane) * g.out_c + co)
                    .ok_or(KernelError::Shape)?;
                *slot = conv_output(p.bias.wrapping_add(a), side_part, p, quant);
            }
        }
        pixel += lanes;
    }
    Ok(())
}
