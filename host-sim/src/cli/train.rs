//! `yopo train` and `yopo export`.
//!
//! ```sh
//! cargo run --release -p yopo-host --bin yopo -- train --out out/train --epochs 3
//! cargo run --release -p yopo-host --bin yopo -- train --out out/train --epochs 3 --resume
//! touch out/train/STOP      # checkpoint and stop a running training cleanly
//! cargo run --release -p yopo-host --bin yopo -- export --checkpoint out/train/checkpoint \
//!     --out weights/compact.safetensors --arch-out weights/arch/compact.json \
//!     --blob weights/compact.blob --calib 64
//! ```
//!
//! `yopo export --blob` quantizes on frames of the run's own dataset (evenly spaced over all its
//! worlds, found through `<run>/run.json` and the dataset cache) and reports the int8 agreement
//! on other dataset frames; `yopo quantize --weights ... --sim` does the same on the
//! simulator-camera calibration frames of `calib`.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use clap::Args;
use yopo_core::config::PlannerConfig;

use crate::arch::{resolve, Arch};
use crate::calib::Method;
use crate::float_ref::{FloatModel, FloatParams};
use crate::train::data::{Dataset, DatasetConfig};
use crate::train::env::{CostField, Sample};
use crate::train::loss::{batch_loss, LossConfig, LossParts};
use crate::train::model::{sample_obs, Inputs, Net};
use crate::train::qat::FakeQuant;
use crate::train::trainer::{self, load_net, Objective, TrainConfig, TrainOutcome, TrainState};
use crate::world::MazeKind;

/// `yopo export`: a checkpoint to float safetensors (the float reference's keys) and the
/// architecture file.
#[derive(Args, Debug, Clone)]
pub struct ExportArgs {
    /// Checkpoint directory (`<train out>/checkpoint`).
    #[arg(long, default_value = "out/train/checkpoint")]
    pub checkpoint: PathBuf,
    /// Output safetensors.
    #[arg(long, default_value = "out/train/compact.safetensors")]
    pub out: PathBuf,
    /// Where to write the architecture file (default: beside `--out`, `<stem>.arch.json`).
    #[arg(long)]
    pub arch_out: Option<PathBuf>,
    /// Also quantize to this int8 blob, calibrated on frames of the run's dataset.
    #[arg(long)]
    pub blob: Option<PathBuf>,
    /// Calibration frames for `--blob` (and as many held-out frames for its report).
    #[arg(long, default_value_t = 64)]
    pub calib: usize,
    /// Range estimator for `--blob`.
    #[arg(long, value_enum, default_value_t = Method::Minmax)]
    pub method: Method,
    /// Quantize `--blob` onto these grids instead of calibrating: the `fake_quant.json` of a
    /// `yopo train --qat` run, the grids the network was fine-tuned on.
    #[arg(long)]
    pub grids: Option<PathBuf>,
}

/// The calibration samples (depth + observation map) of dataset samples `idx`.
pub fn calib_samples(
    samples: &[Sample],
    idx: &[usize],
    cfg: &PlannerConfig,
) -> Result<Vec<crate::calib::Sample>> {
    idx.iter()
        .map(|&i| {
            let s = &samples[i];
            Ok(crate::calib::Sample {
                depth: s.depth.clone(),
                obs: sample_obs(cfg, s)?,
                state: [s.vel, s.acc, s.goal],
            })
        })
        .collect()
}

/// `n` indices spread evenly over `0..len`, starting at `offset` (0 or 1/2 of the stride).
fn spread(len: usize, n: usize, half: bool) -> Vec<usize> {
    let n = n.min(len).max(1);
    (0..n)
        .map(|i| ((2 * i + usize::from(half)) * len / (2 * n)).min(len - 1))
        .collect()
}

/// The ranges of `float`'s tensors on `n` dataset frames spread evenly over `samples` (the
/// calibration half; [`quantize_on_dataset`] reports on the other half).
pub fn calibrate_on_dataset(
    float: &FloatModel,
    samples: &[Sample],
    n: usize,
    method: Method,
) -> Result<crate::quantize::Calibration> {
    let cfg = LossConfig::default().planner;
    let cal = calib_samples(samples, &spread(samples.len(), n, false), &cfg)?;
    crate::quantize::calibrate(float, &cal, method, 0.01, false)
}

