//! Training data: seeded simulator worlds, upstream-style random camera poses, states and
//! goals, the depth frame the network sees in flight, and the fields the costs read.
//!
//! # Using it
//!
//! ```no_run
//! use yopo_host::train::data::{Dataset, DatasetConfig};
//! use yopo_host::train::env::CostField;
//!
//! let cfg = DatasetConfig::new(0, 8, 2500); // seed, worlds, samples per world
//! let data = Dataset::load_or_generate(&cfg, None, true)?; // cached under target/yopo-data/
//! let s = &data.samples()[0];
//! let (d, grad) = data.sdf(s.world, s.position); // world frame, analytic
//! let to_go = data.goal_cost(0, s.position); // geodesic cost-to-go, None off the grid
//! # anyhow::Ok(())
//! ```
//!
//! * [`DatasetConfig`]: every sampling parameter (upstream defaults), the world kinds and the
//!   fast-marching grid; [`DatasetConfig::new`]`(seed, n_worlds, samples_per_world)`.
//! * [`Dataset::generate`]`(&cfg, progress)`, [`Dataset::save`] / [`Dataset::load`] (one
//!   versioned binary file; worlds are regenerated from their seeds on load),
//!   [`Dataset::load_or_generate`] (the cache), [`Dataset::tiny`]`(seed)` (one small world,
//!   eight samples, a few hundred milliseconds: for unit tests).
//! * [`Dataset::samples`] (`&[Sample]`), [`Dataset::worlds`], and `impl` [`CostField`]:
//!   `sdf(world, p)` is [`World::sdf_grad`] (exact, ground and ceiling included);
//!   `goal_cost(sample, p)` is the geodesic cost-to-go of [`GoalField`].
//! * `yopo dataset` ([`DatasetArgs`], [`run`]) generates or loads the cache and prints the
//!   generation speed.
//!
//! # Sampling (upstream `Simulator/src/src/dataset_generator.cpp`, `YOPO/policy/yopo_dataset.py`)
//!
//! * **Worlds**: world `w` has kind `kinds[w % kinds.len()]` and its own seed derived from
//!   `seed`; the arena is `+-arena_half` (60 m x 60 m as upstream's random maps, obstacles up
//!   to 8 m, ground at 0, the cave's ceiling at 8 m), no cleared free points.
//! * **Pose**: position uniform in `+-sample_half` (upstream's 40 m x 40 m collection range)
//!   and height in `height` (0.6–4 m), redrawn until the signed distance is at least
//!   `safe_dist` (0.6 m); roll and pitch ~ N(0, (30 deg / 3)^2), yaw ~ U[0, 360 deg);
//!   attitude `Rz(yaw) Ry(pitch) Rx(roll)` (world <- body).
//! * **Depth**: [`DepthCamera::upstream`] renders the 160 x 90 16UC1 frame, which goes
//!   through [`crate::world::camera::RawDepth::network_frame`] with [`SIM_ENCODING`]
//!   and the core's own [`preprocess_f32`]: exactly the input of the float planner in flight
//!   (the int8 planner quantizes the same values).
//! * **State**, in the level heading frame (yaw of the body, no roll or pitch):
//!   `vx = 1.2 vmax - vmax * LogNormal(ln(1 - 0.4), ln 2.0)` redrawn until `vx >= 0`,
//!   `vy, vz ~ N(0, (0.45 vmax)^2), N(0, (0.3 vmax)^2)`, the whole vector redrawn while
//!   `|v| >= 1.2 vmax`; `a ~ N(0, diag(0.5, 0.5, 0.3)^2 amax^2)` redrawn while
//!   `|a| >= 1.2 amax` (vmax = amax = 6).
//! * **Goal**, in the same frame: direction yaw ~ N(0, 20 deg), pitch ~ N(0, 10 deg), length
//!   10 m, except with probability 0.1 where the length is `10 m * u / 0.1` (`u` the uniform
//!   draw that selected it); then, as upstream, the height is replaced so that the goal's
//!   world altitude is uniform in `goal_height` (0.5–2.5 m), clipped to the goal distance, and
//!   the horizontal part rescaled to keep the distance.
//! * Velocity, acceleration and goal are rotated into the body FLU frame (roll and pitch
//!   applied, as upstream's `R_Bw`); the goal is also kept in the world frame for its field.
//!
//! Every sample draws from its own ChaCha8 stream (world seed, stream = sample index), so the
//! dataset is the same bytes whatever the thread count.
//!
//! # Goal cost-to-go ([`GoalField`])
//!
//! Per sample, a 2-D node grid in the level heading frame of the start (x forward from
//! `fmm.x_range[0]` to `fmm.x_range[1]`, y within `+-fmm.y_half`; 13 m x 18 m at 0.2 m cells
//! by default, which covers the network's reach of 10 m within the +-45 deg tail fan). The
//! obstacle distance at a node is the solids-only signed distance (ground and ceiling left
//! out) at the start's and at the goal's altitude, the smaller of the two, read from a
//! per-world raster (0.2 m, 0.5 m slices, linear in between). The marching speed is 0 (blocked)
//! below `fmm.block` (0.4 m), rises linearly from `fmm.near_speed` (0.5) to 1 between
//! `fmm.block` and `fmm.clear` (1.2 m): the report's "traversal speed lowered near obstacles".
//! The nodes within 1.5 cells of the goal are seeded with their exact distance (every boundary
//! node with its Euclidean distance when the goal is off the grid: free space beyond).
//!
//! Two marches ([`super::fmm::march`]): the first through free nodes only, so that geodesics
//! never cut through walls; the second continues into the blocked nodes with speed
//! `fmm.inside_speed` (0.2), so that a trajectory sample inside an inflated obstacle still
//! gets a finite value that rises towards the obstacle's core (and a goal inside an obstacle
//! still has a field). The 3-D cost-to-go combines the 2-D value `V2` with the height error
//! `dz` as `sqrt(V2^2 + dz^2)` (exact for vertical obstacles at unit speed: the shortest path
//! over a prism world is the unfolded 2-D geodesic climbing linearly). Values are bilinear in
//! x-y, with the gradient of the bilinear patch (consistent with the value), stored as
//! 2-millimetre steps in `u16`.

