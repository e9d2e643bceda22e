//! Occupancy voxels, and the axis-aligned boxes that cover them exactly.
//!
//! Worlds that are not made of analytic solids — a 3-D Perlin-noise cave, a PLY point cloud or
//! mesh from another tool — are first rasterised into a [`Voxels`] grid (cubes of edge
//! [`Voxels::size`] metres, world frame, z up) and then turned into [`Primitive::Box`]es by
//! [`Voxels::boxes`]: each column's runs of occupied voxels become one tall box, and equal runs
//! in neighbouring columns along x are merged into one. The boxes cover exactly the occupied
//! voxels, so the world's signed distance is exact outside them, as for any other world, with
//! far fewer solids for the world's grid to search than one cube per voxel.

use super::primitive::{Aabb, Primitive};
use glam::{Mat3, Vec3};

/// Most voxels one grid may hold (one byte each).
pub const MAX_VOXELS: usize = 1 << 26;

/// Why a voxel grid cannot be made.
#[derive(Clone, Debug, PartialEq)]
pub enum VoxelError {
    /// The voxel edge is not a finite positive number.
    Size(f32),
    /// The region is empty or not finite.
    Bounds(Aabb),
    /// The region holds more than [`MAX_VOXELS`] voxels of this size.
    TooMany {
        /// Voxels needed.
        voxels: u64,
        /// Voxel edge (m).
        size: f32,
    },
}

impl std::fmt::Display for VoxelError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            VoxelError::Size(s) => write!(f, "voxel size must be finite and positive, got {s} m"),
            VoxelError::Bounds(b) => write!(
                f,
                "the voxel region must be finite with min < max, got {:?}..{:?}",
                b.min, b.max
            ),
            VoxelError::TooMany { voxels, size } => write!(
                f,
                "{voxels} voxels of {size} m is more than {MAX_VOXELS}: use larger voxels"
            ),
        }
    }
}

impl std::error::Error for VoxelError {}

/// A dense occupancy grid over a box of the world.
#[derive(Clone, Debug, PartialEq)]
pub struct Voxels {
    origin: Vec3,
    size: f32,
    dims: [usize; 3],
    occupied: Vec<bool>,
}

impl Voxels {
    /// An empty grid of cubes of edge `size` (m) covering `region` (world frame); the grid
    /// starts at `region.min` and ends at or past `region.max`.
    pub fn new(region: Aabb, size: f32) -> Result<Voxels, VoxelError> {
        if !(size.is_finite() && size > 0.0) {
            return Err(VoxelError::Size(size));
        }
        let extent = region.max - region.min;
        if !(region.min.is_finite() && region.max.is_finite()) || extent.min_element() <= 0.0 {
            return Err(VoxelError::Bounds(region));
        }
        let n = (extent / size).ceil();
        let voxels = n.x as f64 * n.y as f64 * n.z as f64;
        if voxels > MAX_VOXELS as f64 {
            return Err(VoxelError::TooMany {
                voxels: voxels as u64,
                size,
            });
        }
        let dims = [n.x as usize, n.y as usize, n.z as usize];
        Ok(Voxels {
            origin: region.min,
            size,
            dims,
            occupied: vec![false; dims[0] * dims[1] * dims[2]],
        })
    }

    /// Voxel edge (m).
    pub fn size(&self) -> f32 {
        self.size
    }

    /// Voxels along x, y, z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    fn index(&self, [i, j, k]: [usize; 3]) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }

    /// Whether voxel `(i, j, k)` is occupied; `false` outside the grid.
    pub fn get(&self, ijk: [usize; 3]) -> bool {
        ijk.iter().zip(self.dims).all(|(&a, n)| a < n) && self.occupied[self.index(ijk)]
    }

    /// Marks voxel `(i, j, k)` (ignored outside the grid).
    pub fn set(&mut self, ijk: [usize; 3], value: bool) {
        if ijk.iter().zip(self.dims).all(|(&a, n)| a < n) {
            let i = self.index(ijk);
            self.occupied[i] = value;
        }
    }

    /// Centre of voxel `(i, j, k)` (m, world).
    pub fn center(&self, [i, j, k]: [usize; 3]) -> Vec3 {
        self.origin + (Vec3::new(i as f32, j as f32, k as f32) + 0.5) * self.size
    }

