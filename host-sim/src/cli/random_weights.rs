//! `yopo random-weights`: deterministic random float weights (safetensors) for an
//! architecture, batch-norm statistics measured on synthetic frames.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::model::arch::Arch;
use crate::model::calib::synthetic_samples;
use crate::model::init::random_params;

/// `yopo random-weights`.
#[derive(Args, Debug)]
pub struct RandomWeightsArgs {
    /// Architecture file.
    #[arg(long, default_value = "weights/arch/compact.json")]
    pub arch: PathBuf,
    /// RNG seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Synthetic frames used to set the batch-norm statistics.
    #[arg(long, default_value_t = 8)]
    pub frames: usize,
    /// Output safetensors file (default `weights/random/<arch name>.safetensors`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs `yopo random-weights`.
pub fn run(args: RandomWeightsArgs) -> Result<()> {
    let arch = Arch::load(&crate::model::arch::resolve(&args.arch))?;
    let samples = synthetic_samples(0, args.frames);
    let params = random_params(&arch, args.seed, &samples)?;
    let out = args.out.unwrap_or_else(|| {
        crate::model::arch::repo_path(&format!("weights/random/{}.safetensors", arch.name))
    });
    let meta = [
        ("arch".to_string(), arch.name.clone()),
        ("seed".to_string(), args.seed.to_string()),
        (
            "init".to_string(),
            format!("he-normal, bn stats on {} synthetic frames", args.frames),
        ),
    ]
    .into_iter()
    .collect();
    params.save(&out, Some(meta))?;
    println!("wrote {} ({} tensors)", out.display(), params.tensors.len());
    Ok(())
}