use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, ensure, Context, Result};
use glam::{Quat, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use yopo_core::config::{PlannerConfig, INPUT_HEIGHT, INPUT_WIDTH};
use yopo_core::preprocess::PreprocessConfig;

use super::env::{CostField, Sample};
use super::fmm;
use crate::world::camera::DepthCamera;
use crate::world::camera::SIM_ENCODING;
use crate::world::{Aabb, MazeKind, World, WorldParams};

/// Fast-marching grid of the goal cost-to-go. Lengths in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FmmConfig {
    /// Compute the goal fields at all (`false`: `goal_cost` is always `None`).
    pub enabled: bool,
    /// Node spacing (m).
    pub cell: f32,
    /// Forward extent of the grid in the start's level heading frame (m, min and max).
    pub x_range: [f32; 2],
    /// Lateral half-width of the grid (m).
    pub y_half: f32,
    /// Obstacle distance below which a node is blocked (m).
    pub block: f32,
    /// Obstacle distance from which the marching speed is 1 (m).
    pub clear: f32,
    /// Marching speed at `block` (rising linearly to 1 at `clear`).
    pub near_speed: f32,
    /// Marching speed inside blocked nodes (second march).
    pub inside_speed: f32,
    /// Spacing of the per-world obstacle-distance raster (m).
    pub raster_cell: f32,
    /// Height spacing of the raster's slices (m).
    pub raster_dz: f32,
}

impl Default for FmmConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            cell: 0.2,
            x_range: [-2.0, 11.0],
            y_half: 9.0,
            block: 0.4,
            clear: 1.2,
            near_speed: 0.5,
            inside_speed: 0.2,
            raster_cell: 0.2,
            raster_dz: 0.5,
        }
    }
}

/// Everything a dataset is generated from. Defaults are upstream's (see the module docs);
/// angles in degrees, lengths in metres, speeds in m/s, accelerations in m/s^2.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetConfig {
    /// Master seed: worlds and samples derive their seeds from it.
    pub seed: u64,
    /// Number of worlds.
    pub n_worlds: usize,
    /// Samples (camera poses) per world.
    pub samples_per_world: usize,
    /// Maze kinds, cycled over the worlds.
    #[serde(with = "kind_names")]
    pub kinds: Vec<MazeKind>,
    /// Obstacle density multiplier of the worlds.
    pub density: f32,
    /// Half-side of the square arena obstacles are placed in (m).
    pub arena_half: f32,
    /// Half-side of the square camera positions are drawn from (m).
    pub sample_half: f32,
    /// Camera height range (m, world z).
    pub height: [f32; 2],
    /// Minimum signed distance of a camera position (m).
    pub safe_dist: f32,
    /// Roll and pitch are N(0, (range / 3)^2) (deg).
    pub roll_pitch_range_deg: f32,
    /// Velocity scale `vmax` (m/s).
    pub vel_max: f32,
    /// Acceleration scale `amax` (m/s^2).
    pub acc_max: f32,
    /// Velocity mean in units of `vmax` (x: the log-normal's location `ln(1 - m)`).
    pub v_mean_unit: [f32; 3],
    /// Velocity spread in units of `vmax` (x: the log-normal's `exp(sigma)`).
    pub v_std_unit: [f32; 3],
    /// Acceleration mean in units of `amax`.
    pub a_mean_unit: [f32; 3],
    /// Acceleration standard deviation in units of `amax`.
    pub a_std_unit: [f32; 3],
    /// Goal distance (m).
    pub goal_length: f32,
    /// Fraction of goals nearer than `goal_length`.
    pub near_goal_fraction: f32,
    /// Goal direction yaw standard deviation (deg).
    pub goal_yaw_std_deg: f32,
    /// Goal direction pitch standard deviation (deg); upstream replaces the height afterwards.
    pub goal_pitch_std_deg: f32,
    /// Goal world altitude range (m).
    pub goal_height: [f32; 2],
    /// Goal cost-to-go grid.
    pub fmm: FmmConfig,
}

impl DatasetConfig {
    /// Upstream defaults with `n_worlds` worlds (all four kinds, cycled) of
    /// `samples_per_world` samples each.
    pub fn new(seed: u64, n_worlds: usize, samples_per_world: usize) -> Self {
        let up = PlannerConfig::UPSTREAM;
        Self {
            seed,
            n_worlds,
            samples_per_world,
            kinds: MazeKind::BENCHMARK.to_vec(),
            density: 1.0,
            arena_half: 30.0,
            sample_half: 20.0,
            height: [0.6, 4.0],
            safe_dist: 0.6,
            roll_pitch_range_deg: 30.0,
            vel_max: up.vel_max_train,
            acc_max: up.acc_max_train,
            v_mean_unit: [0.4, 0.0, 0.0],
            v_std_unit: [2.0, 0.45, 0.3],
            a_mean_unit: [0.0, 0.0, 0.0],
            a_std_unit: [0.5, 0.5, 0.3],
            goal_length: up.goal_length,
            near_goal_fraction: 0.1,
            goal_yaw_std_deg: 20.0,
            goal_pitch_std_deg: 10.0,
            goal_height: [0.5, 2.5],
            fmm: FmmConfig::default(),
        }
    }

    /// Total number of samples.
    pub fn n_samples(&self) -> usize {
        self.n_worlds * self.samples_per_world
    }

    /// World seeds of the dataset's worlds, in order.
    pub fn world_seeds(&self) -> Vec<u64> {
        (0..self.n_worlds)
            .map(|w| mix(self.seed, w as u64))
            .collect()
    }

    fn validate(&self) -> Result<()> {
        ensure!(self.n_worlds > 0, "n_worlds must be positive");
        ensure!(!self.kinds.is_empty(), "no maze kinds");
        crate::sim::split::check_training_seeds(self.world_seeds())?;
        ensure!(
            u32::try_from(self.n_worlds).is_ok() && u32::try_from(self.n_samples()).is_ok(),
            "too many worlds or samples"
        );
        let pos = |v: f32| v.is_finite() && v > 0.0;
        ensure!(
            pos(self.arena_half) && pos(self.sample_half) && pos(self.vel_max),
            "arena, sample region and vel_max must be positive"
        );
        ensure!(
            pos(self.acc_max) && pos(self.goal_length) && self.safe_dist.is_finite(),
            "acc_max and goal_length must be positive"
        );
        ensure!(
            self.height[0].is_finite() && self.height[0] <= self.height[1],
            "bad height range {:?}",
            self.height
        );
        ensure!(
            self.goal_height[0].is_finite() && self.goal_height[0] <= self.goal_height[1],
            "bad goal height range {:?}",
            self.goal_height
        );
        ensure!(
            (0.0..1.0).contains(&self.near_goal_fraction),
            "near_goal_fraction must be in [0, 1)"
        );
        ensure!(
            self.v_std_unit[0] > 1.0 && self.v_mean_unit[0] < 1.0,
            "the vx log-normal needs v_mean_unit.x < 1 and v_std_unit.x > 1"
        );
        let f = &self.fmm;
        ensure!(
            pos(f.cell) && pos(f.raster_cell) && pos(f.raster_dz) && pos(f.y_half),
            "fmm cells must be positive"
        );
        ensure!(
            f.x_range[0] < f.x_range[1] && f.block < f.clear,
            "bad fmm ranges"
        );
        ensure!(
            pos(f.near_speed) && f.near_speed <= 1.0 && pos(f.inside_speed),
            "fmm speeds must be in (0, 1]"
        );
        let (nx, ny) = f.grid_size();
        ensure!(
            nx >= 2 && ny >= 2 && nx <= usize::from(u16::MAX) && ny <= usize::from(u16::MAX),
            "fmm grid of {nx} x {ny} nodes"
        );
        Ok(())
    }