    /// The voxel holding `p`, if it is inside the grid.
    pub fn voxel_of(&self, p: Vec3) -> Option<[usize; 3]> {
        let q = ((p - self.origin) / self.size).floor();
        if !q.is_finite() || q.min_element() < 0.0 {
            return None;
        }
        let ijk = [q.x as usize, q.y as usize, q.z as usize];
        ijk.iter()
            .zip(self.dims)
            .all(|(&a, n)| a < n)
            .then_some(ijk)
    }

    /// Every voxel index, x fastest.
    pub fn indices(&self) -> impl Iterator<Item = [usize; 3]> {
        let [nx, ny, nz] = self.dims;
        (0..nz).flat_map(move |k| (0..ny).flat_map(move |j| (0..nx).map(move |i| [i, j, k])))
    }

    /// Occupied voxels.
    pub fn count(&self) -> usize {
        self.occupied.iter().filter(|&&o| o).count()
    }

    /// Marks the voxel of each point; returns how many points fell inside the grid.
    pub fn fill_points(&mut self, points: &[Vec3]) -> usize {
        let mut inside = 0;
        for &p in points {
            if let Some(v) = self.voxel_of(p) {
                self.set(v, true);
                inside += 1;
            }
        }
        inside
    }

    /// Marks every voxel a triangle passes through (sampled at a third of a voxel, so a surface
    /// leaves no holes).
    pub fn fill_triangle(&mut self, [a, b, c]: [Vec3; 3]) {
        let longest = (b - a).length().max((c - b).length()).max((a - c).length());
        let steps = ((longest / (self.size / 3.0)).ceil() as usize).clamp(1, 1 << 12);
        for s in 0..=steps {
            for t in 0..=(steps - s) {
                let (u, v) = (s as f32 / steps as f32, t as f32 / steps as f32);
                let p = a + (b - a) * u + (c - a) * v;
                if let Some(ijk) = self.voxel_of(p) {
                    self.set(ijk, true);
                }
            }
        }
    }

    /// Axis-aligned boxes whose union is the occupied voxels (see the module docs), in a
    /// deterministic order.
    pub fn boxes(&self) -> Vec<Primitive> {
        let [nx, ny, nz] = self.dims;
        // Runs (k0..k1) of occupied voxels per column.
        let runs = |i: usize, j: usize| {
            let mut out: Vec<(usize, usize)> = Vec::new();
            let mut start = None;
            for k in 0..=nz {
                let keep = k < nz && self.get([i, j, k]);
                match (keep, start) {
                    (true, None) => start = Some(k),
                    (false, Some(s)) => {
                        out.push((s, k));
                        start = None;
                    }
                    _ => {}
                }
            }
            out
        };
        let mut boxes = Vec::new();
        for j in 0..ny {
            // Runs open along x: (k0, k1) -> first column i0.
            let mut open: Vec<((usize, usize), usize)> = Vec::new();
            for i in 0..=nx {
                let here = if i < nx { runs(i, j) } else { Vec::new() };
                open.retain(|&(run, i0)| {
                    let continues = here.contains(&run);
                    if !continues {
                        boxes.push(self.run_box([i0, i], j, run));
                    }
                    continues
                });
                for run in here {
                    if !open.iter().any(|&(r, _)| r == run) {
                        open.push((run, i));
                    }
                }
            }
        }
        boxes
    }

