//! The simulated depth camera: the upstream simulator's camera, rendered by exact ray casting.
//!
//! # Geometry (upstream `Simulator/src/config/config.yaml`)
//! 160 x 90 pixels, `fx = fy = 80`, `cx = 80`, `cy = 45` (pinhole, pixel centres at integer
//! coordinates as in OpenCV), hence a 90 deg horizontal and 2 atan(45/80) = 58.7 deg vertical
//! field of view, 20 m maximum depth. The camera sits at the body origin and looks along body
//! +x; image left is body +y, image up is body +z (row 0 is the top). A mounting pitch rotates
//! the camera about body +y (right-handed, so a positive pitch looks down), as upstream
//! `R_bc = from_euler('ZYX', [0, pitch, 0])`.
//!
//! The ray of pixel `(u, v)` (column, row) is `(1, (cx - u) / fx, (cy - v) / fy)` in the
//! camera's FLU frame; with its x component 1, the ray parameter of a hit *is* the depth:
//! the distance along the optical axis, not the ray length (what depth cameras report).
//!
//! # Outputs ([`RawDepth`])
//! - `metres`: 32FC1, metres, REP 117 conventions: `+inf` no return within `max_depth`,
//!   `-inf` closer than `min_depth`, `NaN` invalid (dropouts and edge holes of the noise
//!   model).
//! - `millimetres`: 16UC1, millimetres rounded to nearest, `0` for every kind of no return.
//! - [`RawDepth::network_frame`]: the 160 x 96 frame the network consumes, made by the core's
//!   own preprocessing (nearest resampling, `min(depth, 20) / 20`, hole filling).
//!
//! # Rendering
//! Exact ray-primitive intersection (quadratics, slabs), no sphere tracing. The world grid
//! gathers the primitives within reach of the frame; each is moved into the camera frame once,
//! its camera-frame bounding box is projected to a pixel rectangle (the whole image when the
//! box straddles the camera plane), and only the rays in that rectangle are intersected with
//! it (a z-buffer keeps the nearest). The rectangle is conservative, so the result equals
//! intersecting every ray with every primitive.

use anyhow::Context;
use yopo_core::preprocess::{preprocess_f32, DepthEncoding, DepthFrame, PreprocessConfig};