/// Quantizes `float` on `n` frames of `data` (evenly spread over its worlds), writes the blob
/// and prints the agreement on `n` other frames.
pub fn quantize_on_dataset(
    float: &FloatModel,
    data: &Dataset,
    n: usize,
    method: Method,
    grids: Option<&FakeQuant>,
    out: &std::path::Path,
) -> Result<crate::quantize::Report> {
    let cfg = LossConfig::default().planner;
    let samples = data.samples();
    let held = calib_samples(samples, &spread(samples.len(), n, true), &cfg)?;
    let ranges = match grids {
        Some(g) => g.to_calibration(float.arch.layers.len())?,
        None => calibrate_on_dataset(float, samples, n, method)?,
    };
    let q = crate::quantize::quantize(float, &ranges)?;
    let model =
        yopo_core::blob::Model::from_bytes(&q.blob).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    if let Some(d) = out.parent() {
        std::fs::create_dir_all(d)?;
    }
    std::fs::write(out, &q.blob).with_context(|| format!("writing {}", out.display()))?;
    let how = match grids {
        Some(_) => "onto the quantization-aware run's grids".to_string(),
        None => format!("on {} dataset frames ({method:?})", held.len()),
    };
    println!(
        "quantized {how}: {} ({} bytes, arena {} bytes)",
        out.display(),
        q.blob.len(),
        model.arena_bytes()
    );
    let report = crate::quantize::evaluate(float, &q, &held, false)?;
    report.print(false);
    Ok(report)
}

/// The dataset a run was trained on (from `<run>/run.json`, through the cache).
pub fn run_dataset(run_dir: &std::path::Path) -> Result<Dataset> {
    let p = run_dir.join("run.json");
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?,
    )?;
    let cfg: DatasetConfig = serde_json::from_value(v["dataset"].clone())
        .with_context(|| format!("dataset configuration in {}", p.display()))?;
    let path = v["dataset_path"].as_str().map(PathBuf::from);
    Dataset::load_or_generate(&cfg, path.as_deref(), true)
}

/// Exports the checkpoint in `a.checkpoint`; returns the safetensors path.
pub fn export(a: &ExportArgs) -> Result<PathBuf> {
    export_with(a, None)
}

