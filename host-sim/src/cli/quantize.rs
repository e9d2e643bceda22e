//! `yopo quantize`: post-training quantization of float weights (or deterministic random ones)
//! into an int8 blob, with the per-tensor SQNR and float vs int8 agreement on held-out frames.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use yopo_core::blob::Model;

use super::choice;
use crate::model::arch::Arch;
use crate::model::calib::{synthetic_samples, Method, HELD_OUT};
use crate::model::float_ref::{FloatModel, FloatParams};
use crate::model::quantize::{calibrate, evaluate, quantize};

/// `yopo quantize`.
#[derive(Args, Debug)]
pub struct QuantizeArgs {
    /// Architecture file.
    #[arg(long, default_value = "weights/arch/compact.json")]
    pub arch: PathBuf,
    /// Float weights (safetensors). Default: deterministic random weights (`--seed`).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Seed of the random weights when `--weights` is not given.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Calibration frames: how many (synthetic, or the first of `--calib-dir`).
    #[arg(long, default_value_t = 32)]
    pub calib: usize,
    /// Calibrate and evaluate on frames rendered by the simulator camera in generated worlds
    /// instead of the analytic synthetic scenes.
    #[arg(long)]
    pub sim: bool,
    /// Directory of depth PNGs (8/16-bit grayscale, value = depth / 20 m) to calibrate on
    /// instead of synthetic frames.
    #[arg(long)]
    pub calib_dir: Option<PathBuf>,
    /// Range estimator.
    #[arg(long, default_value_t = Method::Minmax, value_parser = choice::<Method>(&Method::NAMES))]
    pub method: Method,
    /// Tail percentage clipped on each side by `--method percentile`.
    #[arg(long, default_value_t = 0.01)]
    pub percentile: f32,
    /// Held-out frames for the report: synthetic (simulator with `--sim`), disjoint from the
    /// calibration frames.
    #[arg(long, default_value_t = 16)]
    pub eval: usize,
    /// Output blob (default `weights/<arch name>-random.blob` or `weights/<weights stem>.blob`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Do not print the per-tensor table.
    #[arg(long)]
    pub summary: bool,
}

/// Runs `yopo quantize`.
pub fn run(args: QuantizeArgs) -> Result<()> {
    let arch = Arch::load(&crate::model::arch::resolve(&args.arch))?;
    let (params, stem) = match &args.weights {
        Some(w) => (
            FloatParams::load(&crate::model::arch::resolve(w))?,
            w.file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default(),
        ),
        None => {
            println!(
                "weights: deterministic random (seed {}), BN statistics on 8 synthetic frames",
                args.seed
            );
            (
                crate::model::init::random_params(&arch, args.seed, &synthetic_samples(0, 8))?,
                format!("{}-random", arch.name),
            )
        }
    };
    let float = FloatModel::new(&arch, &params)?;
    let calib = match &args.calib_dir {
        Some(d) => {
            crate::model::calib::samples_from_dir(&crate::model::arch::resolve(d), args.calib)?
        }
        None if args.sim => crate::model::calib::sim_samples(0, args.calib),
        None => synthetic_samples(0, args.calib),
    };
    let t0 = std::time::Instant::now();
    let cal = calibrate(&float, &calib, args.method, args.percentile, true)?;
    let q = quantize(&float, &cal)?;
    let model = Model::from_bytes(&q.blob).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    println!(
        "{}: {} calibration frames ({:?}, {}), blob {} bytes, arena {} bytes ({:.1} KiB), {:.2} M MACs, {:.1} s",
        arch.name,
        calib.len(),
        args.method,
        args.calib_dir.as_ref().map_or(
            if args.sim { "simulator camera".to_string() } else { "synthetic".to_string() },
            |d| d.display().to_string()
        ),
        q.blob.len(),
        model.arena_bytes(),
        model.arena_bytes() as f64 / 1024.0,
        model.macs() as f64 / 1e6,
        t0.elapsed().as_secs_f64()
    );
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::model::arch::repo_path(&format!("weights/{stem}.blob")));
    if let Some(d) = out.parent() {
        std::fs::create_dir_all(d)?;
    }
    std::fs::write(&out, &q.blob).with_context(|| format!("writing {}", out.display()))?;
    println!("wrote {}", out.display());
    let held = if args.sim {
        crate::model::calib::sim_samples(HELD_OUT, args.eval)
    } else {
        synthetic_samples(HELD_OUT, args.eval)
    };
    let report = evaluate(&float, &q, &held, true)?;
    report.print(!args.summary);
    Ok(())
}
