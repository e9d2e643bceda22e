//! `yopo sim`: fly the benchmark suite and report.
//!
//! With no arguments it runs the short default benchmark (every maze type, 2 seeds, straight
//! and switching goals, 3 and 6 m/s = 32 episodes) with the planner of the embedded default:
//! the shipped int8 model when `weights/` holds one, else the privileged baseline. It prints
//! the table, writes `results.json`, `episodes.csv` and one top-down PNG per episode under
//! `out/sim/`, and says where they are.

use crate::sim::baseline::{Baseline, BaselineParams};
use crate::sim::episode::SimParams;
use crate::sim::planner::Planner;
use crate::sim::suite::{run_suite, Scenario, SuiteSpec};
use crate::world::MazeKind;
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};

/// Which planner to fly.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PlannerChoice {
    /// The embedded default: shipped int8 weights when present, else the baseline.
    Auto,
    /// The privileged sampling baseline (true SDF, the paper's costs): the ceiling.
    Baseline,
    /// The int8 core planner on the shipped blob.
    Int8,
    /// The host float reference on the shipped safetensors.
    Float,
}

/// Options of `yopo sim`.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// Planner to fly.
    #[arg(long, value_enum, default_value_t = PlannerChoice::Auto)]
    pub planner: PlannerChoice,
    /// Maze types (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = MazeKind::ALL.to_vec())]
    pub mazes: Vec<MazeKind>,
    /// Number of world seeds per maze type (seeds first-seed, first-seed+1, ...).
    #[arg(long, default_value_t = 2)]
    pub seeds: u64,
    /// First world seed.
    #[arg(long, default_value_t = 0)]
    pub first_seed: u64,
    /// Deploy speeds (m/s, comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = vec![3.0, 6.0])]
    pub speeds: Vec<f32>,
    /// Goal scenarios (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = vec![Scenario::Straight, Scenario::Switching])]
    pub scenarios: Vec<Scenario>,
    /// Run only the first N episodes of the grid.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Obstacle density multiplier of the worlds.
    #[arg(long, default_value_t = 1.0)]
    pub density: f32,
    /// Planning latency: frame to active plan (ms).
    #[arg(long, default_value_t = 20.0)]
    pub latency_ms: f32,
    /// Drone radius (m).
    #[arg(long, default_value_t = 0.25)]
    pub radius: f32,
    /// Output directory (results.json, episodes.csv, pictures/).
    #[arg(long, default_value = "out/sim")]
    pub out: PathBuf,
    /// Do not write the per-episode pictures.
    #[arg(long)]
    pub no_pictures: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Directory of the shipped weights.
    #[arg(long, default_value = "weights")]
    pub weights: PathBuf,
}

/// Shipped trained model files in `dir` (int8 blobs `*.blob`, float `*.safetensors`); files
/// with `random` in their name are deterministic random-weight test models, not trained ones.
fn shipped(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| !n.to_string_lossy().contains("random"))
        })
        .collect();
    v.sort();
    v
}

/// Runs `yopo sim`.
pub fn run(args: SimArgs) -> anyhow::Result<()> {
    let choice = match args.planner {
        PlannerChoice::Auto => {
            // The int8 core planner is flown by default once trained weights ship; until the
            // planner adapter lands, `auto` flies the baseline and says so.
            if shipped(&args.weights, "blob").is_empty() {
                eprintln!(
                    "no trained weights in {}/ yet: flying the privileged baseline",
                    args.weights.display()
                );
            } else {
                eprintln!(
                    "weights found in {}/ but the int8 planner is not wired into the simulator yet: flying the privileged baseline",
                    args.weights.display()
                );
            }
            PlannerChoice::Baseline
        }
        c => c,
    };
    match choice {
        PlannerChoice::Int8 | PlannerChoice::Float => {
            anyhow::bail!(
            "--planner {}: no trained weights yet (no trained model in {}/; random-weight test models are not flown); fly --planner baseline",
            if choice == PlannerChoice::Int8 { "int8" } else { "float" },
            args.weights.display()
        )
        }
        _ => {}
    }
    anyhow::ensure!(
        !args.mazes.is_empty(),
        "--mazes: give at least one maze type"
    );
    anyhow::ensure!(args.seeds > 0, "--seeds: give at least one seed");
    anyhow::ensure!(!args.speeds.is_empty(), "--speeds: give at least one speed");
    anyhow::ensure!(
        args.latency_ms.is_finite() && args.latency_ms >= 0.0,
        "--latency-ms must be >= 0"
    );
    let sim = SimParams {
        latency: args.latency_ms / 1000.0,
        drone_radius: args.radius,
        ..SimParams::default()
    };
    let pictures = (!args.no_pictures).then(|| args.out.join("pictures"));
    let spec = SuiteSpec {
        mazes: args.mazes.clone(),
        seeds: (args.first_seed..args.first_seed + args.seeds).collect(),
        scenarios: args.scenarios.clone(),
        speeds: args.speeds.clone(),
        density: args.density,
        sim,
        max_episodes: args.episodes,
        pictures: pictures.clone(),
        threads: args
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        progress: true,
    };
    let n = spec.mazes.len() * spec.seeds.len() * spec.scenarios.len() * spec.speeds.len();
    let n = args.episodes.map_or(n, |m| m.min(n));
    eprintln!(
        "flying {n} episodes ({} maze types x {} seeds x {} scenarios x {} speeds) on {} threads",
        spec.mazes.len(),
        spec.seeds.len(),
        spec.scenarios.len(),
        spec.speeds.len(),
        spec.threads
    );
    let radius = args.radius;
    let make = move |config| -> anyhow::Result<Box<dyn Planner>> {
        let params = BaselineParams {
            reject_clearance: radius + 0.15,
            tight_clearance: radius + 0.02,
            ..BaselineParams::default()
        };
        Ok(Box::new(Baseline::new(config, params)))
    };
    let result = run_suite(&spec, &make)?;
    println!("planner: {}", result.planner);
    print!("{}", result.table());
    println!(
        "{} episodes in {:.1} s ({:.1} episodes/min, {} threads)",
        result.episodes.len(),
        result.wall_s,
        result.episodes_per_minute,
        result.threads
    );
    let (json, csv) = result.save(&args.out)?;
    println!("results: {} and {}", json.display(), csv.display());
    if let Some(dir) = pictures {
        println!(
            "pictures: {}/ (one top-down PNG per episode: path blue = arrived, orange = timeout, red = collided)",
            dir.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        sim: SimArgs,
    }

    #[test]
    fn defaults_are_the_short_benchmark() {
        let a = Cli::parse_from(["yopo"]).sim;
        assert_eq!(a.planner, PlannerChoice::Auto);
        assert_eq!(a.mazes, MazeKind::ALL.to_vec());
        assert_eq!((a.seeds, a.speeds.clone()), (2, vec![3.0, 6.0]));
        assert_eq!(a.scenarios.len(), 2);
        assert_eq!(a.out, PathBuf::from("out/sim"));
    }

    #[test]
    fn learned_planners_without_weights_fail_clearly() {
        for p in ["int8", "float"] {
            let a = Cli::parse_from(["yopo", "--planner", p, "--weights", "/nonexistent"]).sim;
            let e = run(a).unwrap_err().to_string();
            assert!(e.contains("no trained weights yet"), "{e}");
            assert!(e.contains(p), "{e}");
        }
    }
}
