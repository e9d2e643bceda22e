//! Fixed-point requantization: TFLite **single rounding**.
//!
//! A convolution accumulates in `i32` at the scale `s_in * s_w[c]`; the output tensor has the
//! scale `s_out`. The real rescale factor `r = s_in * s_w[c] / s_out` is stored offline as a
//! Q31 multiplier `M` and a power-of-two exponent `shift` with `r ~= M * 2^(shift - 31)`
//! ([`quantize_multiplier`]). At run time, with `total_shift = 31 - shift`:
//!
//! ```text
//! requantize(acc, M, shift) = sat_i32((acc * M  +  2^(total_shift - 1))  >>  total_shift)
//! ```
//!
//! computed in `i64` with an arithmetic (flooring) right shift, so ties round **half up**
//! (towards +inf): `-2.5 -> -2`, `2.5 -> 3`. This is TFLite's `TFLITE_SINGLE_ROUNDING` and
//! CMSIS-NN's `CMSIS_NN_USE_SINGLE_ROUNDING`. One 64-bit multiply, one
//! add, one shift: no double rounding.
//!
//! Valid parameters: `M` in `[0, 2^31)` and `shift` in `[-31, 30]` (so `total_shift` in
//! `[1, 62]`). With those the `i64` arithmetic cannot overflow for any `i32` accumulator
//! (`|acc * M| <= 2^62`, the rounding term `<= 2^61`). The blob loader rejects other values;
//! the functions here clamp `shift` into range so that no input can make them panic.
//!
//! The split head convolution sums two accumulators at different scales (observation and
//! image features) with **one** rounding: [`requantize_pair`].

/// Smallest accepted `shift` (`total_shift = 62`).
pub const SHIFT_MIN: i32 = -31;
/// Largest accepted `shift` (`total_shift = 1`).
pub const SHIFT_MAX: i32 = 30;

#[inline(always)]
fn total_shift(shift: i32) -> u32 {
    // `31 - clamp(shift)` is in [1, 62].
    (31 - shift.clamp(SHIFT_MIN, SHIFT_MAX)) as u32
}

#[inline(always)]
fn round_shift_saturate(x: i64, total_shift: u32) -> i32 {
    let rounded = x.saturating_add(1i64 << (total_shift - 1)) >> total_shift;
    rounded.clamp(i32::MIN as i64, i32::MAX as i64) as i32
}

/// `sat_i32((acc * multiplier + 2^(30 - shift)) >> (31 - shift))`: TFLite single-rounding
/// `MultiplyByQuantizedMultiplier`. See the module documentation.
#[inline(always)]
pub fn requantize(acc: i32, multiplier: i32, shift: i32) -> i32 {
    let ts = total_shift(shift);
    round_shift_saturate(acc as i64 * multiplier as i64, ts)
}

/// Two accumulators, two multipliers, one shared shift, **one** rounding:
/// `sat_i32((acc_a * m_a + acc_b * m_b + 2^(30 - shift)) >> (31 - shift))`.
///
/// Used by the split head convolution: `acc_a` is the image-feature part (scale
/// `s_feat * s_w[c]`), `acc_b` the observation part (scale `s_obs * s_wobs[c]`); both real
/// factors are expressed against the same `shift` by [`quantize_multiplier_pair`]. The sum is
/// saturating in `i64`; with the accumulator bounds the loader enforces it never saturates.
#[inline(always)]
pub fn requantize_pair(acc_a: i32, m_a: i32, acc_b: i32, m_b: i32, shift: i32) -> i32 {
    let ts = total_shift(shift);
    let sum = (acc_a as i64 * m_a as i64).saturating_add(acc_b as i64 * m_b as i64);
    round_shift_saturate(sum, ts)
}