/// [`export`], quantizing on `data` (else on the run's dataset) when `a.blob` is given.
pub fn export_with(a: &ExportArgs, data: Option<&Dataset>) -> Result<PathBuf> {
    let dir = resolve(&a.checkpoint);
    let device = Device::flex();
    let net = load_net(&dir, &device)?.valid();
    let params = net.to_params()?;
    let state: Option<TrainState> = std::fs::read_to_string(dir.join("state.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());
    let mut meta = HashMap::new();
    meta.insert("format".to_string(), "yopo-float".to_string());
    meta.insert("arch".to_string(), net.arch.name.clone());
    if let Some(s) = &state {
        meta.insert("step".into(), s.step.to_string());
        meta.insert("epoch".into(), s.epoch.to_string());
        meta.insert("samples".into(), s.samples.to_string());
        meta.insert("seed".into(), s.seed.to_string());
    }
    let out = resolve(&a.out);
    params.save(&out, Some(meta))?;
    let arch_out = a.arch_out.as_ref().map(|p| resolve(p)).unwrap_or_else(|| {
        out.with_file_name(format!(
            "{}.arch.json",
            out.file_stem()
                .map_or("model".into(), |s| s.to_string_lossy())
        ))
    });
    if let Some(d) = arch_out.parent() {
        std::fs::create_dir_all(d)?;
    }
    std::fs::write(&arch_out, net.arch.to_json())
        .with_context(|| format!("writing {}", arch_out.display()))?;
    // The float reference loads the file and reproduces the trainer's eval forward.
    let float = FloatModel::load(&Arch::load(&arch_out)?, &out)?;
    let cfg = PlannerConfig::UPSTREAM;
    let samples: Vec<Sample> = (0..4u64).map(check_sample).collect();
    let refs: Vec<&Sample> = samples.iter().collect();
    let heads = net.heads_hwc(&Inputs::from_samples(&cfg, &refs, &device)?)?;
    let mut max_diff = 0.0f32;
    for (s, h) in samples.iter().zip(&heads) {
        let want = float.forward(&s.depth, &sample_obs(&cfg, s)?)?;
        for (x, y) in h.iter().zip(want.iter()) {
            max_diff = max_diff.max((x - y).abs());
        }
    }
    println!(
        "exported {} ({} tensors{}) and {}; float reference vs trainer eval forward: max |head diff| {max_diff:.2e} on 4 frames",
        out.display(),
        params.tensors.len(),
        state
            .map(|s| format!(", step {}, {} samples", s.step, s.samples))
            .unwrap_or_default(),
        arch_out.display()
    );
    anyhow::ensure!(
        max_diff < 1e-3,
        "exported weights do not reproduce the trainer's forward (max diff {max_diff})"
    );
    if let Some(blob) = &a.blob {
        let loaded;
        let data = match data {
            Some(d) => d,
            None => {
                let run_dir = dir
                    .parent()
                    .context("checkpoint directory without parent")?;
                loaded = run_dataset(run_dir)?;
                &loaded
            }
        };
        let grids = match &a.grids {
            Some(p) => Some(FakeQuant::load(&resolve(p))?),
            None => None,
        };
        quantize_on_dataset(
            &float,
            data,
            a.calib,
            a.method,
            grids.as_ref(),
            &resolve(blob),
        )?;
    }
    Ok(out)
}

/// A deterministic check frame (synthetic scene and state of `crate::calib`).
fn check_sample(i: u64) -> Sample {
    let [vel, acc, goal] = crate::calib::random_state(1_000_000 + i);
    Sample {
        depth: crate::calib::synthetic_depth(1_000_000 + i),
        vel,
        acc,
        goal,
        position: [0.0; 3],
        attitude: [0.0, 0.0, 0.0, 1.0],
        world: 0,
    }
}

/// Runs `yopo export`.
pub fn run_export(a: ExportArgs) -> Result<()> {
    export(&a).map(|_| ())
}

/// `yopo train`: generate (or load) the dataset, train, checkpoint, log, plot.
#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Run directory: checkpoint/, loss.csv, loss.png, <arch>.safetensors at the end.
    #[arg(long, default_value = "out/train")]
    pub out: PathBuf,
    /// Architecture file (compact: the MCU network; weights/arch/upstream-r18.json: upstream).
    #[arg(long, default_value = "weights/arch/compact.json")]
    pub arch: PathBuf,
    /// Resume from `<out>/checkpoint` (same dataset and seed).
    #[arg(long)]
    pub resume: bool,
    /// Start from these float weights (safetensors of `yopo export`, batch-norm statistics
    /// included) instead of random ones: fine-tuning, for example `weights/compact.safetensors`
    /// on a new dataset. The optimizer starts fresh. Ignored with `--resume`.
    #[arg(long, conflicts_with = "resume")]
    pub init: Option<PathBuf>,
    /// Quantization-aware fine-tuning (`train::qat`): the forward pass rounds onto the int8
    /// engine's grids, calibrated (MSE ranges, 64 dataset frames) on the starting weights and
    /// kept in `<out>/fake_quant.json`. Needs `--init` or `--resume`.
    #[arg(long)]
    pub qat: bool,
    /// Seed of the initial weights, the validation split and the shuffling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Epochs over the training split.
    #[arg(long, default_value_t = 1)]
    pub epochs: usize,
    /// Stop after this many optimizer steps (across resumes).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Stop with a checkpoint after this many minutes of this invocation.
    #[arg(long)]
    pub time_limit_min: Option<f64>,
    /// Samples per step (upstream 16).
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    /// Learning rate (upstream 1.5e-4, constant).
    #[arg(long, default_value_t = 1.5e-4)]
    pub lr: f64,
    /// AdamW weight decay (PyTorch default 0.01).
    #[arg(long, default_value_t = 0.01)]
    pub weight_decay: f32,
    /// Per-parameter gradient norm clip (off by default, as upstream in effect).
    #[arg(long)]
    pub clip_grad_norm: Option<f32>,
    /// Held-out samples for the validation loss at each checkpoint.
    #[arg(long, default_value_t = 64)]
    pub val: usize,
    /// Minutes between checkpoints.
    #[arg(long, default_value_t = 5.0)]
    pub checkpoint_min: f64,
    /// Dataset: master seed.
    #[arg(long, default_value_t = 0)]
    pub data_seed: u64,
    /// Dataset: number of worlds (maze kinds cycled).
    #[arg(long, default_value_t = 8)]
    pub worlds: usize,
    /// Dataset: samples per world.
    #[arg(long, default_value_t = 2500)]
    pub samples_per_world: usize,
    /// Dataset: fraction of goals nearer than the 10 m goal length, uniform in distance
    /// (upstream 0.1).
    #[arg(long, default_value_t = 0.1)]
    pub near_goal_fraction: f32,
    /// Dataset: maze kinds (comma-separated; default all four).
    #[arg(long, value_delimiter = ',')]
    pub kinds: Vec<MazeKind>,
    /// Dataset: skip the geodesic goal fields (Euclidean goal cost everywhere).
    #[arg(long)]
    pub no_fmm: bool,
    /// Dataset cache file (default `$CARGO_TARGET_DIR/yopo-data/<fingerprint>.bin`).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// The real objective: the report's losses of `train::loss` on the dataset's fields.
pub struct CostObjective<'a> {
    /// Signed distance and goal cost-to-go.
    pub field: &'a dyn CostField,
    /// Loss weights and the decode configuration.
    pub cfg: LossConfig,
}

impl Objective for CostObjective<'_> {
    fn loss(
        &self,
        head: Tensor<4>,
        batch: &[&Sample],
        indices: &[usize],
    ) -> Result<(Tensor<1>, Vec<(String, f32)>)> {
        let (l, p) = batch_loss(head, batch, indices, self.field, &self.cfg);
        Ok((l, loss_parts(&p)))
    }
}

