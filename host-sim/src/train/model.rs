//! The planner network as a burn module, built from an architecture file ([`Arch`]).
//!
//! [`Net`] holds one [`ConvUnit`] (a burn `Conv2d`, OIHW weights, plus an optional
//! `BatchNorm`) per `conv` layer of the architecture, in file order; `add` and `concat` layers
//! have no parameters and are replayed from the architecture in [`Net::forward`]. Tensors are
//! NCHW here (burn's layout); the float reference and the int8 engine are HWC.
//!
//! **Names.** [`Net::to_params`] / [`Net::from_params`] translate to and from the safetensors
//! keys `float_ref::FloatParams` reads: `name.weight` (`[out, in, k, k]`), `name.bias`, and for
//! batch norm `name.bn.weight` (gamma), `name.bn.bias` (beta), `name.bn.running_mean`,
//! `name.bn.running_var`. burn's own records (checkpoints) use burn's module paths
//! (`convs.3.conv.weight`), which is fine for resuming; the exchange format is safetensors.
//!
//! **Train and eval.** burn picks the batch-norm behaviour from the device: on an autodiff
//! device (`Device::flex().autodiff()`) batch norm normalises with the batch statistics and
//! updates its running statistics (momentum 0.1, as PyTorch); on a plain device (what
//! [`Module::valid`] returns) it uses the running statistics, which is what the float
//! reference folds into the convolutions. The backend is never named: the same code runs on any
//! burn device (CUDA, wgpu) that the caller passes.
//!
//! **Inputs.** [`Inputs::from_samples`] stacks depth `[N, 1, 96, 160]` and the observation map
//! `[N, 9, 3, 5]`, built per sample by `yopo_core::observe::observation_map` (the firmware's own
//! function) so training and flight see the same normalisation. The output is the raw head
//! `[N, 35, 3, 5]` (channel `ch` of anchor `k = r * 5 + c` at `[n, ch, r, c]`).

use anyhow::{bail, Context, Result};
use burn::module::{Module, Param, RunningState};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use yopo_core::config::{
    PlannerConfig, GRID_COLS, GRID_ROWS, HEAD_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH, N_ANCHORS,
    OBS_CHANNELS,
};
use yopo_core::observe::{observation_map, ObsMap, State};

use crate::model::arch::{Arch, Conv, Layer, DEPTH, OBS};
use crate::model::float_ref::FloatParams;
use crate::train::env::Sample;
use crate::train::qat::{fake_quant, fake_quant_weights, FakeQuant};

/// One convolution of the architecture with its optional batch norm.
#[derive(Module, Debug)]
pub struct ConvUnit {
    /// The convolution (OIHW weight, bias only when the layer has its own).
    pub conv: Conv2d,
    /// Batch norm after the convolution (`bn: true` layers).
    pub bn: Option<BatchNorm>,
}

impl ConvUnit {
    /// Convolution then batch norm (batch statistics on an autodiff device, running ones on a
    /// plain device).
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.conv.forward(x);
        match &self.bn {
            Some(bn) => bn.forward(y),
            None => y,
        }
    }

    /// The engine's view of this unit: batch norm folded with its running statistics into the
    /// weights and bias, weights on their per-channel int8 grids (straight through).
    fn forward_folded_quantized(&self, c: &Conv, x: Tensor<4>) -> Tensor<4> {
        let w = self.conv.weight.val();
        let co = c.out_channels;
        let bias = self.conv.bias.as_ref().map(|b| b.val());
        let (w, b) = match &self.bn {
            Some(bn) => {
                let eps = bn.epsilon as f32;
                let scale = bn.gamma.val() / (bn.running_var.value() + eps).sqrt();
                let shift = bn.beta.val() - bn.running_mean.value() * scale.clone();
                let b = match bias {
                    Some(b) => b * scale.clone() + shift,
                    None => shift,
                };
                (w * scale.reshape([co, 1, 1, 1]), Some(b))
            }
            None => (w, bias),
        };
        let options =
            burn::tensor::ops::ConvOptions::new([c.stride, c.stride], [c.pad, c.pad], [1, 1], 1);
        burn::tensor::module::conv2d(x, fake_quant_weights(w), b, options)
    }
}

