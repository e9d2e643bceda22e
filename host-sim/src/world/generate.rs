//! Procedural generators, one per [`MazeKind`]. All sizes in metres, world frame (z up).
//!
//! Each generator draws from one ChaCha8 stream seeded with [`WorldParams::seed`], places
//! obstacles in [`WorldParams::bounds`] and drops any solid that comes closer than
//! [`WorldParams::clear_radius`] to a free point. Vertical obstacles start 0.2 m below the
//! ground so that no sliver of free space opens under them.

use super::primitive::{Aabb, Primitive};
use super::voxel::Voxels;
use super::{MazeKind, WorldParams};
use glam::{Mat3, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Solids of the world described by `p`.
pub(super) fn generate(p: &WorldParams) -> Vec<Primitive> {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let mut out = match p.kind {
        MazeKind::Forest => forest(p, &mut rng),
        MazeKind::Columns => columns(p, &mut rng),
        MazeKind::Walls => walls(p, &mut rng),
        MazeKind::Cave => cave(p, &mut rng),
        MazeKind::Perlin => perlin(p),
    };
    out.retain(|s| p.free_points.iter().all(|&q| s.sdf(q) >= p.clear_radius));
    out
}

fn floor_z(p: &WorldParams) -> f32 {
    p.ground.unwrap_or(p.bounds.min.z) - 0.2
}

fn top_z(p: &WorldParams) -> f32 {
    p.ceiling.map_or(p.bounds.max.z, |c| c + 0.2)
}

fn area(p: &WorldParams) -> f32 {
    let e = p.bounds.max - p.bounds.min;
    (e.x * e.y).max(0.0)
}

fn count(expected: f32) -> usize {
    expected.max(0.0).round() as usize
}

/// Up to `n` ground points in the arena at least `spacing` apart (dart throwing, bounded
/// attempts): obstacles stay apart so the maze is not a solid block.
fn scatter(p: &WorldParams, rng: &mut ChaCha8Rng, n: usize, spacing: f32) -> Vec<Vec2> {
    let (lo, hi) = (p.bounds.min.truncate(), p.bounds.max.truncate());
    let mut pts: Vec<Vec2> = Vec::with_capacity(n);
    let mut attempts = 0;
    while pts.len() < n && attempts < 30 * n {
        attempts += 1;
        let q = Vec2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
        if pts
            .iter()
            .all(|&o| (o - q).length_squared() >= spacing * spacing)
        {
            pts.push(q);
        }
    }
    pts
}

/// Trunks (radius 0.15–0.4 m, 4–8 m tall) with one or two canopy balls (radius 1–2 m) whose
/// lowest point stays above 2.8 m.
fn forest(p: &WorldParams, rng: &mut ChaCha8Rng) -> Vec<Primitive> {
    let d = p.density.max(1e-3);
    let n = count(d * area(p) / 16.0);
    let spacing = 0.6 * (16.0 / d).sqrt();
    let ground = p.ground.unwrap_or(p.bounds.min.z);
    let mut out = Vec::new();
    for q in scatter(p, rng, n, spacing) {
        let r = rng.random_range(0.15..0.4);
        let h = ground + rng.random_range(4.0..8.0);
        out.push(Primitive::Cylinder {
            a: q.extend(floor_z(p)),
            b: q.extend(h),
            radius: r,
        });
        let canopies = rng.random_range(1..=2);
        for _ in 0..canopies {
            let rc: f32 = rng.random_range(1.0..2.0);
            let off = Vec2::new(rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4));
            let z = (h + rng.random_range(-0.5..0.5)).max(ground + 2.8 + rc);
            out.push(Primitive::Sphere {
                center: (q + off).extend(z),
                radius: rc,
            });
        }
    }
    out
}