/// [`requantize`] of `bias + acc`, plus the output zero point and the clamp to the activation
/// range within int8, prepared once (per output channel, per residual add) for a hot loop.
///
/// Bit-identical to `clamp(requantize(bias + acc, M, shift) + zp, act_min, act_max)` clamped to
/// int8 for every `acc` (with wrapping `bias + acc`, as the kernels sum), and cheaper:
/// `|acc * M| <= 2^62` and the rounding term `<= 2^61`, so the saturating `i64` add never
/// saturates; with `total_shift = 31 - clamp(shift) >= 32` (every `shift <= -1`, real
/// multipliers below 0.5) the rounded product's high word shifted right by
/// `total_shift - 32` is already the `i32` result (`floor(floor(v / 2^32) / 2^e) =
/// floor(v / 2^(32 + e))`, and it cannot leave the `i32` range), so the 64-bit shift and
/// saturation drop out; and clamping to the clamped bounds equals `max(act_min)
/// .min(act_max).clamp(-128, 127)` for `act_min <= act_max` (which the kernels check).
#[derive(Clone, Copy, Debug)]
pub struct Requant {
    pub(crate) bias: i32,
    pub(crate) multiplier: i32,
    /// `31 - clamp(shift, SHIFT_MIN, SHIFT_MAX)`, in `[1, 62]`.
    pub(crate) total_shift: u32,
    /// `2^(total_shift - 1)`.
    pub(crate) round: i64,
    pub(crate) out_zp: i32,
    /// `clamp(act_min, -128, 127)`, `clamp(act_max, -128, 127)`.
    pub(crate) lo: i32,
    pub(crate) hi: i32,
}

impl Requant {
    /// Prepares the output of `bias + acc` for `(multiplier, shift)`, the output zero point
    /// and the activation range `(act_min, act_max)`.
    #[inline(always)]
    pub fn new(
        bias: i32,
        multiplier: i32,
        shift: i32,
        out_zp: i32,
        (act_min, act_max): (i32, i32),
    ) -> Self {
        let total_shift = total_shift(shift);
        let i8r = |v: i32| v.clamp(i8::MIN as i32, i8::MAX as i32);
        Requant {
            bias,
            multiplier,
            total_shift,
            round: 1i64 << (total_shift - 1),
            out_zp,
            lo: i8r(act_min),
            hi: i8r(act_max),
        }
    }

    /// The int8 output of accumulator `acc` (without the bias).
    #[inline(always)]
    pub fn output(&self, acc: i32) -> i8 {
        let [y] = self.outputs([acc]);
        y
    }

    /// [`Requant::output`] of `L` accumulators of this channel (the pixels of a kernel's run):
    /// which shift case applies is decided once for all of them, and the fields are read once.
    #[inline(always)]
    pub fn outputs<const L: usize>(&self, acc: [i32; L]) -> [i8; L] {
        let (bias, multiplier, round) = (self.bias, self.multiplier as i64, self.round);
        let (out_zp, lo, hi) = (self.out_zp, self.lo, self.hi);
        let product = |a: i32| bias.wrapping_add(a) as i64 * multiplier + round;
        // `max(lo).min(hi)` is the clamp for `lo <= hi` (`new` of bounds the kernels checked)
        // and cannot panic for other values.
        let finish = |y: i32| y.saturating_add(out_zp).max(lo).min(hi) as i8;
        if self.total_shift >= 32 {
            let e = self.total_shift - 32;
            acc.map(|a| finish(((product(a) >> 32) as i32) >> e))
        } else {
            let s = self.total_shift;
            acc.map(|a| finish((product(a) >> s).clamp(i32::MIN as i64, i32::MAX as i64) as i32))
        }
    }

    /// The [`Rescale`] of this channel for accumulators of magnitude at most `max_abs_acc`
    /// (see [`max_abs_acc`]), or `None` where it would not be bit-identical (`total_shift <
    /// 32`, a bias so large that `bias + acc` could leave the `i32` range, a zero point
    /// outside int8, or a 64-bit sum that could overflow: see [`Requant::fold_sum`]).
    #[inline(always)]
    pub fn fold(&self, max_abs_acc: u64) -> Option<Rescale> {
        self.fold_sum(max_abs_acc, Some(0))
    }

