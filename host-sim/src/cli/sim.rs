//! `yopo sim`: fly the benchmark suite and report.
//!
//! With no arguments it runs the short default benchmark (every maze type, 2 seeds, straight
//! and switching goals, 3 and 6 m/s = 32 episodes) with the planner of the embedded default:
//! the shipped int8 model when `weights/` holds one, else the privileged baseline. It prints
//! the table, writes `results.json`, `episodes.csv` and one top-down PNG per episode under
//! `out/sim/`, and says where they are.
//!
//! The learned planners fly through the same [`Planner`] interface ([`crate::sim::planners`]):
//! `--planner int8 --blob PATH`, `--planner float --weights PATH [--arch PATH]`, or both from
//! deterministic untrained weights with `--random-weights SEED` (the pipeline, timing and the
//! float vs int8 agreement are real; the flying is not). `--planner int8,float,baseline` flies
//! the same episodes with each planner in turn.

use super::choice;
use crate::model::arch::{resolve, Arch};
use crate::model::float_ref::FloatModel;
use crate::sim::baseline::{Baseline, BaselineParams};
use crate::sim::episode::{FcLink, SimParams};
use crate::sim::firmware::{
    self, FirmwareOptions, FirmwarePlanner, FirmwareSummary, FirmwareTally,
};
use crate::sim::planner::Planner;
use crate::sim::planners::{load_blob, random_models, FloatPlanner, Int8Planner};
use crate::sim::report::{Report, Run};
use crate::sim::sensing::Sensing;
use crate::sim::split::{check_report_seeds, check_speed_gain, ModelSeeds};
use crate::sim::suite::{run_suite, MapWorld, Route, Scenario, SuiteResult, SuiteSpec};
use crate::sim::timing::{Coprocessor, FirmwareBudget, Timing};
use crate::world::camera::Intrinsics;
use crate::world::map::MapOptions;
use crate::world::MazeKind;
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use yopo_core::config::PlannerConfig;
use yopo_core::memory::MemoryConfig;
use yopo_core::preprocess::Resample;
use yopo_core::recovery::RecoveryConfig;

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
    /// The Cortex-M7 co-processor image (`tests/firmware`, `coprocessor`) in QEMU, over its
    /// UART link, with the int8 model of `--planner int8`; the host core plans beside it and
    /// every plan must agree bit for bit. Needs `qemu-system-arm` and the
    /// `thumbv7em-none-eabihf` target.
    Firmware,
}

impl PlannerChoice {
    /// Flies a trained model (and so its deploy-speed gain).
    fn is_learned(self) -> bool {
        matches!(
            self,
            PlannerChoice::Int8 | PlannerChoice::Float | PlannerChoice::Firmware
        )
    }

    fn name(self) -> &'static str {
        match self {
            PlannerChoice::Auto => "auto",
            PlannerChoice::Baseline => "baseline",
            PlannerChoice::Int8 => "int8",
            PlannerChoice::Float => "float",
            PlannerChoice::Firmware => "firmware",
        }
    }
}

