//! The benchmark suite: every maze type x seed x goal scenario x speed, flown in parallel.
//!
//! The protocol follows the upstream comparison (superboySB/YOPO, restated in the reference
//! notes, section 11): start hovering at (0, 0, 2) facing +x; **straight**: goal (20, 0, 2);
//! **switching**: goal (20, 0, 2), switched to (10, 15, 2) at 2.5 s at 6 m/s (at other speeds
//! the switch time scales with 6 / speed, so the switch happens at the same place along the
//! way); timeout 20 s at 6 m/s, scaled the same way; arrival radius 1 m. Episodes are
//! independent and deterministic by seed; the only non-deterministic numbers are timings.

use super::episode::{fly, EpisodeSpec, GoalSchedule, SimParams};
use super::metrics::{aggregate, Aggregate, EpisodeMetrics};
use super::planner::{Planner, Pose};
use super::plot::{top_down_png, Picture};
use super::sensing::{d435_noise, Sensing};
use crate::world::camera::{DepthCamera, Intrinsics};
use crate::world::{self, MazeKind, World, WorldParams};
use glam::Vec3;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;
use yopo_core::config::PlannerConfig;

/// Goal scenario of an episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scenario {
    /// Fixed goal (20, 0, 2).
    Straight,
    /// Goal (20, 0, 2) switched to (10, 15, 2) mid-flight.
    Switching,
}

impl std::str::FromStr for Scenario {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [Scenario::Straight, Scenario::Switching]
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown scenario {s:?} (one of: straight, switching)"))
    }
}

impl std::fmt::Display for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Scenario {
    /// Command-line names.
    pub const NAMES: [&'static str; 2] = ["straight", "switching"];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Straight => "straight",
            Scenario::Switching => "switching",
        }
    }

    /// The episode of this scenario at `speed` (m/s) on the protocol's route.
    pub fn episode(self, speed: f32) -> EpisodeSpec {
        self.episode_on(speed, &Route::PROTOCOL)
    }

    /// The episode of this scenario at `speed` (m/s) on `route`: it starts facing the goal, and
    /// its timeout grows with the route beyond the protocol's 20 m.
    pub fn episode_on(self, speed: f32, route: &Route) -> EpisodeSpec {
        let scale = (6.0 / speed).max(1.0);
        let to_goal = route.goal - route.start;
        let length = (to_goal.length() / 20.0).max(1.0);
        EpisodeSpec {
            start: route.start,
            start_yaw: to_goal.y.atan2(to_goal.x),
            goals: GoalSchedule {
                first: route.goal,
                switch: match self {
                    Scenario::Straight => None,
                    Scenario::Switching => Some((2.5 * 6.0 / speed, route.switch_goal)),
                },
            },
            timeout: 20.0 * scale * length,
            seed: 0,
        }
    }
}

/// Where the episodes start and what they fly to (m, world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Route {
    /// Start, hovering.
    pub start: Vec3,
    /// Goal of both scenarios.
    pub goal: Vec3,
    /// Goal the switching scenario switches to.
    pub switch_goal: Vec3,
}

impl Route {
    /// The upstream protocol: (0, 0, 2) to (20, 0, 2), switching to (10, 15, 2).
    pub const PROTOCOL: Route = Route {
        start: world::START,
        goal: world::GOAL,
        switch_goal: world::SWITCH_GOAL,
    };
}

