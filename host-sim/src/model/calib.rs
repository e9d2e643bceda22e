//! Calibration inputs: deterministic synthetic depth frames and planner states.
//!
//! Two kinds of frames: [`sim_samples`], rendered by the simulator's camera in generated
//! worlds and preprocessed by the core (what flies), and [`synthetic_samples`], rendered
//! analytically here for tests that must not depend on the simulator: a pinhole camera at the body origin looking along +x
//! (FLU), 160x96 pixels, 90 deg horizontal field of view, over a random scene of ground plane,
//! back wall, vertical columns (tree trunks, poles) and axis-aligned boxes. Depth is the
//! distance along the optical axis (x), clipped to 20 m and divided by 20, which is what the
//! network sees after preprocessing.
//!
//! States follow the spirit of the training distribution (mostly forward velocity, small
//! accelerations, a goal about 10 m ahead within +-20 deg yaw / +-10 deg pitch).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use yopo_core::config::{PlannerConfig, INPUT_HEIGHT, INPUT_WIDTH, N_ANCHORS, OBS_CHANNELS};

use crate::model::float_ref::ObsMap;

/// One calibration sample: normalised depth (96x160, row-major, [0, 1]) and observation map.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Depth / 20 m, clipped to [0, 1].
    pub depth: Vec<f32>,
    /// Per-anchor observation map.
    pub obs: ObsMap,
    /// The body-frame state it was made from: velocity (m/s), acceleration (m/s^2), goal (m).
    pub state: [[f32; 3]; 3],
}

/// Standard normal sample (Box-Muller).
pub fn normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

enum Obstacle {
    /// Vertical cylinder: centre x, y (m), radius (m), top z (m).
    Column { x: f32, y: f32, r: f32, top: f32 },
    /// Axis-aligned box: min and max corners (m).
    Block { lo: [f32; 3], hi: [f32; 3] },
}

/// Renders one synthetic depth frame (normalised, 96x160) from `seed`.
pub fn synthetic_depth(seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_DE97);
    let max_depth = PlannerConfig::UPSTREAM.max_depth;
    let height = rng.random_range(0.5..2.5f32); // camera above ground (m)
    let ground = rng.random_bool(0.85);
    let wall = if rng.random_bool(0.5) {
        Some(rng.random_range(6.0..25.0f32))
    } else {
        None
    };
    let mut obstacles = Vec::new();
    for _ in 0..rng.random_range(0..10) {
        let x = rng.random_range(1.0..18.0f32);
        obstacles.push(Obstacle::Column {
            x,
            y: rng.random_range(-1.0..1.0f32) * x,
            r: rng.random_range(0.1..0.6),
            top: rng.random_range(-0.5..6.0),
        });
    }
    for _ in 0..rng.random_range(0..4) {
        let x = rng.random_range(2.0..15.0f32);
        let y = rng.random_range(-0.8..0.8f32) * x;
        let z = rng.random_range(-height..1.5);
        let size = [
            rng.random_range(0.3..3.0f32),
            rng.random_range(0.3..4.0f32),
            rng.random_range(0.3..3.0f32),
        ];
        obstacles.push(Obstacle::Block {
            lo: [x, y - size[1] / 2.0, z - size[2] / 2.0],
            hi: [x + size[0], y + size[1] / 2.0, z + size[2] / 2.0],
        });
    }
    let noise = rng.random_range(0.0..0.01f32);
    // Pinhole for the 160x96 network frame: 90 deg HFOV (fx = 80), rows resampled from 90.
    let fx = INPUT_WIDTH as f32 / 2.0;
    let fy = fx * INPUT_HEIGHT as f32 / 90.0;
    let (cx, cy) = (INPUT_WIDTH as f32 / 2.0, INPUT_HEIGHT as f32 / 2.0);
    let mut out = Vec::with_capacity(INPUT_WIDTH * INPUT_HEIGHT);
    for v in 0..INPUT_HEIGHT {
        for u in 0..INPUT_WIDTH {
            // Ray with unit forward component: t is the depth along x.
            let dy = (cx - u as f32 - 0.5) / fx;
            let dz = (cy - v as f32 - 0.5) / fy;
            let mut t = f32::INFINITY;
            if ground && dz < 0.0 {
                t = t.min(-height / dz);
            }
            if let Some(w) = wall {
                t = t.min(w);
            }
            for o in &obstacles {
                match *o {
                    Obstacle::Column { x, y, r, top } => {
                        // |t*(1,dy) - (x,y)|^2 = r^2
                        let a = 1.0 + dy * dy;
                        let b = -2.0 * (x + dy * y);
                        let c = x * x + y * y - r * r;
                        let disc = b * b - 4.0 * a * c;
                        if disc >= 0.0 {
                            let t0 = (-b - disc.sqrt()) / (2.0 * a);
                            if t0 > 0.0 && t0 * dz < top && t0 * dz > -height {
                                t = t.min(t0);
                            }
                        }
                    }
                    Obstacle::Block { lo, hi } => {
                        let d = [1.0, dy, dz];
                        let (mut tn, mut tf) = (0.0f32, f32::INFINITY);
                        for k in 0..3 {
                            if d[k].abs() < 1e-9 {
                                if 0.0 < lo[k] || 0.0 > hi[k] {
                                    tf = -1.0;
                                }
                            } else {
                                let (a, b) = (lo[k] / d[k], hi[k] / d[k]);
                                tn = tn.max(a.min(b));
                                tf = tf.min(a.max(b));
                            }
                        }
                        if tn <= tf && tn > 0.0 {
                            t = t.min(tn);
                        }
                    }
                }
            }
            let d = (t * (1.0 + noise * normal(&mut rng))).min(max_depth) / max_depth;
            out.push(d.clamp(0.0, 1.0));
        }
    }
    out
}

