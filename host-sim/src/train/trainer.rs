//! The training loop: seeded shuffling, AdamW, checkpoints that resume exactly, a loss log.
//!
//! Upstream recipe (`yopo_trainer.py`): AdamW, learning rate 1.5e-4, batch 16, constant rate;
//! the optimizer's other constants are PyTorch's defaults (betas 0.9 / 0.999, eps 1e-8, weight
//! decay 0.01), which burn's `AdamWConfig` does not default to, so they are set here.
//!
//! **Determinism.** The sample order of epoch `e` is a ChaCha8 permutation seeded by
//! `(seed, e)`, and the validation split a permutation seeded by `seed`: the whole data order
//! is a function of `(seed, epoch, batch index)`, so a checkpoint stores just those counters
//! and a resumed run sees exactly the batches the uninterrupted run would have.
//!
//! **Checkpoint** (`<out>/checkpoint/`, written to a temporary directory and renamed, so a
//! crash never leaves half a checkpoint): `model.bpk` (burn record of [`Net`]), `optim.bpk`
//! (AdamW moments, keyed by the parameter ids the model record restores), `state.json`
//! ([`TrainState`]: step, epoch, batch, samples seen, wall time, seed), `arch.json`.
//!
//! **Log** (`<out>/loss.csv`): one `train` row per step and one `val` row per checkpoint
//! (eval-mode forward on the held-out samples), columns `step, epoch, samples, wall_s, split,
//! loss` and then one column per loss part; `<out>/loss.png` plots them (rewritten at every
//! checkpoint and at the end). A file `<out>/STOP` makes the run checkpoint and stop cleanly.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::store::ModuleRecord;
use burn::tensor::{Device, Tensor};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use yopo_core::config::PlannerConfig;

use crate::model::arch::Arch;
use crate::train::env::Sample;
use crate::train::log::{read_log, write_log, LogRow};
use crate::train::model::{Inputs, Net};

/// What the trainer minimises: a scalar loss of the raw head of a batch, with named parts for
/// the log (plain numbers, not in the graph).
pub trait Objective {
    /// Loss of `head` (`[N, 35, 3, 5]`) for the samples `batch`, which are
    /// `dataset[indices[i]]`.
    fn loss(
        &self,
        head: Tensor<4>,
        batch: &[&Sample],
        indices: &[usize],
    ) -> Result<(Tensor<1>, Vec<(String, f32)>)>;
}

/// Hyper-parameters and bookkeeping of a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Learning rate (constant).
    pub lr: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f32,
    /// Samples per step.
    pub batch: usize,
    /// Epochs over the training split.
    pub epochs: usize,
    /// Stop after this many steps in total (across resumes), if given.
    pub max_steps: Option<u64>,
    /// Stop (with a checkpoint) after this much wall time in this invocation, if given.
    pub time_limit_s: Option<f64>,
    /// Seed of the initial weights, the split and the shuffling.
    pub seed: u64,
    /// Held-out samples for the validation loss.
    pub val: usize,
    /// Seconds between checkpoints.
    pub checkpoint_every_s: f64,
    /// Per-parameter gradient norm clip, if given (upstream declares 0.1 but never applies it).
    pub clip_grad_norm: Option<f32>,
    /// Show the progress bar.
    pub progress: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            lr: 1.5e-4,
            weight_decay: 0.01,
            batch: 16,
            epochs: 1,
            max_steps: None,
            time_limit_s: None,
            seed: 0,
            val: 64,
            checkpoint_every_s: 300.0,
            clip_grad_norm: None,
            progress: true,
        }
    }
}

/// Where a run stands: everything besides the weights and the optimizer a resume needs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimizer steps taken.
    pub step: u64,
    /// Current epoch (0-based).
    pub epoch: usize,
    /// Next batch within the epoch.
    pub batch_in_epoch: usize,
    /// Training samples consumed.
    pub samples: u64,
    /// Training wall time so far, seconds (all invocations).
    pub wall_s: f64,
    /// Seed of the run (shuffle order is a function of it).
    pub seed: u64,
    /// Steps skipped because the loss was not finite.
    pub skipped: u64,
    /// Number of samples of the dataset the run was started on.
    pub dataset_len: usize,
}