/// A world read from a map file, flown instead of the generated mazes.
#[derive(Clone, Debug)]
pub struct MapWorld {
    /// Label in the tables (the file's stem).
    pub name: String,
    /// The world.
    pub world: World,
    /// Start and goals in the map's frame.
    pub route: Route,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct SuiteSpec {
    /// Maze types.
    pub mazes: Vec<MazeKind>,
    /// World seeds.
    pub seeds: Vec<u64>,
    /// Goal scenarios.
    pub scenarios: Vec<Scenario>,
    /// Deploy speeds (m/s).
    pub speeds: Vec<f32>,
    /// Obstacle density multipliers of the worlds (each maze and seed at each density).
    pub densities: Vec<f32>,
    /// A map world to fly instead of the mazes: then `mazes` and `densities` are not used and
    /// `seeds` only seed the sensor errors (one repeat of every scenario and speed each).
    pub map: Option<MapWorld>,
    /// Closed-loop parameters.
    pub sim: SimParams,
    /// The depth camera the episodes render through (the planners must be configured for it).
    pub camera: Intrinsics,
    /// Cap on the number of episodes (the first ones of the grid), if any.
    pub max_episodes: Option<usize>,
    /// End every episode after this much flight (s) at the latest, instead of its route's
    /// timeout (smoke runs).
    pub max_flight_s: Option<f32>,
    /// Directory for one top-down PNG per episode, if any.
    pub pictures: Option<PathBuf>,
    /// Worker threads.
    pub threads: usize,
    /// Draw a progress bar.
    pub progress: bool,
}

/// One flown episode with its labels.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeRecord {
    /// Maze type.
    pub maze: String,
    /// World seed.
    pub seed: u64,
    /// Goal scenario.
    pub scenario: Scenario,
    /// Deploy speed (m/s).
    pub speed: f32,
    /// Obstacle density multiplier.
    pub density: f32,
    /// Planner name.
    pub planner: String,
    /// Metrics.
    pub metrics: EpisodeMetrics,
    /// Picture file, if written.
    pub picture: Option<String>,
    /// What the MAVLink line carried, when flown over MAVLink.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<crate::sim::autopilot::LinkFigures>,
}

/// A flat CSV row of [`EpisodeRecord`].
#[derive(Serialize)]
struct CsvRow<'a> {
    maze: &'a str,
    seed: u64,
    scenario: &'a str,
    speed: f32,
    density: f32,
    planner: &'a str,
    outcome: &'a str,
    success: bool,
    flight_time_s: f32,
    path_length_m: f32,
    mean_speed_mps: f32,
    path_efficiency: Option<f32>,
    jerk_p95: f32,
    min_clearance_m: f32,
    planner_us_mean: f32,
    planner_us_max: f32,
    frames: u32,
    braking_frames: u32,
    scan_frames: u32,
    detour_frames: u32,
    give_up_frames: u32,
    camera_frames: u32,
    dropped_frames: u32,
    plan_period_s: f32,
    latency_s: f32,
    final_goal_distance_m: f32,
    final_x: f32,
    final_y: f32,
    final_z: f32,
}

/// Everything a suite run produced.
#[derive(Clone, Debug, Serialize)]
pub struct SuiteResult {
    /// Planner name.
    pub planner: String,
    /// Episodes in grid order.
    pub episodes: Vec<EpisodeRecord>,
    /// Per maze type and speed, in grid order.
    pub per_maze_speed: Vec<Aggregate>,
    /// Per speed over all maze types.
    pub per_speed: Vec<Aggregate>,
    /// Per density over everything else (one entry per density of the suite).
    pub per_density: Vec<Aggregate>,
    /// Everything.
    pub overall: Aggregate,
    /// Wall-clock time of the run (s).
    pub wall_s: f32,
    /// Episodes per minute of wall-clock time.
    pub episodes_per_minute: f32,
    /// Worker threads used.
    pub threads: usize,
    /// Closed-loop parameters.
    pub sim: SimParams,
}

struct Job {
    world: usize,
    maze: String,
    seed: u64,
    density: f32,
    scenario: Scenario,
    speed: f32,
}