/// Options of `yopo sim`.
#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// Planner(s) to fly (comma-separated: the same episodes are flown by each in turn).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = vec![PlannerChoice::Auto])]
    pub planner: Vec<PlannerChoice>,
    /// int8 model blob (from `yopo quantize`) for `--planner int8` and `firmware`.
    #[arg(long)]
    pub blob: Option<PathBuf>,
    /// `--planner firmware`: a built `coprocessor` image (ELF) to run; default: build
    /// `tests/firmware`'s with the flown blob embedded.
    #[arg(long, value_name = "ELF")]
    pub firmware: Option<PathBuf>,
    /// `--planner firmware`: the QEMU binary.
    #[arg(long, default_value = "qemu-system-arm")]
    pub qemu: String,
    /// Float weights (safetensors) of `--arch` for `--planner float`.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// The shipped model the learned planners fly (`<weights-dir>/<model>.blob`, `.safetensors`,
    /// `arch/<model>.json`, `../timing/<model>.json`): `compact` (38.6 M MACs, a plan every
    /// third 30 Hz frame on the Cortex-M7) or `rt-wide` (the real-time network, 11.9 M MACs,
    /// every frame).
    #[arg(long, default_value = DEFAULT_MODEL)]
    pub model: String,
    /// Architecture of `--weights` / `--random-weights` (default: the `--model`'s).
    #[arg(long)]
    pub arch: Option<PathBuf>,
    /// Fly int8 and float on deterministic random (UNTRAINED) weights of `--arch` with this
    /// seed (as `yopo replay --random-weights`): exercises the pipeline, not a flying model.
    #[arg(long, value_name = "SEED", conflicts_with_all = ["blob", "weights"])]
    pub random_weights: Option<u64>,
    /// Maze types (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = MazeKind::BENCHMARK.to_vec(), value_parser = choice::<MazeKind>(&MazeKind::NAMES))]
    pub mazes: Vec<MazeKind>,
    /// Suite preset: `default` (4 maze types x 2 seeds x 2 scenarios x 2 speeds = 32 episodes)
    /// or `full` (4 x 7 seeds x 2 x 2 x densities 1, 1.5, 2 = 336 episodes). `--seeds` and
    /// `--densities` override the preset's.
    #[arg(long, default_value = "default", value_parser = ["default", "full"])]
    pub suite: String,
    /// Number of world seeds per maze type (seeds first-seed, first-seed+1, ...).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// First world seed. Reported figures fly evaluation seeds (10 000 and up), which no
    /// training run or model choice may use.
    #[arg(long, default_value_t = crate::sim::split::EVAL_SEEDS.start)]
    pub first_seed: u64,
    /// Fly tuning seeds (below 10 000) or seeds the model has seen; the result is labelled as
    /// a tuning run, not a report.
    #[arg(long)]
    pub tuning: bool,
    /// Deploy-speed gain of the learned planners: at an episode speed of `v` they are
    /// configured with `deploy_speed = gain * v` (the baseline flies `v`). Default: the model
    /// card's `speed_gain` (`weights/<model>.card.json`), else 1. For calibrating a model on
    /// tuning seeds.
    #[arg(long)]
    pub speed_gain: Option<f32>,
    /// Deploy speeds (m/s, comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = vec![3.0, 6.0])]
    pub speeds: Vec<f32>,
    /// Goal scenarios (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = vec![Scenario::Straight, Scenario::Switching], value_parser = choice::<Scenario>(&Scenario::NAMES))]
    pub scenarios: Vec<Scenario>,
    /// Run only the first N episodes of the grid.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// End every episode after this many seconds of flight at the latest (counted as a
    /// timeout unless it arrived): for smoke runs; reported figures fly the full route timeout.
    #[arg(long, value_name = "S")]
    pub max_flight_s: Option<f32>,
    /// Obstacle density multipliers of the worlds (comma-separated; 1 = nominal).
    #[arg(long, value_delimiter = ',')]
    pub densities: Option<Vec<f32>>,
    /// Timing model: `m7-480` (one plan at a time on a 480 MHz Cortex-M7, the flown model's
    /// measured firmware instructions, busy frames dropped), `custom` (the same with
    /// `--clock-mhz`, `--cpi`, `--instructions`), or `host` (every 30 Hz frame planned,
    /// `--latency-ms` to an active plan).
    #[arg(long, default_value = "m7-480", value_parser = ["m7-480", "custom", "host"])]
    pub timing: String,
    /// Co-processor clock (MHz); default 480.
    #[arg(long)]
    pub clock_mhz: Option<f64>,
    /// Co-processor cycles per instruction; default 1.0.
    #[arg(long)]
    pub cpi: Option<f64>,
    /// Instructions per plan; default: the flown architecture's firmware budget
    /// (`weights/timing/<arch>.json`).
    #[arg(long)]
    pub instructions: Option<u64>,
    /// Link baud rate to the flight controller.
    #[arg(long, default_value_t = 460_800)]
    pub baud: u32,
    /// The link to the flight controller (comma-separated, each flies the same episodes):
    /// `native` (the plan goes to the flight controller) or `mavlink` (every state and
    /// setpoint as MAVLink bytes between the co-processor's endpoint and a simulated PX4-like
    /// autopilot at `--baud`).
    #[arg(long, value_delimiter = ',', default_value = "native", value_parser = ["native", "mavlink"])]
    pub fc: Vec<String>,
    /// The dead-end recovery around the learned planners (comma-separated, each flies the same
    /// episodes): `on` (the firmware's behaviour: scan and detour when no candidate has been
    /// admitted for a while, stop on the goal within 2.5 m of it) or `off` (the bare planner,
    /// labelled `-norecovery`). The baseline always flies bare.
    #[arg(long, value_delimiter = ',', default_value = "on", value_parser = ["on", "off"])]
    pub recovery: Vec<String>,
    /// The obstacle memory of the learned planners and the image: `on` (the firmware's
    /// behaviour when the flight controller shares its pose: recent depth points kept in the
    /// estimated odometry frame veto a candidate that passes one the camera no longer sees)
    /// or `off` (the planner alone; the image gets states without a pose). The baseline always
    /// flies without.
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub memory: String,
    /// `--fc mavlink`: both ends sign their frames (MAVLink 2 signing, a simulator key).
    #[arg(long)]
    pub mavlink_signing: bool,
    /// Age of the state when its frame reaches the co-processor (ms).
    #[arg(long, default_value_t = 10.0)]
    pub state_age_ms: f32,
    /// `--timing host`: frame to active plan (ms).
    #[arg(long, default_value_t = 20.0)]
    pub latency_ms: f32,
    /// Sensing: `realistic` (D435-like depth errors, estimated state) or `ideal` (noise-free
    /// depth, true state).
    #[arg(long, default_value_t = Sensing::Realistic, value_parser = choice::<Sensing>(&Sensing::NAMES))]
    pub sensing: Sensing,
    /// Drone radius (m).
    #[arg(long, default_value_t = 0.25)]
    pub radius: f32,
    /// Depth camera the episodes render through: `upstream` (the simulator's 160 x 90, 90 deg,
    /// resized as upstream does), `d435` (a RealSense D435-like 848 x 480, 87 deg: the planners
    /// reproject it through the core's camera model) or `d435-424x240` (the same at half
    /// resolution).
    #[arg(long, default_value = "upstream", value_parser = super::parse_camera)]
    pub camera: Intrinsics,
    /// How the planners sample a `--camera` other than `upstream`: `nearest` or `min-depth`
    /// (the minimum valid depth over each network pixel's footprint: thin obstacles survive).
    #[arg(long, default_value = "nearest", value_parser = super::parse_resample)]
    pub resample: Resample,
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
    /// Fly a map from a PLY point cloud or mesh (the file's frame: z up, metres) instead of
    /// the generated mazes; `--seeds` then counts repeats with fresh sensor errors.
    #[arg(long, value_name = "MAP.ply", conflicts_with_all = ["mazes", "densities"])]
    pub world_file: Option<PathBuf>,
    /// `--world-file`: voxel edge (m); at least the point spacing of a point cloud.
    #[arg(long, default_value_t = 0.25, requires = "world_file")]
    pub voxel: f32,
    /// `--world-file`: ground height (m), or `none` when the map has its own ground.
    #[arg(long, default_value = "0", requires = "world_file")]
    pub ground: String,
    /// `--world-file`: start (x,y,z in m, map frame); default the protocol's (0,0,2).
    #[arg(long, value_parser = super::parse_vec3, requires = "world_file", allow_hyphen_values = true)]
    pub start: Option<[f32; 3]>,
    /// `--world-file`: goal (x,y,z in m); default the protocol's (20,0,2).
    #[arg(long, value_parser = super::parse_vec3, requires = "world_file", allow_hyphen_values = true)]
    pub goal: Option<[f32; 3]>,
    /// `--world-file`: the switching scenario's second goal; default the protocol's (10,15,2).
    #[arg(long, value_parser = super::parse_vec3, requires = "world_file", allow_hyphen_values = true)]
    pub switch_goal: Option<[f32; 3]>,
}

