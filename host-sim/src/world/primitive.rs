//! Analytic solid primitives: exact signed distance, its gradient, ray intersection, bounds.
//!
//! Every primitive here has an *exact* Euclidean signed distance (negative inside), so the
//! union of primitives by minimum is a correct lower bound everywhere and exact outside all
//! solids — the property a collision check and a privileged planner need. Ellipsoids and cones
//! are deliberately absent: their closed-form "distances" are only bounds.
//!
//! Ray intersection ([`Primitive::intersect`]) is exact (quadratics and slabs, no sphere
//! tracing) and accepts an unnormalised direction `d`: it returns the ray parameter `t` of the
//! first entry point `o + t d` (`t >= 0`), or `Some(0.0)` when the origin is inside the solid.
//! All quantities are metres in whatever frame the primitive is expressed in.

use glam::{Mat3, Vec2, Vec3};

/// Axis-aligned bounding box (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Minimum corner.
    pub min: Vec3,
    /// Maximum corner.
    pub max: Vec3,
}

impl Aabb {
    /// Box from two corners (any order).
    pub fn new(a: Vec3, b: Vec3) -> Self {
        Self {
            min: a.min(b),
            max: a.max(b),
        }
    }

    /// The 8 corners.
    pub fn corners(&self) -> [Vec3; 8] {
        let (a, b) = (self.min, self.max);
        [
            Vec3::new(a.x, a.y, a.z),
            Vec3::new(b.x, a.y, a.z),
            Vec3::new(a.x, b.y, a.z),
            Vec3::new(b.x, b.y, a.z),
            Vec3::new(a.x, a.y, b.z),
            Vec3::new(b.x, a.y, b.z),
            Vec3::new(a.x, b.y, b.z),
            Vec3::new(b.x, b.y, b.z),
        ]
    }

    /// Euclidean distance from `p` to the box (0 inside).
    pub fn distance(&self, p: Vec3) -> f32 {
        (self.min - p).max(p - self.max).max(Vec3::ZERO).length()
    }

    /// Smallest box containing both.
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }
}

/// A solid primitive. Frames: whatever frame the coordinates are given in (world, z up, for a
/// [`crate::world::World`]; the camera frame inside the renderer).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Primitive {
    /// Ball of `radius` around `center`.
    Sphere {
        /// Centre (m).
        center: Vec3,
        /// Radius (m).
        radius: f32,
    },
    /// All points within `radius` of the segment `a`–`b` (rounded ends).
    Capsule {
        /// Segment start (m).
        a: Vec3,
        /// Segment end (m).
        b: Vec3,
        /// Radius (m).
        radius: f32,
    },
    /// Capped (flat-ended) cylinder of `radius` with axis from `a` to `b`.
    Cylinder {
        /// Centre of the first cap (m).
        a: Vec3,
        /// Centre of the second cap (m).
        b: Vec3,
        /// Radius (m).
        radius: f32,
    },
    /// Oriented box: `rot` maps box-local axes to the frame (columns = local x, y, z).
    Box {
        /// Centre (m).
        center: Vec3,
        /// Half extents along the local axes (m).
        half: Vec3,
        /// Rotation frame <- box (orthonormal).
        rot: Mat3,
    },
}

/// Orthonormal vector perpendicular to unit `u`.
fn any_perpendicular(u: Vec3) -> Vec3 {
    u.any_orthonormal_vector()
}

/// Closest point on segment `a`–`b` to `p`.
fn closest_on_segment(p: Vec3, a: Vec3, b: Vec3) -> Vec3 {
    let ba = b - a;
    let l2 = ba.length_squared();
    if l2 <= 0.0 {
        return a;
    }
    let h = ((p - a).dot(ba) / l2).clamp(0.0, 1.0);
    a + ba * h
}

/// Unit direction of `v`, or `fallback` when `v` is (numerically) zero.
fn unit_or(v: Vec3, fallback: Vec3) -> Vec3 {
    let l = v.length();
    if l > 1e-12 {
        v / l
    } else {
        fallback
    }
}

/// Smallest root `t >= 0` entering the ball `|o + t d - c| <= r` (origin outside).
fn ray_sphere(o: Vec3, d: Vec3, c: Vec3, r: f32) -> Option<f32> {
    let oc = o - c;
    let a = d.length_squared();
    let b = oc.dot(d);
    let cc = oc.length_squared() - r * r;
    let disc = b * b - a * cc;
    if disc < 0.0 || a <= 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    (t >= 0.0).then_some(t)
}