use crate::world::{Primitive, World};
use glam::{Mat3, Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Pinhole intrinsics (pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Focal length in x (pixels).
    pub fx: f32,
    /// Focal length in y (pixels).
    pub fy: f32,
    /// Principal point column.
    pub cx: f32,
    /// Principal point row.
    pub cy: f32,
}

impl Intrinsics {
    /// The upstream simulator camera: 160 x 90, fx = fy = 80, cx = 80, cy = 45.
    pub const UPSTREAM: Intrinsics = Intrinsics {
        width: 160,
        height: 90,
        fx: 80.0,
        fy: 80.0,
        cx: 80.0,
        cy: 45.0,
    };

    /// A RealSense D435-like depth camera at its recommended 848 x 480 profile: the
    /// datasheet's 87 deg horizontal field of view with square pixels (56.5 deg vertical), the
    /// principal point a little off centre as on a calibrated unit.
    pub const D435: Intrinsics = Intrinsics {
        width: 848,
        height: 480,
        fx: 446.9,
        fy: 446.9,
        cx: 425.6,
        cy: 238.2,
    };

    /// The same camera at `num / den` of its resolution (`width * num / den` columns):
    /// focal lengths scale, principal points as pixel centres (`(c + 0.5) * s - 0.5`).
    pub fn scaled(&self, num: usize, den: usize) -> Intrinsics {
        let s = num as f32 / den as f32;
        Intrinsics {
            width: self.width * num / den,
            height: self.height * num / den,
            fx: self.fx * s,
            fy: self.fy * s,
            cx: (self.cx + 0.5) * s - 0.5,
            cy: (self.cy + 0.5) * s - 0.5,
        }
    }

    /// The core's camera of these intrinsics (millimetre depth, no pitch).
    pub fn core_camera(&self) -> yopo_core::camera::Camera {
        yopo_core::camera::Camera::new(
            self.width.min(usize::from(u16::MAX)) as u16,
            self.height.min(usize::from(u16::MAX)) as u16,
            yopo_core::camera::Intrinsics {
                fx: self.fx,
                fy: self.fy,
                cx: self.cx,
                cy: self.cy,
            },
        )
    }

    /// Horizontal field of view (rad), `2 atan(width / (2 fx))`.
    pub fn hfov(&self) -> f32 {
        2.0 * (self.width as f32 / (2.0 * self.fx)).atan()
    }

    /// Vertical field of view (rad), `2 atan(height / (2 fy))`.
    pub fn vfov(&self) -> f32 {
        2.0 * (self.height as f32 / (2.0 * self.fy)).atan()
    }

    /// ROS `CameraInfo.k`: the 3x3 intrinsic matrix, row-major, `[fx 0 cx; 0 fy cy; 0 0 1]`
    /// (for the optical frame: z forward, x right, y down; the image is the same).
    pub fn k(&self) -> [f64; 9] {
        let (fx, fy, cx, cy) = (
            f64::from(self.fx),
            f64::from(self.fy),
            f64::from(self.cx),
            f64::from(self.cy),
        );
        [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    }

    /// ROS `CameraInfo.p`: the 3x4 projection matrix of a monocular camera, row-major.
    pub fn p(&self) -> [f64; 12] {
        let k = self.k();
        [
            k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
        ]
    }

    /// Camera-frame (FLU) ray of pixel `(u, v)` with unit x component.
    pub fn ray(&self, u: f32, v: f32) -> Vec3 {
        Vec3::new(1.0, (self.cx - u) / self.fx, (self.cy - v) / self.fy)
    }
}

/// Seeded sensor imperfections, applied to the clean render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseModel {
    /// Seed; frame `n` uses ChaCha8 stream `n` of it, so any frame can be re-rendered alone.
    pub seed: u64,
    /// Depth noise standard deviation at zero range (m).
    pub sigma_base: f32,
    /// Growth of the standard deviation with the square of the depth (1/m): stereo-like
    /// `sigma = sigma_base + sigma_quadratic * depth^2`.
    pub sigma_quadratic: f32,
    /// Probability that a valid pixel drops out (becomes NaN).
    pub dropout: f32,
    /// Relative depth jump to a nearer 4-neighbour that marks a pixel as the far side of an
    /// edge: `depth - neighbour > edge_ratio * neighbour` (relative, so that the steady
    /// growth of ground depth towards the horizon is not an edge).
    pub edge_ratio: f32,
    /// Probability that the far side of an edge becomes a hole (NaN).
    pub edge_hole: f32,
    /// Probability that a pixel of a thin structure (both horizontal neighbours two pixels
    /// away farther by `edge_ratio`: a pole, a branch a few pixels wide) becomes a hole, as
    /// stereo matching loses it.
    pub thin_hole: f32,
    /// Nearest depth the sensor measures (m): closer reads as too close (`-inf`).
    pub min_range: f32,
    /// Farthest depth the sensor reports (m): beyond is no return (`+inf`).
    pub max_range: f32,
}

impl Default for NoiseModel {
    /// A modest stereo-like sensor: 5 mm + 1 mm/m^2 (0.1 m at 10 m), 0.5 % dropouts, half the
    /// far-side edge pixels (jump > 30 % of the nearer depth) lost.
    fn default() -> Self {
        Self {
            seed: 0,
            sigma_base: 0.005,
            sigma_quadratic: 0.001,
            dropout: 0.005,
            edge_ratio: 0.3,
            edge_hole: 0.5,
            thin_hole: 0.0,
            min_range: 0.0,
            max_range: f32::INFINITY,
        }
    }
}

impl NoiseModel {
    /// Apply to a metres buffer (`width` columns) in place; frame number `frame` selects the
    /// random stream. Noisy depths that leave `[min_depth, max_depth]` become `-inf` / `+inf`.
    pub fn apply(
        &self,
        metres: &mut [f32],
        width: usize,
        frame: u64,
        min_depth: f32,
        max_depth: f32,
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(frame);
        let height = metres.len() / width.max(1);
        // Edge holes are decided on the clean depth.
        let clean = metres.to_vec();
        let unit = Normal::new(0.0f32, 1.0).ok();
        let at = |u: usize, v: usize| clean[v * width + u];
        for v in 0..height {
            for u in 0..width {
                let i = v * width + u;
                let d = clean[i];
                if !d.is_finite() {
                    continue;
                }
                let mut edge = false;
                let mut check = |n: f32| {
                    // The far side of a jump (a neighbour much closer, or with no return
                    // while we are not: only the closer neighbour shadows us).
                    if n.is_finite() && d - n > self.edge_ratio * n {
                        edge = true;
                    }
                };
                if u > 0 {
                    check(at(u - 1, v));
                }
                if u + 1 < width {
                    check(at(u + 1, v));
                }
                if v > 0 {
                    check(at(u, v - 1));
                }
                if v + 1 < height {
                    check(at(u, v + 1));
                }
                let farther = |n: f32| !n.is_finite() || n - d > self.edge_ratio * d;
                let thin =
                    u >= 2 && u + 2 < width && farther(at(u - 2, v)) && farther(at(u + 2, v));
                // Always draw the same number of variates per pixel so streams stay aligned.
                let r_edge: f32 = rng.random();
                let r_drop: f32 = rng.random();
                let z: f32 = unit.map_or(0.0, |n| n.sample(&mut rng));
                let r_thin: f32 = if self.thin_hole > 0.0 {
                    rng.random()
                } else {
                    1.0
                };
                if (edge && r_edge < self.edge_hole)
                    || r_drop < self.dropout
                    || (thin && r_thin < self.thin_hole)
                {
                    metres[i] = f32::NAN;
                    continue;
                }
                let noisy = d + z * (self.sigma_base + self.sigma_quadratic * d * d);
                metres[i] = if noisy > max_depth.min(self.max_range) {
                    f32::INFINITY
                } else if noisy < min_depth.max(self.min_range) {
                    f32::NEG_INFINITY
                } else {
                    noisy
                };
            }
        }
    }
}

/// One raw depth frame in both ROS encodings.
#[derive(Clone, Debug, PartialEq)]
pub struct RawDepth {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// 32FC1, metres along the optical axis, REP 117 (`+inf` too far, `-inf` too close,
    /// `NaN` invalid). Row-major, row 0 at the top.
    pub metres: Vec<f32>,
    /// 16UC1, millimetres (rounded), `0` = no return. Row-major, row 0 at the top.
    pub millimetres: Vec<u16>,
}

/// Network input height (rows).
pub const NET_HEIGHT: usize = yopo_core::config::INPUT_HEIGHT;
/// Network input width (columns).
pub const NET_WIDTH: usize = yopo_core::config::INPUT_WIDTH;

/// 16UC1 value of a 32FC1 depth: millimetres rounded to nearest, 0 for no return.
pub fn to_millimetres(d: f32) -> u16 {
    if d.is_finite() && d > 0.0 {
        (d * 1000.0).round().min(f32::from(u16::MAX)) as u16
    } else {
        0
    }
}

impl RawDepth {
    /// An empty frame of the given size (all `+inf` / 0).
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            metres: vec![f32::INFINITY; width * height],
            millimetres: vec![0; width * height],
        }
    }

    /// The 160 x 96 network frame in `[0, 1]` (row-major) exactly as the core planner makes it:
    /// this frame in `encoding` through [`yopo_core::preprocess::preprocess_f32`] with `pre`
    /// (resampling, clipping, normalising, hole filling). Calibration and training frames come
    /// from here, so what is calibrated on is what flies.
    pub fn network_frame(
        &self,
        encoding: DepthEncoding,
        pre: &PreprocessConfig,
    ) -> anyhow::Result<Vec<f32>> {
        let frame = CoreFrame::from_raw(self, encoding)?;
        let mut depth = vec![0.0f32; NET_HEIGHT * NET_WIDTH];
        preprocess_f32(&frame.frame(), pre, &mut depth)
            .map_err(|e| anyhow::anyhow!("preprocessing a rendered frame: {e}"))?;
        Ok(depth)
    }

    /// Depth at pixel `(u, v)` (m).
    pub fn at(&self, u: usize, v: usize) -> f32 {
        self.metres[v * self.width + u]
    }
}

/// The depth camera.
#[derive(Clone, Debug)]
pub struct DepthCamera {
    intrinsics: Intrinsics,
    /// Farthest reported depth (m); beyond it: no return.
    pub max_depth: f32,
    /// Nearest reported depth (m); below it: too close (`-inf` / 0).
    pub min_depth: f32,
    pitch: f32,
    r_bc: Mat3,
    /// Optional sensor noise (applied by [`DepthCamera::render_frame`]).
    pub noise: Option<NoiseModel>,
    rays: Vec<Vec3>,
    ray_len2: Vec<f32>,
    /// Largest ray length per unit depth over the image.
    ray_stretch: f32,
}

impl Default for DepthCamera {
    fn default() -> Self {
        Self::upstream()
    }
}

