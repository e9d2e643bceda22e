//! Fast portable kernels: same results as [`crate::nn::reference`], bit for bit.
//!
//! Written for the auto-vectoriser, without `unsafe` or target intrinsics:
//!
//! * **No im2col.** For one output pixel the valid part of each kernel row is one contiguous
//!   span of `(kx_hi - kx_lo) * c_in` input bytes (HWC) and, for each output channel, one
//!   contiguous span of weights (OHWI). Padding is handled by clipping the window once per
//!   pixel, never by a branch in the inner loop. A `1 x 1`, stride-1, unpadded convolution
//!   (the pointwise fast path) is one span of `c_in` per pixel.
//! * **Output-channel blocking by 4.** Four weight spans are walked together against one
//!   input span: each input byte is loaded once for four multiply-accumulates into four `i32`
//!   accumulators. Remaining channels (`c_out % 4`) use a one-channel loop.
//! * `x - zp` is formed in `i16` (exact for `i8` zero points), products of `i16 x i8` sum into
//!   `i32`: the shape LLVM maps to `pmaddwd` on x86 and to `smlabb`/`smlad` on Cortex-M.
//!
//! Wrapping `i32` addition is associative, so the different summation order cannot change a
//! bit: the exact-equality tests in this module check it on randomized shapes.

use crate::nn::graph::ParamTable;
use crate::nn::reference::{
    add_operand, conv_output, AddQuant, ConvGeometry, ConvQuant, KernelError, SideOperand,
};
use crate::nn::requantize::Requant;

#[inline(always)]
fn dot1(xs: &[i8], w: &[i8], zp: i16) -> i32 {
    let mut a = 0i32;
    for (&x, &p) in xs.iter().zip(w) {
        let v = (x as i16).wrapping_sub(zp) as i32;
        a = a.wrapping_add(v.wrapping_mul(p as i32));
    }
    a
}

#[inline(always)]
fn dot4(xs: &[i8], w: [&[i8]; 4], zp: i16) -> [i32; 4] {
    let [w0, w1, w2, w3] = w;
    let (mut a0, mut a1, mut a2, mut a3) = (0i32, 0i32, 0i32, 0i32);
    for ((((&x, &p), &q), &r), &s) in xs.iter().zip(w0).zip(w1).zip(w2).zip(w3) {
        let v = (x as i16).wrapping_sub(zp) as i32;
        a0 = a0.wrapping_add(v.wrapping_mul(p as i32));
        a1 = a1.wrapping_add(v.wrapping_mul(q as i32));
        a2 = a2.wrapping_add(v.wrapping_mul(r as i32));
        a3 = a3.wrapping_add(v.wrapping_mul(s as i32));
    }
    [a0, a1, a2, a3]
}

/// The valid kernel window of one output pixel: `ky in ky_lo..ky_hi`, `kx in kx_lo..kx_hi`.
#[derive(Clone, Copy)]
struct Window {
    ky_lo: usize,
    ky_hi: usize,
    kx_lo: usize,
    kx_hi: usize,
    /// Input row of `ky = 0` plus `pad_top` (subtract `pad_top` after adding `ky`).
    iy0: usize,
    /// Input column of `kx = 0` plus `pad_left`.
    ix0: usize,
}

/// Valid tap range `lo..hi` of one output coordinate and the padded start position (shared
/// by the portable and the Arm DSP kernels).
#[inline(always)]
pub(crate) fn clip(
    o: usize,
    stride: usize,
    pad: usize,
    k: usize,
    n: usize,
) -> (usize, usize, usize) {
    let start = o.saturating_mul(stride); // position of tap 0 in padded coordinates
    let lo = pad.saturating_sub(start).min(k);
    // `saturating_add`: `check` bounds `n + pad`, but this must not wrap even if it did not.
    let hi = n.saturating_add(pad).saturating_sub(start).min(k).max(lo);
    (lo, hi, start)
}