/// Entry into the lateral surface of the cylinder of radius `r` about the axis through `a`
/// with unit direction `u`, restricted to axial coordinate `0..=len`.
fn ray_lateral(o: Vec3, d: Vec3, a: Vec3, u: Vec3, len: f32, r: f32) -> Option<f32> {
    let oa = o - a;
    let dp = d - u * d.dot(u);
    let op = oa - u * oa.dot(u);
    let qa = dp.length_squared();
    if qa <= 1e-20 {
        return None;
    }
    let qb = op.dot(dp);
    let qc = op.length_squared() - r * r;
    let disc = qb * qb - qa * qc;
    if disc < 0.0 {
        return None;
    }
    let t = (-qb - disc.sqrt()) / qa;
    if t < 0.0 {
        return None;
    }
    let h = (oa + d * t).dot(u);
    (0.0..=len).contains(&h).then_some(t)
}

fn min_opt(a: Option<f32>, b: Option<f32>) -> Option<f32> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

impl Primitive {
    /// Exact signed distance at `p` (m, negative inside).
    pub fn sdf(&self, p: Vec3) -> f32 {
        self.sdf_grad(p).0
    }

    /// Exact signed distance and its gradient (unit vector, pointing away from the solid).
    /// On the medial set, where the gradient is not defined, one of the one-sided gradients.
    pub fn sdf_grad(&self, p: Vec3) -> (f32, Vec3) {
        match *self {
            Primitive::Sphere { center, radius } => {
                let v = p - center;
                (v.length() - radius, unit_or(v, Vec3::Z))
            }
            Primitive::Capsule { a, b, radius } => {
                let v = p - closest_on_segment(p, a, b);
                let fallback = any_perpendicular(unit_or(b - a, Vec3::Z));
                (v.length() - radius, unit_or(v, fallback))
            }
            Primitive::Cylinder { a, b, radius } => {
                let ba = b - a;
                let len = ba.length();
                let u = unit_or(ba, Vec3::Z);
                let pa = p - a;
                let h = pa.dot(u);
                let w = pa - u * h;
                let rho = w.length();
                let radial = unit_or(w, any_perpendicular(u));
                let half = 0.5 * len;
                let axial_sign = if h >= half { 1.0 } else { -1.0 };
                let axial = u * axial_sign;
                let dr = rho - radius;
                let dz = (h - half).abs() - half;
                if dr <= 0.0 && dz <= 0.0 {
                    if dr >= dz {
                        (dr, radial)
                    } else {
                        (dz, axial)
                    }
                } else {
                    let er = dr.max(0.0);
                    let ez = dz.max(0.0);
                    let dist = (er * er + ez * ez).sqrt();
                    (dist, unit_or(radial * er + axial * ez, radial))
                }
            }
            Primitive::Box { center, half, rot } => {
                let q = rot.transpose() * (p - center);
                let e = q.abs() - half;
                let sign = Vec3::select(q.cmpge(Vec3::ZERO), Vec3::ONE, Vec3::NEG_ONE);
                let outside = e.max(Vec3::ZERO);
                let inside = e.max_element().min(0.0);
                let dist = outside.length() + inside;
                let g_local = if e.max_element() > 0.0 {
                    unit_or(outside * sign, Vec3::X)
                } else if e.x >= e.y && e.x >= e.z {
                    Vec3::new(sign.x, 0.0, 0.0)
                } else if e.y >= e.z {
                    Vec3::new(0.0, sign.y, 0.0)
                } else {
                    Vec3::new(0.0, 0.0, sign.z)
                };
                (dist, rot * g_local)
            }
        }
    }

    /// First entry `t >= 0` of the ray `o + t d` (`d` need not be unit), `Some(0.0)` when `o`
    /// is inside (or on) the solid, `None` when the ray misses it.
    pub fn intersect(&self, o: Vec3, d: Vec3) -> Option<f32> {
        if self.sdf(o) <= 0.0 {
            return Some(0.0);
        }
        self.intersect_from_outside(o, d)
    }