/// Runs the suite; `make_planner` builds one planner for a deploy-speed configuration (called
/// once per episode, on the worker thread).
pub fn run_suite<'p>(
    spec: &SuiteSpec,
    make_planner: &(dyn Fn(PlannerConfig) -> anyhow::Result<Box<dyn Planner + 'p>> + Sync),
) -> anyhow::Result<SuiteResult> {
    let started = Instant::now();
    let mut worlds: Vec<World> = Vec::new();
    let mut jobs: Vec<Job> = Vec::new();
    anyhow::ensure!(
        !spec.densities.is_empty(),
        "the suite needs at least one density"
    );
    let mut routes: Vec<Route> = Vec::new();
    let mut labels: Vec<String> = Vec::new();
    let push_jobs = |jobs: &mut Vec<Job>, world: usize, maze: &str, seed: u64, density: f32| {
        for &scenario in &spec.scenarios {
            for &speed in &spec.speeds {
                jobs.push(Job {
                    world,
                    maze: maze.to_string(),
                    seed,
                    density,
                    scenario,
                    speed,
                });
            }
        }
    };
    if let Some(map) = &spec.map {
        worlds.push(map.world.clone());
        routes.push(map.route);
        labels.push(map.name.clone());
        for &seed in &spec.seeds {
            push_jobs(&mut jobs, 0, &map.name, seed, 1.0);
        }
    } else {
        labels.extend(spec.mazes.iter().map(|m| m.name().to_string()));
        for &density in &spec.densities {
            for &maze in &spec.mazes {
                for &seed in &spec.seeds {
                    let mut wp = WorldParams::new(maze, seed);
                    wp.density = density;
                    worlds.push(World::try_generate(&wp).map_err(|e| {
                        anyhow::anyhow!("{maze} seed {seed} density {density}: {e}")
                    })?);
                    routes.push(Route::PROTOCOL);
                    push_jobs(&mut jobs, worlds.len() - 1, maze.name(), seed, density);
                }
            }
        }
    }
    if let Some(m) = spec.max_episodes {
        jobs.truncate(m);
    }
    if let Some(dir) = &spec.pictures {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))?;
    }
    let bar = crate::progress::bar(jobs.len() as u64, "flying", "episodes", spec.progress);
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<anyhow::Result<EpisodeRecord>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    let threads = spec.threads.clamp(1, jobs.len().max(1));
    let successes = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(job) = jobs.get(i) else { break };
                let r = run_job(
                    spec,
                    &worlds[job.world],
                    &routes[job.world],
                    job,
                    make_planner,
                );
                if let Ok(rec) = &r {
                    if rec.metrics.success() {
                        successes.fetch_add(1, Ordering::Relaxed);
                    }
                }
                if let Ok(mut v) = results.lock() {
                    v[i] = Some(r);
                }
                bar.inc(1);
                bar.set_message(format!("{} arrived", successes.load(Ordering::Relaxed)));
            });
        }
    });
    bar.finish_and_clear();
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a worker thread panicked"))?;
    let mut episodes = Vec::with_capacity(results.len());
    for r in results {
        episodes.push(r.ok_or_else(|| anyhow::anyhow!("episode not run"))??);
    }
    let wall_s = started.elapsed().as_secs_f32();
    let planner = episodes
        .first()
        .map(|e| e.planner.clone())
        .unwrap_or_default();
    let mut per_maze_speed = Vec::new();
    for maze in &labels {
        for &speed in &spec.speeds {
            let group: Vec<&EpisodeMetrics> = episodes
                .iter()
                .filter(|e| &e.maze == maze && e.speed == speed)
                .map(|e| &e.metrics)
                .collect();
            if !group.is_empty() {
                per_maze_speed.push(aggregate(maze, speed, group));
            }
        }
    }
    let per_speed = spec
        .speeds
        .iter()
        .filter_map(|&speed| {
            let group: Vec<&EpisodeMetrics> = episodes
                .iter()
                .filter(|e| e.speed == speed)
                .map(|e| &e.metrics)
                .collect();
            (!group.is_empty()).then(|| aggregate("all", speed, group))
        })
        .collect();
    let per_density = if spec.densities.len() > 1 && spec.map.is_none() {
        spec.densities
            .iter()
            .map(|&d| {
                aggregate(
                    &format!("density {d}"),
                    0.0,
                    episodes
                        .iter()
                        .filter(|e| e.density == d)
                        .map(|e| &e.metrics),
                )
            })
            .collect()
    } else {
        Vec::new()
    };
    let overall = aggregate("all", 0.0, episodes.iter().map(|e| &e.metrics));
    Ok(SuiteResult {
        planner,
        episodes_per_minute: episodes.len() as f32 / (wall_s / 60.0).max(1e-6),
        episodes,
        per_maze_speed,
        per_speed,
        per_density,
        overall,
        wall_s,
        threads,
        sim: spec.sim,
    })
}

