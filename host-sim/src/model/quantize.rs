//! Post-training quantization: float reference + calibration frames -> int8 weights blob.
//!
//! The scheme is the engine's (TFLite int8, single rounding; see `docs/QUANTIZATION.md`):
//!
//! * **activations**: per tensor, asymmetric int8. The real range `[lo, hi]` of every tensor is
//!   measured on calibration frames through the float reference ([`Method::Minmax`] or
//!   [`Method::Percentile`]), widened to contain 0, and mapped onto `[-128, 127]`:
//!   `scale = (hi - lo) / 255`, `zp = round(-128 - lo / scale)`. A ReLU output has `lo = 0`, so
//!   `zp = -128` and the ReLU clamp is free;
//! * **depth input**: fixed `scale = 1/255, zp = -128`, i.e. `[0, 1]` exactly;
//! * **observation map**: its own range and scale; it enters the first head conv as the
//!   engine's side input (split convolution), never through an int8 concat;
//! * **weights**: per output channel, symmetric: `s_w[c] = max |w[c]| / 127`, `q = round(w /
//!   s_w[c])` in `[-127, 127]`, BN folded first;
//! * **bias**: int32, `round(b[c] / (s_in * s_w[c]))`;
//! * **requantization**: `M[c] * 2^(shift - 31) = s_in * s_w[c] / s_out` (TFLite
//!   `QuantizeMultiplier`), residual adds TFLite's add rescaling.
//!
//! [`evaluate`] then runs the int8 model (fast kernels) and the float reference on held-out
//! frames and reports the SQNR of every tensor and the end-to-end agreement.

use anyhow::{bail, Context, Result};
use indicatif::ProgressBar;
use yopo_core::blob::{
    conv_multiplier, encoded_len, side_multipliers, ConvSpec, Model, ModelBuilder,
};
use yopo_core::config::{HEAD_CHANNELS, N_ANCHORS};
use yopo_core::nn::exec::{dequantize_value, quantize_value, Kernels};
use yopo_core::nn::graph::{ChannelParams, QuantParams, TensorDesc, DEPTH_INPUT, OBS_INPUT};
use yopo_core::preprocess::INPUT_PIXELS;
use yopo_core::self_test::{self, sealed_len, DEFAULT_SEED};

use crate::model::arch::{Arch, Layer, DEPTH, OBS};
use crate::model::calib::{Method, RangeObserver, Sample};
use crate::model::float_ref::{FloatModel, FloatParams, HeadOut};

/// Quantization of the normalised depth input: `[0, 1]` onto `[-128, 127]`.
pub const DEPTH_QUANT: QuantParams = QuantParams {
    scale: 1.0 / 255.0,
    zero_point: -128,
};

/// Measured real range of every tensor.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// Range of each layer's output, in layer order.
    pub layers: Vec<(f32, f32)>,
    /// Range of the observation map.
    pub obs: (f32, f32),
}

fn progress(n: usize, what: &str, show: bool) -> ProgressBar {
    crate::progress::bar(n as u64, what, "frames", show)
}

