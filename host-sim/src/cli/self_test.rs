//! `yopo self-test`: check a blob's boot self-test on the host, or write its known answer.
//!
//! The firmware runs the self-test once at boot ([`yopo_core::self_test`]); this command runs the
//! same check with both kernel sets, so a blob is known good before it is flashed. `--seal`
//! writes (or refreshes) the known answer into the file; `yopo quantize` and `yopo export`
//! already write blobs with one.
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use yopo_core::blob::Model;
use yopo_core::nn::exec::Kernels;
use yopo_core::preprocess::INPUT_PIXELS;

use crate::model::quantize::seal;

/// Arguments of `yopo self-test`.
#[derive(Args, Debug)]
pub struct SelfTestArgs {
    /// The int8 weights blob.
    #[arg(default_value = "weights/compact.blob")]
    pub blob: PathBuf,
    /// Write the known answer (default seed) into the blob file, replacing one it has.
    #[arg(long)]
    pub seal: bool,
}

/// Runs `yopo self-test`.
pub fn run(a: SelfTestArgs) -> Result<()> {
    let mut bytes =
        std::fs::read(&a.blob).with_context(|| format!("reading {}", a.blob.display()))?;
    if a.seal {
        bytes = seal(bytes)?;
        std::fs::write(&a.blob, &bytes).with_context(|| format!("writing {}", a.blob.display()))?;
        println!(
            "{}: known answer written ({} bytes)",
            a.blob.display(),
            bytes.len()
        );
    }
    let model =
        Model::from_bytes(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", a.blob.display()))?;
    let Some(answer) = model.known_answer() else {
        bail!(
            "{}: the blob carries no known answer (yopo self-test --seal {} writes one)",
            a.blob.display(),
            a.blob.display()
        );
    };
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut depth = vec![0i8; INPUT_PIXELS];
    for (name, kernels) in [("reference", Kernels::Reference), ("fast", Kernels::Fast)] {
        model
            .self_test(kernels, &mut arena, &mut depth)
            .map_err(|e| anyhow::anyhow!("{}, {name} kernels: {e}", a.blob.display()))?;
    }
    println!(
        "{}: self-test passed with the reference and fast kernels (seed {:#010x}, {} head bytes)",
        a.blob.display(),
        answer.seed,
        answer.head.len()
    );
    Ok(())
}