    /// Parameters of world `w`.
    pub fn world_params(&self, w: usize) -> WorldParams {
        let kind = self.kinds[w % self.kinds.len()];
        let mut p = WorldParams::new(kind, mix(self.seed, w as u64));
        debug_assert!(!crate::sim::split::is_eval_seed(p.seed));
        p.density = self.density;
        let a = self.arena_half;
        p.bounds = Aabb::new(
            Vec3::new(-a, -a, p.bounds.min.z),
            Vec3::new(a, a, p.bounds.max.z),
        );
        p.free_points.clear();
        p
    }

    /// Stable 64-bit fingerprint of the configuration (names the cache file).
    pub fn fingerprint(&self) -> u64 {
        let json = serde_json::to_string(self).unwrap_or_default();
        // FNV-1a.
        json.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        })
    }
}

impl Default for DatasetConfig {
    /// 8 worlds (two of each kind) x 2500 samples, seed 0.
    fn default() -> Self {
        Self::new(0, 8, 2500)
    }
}

/// Maze kinds as their command-line names in the saved configuration.
mod kind_names {
    use crate::world::MazeKind;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(kinds: &[MazeKind], s: S) -> Result<S::Ok, S::Error> {
        kinds
            .iter()
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<MazeKind>, D::Error> {
        let names = Vec::<String>::deserialize(d)?;
        names
            .iter()
            .map(|n| {
                MazeKind::ALL
                    .into_iter()
                    .find(|k| k.name() == n)
                    .ok_or_else(|| serde::de::Error::custom(format!("unknown maze kind {n}")))
            })
            .collect()
    }
}

/// SplitMix64 of `a` and `b`: independent seeds for worlds and sample streams.
fn mix(a: u64, b: u64) -> u64 {
    let mut z = a ^ b
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(0x6A09_E667_F3BC_C909);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn normal(rng: &mut ChaCha8Rng) -> f32 {
    let z: f64 = StandardNormal.sample(rng);
    z as f32
}

/// Velocity and acceleration in the level heading frame (upstream `_get_random_state`).
pub fn sample_state(cfg: &DatasetConfig, rng: &mut ChaCha8Rng) -> ([f32; 3], [f32; 3]) {
    let (vmax, amax) = (cfg.vel_max, cfg.acc_max);
    let lognormal = LogNormal::new(
        f64::from(1.0 - cfg.v_mean_unit[0]).ln(),
        f64::from(cfg.v_std_unit[0]).ln(),
    )
    .unwrap_or_else(|_| unreachable!("validated log-normal parameters"));
    let vel = loop {
        let mut v = [0.0f32; 3];
        for (k, slot) in v.iter_mut().enumerate() {
            *slot = vmax * (cfg.v_mean_unit[k] + cfg.v_std_unit[k] * normal(rng));
        }
        v[0] = loop {
            let x: f64 = lognormal.sample(rng);
            let vx = 1.2 * vmax - vmax * x as f32;
            if vx >= 0.0 {
                break vx;
            }
        };
        if Vec3::from_array(v).length() < 1.2 * vmax {
            break v;
        }
    };
    let acc = loop {
        let mut a = [0.0f32; 3];
        for (k, slot) in a.iter_mut().enumerate() {
            *slot = amax * (cfg.a_mean_unit[k] + cfg.a_std_unit[k] * normal(rng));
        }
        if Vec3::from_array(a).length() < 1.2 * amax {
            break a;
        }
    };
    (vel, acc)
}

/// Goal displacement in the level heading frame of a camera at world height `pos_z`
/// (upstream `_get_random_goal`).
pub fn sample_goal(cfg: &DatasetConfig, rng: &mut ChaCha8Rng, pos_z: f32) -> [f32; 3] {
    let pitch = (normal(rng) * cfg.goal_pitch_std_deg).to_radians();
    let yaw = (normal(rng) * cfg.goal_yaw_std_deg).to_radians();
    let mut dir = Vec3::new(
        yaw.cos() * pitch.cos(),
        yaw.sin() * pitch.cos(),
        pitch.sin(),
    );
    let u: f32 = rng.random();
    if u < cfg.near_goal_fraction {
        dir *= u / cfg.near_goal_fraction;
    }
    let goal = cfg.goal_length * dir;
    let dist = goal.length();
    let z_world: f32 = rng.random_range(cfg.goal_height[0]..=cfg.goal_height[1]);
    let gz = (z_world - pos_z).clamp(-dist, dist);
    let xy = goal.truncate();
    let xy = xy / (xy.length() + 1e-9) * (dist * dist - gz * gz).max(0.0).sqrt();
    [xy.x, xy.y, gz]
}

/// A camera pose: position (world), yaw (rad) and attitude world <- body.
fn sample_pose(
    cfg: &DatasetConfig,
    world: &World,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec3, f32, Quat)> {
    let s = cfg.sample_half;
    let mut tries = 0u32;
    let position = loop {
        let p = Vec3::new(
            rng.random_range(-s..=s),
            rng.random_range(-s..=s),
            rng.random_range(cfg.height[0]..=cfg.height[1]),
        );
        if world.sdf(p) >= cfg.safe_dist {
            break p;
        }
        tries += 1;
        if tries >= 100_000 {
            bail!("no free camera position in 100000 draws (world too dense?)");
        }
    };
    let sigma = (cfg.roll_pitch_range_deg / 3.0).to_radians();
    let roll = normal(rng) * sigma;
    let pitch = normal(rng) * sigma;
    let yaw = rng.random_range(0.0..std::f32::consts::TAU);
    let attitude =
        Quat::from_rotation_z(yaw) * Quat::from_rotation_y(pitch) * Quat::from_rotation_x(roll);
    Ok((position, yaw, attitude))
}

/// Per-world obstacle distance without ground and ceiling: `nz` slices of `nx * ny` nodes.
struct SdfRaster {
    origin: Vec2,
    h: f32,
    nx: usize,
    ny: usize,
    z0: f32,
    dz: f32,
    nz: usize,
    data: Vec<f32>,
}

impl SdfRaster {
    fn build(cfg: &DatasetConfig, world: &World) -> SdfRaster {
        let f = &cfg.fmm;
        let reach = f.x_range[0].abs().max(f.x_range[1].abs()).hypot(f.y_half) + f.cell;
        let half = cfg.sample_half + reach;
        let h = f.raster_cell;
        let n = (2.0 * half / h).ceil() as usize + 1;
        let z_lo = cfg.height[0].min(cfg.goal_height[0]);
        let z_hi = cfg.height[1].max(cfg.goal_height[1]);
        let nz = ((z_hi - z_lo) / f.raster_dz).ceil() as usize + 1;
        let mut params = world.params().clone();
        params.ground = None;
        params.ceiling = None;
        let solids = World::from_primitives(params, world.primitives().to_vec());
        let origin = Vec2::splat(-half);
        let mut data = vec![0.0f32; n * n * nz];
        data.par_chunks_mut(n).enumerate().for_each(|(row, out)| {
            let (k, iy) = (row / n, row % n);
            let z = z_lo + k as f32 * f.raster_dz;
            let y = origin.y + iy as f32 * h;
            for (ix, slot) in out.iter_mut().enumerate() {
                let p = Vec3::new(origin.x + ix as f32 * h, y, z);
                *slot = solids.sdf(p).min(1e3);
            }
        });
        SdfRaster {
            origin,
            h,
            nx: n,
            ny: n,
            z0: z_lo,
            dz: f.raster_dz,
            nz,
            data,
        }
    }

    /// Distance at `(x, y)` on slice `k`, bilinear, clamped to the raster.
    fn slice(&self, k: usize, xy: Vec2) -> f32 {
        let g = (xy - self.origin) / self.h;
        let gx = g.x.clamp(0.0, (self.nx - 1) as f32);
        let gy = g.y.clamp(0.0, (self.ny - 1) as f32);
        let base = k * self.nx * self.ny;
        let at = |i: usize| self.data[base + i];
        fmm::bilinear(self.nx, self.ny, gx, gy, at).map_or(1e3, |(v, _)| v)
    }

    fn at(&self, xy: Vec2, z: f32) -> f32 {
        let t = ((z - self.z0) / self.dz).clamp(0.0, (self.nz - 1) as f32);
        let k0 = (t.floor() as usize).min(self.nz - 1);
        let k1 = (k0 + 1).min(self.nz - 1);
        let w = t - k0 as f32;
        let a = self.slice(k0, xy);
        if k1 == k0 || w == 0.0 {
            a
        } else {
            a + (self.slice(k1, xy) - a) * w
        }
    }
}

/// Value step of a stored [`GoalField`] (m).
pub const FIELD_STEP: f32 = 0.002;
const FIELD_NONE: u16 = u16::MAX;

/// Geodesic cost-to-go to one sample's goal (see the module docs). World frame, metres.
#[derive(Clone, Debug, PartialEq)]
pub struct GoalField {
    /// World x-y of node (0, 0).
    origin: [f32; 2],
    /// World direction of the grid's x axis (the start's heading): cos and sin of the yaw.
    axis: [f32; 2],
    /// Node spacing (m).
    h: f32,
    nx: u16,
    ny: u16,
    /// The goal (world, m).
    goal: [f32; 3],
    /// 2-D cost-to-go in [`FIELD_STEP`]s, row-major (y rows); `u16::MAX`: unreachable.
    values: Vec<u16>,
}

impl GoalField {
    fn build(f: &FmmConfig, raster: &SdfRaster, start: Vec3, yaw: f32, goal: Vec3) -> GoalField {
        let (nx, ny) = f.grid_size();
        let h = f.cell;
        let axis = Vec2::new(yaw.cos(), yaw.sin());
        let left = axis.perp();
        let origin = start.truncate() + axis * f.x_range[0] - left * f.y_half;
        let node = |ix: usize, iy: usize| origin + axis * (ix as f32 * h) + left * (iy as f32 * h);
        let n = nx * ny;
        let mut speed = vec![0.0f32; n];
        let mut blocked = vec![false; n];
        let ramp = f.clear - f.block;
        for iy in 0..ny {
            for ix in 0..nx {
                let xy = node(ix, iy);
                let d = raster.at(xy, start.z).min(raster.at(xy, goal.z));
                let i = iy * nx + ix;
                if d < f.block {
                    blocked[i] = true;
                } else {
                    let t = ((d - f.block) / ramp).clamp(0.0, 1.0);
                    speed[i] = f.near_speed + (1.0 - f.near_speed) * t;
                }
            }
        }
        // Seeds: exact distances near the goal, or on the boundary when it is off the grid.
        let rel = goal.truncate() - origin;
        let (gx, gy) = (rel.dot(axis) / h, rel.dot(left) / h);
        let mut seeds: Vec<(usize, f32)> = Vec::new();
        let on_grid = gx >= 0.0 && gy >= 0.0 && gx <= (nx - 1) as f32 && gy <= (ny - 1) as f32;
        if on_grid {
            let (x0, x1) = (
                (gx - 1.5).ceil().max(0.0) as usize,
                ((gx + 1.5).floor() as usize).min(nx - 1),
            );
            let (y0, y1) = (
                (gy - 1.5).ceil().max(0.0) as usize,
                ((gy + 1.5).floor() as usize).min(ny - 1),
            );
            for iy in y0..=y1 {
                for ix in x0..=x1 {
                    let d = Vec2::new(ix as f32 - gx, iy as f32 - gy).length();
                    if d <= 1.5 {
                        seeds.push((iy * nx + ix, d * h));
                    }
                }
            }
        } else {
            for iy in 0..ny {
                for ix in 0..nx {
                    if ix == 0 || iy == 0 || ix == nx - 1 || iy == ny - 1 {
                        let d = (node(ix, iy) - goal.truncate()).length();
                        seeds.push((iy * nx + ix, d));
                    }
                }
            }
        }
        let mut value = vec![f32::INFINITY; n];
        for &(i, d) in &seeds {
            if !blocked[i] {
                value[i] = d;
            }
        }
        fmm::march(nx, ny, h, &speed, &mut value);
        for &(i, d) in &seeds {
            value[i] = value[i].min(d);
        }
        for (s, &b) in speed.iter_mut().zip(&blocked) {
            if b {
                *s = f.inside_speed;
            }
        }
        fmm::march(nx, ny, h, &speed, &mut value);
        let values = value
            .iter()
            .map(|&v| {
                if v.is_finite() {
                    (v / FIELD_STEP).round().min(f32::from(FIELD_NONE - 1)) as u16
                } else {
                    FIELD_NONE
                }
            })
            .collect();
        GoalField {
            origin: origin.to_array(),
            axis: axis.to_array(),
            h,
            nx: nx as u16,
            ny: ny as u16,
            goal: goal.to_array(),
            values,
        }
    }

    /// The goal (world, m).
    pub fn goal(&self) -> [f32; 3] {
        self.goal
    }

    /// 2-D cost-to-go at world x-y `p` (m) and its world x-y gradient; `None` off the grid.
    pub fn value_2d(&self, p: [f32; 2]) -> Option<(f32, [f32; 2])> {
        let axis = Vec2::from_array(self.axis);
        let left = axis.perp();
        let rel = Vec2::from_array(p) - Vec2::from_array(self.origin);
        let (gx, gy) = (rel.dot(axis) / self.h, rel.dot(left) / self.h);
        let (nx, ny) = (usize::from(self.nx), usize::from(self.ny));
        let at = |i: usize| match self.values[i] {
            FIELD_NONE => f32::INFINITY,
            q => f32::from(q) * FIELD_STEP,
        };
        let (v, g) = fmm::bilinear(nx, ny, gx, gy, at)?;
        let grad = (axis * g[0] + left * g[1]) / self.h;
        Some((v, grad.to_array()))
    }

    /// 3-D cost-to-go at world point `p` (m): `sqrt(V2^2 + dz^2)`, and its gradient.
    pub fn value(&self, p: [f32; 3]) -> Option<(f32, [f32; 3])> {
        let (v2, g2) = self.value_2d([p[0], p[1]])?;
        let dz = p[2] - self.goal[2];
        let v = (v2 * v2 + dz * dz).sqrt();
        if v <= 1e-6 {
            return Some((v, [0.0; 3]));
        }
        Some((v, [v2 / v * g2[0], v2 / v * g2[1], dz / v]))
    }
}

impl FmmConfig {
    /// Nodes of the grid in x and y.
    pub fn grid_size(&self) -> (usize, usize) {
        let nx = ((self.x_range[1] - self.x_range[0]) / self.cell).round() as usize + 1;
        let ny = (2.0 * self.y_half / self.cell).round() as usize + 1;
        (nx, ny)
    }
}

/// Where generation time went (summed over threads, so CPU-ish time).
#[derive(Clone, Debug, Default)]
pub struct GenerationStats {
    /// Wall-clock time of the whole generation.
    pub wall: Duration,
    /// Building the worlds and their obstacle rasters.
    pub worlds: Duration,
    /// Pose search, rendering and preprocessing.
    pub render: Duration,
    /// Fast marching (speed grid + two marches).
    pub fmm: Duration,
    /// Samples generated.
    pub samples: usize,
}

impl std::fmt::Display for GenerationStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self.samples.max(1) as f64;
        write!(
            f,
            "{} samples in {:.1} s: {:.0} samples/s; worlds+rasters {:.2} s, render {:.3} ms/sample, \
             fmm {:.3} ms/sample (thread time)",
            self.samples,
            self.wall.as_secs_f64(),
            self.samples as f64 / self.wall.as_secs_f64().max(1e-9),
            self.worlds.as_secs_f64(),
            self.render.as_secs_f64() * 1e3 / n,
            self.fmm.as_secs_f64() * 1e3 / n,
        )
    }
}