impl DepthCamera {
    /// The upstream camera: [`Intrinsics::UPSTREAM`], 20 m, no pitch, 0.1 m minimum depth, no
    /// noise.
    pub fn upstream() -> Self {
        Self::new(Intrinsics::UPSTREAM, 20.0, 0.0)
    }

    /// A camera with the given intrinsics, maximum depth (m) and mounting pitch (rad, positive
    /// looks down).
    pub fn new(intrinsics: Intrinsics, max_depth: f32, pitch: f32) -> Self {
        let mut rays = Vec::with_capacity(intrinsics.width * intrinsics.height);
        for v in 0..intrinsics.height {
            for u in 0..intrinsics.width {
                rays.push(intrinsics.ray(u as f32, v as f32));
            }
        }
        let ray_stretch = rays.iter().map(|r| r.length()).fold(1.0, f32::max);
        let ray_len2 = rays.iter().map(|r| r.length_squared()).collect();
        Self {
            intrinsics,
            max_depth,
            min_depth: 0.1,
            pitch,
            r_bc: Mat3::from_rotation_y(pitch),
            noise: None,
            rays,
            ray_len2,
            ray_stretch,
        }
    }

    /// Intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Mounting pitch (rad, positive looks down).
    pub fn pitch(&self) -> f32 {
        self.pitch
    }

    /// Camera-frame ray of every pixel, row-major (x component 1).
    pub fn rays(&self) -> &[Vec3] {
        &self.rays
    }

    /// Rotation world <- camera for a body at `attitude` (world <- body).
    pub fn world_from_camera(&self, attitude: Quat) -> Mat3 {
        Mat3::from_quat(attitude) * self.r_bc
    }

    /// Clean frame of `world` seen from a body at `position` (m, world) with `attitude`
    /// (world <- body).
    pub fn render(&self, world: &World, position: Vec3, attitude: Quat) -> RawDepth {
        let mut out = RawDepth::new(self.intrinsics.width, self.intrinsics.height);
        self.render_into(world, position, attitude, &mut out);
        out
    }

    /// [`DepthCamera::render`], then the noise model (if any) with frame number `frame`.
    pub fn render_frame(
        &self,
        world: &World,
        position: Vec3,
        attitude: Quat,
        frame: u64,
    ) -> RawDepth {
        let mut out = RawDepth::new(self.intrinsics.width, self.intrinsics.height);
        self.render_into(world, position, attitude, &mut out);
        if let Some(noise) = &self.noise {
            noise.apply(
                &mut out.metres,
                out.width,
                frame,
                self.min_depth,
                self.max_depth,
            );
            for (mm, &m) in out.millimetres.iter_mut().zip(&out.metres) {
                *mm = to_millimetres(m);
            }
        }
        out
    }

    /// Render a clean frame into `out` (resized if needed).
    pub fn render_into(&self, world: &World, position: Vec3, attitude: Quat, out: &mut RawDepth) {
        self.render_impl(world, position, attitude, out, true);
    }

    fn render_impl(
        &self,
        world: &World,
        position: Vec3,
        attitude: Quat,
        out: &mut RawDepth,
        cull: bool,
    ) {
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        out.width = w;
        out.height = h;
        out.metres.clear();
        // Start just beyond the range: farther hits are never stored, and the tile test can
        // reject solids behind the range limit (the output conversion maps it to +inf).
        out.metres.resize(w * h, self.max_depth.next_up());
        out.millimetres.resize(w * h, 0);
        let buf = &mut out.metres;

        let r_wc = self.world_from_camera(attitude);
        let r_cw = r_wc.transpose();
        let t_cw = -(r_cw * position);

        // Ground and ceiling: world z of the ray direction is row 3 of r_wc times the ray.
        let zrow = r_wc.row(2);
        for (b, ray) in buf.iter_mut().zip(&self.rays) {
            let dz = zrow.dot(*ray);
            if let Some(g) = world.ground() {
                if position.z <= g {
                    *b = 0.0;
                } else if dz < 0.0 {
                    *b = b.min((g - position.z) / dz);
                }
            }
            if let Some(c) = world.ceiling() {
                if position.z >= c {
                    *b = 0.0;
                } else if dz > 0.0 {
                    *b = b.min((c - position.z) / dz);
                }
            }
        }

        // Primitives within reach: any hit with depth <= max_depth is within this range.
        let reach = self.max_depth * self.ray_stretch;
        let grid = world.grid();
        let (nx, ny) = grid.dims();
        let ((c0x, c0y), (c1x, c1y)) = if cull {
            (
                grid.cell_of(position - Vec3::splat(reach)),
                grid.cell_of(position + Vec3::splat(reach)),
            )
        } else {
            ((0, 0), (nx - 1, ny - 1))
        };
        let prims = world.primitives();
        let aabbs = world.aabbs();
        let mut seen = vec![0u64; prims.len().div_ceil(64)];
        let mut todo: Vec<(f32, Primitive)> = Vec::new();
        let mut inside = false;
        let (fx, fy, cx, cy) = (
            self.intrinsics.fx,
            self.intrinsics.fy,
            self.intrinsics.cx,
            self.intrinsics.cy,
        );
        for iy in c0y.max(0)..=c1y.min(ny - 1) {
            for ix in c0x.max(0)..=c1x.min(nx - 1) {
                for &i in grid.cell_items(ix, iy) {
                    let i = i as usize;
                    let (word, bit) = (i / 64, 1u64 << (i % 64));
                    if seen[word] & bit != 0 {
                        continue;
                    }
                    seen[word] |= bit;
                    if cull && aabbs[i].distance(position) > reach {
                        continue;
                    }
                    let pc = prims[i].transformed(r_cw, t_cw);
                    if pc.sdf(Vec3::ZERO) <= 0.0 {
                        // Inside a solid: every ray starts in it.
                        buf.iter_mut().for_each(|b| *b = 0.0);
                        inside = true;
                        continue;
                    }
                    let bb = pc.aabb();
                    if !cull || (bb.max.x > 0.0 && bb.min.x <= self.max_depth) {
                        todo.push((bb.min.x, pc));
                    }
                }
            }
        }
        // Front to back, so that the per-pixel depth test rejects most hidden work.
        todo.sort_by(|a, b| a.0.total_cmp(&b.0));
        if !inside {
            let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
            let mut tile_max = vec![0.0f32; tiles_x * tiles_y];
            let mut spans = Vec::with_capacity(h);
            for ty in 0..tiles_y {
                for tx in 0..tiles_x {
                    tile_max[ty * tiles_x + tx] = tile_max_of(buf, w, h, tx, ty);
                }
            }
            for (_, pc) in &todo {
                self.draw(pc, buf, &mut tile_max, &mut spans, fx, fy, cx, cy, cull);
            }
        }

        for (mm, m) in out.millimetres.iter_mut().zip(buf.iter_mut()) {
            if *m > self.max_depth {
                *m = f32::INFINITY;
            } else if *m < self.min_depth {
                *m = f32::NEG_INFINITY;
            }
            *mm = to_millimetres(*m);
        }
    }