/// A random body-frame state `[vel, acc, goal]` (m/s, m/s^2, m) at training speed.
pub fn random_state(seed: u64) -> [[f32; 3]; 3] {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x57A7_E000);
    let v_max = PlannerConfig::UPSTREAM.vel_max_train;
    let vel = [
        (0.4 + 0.4 * normal(&mut rng)).clamp(0.0, 1.0) * v_max,
        0.45 * normal(&mut rng),
        0.3 * normal(&mut rng),
    ];
    let acc = [
        0.5 * normal(&mut rng),
        0.5 * normal(&mut rng),
        0.3 * normal(&mut rng),
    ];
    let yaw = (20.0f32.to_radians()) * normal(&mut rng);
    let pitch = (10.0f32.to_radians()) * normal(&mut rng);
    let dist = if rng.random_bool(0.1) {
        rng.random_range(1.0..10.0)
    } else {
        rng.random_range(10.0..30.0f32)
    };
    let goal = [
        dist * pitch.cos() * yaw.cos(),
        dist * pitch.cos() * yaw.sin(),
        dist * pitch.sin(),
    ];
    [vel, acc, goal]
}

/// The observation map of a state (the core's [`yopo_core::observe::observation_map`] with
/// the upstream configuration).
pub fn observation_map(state: &[[f32; 3]; 3]) -> ObsMap {
    let [vel, acc, goal] = *state;
    let s = yopo_core::observe::State { vel, acc, goal };
    yopo_core::observe::observation_map(&PlannerConfig::UPSTREAM, &s)
        .unwrap_or([[0.0; OBS_CHANNELS]; N_ANCHORS])
}

/// Deterministic synthetic samples `first..first + n` (calibration uses 0.., held-out
/// evaluation a disjoint range).
pub fn synthetic_samples(first: u64, n: usize) -> Vec<Sample> {
    (first..first + n as u64)
        .map(|i| {
            let state = random_state(i);
            Sample {
                depth: synthetic_depth(i),
                obs: observation_map(&state),
                state,
            }
        })
        .collect()
}