    /// [`Primitive::intersect`] for an origin known to be outside the solid (the renderer
    /// checks that once per primitive and frame, not once per pixel).
    pub fn intersect_from_outside(&self, o: Vec3, d: Vec3) -> Option<f32> {
        match *self {
            Primitive::Sphere { center, radius } => ray_sphere(o, d, center, radius),
            Primitive::Capsule { a, b, radius } => {
                let ba = b - a;
                let len = ba.length();
                let body = if len > 0.0 {
                    ray_lateral(o, d, a, ba / len, len, radius)
                } else {
                    None
                };
                min_opt(
                    body,
                    min_opt(ray_sphere(o, d, a, radius), ray_sphere(o, d, b, radius)),
                )
            }
            Primitive::Cylinder { a, b, radius } => {
                let ba = b - a;
                let len = ba.length();
                if len <= 0.0 {
                    return None;
                }
                let u = ba / len;
                let side = ray_lateral(o, d, a, u, len, radius);
                let du = d.dot(u);
                let mut caps = None;
                if du.abs() > 1e-20 {
                    for c in [a, b] {
                        let t = (c - o).dot(u) / du;
                        if t >= 0.0 && (o + d * t - c).length_squared() <= radius * radius {
                            caps = min_opt(caps, Some(t));
                        }
                    }
                }
                min_opt(side, caps)
            }
            Primitive::Box { center, half, rot } => {
                let rt = rot.transpose();
                let lo = rt * (o - center);
                let ld = rt * d;
                let mut tnear = f32::NEG_INFINITY;
                let mut tfar = f32::INFINITY;
                for i in 0..3 {
                    let (oi, di, hi) = (lo[i], ld[i], half[i]);
                    if di.abs() <= 1e-20 {
                        if oi.abs() > hi {
                            return None;
                        }
                    } else {
                        let t1 = (-hi - oi) / di;
                        let t2 = (hi - oi) / di;
                        tnear = tnear.max(t1.min(t2));
                        tfar = tfar.min(t1.max(t2));
                    }
                }
                (tnear <= tfar && tfar >= 0.0).then_some(tnear.max(0.0))
            }
        }
    }

    /// A ball containing the solid: (centre, radius) (m).
    pub fn bounding_ball(&self) -> (Vec3, f32) {
        match *self {
            Primitive::Sphere { center, radius } => (center, radius),
            Primitive::Capsule { a, b, radius } => (0.5 * (a + b), 0.5 * (b - a).length() + radius),
            Primitive::Cylinder { a, b, radius } => {
                let hl = 0.5 * (b - a).length();
                (0.5 * (a + b), (hl * hl + radius * radius).sqrt())
            }
            Primitive::Box { center, half, .. } => (center, half.length()),
        }
    }

    /// Axis-aligned bounds (m).
    pub fn aabb(&self) -> Aabb {
        match *self {
            Primitive::Sphere { center, radius } => {
                Aabb::new(center - Vec3::splat(radius), center + Vec3::splat(radius))
            }
            Primitive::Capsule { a, b, radius } => {
                let r = Vec3::splat(radius);
                Aabb::new(a.min(b) - r, a.max(b) + r)
            }
            Primitive::Cylinder { a, b, radius } => {
                // Exact bounds of the two cap discs: extent along axis i is r * sqrt(1 - u_i^2).
                let u = unit_or(b - a, Vec3::Z);
                let e = (Vec3::ONE - u * u).max(Vec3::ZERO);
                let r = Vec3::new(e.x.sqrt(), e.y.sqrt(), e.z.sqrt()) * radius;
                Aabb::new(a.min(b) - r, a.max(b) + r)
            }
            Primitive::Box { center, half, rot } => {
                let ext = rot.x_axis.abs() * half.x
                    + rot.y_axis.abs() * half.y
                    + rot.z_axis.abs() * half.z;
                Aabb::new(center - ext, center + ext)
            }
        }
    }

    /// The same solid expressed in another frame: `p' = r p + t`.
    pub fn transformed(&self, r: Mat3, t: Vec3) -> Primitive {
        match *self {
            Primitive::Sphere { center, radius } => Primitive::Sphere {
                center: r * center + t,
                radius,
            },
            Primitive::Capsule { a, b, radius } => Primitive::Capsule {
                a: r * a + t,
                b: r * b + t,
                radius,
            },
            Primitive::Cylinder { a, b, radius } => Primitive::Cylinder {
                a: r * a + t,
                b: r * b + t,
                radius,
            },
            Primitive::Box { center, half, rot } => Primitive::Box {
                center: r * center + t,
                half,
                rot: r * rot,
            },
        }
    }

    /// Top-down footprint (projection onto the x-y plane) and height range, for plots.
    pub fn obstacle(&self) -> Obstacle {
        let bb = self.aabb();
        let footprint = match *self {
            Primitive::Sphere { center, radius } => Footprint::Circle {
                center: center.truncate(),
                radius,
            },
            Primitive::Capsule { a, b, radius } | Primitive::Cylinder { a, b, radius } => {
                if (a.truncate() - b.truncate()).length() < 1e-6 {
                    Footprint::Circle {
                        center: a.truncate(),
                        radius,
                    }
                } else {
                    // A capsule projects exactly to a stadium; a tilted cylinder to a subset of it.
                    Footprint::Stadium {
                        a: a.truncate(),
                        b: b.truncate(),
                        radius,
                    }
                }
            }
            Primitive::Box { center, half, rot } => {
                let mut pts: Vec<Vec2> = Vec::with_capacity(8);
                for sx in [-1.0, 1.0] {
                    for sy in [-1.0, 1.0] {
                        for sz in [-1.0, 1.0] {
                            let q = center + rot * (half * Vec3::new(sx, sy, sz));
                            pts.push(q.truncate());
                        }
                    }
                }
                Footprint::Polygon(convex_hull(pts))
            }
        };
        Obstacle {
            footprint,
            z_min: bb.min.z,
            z_max: bb.max.z,
        }
    }
}