/// The map world of `--world-file`, with its route checked to start and end in free space.
fn map_world(args: &SimArgs, path: &Path) -> anyhow::Result<MapWorld> {
    let ground =
        match args.ground.as_str() {
            "none" => None,
            g => Some(g.parse::<f32>().map_err(|_| {
                anyhow::anyhow!("--ground: a height in metres or `none`, got {g:?}")
            })?),
        };
    let options = MapOptions {
        voxel: args.voxel,
        ground,
        ..MapOptions::default()
    };
    let p = Route::PROTOCOL;
    let route = Route {
        start: args.start.map_or(p.start, glam::Vec3::from_array),
        goal: args.goal.map_or(p.goal, glam::Vec3::from_array),
        switch_goal: args
            .switch_goal
            .map_or(p.switch_goal, glam::Vec3::from_array),
    };
    let world = crate::world::map::load(
        path,
        &options,
        &[route.start, route.goal, route.switch_goal],
    )?;
    let clear = args.radius + 0.25;
    for (what, q) in [
        ("--start", route.start),
        ("--goal", route.goal),
        ("--switch-goal", route.switch_goal),
    ] {
        let d = world.sdf(q);
        anyhow::ensure!(
            d >= clear,
            "{what} {q} is {d:.2} m from the map's obstacles in {} (needs {clear:.2} m of free space)",
            path.display()
        );
    }
    let name = path
        .file_stem()
        .map_or_else(|| "map".to_string(), |s| s.to_string_lossy().into_owned());
    Ok(MapWorld { name, world, route })
}

/// The model `yopo sim` flies when no `--model` is given.
pub const DEFAULT_MODEL: &str = "rt-wide";

impl SimArgs {
    /// The architecture file flown: `--arch`, else the `--model`'s.
    pub fn arch_path(&self) -> PathBuf {
        match &self.arch {
            Some(a) => resolve(a),
            None => resolve(
                &self
                    .weights_dir
                    .join("arch")
                    .join(format!("{}.json", self.model)),
            ),
        }
    }

    /// The `--model`'s shipped file with extension `ext` (`blob`, `safetensors`), if present.
    fn shipped(&self, ext: &str) -> Option<PathBuf> {
        let p = resolve(&self.weights_dir).join(format!("{}.{ext}", self.model));
        p.exists().then_some(p)
    }
}

/// The models the learned planners fly, and where they came from.
#[derive(Default)]
struct Models {
    blob: Option<(Vec<u8>, String)>,
    /// The file of `blob`, when it came from one.
    blob_path: Option<PathBuf>,
    float: Option<(FloatModel, String)>,
    /// The model cards (seen world seeds) of the loaded files, where they have one.
    cards: Vec<ModelSeeds>,
    /// The card files that the loaded weights lack.
    missing_cards: Vec<PathBuf>,
    /// Deploy-speed gain of the learned planners (`--speed-gain`, else the card's).
    speed_gain: f32,
}

