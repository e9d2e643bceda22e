//! `yopo export`: a training checkpoint to float safetensors (the float reference's keys) and
//! the architecture file, optionally quantized to an int8 blob on the run's dataset frames.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::{Context, Result};
use burn::module::Module;
use burn::tensor::Device;
use clap::Args;
use yopo_core::config::PlannerConfig;

use super::choice;
use crate::model::arch::{resolve, Arch};
use crate::model::calib::Method;
use crate::model::float_ref::FloatModel;
use crate::train::calib::{quantize_on_dataset, run_dataset};
use crate::train::data::Dataset;
use crate::train::env::Sample;
use crate::train::model::{sample_obs, Inputs};
use crate::train::qat::FakeQuant;
use crate::train::trainer::{load_net, TrainState};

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
    #[arg(long, default_value_t = Method::Minmax, value_parser = choice::<Method>(&Method::NAMES))]
    pub method: Method,
    /// Quantize `--blob` onto these grids instead of calibrating: the `fake_quant.json` of a
    /// `yopo train --qat` run, the grids the network was fine-tuned on.
    #[arg(long)]
    pub grids: Option<PathBuf>,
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
    let samples: Vec<Sample> = (0..4u64)
        .map(|i| Sample::synthetic(1_000_000 + i))
        .collect();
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

/// Runs `yopo export`.
pub fn run(a: ExportArgs) -> Result<()> {
    export(&a).map(|_| ())
}
