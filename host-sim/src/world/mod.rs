//! Seeded procedural worlds with an exact signed distance.
//!
//! A [`World`] is a union of analytic solids ([`Primitive`]: spheres, capsules, capped
//! cylinders, oriented boxes) plus an optional ground half-space (solid below `z = ground`)
//! and ceiling (solid above `z = ceiling`). Its signed distance is the minimum of the parts'
//! exact distances — exact outside every solid, a lower bound of the depth inside — and its
//! gradient is the analytic gradient of the closest part.
//!
//! Worlds that are not analytic — the Perlin-noise kind, maps read from PLY files
//! ([`map`]) — are voxelised and enter as merged axis-aligned boxes ([`voxel`]).
//!
//! Worlds are generated from a [`WorldParams`] (maze kind after the upstream simulator's maze
//! types, seed, density multiplier, bounds, ground, ceiling). The same parameters give the
//! same world (ChaCha8 stream, f32 arithmetic; the few `sin`/`cos`/`atan2` calls come from
//! the platform's math library, so bit-identity across platforms holds where it agrees).
//! Points listed in [`WorldParams::free_points`] (start (0,0,2), goals (20,0,2), (40,0,2) and
//! the upstream switching goal (10,15,2)) keep at least [`WorldParams::clear_radius`] of free
//! space, so episodes start and end in the open.
//!
//! Frames: world frame, right-handed, z up, metres. The default arena spans
//! x in [-5, 50], y in [-20, 20], z in [0, 8].
//!
//! ```
//! use glam::{Quat, Vec3};
//! use yopo_core::config::PlannerConfig;
//! use yopo_core::preprocess::PreprocessConfig;
//! use yopo_host::world::camera::{DepthCamera, SIM_ENCODING};
//! use yopo_host::world::{MazeKind, World, WorldParams, START};
//!
//! let world = World::generate(&WorldParams::new(MazeKind::Forest, 1));
//! let (d, grad) = world.sdf_grad(Vec3::new(5.0, 1.0, 2.0)); // metres, unit gradient
//! assert!(grad.is_normalized() && d.is_finite());
//! assert!(world.sdf(START) >= 2.0); // the start keeps its free region
//!
//! let frame = DepthCamera::upstream().render(&world, START, Quat::IDENTITY);
//! assert_eq!(frame.millimetres.len(), 160 * 90); // 16UC1, 0 = no return
//! let pre = PreprocessConfig::from_planner(&PlannerConfig::UPSTREAM);
//! let input = frame.network_frame(SIM_ENCODING, &pre)?; // the core's own preprocessing
//! assert_eq!(input.len(), 160 * 96); // what the network consumes
//! # Ok::<(), anyhow::Error>(())
//! ```
//!
//! Queries go through a uniform x-y [`grid::Grid`]; [`World::sdf`] searches rings of cells
//! outwards until the best distance found is no larger than the distance to any unvisited
//! cell, so it returns bit-for-bit the brute-force minimum ([`World::sdf_brute`]).

pub mod camera;
mod generate;
pub mod grid;
pub mod map;
pub mod picture;
pub mod ply;
pub mod primitive;
pub mod voxel;

pub use primitive::{Aabb, Footprint, Obstacle, Primitive};

use glam::Vec3;
use grid::Grid;

/// The upstream simulator's maze types that the current policy supports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MazeKind {
    /// Vertical trunks (capped cylinders) with spherical canopies (upstream maze 5).
    Forest,
    /// Vertical columns, cylinders and boxes, floor to top (upstream maze 2).
    Columns,
    /// Long walls across the flight direction with gaps (upstream maze 7).
    Walls,
    /// Cluttered 3-D field of spheres, boxes and capsules at all heights under a ceiling.
    Cave,
    /// Blobs where 3-D Perlin noise (two octaves, 5 m features) is above the level that fills
    /// 12 % of the arena per unit density, in 0.5 m voxels (after upstream maze 1).
    Perlin,
}

