//! The network measured on dataset frames: calibration ranges and the int8 blob of a trained
//! network (the frames `yopo export --blob` quantizes on), and the batch-norm statistics of
//! fresh weights.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use yopo_core::config::PlannerConfig;

use crate::model::arch::Arch;
use crate::model::calib::Method;
use crate::model::float_ref::{FloatModel, FloatParams};
use crate::train::data::{Dataset, DatasetConfig};
use crate::train::env::Sample;
use crate::train::loss::LossConfig;
use crate::train::model::sample_obs;
use crate::train::qat::FakeQuant;

/// The calibration samples (depth + observation map) of dataset samples `idx`.
pub fn calib_samples(
    samples: &[Sample],
    idx: &[usize],
    cfg: &PlannerConfig,
) -> Result<Vec<crate::model::calib::Sample>> {
    idx.iter()
        .map(|&i| {
            let s = &samples[i];
            Ok(crate::model::calib::Sample {
                depth: s.depth.clone(),
                obs: sample_obs(cfg, s)?,
                state: [s.vel, s.acc, s.goal],
            })
        })
        .collect()
}

/// `n` indices spread evenly over `0..len`, starting at `offset` (0 or 1/2 of the stride).
pub fn spread(len: usize, n: usize, half: bool) -> Vec<usize> {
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
) -> Result<crate::model::quantize::Calibration> {
    let cfg = LossConfig::default().planner;
    let cal = calib_samples(samples, &spread(samples.len(), n, false), &cfg)?;
    crate::model::quantize::calibrate(float, &cal, method, 0.01, false)
}

/// Quantizes `float` on `n` frames of `data` (evenly spread over its worlds), writes the blob
/// and prints the agreement on `n` other frames.
pub fn quantize_on_dataset(
    float: &FloatModel,
    data: &Dataset,
    n: usize,
    method: Method,
    grids: Option<&FakeQuant>,
    out: &Path,
) -> Result<crate::model::quantize::Report> {
    let cfg = LossConfig::default().planner;
    let samples = data.samples();
    let held = calib_samples(samples, &spread(samples.len(), n, true), &cfg)?;
    let ranges = match grids {
        Some(g) => g.to_calibration(float.arch.layers.len())?,
        None => calibrate_on_dataset(float, samples, n, method)?,
    };
    let q = crate::model::quantize::quantize(float, &ranges)?;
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
    let report = crate::model::quantize::evaluate(float, &q, &held, false)?;
    report.print(false);
    Ok(report)
}

/// The dataset a run was trained on (from `<run>/run.json`, through the cache).
pub fn run_dataset(run_dir: &Path) -> Result<Dataset> {
    let p = run_dir.join("run.json");
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?,
    )?;
    let cfg: DatasetConfig = serde_json::from_value(v["dataset"].clone())
        .with_context(|| format!("dataset configuration in {}", p.display()))?;
    let path = v["dataset_path"].as_str().map(PathBuf::from);
    Dataset::load_or_generate(&cfg, path.as_deref(), true)
}

/// Initial weights of `arch`: `init::random_params` with the batch-norm statistics measured on
/// the first dataset frames.
pub fn initial_params(
    arch: &Arch,
    seed: u64,
    samples: &[Sample],
    cfg: &PlannerConfig,
) -> Result<FloatParams> {
    let calib: Vec<crate::model::calib::Sample> = samples
        .iter()
        .take(8)
        .map(|s| {
            Ok(crate::model::calib::Sample {
                depth: s.depth.clone(),
                obs: sample_obs(cfg, s)?,
                state: [s.vel, s.acc, s.goal],
            })
        })
        .collect::<Result<_>>()?;
    crate::model::init::random_params(arch, seed, &calib)
}