/// What a top-down plot draws for one primitive.
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    /// Projection onto the ground plane (m, world x-y).
    pub footprint: Footprint,
    /// Lowest point (m, world z).
    pub z_min: f32,
    /// Highest point (m, world z).
    pub z_max: f32,
}

/// Projection of a primitive onto the x-y plane (m).
#[derive(Clone, Debug, PartialEq)]
pub enum Footprint {
    /// Disc.
    Circle {
        /// Centre.
        center: Vec2,
        /// Radius.
        radius: f32,
    },
    /// Points within `radius` of the segment `a`–`b`.
    Stadium {
        /// Segment start.
        a: Vec2,
        /// Segment end.
        b: Vec2,
        /// Radius.
        radius: f32,
    },
    /// Convex polygon, counter-clockwise.
    Polygon(Vec<Vec2>),
}

impl Footprint {
    /// Whether the footprint contains the ground point `q`.
    pub fn contains(&self, q: Vec2) -> bool {
        match self {
            Footprint::Circle { center, radius } => {
                (q - *center).length_squared() <= radius * radius
            }
            Footprint::Stadium { a, b, radius } => {
                let ba = *b - *a;
                let h = ((q - *a).dot(ba) / ba.length_squared()).clamp(0.0, 1.0);
                (q - (*a + ba * h)).length_squared() <= radius * radius
            }
            Footprint::Polygon(pts) => {
                let n = pts.len();
                n >= 3
                    && (0..n).all(|i| {
                        let (p0, p1) = (pts[i], pts[(i + 1) % n]);
                        (p1 - p0).perp_dot(q - p0) >= 0.0
                    })
            }
        }
    }