impl MazeKind {
    /// All kinds.
    pub const ALL: [MazeKind; 5] = [
        MazeKind::Forest,
        MazeKind::Columns,
        MazeKind::Walls,
        MazeKind::Cave,
        MazeKind::Perlin,
    ];

    /// The kinds of the benchmark suites and of the training datasets, in benchmark order;
    /// [`MazeKind::Perlin`] is flown on its own, as a world the shipped model never trained in.
    pub const BENCHMARK: [MazeKind; 4] = [
        MazeKind::Forest,
        MazeKind::Columns,
        MazeKind::Walls,
        MazeKind::Cave,
    ];

    /// Lower-case name (as on the command line).
    pub fn name(self) -> &'static str {
        match self {
            MazeKind::Forest => "forest",
            MazeKind::Columns => "columns",
            MazeKind::Walls => "walls",
            MazeKind::Cave => "cave",
            MazeKind::Perlin => "perlin",
        }
    }
}

impl MazeKind {
    /// Lower-case names of [`MazeKind::ALL`], in the same order.
    pub const NAMES: [&'static str; 5] = ["forest", "columns", "walls", "cave", "perlin"];
}

impl std::str::FromStr for MazeKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        MazeKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown world kind {s:?} (one of: {})",
                    MazeKind::NAMES.join(", ")
                )
            })
    }
}

impl std::fmt::Display for MazeKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Everything a world is generated from.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldParams {
    /// Maze type.
    pub kind: MazeKind,
    /// Seed of the generator (ChaCha8).
    pub seed: u64,
    /// Obstacle density multiplier; 1.0 is the nominal density of the kind (forest: one tree
    /// per 16 m^2; columns: one per 20 m^2; walls: one wall per 8 m of x; cave: one solid per
    /// 30 m^3).
    pub density: f32,
    /// Region obstacles are placed in (m). Its top is the height of columns and walls.
    pub bounds: Aabb,
    /// Ground height (m), solid below; `None` for no ground.
    pub ground: Option<f32>,
    /// Ceiling height (m), solid above; `None` for an open sky.
    pub ceiling: Option<f32>,
    /// Points that keep free space around them (start, goals).
    pub free_points: Vec<Vec3>,
    /// Free radius around each of [`WorldParams::free_points`] (m).
    pub clear_radius: f32,
    /// Edge of the acceleration grid cells (m).
    pub cell_size: f32,
}

/// Start position of the upstream benchmark protocol (m, world).
pub const START: Vec3 = Vec3::new(0.0, 0.0, 2.0);
/// Straight goal of the upstream benchmark protocol (m, world).
pub const GOAL: Vec3 = Vec3::new(20.0, 0.0, 2.0);
/// Goal the upstream "dynamic" scenario switches to at 2.5 s (m, world).
pub const SWITCH_GOAL: Vec3 = Vec3::new(10.0, 15.0, 2.0);
/// A farther straight goal (m, world).
pub const FAR_GOAL: Vec3 = Vec3::new(40.0, 0.0, 2.0);

impl WorldParams {
    /// Defaults for `kind` with `seed`: nominal density, the default arena, ground at 0, a
    /// ceiling at 8 m for the cave only.
    pub fn new(kind: MazeKind, seed: u64) -> Self {
        Self {
            kind,
            seed,
            density: 1.0,
            bounds: Aabb::new(Vec3::new(-5.0, -20.0, 0.0), Vec3::new(50.0, 20.0, 8.0)),
            ground: Some(0.0),
            ceiling: (kind == MazeKind::Cave).then_some(8.0),
            free_points: vec![START, GOAL, SWITCH_GOAL, FAR_GOAL],
            clear_radius: 2.5,
            cell_size: 2.0,
        }
    }
}