/// The result of [`train`].
#[derive(Debug)]
pub struct TrainOutcome {
    /// The trained network (on the training device).
    pub net: Net,
    /// Final state.
    pub state: TrainState,
    /// Mean training samples per second of this invocation.
    pub samples_per_s: f64,
    /// The log.
    pub log: Vec<LogRow>,
}

/// The split: (training indices, validation indices), a seeded permutation of `0..n`.
pub fn split(n: usize, val: usize, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..n).collect();
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_5A11));
    let val = val.min(n / 2);
    let v = idx[..val].to_vec();
    let mut t = idx[val..].to_vec();
    t.sort_unstable();
    (t, v)
}

/// The order of the training indices in epoch `epoch`.
pub fn epoch_order(train: &[usize], seed: u64, epoch: usize) -> Vec<usize> {
    let mut o = train.to_vec();
    let s = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(epoch as u64 + 1);
    o.shuffle(&mut ChaCha8Rng::seed_from_u64(s));
    o
}

fn optimizer(cfg: &TrainConfig) -> burn::optim::ModuleOptimizer {
    AdamWConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
        .with_weight_decay(cfg.weight_decay)
        .with_grad_clipping(
            cfg.clip_grad_norm
                .map(burn::grad_clipping::GradientClippingConfig::Norm),
        )
        .init()
}

/// Paths of a checkpoint directory.
pub struct CheckpointPaths {
    /// The directory.
    pub dir: PathBuf,
}

impl CheckpointPaths {
    /// The checkpoint of run directory `out`.
    pub fn of_run(out: &Path) -> Self {
        CheckpointPaths {
            dir: out.join("checkpoint"),
        }
    }
    /// The model record.
    pub fn model(&self) -> PathBuf {
        self.dir.join("model.bpk")
    }
    /// The optimizer record.
    pub fn optim(&self) -> PathBuf {
        self.dir.join("optim.bpk")
    }
    /// The state.
    pub fn state(&self) -> PathBuf {
        self.dir.join("state.json")
    }
    /// The architecture.
    pub fn arch(&self) -> PathBuf {
        self.dir.join("arch.json")
    }
    /// The configuration.
    pub fn config(&self) -> PathBuf {
        self.dir.join("config.json")
    }
}