    /// The box over columns `i0..i1` of row `j`, voxels `k0..k1`.
    fn run_box(&self, [i0, i1]: [usize; 2], j: usize, (k0, k1): (usize, usize)) -> Primitive {
        let lo = self.origin + Vec3::new(i0 as f32, j as f32, k0 as f32) * self.size;
        let hi = self.origin + Vec3::new(i1 as f32, (j + 1) as f32, k1 as f32) * self.size;
        Primitive::Box {
            center: (lo + hi) * 0.5,
            half: (hi - lo) * 0.5,
            rot: Mat3::IDENTITY,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_voxels(seed: u64, fill: f64) -> Voxels {
        let mut v = Voxels::new(
            Aabb::new(Vec3::new(-1.0, -2.0, 0.0), Vec3::new(2.0, 1.0, 1.5)),
            0.25,
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let all: Vec<[usize; 3]> = v.indices().collect();
        for ijk in all {
            if rng.random_bool(fill) {
                v.set(ijk, true);
            }
        }
        v
    }

    /// Brute-force distance to the union of all occupied voxel cubes.
    fn voxel_sdf(v: &Voxels, p: Vec3) -> f32 {
        v.indices()
            .filter(|&ijk| v.get(ijk))
            .map(|ijk| {
                let c = v.center(ijk);
                Primitive::Box {
                    center: c,
                    half: Vec3::splat(v.size() * 0.5),
                    rot: Mat3::IDENTITY,
                }
                .sdf(p)
            })
            .fold(f32::INFINITY, f32::min)
    }

    #[test]
    fn boxes_have_the_voxels_distance_outside() {
        for (seed, fill) in [(1, 0.1), (2, 0.4), (3, 0.8), (4, 1.0)] {
            let v = random_voxels(seed, fill);
            let boxes = v.boxes();
            assert!(
                boxes.len() < v.count().max(1),
                "seed {seed}: merging saves solids"
            );
            let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
            let mut outside = 0;
            for _ in 0..400 {
                let p = Vec3::new(
                    rng.random_range(-2.0..3.0),
                    rng.random_range(-3.0..2.0),
                    rng.random_range(-1.0..2.5),
                );
                let want = voxel_sdf(&v, p);
                let got = boxes.iter().map(|b| b.sdf(p)).fold(f32::INFINITY, f32::min);
                if want > 1e-4 {
                    outside += 1;
                    assert!(
                        (got - want).abs() < 1e-5,
                        "seed {seed} at {p}: {got} vs {want}"
                    );
                } else {
                    assert!(
                        got <= 1e-4,
                        "seed {seed} at {p}: inside stays inside ({got})"
                    );
                }
            }
            assert!(outside > 20, "seed {seed}: the check saw outside points");
        }
    }

    #[test]
    fn points_and_triangles_mark_their_voxels() {
        let mut v = Voxels::new(Aabb::new(Vec3::ZERO, Vec3::splat(4.0)), 0.5).unwrap();
        assert_eq!(v.dims(), [8, 8, 8]);
        let pts = [
            Vec3::new(0.1, 0.1, 0.1),
            Vec3::new(3.9, 3.9, 3.9),
            Vec3::new(5.0, 1.0, 1.0),
        ];
        assert_eq!(v.fill_points(&pts), 2);
        assert!(v.get([0, 0, 0]) && v.get([7, 7, 7]) && v.count() == 2);
        // A triangle across the z = 2.2 plane marks a hole-free layer under it.
        let mut w = Voxels::new(Aabb::new(Vec3::ZERO, Vec3::splat(4.0)), 0.5).unwrap();
        w.fill_triangle([
            Vec3::new(0.0, 0.0, 2.2),
            Vec3::new(4.0, 0.0, 2.2),
            Vec3::new(0.0, 4.0, 2.2),
        ]);
        for i in 0..8 {
            for j in 0..(7 - i) {
                assert!(w.get([i, j, 4]), "voxel {i},{j} under the triangle");
            }
        }
        assert!(w.indices().all(|[_, _, k]| k == 4 || !w.get([0, 0, k])));
    }

    #[test]
    fn bad_grids_are_refused() {
        let b = Aabb::new(Vec3::ZERO, Vec3::ONE);
        assert_eq!(Voxels::new(b, 0.0), Err(VoxelError::Size(0.0)));
        assert!(matches!(Voxels::new(b, f32::NAN), Err(VoxelError::Size(_))));
        let flat = Aabb::new(Vec3::ZERO, Vec3::new(1.0, 1.0, 0.0));
        assert_eq!(Voxels::new(flat, 0.1), Err(VoxelError::Bounds(flat)));
        let big = Aabb::new(Vec3::ZERO, Vec3::splat(1000.0));
        let e = Voxels::new(big, 0.1).unwrap_err();
        assert!(matches!(e, VoxelError::TooMany { .. }));
        assert!(e.to_string().contains("use larger voxels"));
    }
}