/// Why a [`WorldParams`] cannot be generated.
#[derive(Clone, Debug, PartialEq)]
pub enum WorldParamsError {
    /// `density` is not a finite positive number.
    Density(f32),
    /// `bounds` is empty or not finite in x or y.
    Bounds(Aabb),
    /// The ceiling is not above the ground.
    CeilingBelowGround {
        /// Ground height (m).
        ground: f32,
        /// Ceiling height (m).
        ceiling: f32,
    },
    /// `cell_size` is not a finite positive number, or gives more than 2^24 cells.
    CellSize(f32),
    /// `clear_radius` is negative or not finite.
    ClearRadius(f32),
}

impl std::fmt::Display for WorldParamsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Density(d) => write!(f, "density must be finite and positive, got {d}"),
            Self::Bounds(b) => write!(
                f,
                "bounds must be finite with min < max in x and y, got {b:?}"
            ),
            Self::CeilingBelowGround { ground, ceiling } => {
                write!(f, "ceiling {ceiling} m must be above the ground {ground} m")
            }
            Self::CellSize(c) => write!(
                f,
                "cell size must be finite, positive and give at most 2^24 cells, got {c}"
            ),
            Self::ClearRadius(r) => write!(f, "clear radius must be finite and >= 0, got {r}"),
        }
    }
}

impl std::error::Error for WorldParamsError {}

impl WorldParams {
    /// Check that a world can be generated from these parameters.
    pub fn validate(&self) -> Result<(), WorldParamsError> {
        if !(self.density.is_finite() && self.density > 0.0) {
            return Err(WorldParamsError::Density(self.density));
        }
        let b = self.bounds;
        let finite = b.min.is_finite() && b.max.is_finite();
        if !finite || b.min.x >= b.max.x || b.min.y >= b.max.y || b.min.z > b.max.z {
            return Err(WorldParamsError::Bounds(b));
        }
        if let (Some(ground), Some(ceiling)) = (self.ground, self.ceiling) {
            if ceiling.partial_cmp(&ground) != Some(std::cmp::Ordering::Greater) {
                return Err(WorldParamsError::CeilingBelowGround { ground, ceiling });
            }
        }
        let cells = ((b.max.x - b.min.x) / self.cell_size).ceil()
            * ((b.max.y - b.min.y) / self.cell_size).ceil();
        if !(self.cell_size.is_finite() && self.cell_size > 0.0 && cells <= (1u32 << 24) as f32) {
            return Err(WorldParamsError::CellSize(self.cell_size));
        }
        if !(self.clear_radius.is_finite() && self.clear_radius >= 0.0) {
            return Err(WorldParamsError::ClearRadius(self.clear_radius));
        }
        Ok(())
    }
}

/// Which part of the world is closest to a query point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// Index into [`World::primitives`].
    Primitive(usize),
    /// The ground half-space.
    Ground,
    /// The ceiling half-space.
    Ceiling,
}

impl Part {
    fn rank(self) -> usize {
        match self {
            Part::Primitive(i) => i,
            Part::Ground => usize::MAX - 1,
            Part::Ceiling => usize::MAX,
        }
    }
}

/// Closest-part accumulator with a deterministic tie-break (lower rank wins).
#[derive(Clone, Copy)]
struct Best {
    d: f32,
    part: Part,
}

impl Best {
    fn offer(&mut self, d: f32, part: Part) {
        if d < self.d || (d == self.d && part.rank() < self.part.rank()) {
            self.d = d;
            self.part = part;
        }
    }
}

/// A generated (or hand-built) world.
#[derive(Clone, Debug)]
pub struct World {
    params: WorldParams,
    primitives: Vec<Primitive>,
    aabbs: Vec<Aabb>,
    /// Bounding ball (centre, radius) of each primitive: a cheap lower bound of its distance.
    balls: Vec<(Vec3, f32)>,
    grid: Grid,
}

impl World {
    /// Generate the world described by `params`.
    pub fn try_generate(params: &WorldParams) -> Result<World, WorldParamsError> {
        params.validate()?;
        let prims = generate::generate(params);
        Ok(World::from_primitives(params.clone(), prims))
    }

