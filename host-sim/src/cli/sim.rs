//! `yopo sim`: fly the benchmark suite and report.
//!
//! With no arguments it runs the short default benchmark (every maze type, 2 seeds, straight
//! and switching goals, 3 and 6 m/s = 32 episodes) with the planner of the embedded default:
//! the shipped int8 model when `weights/` holds one, else the privileged baseline. It prints
//! the table, writes `results.json`, `episodes.csv` and one top-down PNG per episode under
//! `out/sim/`, and says where they are.
//!
//! The learned planners fly through the same [`Planner`] interface ([`crate::planners`]):
//! `--planner int8 --blob PATH`, `--planner float --weights PATH [--arch PATH]`, or both from
//! deterministic untrained weights with `--random-weights SEED` (the pipeline, timing and the
//! float vs int8 agreement are real; the flying is not). `--planner int8,float,baseline` flies
//! the same episodes with each planner in turn.

use crate::arch::{resolve, Arch};
use crate::float_ref::FloatModel;
use crate::planners::{load_blob, random_models, FloatPlanner, Int8Planner};
use crate::sim::baseline::{Baseline, BaselineParams};
use crate::sim::episode::SimParams;
use crate::sim::planner::Planner;
use crate::sim::suite::{run_suite, Scenario, SuiteResult, SuiteSpec};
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
    /// The int8 core planner (`--blob`, `--random-weights` or the shipped blob).
    Int8,
    /// The host float reference (`--weights`, `--random-weights` or the shipped safetensors).
    Float,
}

impl PlannerChoice {
    fn name(self) -> &'static str {
        match self {
            PlannerChoice::Auto => "auto",
            PlannerChoice::Baseline => "baseline",
            PlannerChoice::Int8 => "int8",
            PlannerChoice::Float => "float",
        }
    }
}

/// Options of `yopo sim`.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// Planner(s) to fly (comma-separated: the same episodes are flown by each in turn).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = vec![PlannerChoice::Auto])]
    pub planner: Vec<PlannerChoice>,
    /// int8 model blob (from `yopo quantize`) for `--planner int8`.
    #[arg(long)]
    pub blob: Option<PathBuf>,
    /// Float weights (safetensors) of `--arch` for `--planner float`.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Architecture of `--weights` / `--random-weights` / the shipped safetensors.
    #[arg(long, default_value = "weights/arch/compact.json")]
    pub arch: PathBuf,
    /// Fly int8 and float on deterministic random (UNTRAINED) weights of `--arch` with this
    /// seed (as `yopo replay --random-weights`): exercises the pipeline, not a flying model.
    #[arg(long, value_name = "SEED", conflicts_with_all = ["blob", "weights"])]
    pub random_weights: Option<u64>,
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
    /// Directory of the shipped weights (trained models are found here).
    #[arg(long, default_value = "weights")]
    pub weights_dir: PathBuf,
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

/// The models the learned planners fly, and where they came from.
#[derive(Default)]
struct Models {
    blob: Option<(Vec<u8>, String)>,
    float: Option<(FloatModel, String)>,
}