/// Floor-to-top columns: capped cylinders (radius 0.3–0.8 m) and boxes (half side
/// 0.3–0.7 m, random yaw), half each.
fn columns(p: &WorldParams, rng: &mut ChaCha8Rng) -> Vec<Primitive> {
    let d = p.density.max(1e-3);
    let n = count(d * area(p) / 20.0);
    let spacing = 0.7 * (20.0 / d).sqrt();
    let (z0, z1) = (floor_z(p), top_z(p));
    let mut out = Vec::new();
    for q in scatter(p, rng, n, spacing) {
        if rng.random_bool(0.5) {
            out.push(Primitive::Cylinder {
                a: q.extend(z0),
                b: q.extend(z1),
                radius: rng.random_range(0.3..0.8),
            });
        } else {
            let half = Vec3::new(
                rng.random_range(0.3..0.7),
                rng.random_range(0.3..0.7),
                0.5 * (z1 - z0),
            );
            out.push(Primitive::Box {
                center: q.extend(0.5 * (z0 + z1)),
                half,
                rot: Mat3::from_rotation_z(rng.random_range(0.0..std::f32::consts::PI)),
            });
        }
    }
    out
}

/// Walls across the flight direction every ~8 m of x (jitter +-1.5 m, yaw +-20 deg,
/// 0.2–0.4 m thick, floor to top), each with 2–4 gaps 1.5–3 m wide.
fn walls(p: &WorldParams, rng: &mut ChaCha8Rng) -> Vec<Primitive> {
    let d = p.density.max(1e-3);
    let pitch = 8.0 / d;
    let (z0, z1) = (floor_z(p), top_z(p));
    let (y_lo, y_hi) = (p.bounds.min.y, p.bounds.max.y);
    let mut out = Vec::new();
    let mut x = p.bounds.min.x + 0.5 * pitch;
    while x < p.bounds.max.x {
        let cx = x + rng.random_range(-1.5..1.5);
        x += pitch;
        let yaw: f32 = rng.random_range(-20f32..20.0).to_radians();
        // Wall line through (cx, centre y) with direction (-sin yaw, cos yaw) spanning y.
        let dir = Vec2::new(-yaw.sin(), yaw.cos());
        let mid = Vec2::new(cx, 0.5 * (y_lo + y_hi));
        let len = (y_hi - y_lo) / yaw.cos();
        let thick = rng.random_range(0.2..0.4);
        let gaps = rng.random_range(2..=4);
        let mut cuts: Vec<(f32, f32)> = (0..gaps)
            .map(|_| {
                let w = rng.random_range(1.5..3.0);
                let c = rng.random_range(-0.5 * len..0.5 * len);
                (c - 0.5 * w, c + 0.5 * w)
            })
            .collect();
        cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut s = -0.5 * len;
        let mut pieces = Vec::new();
        for (g0, g1) in cuts {
            if g0 > s {
                pieces.push((s, g0));
            }
            s = s.max(g1);
        }
        if s < 0.5 * len {
            pieces.push((s, 0.5 * len));
        }
        for (s0, s1) in pieces {
            if s1 - s0 < 0.1 {
                continue;
            }
            let c = mid + dir * (0.5 * (s0 + s1));
            out.push(Primitive::Box {
                center: c.extend(0.5 * (z0 + z1)),
                half: Vec3::new(0.5 * (s1 - s0), 0.5 * thick, 0.5 * (z1 - z0)),
                rot: Mat3::from_rotation_z(dir.y.atan2(dir.x)),
            });
        }
    }
    out
}