/// The sensor-error seed of an episode: maze, world seed, scenario and speed.
fn episode_seed(job: &Job) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in job
        .maze
        .bytes()
        .chain(job.seed.to_le_bytes())
        .chain(job.scenario.name().bytes())
        .chain(job.speed.to_bits().to_le_bytes())
        .chain(job.density.to_bits().to_le_bytes())
    {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn run_job<'p>(
    spec: &SuiteSpec,
    world: &World,
    route: &Route,
    job: &Job,
    make_planner: &(dyn Fn(PlannerConfig) -> anyhow::Result<Box<dyn Planner + 'p>> + Sync),
) -> anyhow::Result<EpisodeRecord> {
    let config = PlannerConfig::at_speed(job.speed);
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("speed {} m/s: {e}", job.speed))?;
    let mut planner = make_planner(config)?;
    let mut ep = job.scenario.episode_on(job.speed, route);
    if let Some(t) = spec.max_flight_s {
        ep.timeout = ep.timeout.min(t);
    }
    // The same episode has the same sensor errors whichever planner flies it (paired runs).
    ep.seed = episode_seed(job);
    let mut camera = DepthCamera::new(spec.camera, 20.0, 0.0);
    if spec.sim.sensing == Sensing::Realistic {
        camera.noise = Some(d435_noise(ep.seed));
    }
    let render = |w: &World, pose: Pose, frame: u64| {
        camera.render_frame(w, pose.position, pose.attitude, frame)
    };
    let log = fly(world, planner.as_mut(), &ep, &spec.sim, Some(&render));
    let picture = match &spec.pictures {
        Some(dir) => {
            let file = dir.join(format!(
                "{}-s{}-{}-{}ms{}.png",
                job.maze,
                job.seed,
                job.scenario.name(),
                job.speed,
                if job.density == 1.0 {
                    String::new()
                } else {
                    format!("-d{}", job.density)
                }
            ));
            top_down_png(
                &file,
                world,
                &Picture {
                    path: &log.path,
                    manoeuvres: &log.manoeuvres,
                    start: ep.start,
                    goals: &log.goals,
                    outcome: log.metrics.outcome,
                    flight_time: log.metrics.flight_time,
                    drone_radius: spec.sim.drone_radius,
                    maze: &job.maze,
                    seed: job.seed,
                    speed: job.speed,
                    density: job.density,
                    scenario: job.scenario.name(),
                    planner: planner.name(),
                },
            )?;
            Some(file.display().to_string())
        }
        None => None,
    };
    Ok(EpisodeRecord {
        maze: job.maze.clone(),
        seed: job.seed,
        scenario: job.scenario,
        speed: job.speed,
        density: job.density,
        planner: planner.name().to_string(),
        metrics: log.metrics,
        picture,
        link: log.link,
    })
}

