//! `yopo import`: an upstream YOPO-MINCO checkpoint (PyTorch `.pth`/`.pt`, safetensors with
//! upstream names, or an ONNX export of the network) to our float weights; `--fixture` writes such a checkpoint from
//! deterministic random weights instead (layout and checks in [`crate::model::import`]).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::model::arch::{resolve, Arch};
use crate::model::calib::synthetic_samples;
use crate::model::import::{
    read_checkpoint, read_onnx, to_params, upstream_state_dict, write_pth, write_safetensors,
};
use crate::model::init::random_params;

/// `yopo import`.
#[derive(Args, Debug, Clone)]
pub struct ImportArgs {
    /// The upstream checkpoint: `.pth`/`.pt` (torch.save of the state dict), safetensors, or
    /// `.onnx` (the network exported, batch norm kept or folded).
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
    let onnx = ckpt_path.extension().is_some_and(|e| e == "onnx");
    let (arch, params, report) = if onnx {
        let bytes =
            std::fs::read(ckpt_path).with_context(|| format!("reading {}", ckpt_path.display()))?;
        read_onnx(&bytes, &arch)
            .with_context(|| format!("importing {} as `{}`", ckpt_path.display(), arch.name))?
    } else {
        let ckpt = read_checkpoint(ckpt_path, a.key.as_deref())?;
        let (params, report) = to_params(&arch, &ckpt)
            .with_context(|| format!("importing {} as `{}`", ckpt_path.display(), arch.name))?;
        (arch, params, report)
    };
    let folded = arch.convs().filter(|c| !c.bn).count();
    let mut arch_path = a.arch.clone();
    if onnx && arch.name.ends_with("-folded") {
        // Batch norm folded in the graph: the weights belong to the folded architecture.
        arch_path = a.out.with_extension("arch.json");
        if let Some(dir) = arch_path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(&arch_path, arch.to_json())
            .with_context(|| format!("writing {}", arch_path.display()))?;
        println!(
            "the graph has batch norm folded into its convolutions: {folded} convolutions without batch norm, architecture written to {}",
            arch_path.display()
        );
    }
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
        arch_path.display(),
        a.out.display(),
        arch_path.display(),
        a.out.display()
    );
    Ok(())
}