/// Where a layer's input comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Src {
    Depth,
    Obs,
    /// Output of layer `i`.
    Layer(usize),
}

/// The network of an [`Arch`] as a burn module.
#[derive(Module, Debug)]
pub struct Net {
    /// One unit per `conv` layer, in architecture order.
    pub convs: Vec<ConvUnit>,
    /// The architecture (the graph `forward` replays).
    #[module(skip)]
    pub arch: Arch,
    /// Quantization-aware fine-tuning: when set, `forward` rounds inputs, folded weights and
    /// every activation onto the int8 engine's grids ([`crate::train::qat`]) and batch norm
    /// uses its running statistics (frozen).
    #[module(skip)]
    pub fake_quant: Option<FakeQuant>,
}

/// A batch of network inputs on a device.
#[derive(Clone, Debug)]
pub struct Inputs {
    /// Depth in [0, 1], `[N, 1, 96, 160]`.
    pub depth: Tensor<4>,
    /// Observation map, `[N, 9, 3, 5]`.
    pub obs: Tensor<4>,
}

/// The observation map of a sample (body-frame velocity, acceleration and goal), computed by the
/// firmware's `observe::observation_map` under `config`.
pub fn sample_obs(config: &PlannerConfig, s: &Sample) -> Result<ObsMap> {
    let state = State {
        vel: s.vel,
        acc: s.acc,
        goal: s.goal,
    };
    observation_map(config, &state).map_err(|e| anyhow::anyhow!("observation map: {e:?}"))
}

impl Inputs {
    /// Stacks samples into a batch on `device`.
    pub fn from_samples(
        config: &PlannerConfig,
        batch: &[&Sample],
        device: &Device,
    ) -> Result<Self> {
        let n = batch.len();
        let px = INPUT_HEIGHT * INPUT_WIDTH;
        let mut depth = Vec::with_capacity(n * px);
        let mut obs = vec![0.0f32; n * OBS_CHANNELS * N_ANCHORS];
        for (i, s) in batch.iter().enumerate() {
            if s.depth.len() != px {
                bail!("sample depth has {} values, expected {px}", s.depth.len());
            }
            depth.extend_from_slice(&s.depth);
            let o = sample_obs(config, s)?;
            for (k, cell) in o.iter().enumerate() {
                for (ch, v) in cell.iter().enumerate() {
                    obs[(i * OBS_CHANNELS + ch) * N_ANCHORS + k] = *v;
                }
            }
        }
        Ok(Inputs {
            depth: Tensor::from_data(
                TensorData::new(depth, [n, 1, INPUT_HEIGHT, INPUT_WIDTH]),
                device,
            ),
            obs: Tensor::from_data(
                TensorData::new(obs, [n, OBS_CHANNELS, GRID_ROWS, GRID_COLS]),
                device,
            ),
        })
    }
}

fn tensor<const D: usize>(data: &[f32], shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(data.to_vec(), shape), device)
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("tensor data: {e:?}"))
}

fn conv_config(c: &Conv) -> Conv2dConfig {
    Conv2dConfig::new([c.in_channels, c.out_channels], [c.kernel, c.kernel])
        .with_stride([c.stride, c.stride])
        .with_padding(PaddingConfig2d::Explicit(c.pad, c.pad, c.pad, c.pad))
        .with_bias(c.bias)
}