    /// Z-buffer one camera-frame primitive (camera origin outside it) into `buf`. With `cull`,
    /// only the pixels of its projected bounding box are tested; without, all of them.
    #[allow(clippy::too_many_arguments)]
    fn draw(
        &self,
        pc: &Primitive,
        buf: &mut [f32],
        tile_max: &mut [f32],
        spans: &mut Vec<(usize, usize)>,
        fx: f32,
        fy: f32,
        cx: f32,
        cy: f32,
        cull: bool,
    ) {
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        let bb = pc.aabb();
        // Every hit has a depth of at least the box's nearest depth.
        let near = bb.min.x;
        let (u0, u1, v0, v1) = match screen_bounds(pc).filter(|_| cull) {
            None => (0, w - 1, 0, h - 1),
            Some([umin, umax, vmin, vmax]) => {
                let (umin, umax) = (cx - fx * umax, cx - fx * umin);
                let (vmin, vmax) = (cy - fy * vmax, cy - fy * vmin);
                // One pixel of margin against rounding; clamp to the image.
                let lo = |x: f32| (x.ceil() - 1.0).max(0.0) as usize;
                let hi = |x: f32, n: usize| ((x.floor() + 1.0).max(-1.0) as i64).min(n as i64 - 1);
                let (u1, v1) = (hi(umax, w), hi(vmax, h));
                if u1 < 0 || v1 < 0 || umin > w as f32 || vmin > h as f32 {
                    return;
                }
                (lo(umin), u1 as usize, lo(vmin), v1 as usize)
            }
        };
        if u0 > u1 || v0 > v1 {
            return;
        }
        let prep = Prepared::new(pc);
        // Rows are further clipped to the projection of a ball around the solid.
        let ball = bounding_ball(pc);
        if !cull {
            for (b, (ray, dd)) in buf.iter_mut().zip(self.rays.iter().zip(&self.ray_len2)) {
                *b = b.min(prep.hit(*ray, *dd));
            }
            return;
        }
        // Columns of each row that the bounding ball's projection can cover.
        spans.clear();
        for v in 0..=v1 {
            if v < v0 {
                spans.push((1, 0));
                continue;
            }
            spans.push(match ball.row_span((cy - v as f32) / fy) {
                Some((s_lo, s_hi)) => {
                    let ua = (cx - fx * s_hi).ceil() - 1.0;
                    let ub = (cx - fx * s_lo).floor() + 1.0;
                    if ub < u0 as f32 || ua > u1 as f32 {
                        (1, 0)
                    } else {
                        (u0.max(ua.max(0.0) as usize), u1.min(ub as usize))
                    }
                }
                None => (1, 0),
            });
        }
        let r = Raster {
            w,
            h,
            rect: (u0, u1, v0, v1),
            near,
            rays: &self.rays,
            ray_len2: &self.ray_len2,
        };
        // One monomorphised pixel loop per primitive kind.
        match &prep {
            Prepared::Sphere(p) => r.run(buf, tile_max, spans, |d, dd| p.hit(d, dd)),
            Prepared::Box { .. } => r.run(buf, tile_max, spans, |d, dd| prep.box_hit(d, dd)),
            Prepared::Capsule { .. } => r.run(buf, tile_max, spans, |d, dd| prep.hit(d, dd)),
            Prepared::Cylinder { .. } => r.run(buf, tile_max, spans, |d, dd| prep.hit(d, dd)),
        }
    }

    /// [`DepthCamera::render_into`] without any culling: every primitive of the world against
    /// every pixel, same intersection arithmetic (the exact reference of the culling).
    pub fn render_unculled(&self, world: &World, position: Vec3, attitude: Quat) -> RawDepth {
        let mut out = RawDepth::new(self.intrinsics.width, self.intrinsics.height);
        self.render_impl(world, position, attitude, &mut out, false);
        out
    }

    /// Reference render: every pixel ray cast in the world frame against every primitive
    /// ([`World::raycast_brute`]); slow, for tests.
    pub fn render_reference(&self, world: &World, position: Vec3, attitude: Quat) -> RawDepth {
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        let mut out = RawDepth::new(w, h);
        for i in 0..w * h {
            let d = self.reference_depth(world, position, attitude, i % w, i / w);
            out.metres[i] = d;
            out.millimetres[i] = to_millimetres(d);
        }
        out
    }

    /// Depth of one pixel `(u, v)` as [`DepthCamera::render_reference`] computes it (m, REP
    /// 117 conventions).
    pub fn reference_depth(
        &self,
        world: &World,
        position: Vec3,
        attitude: Quat,
        u: usize,
        v: usize,
    ) -> f32 {
        let ray = self.world_from_camera(attitude) * self.intrinsics.ray(u as f32, v as f32);
        let d = world
            .raycast_brute(position, ray, f32::INFINITY)
            .unwrap_or(f32::INFINITY);
        if d > self.max_depth {
            f32::INFINITY
        } else if d < self.min_depth {
            f32::NEG_INFINITY
        } else {
            d
        }
    }
}

/// Range of `y / x` and of `z / x` over a ball in front of the camera (`c.x - r > 0`): the
/// tangent lines from the origin to its x-y and x-z projections (discs).
fn ball_bounds(c: Vec3, r: f32) -> Option<[f32; 4]> {
    if c.x - r <= 1e-3 {
        return None;
    }
    let tangent = |y: f32| {
        let l = (c.x * c.x + y * y - r * r).sqrt();
        let (d_hi, d_lo) = (c.x * l - y * r, c.x * l + y * r);
        (d_hi > 0.0 && d_lo > 0.0).then(|| ((y * l - r * c.x) / d_lo, (y * l + r * c.x) / d_hi))
    };
    let (y0, y1) = tangent(c.y)?;
    let (z0, z1) = tangent(c.z)?;
    Some([y0, y1, z0, z1])
}

