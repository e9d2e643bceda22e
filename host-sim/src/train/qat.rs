//! Quantization-aware fine-tuning: the int8 engine's rounding inside the training graph.
//!
//! Post-training quantization (`crate::model::quantize`) rounds a network that never saw rounding. For
//! fine-tuning, [`FakeQuant`] makes [`Net::forward`](super::model::Net::forward) compute what
//! the engine computes, in `f32`:
//!
//! * **inputs**: depth onto the engine's fixed `1/255` grid, the observation map onto its own
//!   calibrated grid;
//! * **weights**: batch norm folded with its running statistics (frozen, as in the engine),
//!   then per output channel symmetric int8, `s_w[c] = max |w[c]| / 127`, exactly
//!   `quantize::quantize_weights`;
//! * **activations**: every conv and add output onto its calibrated affine int8 grid
//!   (`quantize::quant_params`, clamped to `[-128, 127]`), the head included.
//!
//! Rounding has no useful gradient; every rounding is a straight-through estimator
//! `x + detach(q(x) - x)`: the forward value is the quantized one, the gradient that of the
//! identity. Only the int32 bias rounding and the requantization multipliers' 31-bit rounding
//! are left out (both far below one output step).
//!
//! The ranges are measured once, on the weights fine-tuning starts from, with the same
//! calibration as the export (`quantize::calibrate`), and kept fixed; the run stores them in
//! `<run>/fake_quant.json` so that `--resume` continues with the same grids.

use anyhow::{Context, Result};
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};
use yopo_core::nn::graph::QuantParams;

use crate::model::quantize::{quant_params, Calibration, DEPTH_QUANT};

/// The quantization grids of a network's tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FakeQuant {
    /// Depth input grid (the engine's fixed `[0, 1]` onto `[-128, 127]`).
    pub depth: QuantParams,
    /// Observation map grid.
    pub obs: QuantParams,
    /// Output grid of each architecture layer, in layer order (ignored for the concat, which
    /// the engine never materialises).
    pub layers: Vec<QuantParams>,
}

impl FakeQuant {
    /// The grids of a calibration (`quantize::calibrate` ranges).
    pub fn from_calibration(cal: &Calibration) -> FakeQuant {
        FakeQuant {
            depth: DEPTH_QUANT,
            obs: quant_params(cal.obs.0, cal.obs.1),
            layers: cal
                .layers
                .iter()
                .map(|&(lo, hi)| quant_params(lo, hi))
                .collect(),
        }
    }

    /// The calibration whose `quantize::quant_params` are exactly these grids (each range is
    /// its grid's `[-128, 127]` span), for quantizing a network of `n_layers` layers onto them.
    pub fn to_calibration(&self, n_layers: usize) -> Result<Calibration> {
        anyhow::ensure!(
            self.layers.len() == n_layers,
            "grids for {} layers, the network has {n_layers}",
            self.layers.len()
        );
        let span = |q: &QuantParams| {
            let zp = f32::from(q.zero_point);
            ((-128.0 - zp) * q.scale, (127.0 - zp) * q.scale)
        };
        Ok(Calibration {
            layers: self.layers.iter().map(span).collect(),
            obs: span(&self.obs),
        })
    }

    /// Reads `path` (JSON, [`FakeQuant::save`]).
    pub fn load(path: &std::path::Path) -> Result<FakeQuant> {
        let s =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&s).with_context(|| format!("parsing {}", path.display()))
    }

    /// Writes `path` (JSON).
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        std::fs::write(path, serde_json::to_string_pretty(self)?)
            .with_context(|| format!("writing {}", path.display()))
    }
}

/// Straight-through estimator: the value of `q`, the gradient of `x`.
fn straight_through<const D: usize>(x: Tensor<D>, q: Tensor<D>) -> Tensor<D> {
    x.clone() + (q - x).detach()
}

