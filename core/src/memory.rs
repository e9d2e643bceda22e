//! Obstacle memory: what the camera saw a moment ago, held against the plan.
//!
//! YOPO plans only inside the camera's field of view. When the drone flies round the end of a
//! wall or past a tree beside it, the obstacle it just saw is already outside the image, and
//! a candidate whose corridor the network admitted can still cut through it. The memory keeps
//! the nearest depth points of recent frames in a world-fixed *odometry* frame (the flight
//! controller's estimate: any frame in which the drone's position and attitude are known) and
//! vetoes a candidate whose first seconds pass one of them that the camera no longer sees:
//!
//! ```text
//! depth (i8 96x160) --remember--> points (odometry frame, ring of MEMORY_POINTS)
//! candidate trajectory --clear?--> samples within horizon_s, against the points out of view
//! ```
//!
//! 1. **Remember** ([`ObstacleMemory::remember`], at most once per
//!    [`MemoryConfig::every_s`]): the network's input image is cut into
//!    [`CELL_ROWS`] x [`CELL_COLS`] cells; each cell's nearest pixel nearer than
//!    [`MemoryConfig::range_m`] is back-projected through the network camera
//!    ([`crate::camera::NETWORK_CAMERA`]) and stored with its time. The ring overwrites the
//!    oldest point; points older than [`MemoryConfig::keep_s`] are ignored.
//! 2. **Gather** (once per plan): the points still young enough, within reach of the
//!    trajectories (`radius_m` plus the distance the drone can fly in `horizon_s` at the
//!    planner's speed limit) and *outside* the network camera's view now are copied, in the
//!    current body frame, into a short list. Points in view are the network's business: its
//!    corridor is trained on them, and a veto there would second-guess it with a cruder
//!    test.
//! 3. **Clear?** ([`ObstacleMemory::clear`]): a trajectory is blocked when one of its samples
//!    every [`MemoryConfig::step_s`] up to [`MemoryConfig::horizon_s`] comes within
//!    [`MemoryConfig::radius_m`] of a gathered point. The planner then flies the best admitted
//!    candidate that is clear; when none is, the plan brakes (nothing admitted).
//!
//! All of it is a fixed-size value ([`MEMORY_BYTES`] at most), no allocation; the time is the
//! caller's clock in microseconds, and the same inputs give the same bits everywhere (plain
//! multiplies and adds, one `libm::sqrtf` per pose).
use crate::camera::NETWORK_CAMERA;
use crate::config::{PlannerConfig, INPUT_HEIGHT, INPUT_WIDTH};
use crate::link::convert::normalized;
use crate::minco::Trajectory;
use crate::nn::graph::QuantParams;
use crate::preprocess::INPUT_PIXELS;
use micromath::vector::F32x3;
pub use micromath::Quaternion;

/// Rows of cells the image is cut into (16 pixel rows each).
pub const CELL_ROWS: usize = 6;
/// Columns of cells (16 pixel columns each).
pub const CELL_COLS: usize = 10;
/// Points one frame adds at most.
pub const CELLS: usize = CELL_ROWS * CELL_COLS;
/// Capacity of the ring of remembered points.
pub const MEMORY_POINTS: usize = 1024;
/// Capacity of the per-plan list of points out of view and within reach.
pub const NEAR_POINTS: usize = 256;
/// Upper bound of `size_of::<ObstacleMemory>()` (bytes), checked by a test.
pub const MEMORY_BYTES: usize = 24 * 1024;

/// Fraction of the network camera's half-angles inside which a point counts as in view.
const VIEW_MARGIN: f32 = 0.95;

/// Thresholds of the memory (seconds, metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MemoryConfig {
    /// How long a point is kept (s).
    pub keep_s: f32,
    /// Only depths nearer than this are remembered (m).
    pub range_m: f32,
    /// Smallest interval between two remembered frames (s); the ring holds
    /// `MEMORY_POINTS / CELLS` frames, so `keep_s / every_s` must not exceed that.
    pub every_s: f32,
    /// A trajectory sample nearer than this to a point is blocked (m).
    pub radius_m: f32,
    /// How much of a trajectory is checked (s).
    pub horizon_s: f32,
    /// Sampling step along the trajectory (s).
    pub step_s: f32,
}