/// Reads a depth PNG (8- or 16-bit grayscale) in the upstream dataset convention
/// (`value / max` = depth / 20 m) and resamples it to 160x96 by nearest neighbour, like the
/// upstream loader (`INTER_NEAREST`).
pub fn load_depth_png(path: &std::path::Path) -> anyhow::Result<Vec<f32>> {
    use anyhow::{bail, Context};
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder
        .read_info()
        .with_context(|| format!("PNG header of {}", path.display()))?;
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .with_context(|| format!("decoding {}", path.display()))?;
    if info.color_type != png::ColorType::Grayscale {
        bail!(
            "{}: {:?} PNG, expected grayscale depth",
            path.display(),
            info.color_type
        );
    }
    let (w, h) = (info.width as usize, info.height as usize);
    let px: Vec<f32> = match info.bit_depth {
        png::BitDepth::Sixteen => buf[..w * h * 2]
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]) as f32 / 65535.0)
            .collect(),
        png::BitDepth::Eight => buf[..w * h].iter().map(|&b| b as f32 / 255.0).collect(),
        d => bail!("{}: {d:?}-bit PNG, expected 8 or 16", path.display()),
    };
    let mut out = Vec::with_capacity(INPUT_WIDTH * INPUT_HEIGHT);
    for v in 0..INPUT_HEIGHT {
        let y = (v * h / INPUT_HEIGHT).min(h - 1);
        for u in 0..INPUT_WIDTH {
            let x = (u * w / INPUT_WIDTH).min(w - 1);
            out.push(px[y * w + x].clamp(0.0, 1.0));
        }
    }
    Ok(out)
}

/// Samples from the depth PNGs of `dir` (sorted by name, at most `n`), each paired with the
/// random state of its index.
pub fn samples_from_dir(dir: &std::path::Path, n: usize) -> anyhow::Result<Vec<Sample>> {
    use anyhow::Context;
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
        .collect();
    files.sort();
    if files.is_empty() {
        anyhow::bail!("no .png depth frames in {}", dir.display());
    }
    files
        .iter()
        .take(n)
        .enumerate()
        .map(|(i, f)| {
            let state = random_state(i as u64);
            Ok(Sample {
                depth: load_depth_png(f)?,
                obs: observation_map(&state),
                state,
            })
        })
        .collect()
}

/// Samples rendered by the simulator's upstream depth camera (`crate::world::camera`, 160x90,
/// through the core's preprocessing to 160x96) in generated worlds (`crate::world`): sample `i` uses maze kind `i mod 4`
/// and world seed `(i / 4) mod 4`, a seeded collision-free pose along the course (x 0..30 m,
/// |y| < 8 m, z 1..3 m, at least 0.6 m from obstacles) with yaw ~ N(0, 20 deg), small roll and
/// pitch, and the random state of its index.
pub fn sim_samples(first: u64, n: usize) -> Vec<Sample> {
    use crate::world::camera::{DepthCamera, SIM_ENCODING};
    use crate::world::{MazeKind, World, WorldParams};
    use glam::{EulerRot, Quat, Vec3};
    use yopo_core::preprocess::PreprocessConfig;
    let cam = DepthCamera::upstream();
    let pre = PreprocessConfig::from_planner(&PlannerConfig::UPSTREAM);
    let mut worlds: std::collections::HashMap<(usize, u64), World> =
        std::collections::HashMap::new();
    (first..first + n as u64)
        .map(|i| {
            let kind_i = (i % 4) as usize;
            let seed = (i / 4) % 4;
            let world = worlds.entry((kind_i, seed)).or_insert_with(|| {
                World::generate(&WorldParams::new(MazeKind::BENCHMARK[kind_i], seed))
            });
            let mut rng = ChaCha8Rng::seed_from_u64(i ^ 0x51A1_CA11);
            let mut pos = Vec3::new(0.0, 0.0, 2.0);
            for _ in 0..100 {
                let p = Vec3::new(
                    rng.random_range(0.0..30.0),
                    rng.random_range(-8.0..8.0),
                    rng.random_range(1.0..3.0),
                );
                if world.sdf(p) > 0.6 {
                    pos = p;
                    break;
                }
            }
            let yaw = 20f32.to_radians() * normal(&mut rng);
            let pitch = 5f32.to_radians() * normal(&mut rng);
            let roll = 5f32.to_radians() * normal(&mut rng);
            let att = Quat::from_euler(EulerRot::ZYX, yaw, pitch, roll);
            let depth = cam
                .render(world, pos, att)
                .network_frame(SIM_ENCODING, &pre)
                .expect("the simulator camera's frames are valid core input");
            let state = random_state(i);
            Sample {
                depth,
                obs: observation_map(&state),
                state,
            }
        })
        .collect()
}