    /// [`Requant::fold`] where the 64-bit sum carries `extra` more in magnitude (a split
    /// convolution's side part; `None`: it overflowed): `None` unless the sum of `(|bias| +
    /// max_abs_acc) * |M|`, `round`, `extra` and `|zp| * 2^total_shift` is at most
    /// `i64::MAX`. (In `u64` with checked steps: it runs once per channel and call on the
    /// target.)
    #[inline(always)]
    fn fold_sum(&self, max_abs_acc: u64, extra: Option<u64>) -> Option<Rescale> {
        let exact_sum = self.bias.unsigned_abs() as u64 + max_abs_acc <= i32::MAX as u64;
        if self.total_shift < 32 || !exact_sum || !(-128..=127).contains(&self.out_zp) {
            return None;
        }
        // `|bias| + max_abs_acc < 2^31` and `|M| <= 2^31`: the product is below `2^62`.
        let main =
            (self.bias.unsigned_abs() as u64 + max_abs_acc) * self.multiplier.unsigned_abs() as u64;
        // `zp * 2^total_shift` is `zp * 2^e` in the high word (`e = total_shift - 32 <= 30`,
        // so `|zp * 2^e| < 2^38`); it must stay below `2^31` there.
        // (A multiply by `2^e`, not a 64-bit shift by a variable amount: this runs per
        // channel on the target.)
        let e = self.total_shift - 32;
        let zp_hi = self.out_zp as i64 * (1u32 << e) as i64;
        if zp_hi.unsigned_abs() >= 1 << 31 {
            return None;
        }
        let zp_term = zp_hi.unsigned_abs() << 32;
        let sum = main
            .checked_add(extra?)?
            .checked_add(self.round.unsigned_abs())?
            .checked_add(zp_term)?;
        if sum > i64::MAX as u64 {
            return None;
        }
        // Each term and the sum are within `i64` (checked above), so these are exact.
        let offset = (self.bias as i64 * self.multiplier as i64)
            .wrapping_add(self.round)
            .wrapping_add(zp_hi << 32);
        Some(Rescale {
            offset,
            multiplier: self.multiplier,
            shift: e,
        })
    }

    /// The [`Rescale`] of a split convolution's channel (see [`requantize_pair`]), whose main
    /// accumulators are at most `max_main` and side accumulators at most `max_side` in
    /// magnitude, with side multiplier `side_multiplier`: `None` where [`Requant::fold`] is, or
    /// where `|bias + acc| * |M| + |side_acc * side_M| + round + |zp| * 2^total_shift` could
    /// exceed `i64::MAX` (the reference's saturating sum would saturate). Where it is `Some`,
    /// an output of the pair is [`Rescale`]'s of the main accumulator with `offset + side_acc
    /// * side_M` as the offset ([`Rescale::with_side`]).
    #[inline(always)]
    pub fn fold_pair(&self, max_main: u64, max_side: u64, side_multiplier: i32) -> Option<Rescale> {
        let side = max_side.checked_mul(side_multiplier.unsigned_abs() as u64);
        self.fold_sum(max_main, side)
    }

    /// The zero point and clamp of the output.
    #[inline(always)]
    pub fn clamp(&self) -> OutputClamp {
        OutputClamp {
            out_zp: self.out_zp,
            lo: self.lo,
            hi: self.hi,
        }
    }
}

/// Largest accumulator magnitude of a window of `depth` int8 products `(x - zp) * w`:
/// `|x - zp| <= 255`, `|w| <= 128`.
#[inline(always)]
pub const fn max_abs_acc(depth: usize) -> u64 {
    depth as u64 * 255 * 128
}