impl MemoryConfig {
    /// The shipped thresholds (chosen on the walls tuning seeds, `docs/SIM_BENCHMARK.md`).
    pub const DEFAULT: MemoryConfig = MemoryConfig {
        keep_s: 1.5,
        range_m: 6.0,
        every_s: 0.1,
        radius_m: 0.3,
        horizon_s: 1.0,
        step_s: 0.05,
    };

    /// Checks every field.
    pub fn validate(&self) -> Result<(), MemoryError> {
        let positive = [
            (self.keep_s, "keep_s", 60.0),
            (self.range_m, "range_m", 50.0),
            (self.radius_m, "radius_m", 5.0),
            (self.horizon_s, "horizon_s", 10.0),
            (self.step_s, "step_s", 1.0),
        ];
        for (v, name, max) in positive {
            if !(v > 0.0 && v <= max) {
                return Err(MemoryError::OutOfRange(name));
            }
        }
        if !(self.every_s >= 0.0 && self.every_s <= 10.0) {
            return Err(MemoryError::OutOfRange("every_s"));
        }
        if self.horizon_s / self.step_s > 200.0 {
            return Err(MemoryError::OutOfRange("step_s"));
        }
        // The ring must hold every frame that is still young enough.
        let frames = (MEMORY_POINTS / CELLS) as f32;
        if self.keep_s > frames * self.every_s.max(1e-3) {
            return Err(MemoryError::OutOfRange("keep_s"));
        }
        Ok(())
    }
}

impl Default for MemoryConfig {
    fn default() -> Self {
        MemoryConfig::DEFAULT
    }
}

/// What the memory refuses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MemoryError {
    /// A configuration field is outside its range (its name).
    OutOfRange(&'static str),
    /// The pose has a non-finite component or an attitude quaternion whose squared norm is
    /// below [`crate::link::convert::MIN_QUATERNION_NORM_SQ`] or not finite.
    BadPose,
    /// The depth image does not have [`INPUT_PIXELS`] pixels.
    DepthLength {
        /// Pixels found.
        found: usize,
    },
}

impl core::fmt::Display for MemoryError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MemoryError::OutOfRange(field) => write!(f, "memory field {field} is out of range"),
            MemoryError::BadPose => write!(
                f,
                "pose has a non-finite component or a degenerate attitude quaternion"
            ),
            MemoryError::DepthLength { found } => {
                write!(f, "depth image has {found} pixels, expected {INPUT_PIXELS}")
            }
        }
    }
}

impl core::error::Error for MemoryError {}

/// The drone's pose in the odometry frame: position (m) and the attitude that turns FLU body
/// vectors into odometry-frame vectors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Position (m), odometry frame.
    pub position: [f32; 3],
    /// Attitude, body FLU -> odometry frame; any non-zero norm (normalised here).
    pub attitude: Quaternion,
}

/// A validated pose: unit attitude.
#[derive(Clone, Copy, Debug)]
struct UnitPose {
    position: [f32; 3],
    attitude: Quaternion,
}

impl UnitPose {
    fn new(pose: &Pose) -> Result<UnitPose, MemoryError> {
        if !pose.position.iter().all(|v| v.is_finite()) {
            return Err(MemoryError::BadPose);
        }
        Ok(UnitPose {
            position: pose.position,
            attitude: normalized(pose.attitude).map_err(|_| MemoryError::BadPose)?,
        })
    }

    /// Body point -> odometry frame.
    fn odom_of(&self, b: [f32; 3]) -> [f32; 3] {
        let r = self.attitude.rotate(F32x3 {
            x: b[0],
            y: b[1],
            z: b[2],
        });
        [
            r.x + self.position[0],
            r.y + self.position[1],
            r.z + self.position[2],
        ]
    }

    /// Odometry point -> body frame.
    fn body_of(&self, p: [f32; 3]) -> [f32; 3] {
        let r = self.attitude.conj().rotate(F32x3 {
            x: p[0] - self.position[0],
            y: p[1] - self.position[1],
            z: p[2] - self.position[2],
        });
        [r.x, r.y, r.z]
    }
}

