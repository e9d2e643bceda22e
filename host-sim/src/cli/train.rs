//! `yopo train` (and the `yopo export` that follows it).
//!
//! ```sh
//! cargo run --release -p yopo-host --features simd --bin yopo -- train --out out/train --epochs 3
//! cargo run --release -p yopo-host --features simd --bin yopo -- train --out out/train --epochs 3 --resume
//! touch out/train/STOP      # checkpoint and stop a running training cleanly
//! cargo run --release -p yopo-host --features simd --bin yopo -- export --checkpoint out/train/checkpoint \
//!     --out weights/compact.safetensors --arch-out weights/arch/compact.json \
//!     --blob weights/compact.blob --calib 64
//! ```
//!
//! `yopo export --blob` quantizes on frames of the run's own dataset (evenly spaced over all its
//! worlds, found through `<run>/run.json` and the dataset cache) and reports the int8 agreement
//! on other dataset frames; `yopo quantize --weights ... --sim` does the same on the
//! simulator-camera calibration frames of `calib`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{ensure, Context, Result};
use clap::Args;

use super::choice;
use crate::model::arch::{resolve, Arch};
use crate::model::calib::Method;
use crate::model::float_ref::{FloatModel, FloatParams};
use crate::train::calib::{calibrate_on_dataset, initial_params};
use crate::train::data::{Dataset, DatasetConfig};
use crate::train::loss::LossConfig;
use crate::train::model::Net;
use crate::train::objective::CostObjective;
use crate::train::qat::FakeQuant;
use crate::train::trainer::{self, TrainConfig, TrainOutcome};
use crate::world::MazeKind;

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
    /// Dataset: maze kinds (comma-separated; default: the four benchmark kinds).
    #[arg(long, value_delimiter = ',', value_parser = choice::<MazeKind>(&MazeKind::NAMES))]
    pub kinds: Vec<MazeKind>,
    /// Collision margin (m): trajectories passing nearer than this to an obstacle count as
    /// colliding in the costs and the ranking (`CostConfig::collision_margin`; upstream 0, the
    /// drone a point). Give it again with `--resume`.
    #[arg(long, default_value_t = 0.0)]
    pub collision_margin: f32,
    /// Dataset: skip the geodesic goal fields (Euclidean goal cost everywhere).
    #[arg(long)]
    pub no_fmm: bool,
    /// Dataset cache file (default `$CARGO_TARGET_DIR/yopo-data/<fingerprint>.bin`).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Device: `cpu` (burn's pure-Rust backend, always built), `wgpu[:N]` (a GPU through
    /// wgpu: Vulkan, Metal, DX12; needs `--features wgpu`) or `cuda[:N]` (NVIDIA; needs
    /// `--features cuda`). N: the GPU's index.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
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

/// Runs `yopo train`: returns the run's outcome.
pub fn train(a: &TrainArgs) -> Result<TrainOutcome> {
    ensure!(
        (0.0..=1.0).contains(&a.collision_margin),
        "--collision-margin {} m: give 0 to 1 m",
        a.collision_margin
    );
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
    let mut loss = LossConfig::default();
    loss.cost.collision_margin = a.collision_margin;
    let device = crate::train::device::parse(&a.device)?.autodiff();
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
pub fn run(a: TrainArgs) -> Result<()> {
    if !cfg!(feature = "simd") {
        eprintln!(
            "note: built without `--features simd`: burn-flex's SIMD CPU kernels are off (training steps about 1.5x slower)"
        );
    }
    train(&a).map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::export::{export_with, ExportArgs};
    use crate::train::calib::calib_samples;
    use crate::train::trainer::load_net;
    use yopo_core::blob::Model;

    /// Mean absolute int8 error of `head` against `want`, and the standard deviation of `want`.
    fn error_and_spread(head: &[f32], want: &[f32]) -> (f32, f32) {
        let n = want.len() as f32;
        let mean = want.iter().sum::<f32>() / n;
        let std = (want.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n).sqrt();
        let err = head
            .iter()
            .zip(want)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
            / n;
        (err, std)
    }

    #[test]
    fn a_collision_margin_outside_0_to_1_m_is_refused_before_any_work() {
        use clap::Parser;
        let train_args = |margin: &str| {
            let margin = format!("--collision-margin={margin}");
            match crate::cli::Cli::parse_from(["yopo", "train", &margin, "--arch", "/nonexistent"])
                .command
            {
                crate::cli::Command::Train(a) => a,
                _ => unreachable!("parsed `yopo train`"),
            }
        };
        for m in ["1.5", "-0.1", "NaN"] {
            let e = train(&train_args(m)).unwrap_err().to_string();
            assert!(e.contains("--collision-margin"), "{m}: {e}");
        }
        let e = format!("{:#}", train(&train_args("0.3")).unwrap_err());
        assert!(
            e.contains("/nonexistent"),
            "a valid margin goes on to the work: {e}"
        );
    }

    /// CI-sized end to end: data -> loss -> step -> checkpoint -> resume -> export -> quantize.
    #[test]
    fn smoke_data_loss_step_checkpoint_resume_export_quantize() {
        let dir = std::env::temp_dir().join(format!("yopo-smoke-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let data = Dataset::tiny(3);
        assert_eq!(data.samples().len(), 8);
        let arch = crate::model::arch::builder::compact();
        let loss = LossConfig::default();
        let device = crate::train::device::parse("cpu").unwrap().autodiff();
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
        let (head, _) = crate::model::quantize::run_int8(&model, &mut arena, &s[0]).unwrap();
        let want = float.forward(&s[0].depth, &s[0].obs).unwrap();
        let (err, std) = error_and_spread(&head, &want);
        assert!(err < 0.5 * std, "int8 head error {err} vs float std {std}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The shipped trained model (`weights/compact.{safetensors,blob}`): the float weights load
    /// into the float reference, the blob validates, and int8 follows float on held-out frames.
    #[test]
    fn shipped_trained_weights_load_and_agree() {
        let st = crate::model::arch::repo_path("weights/compact.safetensors");
        let blob_path = crate::model::arch::repo_path("weights/compact.blob");
        if !st.exists() && !blob_path.exists() {
            eprintln!("no trained weights shipped yet");
            return;
        }
        let arch = Arch::load(&crate::model::arch::repo_path("weights/arch/compact.json")).unwrap();
        let float = FloatModel::load(&arch, &st).unwrap();
        let blob = std::fs::read(&blob_path).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        let mut arena = vec![0u8; model.arena_bytes()];
        for s in crate::model::calib::sim_samples(2_000_000, 2) {
            let want = float.forward(&s.depth, &s.obs).unwrap();
            let (head, _) = crate::model::quantize::run_int8(&model, &mut arena, &s).unwrap();
            let (err, std) = error_and_spread(&head, &want);
            assert!(
                std > 0.05 && err < 0.25 * std,
                "int8 error {err} vs float std {std}"
            );
        }
    }
}