/// The loss parts as (name, value) columns of the log.
pub fn loss_parts(p: &LossParts) -> Vec<(String, f32)> {
    [
        ("generation", p.generation),
        ("rank", p.rank),
        ("inner_reg", p.inner_reg),
        ("radius", p.radius),
        ("cost", p.cost),
        ("safety", p.safety),
        ("jerk", p.jerk),
        ("acc", p.acc),
        ("time", p.time),
        ("goal", p.goal),
        ("feasible", p.feasible),
        ("collision_rate", p.collision_rate),
        ("all_collide_rate", p.all_collide_rate),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// The dataset configuration of `a`.
pub fn dataset_config(a: &TrainArgs) -> DatasetConfig {
    let mut cfg = DatasetConfig::new(a.data_seed, a.worlds, a.samples_per_world);
    if !a.kinds.is_empty() {
        cfg.kinds = a.kinds.clone();
    }
    cfg.fmm.enabled = !a.no_fmm;
    cfg.near_goal_fraction = a.near_goal_fraction;
    cfg
}

/// Initial weights of `arch`: `init::random_params` with the batch-norm statistics measured on
/// the first dataset frames.
pub fn initial_params(
    arch: &Arch,
    seed: u64,
    samples: &[Sample],
    cfg: &PlannerConfig,
) -> Result<FloatParams> {
    let calib: Vec<crate::calib::Sample> = samples
        .iter()
        .take(8)
        .map(|s| {
            Ok(crate::calib::Sample {
                depth: s.depth.clone(),
                obs: sample_obs(cfg, s)?,
                state: [s.vel, s.acc, s.goal],
            })
        })
        .collect::<Result<_>>()?;
    crate::init::random_params(arch, seed, &calib)
}

/// Runs `yopo train`: returns the run's outcome.
pub fn train(a: &TrainArgs) -> Result<TrainOutcome> {
    let arch = Arch::load(&resolve(&a.arch))?;
    let dcfg = dataset_config(a);
    let t = Instant::now();
    let data_path = a.data.as_ref().map(|d| resolve(d));
    let data = Dataset::load_or_generate(&dcfg, data_path.as_deref(), !a.quiet)?;
    eprintln!(
        "dataset: {} samples in {} worlds (seed {}), ready in {:.1} s",
        data.samples().len(),
        data.worlds().len(),
        dcfg.seed,
        t.elapsed().as_secs_f64()
    );
    let loss = LossConfig::default();
    let device = Device::flex().autodiff();
    let tcfg = TrainConfig {
        lr: a.lr,
        weight_decay: a.weight_decay,
        batch: a.batch,
        epochs: a.epochs,
        max_steps: a.steps,
        time_limit_s: a.time_limit_min.map(|m| m * 60.0),
        seed: a.seed,
        val: a.val,
        checkpoint_every_s: a.checkpoint_min * 60.0,
        clip_grad_norm: a.clip_grad_norm,
        progress: !a.quiet,
    };
    let out = resolve(&a.out);
    std::fs::create_dir_all(&out)?;
    std::fs::write(
        out.join("run.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "train": &tcfg,
            "dataset": &dcfg,
            "loss": &loss,
            "arch": &arch.name,
            "dataset_path": a.data.as_ref().map(|d| resolve(d)),
            "init": a.init.as_ref().map(|d| resolve(d)),
        }))?,
    )?;
    let net = if a.resume {
        // Replaced by the checkpoint.
        Net::from_params(&arch, &FloatParams::zeros(&arch), &device)?
    } else if let Some(init) = &a.init {
        let path = resolve(init);
        let params = FloatParams::load(&path)
            .with_context(|| format!("initial weights {}", path.display()))?;
        eprintln!("fine-tuning from {}", path.display());
        Net::from_params(&arch, &params, &device)
            .with_context(|| format!("{} does not fit {}", path.display(), arch.name))?
    } else {
        Net::from_params(
            &arch,
            &initial_params(&arch, a.seed, data.samples(), &loss.planner)?,
            &device,
        )?
    };
    let objective = CostObjective {
        field: &data,
        cfg: loss,
    };
    let mut net = net;
    if a.qat {
        let path = out.join("fake_quant.json");
        let fq = if a.resume {
            FakeQuant::load(&path)?
        } else if a.init.is_some() {
            let float = FloatModel::new(&arch, &net.to_params()?)?;
            let ranges = calibrate_on_dataset(&float, data.samples(), 64, Method::Mse)?;
            let fq = FakeQuant::from_calibration(&ranges);
            fq.save(&path)?;
            eprintln!(
                "quantization-aware: grids of {} on 64 dataset frames in {}",
                arch.name,
                path.display()
            );
            fq
        } else {
            anyhow::bail!(
                "--qat fine-tunes trained weights: give --init (or --resume a --qat run)"
            );
        };
        anyhow::ensure!(
            fq.layers.len() == arch.layers.len(),
            "{}: grids for {} layers, {} has {}",
            path.display(),
            fq.layers.len(),
            arch.name,
            arch.layers.len()
        );
        net.fake_quant = Some(fq);
    }
    let outcome = trainer::train(
        &tcfg,
        net,
        data.samples(),
        &objective,
        &out,
        a.resume,
        &device,
        &loss.planner,
    )?;
    let last = |split: &str| outcome.log.iter().rev().find(|r| r.split == split);
    println!(
        "trained {} steps ({} samples, {} epochs done) in {:.0} s total, {:.1} samples/s this run; final train loss {:.4}, val loss {}",
        outcome.state.step,
        outcome.state.samples,
        outcome.state.epoch,
        outcome.state.wall_s,
        outcome.samples_per_s,
        last("train").map_or(f32::NAN, |r| r.loss),
        last("val").map_or("-".to_string(), |r| format!("{:.4}", r.loss)),
    );
    println!(
        "log {}, curves {}, checkpoint {}",
        out.join("loss.csv").display(),
        out.join("loss.png").display(),
        out.join("checkpoint").display()
    );
    Ok(outcome)
}

