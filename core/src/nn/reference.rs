//! Plain scalar reference kernels: the definition of the int8 arithmetic.
//!
//! Every optimized kernel ([`crate::nn::fast`]) must produce exactly the same bytes as these,
//! on every shape. They loop in the most obvious order and read every element through
//! bounds-checked accessors; speed is not a goal here.
//!
//! Accumulation uses wrapping `i32` arithmetic. A validated graph never wraps (see
//! [`crate::nn::graph::MAX_TAPS`]), and because wrapping addition is associative and
//! commutative, any summation order gives the same bits even for unvalidated inputs.

use crate::nn::graph::{ChannelParams, I32Table, ParamTable, ADD_LEFT_SHIFT};
use crate::nn::requantize::{requantize, requantize_pair};

/// Geometry of a convolution (HWC input and output, OHWI weights), in elements.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeometry {
    /// Input rows.
    pub in_h: usize,
    /// Input columns.
    pub in_w: usize,
    /// Input channels.
    pub in_c: usize,
    /// Output rows.
    pub out_h: usize,
    /// Output columns.
    pub out_w: usize,
    /// Output channels.
    pub out_c: usize,
    /// Kernel rows.
    pub kernel_h: usize,
    /// Kernel columns.
    pub kernel_w: usize,
    /// Stride, both axes.
    pub stride: usize,
    /// Zero-point rows above the input.
    pub pad_top: usize,
    /// Zero-point columns left of the input.
    pub pad_left: usize,
}

/// Quantization of a convolution's main input and its output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvQuant {
    /// Main input zero point.
    pub in_zp: i32,
    /// Output zero point.
    pub out_zp: i32,
    /// Output clamp minimum.
    pub act_min: i32,
    /// Output clamp maximum.
    pub act_max: i32,
}

/// The side input of a split convolution: same rows and columns as the main input.
#[derive(Clone, Copy, Debug)]
pub struct SideOperand<'a> {
    /// HWC activations.
    pub input: &'a [i8],
    /// Channels of `input`.
    pub in_c: usize,
    /// Zero point of `input`.
    pub in_zp: i32,
    /// OHWI weights, `out_c * kernel_h * kernel_w * in_c`.
    pub weights: &'a [i8],
    /// Per output channel `i32` multiplier (shares the channel's shift).
    pub multipliers: I32Table<'a>,
}

/// Slices that do not match the geometry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelError {
    /// A slice length disagrees with the geometry, or the geometry is degenerate.
    Shape,
    /// A zero point is outside `[-128, 127]` or `act_min > act_max`.
    Quant,
}

impl core::fmt::Display for KernelError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            KernelError::Shape => {
                "slice lengths disagree with the convolution geometry, or the geometry is degenerate"
            }
            KernelError::Quant => {
                "a zero point is outside -128..=127, or the activation minimum exceeds the maximum"
            }
        })
    }
}

impl core::error::Error for KernelError {}

impl ConvGeometry {
    /// Checks the slice lengths of a convolution against this geometry.
    pub fn check(
        &self,
        quant: &ConvQuant,
        input: &[i8],
        weights: &[i8],
        params: &ParamTable<'_>,
        side: Option<&SideOperand<'_>>,
        output: &[i8],
    ) -> Result<(), KernelError> {
        // Zero extents first: with any of them zero the slice lengths no longer bound the
        // others (`in_h` could be `usize::MAX` for an empty input).
        if [
            self.in_h,
            self.in_w,
            self.in_c,
            self.out_h,
            self.out_w,
            self.out_c,
            self.kernel_h,
            self.kernel_w,
        ]
        .contains(&0)
        {
            return Err(KernelError::Shape);
        }
        let taps = self
            .kernel_h
            .checked_mul(self.kernel_w)
            .ok_or(KernelError::Shape)?;
        let n_in = mul3(self.in_h, self.in_w, self.in_c)?;
        let n_out = mul3(self.out_h, self.out_w, self.out_c)?;
        let n_w = mul3(self.out_c, taps, self.in_c)?;
        let reach_h = (self.out_h.saturating_sub(1))
            .checked_mul(self.stride)
            .and_then(|v| v.checked_add(self.kernel_h));
        let reach_w = (self.out_w.saturating_sub(1))
            .checked_mul(self.stride)
            .and_then(|v| v.checked_add(self.kernel_w));
        if self.stride == 0
            || self.stride > 16
            || self.kernel_h > 255
            || self.kernel_w > 255
            || self.pad_top >= self.kernel_h
            || self.pad_left >= self.kernel_w
            || reach_h
                .zip(padded(self.in_h, self.pad_top, self.kernel_h))
                .is_none_or(|(r, p)| r > p)
            || reach_w
                .zip(padded(self.in_w, self.pad_left, self.kernel_w))
                .is_none_or(|(r, p)| r > p)
            || input.len() != n_in
            || output.len() != n_out
            || weights.len() != n_w
            || params.len() < self.out_c
        {
            return Err(KernelError::Shape);
        }
        let zp_ok = |z: i32| (i8::MIN as i32..=i8::MAX as i32).contains(&z);
        if !zp_ok(quant.in_zp) || !zp_ok(quant.out_zp) || quant.act_min > quant.act_max {
            return Err(KernelError::Quant);
        }
        if let Some(s) = side {
            if !zp_ok(s.in_zp) {
                return Err(KernelError::Quant);
            }
            let n_sin = mul3(self.in_h, self.in_w, s.in_c)?;
            let n_sw = mul3(self.out_c, taps, s.in_c)?;
            if s.input.len() != n_sin
                || s.weights.len() != n_sw
                || s.multipliers.get(self.out_c.saturating_sub(1)).is_none()
            {
                return Err(KernelError::Shape);
            }
        }
        Ok(())
    }
}