impl Net {
    /// The network of `arch` with the parameters `params` (safetensors keys; e.g. from
    /// `init::random_params` or an exported checkpoint) on `device`.
    pub fn from_params(arch: &Arch, params: &FloatParams, device: &Device) -> Result<Net> {
        arch.validate()?;
        let mut convs = Vec::new();
        for c in arch.convs() {
            let (co, ci, k) = (c.out_channels, c.in_channels, c.kernel);
            let mut conv = conv_config(c).init(device);
            let w = params.get(&format!("{}.weight", c.name), &[co, ci, k, k])?;
            conv.weight = Param::from_tensor(tensor(w, [co, ci, k, k], device));
            conv.bias = if c.bias {
                let b = params.get(&format!("{}.bias", c.name), &[co])?;
                Some(Param::from_tensor(tensor(b, [co], device)))
            } else {
                None
            };
            let bn = if c.bn {
                let p = |n: &str| params.get(&format!("{}.bn.{n}", c.name), &[co]);
                let mut bn = BatchNormConfig::new(co)
                    .with_epsilon(arch.bn_eps as f64)
                    .init(device);
                bn.gamma = Param::from_tensor(tensor(p("weight")?, [co], device));
                bn.beta = Param::from_tensor(tensor(p("bias")?, [co], device));
                bn.running_mean = RunningState::new(tensor(p("running_mean")?, [co], device));
                bn.running_var = RunningState::new(tensor(p("running_var")?, [co], device));
                Some(bn)
            } else {
                None
            };
            convs.push(ConvUnit { conv, bn });
        }
        Ok(Net {
            convs,
            arch: arch.clone(),
            fake_quant: None,
        })
    }

    /// The parameters under the safetensors keys the float reference reads (running
    /// statistics included: export a model in either mode, the values are the same).
    pub fn to_params(&self) -> Result<FloatParams> {
        let mut p = FloatParams::default();
        for (c, u) in self.arch.convs().zip(&self.convs) {
            let (co, ci, k) = (c.out_channels, c.in_channels, c.kernel);
            p.insert(
                format!("{}.weight", c.name),
                vec![co, ci, k, k],
                to_vec(u.conv.weight.val())?,
            );
            if let Some(b) = &u.conv.bias {
                p.insert(format!("{}.bias", c.name), vec![co], to_vec(b.val())?);
            }
            if let Some(bn) = &u.bn {
                for (n, t) in [
                    ("weight", bn.gamma.val()),
                    ("bias", bn.beta.val()),
                    ("running_mean", bn.running_mean.value()),
                    ("running_var", bn.running_var.value()),
                ] {
                    p.insert(format!("{}.bn.{n}", c.name), vec![co], to_vec(t)?);
                }
            }
        }
        Ok(p)
    }

    /// Raw head `[N, 35, 3, 5]` of a batch. Batch norm trains on an autodiff device and
    /// evaluates (running statistics) on a plain one.
    pub fn forward(&self, inputs: &Inputs) -> Tensor<4> {
        self.forward_all(inputs)
            .pop()
            .unwrap_or_else(|| inputs.obs.clone())
    }

    /// Every layer's output (NCHW), in architecture order; the last is the head.
    pub fn forward_all(&self, inputs: &Inputs) -> Vec<Tensor<4>> {
        let layers = &self.arch.layers;
        let index = |name: &str| -> Src {
            match name {
                DEPTH => Src::Depth,
                OBS => Src::Obs,
                n => Src::Layer(layers.iter().position(|l| l.name() == n).unwrap_or(0)),
            }
        };
        let fq = self.fake_quant.as_ref();
        let (depth, obs) = match fq {
            Some(q) => (
                fake_quant(inputs.depth.clone(), q.depth),
                fake_quant(inputs.obs.clone(), q.obs),
            ),
            None => (inputs.depth.clone(), inputs.obs.clone()),
        };
        let mut outs: Vec<Tensor<4>> = Vec::with_capacity(layers.len());
        let mut conv_i = 0;
        for (li, layer) in layers.iter().enumerate() {
            let get = |n: &str| match index(n) {
                Src::Depth => depth.clone(),
                Src::Obs => obs.clone(),
                Src::Layer(j) => outs[j].clone(),
            };
            let y = match layer {
                Layer::Conv(c) => {
                    let u = &self.convs[conv_i];
                    conv_i += 1;
                    let x = get(&c.input);
                    let y = if fq.is_some() {
                        u.forward_folded_quantized(c, x)
                    } else {
                        u.forward(x)
                    };
                    if c.relu {
                        relu(y)
                    } else {
                        y
                    }
                }
                Layer::Add(a) => {
                    let y = get(&a.inputs[0]) + get(&a.inputs[1]);
                    if a.relu {
                        relu(y)
                    } else {
                        y
                    }
                }
                Layer::Concat(c) => Tensor::cat(c.inputs.iter().map(|n| get(n)).collect(), 1),
            };
            let y = match (fq.and_then(|q| q.layers.get(li)), layer) {
                (Some(&q), Layer::Conv(_) | Layer::Add(_)) => fake_quant(y, q),
                _ => y,
            };
            outs.push(y);
        }
        outs
    }

