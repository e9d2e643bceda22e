//! Deterministic random weights for an architecture, with batch-norm statistics measured on
//! calibration frames.
//!
//! Tests, `yopo quantize` without `--weights` and `--random-weights` runs use random
//! networks. A plainly random network is useless for that: activations vanish or explode layer by layer
//! and the head saturates. So the weights are data-dependent:
//!
//! 1. every conv weight is He-normal (`std = sqrt(2 / fan_in)`), seeded (ChaCha8);
//! 2. layers are visited in order on a batch of calibration samples; for a conv with batch
//!    norm, the per-channel mean and variance of its output are written as the BN running
//!    statistics (gamma 1, beta 0), so that the normalised pre-activation is zero-mean,
//!    unit-variance on the calibration data; a conv with its own bias (head) is rescaled and
//!    its bias set the same way; the bias-free output conv is rescaled to unit RMS;
//! 3. the next layer sees the activations of the finished previous ones.
//!
//! The result is an ordinary parameter set (unfolded BN, PyTorch layout) that is written as
//! safetensors like a trained checkpoint would be.

use anyhow::{Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::model::arch::{Arch, Layer, DEPTH, OBS};
use crate::model::calib::{normal, Sample};
use crate::model::float_ref::{FloatModel, FloatParams, FoldedConv};

/// Per-channel mean and variance of an HWC tensor batch with `c` channels.
pub fn channel_stats(batch: &[Vec<f32>], c: usize) -> (Vec<f32>, Vec<f32>) {
    let mut sum = vec![0.0f64; c];
    let mut sq = vec![0.0f64; c];
    let mut n = 0usize;
    for t in batch {
        for px in t.chunks_exact(c) {
            for ((s, q), &v) in sum.iter_mut().zip(sq.iter_mut()).zip(px) {
                *s += v as f64;
                *q += v as f64 * v as f64;
            }
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
    let var = sq
        .iter()
        .zip(&sum)
        .map(|(q, s)| ((q / n) - (s / n) * (s / n)).max(0.0) as f32)
        .collect();
    (mean, var)
}

/// Random parameters for `arch` from `seed`, normalised on `samples` (a handful suffices).
pub fn random_params(arch: &Arch, seed: u64, samples: &[Sample]) -> Result<FloatParams> {
    arch.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // 1. He-normal weights over the neutral placeholder (zero biases, identity BN).
    let mut params = FloatParams::zeros(arch);
    for c in arch.convs() {
        let fan_in = c.in_channels * c.kernel * c.kernel;
        let std = (2.0 / fan_in as f32).sqrt();
        let w = (0..c.out_channels * fan_in)
            .map(|_| std * normal(&mut rng))
            .collect();
        params.insert(
            format!("{}.weight", c.name),
            vec![c.out_channels, c.in_channels, c.kernel, c.kernel],
            w,
        );
    }
    // 2. Layer by layer on the samples.
    let model = FloatModel::new(arch, &params)?;
    let obs: Vec<Vec<f32>> = samples
        .iter()
        .map(|s| s.obs.iter().flatten().copied().collect())
        .collect();
    let mut acts: Vec<Vec<Vec<f32>>> = Vec::with_capacity(arch.layers.len());
    for (i, layer) in arch.layers.iter().enumerate() {
        let inputs = |f: usize| -> Vec<&[f32]> {
            layer
                .inputs()
                .iter()
                .map(|n| match *n {
                    DEPTH => samples[f].depth.as_slice(),
                    OBS => obs[f].as_slice(),
                    n => model
                        .layer_index(n)
                        .map(|j| acts[j][f].as_slice())
                        .unwrap_or(&[]),
                })
                .collect()
        };
        let out: Vec<Vec<f32>> = match layer {
            Layer::Conv(c) => {
                // Raw conv output (no BN, no ReLU) with the current weights.
                let mut raw = c.clone();
                raw.bn = false;
                raw.relu = false;
                let in_shape = model.shape_of(&c.input).context("input shape")?;
                let folded = FoldedConv::fold(&raw, &params, arch.bn_eps)?;
                let pre: Vec<Vec<f32>> = (0..samples.len())
                    .map(|f| crate::model::float_ref::conv2d(inputs(f)[0], in_shape, &folded))
                    .collect();
                let (mean, var) = channel_stats(&pre, c.out_channels);
                if c.bn {
                    params.insert(
                        format!("{}.bn.running_mean", c.name),
                        vec![c.out_channels],
                        mean,
                    );
                    params.insert(
                        format!("{}.bn.running_var", c.name),
                        vec![c.out_channels],
                        var,
                    );
                } else {
                    // Standardise through the weights (and the bias where there is one).
                    let fan = c.in_channels * c.kernel * c.kernel;
                    let key = format!("{}.weight", c.name);
                    let w = &mut params.tensors.get_mut(&key).context("weight")?.data;
                    let mut scales = Vec::with_capacity(c.out_channels);
                    for (o, row) in w.chunks_exact_mut(fan).enumerate() {
                        let s = if c.bias {
                            1.0 / (var[o] + 1e-6).sqrt()
                        } else {
                            1.0 / (var[o] + mean[o] * mean[o] + 1e-6).sqrt()
                        };
                        row.iter_mut().for_each(|v| *v *= s);
                        scales.push(s);
                    }
                    if c.bias {
                        let b: Vec<f32> = mean.iter().zip(&scales).map(|(m, s)| -m * s).collect();
                        params.insert(format!("{}.bias", c.name), vec![c.out_channels], b);
                    }
                }
                let folded = FoldedConv::fold(c, &params, arch.bn_eps)?;
                (0..samples.len())
                    .map(|f| crate::model::float_ref::conv2d(inputs(f)[0], in_shape, &folded))
                    .collect()
            }
            _ => (0..samples.len())
                .map(|f| model.run_layer(i, &inputs(f)))
                .collect(),
        };
        acts.push(out);
    }
    Ok(params)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arch::builder;
    use crate::model::calib::synthetic_samples;

    #[test]
    fn random_compact_weights_are_deterministic_and_well_scaled() {
        let arch = builder::compact();
        let samples = synthetic_samples(0, 4);
        let p = random_params(&arch, 1, &samples).unwrap();
        assert_eq!(p, random_params(&arch, 1, &samples).unwrap());
        let m = FloatModel::new(&arch, &p).unwrap();
        let held = synthetic_samples(crate::model::calib::HELD_OUT, 2);
        let acts = m.forward_all(&held[0].depth, &held[0].obs).unwrap();
        // Neither vanish nor saturate: every conv's output RMS stays within a sane band on
        // held-out frames, and the raw head output is about unit scale.
        for (l, a) in arch.layers.iter().zip(&acts) {
            let rms = (a.iter().map(|v| v * v).sum::<f32>() / a.len() as f32).sqrt();
            assert!((0.05..20.0).contains(&rms), "{} rms {rms}", l.name());
        }
        let head = m.forward(&held[1].depth, &held[1].obs).unwrap();
        let rms = (head.iter().map(|v| v * v).sum::<f32>() / head.len() as f32).sqrt();
        assert!((0.2..5.0).contains(&rms), "head rms {rms}");
    }
}