    /// [`World::try_generate`] for parameters known to be valid (such as
    /// [`WorldParams::new`]'s, with any positive density).
    ///
    /// # Panics
    /// If `params` fails [`WorldParams::validate`].
    pub fn generate(params: &WorldParams) -> World {
        match World::try_generate(params) {
            Ok(w) => w,
            Err(e) => panic!("invalid world parameters: {e}"),
        }
    }

    /// A world made of the given primitives (plus `params`' ground and ceiling); `params.kind`
    /// and `params.seed` are then only labels.
    pub fn from_primitives(params: WorldParams, primitives: Vec<Primitive>) -> World {
        let aabbs: Vec<Aabb> = primitives.iter().map(Primitive::aabb).collect();
        let balls = primitives.iter().map(Primitive::bounding_ball).collect();
        let extent = aabbs.iter().fold(params.bounds, |acc, b| acc.union(b));
        let grid = Grid::build(extent, params.cell_size, &aabbs);
        World {
            params,
            primitives,
            aabbs,
            balls,
            grid,
        }
    }

    /// The parameters this world was made from.
    pub fn params(&self) -> &WorldParams {
        &self.params
    }

    /// Region the obstacles were placed in (m).
    pub fn bounds(&self) -> Aabb {
        self.params.bounds
    }

    /// Ground height (m), if any.
    pub fn ground(&self) -> Option<f32> {
        self.params.ground
    }

    /// Ceiling height (m), if any.
    pub fn ceiling(&self) -> Option<f32> {
        self.params.ceiling
    }

    /// The solids (world frame).
    pub fn primitives(&self) -> &[Primitive] {
        &self.primitives
    }

    /// Bounding boxes of [`World::primitives`], same order.
    pub fn aabbs(&self) -> &[Aabb] {
        &self.aabbs
    }

    /// The acceleration grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Footprints and height ranges of the solids, for top-down plots.
    pub fn obstacles(&self) -> Vec<Obstacle> {
        self.primitives.iter().map(Primitive::obstacle).collect()
    }

    fn planes(&self, p: Vec3, best: &mut Best) {
        if let Some(g) = self.params.ground {
            best.offer(p.z - g, Part::Ground);
        }
        if let Some(c) = self.params.ceiling {
            best.offer(c - p.z, Part::Ceiling);
        }
    }

    fn closest(&self, p: Vec3) -> Best {
        let mut best = Best {
            d: f32::INFINITY,
            part: Part::Ceiling,
        };
        self.planes(p, &mut best);
        let (cx, cy) = self.grid.cell_of(p);
        let mut k = 0;
        loop {
            self.grid.for_ring(cx, cy, k, |i| {
                let i = i as usize;
                // Skip solids whose bounding ball is clearly farther than the best so far (the
                // margin covers rounding, so the result stays the brute-force minimum).
                let (c, r) = self.balls[i];
                if (p - c).length() - r > best.d + 1e-4 * (1.0 + best.d.abs()) {
                    return;
                }
                best.offer(self.primitives[i].sdf(p), Part::Primitive(i));
            });
            if self.grid.ring_covers_all(cx, cy, k) || best.d <= self.grid.ring_bound(p, cx, cy, k)
            {
                return best;
            }
            k += 1;
        }
    }

    fn closest_brute(&self, p: Vec3) -> Best {
        let mut best = Best {
            d: f32::INFINITY,
            part: Part::Ceiling,
        };
        self.planes(p, &mut best);
        for (i, prim) in self.primitives.iter().enumerate() {
            best.offer(prim.sdf(p), Part::Primitive(i));
        }
        best
    }

    /// Signed distance at `p` (m, negative inside a solid); `+inf` in an empty world.
    pub fn sdf(&self, p: Vec3) -> f32 {
        self.closest(p).d
    }