/// A cluttered 3-D field between ground and ceiling: balls (radius 0.3–1.2 m), boxes (half
/// sides 0.2–1.0 m, random orientation) and capsules (length 0.5–3 m, radius 0.15–0.5 m,
/// random direction), one per 30 m^3 at nominal density.
fn cave(p: &WorldParams, rng: &mut ChaCha8Rng) -> Vec<Primitive> {
    let d = p.density.max(1e-3);
    let z_lo = p.ground.unwrap_or(p.bounds.min.z);
    let z_hi = p.ceiling.unwrap_or(p.bounds.max.z).max(z_lo + 0.5);
    let n = count(d * area(p) * (z_hi - z_lo) / 30.0);
    let (lo, hi) = (p.bounds.min, p.bounds.max);
    let mut out = Vec::with_capacity(n);
    let unit = |rng: &mut ChaCha8Rng| loop {
        let v = Vec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let l = v.length();
        if l > 0.1 && l <= 1.0 {
            return v / l;
        }
    };
    for _ in 0..n {
        let c = Vec3::new(
            rng.random_range(lo.x..hi.x),
            rng.random_range(lo.y..hi.y),
            rng.random_range(z_lo..z_hi),
        );
        match rng.random_range(0..3) {
            0 => out.push(Primitive::Sphere {
                center: c,
                radius: rng.random_range(0.3..1.2),
            }),
            1 => {
                let axis = unit(rng);
                let angle = rng.random_range(0.0..std::f32::consts::PI);
                out.push(Primitive::Box {
                    center: c,
                    half: Vec3::new(
                        rng.random_range(0.2..1.0),
                        rng.random_range(0.2..1.0),
                        rng.random_range(0.2..1.0),
                    ),
                    rot: Mat3::from_axis_angle(axis, angle),
                });
            }
            _ => {
                let dir = unit(rng);
                let half_len = 0.5 * rng.random_range(0.5..3.0);
                out.push(Primitive::Capsule {
                    a: c - dir * half_len,
                    b: c + dir * half_len,
                    radius: rng.random_range(0.15..0.5),
                });
            }
        }
    }
    out
}

/// Edge of the Perlin world's voxels (m).
const PERLIN_VOXEL: f32 = 0.5;

/// Voxels of the arena (ground to the top of `bounds`) where two-octave Perlin fBm with 5 m
/// features exceeds the level that fills 12 % of them per unit density (at most 60 %), as
/// merged boxes. Voxels that could come within the clear radius of a free point stay empty.
fn perlin(p: &WorldParams) -> Vec<Primitive> {
    use noise::{Fbm, MultiFractal, NoiseFn, Perlin};
    let z_lo = p.ground.unwrap_or(p.bounds.min.z);
    let z_hi = p.ceiling.unwrap_or(p.bounds.max.z);
    // The lattice starts 0.37 voxel below the ground: no face at a round height such as the
    // 2 m flight height, where a level ray would only graze it.
    let region = Aabb::new(
        p.bounds.min.truncate().extend(z_lo - 0.37 * PERLIN_VOXEL),
        p.bounds.max.truncate().extend(z_hi),
    );
    let Ok(mut voxels) = Voxels::new(region, PERLIN_VOXEL) else {
        return Vec::new();
    };
    let seed = (p.seed as u32) ^ ((p.seed >> 32) as u32);
    let fbm = Fbm::<Perlin>::new(seed)
        .set_octaves(2)
        .set_frequency(1.0 / 5.0);
    let cells: Vec<[usize; 3]> = voxels.indices().collect();
    let values: Vec<f64> = cells
        .iter()
        .map(|&ijk| fbm.get(voxels.center(ijk).as_dvec3().to_array()))
        .collect();
    let fill = (0.12 * f64::from(p.density)).min(0.6);
    let mut sorted = values.clone();
    sorted.sort_by(f64::total_cmp);
    let level = sorted[((1.0 - fill) * (sorted.len() - 1) as f64) as usize];
    let keep_out = p.clear_radius + PERLIN_VOXEL * 0.5 * 3f32.sqrt();
    for (&ijk, &v) in cells.iter().zip(&values) {
        let c = voxels.center(ijk);
        if v > level && p.free_points.iter().all(|&q| c.distance(q) > keep_out) {
            voxels.set(ijk, true);
        }
    }
    voxels.boxes()
}