/// Conservative range `[y/x min, y/x max, z/x min, z/x max]` of a camera-frame solid, `None`
/// when it is not entirely in front of the camera plane (then every pixel is a candidate).
/// Capsules and cylinders use the convex hull of their end balls (which contains them).
fn screen_bounds(pc: &Primitive) -> Option<[f32; 4]> {
    let union = |a: [f32; 4], b: [f32; 4]| {
        [
            a[0].min(b[0]),
            a[1].max(b[1]),
            a[2].min(b[2]),
            a[3].max(b[3]),
        ]
    };
    match *pc {
        Primitive::Sphere { center, radius } => ball_bounds(center, radius),
        Primitive::Capsule { a, b, radius } | Primitive::Cylinder { a, b, radius } => {
            Some(union(ball_bounds(a, radius)?, ball_bounds(b, radius)?))
        }
        Primitive::Box { center, half, rot } => {
            let mut out = [f32::MAX, f32::MIN, f32::MAX, f32::MIN];
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    for sz in [-1.0, 1.0] {
                        let q = center + rot * (half * Vec3::new(sx, sy, sz));
                        if q.x <= 1e-3 {
                            return None;
                        }
                        let (y, z) = (q.y / q.x, q.z / q.x);
                        out = union(out, [y, y, z, z]);
                    }
                }
            }
            Some(out)
        }
    }
}

/// A ball containing the solid (the solid itself for a sphere).
fn bounding_ball(pc: &Primitive) -> SphereHit {
    let (c, r) = pc.bounding_ball();
    SphereHit::new(c, r)
}

/// The pixel loop of one primitive: its rectangle, nearest depth and the camera rays.
struct Raster<'a> {
    w: usize,
    h: usize,
    rect: (usize, usize, usize, usize),
    near: f32,
    rays: &'a [Vec3],
    ray_len2: &'a [f32],
}

impl Raster<'_> {
    /// Coarse depth test per tile first (the tile's farthest depth), then per pixel within
    /// the row spans; `hit` gives the depth of a ray (`+inf` on a miss).
    #[inline(always)]
    fn run(
        &self,
        buf: &mut [f32],
        tile_max: &mut [f32],
        spans: &[(usize, usize)],
        hit: impl Fn(Vec3, f32) -> f32,
    ) {
        let (u0, u1, v0, v1) = self.rect;
        let (w, near) = (self.w, self.near);
        let tiles_x = w.div_ceil(TILE);
        for ty in v0 / TILE..=v1 / TILE {
            for tx in u0 / TILE..=u1 / TILE {
                let tile = ty * tiles_x + tx;
                if tile_max[tile] <= near {
                    continue;
                }
                let mut written = false;
                let (va, vb) = (v0.max(ty * TILE), v1.min(ty * TILE + TILE - 1));
                for (v, &(sa, sb)) in spans.iter().enumerate().take(vb + 1).skip(va) {
                    let (a, b) = (sa.max(tx * TILE), sb.min(tx * TILE + TILE - 1));
                    if a > b {
                        continue;
                    }
                    let px = v * w + a..=v * w + b;
                    let rays = self.rays[px.clone()].iter().zip(&self.ray_len2[px.clone()]);
                    for (d, (ray, dd)) in buf[px].iter_mut().zip(rays) {
                        if *d <= near {
                            continue;
                        }
                        let t = hit(*ray, *dd);
                        if t < *d {
                            *d = t;
                            written = true;
                        }
                    }
                }
                if written {
                    tile_max[tile] = tile_max_of(buf, w, self.h, tx, ty);
                }
            }
        }
    }
}

/// Edge of the square pixel tiles of the coarse depth test.
const TILE: usize = 8;

/// Farthest depth stored in tile `(tx, ty)`.
fn tile_max_of(buf: &[f32], w: usize, h: usize, tx: usize, ty: usize) -> f32 {
    let mut m = f32::NEG_INFINITY;
    for v in ty * TILE..(ty * TILE + TILE).min(h) {
        for &d in &buf[v * w + tx * TILE..v * w + (tx * TILE + TILE).min(w)] {
            m = m.max(d);
        }
    }
    m
}

/// A camera-frame primitive prepared for rays from the camera origin (which lies outside
/// it): every per-primitive constant of the intersection is computed once per frame.
enum Prepared {
    Sphere(SphereHit),
    Capsule {
        body: Lateral,
        a: SphereHit,
        b: SphereHit,
    },
    Cylinder {
        body: Lateral,
        a: Vec3,
        b: Vec3,
        au: f32,
        bu: f32,
        r2: f32,
    },
    Box {
        rt: Mat3,
        lo: Vec3,
        half: Vec3,
    },
}

/// Ray from the origin against a ball: `t = (c.d - sqrt((c.d)^2 - |d|^2 k)) / |d|^2`.
struct SphereHit {
    c: Vec3,
    k: f32,
}

impl SphereHit {
    /// Range of `s = y / x` where rays `(1, s, zv)` of one image row can meet the ball
    /// (`(c.d)^2 >= |d|^2 k`, a quadratic in `s`); `None` when no ray of the row does. When
    /// the region is not a bounded interval, the whole row.
    fn row_span(&self, zv: f32) -> Option<(f32, f32)> {
        let c = self.c;
        let alpha = c.x + c.z * zv;
        let beta = 1.0 + zv * zv;
        let qa = c.y * c.y - self.k;
        let qb = 2.0 * alpha * c.y;
        let qc = alpha * alpha - self.k * beta;
        if qa >= 0.0 {
            return Some((f32::NEG_INFINITY, f32::INFINITY));
        }
        let disc = qb * qb - 4.0 * qa * qc;
        if disc < 0.0 {
            return None;
        }
        let sq = disc.sqrt();
        // qa < 0: the roots in increasing order are (-qb + sq) / 2qa and (-qb - sq) / 2qa.
        Some(((-qb + sq) / (2.0 * qa), (-qb - sq) / (2.0 * qa)))
    }

    fn new(c: Vec3, r: f32) -> Self {
        Self {
            c,
            k: c.length_squared() - r * r,
        }
    }

    #[inline]
    fn hit(&self, d: Vec3, dd: f32) -> f32 {
        let b = self.c.dot(d);
        let disc = b * b - dd * self.k;
        if disc < 0.0 {
            return f32::INFINITY;
        }
        let t = (b - disc.sqrt()) / dd;
        if t >= 0.0 {
            t
        } else {
            f32::INFINITY
        }
    }
}

/// Ray from the origin against the lateral surface of a finite cylinder (axis point `a`, unit
/// direction `u`, axial range `0..=len`).
struct Lateral {
    u: Vec3,
    op: Vec3,
    qc: f32,
    oau: f32,
    len: f32,
}

impl Lateral {
    fn new(a: Vec3, b: Vec3, r: f32) -> Option<Self> {
        let ba = b - a;
        let len = ba.length();
        if len <= 0.0 {
            return None;
        }
        let u = ba / len;
        let oa = -a;
        let op = oa - u * oa.dot(u);
        Some(Self {
            u,
            op,
            qc: op.length_squared() - r * r,
            oau: oa.dot(u),
            len,
        })
    }