impl Models {
    /// Loads what `choices` need: `--random-weights` first, then the given files, then the
    /// shipped trained models in `--weights-dir`.
    fn load(args: &SimArgs, choices: &[PlannerChoice]) -> anyhow::Result<Models> {
        let (need_int8, need_float) = (
            choices.contains(&PlannerChoice::Int8) || choices.contains(&PlannerChoice::Firmware),
            choices.contains(&PlannerChoice::Float),
        );
        let mut m = Models {
            speed_gain: 1.0,
            ..Models::default()
        };
        if !(need_int8 || need_float) {
            return Ok(m);
        }
        if let Some(seed) = args.random_weights {
            let arch = Arch::load(&args.arch_path())?;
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
                "--planner {p}: no trained weights of model `{}` in {}/ (random-weight test models are not flown): give {opt} PATH, another --model, or --random-weights SEED for an untrained model, or fly --planner baseline",
                args.model,
                args.weights_dir.display()
            )
        };
        if need_int8 {
            let path = match &args.blob {
                Some(b) => resolve(b),
                None => args.shipped("blob").ok_or_else(|| {
                    let p = if choices.contains(&PlannerChoice::Int8) {
                        "int8"
                    } else {
                        "firmware"
                    };
                    no_weights(p, "--blob")
                })?,
            };
            m.blob = Some((load_blob(&path)?, path.display().to_string()));
            m.blob_path = Some(path.clone());
            m.card(&path)?;
        }
        if need_float {
            let path = match &args.weights {
                Some(w) => resolve(w),
                None => args
                    .shipped("safetensors")
                    .ok_or_else(|| no_weights("float", "--weights"))?,
            };
            let arch = Arch::load(&args.arch_path())?;
            m.float = Some((FloatModel::load(&arch, &path)?, path.display().to_string()));
            m.card(&path)?;
        }
        m.speed_gain = match args.speed_gain {
            Some(g) => {
                check_speed_gain(g).map_err(|e| anyhow::anyhow!("--speed-gain: {e}"))?;
                g
            }
            None => m.cards.first().map_or(1.0, |c| c.speed_gain),
        };
        for card in &m.missing_cards {
            eprintln!(
                "note: no model card {}: deploy speed {} x the episode's{} and no check that the seeds flown are unseen",
                card.display(),
                m.speed_gain,
                if args.speed_gain.is_none() { " (give --speed-gain)" } else { "" }
            );
        }
        Ok(m)
    }

    fn card(&mut self, weights: &Path) -> anyhow::Result<()> {
        let p = ModelSeeds::card_path(weights);
        if p.exists() {
            self.cards.push(ModelSeeds::load(&p)?);
        } else {
            self.missing_cards.push(p);
        }
        Ok(())
    }
}

/// The timing model of `args` for the architecture flown.
fn timing(args: &SimArgs) -> anyhow::Result<Timing> {
    let t = match args.timing.as_str() {
        "host" => Timing::Host {
            latency_s: args.latency_ms / 1000.0,
        },
        name => {
            let arch = Arch::load(&args.arch_path())?;
            let file = FirmwareBudget::path(&resolve(Path::new("weights/timing")), &arch.name);
            let mut c = match (args.instructions, FirmwareBudget::load(&file)) {
                (_, Ok(b)) => Coprocessor::m7_480(&b),
                (Some(i), Err(_)) => Coprocessor::m7_480(&FirmwareBudget {
                    arch: arch.name.clone(),
                    measured_on: "given".into(),
                    preprocess: 0,
                    backbone: 0,
                    decode: 0,
                    inference_max: i,
                    inference_mean: i,
                }),
                (None, Err(e)) => {
                    return Err(e.context(format!(
                        "--timing {name}: no firmware budget for {} (give --instructions)",
                        arch.name
                    )))
                }
            };
            if name == "custom" {
                c.name = "custom";
            } else if args.clock_mhz.is_some() || args.cpi.is_some() || args.instructions.is_some()
            {
                anyhow::bail!("--clock-mhz, --cpi and --instructions need --timing custom");
            }
            c.clock_hz = args.clock_mhz.map_or(c.clock_hz, |m| m * 1e6);
            c.cpi = args.cpi.unwrap_or(c.cpi);
            c.instructions = args.instructions.unwrap_or(c.instructions);
            c.baud = args.baud;
            c.state_age_s = args.state_age_ms / 1000.0;
            Timing::Coprocessor(c)
        }
    };
    t.validate()
        .map_err(|e| e.context(format!("--timing {}", args.timing)))?;
    Ok(t)
}