/// `n + 2 * pad + k`, `None` on overflow.
fn padded(n: usize, pad: usize, k: usize) -> Option<usize> {
    pad.checked_mul(2)
        .and_then(|p| p.checked_add(n))
        .and_then(|v| v.checked_add(k))
}

fn mul3(a: usize, b: usize, c: usize) -> Result<usize, KernelError> {
    a.checked_mul(b)
        .and_then(|x| x.checked_mul(c))
        .ok_or(KernelError::Shape)
}

/// Final step of a convolution output: requantize (with the side accumulator, if any), add
/// the output zero point, clamp. Shared by all convolution kernels.
#[inline(always)]
pub fn conv_output(acc: i32, side: Option<(i32, i32)>, p: ChannelParams, quant: &ConvQuant) -> i8 {
    let scaled = match side {
        None => requantize(acc, p.multiplier, p.shift),
        Some((side_acc, side_mult)) => {
            requantize_pair(acc, p.multiplier, side_acc, side_mult, p.shift)
        }
    };
    // `max(..).min(..)`, not `clamp`: identical for `act_min <= act_max` (which `check`
    // guarantees) and total otherwise, so this public helper cannot panic.
    scaled
        .saturating_add(quant.out_zp)
        .max(quant.act_min)
        .min(quant.act_max)
        .clamp(i8::MIN as i32, i8::MAX as i32) as i8
}

/// Sum over the kernel window of `(x - zp) * w` for one output pixel and channel; padded taps
/// contribute nothing.
#[allow(clippy::too_many_arguments)]
fn window_sum(
    g: &ConvGeometry,
    input: &[i8],
    in_c: usize,
    zp: i32,
    weights: &[i8],
    oy: usize,
    ox: usize,
    co: usize,
) -> i32 {
    let mut acc = 0i32;
    for ky in 0..g.kernel_h {
        for kx in 0..g.kernel_w {
            let iy = (oy * g.stride + ky) as isize - g.pad_top as isize;
            let ix = (ox * g.stride + kx) as isize - g.pad_left as isize;
            if iy < 0 || ix < 0 || iy as usize >= g.in_h || ix as usize >= g.in_w {
                continue;
            }
            for ci in 0..in_c {
                let xi = (iy as usize * g.in_w + ix as usize) * in_c + ci;
                let wi = ((co * g.kernel_h + ky) * g.kernel_w + kx) * in_c + ci;
                let x = input.get(xi).copied().unwrap_or(0) as i32;
                let w = weights.get(wi).copied().unwrap_or(0) as i32;
                acc = acc.wrapping_add(x.wrapping_sub(zp).wrapping_mul(w));
            }
        }
    }
    acc
}