    /// Entry into the infinite cylinder: `Ok(t)` when it lies on the finite lateral surface
    /// (then it is the first hit of the capsule or capped cylinder), else `Err(side)` with
    /// `side` < 0 (entered beyond `a`), > 0 (beyond `b`), 0 (ray parallel to the axis), or
    /// `None` when the ray misses the infinite cylinder (and the solid).
    #[inline]
    fn hit(&self, d: Vec3, dd: f32) -> Option<Result<f32, i8>> {
        let du = d.dot(self.u);
        let qa = dd - du * du;
        if qa <= 1e-12 * dd {
            return Some(Err(0));
        }
        let qb = self.op.dot(d);
        let disc = qb * qb - qa * self.qc;
        if disc < 0.0 {
            return None;
        }
        let t = (-qb - disc.sqrt()) / qa;
        let h = self.oau + t * du;
        Some(if h < 0.0 {
            Err(-1)
        } else if h > self.len {
            Err(1)
        } else if t >= 0.0 {
            Ok(t)
        } else {
            // Entry behind the camera with the origin outside: the ray only leaves.
            return None;
        })
    }
}

impl Prepared {
    fn new(pc: &Primitive) -> Self {
        match *pc {
            Primitive::Sphere { center, radius } => {
                Prepared::Sphere(SphereHit::new(center, radius))
            }
            Primitive::Capsule { a, b, radius } => Prepared::Capsule {
                body: Lateral::new(a, b, radius).unwrap_or(Lateral {
                    u: Vec3::X,
                    op: Vec3::ZERO,
                    qc: 1.0,
                    oau: 0.0,
                    len: -1.0,
                }),
                a: SphereHit::new(a, radius),
                b: SphereHit::new(b, radius),
            },
            Primitive::Cylinder { a, b, radius } => {
                let body = Lateral::new(a, b, radius).unwrap_or(Lateral {
                    u: Vec3::X,
                    op: Vec3::ZERO,
                    qc: 1.0,
                    oau: 0.0,
                    len: -1.0,
                });
                let u = body.u;
                Prepared::Cylinder {
                    au: a.dot(u),
                    bu: b.dot(u),
                    a,
                    b,
                    r2: radius * radius,
                    body,
                }
            }
            Primitive::Box { center, half, rot } => {
                let rt = rot.transpose();
                Prepared::Box {
                    rt,
                    lo: -(rt * center),
                    half,
                }
            }
        }
    }

    /// Ray parameter (= depth for rays with unit x) of the first hit, `+inf` for a miss.
    #[inline(always)]
    fn hit(&self, d: Vec3, dd: f32) -> f32 {
        match self {
            Prepared::Sphere(s) => s.hit(d, dd),
            Prepared::Capsule { body, a, b } => match body.hit(d, dd) {
                None => f32::INFINITY,
                Some(Ok(t)) => t,
                Some(Err(-1)) => a.hit(d, dd),
                Some(Err(1)) => b.hit(d, dd),
                Some(Err(_)) => a.hit(d, dd).min(b.hit(d, dd)),
            },
            Prepared::Cylinder {
                body,
                a,
                b,
                au,
                bu,
                r2,
            } => {
                let cap = |c: &Vec3, cu: f32| {
                    let du = d.dot(body.u);
                    if du.abs() <= 1e-20 {
                        return f32::INFINITY;
                    }
                    let tc = cu / du;
                    if tc >= 0.0 && (d * tc - *c).length_squared() <= *r2 {
                        tc
                    } else {
                        f32::INFINITY
                    }
                };
                match body.hit(d, dd) {
                    None => f32::INFINITY,
                    Some(Ok(t)) => t,
                    Some(Err(-1)) => cap(a, *au),
                    Some(Err(1)) => cap(b, *bu),
                    Some(Err(_)) => cap(a, *au).min(cap(b, *bu)),
                }
            }
            Prepared::Box { .. } => self.box_hit(d, dd),
        }
    }

    /// Slab test of a prepared box (`+inf` for other kinds).
    #[inline(always)]
    fn box_hit(&self, d: Vec3, _dd: f32) -> f32 {
        let Prepared::Box { rt, lo, half } = self else {
            return f32::INFINITY;
        };
        let ld = *rt * d;
        let mut tnear = f32::NEG_INFINITY;
        let mut tfar = f32::INFINITY;
        for (oi, di, hi) in [
            (lo.x, ld.x, half.x),
            (lo.y, ld.y, half.y),
            (lo.z, ld.z, half.z),
        ] {
            if di.abs() <= 1e-20 {
                if oi.abs() > hi {
                    return f32::INFINITY;
                }
            } else {
                let inv = 1.0 / di;
                let t1 = (-hi - oi) * inv;
                let t2 = (hi - oi) * inv;
                tnear = tnear.max(t1.min(t2));
                tfar = tfar.min(t1.max(t2));
            }
        }
        if tnear <= tfar && tnear >= 0.0 {
            tnear
        } else {
            f32::INFINITY
        }
    }
}

/// Camera encoding the simulator hands the learned planners: 16UC1 millimetres, the format
/// of most depth cameras (the core reads 32FC1 the same way, see the replay tests).
pub const SIM_ENCODING: DepthEncoding = DepthEncoding::Mono16Mm;

/// A depth frame packed for the core (tightly packed little-endian rows).
pub struct CoreFrame {
    bytes: Vec<u8>,
    width: u16,
    height: u16,
    encoding: DepthEncoding,
}

impl CoreFrame {
    /// Packs the simulator camera's frame in `encoding` (its 16UC1 millimetres or its 32FC1
    /// metres).
    pub fn from_raw(d: &RawDepth, encoding: DepthEncoding) -> anyhow::Result<Self> {
        let bytes = match encoding {
            DepthEncoding::Mono16Mm => d.millimetres.iter().flat_map(|v| v.to_le_bytes()).collect(),
            DepthEncoding::Float32M => d.metres.iter().flat_map(|v| v.to_le_bytes()).collect(),
        };
        Self::pack(d.width, d.height, encoding, bytes)
    }

    /// Packs tightly packed little-endian rows of `encoding`.
    pub fn pack(
        width: usize,
        height: usize,
        encoding: DepthEncoding,
        bytes: Vec<u8>,
    ) -> anyhow::Result<Self> {
        Ok(CoreFrame {
            width: u16::try_from(width).context("frame wider than 65535 pixels")?,
            height: u16::try_from(height).context("frame taller than 65535 pixels")?,
            encoding,
            bytes,
        })
    }

