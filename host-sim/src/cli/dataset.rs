//! `yopo dataset`: generate (or load from its cache) the training dataset and say how fast it
//! was made.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args;

use super::choice;
use crate::train::data::{Dataset, DatasetConfig};
use crate::world::MazeKind;

/// `yopo dataset`: generate (or load from the cache) a training set and print its speed.
#[derive(Args, Debug)]
pub struct DatasetArgs {
    /// Master seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of worlds (kinds cycled).
    #[arg(long, default_value_t = 8)]
    pub worlds: usize,
    /// Samples per world.
    #[arg(long, default_value_t = 2500)]
    pub samples_per_world: usize,
    /// Maze kinds (comma-separated; default: the four benchmark kinds).
    #[arg(long, value_delimiter = ',', value_parser = choice::<MazeKind>(&MazeKind::NAMES))]
    pub kinds: Vec<MazeKind>,
    /// Output file (default `target/yopo-data/<fingerprint>.bin`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Regenerate even if the file exists.
    #[arg(long)]
    pub force: bool,
    /// Skip the goal cost-to-go fields.
    #[arg(long)]
    pub no_fmm: bool,
    /// Fraction of goals nearer than the 10 m goal length, uniform in distance (upstream 0.1).
    #[arg(long, default_value_t = 0.1)]
    pub near_goal_fraction: f32,
}

/// Runs `yopo dataset`.
pub fn run(args: DatasetArgs) -> Result<()> {
    let mut cfg = DatasetConfig::new(args.seed, args.worlds, args.samples_per_world);
    if !args.kinds.is_empty() {
        cfg.kinds = args.kinds.clone();
    }
    cfg.fmm.enabled = !args.no_fmm;
    cfg.near_goal_fraction = args.near_goal_fraction;
    let path = args
        .out
        .clone()
        .unwrap_or_else(|| Dataset::cache_path(&cfg));
    let data = if args.force {
        let d = Dataset::generate(&cfg, true)?;
        d.save(&path)?;
        d
    } else {
        let t = Instant::now();
        let d = Dataset::load_or_generate(&cfg, Some(&path), true)?;
        if d.stats().is_none() {
            println!(
                "loaded {} in {:.2} s",
                path.display(),
                t.elapsed().as_secs_f64()
            );
        }
        d
    };
    if let Some(s) = data.stats() {
        println!("{s}");
        println!("threads: {}", rayon::current_num_threads());
    }
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    println!(
        "{}: {} worlds, {} samples, {:.1} MB",
        path.display(),
        data.worlds().len(),
        data.samples().len(),
        bytes as f64 / 1e6
    );
    Ok(())
}