fn rec_err(e: burn::store::RecordError) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// Writes a checkpoint of `net`, `optim` and `state` to `<out>/checkpoint` atomically.
pub fn save_checkpoint(
    out: &Path,
    net: &Net,
    optim: &burn::optim::ModuleOptimizer,
    state: &TrainState,
    cfg: &TrainConfig,
) -> Result<()> {
    let final_dir = CheckpointPaths::of_run(out);
    let tmp = CheckpointPaths {
        dir: out.join("checkpoint.tmp"),
    };
    let _ = std::fs::remove_dir_all(&tmp.dir);
    std::fs::create_dir_all(&tmp.dir).with_context(|| format!("creating {}", tmp.dir.display()))?;
    net.clone().save_file(tmp.model()).map_err(rec_err)?;
    optim.save(tmp.optim()).map_err(rec_err)?;
    std::fs::write(tmp.state(), serde_json::to_string_pretty(state)?)?;
    std::fs::write(tmp.config(), serde_json::to_string_pretty(cfg)?)?;
    std::fs::write(tmp.arch(), net.arch.to_json())?;
    let old = out.join("checkpoint.old");
    let _ = std::fs::remove_dir_all(&old);
    if final_dir.dir.exists() {
        std::fs::rename(&final_dir.dir, &old)?;
    }
    std::fs::rename(&tmp.dir, &final_dir.dir)?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// Loads the network of a checkpoint directory (`<run>/checkpoint`) onto `device`.
pub fn load_net(dir: &Path, device: &Device) -> Result<Net> {
    let p = CheckpointPaths {
        dir: dir.to_path_buf(),
    };
    let arch = Arch::load(&p.arch())?;
    // A skeleton of the right shapes; the record replaces every tensor (and its parameter id).
    let skeleton = Net::from_params(
        &arch,
        &crate::model::float_ref::FloatParams::zeros(&arch),
        device,
    )?;
    let rec = ModuleRecord::load(p.model()).map_err(rec_err)?;
    skeleton.try_load_record(rec).map_err(rec_err)
}

/// Reads the checkpoint of run `out`: network, optimizer, state.
pub fn load_checkpoint(
    out: &Path,
    cfg: &TrainConfig,
    device: &Device,
) -> Result<(Net, burn::optim::ModuleOptimizer, TrainState)> {
    let p = CheckpointPaths::of_run(out);
    let net = load_net(&p.dir, device)
        .with_context(|| format!("loading the model of {}", p.dir.display()))?;
    let optim = optimizer(cfg).load(p.optim()).map_err(rec_err)?;
    let state: TrainState = serde_json::from_str(
        &std::fs::read_to_string(p.state())
            .with_context(|| format!("reading {}", p.state().display()))?,
    )?;
    Ok((net, optim, state))
}

/// Mean loss and parts of the eval-mode network over `idx` (batches of `batch`), on the plain
/// (non-autodiff) twin of `device`.
pub fn evaluate(
    net: &Net,
    samples: &[Sample],
    idx: &[usize],
    batch: usize,
    objective: &dyn Objective,
    config: &PlannerConfig,
    device: &Device,
) -> Result<(f32, Vec<(String, f32)>)> {
    let eval = net.valid();
    let device = device.clone().inner();
    let mut total = 0.0f64;
    let mut parts: BTreeMap<String, f64> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    let mut n = 0usize;
    for chunk in idx.chunks(batch.max(1)) {
        let b: Vec<&Sample> = chunk.iter().map(|&i| &samples[i]).collect();
        let x = Inputs::from_samples(config, &b, &device)?;
        let (loss, p) = objective.loss(eval.forward(&x), &b, chunk)?;
        let l: f32 = loss.into_scalar();
        total += l as f64 * b.len() as f64;
        for (k, v) in p {
            if !parts.contains_key(&k) {
                order.push(k.clone());
            }
            *parts.entry(k).or_default() += v as f64 * b.len() as f64;
        }
        n += b.len();
    }
    let n = n.max(1) as f64;
    Ok((
        (total / n) as f32,
        order
            .into_iter()
            .map(|k| {
                let v = parts[&k];
                (k, (v / n) as f32)
            })
            .collect(),
    ))
}

/// Trains `net` (fresh) or resumes the checkpoint in `out` (`resume`), on `samples` with
/// `objective`, on `device` (an autodiff device).
#[allow(clippy::too_many_arguments)]
pub fn train(
    cfg: &TrainConfig,
    net: Net,
    samples: &[Sample],
    objective: &dyn Objective,
    out: &Path,
    resume: bool,
    device: &Device,
    config: &PlannerConfig,
) -> Result<TrainOutcome> {
    if !device.is_autodiff() {
        bail!("training needs an autodiff device (Device::flex().autodiff())");
    }
    if cfg.batch == 0 || samples.is_empty() {
        bail!("batch size and dataset must be non-empty");
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let log_path = out.join("loss.csv");
    let (mut net, mut optim, mut state, mut log) = if resume {
        let (mut n, o, s) = load_checkpoint(out, cfg, device)?;
        // Not part of the record: the caller's grids (quantization-aware runs) carry over.
        n.fake_quant = net.fake_quant.clone();
        if s.dataset_len != samples.len() || s.seed != cfg.seed {
            bail!(
                "--resume: the checkpoint was trained on {} samples with seed {}, this run has {} with seed {}",
                s.dataset_len,
                s.seed,
                samples.len(),
                cfg.seed
            );
        }
        let mut log = if log_path.exists() {
            read_log(&log_path)?
        } else {
            Vec::new()
        };
        log.retain(|r| r.step <= s.step);
        (n, o, s, log)
    } else {
        let state = TrainState {
            seed: cfg.seed,
            dataset_len: samples.len(),
            ..TrainState::default()
        };
        (net, optimizer(cfg), state, Vec::new())
    };
    let (train_idx, val_idx) = split(samples.len(), cfg.val, cfg.seed);
    if train_idx.is_empty() {
        bail!("no training samples after the validation split");
    }
    let per_epoch = train_idx.len().div_ceil(cfg.batch);
    let total_steps = {
        let t = (cfg.epochs * per_epoch) as u64;
        cfg.max_steps.map_or(t, |m| m.min(t))
    };
    let bar = {
        let b = crate::progress::bar(total_steps, "training", "steps", cfg.progress);
        b.set_position(state.step);
        b
    };
    let t0 = Instant::now();
    let wall0 = state.wall_s;
    let start_samples = state.samples;
    let mut last_ckpt = Instant::now();
    let mut ema: Option<f32> = None;
    let mut rate_t = Instant::now();
    let mut rate_n = 0u64;
    let mut rate = 0.0f64;
    let mut consecutive_bad = 0u32;
    let stop_file = out.join("STOP");
    let _ = std::fs::remove_file(&stop_file);
    let checkpoint = |net: &Net,
                      optim: &burn::optim::ModuleOptimizer,
                      state: &TrainState,
                      log: &mut Vec<LogRow>|
     -> Result<()> {
        if !val_idx.is_empty() {
            let (l, p) = evaluate(net, samples, &val_idx, cfg.batch, objective, config, device)?;
            log.push(LogRow {
                step: state.step,
                epoch: state.epoch,
                samples: state.samples,
                wall_s: state.wall_s,
                split: "val".into(),
                loss: l,
                parts: p,
            });
        }
        save_checkpoint(out, net, optim, state, cfg)?;
        write_log(&log_path, log)?;
        crate::train::plot::loss_png(&out.join("loss.png"), log)?;
        Ok(())
    };
    let mut stopped_early = false;
    'outer: while state.epoch < cfg.epochs {
        let order = epoch_order(&train_idx, cfg.seed, state.epoch);
        while state.batch_in_epoch < per_epoch {
            if state.step >= total_steps {
                break 'outer;
            }
            let lo = state.batch_in_epoch * cfg.batch;
            let idx = &order[lo..(lo + cfg.batch).min(order.len())];
            let batch: Vec<&Sample> = idx.iter().map(|&i| &samples[i]).collect();
            let x = Inputs::from_samples(config, &batch, device)?;
            let head = net.forward(&x);
            let (loss, parts) = objective.loss(head, &batch, idx)?;
            let l: f32 = loss.clone().into_scalar();
            if l.is_finite() {
                consecutive_bad = 0;
                let grads = GradientsParams::from_grads(loss.backward(), &net);
                net = optim.step(cfg.lr, net, grads);
            } else {
                state.skipped += 1;
                consecutive_bad += 1;
                if consecutive_bad >= 20 {
                    bar.abandon_with_message("loss not finite 20 steps in a row");
                    save_checkpoint(out, &net, &optim, &state, cfg)?;
                    bail!(
                        "the loss was not finite for 20 steps in a row (step {})",
                        state.step
                    );
                }
            }
            state.step += 1;
            state.batch_in_epoch += 1;
            state.samples += batch.len() as u64;
            state.wall_s = wall0 + t0.elapsed().as_secs_f64();
            rate_n += batch.len() as u64;
            let dt = rate_t.elapsed().as_secs_f64();
            if dt >= 5.0 || rate == 0.0 {
                rate = rate_n as f64 / dt.max(1e-9);
                rate_n = 0;
                rate_t = Instant::now();
            }
            if l.is_finite() {
                ema = Some(ema.map_or(l, |e| 0.98 * e + 0.02 * l));
            }
            log.push(LogRow {
                step: state.step,
                epoch: state.epoch,
                samples: state.samples,
                wall_s: state.wall_s,
                split: "train".into(),
                loss: l,
                parts,
            });
            bar.set_position(state.step);
            bar.set_message(format!(
                "epoch {} loss {:.4} (avg {:.4}) {:.1} samples/s",
                state.epoch + 1,
                l,
                ema.unwrap_or(f32::NAN),
                rate
            ));
            let over_time = cfg
                .time_limit_s
                .is_some_and(|t| t0.elapsed().as_secs_f64() >= t);
            if over_time || stop_file.exists() {
                stopped_early = true;
                break 'outer;
            }
            if last_ckpt.elapsed().as_secs_f64() >= cfg.checkpoint_every_s {
                checkpoint(&net, &optim, &state, &mut log)?;
                last_ckpt = Instant::now();
            }
        }
        state.epoch += 1;
        state.batch_in_epoch = 0;
    }
    checkpoint(&net, &optim, &state, &mut log)?;
    bar.finish_with_message(format!(
        "{} at step {} ({} samples, {:.0} s)",
        if stopped_early { "stopped" } else { "done" },
        state.step,
        state.samples,
        state.wall_s
    ));
    let el = t0.elapsed().as_secs_f64().max(1e-9);
    Ok(TrainOutcome {
        net,
        samples_per_s: (state.samples - start_samples) as f64 / el,
        state,
        log,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::arch::builder::Builder;
    use crate::model::arch::DEPTH;

    /// A tiny network with the planner contract (96x160 depth, 3x5x35 head): fast tests.
    pub(crate) fn tiny_arch() -> Arch {
        let mut b = Builder::new();
        let mut x = b.conv("stem", DEPTH, 4, 3, 2, false, true, true);
        x = b.basic_block("s1.0", &x, 6, 2);
        for (i, c) in [8, 8, 8].into_iter().enumerate() {
            x = b.conv(&format!("d{i}"), &x, c, 3, 2, false, true, true);
        }
        b.yopo_head(&x, 16);
        b.finish("tiny")
    }

    pub(crate) fn samples(n: u64) -> Vec<Sample> {
        (0..n).map(Sample::synthetic).collect()
    }

    /// Test objective only (the real one is `train::loss`): pull the head towards a
    /// per-sample target so that the loss depends on which samples are in the batch.
    struct Pull;
    impl Objective for Pull {
        fn loss(
            &self,
            head: Tensor<4>,
            _batch: &[&Sample],
            indices: &[usize],
        ) -> Result<(Tensor<1>, Vec<(String, f32)>)> {
            let [n, c, h, w] = head.dims();
            let t: Vec<f32> = indices
                .iter()
                .flat_map(|&i| (0..c * h * w).map(move |j| ((i * 31 + j) % 7) as f32 * 0.1))
                .collect();
            let target = Tensor::<4>::from_data(
                burn::tensor::TensorData::new(t, [n, c, h, w]),
                &head.device(),
            );
            let l = (head - target).powf_scalar(2.0).mean();
            let v: f32 = l.clone().into_scalar();
            Ok((l, vec![("pull".into(), v)]))
        }
    }

    fn params_of(net: &Net) -> crate::model::float_ref::FloatParams {
        net.to_params().unwrap()
    }

    /// Checkpoint, reload and resume: the reloaded model equals the saved one exactly, and a
    /// run interrupted after 3 steps and resumed ends where the uninterrupted run ends.
    #[test]
    fn checkpoint_resume_matches_uninterrupted_run() {
        let arch = tiny_arch();
        let data = samples(10);
        let device = Device::flex().autodiff();
        let init = crate::model::init::random_params(
            &arch,
            1,
            &crate::model::calib::synthetic_samples(0, 2),
        )
        .unwrap();
        let base = std::env::temp_dir().join(format!("yopo-train-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let cfg = TrainConfig {
            batch: 2,
            epochs: 2,
            val: 2,
            progress: false,
            checkpoint_every_s: 1e9,
            lr: 1e-2,
            ..TrainConfig::default()
        };
        let plain = PlannerConfig::UPSTREAM;
        let fresh = || Net::from_params(&arch, &init, &device).unwrap();
        let full = train(
            &cfg,
            fresh(),
            &data,
            &Pull,
            &base.join("a"),
            false,
            &device,
            &plain,
        )
        .unwrap();
        assert_eq!(full.state.step, 8);
        assert_eq!(full.state.epoch, 2);
        let first = full.log.iter().find(|r| r.split == "train").unwrap().loss;
        let last = full
            .log
            .iter()
            .rev()
            .find(|r| r.split == "train")
            .unwrap()
            .loss;
        assert!(first.is_finite() && last < first, "{first} -> {last}");
        // The checkpoint reloads exactly.
        let reloaded = load_net(&base.join("a/checkpoint"), &device).unwrap();
        assert_eq!(params_of(&reloaded), params_of(&full.net));
        // Interrupted at step 3 (inside epoch 0), then resumed.
        let part = TrainConfig {
            max_steps: Some(3),
            ..cfg.clone()
        };
        let b = base.join("b");
        let r1 = train(&part, fresh(), &data, &Pull, &b, false, &device, &plain).unwrap();
        assert_eq!(r1.state.step, 3);
        let r2 = train(&cfg, fresh(), &data, &Pull, &b, true, &device, &plain).unwrap();
        assert_eq!(r2.state.step, 8);
        let (pa, pb) = (params_of(&full.net), params_of(&r2.net));
        for (k, t) in &pa.tensors {
            for (x, y) in t.data.iter().zip(&pb.tensors[k].data) {
                assert!((x - y).abs() <= 1e-5 * (1.0 + x.abs()), "{k}: {x} vs {y}");
            }
        }
        let log = read_log(&b.join("loss.csv")).unwrap();
        assert_eq!(log.iter().filter(|r| r.split == "train").count(), 8);
        assert!(b.join("loss.png").exists());
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn split_and_order_are_seeded_permutations() {
        let (t, v) = split(100, 10, 3);
        assert_eq!((t.len(), v.len()), (90, 10));
        let mut all: Vec<usize> = t.iter().chain(&v).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..100).collect::<Vec<_>>());
        assert_eq!(split(100, 10, 3), (t.clone(), v));
        let a = epoch_order(&t, 3, 0);
        assert_eq!(a, epoch_order(&t, 3, 0));
        assert_ne!(a, epoch_order(&t, 3, 1));
        assert_ne!(a, epoch_order(&t, 4, 0));
        let mut s = a.clone();
        s.sort_unstable();
        assert_eq!(s, t);
    }

    #[test]
    fn log_round_trips() {
        let dir = std::env::temp_dir().join(format!("yopo-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let rows = vec![
            LogRow {
                step: 1,
                epoch: 0,
                samples: 16,
                wall_s: 0.5,
                split: "train".into(),
                loss: 2.5,
                parts: vec![("a".into(), 1.0), ("b".into(), 1.5)],
            },
            LogRow {
                step: 1,
                epoch: 0,
                samples: 16,
                wall_s: 0.75,
                split: "val".into(),
                loss: 3.0,
                parts: vec![("a".into(), 2.0)],
            },
        ];
        let p = dir.join("loss.csv");
        write_log(&p, &rows).unwrap();
        assert_eq!(read_log(&p).unwrap(), rows);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