    /// Signed distance and the closest part.
    pub fn sdf_part(&self, p: Vec3) -> (f32, Part) {
        let b = self.closest(p);
        (b.d, b.part)
    }

    /// Signed distance and its gradient (unit, away from the closest part).
    pub fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        let b = self.closest(p);
        (b.d, self.part_grad(b.part, p))
    }

    fn part_grad(&self, part: Part, p: Vec3) -> Vec3 {
        match part {
            Part::Primitive(i) => self.primitives[i].sdf_grad(p).1,
            Part::Ground => Vec3::Z,
            Part::Ceiling => Vec3::NEG_Z,
        }
    }

    /// [`World::sdf`] by visiting every primitive (the reference for tests).
    pub fn sdf_brute(&self, p: Vec3) -> f32 {
        self.closest_brute(p).d
    }

    /// [`World::sdf_grad`] by visiting every primitive (the reference for tests).
    pub fn sdf_grad_brute(&self, p: Vec3) -> (f32, Vec3) {
        let b = self.closest_brute(p);
        (b.d, self.part_grad(b.part, p))
    }

    fn planes_hit(&self, o: Vec3, d: Vec3) -> Option<f32> {
        let mut best: Option<f32> = None;
        let mut offer = |t: f32| best = Some(best.map_or(t, |b: f32| b.min(t)));
        if let Some(g) = self.params.ground {
            if o.z <= g {
                offer(0.0);
            } else if d.z < 0.0 {
                offer((g - o.z) / d.z);
            }
        }
        if let Some(c) = self.params.ceiling {
            if o.z >= c {
                offer(0.0);
            } else if d.z > 0.0 {
                offer((c - o.z) / d.z);
            }
        }
        best
    }

    /// First hit of the ray `o + t d` (`d` need not be unit) with `0 <= t <= t_max`: the ray
    /// parameter `t`, `Some(0.0)` when `o` is inside a solid. Walks the grid cells the ray
    /// crosses (2-D DDA) and stops at the first cell that ends beyond the best hit.
    pub fn raycast(&self, o: Vec3, d: Vec3, t_max: f32) -> Option<f32> {
        let mut best = self.planes_hit(o, d).filter(|&t| t <= t_max);
        let g = &self.grid;
        let (mut ix, mut iy) = g.cell_of(o);
        let (nx, ny) = g.dims();
        let s = g.cell_size();
        let step_x: i64 = if d.x > 0.0 { 1 } else { -1 };
        let step_y: i64 = if d.y > 0.0 { 1 } else { -1 };
        // Ray parameter at which the ray crosses the next x (y) cell border, and per cell.
        let next_border = |i: i64, step: i64, o: f32, d: f32, origin: f32| -> (f32, f32) {
            if d == 0.0 {
                return (f32::INFINITY, f32::INFINITY);
            }
            let edge = origin + (i + i64::from(step > 0)) as f32 * s;
            (((edge - o) / d).max(0.0), s / d.abs())
        };
        let (mut tx, dtx) = next_border(ix, step_x, o.x, d.x, g.x0);
        let (mut ty, dty) = next_border(iy, step_y, o.y, d.y, g.y0);
        let mut t_cell_start = 0.0f32;
        loop {
            if best.is_some_and(|b| b <= t_cell_start) || t_cell_start > t_max {
                break;
            }
            for &i in g.cell_items(ix, iy) {
                if let Some(t) = self.primitives[i as usize].intersect(o, d) {
                    if t <= t_max && best.is_none_or(|b| t < b) {
                        best = Some(t);
                    }
                }
            }
            // Leaving the grid in the direction of travel: nothing more to find.
            let outside_x = (ix < 0 && step_x < 0) || (ix >= nx && step_x > 0);
            let outside_y = (iy < 0 && step_y < 0) || (iy >= ny && step_y > 0);
            if outside_x || outside_y || (tx.is_infinite() && ty.is_infinite()) {
                break;
            }
            if tx < ty {
                t_cell_start = tx;
                tx += dtx;
                ix += step_x;
            } else {
                t_cell_start = ty;
                ty += dty;
                iy += step_y;
            }
        }
        best
    }

    /// [`World::raycast`] against every primitive (the reference for tests).
    pub fn raycast_brute(&self, o: Vec3, d: Vec3, t_max: f32) -> Option<f32> {
        let mut best = self.planes_hit(o, d).filter(|&t| t <= t_max);
        for prim in &self.primitives {
            if let Some(t) = prim.intersect(o, d) {
                if t <= t_max && best.is_none_or(|b| t < b) {
                    best = Some(t);
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_point(rng: &mut ChaCha8Rng, b: &Aabb) -> Vec3 {
        // Also sample a margin outside the arena.
        let lo = b.min - Vec3::new(8.0, 8.0, 1.0);
        let hi = b.max + Vec3::new(8.0, 8.0, 2.0);
        Vec3::new(
            rng.random_range(lo.x..hi.x),
            rng.random_range(lo.y..hi.y),
            rng.random_range(lo.z..hi.z),
        )
    }

    #[test]
    fn sdf_equals_brute_force_in_every_kind() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for kind in MazeKind::ALL {
            for seed in [1, 2] {
                let w = World::generate(&WorldParams::new(kind, seed));
                assert!(
                    w.primitives().len() > 10,
                    "{kind}: {} primitives",
                    w.primitives().len()
                );
                for _ in 0..3000 {
                    let p = random_point(&mut rng, &w.bounds());
                    let (d, g) = w.sdf_grad(p);
                    let (db, gb) = w.sdf_grad_brute(p);
                    assert_eq!(d.to_bits(), db.to_bits(), "{kind} seed {seed} at {p}");
                    assert_eq!(g, gb, "{kind} seed {seed} at {p}");
                    assert_eq!(w.sdf(p).to_bits(), d.to_bits());
                }
            }
        }
    }

    /// The same check at scale: `cargo test --release -p yopo-host -- --ignored`.
    #[test]
    #[ignore = "long; run in release"]
    fn sdf_and_raycast_equal_brute_force_at_scale() {
        let mut rng = ChaCha8Rng::seed_from_u64(70);
        for kind in MazeKind::ALL {
            for seed in 0..5 {
                let mut p = WorldParams::new(kind, seed);
                p.density = [0.5, 1.0, 2.0][seed as usize % 3];
                let w = World::generate(&p);
                for _ in 0..40_000 {
                    let q = random_point(&mut rng, &w.bounds());
                    let (d, g) = w.sdf_grad(q);
                    let (db, gb) = w.sdf_grad_brute(q);
                    assert_eq!(
                        (d.to_bits(), g),
                        (db.to_bits(), gb),
                        "{kind} seed {seed} at {q}"
                    );
                    let dir = Vec3::new(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-0.5..0.5),
                    );
                    assert_eq!(
                        w.raycast(q, dir, 30.0),
                        w.raycast_brute(q, dir, 30.0),
                        "{kind} {q} {dir}"
                    );
                }
            }
        }
    }

    #[test]
    fn world_gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let h = 1e-3;
        for kind in MazeKind::ALL {
            let w = World::generate(&WorldParams::new(kind, 3));
            let mut checked = 0;
            for _ in 0..1000 {
                let p = random_point(&mut rng, &w.bounds());
                let (_, g) = w.sdf_grad(p);
                let fd = Vec3::new(
                    w.sdf(p + Vec3::X * h) - w.sdf(p - Vec3::X * h),
                    w.sdf(p + Vec3::Y * h) - w.sdf(p - Vec3::Y * h),
                    w.sdf(p + Vec3::Z * h) - w.sdf(p - Vec3::Z * h),
                ) / (2.0 * h);
                if (fd.length() - 1.0).abs() > 1e-2 {
                    continue; // medial set: two parts equally close
                }
                checked += 1;
                assert!((fd - g).length() < 2e-2, "{kind} at {p}: g={g} fd={fd}");
            }
            assert!(checked > 800, "{kind}: {checked}");
        }
    }

    #[test]
    fn raycast_equals_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for kind in MazeKind::ALL {
            let w = World::generate(&WorldParams::new(kind, 4));
            let mut hits = 0;
            for _ in 0..1500 {
                let o = random_point(&mut rng, &w.bounds());
                let d = Vec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-0.3..0.3),
                );
                let a = w.raycast(o, d, 30.0);
                let b = w.raycast_brute(o, d, 30.0);
                assert_eq!(a, b, "{kind} o={o} d={d}");
                hits += usize::from(a.is_some_and(|t| t > 0.0));
            }
            assert!(hits > 300, "{kind}: {hits}");
        }
    }

    #[test]
    fn same_seed_same_world_and_free_points_are_free() {
        for kind in MazeKind::ALL {
            let p = WorldParams::new(kind, 11);
            let a = World::generate(&p);
            let b = World::generate(&p);
            assert_eq!(a.primitives(), b.primitives());
            let c = World::generate(&WorldParams::new(kind, 12));
            assert_ne!(a.primitives(), c.primitives());
            for &q in &p.free_points {
                let d = a
                    .primitives()
                    .iter()
                    .map(|s| s.sdf(q))
                    .fold(f32::INFINITY, f32::min);
                assert!(d >= p.clear_radius, "{kind}: {q} has {d}");
            }
            // Everything lies in the arena (x-y), so plots and grids agree.
            for bb in a.aabbs() {
                assert!(bb.max.x > p.bounds.min.x - 3.0 && bb.min.x < p.bounds.max.x + 3.0);
            }
        }
    }

    #[test]
    fn density_scales_obstacle_count() {
        for kind in MazeKind::ALL {
            let mut lo = WorldParams::new(kind, 5);
            lo.density = 0.5;
            let mut hi = lo.clone();
            hi.density = 1.5;
            let (nl, nh) = (
                World::generate(&lo).primitives().len(),
                World::generate(&hi).primitives().len(),
            );
            assert!(nh > nl, "{kind}: {nl} vs {nh}");
        }
    }

    #[test]
    fn invalid_parameters_are_rejected() {
        let ok = WorldParams::new(MazeKind::Cave, 1);
        assert_eq!(ok.validate(), Ok(()));
        let mut p = ok.clone();
        p.density = 0.0;
        assert_eq!(
            World::try_generate(&p).err(),
            Some(WorldParamsError::Density(0.0))
        );
        let mut p = ok.clone();
        p.bounds.max.x = p.bounds.min.x;
        assert!(matches!(p.validate(), Err(WorldParamsError::Bounds(_))));
        let mut p = ok.clone();
        p.ceiling = Some(-1.0);
        assert!(matches!(
            p.validate(),
            Err(WorldParamsError::CeilingBelowGround { .. })
        ));
        let mut p = ok.clone();
        p.cell_size = 1e-6;
        assert!(matches!(p.validate(), Err(WorldParamsError::CellSize(_))));
        let mut p = ok;
        p.clear_radius = f32::NAN;
        assert!(matches!(
            p.validate(),
            Err(WorldParamsError::ClearRadius(_))
        ));
    }

    #[test]
    fn planes_bound_the_distance() {
        let mut p = WorldParams::new(MazeKind::Forest, 1);
        p.ceiling = Some(6.0);
        let w = World::from_primitives(p, vec![]);
        assert_eq!(w.sdf_grad(Vec3::new(1.0, 2.0, 1.5)), (1.5, Vec3::Z));
        assert_eq!(w.sdf_grad(Vec3::new(1.0, 2.0, 5.0)), (1.0, Vec3::NEG_Z));
        assert_eq!(
            w.raycast(Vec3::new(0.0, 0.0, 2.0), Vec3::new(1.0, 0.0, -0.5), 100.0),
            Some(4.0)
        );
    }
}