/// Runs `yopo train`.
pub fn run_train(a: TrainArgs) -> Result<()> {
    train(&a).map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::trainer::{load_net, TrainConfig};
    use yopo_core::blob::Model;

    /// CI-sized end to end: data -> loss -> step -> checkpoint -> resume -> export -> quantize.
    #[test]
    fn smoke_data_loss_step_checkpoint_resume_export_quantize() {
        let dir = std::env::temp_dir().join(format!("yopo-smoke-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let data = Dataset::tiny(3);
        assert_eq!(data.samples().len(), 8);
        let arch = crate::arch::builder::compact();
        let loss = LossConfig::default();
        let device = Device::flex().autodiff();
        let init = initial_params(&arch, 0, data.samples(), &loss.planner).unwrap();
        let net = Net::from_params(&arch, &init, &device).unwrap();
        let objective = CostObjective {
            field: &data,
            cfg: loss,
        };
        let cfg = TrainConfig {
            batch: 2,
            epochs: 1,
            max_steps: Some(2),
            val: 2,
            progress: false,
            ..TrainConfig::default()
        };
        let run = dir.join("run");
        let a = trainer::train(
            &cfg,
            net,
            data.samples(),
            &objective,
            &run,
            false,
            &device,
            &loss.planner,
        )
        .unwrap();
        assert_eq!(a.state.step, 2);
        let train_rows: Vec<_> = a.log.iter().filter(|r| r.split == "train").collect();
        assert_eq!(train_rows.len(), 2);
        for r in &train_rows {
            assert!(r.loss.is_finite(), "loss {}", r.loss);
            assert!(r.parts.iter().all(|(_, v)| v.is_finite()), "{:?}", r.parts);
        }
        assert!(a.log.iter().any(|r| r.split == "val" && r.loss.is_finite()));
        // The weights moved and the checkpoint reloads exactly.
        let trained = a.net.to_params().unwrap();
        assert_ne!(trained, init);
        let reloaded = load_net(&run.join("checkpoint"), &device).unwrap();
        assert_eq!(reloaded.to_params().unwrap(), trained);
        // Resume for one more step.
        let more = TrainConfig {
            max_steps: Some(3),
            ..cfg.clone()
        };
        let net = Net::from_params(&arch, &init, &device).unwrap();
        let b = trainer::train(
            &more,
            net,
            data.samples(),
            &objective,
            &run,
            true,
            &device,
            &loss.planner,
        )
        .unwrap();
        assert_eq!(b.state.step, 3);
        assert_eq!(b.state.samples, 6);
        assert!(run.join("loss.png").exists() && run.join("loss.csv").exists());
        // Export: safetensors + arch that the float reference loads (export checks the forward).
        let st = export_with(
            &ExportArgs {
                checkpoint: run.join("checkpoint"),
                out: dir.join("smoke.safetensors"),
                arch_out: None,
                blob: Some(dir.join("smoke.blob")),
                calib: 2,
                method: Method::Minmax,
                grids: None,
            },
            Some(&data),
        )
        .unwrap();
        let float =
            FloatModel::load(&Arch::load(&dir.join("smoke.arch.json")).unwrap(), &st).unwrap();
        assert_eq!(float.arch, arch);
        // Quantized on dataset frames: the blob validates and runs.
        let blob = std::fs::read(dir.join("smoke.blob")).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        let mut arena = vec![0u8; model.arena_bytes()];
        let s = calib_samples(data.samples(), &[0], &loss.planner).unwrap();
        let (head, _) = crate::quantize::run_int8(&model, &mut arena, &s[0]).unwrap();
        let want = float.forward(&s[0].depth, &s[0].obs).unwrap();
        let n = want.len() as f32;
        let mean = want.iter().sum::<f32>() / n;
        let std = (want.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n).sqrt();
        let err = head
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
            / n;
        assert!(err < 0.5 * std, "int8 head error {err} vs float std {std}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The shipped trained model (`weights/compact.{safetensors,blob}`): the float weights load
    /// into the float reference, the blob validates, and int8 follows float on held-out frames.
    #[test]
    fn shipped_trained_weights_load_and_agree() {
        let st = crate::arch::repo_path("weights/compact.safetensors");
        let blob_path = crate::arch::repo_path("weights/compact.blob");
        if !st.exists() && !blob_path.exists() {
            eprintln!("no trained weights shipped yet");
            return;
        }
        let arch = Arch::load(&crate::arch::repo_path("weights/arch/compact.json")).unwrap();
        let float = FloatModel::load(&arch, &st).unwrap();
        let blob = std::fs::read(&blob_path).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        let mut arena = vec![0u8; model.arena_bytes()];
        for s in crate::calib::sim_samples(2_000_000, 2) {
            let want = float.forward(&s.depth, &s.obs).unwrap();
            let (head, _) = crate::quantize::run_int8(&model, &mut arena, &s).unwrap();
            let n = want.len() as f32;
            let mean = want.iter().sum::<f32>() / n;
            let std = (want.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n).sqrt();
            let err = head
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .sum::<f32>()
                / n;
            assert!(
                std > 0.05 && err < 0.25 * std,
                "int8 error {err} vs float std {std}"
            );
        }
    }
}
