//! Deterministic synthetic networks: a small, seeded random-weight model with the full
//! contract (96 x 160 depth and 3 x 5 x 9 observation in, 3 x 5 x 35 head out), written with
//! [`ModelBuilder`]. For tests, benchmarks and examples of the builder; not a trained model.
//!
//! Weights are He-uniform (`|w| <= sqrt(6 / fan_in)`) quantized per output channel, biases
//! small, and activation scales fixed so that ReLU activations of about unit RMS use the int8
//! range without vanishing or saturating.

use crate::blob::{
    add_multipliers, conv_multiplier, side_multipliers, BlobError, ConvSpec, ModelBuilder,
};
use crate::config::{HEAD_CHANNELS, OBS_CHANNELS};
use crate::nn::graph::{ChannelParams, QuantParams, DEPTH_INPUT, OBS_INPUT};

/// SplitMix64: tiny deterministic generator (same sequence on every target).
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[-1, 1)`.
    pub fn signed_unit(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 23) as f32) - 1.0
    }
    /// Uniform integer in `[lo, hi]` (both inclusive). Total: an empty or single-value range
    /// (`hi <= lo`) gives `lo` without drawing.
    pub fn range_i32(&mut self, lo: i32, hi: i32) -> i32 {
        if hi <= lo {
            return lo;
        }
        // 1 <= span <= 2^32: no overflow in i64, never zero.
        let span = (i64::from(hi) - i64::from(lo) + 1) as u64;
        (i64::from(lo) + (self.next_u64() % span) as i64) as i32
    }
}

/// Scale of the depth input (`[0, 1]` on `[-128, 127]`).
pub const DEPTH_QUANT: QuantParams = QuantParams {
    scale: 1.0 / 255.0,
    zero_point: -128,
};
/// Scale of the observation map (`[-1.5, 1.5]`).
pub const OBS_QUANT: QuantParams = QuantParams {
    scale: 1.5 / 127.0,
    zero_point: 0,
};
const RELU_QUANT: QuantParams = QuantParams {
    scale: 4.0 / 255.0,
    zero_point: -128,
};
const LINEAR_QUANT: QuantParams = QuantParams {
    scale: 4.0 / 127.0,
    zero_point: 0,
};
const HEAD_QUANT: QuantParams = QuantParams {
    scale: 3.0 / 127.0,
    zero_point: 0,
};

/// Weight-section bytes enough for [`tiny_model`] at `width <= 4`.
pub const TINY_WEIGHTS_BYTES: usize = 512 * 1024;

struct Layer {
    params: [ChannelParams; 256],
    side_weights: [i8; 2304],
    side_mult: [i32; 256],
}

fn random_conv(
    rng: &mut SplitMix64,
    layer: &mut Layer,
    s_in: f32,
    s_out: f32,
    out_c: usize,
    fan: usize,
) -> Result<(), BlobError> {
    let bound = libm::sqrtf(6.0 / fan as f32);
    let s_w = bound / 127.0;
    let m = conv_multiplier(s_in, s_w, s_out).ok_or(BlobError::BadArgument)?;
    for p in layer
        .params
        .get_mut(..out_c)
        .ok_or(BlobError::BadArgument)?
    {
        let bias_real = 0.05 * rng.signed_unit();
        *p = ChannelParams {
            bias: libm::roundf(bias_real / (s_in * s_w)) as i32,
            multiplier: m.0,
            shift: m.1,
        };
    }
    Ok(())
}

/// Builds a seeded random network with channel width `8 * width` (`width` in `1..=4`) into
/// `weights_buf` (at least [`TINY_WEIGHTS_BYTES`]) and writes its blob into `blob_buf`;
/// returns the blob length.
///
/// Stem `5x5/2` ReLU -> `3x3/2` -> residual block (two `3x3/1`, add, ReLU) -> three `3x3/2`
/// -> `1x1` features -> split head `1x1` (features + observation) ReLU -> `1x1` ReLU -> `1x1`
/// to 35 channels.
pub fn tiny_model(
    seed: u64,
    width: usize,
    weights_buf: &mut [u8],
    blob_buf: &mut [u8],
) -> Result<usize, BlobError> {
    build(seed, width, true, weights_buf, blob_buf)
}

/// [`tiny_model`] at width 1 without the residual block: 3.3 M MACs (the compact network has
/// 38.6 M), the whole contract and every op kind but the add. For fuzzing the planner, where
/// the network's cost, not its shape, bounds the executions per second.
pub fn lean_model(
    seed: u64,
    weights_buf: &mut [u8],
    blob_buf: &mut [u8],
) -> Result<usize, BlobError> {
    build(seed, 1, false, weights_buf, blob_buf)
}

fn build(
    seed: u64,
    width: usize,
    residual: bool,
    weights_buf: &mut [u8],
    blob_buf: &mut [u8],
) -> Result<usize, BlobError> {
    if !(1..=4).contains(&width) {
        return Err(BlobError::BadArgument);
    }
    let c = 8 * width;
    let mut rng = SplitMix64(seed);
    let mut layer = Layer {
        params: [ChannelParams::default(); 256],
        side_weights: [0; 2304],
        side_mult: [0; 256],
    };
    let mut b = ModelBuilder::new(weights_buf, DEPTH_QUANT, OBS_QUANT)?;
    let conv = |b: &mut ModelBuilder<'_>,
                rng: &mut SplitMix64,
                layer: &mut Layer,
                input: u16,
                in_c: usize,
                out_c: usize,
                spec: ConvSpec,
                q: QuantParams|
     -> Result<u16, BlobError> {
        let s_in = b
            .graph()
            .tensor(input)
            .ok_or(BlobError::BadArgument)?
            .quant
            .scale;
        let fan = spec.kernel_h as usize * spec.kernel_w as usize * in_c;
        random_conv(rng, layer, s_in, q.scale, out_c, fan)?;
        // Weights after the parameters so the sequence per layer is fixed.
        let mut wrng = SplitMix64(rng.next_u64());
        b.conv(
            input,
            spec,
            q,
            (0..out_c * fan).map(|_| wrng.range_i32(-127, 127) as i8),
            layer.params.get(..out_c).ok_or(BlobError::BadArgument)?,
        )
    };
    let t = conv(
        &mut b,
        &mut rng,
        &mut layer,
        DEPTH_INPUT,
        1,
        c,
        ConvSpec::square(5, 2, 2, true),
        RELU_QUANT,
    )?;
    let t = conv(
        &mut b,
        &mut rng,
        &mut layer,
        t,
        c,
        2 * c,
        ConvSpec::square(3, 2, 1, true),
        RELU_QUANT,
    )?;
    let t = if residual {
        let r = conv(
            &mut b,
            &mut rng,
            &mut layer,
            t,
            2 * c,
            2 * c,
            ConvSpec::square(3, 1, 1, true),
            RELU_QUANT,
        )?;
        let r = conv(
            &mut b,
            &mut rng,
            &mut layer,
            r,
            2 * c,
            2 * c,
            ConvSpec::square(3, 1, 1, false),
            LINEAR_QUANT,
        )?;
        b.add(t, r, RELU_QUANT, true)?
    } else {
        t
    };
    let t = conv(
        &mut b,
        &mut rng,
        &mut layer,
        t,
        2 * c,
        3 * c,
        ConvSpec::square(3, 2, 1, true),
        RELU_QUANT,
    )?;
    let t = conv(
        &mut b,
        &mut rng,
        &mut layer,
        t,
        3 * c,
        4 * c,
        ConvSpec::square(3, 2, 1, true),
        RELU_QUANT,
    )?;
    let t = conv(
        &mut b,
        &mut rng,
        &mut layer,
        t,
        4 * c,
        4 * c,
        ConvSpec::square(3, 2, 1, true),
        RELU_QUANT,
    )?;
    let feat = conv(
        &mut b,
        &mut rng,
        &mut layer,
        t,
        4 * c,
        2 * c,
        ConvSpec::square(1, 1, 0, false),
        LINEAR_QUANT,
    )?;
    // Split head convolution: features (main) + observation map (side), summed in int32.
    let hidden = 4 * c;
    let fan = 2 * c + OBS_CHANNELS;
    let s_feat = LINEAR_QUANT.scale;
    let bound = libm::sqrtf(6.0 / fan as f32);
    let s_w = bound / 127.0;
    let mut wrng = SplitMix64(rng.next_u64());
    for v in layer
        .side_weights
        .get_mut(..hidden * OBS_CHANNELS)
        .ok_or(BlobError::BadArgument)?
    {
        *v = rng.range_i32(-127, 127) as i8;
    }
    let (m_main, m_side, shift) =
        side_multipliers(s_feat, s_w, OBS_QUANT.scale, s_w, RELU_QUANT.scale)
            .ok_or(BlobError::BadArgument)?;
    for (p, sm) in layer
        .params
        .iter_mut()
        .zip(layer.side_mult.iter_mut())
        .take(hidden)
    {
        *p = ChannelParams {
            bias: libm::roundf(0.05 * rng.signed_unit() / (s_feat * s_w)) as i32,
            multiplier: m_main,
            shift,
        };
        *sm = m_side;
    }
    let h = b.conv_with_side(
        feat,
        OBS_INPUT,
        ConvSpec::square(1, 1, 0, true),
        RELU_QUANT,
        (0..hidden * 2 * c).map(|_| wrng.range_i32(-127, 127) as i8),
        layer.params.get(..hidden).ok_or(BlobError::BadArgument)?,
        layer
            .side_weights
            .get(..hidden * OBS_CHANNELS)
            .ok_or(BlobError::BadArgument)?,
        layer
            .side_mult
            .get(..hidden)
            .ok_or(BlobError::BadArgument)?,
    )?;
    let h = conv(
        &mut b,
        &mut rng,
        &mut layer,
        h,
        hidden,
        hidden,
        ConvSpec::square(1, 1, 0, true),
        RELU_QUANT,
    )?;
    conv(
        &mut b,
        &mut rng,
        &mut layer,
        h,
        hidden,
        HEAD_CHANNELS,
        ConvSpec::square(1, 1, 0, false),
        HEAD_QUANT,
    )?;
    // Check the builder's arithmetic of the add path once more.
    let _ = add_multipliers(RELU_QUANT.scale, LINEAR_QUANT.scale, RELU_QUANT.scale)
        .ok_or(BlobError::BadArgument)?;
    b.finish(blob_buf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blob::Model;
    extern crate std;

    #[test]
    fn the_lean_model_is_the_tiny_one_without_its_residual_block() {
        let mut w = std::vec![0u8; TINY_WEIGHTS_BYTES];
        let mut blob = std::vec![0u8; TINY_WEIGHTS_BYTES + 16 * 1024];
        let n = tiny_model(5, 1, &mut w, &mut blob).unwrap();
        let tiny = Model::from_bytes(&blob[..n]).unwrap();
        let (tiny_ops, tiny_macs) = (tiny.graph().ops.len(), tiny.macs());
        let n = lean_model(5, &mut w, &mut blob).unwrap();
        let lean = Model::from_bytes(&blob[..n]).unwrap();
        assert_eq!(lean.graph().ops.len(), tiny_ops - 3);
        assert!(
            lean.macs() < 4_000_000 && lean.macs() + 4_000_000 < tiny_macs,
            "{}",
            lean.macs()
        );
    }

    #[test]
    fn range_i32_is_total() {
        let mut rng = SplitMix64(7);
        assert_eq!(rng.range_i32(5, 5), 5);
        // Before: `% 0` panic (hi = lo - 1) and wrapped spans (hi < lo - 1).
        assert_eq!(rng.range_i32(5, 4), 5);
        assert_eq!(rng.range_i32(i32::MAX, i32::MIN), i32::MAX);
        for _ in 0..1000 {
            let v = rng.range_i32(-3, 2);
            assert!((-3..=2).contains(&v));
            let w = rng.range_i32(i32::MIN, i32::MAX);
            let _ = w;
        }
    }
}