/// Whether a body point lies inside the network camera's view (in front, within the half
/// angles shrunk by [`VIEW_MARGIN`], nearer than `max_depth`).
fn in_view(b: [f32; 3], max_depth: f32) -> bool {
    let [x, y, z] = b;
    let tan_h = VIEW_MARGIN * NETWORK_CAMERA.cx / NETWORK_CAMERA.fx;
    let tan_v = VIEW_MARGIN * NETWORK_CAMERA.cy / NETWORK_CAMERA.fy;
    x > 0.0 && x < max_depth && libm::fabsf(y) <= tan_h * x && libm::fabsf(z) <= tan_v * x
}

/// Recent obstacle points and the per-plan list gathered from them (see the module docs).
#[derive(Clone, Debug)]
pub struct ObstacleMemory {
    config: MemoryConfig,
    points: [[f32; 3]; MEMORY_POINTS],
    stamps_us: [u64; MEMORY_POINTS],
    len: usize,
    next: usize,
    last_us: Option<u64>,
    near: [[f32; 3]; NEAR_POINTS],
    near_len: usize,
    /// More points were in reach than [`NEAR_POINTS`] at the last gather.
    overflow: bool,
}

impl ObstacleMemory {
    /// An empty memory; `config` is validated.
    pub fn new(config: MemoryConfig) -> Result<Self, MemoryError> {
        config.validate()?;
        Ok(ObstacleMemory {
            config,
            points: [[0.0; 3]; MEMORY_POINTS],
            stamps_us: [0; MEMORY_POINTS],
            len: 0,
            next: 0,
            last_us: None,
            near: [[0.0; 3]; NEAR_POINTS],
            near_len: 0,
            overflow: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MemoryConfig {
        &self.config
    }

    /// Forgets every point (a new flight, or an odometry reset).
    pub fn reset(&mut self) {
        self.len = 0;
        self.next = 0;
        self.last_us = None;
        self.near_len = 0;
        self.overflow = false;
    }

    /// When the last frame was remembered (µs), if any.
    pub fn remembered_at(&self) -> Option<u64> {
        self.last_us
    }

    /// Samples [`ObstacleMemory::clear`] takes of a trajectory at most.
    pub fn samples(&self) -> u32 {
        (self.config.horizon_s / self.config.step_s).min(200.0) as u32
    }

    /// Points held (young or old).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no point is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Points the last [`ObstacleMemory::gather`] kept (out of view and within reach).
    pub fn near(&self) -> &[[f32; 3]] {
        self.near.get(..self.near_len).unwrap_or(&[])
    }

    /// Whether the last gather found more points in reach than it could keep (the nearest
    /// ones are not preferred: the list holds the first [`NEAR_POINTS`] in ring order).
    pub fn overflowed(&self) -> bool {
        self.overflow
    }

    /// Remembers the nearest point of every cell of the network's quantized input image
    /// (`depth_q`, 96 x 160, `quant` its input scale, normalised over `max_depth` metres) seen
    /// from `pose` at `now_us`; frames closer than [`MemoryConfig::every_s`] to the last
    /// remembered one are skipped. Returns the points added.
    pub fn remember(
        &mut self,
        now_us: u64,
        pose: &Pose,
        depth_q: &[i8],
        quant: QuantParams,
        max_depth: f32,
    ) -> Result<usize, MemoryError> {
        if depth_q.len() != INPUT_PIXELS {
            return Err(MemoryError::DepthLength {
                found: depth_q.len(),
            });
        }
        let scale = quant.scale * max_depth;
        let zero = f32::from(quant.zero_point);
        self.remember_with(now_us, pose, |i| {
            depth_q
                .get(i)
                .map_or(f32::INFINITY, |&q| scale * (f32::from(q) - zero))
        })
    }

    /// [`ObstacleMemory::remember`] from a normalised image (`[0, 1]` over `max_depth`), as the
    /// float reference preprocesses it.
    pub fn remember_normalised(
        &mut self,
        now_us: u64,
        pose: &Pose,
        depth: &[f32],
        max_depth: f32,
    ) -> Result<usize, MemoryError> {
        if depth.len() != INPUT_PIXELS {
            return Err(MemoryError::DepthLength { found: depth.len() });
        }
        self.remember_with(now_us, pose, |i| {
            depth.get(i).map_or(f32::INFINITY, |&d| d * max_depth)
        })
    }

    fn remember_with(
        &mut self,
        now_us: u64,
        pose: &Pose,
        metres: impl Fn(usize) -> f32,
    ) -> Result<usize, MemoryError> {
        let pose = UnitPose::new(pose)?;
        if let Some(last) = self.last_us {
            if now_us >= last && now_us - last < us(self.config.every_s) {
                return Ok(0);
            }
        }
        self.last_us = Some(now_us);
        let (ch, cw) = (INPUT_HEIGHT / CELL_ROWS, INPUT_WIDTH / CELL_COLS);
        let mut added = 0;
        for cell in 0..CELLS {
            let (r0, c0) = ((cell / CELL_COLS) * ch, (cell % CELL_COLS) * cw);
            // The nearest pixel of the cell (the first on a tie, row-major).
            let mut best = (f32::INFINITY, 0usize, 0usize);
            for v in r0..r0 + ch {
                for u in c0..c0 + cw {
                    let d = metres(v * INPUT_WIDTH + u);
                    if d < best.0 {
                        best = (d, u, v);
                    }
                }
            }
            let (d, u, v) = best;
            if !(d > 0.0 && d < self.config.range_m) {
                continue;
            }
            let a = (NETWORK_CAMERA.cx - u as f32) / NETWORK_CAMERA.fx;
            let b = (NETWORK_CAMERA.cy - v as f32) / NETWORK_CAMERA.fy;
            let p = pose.odom_of([d, d * a, d * b]);
            if let (Some(slot), Some(stamp)) = (
                self.points.get_mut(self.next),
                self.stamps_us.get_mut(self.next),
            ) {
                *slot = p;
                *stamp = now_us;
            }
            self.next = (self.next + 1) % MEMORY_POINTS;
            self.len = (self.len + 1).min(MEMORY_POINTS);
            added += 1;
        }
        Ok(added)
    }

    /// Collects, for the plans of the state seen from `pose` at `now_us`, the points kept no
    /// longer than `keep_s`, out of the network camera's view and within reach, in the body
    /// frame; `planner` gives the speed limit and the depth range. Returns how many.
    pub fn gather(
        &mut self,
        now_us: u64,
        pose: &Pose,
        planner: &PlannerConfig,
    ) -> Result<usize, MemoryError> {
        let pose = UnitPose::new(pose)?;
        let reach = self.config.radius_m + planner.vel_max().max(0.0) * self.config.horizon_s;
        let reach2 = reach * reach;
        let keep = us(self.config.keep_s);
        self.near_len = 0;
        self.overflow = false;
        for (p, &t) in self.points.iter().zip(&self.stamps_us).take(self.len) {
            if t > now_us || now_us - t > keep {
                continue;
            }
            let b = pose.body_of(*p);
            if b[0] * b[0] + b[1] * b[1] + b[2] * b[2] > reach2 || in_view(b, planner.max_depth) {
                continue;
            }
            match self.near.get_mut(self.near_len) {
                Some(slot) => {
                    *slot = b;
                    self.near_len += 1;
                }
                None => {
                    self.overflow = true;
                    break;
                }
            }
        }
        Ok(self.near_len)
    }

    /// Whether `trajectory` (body frame of the last [`ObstacleMemory::gather`]) keeps
    /// `radius_m` from every gathered point over its first `horizon_s`.
    pub fn clear(&self, trajectory: &Trajectory) -> bool {
        let near = self.near();
        if near.is_empty() {
            return true;
        }
        let r2 = self.config.radius_m * self.config.radius_m;
        let end = self.config.horizon_s.min(trajectory.duration());
        let mut k = 1u32;
        loop {
            let t = k as f32 * self.config.step_s;
            if t > end || k > 200 {
                return true;
            }
            let s = trajectory.sample(t).0.p;
            let hit = near.iter().any(|q| {
                let d = [q[0] - s[0], q[1] - s[1], q[2] - s[2]];
                d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2
            });
            if hit {
                return false;
            }
            k += 1;
        }
    }
}

/// Seconds -> microseconds (saturating, negative -> 0).
fn us(s: f32) -> u64 {
    (s.max(0.0) * 1e6) as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::minco::Pva;

    const LEVEL: Pose = Pose {
        position: [0.0; 3],
        attitude: Quaternion::IDENTITY,
    };

    fn unit_quant() -> QuantParams {
        // q = -128 .. 127 -> d = (q + 128) / 255 of max_depth.
        QuantParams {
            scale: 1.0 / 255.0,
            zero_point: -128,
        }
    }

    /// A far image (all 20 m) with one near blob at `metres` over rows/cols.
    fn image(
        rows: core::ops::Range<usize>,
        cols: core::ops::Range<usize>,
        metres: f32,
    ) -> [i8; INPUT_PIXELS] {
        let mut img = [127i8; INPUT_PIXELS];
        let q = (metres / 20.0 * 255.0 - 128.0).round() as i8;
        for v in rows {
            for u in cols.clone() {
                img[v * INPUT_WIDTH + u] = q;
            }
        }
        img
    }

    fn yaw(rad: f32) -> Quaternion {
        Quaternion::new(libm::cosf(rad / 2.0), 0.0, 0.0, libm::sinf(rad / 2.0))
    }

    fn straight(vx: f32, vy: f32) -> Trajectory {
        let head = Pva {
            p: [0.0; 3],
            v: [vx, vy, 0.0],
            a: [0.0; 3],
        };
        let end = Pva {
            p: [vx * 2.0, vy * 2.0, 0.0],
            v: [vx, vy, 0.0],
            a: [0.0; 3],
        };
        Trajectory::solve(&head, [vx, vy, 0.0], &end, [1.0, 1.0]).unwrap()
    }

    #[test]
    fn the_default_is_valid_and_fits_its_bound() {
        assert!(MemoryConfig::DEFAULT.validate().is_ok());
        assert!(core::mem::size_of::<ObstacleMemory>() <= MEMORY_BYTES);
    }

    #[test]
    fn every_field_is_checked() {
        let d = MemoryConfig::DEFAULT;
        let bad = [
            (MemoryConfig { keep_s: 0.0, ..d }, "keep_s"),
            (MemoryConfig { keep_s: 100.0, ..d }, "keep_s"),
            (
                MemoryConfig {
                    range_m: f32::NAN,
                    ..d
                },
                "range_m",
            ),
            (
                MemoryConfig {
                    radius_m: -1.0,
                    ..d
                },
                "radius_m",
            ),
            (
                MemoryConfig {
                    horizon_s: 0.0,
                    ..d
                },
                "horizon_s",
            ),
            (MemoryConfig { step_s: 0.0, ..d }, "step_s"),
            (MemoryConfig { step_s: 0.001, ..d }, "step_s"),
            (MemoryConfig { every_s: -0.1, ..d }, "every_s"),
            // 17 frames of 60 points fit the ring: 1.5 s at 0.05 s would need 30.
            (MemoryConfig { every_s: 0.05, ..d }, "keep_s"),
        ];
        for (c, field) in bad {
            assert_eq!(c.validate(), Err(MemoryError::OutOfRange(field)), "{c:?}");
            assert!(ObstacleMemory::new(c).is_err());
        }
    }

    #[test]
    fn bad_inputs_are_refused() {
        let mut m = ObstacleMemory::new(MemoryConfig::DEFAULT).unwrap();
        let img = image(0..1, 0..1, 2.0);
        assert_eq!(
            m.remember(0, &LEVEL, &img[..100], unit_quant(), 20.0),
            Err(MemoryError::DepthLength { found: 100 })
        );
        for pose in [
            Pose {
                position: [f32::NAN, 0.0, 0.0],
                ..LEVEL
            },
            Pose {
                attitude: Quaternion::new(0.0, 0.0, 0.0, 0.0),
                ..LEVEL
            },
            Pose {
                attitude: Quaternion::new(f32::INFINITY, 0.0, 0.0, 0.0),
                ..LEVEL
            },
        ] {
            assert_eq!(
                m.remember(0, &pose, &img, unit_quant(), 20.0),
                Err(MemoryError::BadPose)
            );
            assert_eq!(
                m.gather(0, &pose, &PlannerConfig::UPSTREAM),
                Err(MemoryError::BadPose)
            );
        }
        assert!(m.is_empty());
    }

    #[test]
    fn a_cell_gives_its_nearest_pixel_back_projected() {
        let mut m = ObstacleMemory::new(MemoryConfig::DEFAULT).unwrap();
        // Column 80 is the optical axis; rows 40..48 lie in one cell, above it.
        let img = image(40..48, 80..81, 3.0);
        assert_eq!(m.remember(0, &LEVEL, &img, unit_quant(), 20.0).unwrap(), 1);
        let p = m.points[0];
        let d = (3.0f32 / 20.0 * 255.0).round() / 255.0 * 20.0;
        assert!((p[0] - d).abs() < 1e-5, "{p:?}");
        assert!(p[1].abs() < 1e-6);
        // The first nearest pixel in row-major order is row 40: above the axis.
        assert!((p[2] - d * (48.5 - 40.0) / (256.0 / 3.0)).abs() < 1e-5);
        // Far pixels are not remembered; a frame within every_s is skipped.
        assert_eq!(
            m.remember(50_000, &LEVEL, &img, unit_quant(), 20.0)
                .unwrap(),
            0
        );
        let far = image(0..96, 0..160, 7.0);
        assert_eq!(
            m.remember(200_000, &LEVEL, &far, unit_quant(), 20.0)
                .unwrap(),
            0
        );
        assert_eq!(m.len(), 1);
    }

    #[test]
    fn an_obstacle_seen_ahead_blocks_once_it_is_beside() {
        let long = MemoryConfig {
            horizon_s: 1.5,
            ..MemoryConfig::DEFAULT
        };
        let mut m = ObstacleMemory::new(long).unwrap();
        let cfg = PlannerConfig::UPSTREAM;
        // A post 2 m ahead, 1 m left: image columns 80 - 40 = 40.
        let img = image(44..52, 38..42, 2.0);
        assert!(m.remember(0, &LEVEL, &img, unit_quant(), 20.0).unwrap() >= 1);
        // Still in view from here: not gathered.
        assert_eq!(m.gather(0, &LEVEL, &cfg).unwrap(), 0);
        assert!(m.clear(&straight(1.0, 0.5)));
        // Yawed 90 degrees to the right, the post is behind the camera's edge.
        let turned = Pose {
            attitude: yaw(-core::f32::consts::FRAC_PI_2),
            ..LEVEL
        };
        assert!(m.gather(100_000, &turned, &cfg).unwrap() >= 1);
        // In the turned body frame the post is at (-1, 2): a path to body -x, +y runs into it
        // after 1.4 s, inside the horizon.
        assert!(!m.clear(&straight(-0.75, 1.5)));
        // The same path checked over 1 s only is clear.
        let short = ObstacleMemory {
            config: MemoryConfig {
                horizon_s: 1.0,
                ..MemoryConfig::DEFAULT
            },
            ..m.clone()
        };
        assert!(short.clear(&straight(-0.75, 1.5)));
        // A path straight ahead of the turned drone stays clear.
        assert!(m.clear(&straight(1.0, 0.0)));
        // Forgotten after keep_s.
        assert_eq!(m.gather(1_700_000, &turned, &cfg).unwrap(), 0);
        assert!(m.clear(&straight(-0.75, 1.5)));
    }

    #[test]
    fn the_ring_never_grows_past_its_capacity() {
        let mut m = ObstacleMemory::new(MemoryConfig::DEFAULT).unwrap();
        let img = image(0..96, 0..160, 2.0);
        for k in 0..40u64 {
            let pose = Pose {
                position: [k as f32 * 0.3, 0.0, 0.0],
                ..LEVEL
            };
            assert_eq!(
                m.remember(k * 100_000, &pose, &img, unit_quant(), 20.0)
                    .unwrap(),
                CELLS
            );
            assert!(m.len() <= MEMORY_POINTS);
            let n = m
                .gather(k * 100_000, &pose, &PlannerConfig::UPSTREAM)
                .unwrap();
            assert!(n <= NEAR_POINTS);
        }
        assert_eq!(m.len(), MEMORY_POINTS);
        m.reset();
        assert!(m.is_empty());
        assert!(m.near().is_empty());
    }
}