    /// The borrowed core frame.
    pub fn frame(&self) -> DepthFrame<'_> {
        let bpp = match self.encoding {
            DepthEncoding::Mono16Mm => 2,
            DepthEncoding::Float32M => 4,
        };
        DepthFrame {
            width: self.width,
            height: self.height,
            encoding: self.encoding,
            step: usize::from(self.width) * bpp,
            big_endian: false,
            data: &self.bytes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{MazeKind, WorldParams};

    fn empty(ground: Option<f32>) -> WorldParams {
        let mut p = WorldParams::new(MazeKind::Forest, 0);
        p.ground = ground;
        p
    }

    #[test]
    fn geometry_equals_the_upstream_camera() {
        let k = Intrinsics::UPSTREAM;
        assert_eq!(
            (k.width, k.height, k.fx, k.fy, k.cx, k.cy),
            (160, 90, 80.0, 80.0, 80.0, 45.0)
        );
        assert!((k.hfov().to_degrees() - 90.0).abs() < 1e-4);
        assert!((k.vfov().to_degrees() - 58.7155).abs() < 1e-3);
        let cam = DepthCamera::upstream();
        assert_eq!(cam.max_depth, 20.0);
        assert_eq!(k.k(), [80.0, 0.0, 80.0, 0.0, 80.0, 45.0, 0.0, 0.0, 1.0]);
        assert_eq!(k.p()[2..4], [80.0, 0.0]);
        // Principal point looks along body +x; column 0 is 45 deg to the left (+y); row 0 up.
        assert_eq!(cam.rays()[45 * 160 + 80], Vec3::X);
        assert_eq!(cam.rays()[45 * 160], Vec3::new(1.0, 1.0, 0.0));
        assert_eq!(cam.rays()[80], Vec3::new(1.0, 0.0, 45.0 / 80.0));
        assert_eq!(
            cam.rays()[89 * 160 + 159],
            Vec3::new(1.0, -79.0 / 80.0, -44.0 / 80.0)
        );
        // Mounting pitch: positive looks down.
        let down = DepthCamera::new(k, 20.0, 0.3).world_from_camera(Quat::IDENTITY) * Vec3::X;
        assert!(down.z < 0.0 && (down.z + 0.3f32.sin()).abs() < 1e-6);
    }

    #[test]
    fn wall_at_known_distance_and_ground_rows() {
        let wall = Primitive::Box {
            center: Vec3::new(5.1, 0.0, 10.0),
            half: Vec3::new(0.1, 100.0, 10.0),
            rot: Mat3::IDENTITY,
        };
        let w = World::from_primitives(empty(Some(0.0)), vec![wall]);
        let cam = DepthCamera::upstream();
        let f = cam.render(&w, Vec3::new(0.0, 0.0, 2.0), Quat::IDENTITY);
        for v in 0..90 {
            // Ground hit along the axis at 2 * fy / (v - cy) when that is nearer than the wall.
            let expect = if v > 45 {
                (160.0 / (v as f32 - 45.0)).min(5.0)
            } else {
                5.0
            };
            for u in 0..160 {
                let d = f.at(u, v);
                assert!((d - expect).abs() < 0.01, "({u},{v}): {d} vs {expect}");
                assert_eq!(f.millimetres[v * 160 + u], (expect * 1000.0).round() as u16);
            }
        }
    }

    #[test]
    fn ground_plane_rows_and_far_limit() {
        let w = World::from_primitives(empty(Some(0.0)), vec![]);
        let cam = DepthCamera::upstream();
        let f = cam.render(&w, Vec3::new(3.0, -2.0, 1.5), Quat::from_rotation_z(0.7));
        for v in 0..90 {
            let expect = if v > 45 {
                1.5 * 80.0 / (v as f32 - 45.0)
            } else {
                f32::INFINITY
            };
            let expect = if expect > 20.0 { f32::INFINITY } else { expect };
            for u in 0..160 {
                let d = f.at(u, v);
                if expect.is_finite() {
                    assert!((d - expect).abs() < 0.01, "({u},{v}): {d} vs {expect}");
                } else {
                    assert_eq!(d, f32::INFINITY, "({u},{v})");
                    assert_eq!(f.millimetres[v * 160 + u], 0);
                }
            }
        }
    }

    #[test]
    fn sphere_on_axis_and_pitched_ground() {
        let ball = Primitive::Sphere {
            center: Vec3::new(8.0, 0.0, 2.0),
            radius: 1.0,
        };
        let w = World::from_primitives(empty(None), vec![ball]);
        let f = DepthCamera::upstream().render(&w, Vec3::new(0.0, 0.0, 2.0), Quat::IDENTITY);
        assert!((f.at(80, 45) - 7.0).abs() < 0.01);
        // Off-axis pixel: depth of the first hit, x component of the hit point.
        let ray = Intrinsics::UPSTREAM.ray(84.0, 43.0);
        let (oc, a) = (Vec3::new(-8.0, 0.0, 0.0), ray.length_squared());
        let b = oc.dot(ray);
        let t = (-b - (b * b - a * (oc.length_squared() - 1.0)).sqrt()) / a;
        assert!((f.at(84, 43) - t).abs() < 0.01);
        assert_eq!(f.at(0, 0), f32::INFINITY);
        // A camera pitched 30 deg down at 2 m sees the ground on its axis at depth 2 / sin 30.
        let g = World::from_primitives(empty(Some(0.0)), vec![]);
        let cam = DepthCamera::new(Intrinsics::UPSTREAM, 20.0, 30f32.to_radians());
        let f = cam.render(&g, Vec3::new(0.0, 0.0, 2.0), Quat::IDENTITY);
        assert!((f.at(80, 45) - 4.0).abs() < 0.01, "{}", f.at(80, 45));
        // Yawed 90 deg left, the camera faces world +y.
        let wall = Primitive::Box {
            center: Vec3::new(0.0, 6.5, 0.0),
            half: Vec3::new(100.0, 0.5, 100.0),
            rot: Mat3::IDENTITY,
        };
        let w = World::from_primitives(empty(None), vec![wall]);
        let yaw = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let f = DepthCamera::upstream().render(&w, Vec3::new(0.0, 0.0, 2.0), yaw);
        assert!(f.metres.iter().all(|&d| (d - 6.0).abs() < 0.01));
    }

    #[test]
    fn render_equals_reference_ray_casting() {
        let poses = [
            (Vec3::new(0.0, 0.0, 2.0), Quat::IDENTITY, 0.0),
            (
                Vec3::new(12.0, 3.0, 1.5),
                Quat::from_euler(glam::EulerRot::ZYX, 0.5, 0.2, -0.3),
                0.0,
            ),
            (
                Vec3::new(25.0, -4.0, 3.0),
                Quat::from_rotation_z(-0.8),
                0.25,
            ),
        ];
        for kind in MazeKind::ALL {
            let w = World::generate(&WorldParams::new(kind, 21));
            let mut hit = 0;
            // A camera inside a solid has no depth to compare (the Perlin world fills 12 %).
            for &(p, q, pitch) in poses.iter().filter(|(p, _, _)| w.sdf(*p) > 0.1) {
                let cam = DepthCamera::new(Intrinsics::UPSTREAM, 20.0, pitch);
                let fast = cam.render(&w, p, q);
                // Every 5th pixel (brute force is slow in the dev profile).
                for (i, &a) in fast.metres.iter().enumerate().step_by(5) {
                    let b = cam.reference_depth(&w, p, q, i % 160, i / 160);
                    let same = a == b || (a - b).abs() < 1e-3 * a.abs().max(1.0);
                    assert!(same, "{kind} pose {p}: pixel {i}: {a} vs {b}");
                    hit += usize::from(a.is_finite());
                }
            }
            assert!(hit > 1000, "{kind}: only {hit} finite pixels");
        }
    }

    #[test]
    fn culling_is_exact() {
        for kind in MazeKind::ALL {
            let w = World::generate(&WorldParams::new(kind, 22));
            for (p, q) in [
                (Vec3::new(0.0, 0.0, 2.0), Quat::IDENTITY),
                (
                    Vec3::new(17.0, -6.0, 2.5),
                    Quat::from_euler(glam::EulerRot::ZYX, 2.0, -0.3, 0.4),
                ),
            ] {
                let cam = DepthCamera::upstream();
                assert_eq!(
                    cam.render(&w, p, q),
                    cam.render_unculled(&w, p, q),
                    "{kind} {p}"
                );
            }
        }
    }

    /// Culling exactness over many random poses: `cargo test --release -p yopo-host -- --ignored`.
    #[test]
    #[ignore = "long; run in release"]
    fn culling_is_exact_at_scale() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for kind in MazeKind::ALL {
            let w = World::generate(&WorldParams::new(kind, 6));
            for _ in 0..60 {
                let p = Vec3::new(
                    rng.random_range(-5.0..50.0),
                    rng.random_range(-20.0..20.0),
                    rng.random_range(0.3..5.0),
                );
                let q = Quat::from_euler(
                    glam::EulerRot::ZYX,
                    rng.random_range(-3.2..3.2),
                    rng.random_range(-0.6..0.6),
                    rng.random_range(-0.6..0.6),
                );
                let cam = DepthCamera::new(Intrinsics::UPSTREAM, 20.0, rng.random_range(-0.3..0.3));
                assert_eq!(
                    cam.render(&w, p, q),
                    cam.render_unculled(&w, p, q),
                    "{kind} {p} {q}"
                );
            }
        }
    }

