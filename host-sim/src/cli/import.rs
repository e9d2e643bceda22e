//! `yopo import`: an upstream YOPO-MINCO checkpoint (PyTorch `.pth`/`.pt` or safetensors with
//! upstream names) to our float weights; `--fixture` writes such a checkpoint from
//! deterministic random weights instead (layout and checks in [`crate::model::import`]).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::model::arch::{resolve, Arch};
use crate::model::calib::synthetic_samples;
use crate::model::import::{
    read_checkpoint, to_params, upstream_state_dict, write_pth, write_safetensors,
};
use crate::model::init::random_params;

/// `yopo import`.
#[derive(Args, Debug, Clone)]
pub struct ImportArgs {
    /// The upstream checkpoint: `.pth`/`.pt` (torch.save of the state dict) or safetensors.
    pub checkpoint: Option<PathBuf>,
    /// Architecture in upstream's layout.
    #[arg(long, default_value = "weights/arch/upstream-r18.json")]
    pub arch: PathBuf,
    /// Output float weights (safetensors, our names).
    #[arg(long, default_value = "out/upstream-r18.safetensors")]
    pub out: PathBuf,
    /// Top-level key of a checkpoint that nests its state dict (`state_dict`, `model`).
    #[arg(long)]
    pub key: Option<String>,
    /// Instead of importing: write an upstream-layout checkpoint of random weights here
    /// (`.pth`: the PyTorch ZIP container; anything else: safetensors).
    #[arg(long, conflicts_with = "checkpoint")]
    pub fixture: Option<PathBuf>,
    /// Seed of `--fixture`'s weights.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs `yopo import`.
pub fn run(a: ImportArgs) -> Result<()> {
    let arch = Arch::load(&resolve(&a.arch))?;
    if let Some(path) = &a.fixture {
        let params = random_params(&arch, a.seed, &synthetic_samples(0, 2))?;
        let (tensors, counters) = upstream_state_dict(&arch, &params, true)?;
        let pth = path.extension().is_some_and(|e| e == "pth" || e == "pt");
        let bytes = if pth {
            write_pth(&tensors, &counters)?
        } else {
            write_safetensors(&tensors, &counters)?
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(path, &bytes).with_context(|| format!("writing {}", path.display()))?;
        println!(
            "wrote {} ({} bytes): `{}` with random weights (seed {}) under upstream names, {} tensors and {} num_batches_tracked",
            path.display(),
            bytes.len(),
            arch.name,
            a.seed,
            tensors.len(),
            counters.len()
        );
        return Ok(());
    }
    let Some(ckpt_path) = &a.checkpoint else {
        bail!("give a checkpoint to import (or --fixture OUT to write one)");
    };
    let ckpt = read_checkpoint(ckpt_path, a.key.as_deref())?;
    let (params, report) = to_params(&arch, &ckpt)
        .with_context(|| format!("importing {} as `{}`", ckpt_path.display(), arch.name))?;
    // The float reference takes them: shapes fit the graph and batch norm folds.
    crate::model::float_ref::FloatModel::new(&arch, &params)?;
    let mut meta = std::collections::HashMap::new();
    meta.insert("yopo.arch".to_string(), arch.name.clone());
    meta.insert(
        "yopo.imported_from".to_string(),
        ckpt_path.display().to_string(),
    );
    params.save(&a.out, Some(meta))?;
    println!(
        "imported {}: {} tensors, {} values into `{}` ({} num_batches_tracked skipped) -> {}",
        ckpt_path.display(),
        report.tensors,
        report.values,
        arch.name,
        report.skipped_buffers,
        a.out.display()
    );
    println!(
        "next: yopo quantize --arch {} --weights {} (int8 blob), yopo export-onnx --arch {} --weights {}",
        a.arch.display(),
        a.out.display(),
        a.arch.display(),
        a.out.display()
    );
    Ok(())
}