/// `x` on the affine int8 grid `q` (rounded, clamped to `[-128, 127]`), straight through.
pub fn fake_quant<const D: usize>(x: Tensor<D>, q: QuantParams) -> Tensor<D> {
    let (s, zp) = (q.scale, f32::from(q.zero_point));
    let y = ((x.clone() / s).round() + zp).clamp(-128.0, 127.0);
    let y = (y - zp) * s;
    straight_through(x, y)
}

/// OIHW weights `[co, ci, k, k]` on their per-output-channel symmetric int8 grids
/// (`max |w[c]| / 127`, values in `[-127, 127]`), straight through. The scales are detached.
pub fn fake_quant_weights(w: Tensor<4>) -> Tensor<4> {
    let [co, ci, kh, kw] = w.dims();
    let max = w
        .clone()
        .detach()
        .abs()
        .reshape([co, ci * kh * kw])
        .max_dim(1)
        .reshape([co, 1, 1, 1]);
    // An all-zero channel quantizes to zeros with any scale (the engine uses 1).
    let s = max.clamp_min(1e-20) / 127.0;
    let q = (w.clone() / s.clone()).round().clamp(-127.0, 127.0) * s;
    straight_through(w, q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn t1(v: Vec<f32>, device: &Device) -> Tensor<1> {
        let n = v.len();
        Tensor::from_data(TensorData::new(v, [n]), device)
    }

    fn vals<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn activations_land_on_the_engine_grid() {
        let device = Device::flex();
        let q = quant_params(-1.0, 3.0);
        let xs: Vec<f32> = (-60..=60).map(|i| i as f32 * 0.0731).collect();
        let got = vals(fake_quant(t1(xs.clone(), &device), q));
        for (x, g) in xs.iter().zip(&got) {
            let code = yopo_core::nn::exec::quantize_value(*x, q.scale, q.zero_point);
            let want = yopo_core::nn::exec::dequantize_value(code, q.scale, q.zero_point);
            assert!(
                (g - want).abs() <= 1e-6 * want.abs().max(1.0),
                "{x}: {g} vs {want}"
            );
        }
    }

    #[test]
    fn weights_match_post_training_quantization() {
        let device = Device::flex();
        let (co, ci, k) = (3, 2, 3);
        let w: Vec<f32> = (0..co * ci * k * k)
            .map(|i| ((i * 37 % 23) as f32 - 11.0) * 0.013 * (1 + i / (ci * k * k)) as f32)
            .collect();
        let t = Tensor::<4>::from_data(TensorData::new(w.clone(), [co, ci, k, k]), &device);
        let got = vals(fake_quant_weights(t));
        // quantize_weights works on any per-channel row layout; OIHW rows are per channel too.
        let (q, s) = crate::model::quantize::quantize_weights(&w, ci * k * k);
        for (i, g) in got.iter().enumerate() {
            let want = f32::from(q[i]) * s[i / (ci * k * k)];
            assert!((g - want).abs() <= 1e-6, "{i}: {g} vs {want}");
        }
    }

    #[test]
    fn grids_round_trip_through_a_calibration() {
        let fq = FakeQuant {
            depth: DEPTH_QUANT,
            obs: quant_params(-0.93, 1.07),
            layers: [(0.0, 5.3), (-2.25, 3.5), (-0.01, 0.7), (-7.0, 0.0)]
                .iter()
                .map(|&(lo, hi)| quant_params(lo, hi))
                .collect(),
        };
        let cal = fq.to_calibration(4).unwrap();
        assert_eq!(FakeQuant::from_calibration(&cal), fq);
        assert!(fq.to_calibration(5).is_err());
    }

    #[test]
    fn gradient_passes_straight_through() {
        let device = Device::flex().autodiff();
        let x = t1(vec![-0.3, 0.01, 0.77, 2.5], &device).require_grad();
        let q = quant_params(-1.0, 1.0);
        let y = fake_quant(x.clone(), q) * t1(vec![1.0, 2.0, 3.0, 4.0], &device);
        let grads = y.sum().backward();
        let g = x.grad(&grads).unwrap();
        assert_eq!(vals(g), vec![1.0, 2.0, 3.0, 4.0]);
    }
}