impl Models {
    /// Loads what `choices` need: `--random-weights` first, then the given files, then the
    /// shipped trained models in `--weights-dir`.
    fn load(args: &SimArgs, choices: &[PlannerChoice]) -> anyhow::Result<Models> {
        let (need_int8, need_float) = (
            choices.contains(&PlannerChoice::Int8),
            choices.contains(&PlannerChoice::Float),
        );
        let mut m = Models::default();
        if !(need_int8 || need_float) {
            return Ok(m);
        }
        if let Some(seed) = args.random_weights {
            let arch = Arch::load(&resolve(&args.arch))?;
            let (blob, float) = random_models(&arch, seed)?;
            let what = format!(
                "UNTRAINED random weights (seed {seed}) of {}: the plans exercise the pipeline, not a flying model",
                arch.name
            );
            m.blob = need_int8.then(|| (blob, what.clone()));
            m.float = need_float.then_some((float, what));
            return Ok(m);
        }
        let no_weights = |p: &str, opt: &str| {
            anyhow::anyhow!(
                "--planner {p}: no trained weights yet (no trained model in {}/; random-weight test models are not flown): give {opt} PATH, or --random-weights SEED for an untrained model, or fly --planner baseline",
                args.weights_dir.display()
            )
        };
        if need_int8 {
            let path = match &args.blob {
                Some(b) => resolve(b),
                None => shipped(&args.weights_dir, "blob")
                    .into_iter()
                    .next()
                    .ok_or_else(|| no_weights("int8", "--blob"))?,
            };
            m.blob = Some((load_blob(&path)?, path.display().to_string()));
        }
        if need_float {
            let path = match &args.weights {
                Some(w) => resolve(w),
                None => shipped(&args.weights_dir, "safetensors")
                    .into_iter()
                    .next()
                    .ok_or_else(|| no_weights("float", "--weights"))?,
            };
            let arch = Arch::load(&resolve(&args.arch))?;
            m.float = Some((FloatModel::load(&arch, &path)?, path.display().to_string()));
        }
        Ok(m)
    }
}

/// Runs `yopo sim`.
pub fn run(args: SimArgs) -> anyhow::Result<()> {
    let mut choices: Vec<PlannerChoice> = Vec::new();
    for &c in &args.planner {
        let c = match c {
            // The int8 core planner flies by default once trained weights ship.
            PlannerChoice::Auto => {
                if shipped(&args.weights_dir, "blob").is_empty() {
                    eprintln!(
                        "no trained weights in {}/ yet: flying the privileged baseline",
                        args.weights_dir.display()
                    );
                    PlannerChoice::Baseline
                } else {
                    PlannerChoice::Int8
                }
            }
            c => c,
        };
        if !choices.contains(&c) {
            choices.push(c);
        }
    }
    anyhow::ensure!(!choices.is_empty(), "--planner: give at least one planner");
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
    let models = Models::load(&args, &choices)?;
    let sim = SimParams {
        latency: args.latency_ms / 1000.0,
        drone_radius: args.radius,
        ..SimParams::default()
    };
    let several = choices.len() > 1;
    let mut spec = SuiteSpec {
        mazes: args.mazes.clone(),
        seeds: (args.first_seed..args.first_seed + args.seeds).collect(),
        scenarios: args.scenarios.clone(),
        speeds: args.speeds.clone(),
        density: args.density,
        sim,
        max_episodes: args.episodes,
        pictures: None,
        threads: args
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        progress: true,
    };
    let n = spec.mazes.len() * spec.seeds.len() * spec.scenarios.len() * spec.speeds.len();
    let n = args.episodes.map_or(n, |m| m.min(n));
    let mut results: Vec<(PlannerChoice, SuiteResult)> = Vec::new();
    for &choice in &choices {
        // One planner: out/sim/ as before; several: out/sim/<planner>/ each.
        let out = if several {
            args.out.join(choice.name())
        } else {
            args.out.clone()
        };
        spec.pictures = (!args.no_pictures).then(|| out.join("pictures"));
        let weights = match choice {
            PlannerChoice::Int8 => models.blob.as_ref().map(|b| b.1.as_str()),
            PlannerChoice::Float => models.float.as_ref().map(|f| f.1.as_str()),
            _ => None,
        };
        eprintln!(
            "flying {n} episodes ({} maze types x {} seeds x {} scenarios x {} speeds) with the {} planner{} on {} threads",
            spec.mazes.len(),
            spec.seeds.len(),
            spec.scenarios.len(),
            spec.speeds.len(),
            choice.name(),
            weights.map(|w| format!(" ({w})")).unwrap_or_default(),
            spec.threads
        );
        let mut result = fly_suite(&spec, choice, &models, args.radius)?;
        if let Some(w) = weights {
            result.planner = format!("{} [{w}]", result.planner);
        }
        println!("planner: {}", result.planner);
        print!("{}", result.table());
        println!(
            "{} episodes in {:.1} s ({:.1} episodes/min, {} threads)",
            result.episodes.len(),
            result.wall_s,
            result.episodes_per_minute,
            result.threads
        );
        let (json, csv) = result.save(&out)?;
        println!("results: {} and {}", json.display(), csv.display());
        if let Some(dir) = &spec.pictures {
            println!(
                "pictures: {}/ (one top-down PNG per episode: path blue = arrived, orange = timeout, red = collided)",
                dir.display()
            );
        }
        results.push((choice, result));
    }
    if several {
        println!("{}", comparison(&results));
    }
    Ok(())
}