/// First sample index of the held-out evaluation set.
pub const HELD_OUT: u64 = 1_000_000;

/// Activation range estimator for calibration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Observed minimum and maximum.
    Minmax,
    /// The `p` and `100 - p` percentiles (p = 0.01 % by default) of all observed values.
    Percentile,
    /// The min/max range shrunk by the factor (1.0, 0.975, ... 0.2) that minimises the int8
    /// quantize-dequantize mean squared error over the observed values.
    Mse,
}

impl Method {
    /// Command-line names: `minmax`, `percentile`, `mse`.
    pub const NAMES: [&'static str; 3] = ["minmax", "percentile", "mse"];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Minmax => "minmax",
            Method::Percentile => "percentile",
            Method::Mse => "mse",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [Method::Minmax, Method::Percentile, Method::Mse]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                format!("unknown calibration method {s:?} (one of: minmax, percentile, mse)")
            })
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Mean squared error of quantizing `values` to int8 over `[lo, hi]` (affine, 256 levels).
pub fn int8_mse(values: &[f32], lo: f32, hi: f32) -> f64 {
    let scale = ((hi - lo) / 255.0).max(1e-12);
    let zp = (-128.0 - lo / scale).round().clamp(-128.0, 127.0);
    let mut e = 0.0f64;
    for &v in values {
        let q = ((v / scale).round() + zp).clamp(-128.0, 127.0);
        let d = v - (q - zp) * scale;
        e += (d as f64) * (d as f64);
    }
    e / values.len().max(1) as f64
}

/// At most `cap` values of `x`, drawn uniformly with replacement by a xorshift generator
/// (deterministic for a given state); all of `x` when it is small enough.
pub fn subsample(x: &[f32], cap: usize, state: &mut u64) -> Vec<f32> {
    if x.len() <= cap {
        return x.to_vec();
    }
    (0..cap)
        .map(|_| {
            *state ^= *state << 13;
            *state ^= *state >> 7;
            *state ^= *state << 17;
            x[(*state % x.len() as u64) as usize]
        })
        .collect()
}

/// Collects the values of one tensor over calibration frames and reports its range.
#[derive(Clone, Debug, Default)]
pub struct RangeObserver {
    min: f32,
    max: f32,
    values: Vec<f32>,
    seen: bool,
    rng: u64,
    /// Keep at most this many values per frame for percentiles (strided subsample).
    pub per_frame_cap: usize,
}

impl RangeObserver {
    /// A fresh observer.
    pub fn new() -> RangeObserver {
        RangeObserver {
            per_frame_cap: 65_536,
            ..Default::default()
        }
    }

    /// Adds one frame's values of the tensor.
    pub fn observe(&mut self, x: &[f32]) {
        for &v in x {
            if !self.seen {
                self.min = v;
                self.max = v;
                self.seen = true;
            }
            self.min = self.min.min(v);
            self.max = self.max.max(v);
        }
        // Random (not strided) subsample: a stride would alias with the HWC channel count and
        // keep only some channels.
        self.values
            .extend(subsample(x, self.per_frame_cap, &mut self.rng));
    }