    /// Polygon outline with `n` points per round end (for plotting libraries without circles).
    pub fn outline(&self, n: usize) -> Vec<Vec2> {
        let n = n.max(3);
        let arc = |c: Vec2, r: f32, a0: f32, span: f32, out: &mut Vec<Vec2>| {
            for i in 0..=n {
                let a = a0 + span * i as f32 / n as f32;
                out.push(c + r * Vec2::new(a.cos(), a.sin()));
            }
        };
        let mut out = Vec::new();
        match self {
            Footprint::Circle { center, radius } => {
                arc(*center, *radius, 0.0, std::f32::consts::TAU, &mut out);
            }
            Footprint::Stadium { a, b, radius } => {
                let dir = (*b - *a).normalize_or_zero();
                let a0 = dir.y.atan2(dir.x);
                let pi = std::f32::consts::PI;
                arc(*b, *radius, a0 - 0.5 * pi, pi, &mut out);
                arc(*a, *radius, a0 + 0.5 * pi, pi, &mut out);
            }
            Footprint::Polygon(pts) => out.extend_from_slice(pts),
        }
        out
    }
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, no repeated end point.
fn convex_hull(mut pts: Vec<Vec2>) -> Vec<Vec2> {
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<Vec2> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vec2>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples() -> Vec<Primitive> {
        let rot = Mat3::from_rotation_z(0.4) * Mat3::from_rotation_x(0.3);
        vec![
            Primitive::Sphere {
                center: Vec3::new(1.0, 2.0, 3.0),
                radius: 0.7,
            },
            Primitive::Capsule {
                a: Vec3::new(0.0, 0.0, 0.0),
                b: Vec3::new(1.0, 2.0, 0.5),
                radius: 0.4,
            },
            Primitive::Cylinder {
                a: Vec3::new(0.5, -1.0, -1.0),
                b: Vec3::new(0.2, -1.3, 3.0),
                radius: 0.6,
            },
            Primitive::Box {
                center: Vec3::new(-1.0, 0.5, 1.0),
                half: Vec3::new(1.0, 0.3, 0.8),
                rot,
            },
        ]
    }

    fn rng_points(n: usize, scale: f32) -> Vec<Vec3> {
        // Small LCG: the primitive tests need no seeded crate.
        let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        (0..n)
            .map(|_| Vec3::new(next(), next(), next()) * scale)
            .collect()
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let h = 1e-3;
        for prim in samples() {
            let mut checked = 0;
            for p in rng_points(2000, 4.0) {
                let (d, g) = prim.sdf_grad(p);
                assert!(
                    (g.length() - 1.0).abs() < 1e-4,
                    "{prim:?} at {p}: |g| = {}",
                    g.length()
                );
                let mut fd = Vec3::ZERO;
                for i in 0..3 {
                    let mut e = Vec3::ZERO;
                    e[i] = h;
                    fd[i] = (prim.sdf(p + e) - prim.sdf(p - e)) / (2.0 * h);
                }
                // Skip the medial set / edges where the distance is not differentiable.
                if (fd.length() - 1.0).abs() > 1e-2 {
                    continue;
                }
                checked += 1;
                assert!(
                    (fd - g).length() < 2e-2,
                    "{prim:?} at {p}: d={d} g={g} fd={fd}"
                );
            }
            assert!(checked > 1500, "{prim:?}: only {checked} smooth points");
        }
    }

    #[test]
    fn distance_is_exact_on_known_points() {
        let c = Primitive::Cylinder {
            a: Vec3::ZERO,
            b: Vec3::new(0.0, 0.0, 2.0),
            radius: 1.0,
        };
        assert!((c.sdf(Vec3::new(3.0, 0.0, 1.0)) - 2.0).abs() < 1e-6);
        assert!((c.sdf(Vec3::new(0.0, 0.0, 5.0)) - 3.0).abs() < 1e-6);
        assert!((c.sdf(Vec3::new(4.0, 0.0, 6.0)) - 5.0).abs() < 1e-6); // corner: (3, 4) -> 5
        assert!((c.sdf(Vec3::new(0.0, 0.0, 1.0)) + 1.0).abs() < 1e-6);
        let b = Primitive::Box {
            center: Vec3::ZERO,
            half: Vec3::new(1.0, 2.0, 3.0),
            rot: Mat3::IDENTITY,
        };
        assert!((b.sdf(Vec3::new(4.0, 6.0, 0.0)) - 5.0).abs() < 1e-6);
        assert!((b.sdf(Vec3::new(0.5, 0.0, 0.0)) + 0.5).abs() < 1e-6);
    }

    /// Sphere-trace the sdf along the ray as an independent reference for `intersect`.
    fn march(prim: &Primitive, o: Vec3, d: Vec3) -> Option<f32> {
        let dn = d.normalize();
        let mut s = 0.0;
        for _ in 0..2000 {
            let dist = prim.sdf(o + dn * s);
            if dist < 1e-5 {
                return Some(s / d.length());
            }
            s += dist;
            if s > 100.0 {
                return None;
            }
        }
        None
    }

    #[test]
    fn intersection_matches_sphere_tracing() {
        let origins = rng_points(300, 6.0);
        let dirs = rng_points(300, 2.0);
        for prim in samples() {
            for (&o, &d) in origins.iter().zip(&dirs) {
                if prim.sdf(o) <= 0.0 || d.length() < 0.1 {
                    continue;
                }
                let a = prim.intersect(o, d);
                let b = march(&prim, o, d);
                match (a, b) {
                    (Some(x), Some(y)) => {
                        assert!((x - y).abs() * d.length() < 1e-3, "{prim:?}: {x} vs {y}")
                    }
                    (None, None) => {}
                    // Grazing rays may be decided differently by the two methods.
                    (x, y) => {
                        let t = x.or(y).unwrap_or(0.0);
                        let graze = prim.sdf(o + d * t).abs() < 1e-3;
                        assert!(graze, "{prim:?} o={o} d={d}: {x:?} vs {y:?}");
                    }
                }
                if let Some(t) = a {
                    assert!(
                        prim.sdf(o + d * t).abs() < 1e-4,
                        "{prim:?}: hit not on surface"
                    );
                }
            }
        }
    }

    #[test]
    fn aabb_contains_the_solid() {
        for prim in samples() {
            let bb = prim.aabb();
            for p in rng_points(5000, 5.0) {
                if prim.sdf(p) <= 0.0 {
                    assert!(bb.distance(p) == 0.0, "{prim:?} {p}");
                }
            }
            // Tight: the sdf at each face centre of the box is ~0 for spheres.
        }
    }

    #[test]
    fn footprints_cover_the_solid() {
        for prim in samples() {
            let fp = prim.obstacle().footprint;
            for p in rng_points(5000, 5.0) {
                if prim.sdf(p) <= -1e-4 {
                    assert!(fp.contains(p.truncate()), "{prim:?} {p}");
                }
            }
        }
    }
}