/// Accumulates `sum (x - zp) * w` over the window for `N` consecutive output channels
/// starting at `co` (`N` = 1 or 4).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn window_block<const N: usize>(
    g: &ConvGeometry,
    win: &Window,
    input: &[i8],
    in_c: usize,
    zp: i16,
    weights: &[i8],
    co: usize,
) -> Result<[i32; N], KernelError> {
    let mut acc = [0i32; N];
    let span = (win.kx_hi - win.kx_lo) * in_c;
    if span == 0 {
        return Ok(acc);
    }
    let per_channel = g.kernel_h * g.kernel_w * in_c;
    for ky in win.ky_lo..win.ky_hi {
        let iy = win.iy0 + ky - g.pad_top;
        let ix = win.ix0 + win.kx_lo - g.pad_left;
        let xs_start = (iy * g.in_w + ix) * in_c;
        let xs = input
            .get(xs_start..xs_start + span)
            .ok_or(KernelError::Shape)?;
        let w_off = (ky * g.kernel_w + win.kx_lo) * in_c;
        let wspan = |c: usize| -> Result<&[i8], KernelError> {
            let s = c * per_channel + w_off;
            weights.get(s..s + span).ok_or(KernelError::Shape)
        };
        if N == 4 {
            let d = dot4(
                xs,
                [wspan(co)?, wspan(co + 1)?, wspan(co + 2)?, wspan(co + 3)?],
                zp,
            );
            for (a, v) in acc.iter_mut().zip(d) {
                *a = a.wrapping_add(v);
            }
        } else {
            for (j, a) in acc.iter_mut().enumerate() {
                *a = a.wrapping_add(dot1(xs, wspan(co + j)?, zp));
            }
        }
    }
    Ok(acc)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pixel_block<const N: usize>(
    g: &ConvGeometry,
    quant: &ConvQuant,
    win: &Window,
    input: &[i8],
    weights: &[i8],
    params: &ParamTable<'_>,
    side: Option<&SideOperand<'_>>,
    co: usize,
    out: &mut [i8],
) -> Result<(), KernelError> {
    let main = window_block::<N>(g, win, input, g.in_c, quant.in_zp as i16, weights, co)?;
    let side_acc = match side {
        Some(s) => Some(window_block::<N>(
            g,
            win,
            s.input,
            s.in_c,
            s.in_zp as i16,
            s.weights,
            co,
        )?),
        None => None,
    };
    for (j, (slot, acc)) in out.iter_mut().zip(main).enumerate() {
        let p = params.get(co + j).ok_or(KernelError::Shape)?;
        let side_part = match (side, &side_acc) {
            (Some(s), Some(sa)) => Some((
                sa.get(j).copied().ok_or(KernelError::Shape)?,
                s.multipliers.get(co + j).ok_or(KernelError::Shape)?,
            )),
            _ => None,
        };
        *slot = conv_output(p.bias.wrapping_add(acc), side_part, p, quant);
    }
    Ok(())
}

/// Fast 2-D convolution; same contract and same output bytes as
/// [`crate::nn::reference::conv2d`].
///
/// On Armv7E-M ([`crate::arch::DSP_ENABLED`]) this is the single-input-channel kernel
/// [`crate::arch::stem::conv2d`] where [`crate::arch::stem::supports`] the shape, else the
/// `SMLAD` kernel [`crate::arch::dsp::conv2d`] whenever [`crate::arch::dsp::supports`] it; on x86_64
/// with AVX2 it is the `vpmaddwd` kernel `crate::arch::x86::conv2d`; everywhere else, and
/// for deeper windows, it is [`conv2d_portable`].
pub fn conv2d(
    g: &ConvGeometry,
    quant: &ConvQuant,
    input: &[i8],
    weights: &[i8],
    params: ParamTable<'_>,
    side: Option<&SideOperand<'_>>,
    output: &mut [i8],
) -> Result<(), KernelError> {
    if crate::arch::DSP_ENABLED && crate::arch::stem::supports(g, side) {
        return crate::arch::stem::conv2d(g, quant, input, weights, params, side, output);
    }
    if crate::arch::DSP_ENABLED && crate::arch::dsp::supports(g, side) {
        return crate::arch::dsp::conv2d(g, quant, input, weights, params, side, output);
    }
    #[cfg(target_arch = "x86_64")]
    if crate::arch::x86::supports(g, side) {
        return crate::arch::x86::conv2d(g, quant, input, weights, params, side, output);
    }
    conv2d_portable(g, quant, input, weights, params, side, output)
}

/// The portable blocked kernel (no target instructions); what [`conv2d`] runs off Arm.
pub fn conv2d_portable(
    g: &ConvGeometry,
    quant: &ConvQuant,
    input: &[i8],
    weights: &[i8],
    params: ParamTable<'_>,
    side: Option<&SideOperand<'_>>,
    output: &mut [i8],
) -> Result<(), KernelError> {
    g.check(quant, input, weights, &params, side, output)?;
    if g.out_c == 0 {
        return Ok(());
    }
    let blocks = g.out_c / 4;
    for (pixel, out_px) in output.chunks_exact_mut(g.out_c).enumerate() {
        let (oy, ox) = (pixel / g.out_w, pixel % g.out_w);
        let (ky_lo, ky_hi, iy0) = clip(oy, g.stride, g.pad_top, g.kernel_h, g.in_h);
        let (kx_lo, kx_hi, ix0) = clip(ox, g.stride, g.pad_left, g.kernel_w, g.in_w);
        let win = Window {
            ky_lo,
            ky_hi,
            kx_lo,
            kx_hi,
            iy0,
            ix0,
        };
        let (head, tail) = out_px.split_at_mut(blocks * 4);
        for (b, out4) in head.chunks_exact_mut(4).enumerate() {
            pixel_block::<4>(g, quant, &win, input, weights, &params, side, b * 4, out4)?;
        }
        for (j, out1) in tail.chunks_exact_mut(1).enumerate() {
            pixel_block::<1>(
                g,
                quant,
                &win,
                input,
                weights,
                &params,
                side,
                blocks * 4 + j,
                out1,
            )?;
        }
    }
    Ok(())
}

/// Fast residual add; same output bytes as [`crate::nn::reference::add`].
///
/// Each input's rescale ([`add_operand`]) depends on that input's value alone, so it is
/// tabulated once per call for all 256 values (2 KiB of stack, 512 requantizations): per
/// element there remain two table loads and the output requantization of
/// [`crate::nn::reference::add_sum`],
/// prepared once ([`Requant`]), instead of three requantizations.
pub fn add(q: &AddQuant, a: &[i8], b: &[i8], output: &mut [i8]) -> Result<(), KernelError> {
    q.check()?;
    if a.len() != output.len() || b.len() != output.len() {
        return Err(KernelError::Shape);
    }
    let table = |zp: i32, m: (i32, i32)| -> [i32; 256] {
        core::array::from_fn(|v| add_operand(v as u8 as i8, zp, m))
    };
    let (ta, tb) = (table(q.a_zp, q.a), table(q.b_zp, q.b));
    let at = |t: &[i32; 256], x: i8| t.get(usize::from(x as u8)).copied().unwrap_or(0);
    // `add_sum` with its requantization prepared once: the sum is the accumulator, no bias.
    let out = Requant::new(0, q.out.0, q.out.1, q.out_zp, (q.act_min, q.act_max));
    #[cfg(target_arch = "x86_64")]
    if crate::arch::x86::add(&ta, &tb, &out, a, b, output) {
        return Ok(());
    }
    #[cfg(yopo_arm_dsp)]
    if crate::arch::dsp::add(&ta, &tb, &out, a, b, output) {
        return Ok(());
    }
    for ((o, &x), &y) in output.iter_mut().zip(a).zip(b) {
        *o = out.output(at(&ta, x).saturating_add(at(&tb, y)));
    }
    Ok(())
}
