//! `yopo arch` (per-layer MACs / parameters / arena and the compact budgets) and
//! `yopo random-weights` (deterministic random float weights as safetensors).

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;

use crate::model::arch::{budget, builder, Arch};

/// `yopo arch`.
#[derive(Args, Debug)]
pub struct ArchArgs {
    /// Architecture file (default: every built-in one, `weights/arch/{compact,rt-wide,rt-deep,
    /// upstream-r18}.json`).
    pub file: Option<PathBuf>,
    /// Fail (exit 1) if the architecture exceeds the compact budgets.
    #[arg(long)]
    pub check: bool,
    /// Only print the totals.
    #[arg(long)]
    pub summary: bool,
    /// Regenerate the built-in architecture files into `weights/arch/`.
    #[arg(long)]
    pub write_builtin: bool,
}

/// Totals of an architecture.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Totals {
    /// MACs per frame.
    pub macs: u64,
    /// Parameters (BN folded).
    pub params: u64,
    /// Peak live int8 activation bytes (lifetime-based lower bound).
    pub live_peak: usize,
    /// The engine's arena requirement (`Model::arena_bytes`, greedy lifetime plan).
    pub arena: usize,
}

/// Computes the totals of an architecture.
pub fn totals(arch: &Arch) -> Result<Totals> {
    let costs = arch.costs()?;
    Ok(Totals {
        macs: costs.iter().map(|c| c.macs).sum(),
        params: costs.iter().map(|c| c.params).sum(),
        live_peak: arch.peak_live_bytes()?,
        arena: crate::model::quantize::engine_arena_bytes(arch)?,
    })
}

fn report(arch: &Arch, summary: bool) -> Result<Totals> {
    let t = totals(arch)?;
    println!("== {} ({} layers)", arch.name, arch.layers.len());
    if !summary {
        println!(
            "{:<16} {:<10} {:>12} {:>12} {:>10} {:>10}",
            "layer", "op", "out HxWxC", "MACs", "params", "out bytes"
        );
        for c in arch.costs()? {
            println!(
                "{:<16} {:<10} {:>12} {:>12} {:>10} {:>10}",
                c.name,
                c.op,
                format!("{}x{}x{}", c.out.h, c.out.w, c.out.c),
                c.macs,
                c.params,
                c.out.len()
            );
        }
    }
    println!(
        "total: {:.2} M MACs, {:.1} K params; activation arena {} B = {:.1} KiB \
         (engine plan; lower bound from lifetimes {:.1} KiB)",
        t.macs as f64 / 1e6,
        t.params as f64 / 1e3,
        t.arena,
        t.arena as f64 / 1024.0,
        t.live_peak as f64 / 1024.0
    );
    Ok(t)
}

/// Checks totals against the compact budgets; returns the violations.
pub fn budget_violations(t: &Totals) -> Vec<String> {
    let mut v = Vec::new();
    if t.macs > budget::MAX_MACS {
        v.push(format!("MACs {} > {}", t.macs, budget::MAX_MACS));
    }
    if t.params > budget::MAX_PARAMS {
        v.push(format!("params {} > {}", t.params, budget::MAX_PARAMS));
    }
    if t.arena > budget::MAX_ARENA {
        v.push(format!("arena {} B > {} B", t.arena, budget::MAX_ARENA));
    }
    v
}

/// Runs `yopo arch`.
pub fn run(args: ArchArgs) -> Result<()> {
    if args.write_builtin {
        for a in builder::builtin() {
            let path = crate::model::arch::repo_path(&format!("weights/arch/{}.json", a.name));
            std::fs::create_dir_all(path.parent().unwrap_or(&path))?;
            std::fs::write(&path, a.to_json())?;
            println!("wrote {}", path.display());
        }
    }
    let files = match args.file {
        Some(f) => vec![f],
        None => builder::builtin()
            .iter()
            .map(|a| crate::model::arch::repo_path(&format!("weights/arch/{}.json", a.name)))
            .collect(),
    };
    let mut failed = false;
    for f in files {
        let arch = Arch::load(&f)?;
        let t = report(&arch, args.summary)?;
        let v = budget_violations(&t);
        if v.is_empty() {
            println!(
                "budgets (<= {} M MACs, <= {} K params, <= {} KiB arena): PASS",
                budget::MAX_MACS / 1_000_000,
                budget::MAX_PARAMS / 1000,
                budget::MAX_ARENA / 1024
            );
        } else {
            println!("budgets: EXCEEDED: {}", v.join(", "));
            failed |= args.check;
        }
        println!();
    }
    if failed {
        bail!("architecture exceeds the compact budgets");
    }
    Ok(())
}