/// Runs the float model over `samples` and measures every tensor's range.
pub fn calibrate(
    model: &FloatModel,
    samples: &[Sample],
    method: Method,
    percentile: f32,
    show_progress: bool,
) -> Result<Calibration> {
    let mut obs = RangeObserver::new();
    let mut layers: Vec<RangeObserver> = model
        .arch
        .layers
        .iter()
        .map(|_| RangeObserver::new())
        .collect();
    let pb = progress(samples.len(), "calibrating", show_progress);
    for s in samples {
        let acts = model.forward_all(&s.depth, &s.obs)?;
        obs.observe(&s.obs.iter().flatten().copied().collect::<Vec<_>>());
        for (o, a) in layers.iter_mut().zip(&acts) {
            o.observe(a);
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(Calibration {
        layers: layers.iter().map(|o| o.range(method, percentile)).collect(),
        obs: obs.range(Method::Minmax, percentile),
    })
}

/// Affine int8 parameters for the real range `[lo, hi]` (`lo <= 0 <= hi`).
pub fn quant_params(lo: f32, hi: f32) -> QuantParams {
    let (lo, hi) = (lo.min(0.0), hi.max(0.0));
    let scale = ((hi - lo) / 255.0).max(1e-6);
    let zp = (-128.0 - lo / scale).round().clamp(-128.0, 127.0) as i8;
    QuantParams {
        scale,
        zero_point: zp,
    }
}

/// Per-channel symmetric quantization of OHWI weights (`per` values per output channel):
/// returns the int8 weights and the per-channel scales.
pub fn quantize_weights(w_ohwi: &[f32], per: usize) -> (Vec<i8>, Vec<f32>) {
    let mut q = Vec::with_capacity(w_ohwi.len());
    let mut scales = Vec::new();
    for row in w_ohwi.chunks_exact(per) {
        let m = row.iter().fold(0.0f32, |a, v| a.max(v.abs()));
        let s = if m > 0.0 { m / 127.0 } else { 1.0 };
        scales.push(s);
        q.extend(
            row.iter()
                .map(|v| (v / s).round().clamp(-127.0, 127.0) as i8),
        );
    }
    (q, scales)
}

fn bias_q(b: f32, s_acc: f32) -> i32 {
    let max = yopo_core::nn::graph::MAX_BIAS as f64;
    (b as f64 / s_acc as f64).round().clamp(-max, max) as i32
}

/// A quantized model: the blob and, per architecture layer, the engine tensor holding its
/// output (`None` for the concat, which the engine folds into the split head convolution).
#[derive(Clone, Debug)]
pub struct Quantized {
    /// The weights blob (`Model::from_bytes` validated).
    pub blob: Vec<u8>,
    /// Engine tensor id of each layer's output.
    pub tensor_of_layer: Vec<Option<u16>>,
}

/// Builds the int8 blob of `model` with the calibrated ranges.
pub fn quantize(model: &FloatModel, cal: &Calibration) -> Result<Quantized> {
    let arch = &model.arch;
    let n_weights: usize = model
        .convs
        .iter()
        .flatten()
        .map(|f| f.w_kc.len() + 16 * f.bias.len() + 16)
        .sum();
    let mut wbuf = vec![0u8; n_weights + 4096];
    let obs_q = quant_params(cal.obs.0, cal.obs.1);
    let mut b =
        ModelBuilder::new(&mut wbuf, DEPTH_QUANT, obs_q).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut ids: Vec<Option<u16>> = Vec::with_capacity(arch.layers.len());
    let id_of = |ids: &Vec<Option<u16>>, name: &str| -> Result<u16> {
        match name {
            DEPTH => Ok(DEPTH_INPUT),
            OBS => Ok(OBS_INPUT),
            n => model
                .layer_index(n)
                .and_then(|i| ids.get(i).copied().flatten())
                .with_context(|| {
                    format!("tensor `{n}` has no engine tensor (concat outputs feed one conv only)")
                }),
        }
    };
    for (i, layer) in arch.layers.iter().enumerate() {
        let (lo, hi) = cal.layers[i];
        let out_q = quant_params(lo, hi);
        let id = match layer {
            Layer::Concat(c) => {
                // Folded into its consumer; check that it is a single 1x1 conv over [obs, features].
                let users: Vec<&Layer> = arch
                    .layers
                    .iter()
                    .filter(|l| l.inputs().contains(&c.name.as_str()))
                    .collect();
                let ok = c.inputs.len() == 2
                    && c.inputs.iter().filter(|n| *n == OBS).count() == 1
                    && users.len() == 1
                    && matches!(users[0], Layer::Conv(u) if u.kernel == 1 && u.stride == 1);
                if !ok {
                    bail!("concat `{}`: the engine supports only [obs, features] feeding one 1x1 conv", c.name);
                }
                None
            }
            Layer::Add(a) => {
                let ia = id_of(&ids, &a.inputs[0])?;
                let ib = id_of(&ids, &a.inputs[1])?;
                Some(
                    b.add(ia, ib, out_q, a.relu)
                        .map_err(|e| anyhow::anyhow!("layer `{}`: {e:?}", a.name))?,
                )
            }
            Layer::Conv(c) => {
                let f = model.convs[i].as_ref().context("folded conv")?;
                let (k, ci, co) = (c.kernel, c.in_channels, c.out_channels);
                let spec = ConvSpec::square(k as u8, c.stride as u8, c.pad as u8, c.relu);
                let err = |e| anyhow::anyhow!("layer `{}`: {e:?}", c.name);
                // OHWI restricted to input channels [c0, c1).
                let ohwi = |c0: usize, c1: usize| -> Vec<f32> {
                    let mut v = Vec::with_capacity(co * k * k * (c1 - c0));
                    for o in 0..co {
                        for t in 0..k * k {
                            for ii in c0..c1 {
                                v.push(f.w_kc[(t * ci + ii) * co + o]);
                            }
                        }
                    }
                    v
                };
                let concat = match model.layer_index(&c.input).map(|j| &arch.layers[j]) {
                    Some(Layer::Concat(cc)) => Some(cc.clone()),
                    _ => None,
                };
                if let Some(cc) = concat {
                    // Split head conv: features main input, observation side input.
                    let feat_name = cc
                        .inputs
                        .iter()
                        .find(|n| *n != OBS)
                        .context("concat features")?;
                    let obs_first = cc.inputs[0] == OBS;
                    let obs_c = arch.obs_channels;
                    let (obs_r, feat_r) = if obs_first {
                        ((0, obs_c), (obs_c, ci))
                    } else {
                        ((ci - obs_c, ci), (0, ci - obs_c))
                    };
                    let feat_id = id_of(&ids, feat_name)?;
                    let s_feat = b
                        .graph()
                        .tensor(feat_id)
                        .context("feature tensor")?
                        .quant
                        .scale;
                    let (wq, sw) = quantize_weights(&ohwi(feat_r.0, feat_r.1), feat_r.1 - feat_r.0);
                    let (wq_obs, sw_obs) = quantize_weights(&ohwi(obs_r.0, obs_r.1), obs_c);
                    let mut params = Vec::with_capacity(co);
                    let mut side_m = Vec::with_capacity(co);
                    for o in 0..co {
                        let (m, ms, sh) =
                            side_multipliers(s_feat, sw[o], obs_q.scale, sw_obs[o], out_q.scale)
                                .with_context(|| {
                                    format!("layer `{}`: multiplier out of range", c.name)
                                })?;
                        params.push(ChannelParams {
                            bias: bias_q(f.bias[o], s_feat * sw[o]),
                            multiplier: m,
                            shift: sh,
                        });
                        side_m.push(ms);
                    }
                    Some(
                        b.conv_with_side(
                            feat_id, OBS_INPUT, spec, out_q, wq, &params, &wq_obs, &side_m,
                        )
                        .map_err(err)?,
                    )
                } else {
                    let in_id = id_of(&ids, &c.input)?;
                    let s_in = b.graph().tensor(in_id).context("input tensor")?.quant.scale;
                    let (wq, sw) = quantize_weights(&ohwi(0, ci), k * k * ci);
                    let mut params = Vec::with_capacity(co);
                    for (&s_w, &bias) in sw.iter().zip(&f.bias) {
                        let (m, sh) =
                            conv_multiplier(s_in, s_w, out_q.scale).with_context(|| {
                                format!("layer `{}`: multiplier out of range", c.name)
                            })?;
                        params.push(ChannelParams {
                            bias: bias_q(bias, s_in * s_w),
                            multiplier: m,
                            shift: sh,
                        });
                    }
                    Some(b.conv(in_id, spec, out_q, wq, &params).map_err(err)?)
                }
            }
        };
        ids.push(id);
    }
    let len = encoded_len(b.graph(), b.weights().len()).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut blob = vec![0u8; len];
    let n = b
        .finish(&mut blob)
        .map_err(|e| anyhow::anyhow!("writing blob: {e:?}"))?;
    blob.truncate(n);
    let blob = seal(blob)?;
    Ok(Quantized {
        blob,
        tensor_of_layer: ids,
    })
}

/// `blob` with the boot self-test's known answer ([`yopo_core::self_test`], the default seed),
/// checked against the fast kernels.
pub fn seal(mut blob: Vec<u8>) -> Result<Vec<u8>> {
    let model =
        Model::from_bytes(&blob).map_err(|e| anyhow::anyhow!("blob does not validate: {e}"))?;
    let (len, need) = (blob.len(), sealed_len(&model)?);
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut depth = vec![0i8; INPUT_PIXELS];
    blob.resize(len.max(need), 0);
    let n = self_test::seal(&mut blob, len, DEFAULT_SEED, &mut arena, &mut depth)
        .map_err(|e| anyhow::anyhow!("sealing the blob: {e}"))?;
    blob.truncate(n);
    Ok(blob)
}

/// Quantizes a normalised depth frame to the model's input.
pub fn quantize_depth(depth: &[f32], q: QuantParams) -> Vec<i8> {
    depth
        .iter()
        .map(|&d| quantize_value(d, q.scale, q.zero_point))
        .collect()
}

/// Runs the int8 model on one sample, returning the head and every tensor dequantized.
pub fn run_int8(
    model: &Model<'_>,
    arena: &mut [u8],
    s: &Sample,
) -> Result<(HeadOut, Vec<Option<Vec<f32>>>)> {
    let depth_q = quantize_depth(&s.depth, model.depth_quant());
    let mut head = [0.0f32; N_ANCHORS * HEAD_CHANNELS];
    let mut tensors: Vec<Option<Vec<f32>>> = vec![None; model.graph().tensors.len()];
    model
        .run_traced(
            Kernels::Fast,
            arena,
            &depth_q,
            &s.obs,
            &mut head,
            &mut |id, desc: &TensorDesc, data| {
                if let Some(t) = tensors.get_mut(id as usize) {
                    *t = Some(
                        data.iter()
                            .map(|&q| dequantize_value(q, desc.quant.scale, desc.quant.zero_point))
                            .collect(),
                    );
                }
            },
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok((head, tensors))
}

/// SQNR accumulator: signal and noise energy.
#[derive(Clone, Copy, Debug, Default)]
pub struct Sqnr {
    signal: f64,
    noise: f64,
}

impl Sqnr {
    /// Adds a float reference tensor and its int8 approximation.
    pub fn add(&mut self, float: &[f32], int8: &[f32]) {
        for (f, q) in float.iter().zip(int8) {
            self.signal += (*f as f64) * (*f as f64);
            self.noise += ((*f - *q) as f64) * ((*f - *q) as f64);
        }
    }
    /// `10 log10(signal / noise)` in dB (infinite for an exact match).
    pub fn db(&self) -> f64 {
        if self.noise == 0.0 {
            f64::INFINITY
        } else {
            10.0 * (self.signal / self.noise).log10()
        }
    }
}

/// The per-layer and end-to-end comparison of the int8 model with the float reference.
#[derive(Clone, Debug, Default)]
pub struct Report {
    /// `(layer name, SQNR dB)` for every layer with an engine tensor.
    pub layers: Vec<(String, f64)>,
    /// SQNR of the raw head output.
    pub head_sqnr_db: f64,
    /// Max |float - int8| over all raw head values and frames.
    pub head_max_abs: f32,
    /// Mean |float - int8|.
    pub head_mean_abs: f32,
    /// Standard deviation of the float raw head values (for scale).
    pub head_std: f32,
    /// Frames evaluated.
    pub frames: usize,
    /// End-to-end comparison of decoded outputs, one entry per frame.
    pub decoded: Vec<crate::model::compare::FrameComparison>,
}

/// Runs both models on `samples` and compares them.
pub fn evaluate(
    float: &FloatModel,
    q: &Quantized,
    samples: &[Sample],
    show_progress: bool,
) -> Result<Report> {
    let model = Model::from_bytes(&q.blob).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut per_layer = vec![Sqnr::default(); float.arch.layers.len()];
    let mut head = Sqnr::default();
    let (mut max_abs, mut sum_abs, mut n, mut sum_f, mut sum_f2) =
        (0.0f32, 0.0f64, 0usize, 0.0f64, 0.0f64);
    let mut decoded = Vec::new();
    let pb = progress(samples.len(), "evaluating", show_progress);
    for s in samples {
        let acts = float.forward_all(&s.depth, &s.obs)?;
        let (h8, tensors) = run_int8(&model, &mut arena, s)?;
        for (i, id) in q.tensor_of_layer.iter().enumerate() {
            if let Some(Some(t)) = id.and_then(|id| tensors.get(id as usize)) {
                per_layer[i].add(&acts[i], t);
            }
        }
        let hf = acts.last().context("no output")?;
        head.add(hf, &h8);
        for (f, q8) in hf.iter().zip(&h8) {
            let e = (f - q8).abs();
            max_abs = max_abs.max(e);
            sum_abs += e as f64;
            sum_f += *f as f64;
            sum_f2 += (*f as f64) * (*f as f64);
            n += 1;
        }
        let mut hf_arr = [0.0f32; N_ANCHORS * HEAD_CHANNELS];
        hf_arr.copy_from_slice(hf);
        decoded.push(crate::model::compare::compare(s, &hf_arr, &h8));
        pb.inc(1);
    }
    pb.finish_and_clear();
    let nf = n.max(1) as f64;
    Ok(Report {
        layers: float
            .arch
            .layers
            .iter()
            .zip(&q.tensor_of_layer)
            .zip(&per_layer)
            .filter(|((_, id), _)| id.is_some())
            .map(|((l, _), s)| (l.name().to_string(), s.db()))
            .collect(),
        head_sqnr_db: head.db(),
        head_max_abs: max_abs,
        head_mean_abs: (sum_abs / nf) as f32,
        head_std: ((sum_f2 / nf) - (sum_f / nf).powi(2)).max(0.0).sqrt() as f32,
        frames: samples.len(),
        decoded,
    })
}

impl Report {
    /// Prints the per-layer table and the end-to-end summary.
    pub fn print(&self, per_layer: bool) {
        if per_layer {
            println!("{:<16} {:>10}", "tensor", "SQNR dB");
            for (name, db) in &self.layers {
                println!("{name:<16} {db:>10.2}");
            }
        }
        let dbs: Vec<f64> = self
            .layers
            .iter()
            .map(|(_, d)| *d)
            .filter(|d| d.is_finite())
            .collect();
        let min = dbs.iter().copied().fold(f64::INFINITY, f64::min);
        let mean = dbs.iter().sum::<f64>() / dbs.len().max(1) as f64;
        println!(
            "per-tensor SQNR over {} held-out frames: min {min:.2} dB, mean {mean:.2} dB, first {:.2} dB, head {:.2} dB",
            self.frames,
            self.layers.first().map_or(f64::NAN, |l| l.1),
            self.head_sqnr_db
        );
        println!(
            "raw head (525 values/frame): max |err| {:.4}, mean |err| {:.4} (float std {:.3})",
            self.head_max_abs, self.head_mean_abs, self.head_std
        );
        crate::model::compare::print_summary(&self.decoded);
    }
}

/// The engine's arena requirement for `arch` (its greedy lifetime plan, `Model::arena_bytes`),
/// from a blob built with placeholder weights: the plan depends on shapes only.
pub fn engine_arena_bytes(arch: &Arch) -> Result<usize> {
    let params = FloatParams::zeros(arch);
    let float = FloatModel::new(arch, &params)?;
    let cal = Calibration {
        layers: vec![(-1.0, 1.0); arch.layers.len()],
        obs: (-1.0, 1.0),
    };
    let q = quantize(&float, &cal)?;
    let model = Model::from_bytes(&q.blob).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(model.arena_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arch::builder;
    use crate::model::calib::{synthetic_samples, HELD_OUT};

    #[test]
    fn quant_params_cover_the_range_and_zero_exactly() {
        let q = quant_params(0.0, 6.0);
        assert_eq!(q.zero_point, -128);
        assert!((q.scale - 6.0 / 255.0).abs() < 1e-7);
        let q = quant_params(-1.0, 3.0);
        let zero = dequantize_value(q.zero_point, q.scale, q.zero_point);
        assert_eq!(zero, 0.0);
        assert!(dequantize_value(-128, q.scale, q.zero_point) <= -0.99);
        assert!(dequantize_value(127, q.scale, q.zero_point) >= 2.99);
        let (w, s) = quantize_weights(&[0.5, -1.0, 0.25, 0.0, 0.0, 0.0], 3);
        assert_eq!(w, vec![64, -127, 32, 0, 0, 0]);
        assert_eq!(s[1], 1.0);
    }

    /// `weights/compact-random.blob` is what `yopo quantize` (defaults) writes: the compact
    /// network with random weights of seed 1. It must load and still match that float model.
    #[test]
    fn committed_compact_blob_matches_its_float_model() {
        let bytes =
            std::fs::read(crate::model::arch::repo_path("weights/compact-random.blob")).unwrap();
        let model = Model::from_bytes(&bytes).unwrap();
        assert!(model.arena_bytes() <= crate::model::arch::budget::MAX_ARENA);
        assert!(model.macs() <= crate::model::arch::budget::MAX_MACS);
        let arch = builder::compact();
        let params = crate::model::init::random_params(&arch, 1, &synthetic_samples(0, 8)).unwrap();
        let float = FloatModel::new(&arch, &params).unwrap();
        let ids = (0..arch.layers.len()).map(|_| None).collect();
        let q = Quantized {
            blob: bytes,
            tensor_of_layer: ids,
        };
        let report = evaluate(&float, &q, &synthetic_samples(HELD_OUT, 2), false).unwrap();
        assert!(
            report.head_sqnr_db > 10.0,
            "head {:.1} dB: regenerate with `yopo quantize`",
            report.head_sqnr_db
        );
    }

    #[test]
    fn compact_engine_arena_within_budget() {
        let arena = engine_arena_bytes(&builder::compact()).unwrap();
        let bound = builder::compact().peak_live_bytes().unwrap();
        assert!(
            arena >= bound - 4 && arena <= crate::model::arch::budget::MAX_ARENA,
            "{arena} vs {bound}"
        );
    }

    #[test]
    fn int8_compact_agrees_with_float_reference() {
        let arch = builder::compact();
        let params = crate::model::init::random_params(&arch, 3, &synthetic_samples(0, 4)).unwrap();
        let float = FloatModel::new(&arch, &params).unwrap();
        let cal = calibrate(
            &float,
            &synthetic_samples(100, 6),
            Method::Minmax,
            0.01,
            false,
        )
        .unwrap();
        let q = quantize(&float, &cal).unwrap();
        // Every blob the quantizer writes carries the boot self-test's known answer.
        let model = Model::from_bytes(&q.blob).unwrap();
        assert_eq!(model.known_answer().unwrap().seed, DEFAULT_SEED);
        let mut arena = vec![0u8; model.arena_bytes()];
        let mut depth = vec![0i8; INPUT_PIXELS];
        model
            .self_test(Kernels::Fast, &mut arena, &mut depth)
            .unwrap();
        let report = evaluate(&float, &q, &synthetic_samples(HELD_OUT, 3), false).unwrap();
        // One engine tensor per conv/add layer; the concat is folded into the split head conv.
        assert_eq!(report.layers.len(), arch.layers.len() - 1);
        // The first layers are nearly exact; the whole net stays well above noise.
        assert!(
            report.layers[0].1 > 30.0,
            "stem SQNR {}",
            report.layers[0].1
        );
        for (name, db) in &report.layers {
            assert!(*db > 12.0, "{name}: {db:.1} dB");
        }
        assert!(
            report.head_sqnr_db > 12.0,
            "head {:.1} dB",
            report.head_sqnr_db
        );
        assert!(report.head_mean_abs < 0.25 * report.head_std);
    }
}