/// One output channel's [`Requant`] with the bias and the output zero point folded into the
/// rounding term, for a hot loop: `offset = bias * M + 2^(s - 1) + zp * 2^s` (`s` =
/// `total_shift`), so an output is one 64-bit multiply-accumulate (`SMLAL`), an arithmetic
/// shift of the high word and the clamp.
///
/// [`Requant::fold`] makes one only where it is bit-identical to [`Requant::outputs`]: with
/// `total_shift >= 32` and `|bias| + |acc| <= i32::MAX` for every accumulator the layer can
/// produce, the kernels' wrapping `bias + acc` is the exact sum, so `(bias + acc) * M +
/// round + zp * 2^s = acc * M + offset`; `fold` checks that this sum cannot exceed
/// `i64::MAX` in magnitude, so the `i64` arithmetic does not overflow. `zp * 2^s` is a multiple of `2^s`,
/// so `floor(sum / 2^s)` is the reference's scaled value plus `zp`, exactly (and that value
/// is far inside `i32`, so the reference's saturating add of `zp` never saturates).
///
/// The layout (`repr(C)`, 16 bytes, little-endian on every target the kernels take) is what
/// the Arm kernels' fused `asm!` blocks read: `LDRD` of the offset's two words, `LDRD` of the
/// multiplier and the shift (`ASR` by register).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Rescale {
    /// `bias * multiplier + 2^(total_shift - 1) + out_zp * 2^total_shift`.
    pub(crate) offset: i64,
    pub(crate) multiplier: i32,
    /// `total_shift - 32`, in `[0, 30]`.
    pub(crate) shift: u32,
}

/// The activation clamp of a layer's outputs, as the fused kernels know it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// `[out_zp, 127]`.
    Relu,
    /// `[-128, 127]`.
    Linear,
    /// Any other range.
    Other,
}

/// The part of [`Requant`] shared by a layer's channels: output zero point and int8 clamp.
#[derive(Clone, Copy, Debug)]
pub struct OutputClamp {
    pub(crate) out_zp: i32,
    pub(crate) lo: i32,
    pub(crate) hi: i32,
}

impl OutputClamp {
    /// Whether the clamp is the whole int8 range `[-128, 127]`: linear layers, and ReLU
    /// layers whose output zero point is -128 (every ReLU calibrated from 0). The fused
    /// convolution blocks take these ([`Rescale::packed4`]).
    pub fn is_full(&self) -> bool {
        (self.lo, self.hi) == (-128, 127)
    }

    /// Which of the fused kernels' clamps this is.
    pub fn activation(&self) -> Activation {
        match (self.lo, self.hi) {
            (lo, 127) if lo == self.out_zp => Activation::Relu,
            (-128, 127) => Activation::Linear,
            _ => Activation::Other,
        }
    }
}

impl Rescale {
    /// `floor((acc * M + offset) / 2^total_shift)`, the zero point included: the high word
    /// of the 64-bit sum shifted by `total_shift - 32` (a shift amount above 31 fills with the
    /// sign, as `ASR` does).
    #[inline(always)]
    fn scaled(&self, acc: i32) -> i32 {
        let v = (acc as i64 * self.multiplier as i64).wrapping_add(self.offset);
        ((v >> 32) as i32) >> self.shift.min(31)
    }

    /// The int8 outputs of `L` accumulators (without the bias) of this channel, clamped to
    /// `[clamp.lo, clamp.hi]`: the same bytes as [`Requant::outputs`] of the [`Requant`] it
    /// was folded from.
    #[inline(always)]
    pub fn outputs<const L: usize>(&self, acc: [i32; L], clamp: OutputClamp) -> [i8; L] {
        let (lo, hi) = (clamp.lo, clamp.hi);
        acc.map(|a| self.scaled(a).max(lo).min(hi) as i8)
    }

    /// The four outputs of a layer whose clamp is the whole int8 range
    /// ([`OutputClamp::is_full`]) packed little-endian, by the sequence of the fused `asm!`
    /// blocks: `SSAT #8` of the scaled value.
    #[inline(always)]
    pub fn packed4(&self, acc: [i32; 4]) -> u32 {
        let lane = |a: i32| -> u32 { self.scaled(a).clamp(-128, 127) as u8 as u32 };
        let [a0, a1, a2, a3] = acc;
        lane(a0) | (lane(a1) << 8) | (lane(a2) << 16) | (lane(a3) << 24)
    }

    /// The offset of one pixel of a split convolution, `offset + side_acc * side_multiplier`
    /// (exact where [`Requant::fold_pair`] made this `Rescale`).
    #[inline(always)]
    pub fn with_side(&self, side_acc: i32, side_multiplier: i32) -> i64 {
        self.offset
            .wrapping_add(side_acc as i64 * side_multiplier as i64)
    }