/// Reference 2-D convolution with optional side input. See [`crate::nn::graph::Conv2d`].
///
/// For each output pixel `(oy, ox)` and channel `c`:
///
/// ```text
/// acc      = bias[c] + sum_{ky,kx,ci} (x[oy*s+ky-pt, ox*s+kx-pl, ci] - zp_in) * w[c,ky,kx,ci]
/// side_acc =           sum_{ky,kx,ci} (side[..] - zp_side) * w_side[c,ky,kx,ci]
/// out      = clamp(rq(acc, side_acc) + zp_out, act_min, act_max)
/// ```
///
/// with `rq` = [`requantize`] (no side) or [`requantize_pair`].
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
    for oy in 0..g.out_h {
        for ox in 0..g.out_w {
            for co in 0..g.out_c {
                let p = params.get(co).ok_or(KernelError::Shape)?;
                let acc = p.bias.wrapping_add(window_sum(
                    g,
                    input,
                    g.in_c,
                    quant.in_zp,
                    weights,
                    oy,
                    ox,
                    co,
                ));
                let side_part = match side {
                    None => None,
                    Some(s) => Some((
                        window_sum(g, s.input, s.in_c, s.in_zp, s.weights, oy, ox, co),
                        s.multipliers.get(co).ok_or(KernelError::Shape)?,
                    )),
                };
                let y = conv_output(acc, side_part, p, quant);
                let slot = output
                    .get_mut((oy * g.out_w + ox) * g.out_c + co)
                    .ok_or(KernelError::Shape)?;
                *slot = y;
            }
        }
    }
    Ok(())
}

/// Requantization parameters of a residual add (see [`crate::nn::graph::Add`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AddQuant {
    /// Zero point of `a`.
    pub a_zp: i32,
    /// Zero point of `b`.
    pub b_zp: i32,
    /// Output zero point.
    pub out_zp: i32,
    /// `(multiplier, shift)` of `a`.
    pub a: (i32, i32),
    /// `(multiplier, shift)` of `b`.
    pub b: (i32, i32),
    /// `(multiplier, shift)` of the sum.
    pub out: (i32, i32),
    /// Output clamp minimum.
    pub act_min: i32,
    /// Output clamp maximum.
    pub act_max: i32,
}

/// One element of a residual add (TFLite's integer add, single rounding):
///
/// ```text
/// a' = rq((a - zp_a) << 20, m_a, s_a)        // to a common scale 2 max(s_a, s_b) / 2^20
/// b' = rq((b - zp_b) << 20, m_b, s_b)
/// out = clamp(rq(a' + b', m_out, s_out) + zp_out, act_min, act_max)
/// ```
#[inline(always)]
pub fn add_element(a: i8, b: i8, q: &AddQuant) -> i8 {
    add_sum(add_operand(a, q.a_zp, q.a), add_operand(b, q.b_zp, q.b), q)
}

/// One input of a residual add at the common scale: `rq((x - zp) << 20, m, s)`. A function of
/// `x` alone, so a kernel may tabulate it ([`crate::nn::fast::add`]).
#[inline(always)]
pub fn add_operand(x: i8, zp: i32, (multiplier, shift): (i32, i32)) -> i32 {
    // |x - zp| <= 255 for valid zero points, so the shifted value is below 2^28.
    requantize(
        (x as i32).wrapping_sub(zp) << ADD_LEFT_SHIFT,
        multiplier,
        shift,
    )
}

/// The output of a residual add from its two [`add_operand`]s.
#[inline(always)]
pub fn add_sum(ra: i32, rb: i32, q: &AddQuant) -> i8 {
    // Total for any `q` (see `conv_output`); `AddQuant::check` rejects bad parameters.
    requantize(ra.saturating_add(rb), q.out.0, q.out.1)
        .saturating_add(q.out_zp)
        .max(q.act_min)
        .min(q.act_max)
        .clamp(i8::MIN as i32, i8::MAX as i32) as i8
}

impl AddQuant {
    /// Checks the zero points (in `[-128, 127]`, like [`ConvGeometry::check`]) and the
    /// clamp range (`act_min <= act_max`).
    pub fn check(&self) -> Result<(), KernelError> {
        let zp_ok = |z: i32| (i8::MIN as i32..=i8::MAX as i32).contains(&z);
        if !zp_ok(self.a_zp) || !zp_ok(self.b_zp) || !zp_ok(self.out_zp) {
            return Err(KernelError::Quant);
        }
        if self.act_min > self.act_max {
            return Err(KernelError::Quant);
        }
        Ok(())
    }
}

/// Reference residual add over equal-length tensors.
pub fn add(q: &AddQuant, a: &[i8], b: &[i8], output: &mut [i8]) -> Result<(), KernelError> {
    q.check()?;
    if a.len() != output.len() || b.len() != output.len() {
        return Err(KernelError::Shape);
    }
    for i in 0..output.len() {
        let x = a.get(i).copied().ok_or(KernelError::Shape)?;
        let y = b.get(i).copied().ok_or(KernelError::Shape)?;
        let slot = output.get_mut(i).ok_or(KernelError::Shape)?;
        *slot = add_element(x, y, q);
    }
    Ok(())
}