    #[test]
    fn inside_a_solid_sees_nothing_valid() {
        let ball = Primitive::Sphere {
            center: Vec3::new(0.0, 0.0, 2.0),
            radius: 1.0,
        };
        let w = World::from_primitives(empty(Some(0.0)), vec![ball]);
        let f = DepthCamera::upstream().render(&w, Vec3::new(0.0, 0.0, 2.0), Quat::IDENTITY);
        assert!(f.metres.iter().all(|&d| d == f32::NEG_INFINITY));
        assert!(f.millimetres.iter().all(|&d| d == 0));
    }

    #[test]
    fn frame_conversions() {
        // Rows coded by depth: row v holds 0.25 * v m; a few special values.
        let mut f = RawDepth::new(160, 90);
        for v in 0..90 {
            for u in 0..160 {
                let d = 0.25 * v as f32;
                f.metres[v * 160 + u] = d;
                f.millimetres[v * 160 + u] = to_millimetres(d);
            }
        }
        f.metres[0] = f32::INFINITY;
        f.metres[1] = f32::NAN;
        f.metres[2] = f32::NEG_INFINITY;
        let pre = PreprocessConfig::from_planner(&yopo_core::config::PlannerConfig::UPSTREAM);
        let n = f.network_frame(DepthEncoding::Float32M, &pre).unwrap();
        let n16 = f.network_frame(DepthEncoding::Mono16Mm, &pre).unwrap();
        assert_eq!(n.len(), 96 * 160);
        // Rows from 1 m on (nearer is below the planner's minimum depth and hole-filled).
        for y in 5..96 {
            let sy = y * 90 / 96; // nearest: floor(y * 0.9375)
            let want = (0.25 * sy as f32).min(20.0) / 20.0;
            assert!((n[y * 160 + 100] - want).abs() < 1e-6, "row {y}");
            assert!((n16[y * 160 + 100] - want).abs() < 1e-6, "row {y}");
        }
        assert!(n.iter().all(|v| (0.0..=1.0).contains(v)));
        assert_eq!(n[95 * 160], 1.0); // row 95 <- row 89 = 22.25 m, clipped to 20 m
        assert_eq!(to_millimetres(12.3456), 12346);
        assert_eq!(to_millimetres(f32::NAN), 0);
        assert_eq!(to_millimetres(f32::INFINITY), 0);
        assert_eq!(to_millimetres(-1.0), 0);
    }

    #[test]
    fn noise_is_seeded_and_bounded() {
        let w = World::generate(&WorldParams::new(MazeKind::Forest, 2));
        let mut cam = DepthCamera::upstream();
        cam.noise = Some(NoiseModel::default());
        let (p, q) = (Vec3::new(0.0, 0.0, 2.0), Quat::IDENTITY);
        let a = cam.render_frame(&w, p, q, 3);
        let b = cam.render_frame(&w, p, q, 3);
        let c = cam.render_frame(&w, p, q, 4);
        assert_eq!(a.millimetres, b.millimetres);
        assert_ne!(a.millimetres, c.millimetres);
        let clean = cam.render(&w, p, q);
        let (mut holes, mut valid, mut err) = (0, 0, 0.0f64);
        for (&n, &d) in a.metres.iter().zip(&clean.metres) {
            if d.is_finite() && d < 15.0 {
                if n.is_nan() {
                    holes += 1;
                } else if n.is_finite() {
                    valid += 1;
                    let s = 0.005 + 0.001 * d * d;
                    assert!((n - d).abs() < 6.0 * s, "{n} vs {d}");
                    err += f64::from(((n - d) / s).powi(2));
                }
            }
        }
        assert!(holes > 0 && valid > 1000, "{holes} holes, {valid} valid");
        let rms = (err / f64::from(valid)).sqrt();
        assert!((0.8..1.2).contains(&rms), "normalised rms {rms}");
    }
}