    /// The range `[lo, hi]`, always containing 0 (TFLite requires real 0 to be exact).
    pub fn range(&self, method: Method, percentile: f32) -> (f32, f32) {
        let (lo, hi) = match method {
            Method::Minmax => (self.min, self.max),
            Method::Mse => {
                let (lo, hi) = (self.min.min(0.0), self.max.max(0.0));
                let mut rng = 0x9E37_79B9_7F4A_7C15u64;
                let v = subsample(&self.values, 262_144, &mut rng);
                let mut best = (int8_mse(&v, lo, hi), 1.0f32);
                for i in 1..=32 {
                    let a = 1.0 - 0.025 * i as f32;
                    let e = int8_mse(&v, a * lo, a * hi);
                    if e < best.0 {
                        best = (e, a);
                    }
                }
                (best.1 * lo, best.1 * hi)
            }
            Method::Percentile => {
                if self.values.is_empty() {
                    (0.0, 0.0)
                } else {
                    let mut v = self.values.clone();
                    v.sort_by(f32::total_cmp);
                    let n = v.len() - 1;
                    let q = (percentile / 100.0).clamp(0.0, 0.5);
                    let lo_i = (q * n as f32).round() as usize;
                    let hi_i = ((1.0 - q) * n as f32).round() as usize;
                    (v[lo_i], v[hi_i])
                }
            }
        };
        (lo.min(0.0), hi.max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_frames_are_deterministic_and_varied() {
        let a = synthetic_depth(3);
        assert_eq!(a, synthetic_depth(3));
        assert_ne!(a, synthetic_depth(4));
        assert_eq!(a.len(), INPUT_WIDTH * INPUT_HEIGHT);
        assert!(a.iter().all(|v| (0.0..=1.0).contains(v)));
        // Over a few frames there is both near and far content.
        let all: Vec<f32> = (0..8).flat_map(synthetic_depth).collect();
        assert!(all.iter().any(|&v| v < 0.1) && all.iter().any(|&v| v >= 1.0));
    }

    #[test]
    fn observation_map_rotates_into_anchor_frames() {
        // Centre cell (k = 7) has identity rotation.
        let s = [[6.0, 0.0, 0.0], [0.0, 3.0, 0.0], [20.0, 0.0, 0.0]];
        let o = observation_map(&s);
        let want = [1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0];
        for (g, w) in o[7].iter().zip(want) {
            assert!((g - w).abs() < 1e-6);
        }
        // Top-left anchor looks left and up: a forward velocity has a negative y-component
        // in its frame (the anchor x axis points to +y/+z of the body).
        assert!(o[0][1] < 0.0 && o[0][0] > 0.5);
    }

    #[test]
    fn png_frames_round_trip_and_resample() {
        let dir = std::env::temp_dir().join(format!("yopo-calib-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // A 160x90 16-bit frame (the simulator camera), left half near, right half far.
        let (w, h) = (160u32, 90u32);
        let mut data = Vec::new();
        for _y in 0..h {
            for x in 0..w {
                let v: u16 = if x < w / 2 { 6553 } else { 65535 };
                data.extend_from_slice(&v.to_be_bytes());
            }
        }
        let path = dir.join("frame_000.png");
        let mut enc = png::Encoder::new(std::fs::File::create(&path).unwrap(), w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        enc.write_header().unwrap().write_image_data(&data).unwrap();
        let s = samples_from_dir(&dir, 8).unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].depth.len(), INPUT_WIDTH * INPUT_HEIGHT);
        assert!((s[0].depth[0] - 0.1).abs() < 1e-4 && s[0].depth[INPUT_WIDTH - 1] == 1.0);
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(samples_from_dir(&dir, 8).is_err());
    }

    #[test]
    fn sim_frames_are_valid_network_frames() {
        let s = sim_samples(0, 2);
        assert_eq!(s.len(), 2);
        for x in &s {
            assert_eq!(x.depth.len(), INPUT_WIDTH * INPUT_HEIGHT);
            assert!(x.depth.iter().all(|v| (0.0..=1.0).contains(v)));
        }
        assert_ne!(s[0].depth, s[1].depth);
    }

    #[test]
    fn ranges() {
        let mut r = RangeObserver::new();
        r.observe(&[1.0, 2.0, 3.0, 100.0]);
        assert_eq!(r.range(Method::Minmax, 0.01), (0.0, 100.0));
        let mut r = RangeObserver::new();
        let v: Vec<f32> = (0..10_001).map(|i| i as f32 - 5000.0).collect();
        r.observe(&v);
        let (lo, hi) = r.range(Method::Percentile, 1.0);
        assert!((lo + 4900.0).abs() < 2.0 && (hi - 4900.0).abs() < 2.0);
        // A heavy outlier: the MSE range clips it, and its error is no worse than min/max.
        let mut r = RangeObserver::new();
        let mut v: Vec<f32> = (0..10_000).map(|i| (i % 100) as f32 / 100.0).collect();
        v.push(50.0);
        r.observe(&v);
        let (lo, hi) = r.range(Method::Mse, 0.01);
        assert_eq!(lo, 0.0);
        assert!(hi < 50.0, "{hi}");
        assert!(int8_mse(&v, lo, hi) <= int8_mse(&v, 0.0, 50.0));
    }
}