/// Flies the suite with one planner.
fn fly_suite(
    spec: &SuiteSpec,
    choice: PlannerChoice,
    models: &Models,
    radius: f32,
) -> anyhow::Result<SuiteResult> {
    let blob = models.blob.as_ref().map(|b| b.0.as_slice());
    let float = models.float.as_ref().map(|f| &f.0);
    let make = move |config| -> anyhow::Result<Box<dyn Planner + '_>> {
        Ok(match choice {
            PlannerChoice::Int8 => Box::new(Int8Planner::new(
                blob.ok_or_else(|| anyhow::anyhow!("int8 planner without a blob"))?,
                config,
            )?),
            PlannerChoice::Float => Box::new(FloatPlanner::new(
                float.ok_or_else(|| anyhow::anyhow!("float planner without weights"))?,
                config,
            )),
            _ => {
                let params = BaselineParams {
                    reject_clearance: radius + 0.15,
                    tight_clearance: radius + 0.02,
                    ..BaselineParams::default()
                };
                Box::new(Baseline::new(config, params))
            }
        })
    };
    run_suite(spec, &make)
}

/// One line per planner over the same episodes, and how often int8 and float ended alike.
fn comparison(results: &[(PlannerChoice, SuiteResult)]) -> String {
    let mut s = String::from("same episodes, per planner:\n");
    for (c, r) in results {
        let ok = r.episodes.iter().filter(|e| e.metrics.success()).count();
        let us = r
            .episodes
            .iter()
            .map(|e| e.metrics.planner_us_mean)
            .sum::<f32>()
            / r.episodes.len().max(1) as f32;
        s.push_str(&format!(
            "  {:<8} {ok}/{} arrived, planner {us:.0} us/frame mean, {:.1} episodes/min\n",
            c.name(),
            r.episodes.len(),
            r.episodes_per_minute
        ));
    }
    let get = |want| results.iter().find(|(c, _)| *c == want).map(|(_, r)| r);
    if let (Some(a), Some(b)) = (get(PlannerChoice::Int8), get(PlannerChoice::Float)) {
        let same = a
            .episodes
            .iter()
            .zip(&b.episodes)
            .filter(|(x, y)| x.metrics.outcome == y.metrics.outcome)
            .count();
        let dist = a
            .episodes
            .iter()
            .zip(&b.episodes)
            .map(|(x, y)| {
                let (p, q) = (x.metrics.final_position, y.metrics.final_position);
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
            })
            .fold(0.0f32, f32::max);
        s.push_str(&format!(
            "float vs int8: same outcome in {same}/{} episodes; final positions at most {dist:.2} m apart (closed loop: small differences grow)",
            a.episodes.len()
        ));
    }
    s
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
        assert_eq!(a.planner, vec![PlannerChoice::Auto]);
        assert_eq!(a.mazes, MazeKind::ALL.to_vec());
        assert_eq!((a.seeds, a.speeds.clone()), (2, vec![3.0, 6.0]));
        assert_eq!(a.scenarios.len(), 2);
        assert_eq!(a.out, PathBuf::from("out/sim"));
    }

    #[test]
    fn learned_planners_without_weights_fail_clearly() {
        for p in ["int8", "float"] {
            let a = Cli::parse_from(["yopo", "--planner", p, "--weights-dir", "/nonexistent"]).sim;
            let e = run(a).unwrap_err().to_string();
            assert!(e.contains("no trained weights yet"), "{e}");
            assert!(e.contains(p), "{e}");
        }
    }
}