/// Runs `yopo sim`.
pub fn run(args: SimArgs) -> anyhow::Result<()> {
    let mut choices: Vec<PlannerChoice> = Vec::new();
    for &c in &args.planner {
        let c = match c {
            // The shipped int8 model when there is one, else the baseline.
            PlannerChoice::Auto => {
                if args.shipped("blob").is_none() {
                    eprintln!(
                        "no trained weights of model `{}` in {}/: flying the privileged baseline",
                        args.model,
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
    let (preset_seeds, preset_densities) = match args.suite.as_str() {
        "full" => (7, vec![1.0, 1.5, 2.0]),
        _ => (2, vec![1.0]),
    };
    let n_seeds = args.seeds.unwrap_or(preset_seeds);
    let densities = args.densities.clone().unwrap_or(preset_densities);
    anyhow::ensure!(n_seeds > 0, "--seeds: give at least one seed");
    anyhow::ensure!(!args.speeds.is_empty(), "--speeds: give at least one speed");
    anyhow::ensure!(
        !densities.is_empty() && densities.iter().all(|d| d.is_finite() && *d > 0.0),
        "--densities: give positive densities"
    );
    let seeds: Vec<u64> = (args.first_seed..args.first_seed + n_seeds).collect();
    let models = Models::load(&args, &choices)?;
    for card in &models.cards {
        check_report_seeds(&seeds, Some(card), args.tuning)?;
    }
    check_report_seeds(&seeds, None, args.tuning)?;
    let timing = timing(&args)?;
    let sim = SimParams {
        timing,
        sensing: args.sensing,
        drone_radius: args.radius,
        ..SimParams::default()
    };
    let firmware = firmware_options(&args, &choices, &models)?;
    let tally = Arc::new(Mutex::new(FirmwareTally::default()));
    let several = choices.len() * args.fc.len() > 1;
    let mut spec = SuiteSpec {
        mazes: args.mazes.clone(),
        seeds,
        scenarios: args.scenarios.clone(),
        speeds: args.speeds.clone(),
        densities,
        map: args
            .world_file
            .as_deref()
            .map(|p| map_world(&args, p))
            .transpose()?,
        sim,
        camera: args.camera,
        max_episodes: args.episodes,
        max_flight_s: args.max_flight_s,
        pictures: None,
        threads: args
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        progress: true,
    };
    println!(
        "yopo sim: {} suite, world seeds {}..={}{}, timing {}, sensing {}",
        args.suite,
        spec.seeds[0],
        spec.seeds[spec.seeds.len() - 1],
        if args.tuning {
            " (TUNING RUN: not a report)"
        } else {
            " (held-out evaluation seeds)"
        },
        describe_timing(&timing),
        args.sensing
    );
    if spec.camera != Intrinsics::UPSTREAM {
        println!(
            "camera {}, reprojected by the core's camera model, {:?} sampling",
            spec.camera.core_camera(),
            args.resample
        );
    }
    if let Some(map) = &spec.map {
        println!(
            "map {} from {}: {} boxes of {} m voxels; start {}, goal {}; seeds {}..={} seed the sensor errors",
            map.name,
            args.world_file.as_deref().unwrap_or(Path::new("")).display(),
            map.world.primitives().len(),
            args.voxel,
            map.route.start,
            map.route.goal,
            spec.seeds[0],
            spec.seeds[spec.seeds.len() - 1],
        );
    }
    let (worlds, densities) = match &spec.map {
        Some(_) => (1, 1),
        None => (spec.mazes.len(), spec.densities.len()),
    };
    let n = worlds * spec.seeds.len() * spec.scenarios.len() * spec.speeds.len() * densities;
    let n = args.episodes.map_or(n, |m| m.min(n));
    let mut results: Vec<(PlannerChoice, String, SuiteResult)> = Vec::new();
    let learned = |c: PlannerChoice| matches!(c, PlannerChoice::Int8 | PlannerChoice::Float);
    let mut runs_of = Vec::new();
    for &c in &choices {
        for fc in &args.fc {
            for r in &args.recovery {
                runs_of.push((c, fc.as_str(), learned(c) && r == "on"));
            }
        }
    }
    let mut flown: Vec<(PlannerChoice, &str, bool)> = Vec::new();
    for (choice, fc, recovering) in runs_of {
        if flown.contains(&(choice, fc, recovering)) {
            continue;
        }
        flown.push((choice, fc, recovering));
        // Each run's episodes, table and pictures in out/sim/<planner>[-norecovery][-mavlink]/.
        let bare = if learned(choice) && !recovering {
            "-norecovery"
        } else {
            ""
        };
        let label = match fc {
            "mavlink" => format!("{}{bare}-mavlink", choice.name()),
            _ => format!("{}{bare}", choice.name()),
        };
        spec.sim.fc = match fc {
            "mavlink" => FcLink::Mavlink {
                baud: args.baud,
                signed: args.mavlink_signing,
            },
            _ => FcLink::Native,
        };
        let out = args.out.join(&label);
        spec.pictures = (!args.no_pictures).then(|| out.join("pictures"));
        let weights = match choice {
            PlannerChoice::Int8 | PlannerChoice::Firmware => {
                models.blob.as_ref().map(|b| b.1.as_str())
            }
            PlannerChoice::Float => models.float.as_ref().map(|f| f.1.as_str()),
            _ => None,
        };
        eprintln!(
            "flying {n} episodes ({} x {} seeds x {} scenarios x {} speeds x {} densities) with the {} planner{}{}{} on {} threads",
            spec.map
                .as_ref()
                .map_or_else(|| format!("{worlds} maze types"), |m| format!("map {}", m.name)),
            spec.seeds.len(),
            spec.scenarios.len(),
            spec.speeds.len(),
            densities,
            choice.name(),
            weights.map(|w| format!(" ({w})")).unwrap_or_default(),
            if choice.is_learned() && models.speed_gain != 1.0 {
                format!(", deploy speed {} x the episode's", models.speed_gain)
            } else {
                String::new()
            },
            match spec.sim.fc {
                FcLink::Native => String::new(),
                FcLink::Mavlink { baud, signed } => format!(
                    " over MAVLink ({baud} baud{})",
                    if signed { ", signed" } else { "" }
                ),
            },
            spec.threads
        );
        let mut result = fly_suite(
            &spec,
            choice,
            recovering.then_some(RecoveryConfig::DEFAULT),
            (args.memory == "on").then_some(MemoryConfig::DEFAULT),
            &models,
            args.radius,
            args.resample,
            firmware.as_ref(),
            &tally,
        )?;
        if let Some(w) = weights {
            result.planner = format!("{} [{w}]", result.planner);
        }
        if learned(choice) && !recovering {
            result.planner = format!("{} without recovery", result.planner);
        }
        if fc == "mavlink" {
            result.planner = format!("{} over MAVLink", result.planner);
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
        println!("episodes: {} and {}", json.display(), csv.display());
        if let Some(dir) = &spec.pictures {
            println!(
                "pictures: {}/ (one top-down PNG per episode: path blue = arrived, orange = timeout, red = collided)",
                dir.display()
            );
        }
        if choice == PlannerChoice::Firmware {
            let t = tally
                .lock()
                .map_err(|_| anyhow::anyhow!("firmware tally poisoned"))?
                .clone();
            let summary = FirmwareSummary::new(&t, &timing, &result);
            print!("{}", summary.text());
            let path = out.join("firmware.json");
            std::fs::write(&path, serde_json::to_string_pretty(&summary)?)
                .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
            println!("firmware figures: {}", path.display());
            anyhow::ensure!(
                t.mismatches == 0,
                "the firmware image disagreed with the host core on {} frames:\n  {}",
                t.mismatches,
                t.mismatch_notes.join("\n  ")
            );
        }
        if let Some(text) = mavlink_summary(&result) {
            print!("{text}");
        }
        results.push((choice, label, result));
    }
    let summary = args.out.join("summary.png");
    let all: Vec<&SuiteResult> = results.iter().map(|(_, _, r)| r).collect();
    crate::sim::plot::suite_summary_png(&summary, &all)?;
    println!(
        "summary: {} (success rate by maze type and speed, 95 % Wilson intervals)",
        summary.display()
    );
    if several {
        println!("{}", comparison(&results));
    }
    let runs: Vec<Run<'_>> = results
        .iter()
        .map(|(_, label, r)| Run {
            planner: label,
            result: r,
        })
        .collect();
    let suite = match &spec.map {
        Some(m) => format!("map {}", m.name),
        None => args.suite.clone(),
    };
    let report = Report::new(&suite, args.tuning, &runs);
    let path = report.save(&args.out)?;
    print!("{}", report.text());
    println!("results: {}", path.display());
    Ok(())
}

/// What the MAVLink line carried over a run (`None` for the native link).
fn mavlink_summary(r: &SuiteResult) -> Option<String> {
    let links: Vec<_> = r.episodes.iter().filter_map(|e| e.link).collect();
    let first = links.first()?;
    let seconds: f64 = links.iter().map(|l| f64::from(l.seconds)).sum();
    let sum = |f: fn(&crate::sim::autopilot::LinkFigures) -> f64| -> f64 {
        links.iter().map(f).sum::<f64>()
    };
    let up = sum(|l| l.up_bytes as f64) / seconds.max(1e-6);
    let down = sum(|l| l.down_bytes as f64) / seconds.max(1e-6);
    let line = f64::from(first.baud) / 10.0;
    Some(format!(
        "MAVLink at {} baud{}: {:.1} setpoints/s at the autopilot, {:.1} estimates/s at the planner; \
         autopilot -> planner {:.0} B/s ({:.1} % of the line), planner -> autopilot {:.0} B/s ({:.1} %); \
         {} frames refused; offboard failsafe (setpoints stopped for 1 s) in {}/{} episodes\n",
        first.baud,
        if first.signed { ", signed" } else { "" },
        sum(|l| f64::from(l.setpoints)) / seconds.max(1e-6),
        sum(|l| f64::from(l.estimates)) / seconds.max(1e-6),
        up,
        100.0 * up / line,
        down,
        100.0 * down / line,
        links.iter().map(|l| l.refused).sum::<u32>(),
        links.iter().filter(|l| l.failsafe).count(),
        links.len(),
    ))
}

/// One line about the timing model.
fn describe_timing(t: &Timing) -> String {
    match t {
        Timing::Host { latency_s } => {
            format!("host (every 30 Hz frame planned, {:.0} ms to an active plan)", latency_s * 1e3)
        }
        Timing::Coprocessor(c) => format!(
            "{} ({:.1} M instructions at {:.0} MHz, CPI {:.2}: {:.1} ms per plan, busy frames dropped; state age {:.0} ms; link {} baud)",
            c.name,
            c.instructions as f64 / 1e6,
            c.clock_hz / 1e6,
            c.cpi,
            c.compute_s() * 1e3,
            c.state_age_s * 1e3,
            c.baud
        ),
    }
}

/// The firmware image and QEMU of `--planner firmware` (building the image when `--firmware`
/// names none).
fn firmware_options(
    args: &SimArgs,
    choices: &[PlannerChoice],
    models: &Models,
) -> anyhow::Result<Option<FirmwareOptions>> {
    if !choices.contains(&PlannerChoice::Firmware) {
        return Ok(None);
    }
    anyhow::ensure!(
        args.camera == Intrinsics::UPSTREAM && args.world_file.is_none(),
        "--planner firmware flies the upstream camera over the generated mazes (the image plans \
         without a camera model)"
    );
    let image = match &args.firmware {
        Some(p) => resolve(p),
        None => {
            let blob = match (&models.blob_path, &models.blob) {
                (Some(p), _) => p.clone(),
                (None, Some((bytes, _))) => {
                    // Random weights: the image embeds them from a file.
                    let dir = args.out.join("firmware");
                    std::fs::create_dir_all(&dir)?;
                    let p = dir.join("model.blob");
                    if std::fs::read(&p).ok().as_ref() != Some(bytes) {
                        std::fs::write(&p, bytes)?;
                    }
                    p
                }
                (None, None) => anyhow::bail!("--planner firmware: no int8 model"),
            };
            firmware::build_image(&crate::model::arch::repo_path(""), &blob)?
        }
    };
    Ok(Some(FirmwareOptions {
        qemu: args.qemu.clone(),
        ..FirmwareOptions::new(image)
    }))
}

/// Flies the suite with one planner.
#[allow(clippy::too_many_arguments)]
fn fly_suite(
    spec: &SuiteSpec,
    choice: PlannerChoice,
    recovery: Option<RecoveryConfig>,
    memory: Option<MemoryConfig>,
    models: &Models,
    radius: f32,
    resample: Resample,
    firmware: Option<&FirmwareOptions>,
    tally: &Arc<Mutex<FirmwareTally>>,
) -> anyhow::Result<SuiteResult> {
    let blob = models.blob.as_ref().map(|b| b.0.as_slice());
    let float = models.float.as_ref().map(|f| &f.0);
    // The upstream camera is resized as upstream does; any other is reprojected.
    let camera = (spec.camera != Intrinsics::UPSTREAM).then(|| spec.camera.core_camera());
    let gain = models.speed_gain;
    let make = move |config: PlannerConfig| -> anyhow::Result<Box<dyn Planner + '_>> {
        let episode_speed = config.deploy_speed;
        let config = if choice.is_learned() {
            let c = PlannerConfig {
                deploy_speed: gain * episode_speed,
                ..config
            };
            c.validate().map_err(|e| {
                anyhow::anyhow!("speed {episode_speed} m/s x speed gain {gain}: {e}")
            })?;
            c
        } else {
            config
        };
        Ok(match choice {
            PlannerChoice::Int8 => Box::new(
                Int8Planner::new(
                    blob.ok_or_else(|| anyhow::anyhow!("int8 planner without a blob"))?,
                    config,
                )?
                .with_camera(camera.as_ref(), resample)?
                .with_recovery(recovery)?
                .with_memory(memory)?,
            ),
            PlannerChoice::Firmware => Box::new(FirmwarePlanner::start(
                firmware.ok_or_else(|| anyhow::anyhow!("firmware planner without an image"))?,
                blob.ok_or_else(|| anyhow::anyhow!("firmware planner without a blob"))?,
                config,
                memory,
                tally.clone(),
            )?),
            PlannerChoice::Float => Box::new(
                FloatPlanner::new(
                    float.ok_or_else(|| anyhow::anyhow!("float planner without weights"))?,
                    config,
                )
                .with_camera(camera.as_ref(), resample)?
                .with_recovery(recovery)?
                .with_memory(memory)?,
            ),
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
fn comparison(results: &[(PlannerChoice, String, SuiteResult)]) -> String {
    let mut s = String::from("same episodes, per planner:\n");
    for (_, label, r) in results {
        let ok = r.episodes.iter().filter(|e| e.metrics.success()).count();
        let us = r
            .episodes
            .iter()
            .map(|e| e.metrics.planner_us_mean)
            .sum::<f32>()
            / r.episodes.len().max(1) as f32;
        s.push_str(&format!(
            "  {:<16} {ok}/{} arrived ({:.1} %, 95 % interval {:.1}-{:.1} %), planner {us:.0} us/frame mean, {:.1} episodes/min\n",
            label,
            r.episodes.len(),
            100.0 * r.overall.success_rate,
            100.0 * r.overall.ci95[0],
            100.0 * r.overall.ci95[1],
            r.episodes_per_minute
        ));
    }
    let get = |want| {
        results
            .iter()
            .find(|(c, l, _)| *c == want && l.as_str() == want.name())
            .map(|(_, _, r)| r)
    };
    for (c, label, r) in results {
        let Some(native) = get(*c).filter(|_| label.ends_with("-mavlink")) else {
            continue;
        };
        let same = native
            .episodes
            .iter()
            .zip(&r.episodes)
            .filter(|(x, y)| x.metrics.outcome == y.metrics.outcome)
            .count();
        let (a, b) = (&native.overall, &r.overall);
        let inside = b.success_rate >= a.ci95[0] && b.success_rate <= a.ci95[1];
        s.push_str(&format!(
            "{label} vs {}: same outcome in {same}/{} episodes; success {:.1} % vs {:.1} %: {} the native 95 % interval {:.1}-{:.1} %\n",
            c.name(),
            r.episodes.len(),
            100.0 * b.success_rate,
            100.0 * a.success_rate,
            if inside { "inside" } else { "OUTSIDE" },
            100.0 * a.ci95[0],
            100.0 * a.ci95[1],
        ));
    }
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
    fn map_options_need_a_map_file() {
        let a = Cli::try_parse_from([
            "yopo",
            "--world-file",
            "m.ply",
            "--voxel",
            "0.3",
            "--start",
            "-1,0,1.5",
            "--ground",
            "none",
        ])
        .unwrap()
        .sim;
        assert_eq!(a.world_file, Some(PathBuf::from("m.ply")));
        assert_eq!((a.voxel, a.start), (0.3, Some([-1.0, 0.0, 1.5])));
        assert!(Cli::try_parse_from(["yopo", "--voxel", "0.3"]).is_err());
        assert!(
            Cli::try_parse_from(["yopo", "--world-file", "m.ply", "--mazes", "walls"]).is_err()
        );
        let missing = map_world(&a, Path::new("no/such/map.ply")).unwrap_err();
        assert!(
            format!("{missing:#}").contains("no/such/map.ply"),
            "{missing:#}"
        );
    }

    #[test]
    fn defaults_are_the_short_benchmark() {
        let a = Cli::parse_from(["yopo"]).sim;
        assert_eq!(a.planner, vec![PlannerChoice::Auto]);
        assert_eq!(a.mazes, MazeKind::BENCHMARK.to_vec());
        assert_eq!((a.seeds, a.speeds.clone()), (None, vec![3.0, 6.0]));
        assert_eq!((a.suite.as_str(), a.timing.as_str()), ("default", "m7-480"));
        assert_eq!(a.sensing, Sensing::Realistic);
        assert_eq!(a.first_seed, crate::sim::split::EVAL_SEEDS.start);
        assert_eq!(a.scenarios.len(), 2);
        assert_eq!(a.out, PathBuf::from("out/sim"));
        assert_eq!(a.model, DEFAULT_MODEL);
    }

    #[test]
    fn each_shipped_model_names_its_files() {
        for model in ["compact", "rt-wide"] {
            let a = Cli::parse_from(["yopo", "--model", model]).sim;
            let arch = Arch::load(&a.arch_path()).unwrap();
            assert_eq!(arch.name, model);
            for ext in ["blob", "safetensors"] {
                let f = a.shipped(ext).unwrap_or_else(|| panic!("{model}.{ext}"));
                assert!(
                    f.ends_with(format!("weights/{model}.{ext}")),
                    "{}",
                    f.display()
                );
            }
            // Its timing budget is the firmware's measurement of that architecture.
            let Timing::Coprocessor(c) = timing(&a).unwrap() else {
                panic!("m7-480 is a co-processor timing")
            };
            let b = FirmwareBudget::load(&FirmwareBudget::path(
                &resolve(Path::new("weights/timing")),
                model,
            ))
            .unwrap();
            assert_eq!(c.instructions, b.inference_max);
        }
        let a = Cli::parse_from(["yopo", "--model", "nonexistent", "--planner", "int8"]).sim;
        let e = run(a).unwrap_err().to_string();
        assert!(e.contains("model `nonexistent`"), "{e}");
    }

    #[test]
    fn a_blob_without_its_card_flies_at_gain_one_and_names_the_missing_card() {
        let shipped = Cli::parse_from(["yopo", "--planner", "int8"]).sim;
        let m = Models::load(&shipped, &[PlannerChoice::Int8]).unwrap();
        assert!(m.missing_cards.is_empty());
        assert_eq!(m.speed_gain, m.cards[0].speed_gain);
        assert!(m.speed_gain > 1.0, "the shipped default model has a gain");

        let dir = std::env::temp_dir().join(format!("yopo-card-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let blob = dir.join("candidate.blob");
        std::fs::copy(shipped.shipped("blob").unwrap(), &blob).unwrap();
        let path = blob.to_str().unwrap();
        let a = Cli::parse_from(["yopo", "--planner", "int8", "--blob", path]).sim;
        let m = Models::load(&a, &[PlannerChoice::Int8]).unwrap();
        assert_eq!(m.missing_cards, vec![dir.join("candidate.card.json")]);
        assert!(m.cards.is_empty());
        assert_eq!(m.speed_gain, 1.0);
        let a = Cli::parse_from([
            "yopo",
            "--planner",
            "int8",
            "--blob",
            path,
            "--speed-gain",
            "1.5",
        ]);
        assert_eq!(
            Models::load(&a.sim, &[PlannerChoice::Int8])
                .unwrap()
                .speed_gain,
            1.5
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_speed_gain_outside_its_range_is_refused() {
        let a = Cli::parse_from(["yopo", "--planner", "int8", "--speed-gain", "9"]).sim;
        let e = run(a).unwrap_err().to_string();
        assert!(e.contains("--speed-gain: speed gain 9 is outside"), "{e}");
    }

    #[test]
    fn learned_planners_without_weights_fail_clearly() {
        for p in ["int8", "float"] {
            let a = Cli::parse_from(["yopo", "--planner", p, "--weights-dir", "/nonexistent"]).sim;
            let e = run(a).unwrap_err().to_string();
            assert!(e.contains("no trained weights of model"), "{e}");
            assert!(e.contains(p), "{e}");
        }
    }

    #[test]
    fn the_firmware_planner_needs_weights_and_the_upstream_camera() {
        let a = Cli::parse_from([
            "yopo",
            "--planner",
            "firmware",
            "--weights-dir",
            "/nonexistent",
        ]);
        let e = run(a.sim).unwrap_err().to_string();
        assert!(
            e.contains("--planner firmware: no trained weights of model"),
            "{e}"
        );
        let blob = crate::model::arch::repo_path("weights/compact.blob");
        let blob = blob.to_str().unwrap();
        let a = Cli::parse_from([
            "yopo",
            "--planner",
            "firmware",
            "--blob",
            blob,
            "--camera",
            "d435",
        ]);
        let e = run(a.sim).unwrap_err().to_string();
        assert!(e.contains("upstream camera"), "{e}");
    }

    #[test]
    fn the_memory_flies_the_learned_planners() {
        let out = std::env::temp_dir().join(format!("yopo-sim-memory-{}", std::process::id()));
        let a = Cli::parse_from([
            "yopo",
            "--planner",
            "int8",
            "--memory",
            "on",
            "--mazes",
            "walls",
            "--episodes",
            "1",
            "--no-pictures",
            "--out",
            out.to_str().unwrap(),
        ])
        .sim;
        run(a).unwrap();
        let text = std::fs::read_to_string(out.join("int8/results.json")).unwrap();
        let r: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(r["overall"]["episodes"], 1);
        let frames = r["episodes"][0]["metrics"]["frames"].as_u64().unwrap();
        assert!(frames > 0);
        std::fs::remove_dir_all(&out).ok();
    }
}