    /// The four little-endian words of the layout the fused blocks read.
    #[inline(always)]
    pub fn words(&self) -> [u32; 4] {
        [
            self.offset as u32,
            (self.offset >> 32) as u32,
            self.multiplier as u32,
            self.shift,
        ]
    }

    /// The inverse of [`Rescale::words`].
    #[inline(always)]
    pub fn from_words([lo, hi, multiplier, shift]: [u32; 4]) -> Self {
        Rescale {
            offset: ((hi as u64) << 32 | lo as u64) as i64,
            multiplier: multiplier as i32,
            shift,
        }
    }
}

/// Converts a real rescale factor `r >= 0` into `(M, shift)` with `r ~= M * 2^(shift - 31)`
/// and `M` in `[2^30, 2^31)` (TFLite `QuantizeMultiplier`: `frexp`, round the mantissa to
/// Q31, renormalise if it rounds up to `2^31`).
///
/// Returns `(0, 0)` for `r == 0` or for factors too small to represent (`r < 2^-32`), and
/// `None` for negative, non-finite or too large (`r >= 2^30`) factors. Usable on the host and
/// in `no_std` (it uses `libm`).
pub fn quantize_multiplier(real: f64) -> Option<(i32, i32)> {
    if !real.is_finite() || real < 0.0 {
        return None;
    }
    if real == 0.0 {
        return Some((0, 0));
    }
    let (mantissa, exponent) = libm::frexp(real); // real = mantissa * 2^exponent, mantissa in [0.5, 1)
    let mut q = libm::round(mantissa * (1u64 << 31) as f64) as i64;
    let mut shift = exponent;
    if q == 1i64 << 31 {
        q /= 2;
        shift += 1;
    }
    if shift < SHIFT_MIN {
        return Some((0, 0));
    }
    if shift > SHIFT_MAX {
        return None;
    }
    Some((q as i32, shift))
}

/// Largest ratio of the two factors [`quantize_multiplier_pair`] accepts (`2^16`).
pub const MAX_PAIR_RATIO: f64 = 65536.0;