impl SuiteResult {
    /// The results table (per maze type and speed, per speed, overall) as text.
    pub fn table(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "{:<11} {:>5} {:>4} {:>8} {:>13} {:>5} {:>5} {:>7} {:>6} {:>8} {:>7} {:>9} {:>10} {:>9}\n",
            "maze",
            "m/s",
            "n",
            "success",
            "95 % CI",
            "coll",
            "tout",
            "v_mean",
            "eff",
            "jerk_p95",
            "min_clr",
            "host_ms",
            "period_ms",
            "lat_ms"
        ));
        let row = |a: &Aggregate| {
            format!(
                "{:<11} {:>5} {:>4} {:>7.1}% {:>13} {:>5} {:>5} {:>7.2} {:>6} {:>8.1} {:>7.2} {:>9.2} {:>10.1} {:>9.1}\n",
                a.maze,
                if a.speed > 0.0 {
                    format!("{:.1}", a.speed)
                } else {
                    "all".to_string()
                },
                a.episodes,
                100.0 * a.success_rate,
                format!("{:.0}-{:.0} %", 100.0 * a.ci95[0], 100.0 * a.ci95[1]),
                a.collisions,
                a.timeouts,
                a.mean_speed,
                a.path_efficiency
                    .map_or("-".to_string(), |e| format!("{e:.3}")),
                a.jerk_p95,
                a.min_clearance,
                a.planner_us_mean / 1000.0,
                1000.0 * a.plan_period_s,
                1000.0 * a.latency_s
            )
        };
        self.per_maze_speed.iter().for_each(|a| s.push_str(&row(a)));
        if self.per_speed.len() > 1 {
            self.per_speed.iter().for_each(|a| s.push_str(&row(a)));
        }
        self.per_density.iter().for_each(|a| s.push_str(&row(a)));
        s.push_str(&row(&self.overall));
        s
    }

    /// Writes `results.json` (everything) and `episodes.csv` (one row per episode) to `dir`.
    pub fn save(&self, dir: &Path) -> anyhow::Result<(PathBuf, PathBuf)> {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))?;
        let json = dir.join("results.json");
        let text = serde_json::to_string_pretty(self)?;
        std::fs::write(&json, text)
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", json.display()))?;
        let csv_path = dir.join("episodes.csv");
        let mut w = csv::Writer::from_path(&csv_path)
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", csv_path.display()))?;
        for e in &self.episodes {
            let m = &e.metrics;
            w.serialize(CsvRow {
                maze: &e.maze,
                seed: e.seed,
                scenario: e.scenario.name(),
                speed: e.speed,
                density: e.density,
                planner: &e.planner,
                outcome: m.outcome.name(),
                success: m.success(),
                flight_time_s: m.flight_time,
                path_length_m: m.path_length,
                mean_speed_mps: m.mean_speed,
                path_efficiency: m.path_efficiency,
                jerk_p95: m.jerk_p95,
                min_clearance_m: m.min_clearance,
                planner_us_mean: m.planner_us_mean,
                planner_us_max: m.planner_us_max,
                frames: m.frames,
                braking_frames: m.braking_frames,
                scan_frames: m.scan_frames,
                detour_frames: m.detour_frames,
                give_up_frames: m.give_up_frames,
                camera_frames: m.camera_frames,
                dropped_frames: m.dropped_frames,
                plan_period_s: m.plan_period_s,
                latency_s: m.latency_s,
                final_goal_distance_m: m.final_goal_distance,
                final_x: m.final_position[0],
                final_y: m.final_position[1],
                final_z: m.final_position[2],
            })?;
        }
        w.flush()?;
        Ok((json, csv_path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::baseline::{Baseline, BaselineParams};

    #[test]
    fn one_episode_suite_writes_table_json_csv_and_picture() {
        let dir = std::env::temp_dir().join(format!("yopo-suite-test-{}", std::process::id()));
        let spec = SuiteSpec {
            mazes: vec![MazeKind::Forest],
            seeds: vec![1],
            scenarios: vec![Scenario::Straight, Scenario::Switching],
            speeds: vec![6.0],
            densities: vec![1.0],
            map: None,
            sim: SimParams::default(),
            camera: Intrinsics::UPSTREAM,
            max_episodes: Some(1),
            max_flight_s: None,
            pictures: Some(dir.join("pictures")),
            threads: 2,
            progress: false,
        };
        let make = |c| -> anyhow::Result<Box<dyn Planner>> {
            Ok(Box::new(Baseline::new(c, BaselineParams::default())))
        };
        let r = run_suite(&spec, &make).unwrap();
        assert_eq!(r.episodes.len(), 1);
        assert_eq!(r.per_maze_speed.len(), 1);
        assert!(r.table().contains("forest"));
        let (json, csv) = r.save(&dir).unwrap();
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
        assert_eq!(j["episodes"][0]["maze"], "forest");
        let csv = std::fs::read_to_string(csv).unwrap();
        assert_eq!(csv.lines().count(), 2);
        assert!(csv.starts_with("maze,seed,scenario,speed,density,planner,outcome,success"));
        let png = std::fs::read(r.episodes[0].picture.as_ref().unwrap()).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_map_world_is_flown_on_its_route_with_one_repeat_per_seed() {
        use crate::world::map::{from_ply, MapOptions};
        use crate::world::ply::Ply;
        // A 1 m post beside the straight line from (0, 0, 1.5) to (12, 0, 1.5), as a point cloud.
        let points = (0..40)
            .map(|i| Vec3::new(6.0, 1.5, 0.1 * i as f32))
            .collect();
        let route = Route {
            start: Vec3::new(0.0, 0.0, 1.5),
            goal: Vec3::new(12.0, 0.0, 1.5),
            switch_goal: Vec3::new(12.0, 4.0, 1.5),
        };
        let world = from_ply(
            &Ply {
                points,
                faces: Vec::new(),
            },
            &MapOptions::default(),
            &[route.start, route.goal, route.switch_goal],
        )
        .unwrap();
        let spec = SuiteSpec {
            mazes: vec![MazeKind::Forest],
            seeds: vec![10_000, 10_001],
            scenarios: vec![Scenario::Straight],
            speeds: vec![3.0],
            densities: vec![1.0, 2.0],
            map: Some(MapWorld {
                name: "post".into(),
                world,
                route,
            }),
            sim: SimParams::default(),
            camera: Intrinsics::UPSTREAM,
            max_episodes: None,
            max_flight_s: None,
            pictures: None,
            threads: 2,
            progress: false,
        };
        let make = |c| -> anyhow::Result<Box<dyn Planner>> {
            Ok(Box::new(Baseline::new(c, BaselineParams::default())))
        };
        let r = run_suite(&spec, &make).unwrap();
        assert_eq!(r.episodes.len(), 2, "one per seed, densities not used");
        assert!(r.episodes.iter().all(|e| e.maze == "post"));
        assert!(r.per_density.is_empty());
        assert_eq!(r.per_maze_speed[0].maze, "post");
        assert!(
            r.episodes.iter().all(|e| e.metrics.success()),
            "{}",
            r.table()
        );
    }

    #[test]
    fn routes_start_facing_the_goal_and_scale_the_timeout() {
        let p = Scenario::Straight.episode(6.0);
        assert_eq!((p.start_yaw, p.timeout), (0.0, 20.0));
        let r = Route {
            start: Vec3::ZERO,
            goal: Vec3::new(0.0, 40.0, 0.0),
            switch_goal: Vec3::ONE,
        };
        let e = Scenario::Switching.episode_on(6.0, &r);
        assert!((e.start_yaw - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(e.timeout, 40.0);
        assert_eq!(e.goals.switch, Some((2.5, Vec3::ONE)));
    }

    #[test]
    fn scenarios_follow_the_upstream_protocol() {
        let s = Scenario::Switching.episode(6.0);
        assert_eq!(s.goals.switch, Some((2.5, world::SWITCH_GOAL)));
        assert_eq!(s.timeout, 20.0);
        let s = Scenario::Switching.episode(3.0);
        assert_eq!(s.goals.switch.unwrap().0, 5.0);
        assert_eq!(s.timeout, 40.0);
        assert_eq!(Scenario::Straight.episode(6.0).goals.switch, None);
    }
}