/// The training set: samples, the worlds they were rendered in, and one goal field per
/// sample.
pub struct Dataset {
    config: DatasetConfig,
    worlds: Vec<World>,
    samples: Vec<Sample>,
    fields: Vec<Option<GoalField>>,
    stats: Option<GenerationStats>,
}

impl std::fmt::Debug for Dataset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dataset")
            .field("worlds", &self.worlds.len())
            .field("samples", &self.samples.len())
            .field("config", &self.config)
            .finish()
    }
}

fn progress_bar(n: usize, show: bool, what: &str) -> indicatif::ProgressBar {
    crate::progress::bar(n as u64, what, "samples", show)
}

impl Dataset {
    /// Generate the dataset of `config` (in parallel on rayon's pool; the result does not
    /// depend on the thread count). `progress` shows a progress bar.
    pub fn generate(config: &DatasetConfig, progress: bool) -> Result<Dataset> {
        config.validate()?;
        let t0 = Instant::now();
        let camera = DepthCamera::upstream();
        let pre = PreprocessConfig::from_planner(&PlannerConfig::UPSTREAM);
        let pb = progress_bar(config.n_samples(), progress, "dataset");
        let render_ns = AtomicU64::new(0);
        let fmm_ns = AtomicU64::new(0);
        let mut worlds_time = Duration::ZERO;
        let mut worlds = Vec::with_capacity(config.n_worlds);
        let mut samples = Vec::with_capacity(config.n_samples());
        let mut fields = Vec::with_capacity(config.n_samples());
        for w in 0..config.n_worlds {
            let tw = Instant::now();
            let params = config.world_params(w);
            let world = World::try_generate(&params).map_err(|e| anyhow::anyhow!("{e}"))?;
            let raster = config.fmm.enabled.then(|| SdfRaster::build(config, &world));
            worlds_time += tw.elapsed();
            let out: Vec<(Sample, Option<GoalField>)> = (0..config.samples_per_world)
                .into_par_iter()
                .map(|i| {
                    let r = Self::one(
                        config,
                        w,
                        i,
                        &world,
                        raster.as_ref(),
                        &camera,
                        &pre,
                        &render_ns,
                        &fmm_ns,
                    );
                    pb.inc(1);
                    r
                })
                .collect::<Result<_>>()?;
            for (s, f) in out {
                samples.push(s);
                fields.push(f);
            }
            worlds.push(world);
        }
        pb.finish_and_clear();
        let stats = GenerationStats {
            wall: t0.elapsed(),
            worlds: worlds_time,
            render: Duration::from_nanos(render_ns.into_inner()),
            fmm: Duration::from_nanos(fmm_ns.into_inner()),
            samples: samples.len(),
        };
        Ok(Dataset {
            config: config.clone(),
            worlds,
            samples,
            fields,
            stats: Some(stats),
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn one(
        cfg: &DatasetConfig,
        w: usize,
        i: usize,
        world: &World,
        raster: Option<&SdfRaster>,
        camera: &DepthCamera,
        pre: &PreprocessConfig,
        render_ns: &AtomicU64,
        fmm_ns: &AtomicU64,
    ) -> Result<(Sample, Option<GoalField>)> {
        let t0 = Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(mix(cfg.seed ^ 0x0DA7_A5E7, w as u64));
        rng.set_stream(i as u64);
        let (position, yaw, attitude) = sample_pose(cfg, world, &mut rng)?;
        let (vel, acc) = sample_state(cfg, &mut rng);
        let goal_level = sample_goal(cfg, &mut rng, position.z);
        let heading = Quat::from_rotation_z(yaw);
        let body_from_world = attitude.inverse();
        let to_body = |v: [f32; 3]| (body_from_world * (heading * Vec3::from_array(v))).to_array();
        let goal_world = position + heading * Vec3::from_array(goal_level);

        let depth = camera
            .render(world, position, attitude)
            .network_frame(SIM_ENCODING, pre)?;
        let t1 = Instant::now();
        render_ns.fetch_add((t1 - t0).as_nanos() as u64, Ordering::Relaxed);

        let field = raster.map(|r| GoalField::build(&cfg.fmm, r, position, yaw, goal_world));
        fmm_ns.fetch_add(t1.elapsed().as_nanos() as u64, Ordering::Relaxed);
        let sample = Sample {
            depth,
            vel: to_body(vel),
            acc: to_body(acc),
            goal: to_body(goal_level),
            position: position.to_array(),
            attitude: attitude.to_array(),
            world: w as u32,
        };
        Ok((sample, field))
    }

    /// One small forest world (24 m arena) with eight samples around its centre: a few
    /// hundred milliseconds, for unit tests of the costs and the trainer.
    pub fn tiny(seed: u64) -> Dataset {
        match Self::generate(&Self::tiny_config(seed), false) {
            Ok(d) => d,
            Err(e) => unreachable!("the tiny dataset always generates: {e:#}"),
        }
    }

    /// The configuration of [`Dataset::tiny`].
    pub fn tiny_config(seed: u64) -> DatasetConfig {
        let mut c = DatasetConfig::new(seed, 1, 8);
        c.kinds = vec![MazeKind::Forest];
        c.arena_half = 12.0;
        c.sample_half = 3.0;
        c.height = [1.0, 2.5];
        c.fmm.raster_dz = 1.0;
        c
    }

    /// The configuration it was generated from.
    pub fn config(&self) -> &DatasetConfig {
        &self.config
    }

    /// The samples, world by world.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// The worlds ([`Sample::world`] indexes them).
    pub fn worlds(&self) -> &[World] {
        &self.worlds
    }

    /// The goal field of sample `i` (`None` when disabled or `i` is out of range).
    pub fn goal_field(&self, i: usize) -> Option<&GoalField> {
        self.fields.get(i)?.as_ref()
    }

    /// Timing of [`Dataset::generate`] (`None` for a loaded dataset).
    pub fn stats(&self) -> Option<&GenerationStats> {
        self.stats.as_ref()
    }

    /// Default cache file of `config`: `target/yopo-data/<fingerprint>.bin` (under
    /// `CARGO_TARGET_DIR` when set).
    pub fn cache_path(config: &DatasetConfig) -> PathBuf {
        let root = std::env::var_os("CARGO_TARGET_DIR")
            .map_or_else(|| PathBuf::from("target"), PathBuf::from);
        root.join("yopo-data")
            .join(format!("{:016x}.bin", config.fingerprint()))
    }

    /// Load `path` (default [`Dataset::cache_path`]) if it holds `config`'s dataset, else
    /// generate and save it there.
    pub fn load_or_generate(
        config: &DatasetConfig,
        path: Option<&Path>,
        progress: bool,
    ) -> Result<Dataset> {
        let path = path.map_or_else(|| Self::cache_path(config), Path::to_path_buf);
        if path.exists() {
            match Self::load(&path) {
                Ok(d) if d.config == *config => return Ok(d),
                Ok(_) => eprintln!("{}: another configuration; regenerating", path.display()),
                Err(e) => eprintln!("{}: {e:#}; regenerating", path.display()),
            }
        }
        let d = Self::generate(config, progress)?;
        d.save(&path)?;
        Ok(d)
    }

    /// Write the dataset to `path` (parent folders are created).
    pub fn save(&self, path: &Path) -> Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let tmp = path.with_extension("tmp");
        let file =
            std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        let mut w = BufWriter::new(file);
        self.write_to(&mut w)?;
        w.flush()?;
        drop(w);
        std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }

    /// Read a dataset written by [`Dataset::save`]; the worlds are regenerated.
    pub fn load(path: &Path) -> Result<Dataset> {
        let file =
            std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
        Self::read_from(&mut BufReader::new(file))
            .with_context(|| format!("reading {}", path.display()))
    }

    /// The file format (little-endian): `MAGIC`, `u32` version, `u64` length + the
    /// configuration as JSON, `u64` sample count, then per sample the depth (`f32` x
    /// 15 360), vel, acc, goal, position (`f32` x 3 each), attitude (`f32` x 4), world (`u32`),
    /// and its goal field: `u8` present; if 1: origin, axis (`f32` x 2 each), cell (`f32`),
    /// `u16` nx, ny, goal (`f32` x 3), values (`u16` x nx * ny).
    pub fn write_to(&self, w: &mut impl Write) -> Result<()> {
        w.write_all(MAGIC)?;
        w.write_all(&VERSION.to_le_bytes())?;
        let json = serde_json::to_vec(&self.config)?;
        w.write_all(&(json.len() as u64).to_le_bytes())?;
        w.write_all(&json)?;
        w.write_all(&(self.samples.len() as u64).to_le_bytes())?;
        let mut buf: Vec<u8> = Vec::with_capacity(4 * INPUT_HEIGHT * INPUT_WIDTH + 20_000);
        for (s, f) in self.samples.iter().zip(&self.fields) {
            buf.clear();
            let mut put = |v: f32| buf.extend_from_slice(&v.to_le_bytes());
            s.depth.iter().for_each(|&v| put(v));
            for v in [s.vel, s.acc, s.goal, s.position] {
                v.iter().for_each(|&x| put(x));
            }
            s.attitude.iter().for_each(|&x| put(x));
            buf.extend_from_slice(&s.world.to_le_bytes());
            match f {
                None => buf.push(0),
                Some(f) => {
                    buf.push(1);
                    for x in f.origin.iter().chain(&f.axis).chain([&f.h]) {
                        buf.extend_from_slice(&x.to_le_bytes());
                    }
                    buf.extend_from_slice(&f.nx.to_le_bytes());
                    buf.extend_from_slice(&f.ny.to_le_bytes());
                    for x in &f.goal {
                        buf.extend_from_slice(&x.to_le_bytes());
                    }
                    for v in &f.values {
                        buf.extend_from_slice(&v.to_le_bytes());
                    }
                }
            }
            w.write_all(&buf)?;
        }
        Ok(())
    }

    /// Read what [`Dataset::write_to`] wrote.
    pub fn read_from(r: &mut impl Read) -> Result<Dataset> {
        let mut magic = [0u8; 8];
        r.read_exact(&mut magic)?;
        ensure!(&magic == MAGIC, "not a yopo dataset file");
        let version = u32::from_le_bytes(read_n(r)?);
        ensure!(
            version == VERSION,
            "dataset format version {version}, expected {VERSION}"
        );
        let len = u64::from_le_bytes(read_n(r)?);
        ensure!(len < 1 << 20, "configuration of {len} bytes");
        let mut json = vec![0u8; len as usize];
        r.read_exact(&mut json)?;
        let config: DatasetConfig = serde_json::from_slice(&json).context("configuration")?;
        config.validate()?;
        let n = u64::from_le_bytes(read_n(r)?);
        ensure!(
            n as usize == config.n_samples(),
            "{n} samples, the configuration says {}",
            config.n_samples()
        );
        let worlds = (0..config.n_worlds)
            .map(|w| {
                World::try_generate(&config.world_params(w)).map_err(|e| anyhow::anyhow!("{e}"))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut samples = Vec::with_capacity(n as usize);
        let mut fields = Vec::with_capacity(n as usize);
        let mut depth_bytes = vec![0u8; 4 * INPUT_HEIGHT * INPUT_WIDTH];
        let f32s = |r: &mut dyn Read, k: usize| -> Result<Vec<f32>> {
            let mut b = vec![0u8; 4 * k];
            r.read_exact(&mut b)?;
            Ok(b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect())
        };
        for _ in 0..n {
            r.read_exact(&mut depth_bytes)?;
            let depth: Vec<f32> = depth_bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            let v = f32s(r, 16)?;
            let world = u32::from_le_bytes(read_n(r)?);
            ensure!((world as usize) < worlds.len(), "sample of world {world}");
            let three = |k: usize| [v[k], v[k + 1], v[k + 2]];
            samples.push(Sample {
                depth,
                vel: three(0),
                acc: three(3),
                goal: three(6),
                position: three(9),
                attitude: [v[12], v[13], v[14], v[15]],
                world,
            });
            let present: [u8; 1] = read_n(r)?;
            fields.push(match present[0] {
                0 => None,
                1 => {
                    let g = f32s(r, 5)?;
                    let nx = u16::from_le_bytes(read_n(r)?);
                    let ny = u16::from_le_bytes(read_n(r)?);
                    ensure!(nx >= 2 && ny >= 2, "goal field of {nx} x {ny} nodes");
                    let goal = f32s(r, 3)?;
                    let mut b = vec![0u8; 2 * usize::from(nx) * usize::from(ny)];
                    r.read_exact(&mut b)?;
                    Some(GoalField {
                        origin: [g[0], g[1]],
                        axis: [g[2], g[3]],
                        h: g[4],
                        nx,
                        ny,
                        goal: [goal[0], goal[1], goal[2]],
                        values: b
                            .chunks_exact(2)
                            .map(|c| u16::from_le_bytes([c[0], c[1]]))
                            .collect(),
                    })
                }
                x => bail!("bad goal-field flag {x}"),
            });
        }
        Ok(Dataset {
            config,
            worlds,
            samples,
            fields,
            stats: None,
        })
    }
}

const MAGIC: &[u8; 8] = b"YOPODATA";
const VERSION: u32 = 1;

fn read_n<const N: usize>(r: &mut impl Read) -> Result<[u8; N]> {
    let mut b = [0u8; N];
    r.read_exact(&mut b)?;
    Ok(b)
}

impl CostField for Dataset {
    /// [`World::sdf_grad`] of world `world` at `p`; `(+inf, 0)` for an unknown world.
    fn sdf(&self, world: u32, p: [f32; 3]) -> (f32, [f32; 3]) {
        match self.worlds.get(world as usize) {
            Some(w) => {
                let (d, g) = w.sdf_grad(Vec3::from_array(p));
                (d, g.to_array())
            }
            None => (f32::INFINITY, [0.0; 3]),
        }
    }

    fn goal_cost(&self, sample: usize, p: [f32; 3]) -> Option<(f32, [f32; 3])> {
        self.goal_field(sample)?.value(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_statistics_match_upstream() {
        let cfg = DatasetConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 20_000;
        let mut vs = Vec::with_capacity(n);
        let mut acc = Vec::with_capacity(n);
        for _ in 0..n {
            let (v, a) = sample_state(&cfg, &mut rng);
            vs.push(Vec3::from_array(v));
            acc.push(Vec3::from_array(a));
        }
        let mean = |x: &[Vec3]| x.iter().copied().sum::<Vec3>() / x.len() as f32;
        let std = |x: &[Vec3]| {
            let m = mean(x);
            (x.iter().map(|&v| (v - m) * (v - m)).sum::<Vec3>() / x.len() as f32).powf(0.5)
        };
        let (mv, sv) = (mean(&vs), std(&vs));
        let (ma, sa) = (mean(&acc), std(&acc));
        // vx: median of 1.2 vmax - vmax LogNormal(ln 0.6, ln 2) is 0.6 vmax = 3.6 m/s.
        let mut vx: Vec<f32> = vs.iter().map(|v| v.x).collect();
        vx.sort_by(f32::total_cmp);
        let median = vx[n / 2];
        assert!((median - 3.75).abs() < 0.25, "vx median {median}");
        assert!(vx[0] >= 0.0 && vs.iter().all(|v| v.length() < 7.2));
        // vy, vz: N(0, 2.7^2), N(0, 1.8^2), slightly narrowed by the |v| < 7.2 rejection.
        assert!(mv.y.abs() < 0.1 && mv.z.abs() < 0.1, "{mv}");
        assert!(
            (2.2..2.8).contains(&sv.y) && (1.5..1.85).contains(&sv.z),
            "{sv}"
        );
        // a: N(0, (3, 3, 1.8)^2) narrowed by |a| < 7.2.
        assert!(ma.abs().max_element() < 0.1, "{ma}");
        assert!(
            (2.6..3.05).contains(&sa.x) && (2.6..3.05).contains(&sa.y),
            "{sa}"
        );
        assert!((1.6..1.85).contains(&sa.z), "{sa}");
    }

    #[test]
    fn goal_statistics_match_upstream() {
        let cfg = DatasetConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 20_000;
        let mut far = 0;
        let mut yaws = Vec::new();
        for _ in 0..n {
            let z = rng.random_range(0.6..4.0);
            let g = Vec3::from_array(sample_goal(&cfg, &mut rng, z));
            let d = g.length();
            assert!(d <= 10.0 + 1e-3);
            let zw = z + g.z;
            assert!(
                (0.5 - 1e-4..=2.5 + 1e-4).contains(&zw) || g.z.abs() >= d - 1e-3,
                "{zw}"
            );
            if d > 10.0 - 1e-3 {
                far += 1;
                yaws.push(g.y.atan2(g.x).to_degrees());
            }
        }
        let frac = far as f32 / n as f32;
        assert!((frac - 0.9).abs() < 0.01, "far fraction {frac}");
        let m = yaws.iter().sum::<f32>() / yaws.len() as f32;
        let s = (yaws.iter().map(|y| (y - m).powi(2)).sum::<f32>() / yaws.len() as f32).sqrt();
        assert!(
            m.abs() < 0.5 && (s - 20.0).abs() < 0.6,
            "goal yaw {m} +- {s} deg"
        );
    }

    #[test]
    fn tiny_dataset_is_deterministic_and_well_formed() {
        let a = Dataset::tiny(7);
        let b = Dataset::tiny(7);
        let (mut ba, mut bb) = (Vec::new(), Vec::new());
        a.write_to(&mut ba).unwrap();
        b.write_to(&mut bb).unwrap();
        assert!(ba == bb, "same seed, different bytes");
        let c = Dataset::tiny(8);
        let mut bc = Vec::new();
        c.write_to(&mut bc).unwrap();
        assert!(ba != bc);

        assert_eq!(a.samples().len(), 8);
        for (i, s) in a.samples().iter().enumerate() {
            assert_eq!(s.depth.len(), INPUT_HEIGHT * INPUT_WIDTH);
            assert!(s.depth.iter().all(|d| (0.0..=1.0).contains(d)));
            // The camera is clear of obstacles, the body-frame vectors keep their lengths.
            let (d, g) = a.sdf(s.world, s.position);
            assert!(d >= 0.6 - 1e-4, "{d}");
            assert!((Vec3::from_array(g).length() - 1.0).abs() < 1e-3);
            let q = Quat::from_array(s.attitude);
            assert!((q.length() - 1.0).abs() < 1e-5);
            let f = a.goal_field(i).unwrap();
            let goal_w = Vec3::from_array(f.goal());
            let goal_b = q.inverse() * (goal_w - Vec3::from_array(s.position));
            assert!((goal_b - Vec3::from_array(s.goal)).length() < 1e-3);
            // The cost-to-go is at least the Euclidean distance (minus grid error) and is
            // defined at the start.
            let (c, grad) = a.goal_cost(i, s.position).unwrap();
            let e = (goal_w - Vec3::from_array(s.position)).length();
            assert!(c >= e - 0.1, "{c} < euclid {e}");
            assert!(Vec3::from_array(grad).length() > 0.5, "{grad:?}");
        }
        // Far off the grid: no field.
        assert!(a.goal_cost(0, [1e3, 0.0, 1.0]).is_none());
        assert!(a.goal_cost(99, [0.0, 0.0, 1.0]).is_none());
    }

    #[test]
    fn save_and_load_round_trip() {
        let a = Dataset::tiny(3);
        let dir = std::env::temp_dir().join(format!("yopo-data-test-{}", std::process::id()));
        let path = dir.join("tiny.bin");
        a.save(&path).unwrap();
        let b = Dataset::load(&path).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(a.config(), b.config());
        assert_eq!(a.samples().len(), b.samples().len());
        for (x, y) in a.samples().iter().zip(b.samples()) {
            assert_eq!(x.depth, y.depth);
            assert_eq!((x.vel, x.acc, x.goal), (y.vel, y.acc, y.goal));
            assert_eq!(
                (x.position, x.attitude, x.world),
                (y.position, y.attitude, y.world)
            );
        }
        for i in 0..a.samples().len() {
            assert_eq!(a.goal_field(i), b.goal_field(i));
        }
        // Regenerated worlds give the same distances.
        let p = a.samples()[0].position;
        assert_eq!(a.sdf(0, p), b.sdf(0, p));
        // Truncated and foreign files are refused.
        let mut bytes = Vec::new();
        a.write_to(&mut bytes).unwrap();
        assert!(Dataset::read_from(&mut &bytes[..bytes.len() - 10]).is_err());
        bytes[0] = b'X';
        assert!(Dataset::read_from(&mut &bytes[..]).is_err());
    }

    #[test]
    fn goal_field_bends_around_a_wall() {
        // A hand-built world: one long wall across the way to the goal, with a free end.
        use crate::world::Primitive;
        let mut cfg = Dataset::tiny_config(0);
        cfg.sample_half = 1.0;
        let mut params = cfg.world_params(0);
        params.bounds = Aabb::new(Vec3::new(-12.0, -12.0, 0.0), Vec3::new(12.0, 12.0, 8.0));
        let wall = Primitive::Box {
            center: Vec3::new(5.0, -3.0, 4.0),
            half: Vec3::new(0.15, 6.0, 4.5),
            rot: glam::Mat3::IDENTITY,
        };
        let world = World::from_primitives(params, vec![wall]);
        let raster = SdfRaster::build(&cfg, &world);
        let start = Vec3::new(0.0, 0.0, 2.0);
        let goal = Vec3::new(10.0, 0.0, 2.0);
        let f = GoalField::build(&cfg.fmm, &raster, start, 0.0, goal);
        let (v, g) = f.value(start.to_array()).unwrap();
        // Around the wall's end at y = 3 (plus the inflation): longer than the 10 m line.
        assert!(v > 10.0 + 0.8, "{v}");
        // Descending leads left (+y), around the free end, not into the wall.
        assert!(-g[1] > 0.3 && -g[0] > 0.0, "{g:?}");
        // Far from the wall on the goal side it is (nearly) Euclidean.
        let (v2, _) = f.value([9.0, 0.0, 2.0]).unwrap();
        assert!((v2 - 1.0).abs() < 0.1, "{v2}");
        // The height error adds in quadrature.
        let (v3, g3) = f.value([9.0, 0.0, 3.0]).unwrap();
        assert!((v3 - (v2 * v2 + 1.0).sqrt()).abs() < 1e-4 && g3[2] > 0.0);
        // Inside the (inflated) wall the value is finite and rises from its goal-side face
        // towards its core, so a sample inside is pushed back out.
        let (inside, _) = f.value([5.0, -2.0, 2.0]).unwrap();
        let (face, _) = f.value([5.8, -2.0, 2.0]).unwrap();
        assert!(inside > face + 0.5, "{inside} vs {face}");
    }

    #[test]
    fn goal_field_gradient_matches_finite_differences() {
        let a = Dataset::tiny(11);
        let s = &a.samples()[0];
        let f = a.goal_field(0).unwrap();
        let p = Vec3::from_array(s.position) + Vec3::new(1.03, 0.57, 0.3);
        let (_, g) = f.value(p.to_array()).unwrap();
        let eps = 1e-3;
        for k in 0..3 {
            let mut e = Vec3::ZERO;
            e[k] = eps;
            let (vp, _) = f.value((p + e).to_array()).unwrap();
            let (vm, _) = f.value((p - e).to_array()).unwrap();
            let fd = (vp - vm) / (2.0 * eps);
            assert!((fd - g[k]).abs() < 2e-2, "axis {k}: fd {fd} vs {}", g[k]);
        }
    }
}