/// Expresses two real factors against one shared shift for [`requantize_pair`]:
/// returns `(m_a, m_b, shift)` with `r_a ~= m_a * 2^(shift - 31)` and `r_b ~= m_b * 2^(shift - 31)`.
/// The larger factor gets a full Q31 mantissa, the smaller one `31 - log2(r_big / r_small)`
/// significant bits. `None` under the same conditions as [`quantize_multiplier`], and when
/// the smaller non-zero factor is below `big / MAX_PAIR_RATIO` (it would keep fewer than 15
/// significant bits).
pub fn quantize_multiplier_pair(real_a: f64, real_b: f64) -> Option<(i32, i32, i32)> {
    if !real_a.is_finite() || !real_b.is_finite() || real_a < 0.0 || real_b < 0.0 {
        return None;
    }
    let (big, small) = if real_a >= real_b {
        (real_a, real_b)
    } else {
        (real_b, real_a)
    };
    if small > 0.0 && big > small * MAX_PAIR_RATIO {
        return None;
    }
    let (_, shift) = quantize_multiplier(big)?;
    let to_q = |r: f64| -> Option<i32> {
        let q = libm::round(libm::ldexp(r, 31 - shift));
        if q > i32::MAX as f64 {
            None
        } else {
            Some(q as i32)
        }
    };
    Some((to_q(real_a)?, to_q(real_b)?, shift))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact rational reference: round-half-up of `acc * m / 2^(31 - shift)` in i128.
    fn exact(acc: i32, m: i32, shift: i32) -> i32 {
        let ts = 31 - shift;
        let num = acc as i128 * m as i128;
        let den = 1i128 << ts;
        // floor((num + den/2) / den)
        let v = (num + den / 2).div_euclid(den);
        v.clamp(i32::MIN as i128, i32::MAX as i128) as i32
    }

    /// `Rescale` (bias folded into the rounding term) gives the bytes of `Requant` wherever
    /// `fold` makes one, and `fold` refuses the shifts and biases where it would not.
    #[test]
    fn folded_rescale_equals_requant() {
        let mut rng = fastrand::Rng::with_seed(0xF01D);
        let mut folded = 0;
        for i in 0..200_000 {
            let depth = rng.usize(1..=4608);
            let bound = max_abs_acc(depth);
            let bias = match i % 4 {
                0 => rng.i32(..),
                1 => rng.i32(-(1 << 20)..(1 << 20)),
                2 => [i32::MIN, i32::MAX, 0][rng.usize(0..3)],
                _ => (i32::MAX as u64 - bound) as i32 * if rng.bool() { 1 } else { -1 },
            };
            let multiplier = rng.i32((1 << 30)..=i32::MAX);
            let shift = rng.i32(SHIFT_MIN..=SHIFT_MAX);
            let zp = rng.i32(-128..=127);
            let lo = rng.i32(-128..=127);
            let hi = rng.i32(lo..=127);
            let rq = Requant::new(bias, multiplier, shift, zp, (lo, hi));
            let Some(r) = rq.fold(bound) else {
                // Refused only for a small shift, a bias too large, or a 64-bit sum that
                // could overflow (with the zero point's `zp * 2^s`).
                let sum = (bias.unsigned_abs() as u128 + bound as u128) * multiplier as u128
                    + rq.round as u128
                    + ((zp.unsigned_abs() as u128) << rq.total_shift);
                assert!(
                    rq.total_shift < 32
                        || bias.unsigned_abs() as u64 + bound > i32::MAX as u64
                        || sum > i64::MAX as u128,
                    "{rq:?}"
                );
                continue;
            };
            folded += 1;
            let b = bound as i32;
            let acc: [i32; 4] = core::array::from_fn(|l| match l {
                0 => b,
                1 => -b,
                _ => rng.i32(-b..=b),
            });
            assert_eq!(
                r.outputs(acc, rq.clamp()),
                rq.outputs(acc),
                "{rq:?} {acc:?}"
            );
            assert_eq!(Rescale::from_words(r.words()), r);
        }
        assert!(folded > 50_000, "{folded}");
    }

    /// A split convolution's pair folded ([`Requant::fold_pair`], [`Rescale::with_side`])
    /// against [`requantize_pair`] with the reference's clamp, at the accumulator bounds and
    /// inside them, for every shift and any side multiplier.
    #[test]
    fn folded_pair_equals_requantize_pair() {
        let mut rng = fastrand::Rng::with_seed(0x5A1D);
        let mut folded = 0;
        for i in 0..200_000 {
            let (main_depth, side_depth) = (rng.usize(1..=4608), rng.usize(1..=512));
            let (bound, side_bound) = (max_abs_acc(main_depth), max_abs_acc(side_depth));
            let bias = match i % 3 {
                0 => rng.i32(..),
                1 => rng.i32(-(1 << 20)..(1 << 20)),
                _ => (i32::MAX as u64 - bound) as i32 * if rng.bool() { 1 } else { -1 },
            };
            let multiplier = rng.i32((1 << 30)..=i32::MAX);
            let side_multiplier = match i % 5 {
                0 => i32::MAX,
                1 => rng.i32(..),
                _ => rng.i32((1 << 30)..=i32::MAX),
            };
            let shift = rng.i32(SHIFT_MIN..=SHIFT_MAX);
            let zp = rng.i32(-128..=127);
            let lo = rng.i32(-128..=127);
            let hi = rng.i32(lo..=127);
            let rq = Requant::new(bias, multiplier, shift, zp, (lo, hi));
            let Some(r) = rq.fold_pair(bound, side_bound, side_multiplier) else {
                continue;
            };
            folded += 1;
            let (b, sb) = (bound as i32, side_bound.min(i32::MAX as u64) as i32);
            for l in 0..4 {
                let acc = [b, -b, rng.i32(-b..=b), 0][l];
                let side = [sb, -sb, 0, rng.i32(-sb..=sb)][(l + i) % 4];
                let want = requantize_pair(
                    bias.wrapping_add(acc),
                    multiplier,
                    side,
                    side_multiplier,
                    shift,
                )
                .saturating_add(zp)
                .max(lo)
                .min(hi)
                .clamp(-128, 127) as i8;
                let lane = Rescale {
                    offset: r.with_side(side, side_multiplier),
                    ..r
                };
                assert_eq!(
                    lane.outputs([acc], rq.clamp()),
                    [want],
                    "{rq:?} {acc} {side}"
                );
            }
        }
        assert!(folded > 50_000, "{folded}");
    }

    /// The fused blocks' `SSAT #8` is the full clamp: `packed4` is `clamp(y, -128, 127)` of
    /// the scaled value `y` (the zero point already in it) for every `y`.
    #[test]
    fn packed4_saturation_is_the_full_clamp() {
        let mut rng = fastrand::Rng::with_seed(44);
        for i in 0..100_000 {
            let y = match i % 4 {
                0 => rng.i32(-600..600),
                1 => rng.i32(..),
                2 => [i32::MIN, i32::MAX, 0, -1, -128, -129, 127, 128][rng.usize(0..8)],
                _ => rng.i32(-300..300),
            };
            // Scaled value `y` for every accumulator: multiplier 0, offset y * 2^32, shift 0.
            let r = Rescale {
                offset: (y as i64) << 32,
                multiplier: 0,
                shift: 0,
            };
            let want = y.clamp(-128, 127) as u8 as u32;
            assert_eq!(r.packed4([1; 4]), want * 0x0101_0101, "y {y}");
            let full = OutputClamp {
                out_zp: 0,
                lo: -128,
                hi: 127,
            };
            assert!(full.is_full());
            assert_eq!(r.outputs([1], full), [want as u8 as i8]);
        }
    }

    #[test]
    fn pair_rejects_large_ratios() {
        assert!(quantize_multiplier_pair(0.5, 0.5 / 65536.0).is_some());
        assert!(quantize_multiplier_pair(0.5 / 65536.0, 0.5).is_some());
        // The smaller factor would keep under 15 significant bits (accepted before).
        assert_eq!(quantize_multiplier_pair(0.5, 0.5 / 70000.0), None);
        assert_eq!(quantize_multiplier_pair(1e-9, 0.5), None);
        // An exact zero is represented exactly.
        assert_eq!(quantize_multiplier_pair(0.5, 0.0), Some((1 << 30, 0, 0)));
    }

    #[test]
    fn ties_round_half_up_like_tflite_single_rounding() {
        // Multiplier 0.5 (M = 2^30, shift 0): every odd input is a tie, and each goes up
        // (towards +inf), neither to even nor away from zero: -2.5 -> -2, -1.5 -> -1, 2.5 -> 3.
        let got: [i32; 11] = core::array::from_fn(|i| requantize(i as i32 - 5, 1 << 30, 0));
        assert_eq!(got, [-2, -2, -1, -1, 0, 0, 1, 1, 2, 2, 3]);
    }

    #[test]
    fn negative_values_and_identity() {
        // M = 2^30, shift 1 is the factor 1.0.
        for x in [
            -1_000_000,
            -129,
            -1,
            0,
            1,
            127,
            1_000_000,
            i32::MIN,
            i32::MAX,
        ] {
            assert_eq!(requantize(x, 1 << 30, 1), x);
        }
        // -3 * 0.25 = -0.75 -> -1 ; -2 * 0.25 = -0.5 -> 0 (half up) ; -6 * 0.25 = -1.5 -> -1.
        assert_eq!(requantize(-3, 1 << 30, -1), -1);
        assert_eq!(requantize(-2, 1 << 30, -1), 0);
        assert_eq!(requantize(-6, 1 << 30, -1), -1);
    }

    #[test]
    fn extreme_shifts() {
        // total_shift 62: everything rounds to 0 except the largest magnitudes.
        assert_eq!(
            requantize(i32::MAX, i32::MAX, SHIFT_MIN),
            exact(i32::MAX, i32::MAX, SHIFT_MIN)
        );
        assert_eq!(
            requantize(i32::MIN, i32::MAX, SHIFT_MIN),
            exact(i32::MIN, i32::MAX, SHIFT_MIN)
        );
        assert_eq!(requantize(1, i32::MAX, SHIFT_MIN), 0);
        // total_shift 1: factor ~2^30.
        assert_eq!(requantize(1, 1 << 30, SHIFT_MAX), 1 << 29);
        // Out-of-range shifts are clamped, never a panic.
        assert_eq!(
            requantize(5, 1 << 30, 100),
            requantize(5, 1 << 30, SHIFT_MAX)
        );
        assert_eq!(
            requantize(5, 1 << 30, -100),
            requantize(5, 1 << 30, SHIFT_MIN)
        );
    }

    #[test]
    fn saturation() {
        assert_eq!(requantize(i32::MAX, i32::MAX, SHIFT_MAX), i32::MAX);
        assert_eq!(requantize(i32::MIN, i32::MAX, SHIFT_MAX), i32::MIN);
        assert_eq!(requantize(i32::MIN, i32::MIN, SHIFT_MAX), i32::MAX);
        assert_eq!(
            requantize_pair(i32::MAX, i32::MAX, i32::MAX, i32::MAX, SHIFT_MAX),
            i32::MAX
        );
        assert_eq!(
            requantize_pair(i32::MIN, i32::MAX, i32::MIN, i32::MAX, SHIFT_MAX),
            i32::MIN
        );
    }

    #[test]
    fn matches_exact_rational_rounding_on_random_inputs() {
        let mut rng = fastrand::Rng::with_seed(0x5eed_0001);
        for _ in 0..200_000 {
            let acc = rng.i32(..) >> rng.u32(0..31);
            let m = rng.i32(0..=i32::MAX);
            let shift = rng.i32(SHIFT_MIN..=SHIFT_MAX);
            assert_eq!(
                requantize(acc, m, shift),
                exact(acc, m, shift),
                "{acc} {m} {shift}"
            );
            let acc_b = rng.i32(..) >> rng.u32(0..31);
            let m_b = rng.i32(0..=i32::MAX);
            let ts = 31 - shift;
            let num = acc as i128 * m as i128 + acc_b as i128 * m_b as i128;
            let den = 1i128 << ts;
            let want = (num + den / 2)
                .div_euclid(den)
                .clamp(i32::MIN as i128, i32::MAX as i128);
            assert_eq!(requantize_pair(acc, m, acc_b, m_b, shift) as i128, want);
        }
    }

    #[test]
    fn quantize_multiplier_round_trips() {
        assert_eq!(quantize_multiplier(0.5), Some((1 << 30, 0)));
        assert_eq!(quantize_multiplier(1.0), Some((1 << 30, 1)));
        assert_eq!(quantize_multiplier(0.0), Some((0, 0)));
        assert_eq!(quantize_multiplier(-1.0), None);
        assert_eq!(quantize_multiplier(f64::NAN), None);
        assert_eq!(quantize_multiplier(1e12), None);
        assert_eq!(quantize_multiplier(1e-12), Some((0, 0)));
        // Mantissa rounding up to 2^31 renormalises.
        let (m, s) = quantize_multiplier(1.0 - 1e-12).unwrap();
        assert_eq!((m, s), (1 << 30, 1));
        let mut rng = fastrand::Rng::with_seed(7);
        for _ in 0..10_000 {
            let r = libm::exp(rng.f64() * 20.0 - 15.0);
            let (m, s) = quantize_multiplier(r).unwrap();
            assert!((1 << 30..=i32::MAX).contains(&m));
            let back = m as f64 * libm::ldexp(1.0, s - 31);
            assert!(((back - r) / r).abs() < 1e-9);
            // On a large accumulator the fixed-point result is within 1 of the real product.
            let acc = 1_000_000;
            let want = acc as f64 * r;
            if want.abs() < 1e9 {
                assert!((requantize(acc, m, s) as f64 - want).abs() <= 1.0);
            }
        }
        let (a, b, s) = quantize_multiplier_pair(0.01, 0.002).unwrap();
        assert_eq!((a, s), quantize_multiplier(0.01).unwrap());
        assert!((b as f64 * libm::ldexp(1.0, s - 31) - 0.002).abs() < 1e-11);
    }
}