    /// Eval-mode raw heads in the float reference's layout (HWC, `k * 35 + ch`), one per
    /// sample: runs on `self` as it is (call on `valid()` for eval statistics).
    pub fn heads_hwc(&self, inputs: &Inputs) -> Result<Vec<Vec<f32>>> {
        let out = self.forward(inputs);
        let [n, c, h, w] = out.dims();
        if c != HEAD_CHANNELS || h * w != N_ANCHORS {
            bail!("head is {n}x{c}x{h}x{w}");
        }
        let v = to_vec(out).context("head")?;
        Ok((0..n)
            .map(|i| {
                let mut o = vec![0.0f32; N_ANCHORS * HEAD_CHANNELS];
                for ch in 0..c {
                    for k in 0..N_ANCHORS {
                        o[k * HEAD_CHANNELS + ch] = v[(i * c + ch) * N_ANCHORS + k];
                    }
                }
                o
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::float_ref::FloatModel;
    use burn::optim::{AdamWConfig, GradientsParams};

    fn sample(i: u64) -> Sample {
        Sample::synthetic(i)
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    /// The float reference reproduces the trainer's eval forward (head within 1e-4), before
    /// and after a training step has moved weights and batch-norm statistics.
    #[test]
    fn float_reference_matches_eval_forward() {
        let arch = crate::model::arch::builder::compact();
        let init = crate::model::init::random_params(
            &arch,
            3,
            &crate::model::calib::synthetic_samples(0, 4),
        )
        .unwrap();
        let device = Device::flex().autodiff();
        let mut net = Net::from_params(&arch, &init, &device).unwrap();
        // Names and layouts round-trip exactly.
        assert_eq!(net.to_params().unwrap(), init);
        let samples: Vec<Sample> = (10..14).map(sample).collect();
        let refs: Vec<&Sample> = samples.iter().collect();
        let cfg = PlannerConfig::UPSTREAM;
        for step in 0..2 {
            let eval = net.valid();
            let plain = Device::flex();
            let x = Inputs::from_samples(&cfg, &refs, &plain).unwrap();
            let got = eval.heads_hwc(&x).unwrap();
            let float = FloatModel::new(&arch, &net.to_params().unwrap()).unwrap();
            for (s, g) in samples.iter().zip(&got) {
                let obs = sample_obs(&cfg, s).unwrap();
                let want = float.forward(&s.depth, &obs).unwrap();
                let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                assert!(scale > 0.1, "degenerate head");
                let d = max_diff(g, &want);
                assert!(d < 1e-4, "step {step}: max |burn - float_ref| = {d}");
            }
            // One training step (train-mode BN, AdamW): weights and running stats move.
            let x = Inputs::from_samples(&cfg, &refs, &device).unwrap();
            let loss = net.forward(&x).powf_scalar(2.0).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            let mut optim = AdamWConfig::new().init();
            net = optim.step(1e-2, net, grads);
        }
        let after = net.to_params().unwrap();
        let moved = max_diff(
            &after.tensors["stem.bn.running_mean"].data,
            &init.tensors["stem.bn.running_mean"].data,
        );
        assert!(moved > 0.0, "running statistics did not update");
    }

    /// With fake quantization the trainer's forward is the int8 engine's computation: on a
    /// random network (whose post-training quantization is poor, head SQNR ~14 dB) the
    /// fake-quantized head is far closer to the engine's head than the float head is.
    #[test]
    fn fake_quant_forward_tracks_the_int8_engine() {
        let arch = crate::model::arch::builder::compact();
        let init = crate::model::init::random_params(
            &arch,
            3,
            &crate::model::calib::synthetic_samples(0, 4),
        )
        .unwrap();
        let cfg = PlannerConfig::UPSTREAM;
        let float = FloatModel::new(&arch, &init).unwrap();
        let train: Vec<Sample> = (20..26).map(sample).collect();
        let calib: Vec<crate::model::calib::Sample> = train
            .iter()
            .map(|s| crate::model::calib::Sample {
                depth: s.depth.clone(),
                obs: sample_obs(&cfg, s).unwrap(),
                state: [s.vel, s.acc, s.goal],
            })
            .collect();
        let ranges = crate::model::quantize::calibrate(
            &float,
            &calib[..4],
            crate::model::calib::Method::Mse,
            0.01,
            false,
        )
        .unwrap();
        let q = crate::model::quantize::quantize(&float, &ranges).unwrap();
        let model = yopo_core::blob::Model::from_bytes(&q.blob).unwrap();
        let mut arena = vec![0u8; model.arena_bytes()];
        let plain = Device::flex();
        let mut net = Net::from_params(&arch, &init, &plain).unwrap();
        net.fake_quant = Some(FakeQuant::from_calibration(&ranges));
        let refs: Vec<&Sample> = train.iter().collect();
        let got = net
            .heads_hwc(&Inputs::from_samples(&cfg, &refs, &plain).unwrap())
            .unwrap();
        let (mut d_qat, mut d_float, mut n) = (0.0f64, 0.0f64, 0usize);
        let mut first_tensors = None;
        for (c, g) in calib.iter().zip(&got) {
            let (int8, tensors) = crate::model::quantize::run_int8(&model, &mut arena, c).unwrap();
            first_tensors.get_or_insert(tensors);
            let f = float.forward(&c.depth, &c.obs).unwrap();
            for ((a, b), x) in g.iter().zip(int8.iter()).zip(f.iter()) {
                d_qat += f64::from((a - b).abs());
                d_float += f64::from((x - b).abs());
                n += 1;
            }
        }
        // Layer by layer on one frame: the stem is exact; elsewhere one-step rounding
        // differences (summation order) propagate, but stay well below the float's error.
        let outs = net.forward_all(&Inputs::from_samples(&cfg, &refs[..1], &plain).unwrap());
        let tensors = first_tensors.unwrap();
        let acts = float.forward_all(&calib[0].depth, &calib[0].obs).unwrap();
        for (li, o) in outs.into_iter().enumerate() {
            let Some(Some(t)) = q.tensor_of_layer[li].map(|id| tensors[id as usize].clone()) else {
                continue; // the concat
            };
            let [_, c, h, w] = o.dims();
            let v = to_vec(o).unwrap();
            let (mut dq, mut df) = (0.0f64, 0.0f64);
            for ch in 0..c {
                for p in 0..h * w {
                    let engine = t[p * c + ch];
                    dq += f64::from((v[ch * h * w + p] - engine).abs());
                    df += f64::from((acts[li][p * c + ch] - engine).abs());
                }
            }
            let name = arch.layers[li].name();
            if li == 0 {
                assert!(
                    dq < 1e-4 * (c * h * w) as f64,
                    "{name}: fake quant is not the engine"
                );
            }
            assert!(
                dq < 0.4 * df,
                "{name}: |fake-quant - int8| {dq} vs |float - int8| {df}"
            );
        }
        let (d_qat, d_float) = (d_qat / n as f64, d_float / n as f64);
        assert!(
            d_float > 1e-3,
            "float and int8 agree suspiciously well: {d_float}"
        );
        assert!(
            d_qat < 0.5 * d_float,
            "mean |fake-quant - int8| = {d_qat}, mean |float - int8| = {d_float}"
        );
    }

    #[test]
    fn observation_channels_are_laid_out_nchw() {
        let s = sample(5);
        let cfg = PlannerConfig::UPSTREAM;
        let x = Inputs::from_samples(&cfg, &[&s], &Device::flex()).unwrap();
        let v = to_vec(x.obs).unwrap();
        let o = sample_obs(&cfg, &s).unwrap();
        for (k, cell) in o.iter().enumerate() {
            for (ch, want) in cell.iter().enumerate() {
                assert_eq!(v[ch * N_ANCHORS + k], *want);
            }
        }
    }
}
