//! Calibration inputs: deterministic synthetic depth frames and planner states.
//!
//! Until the simulator camera renders real scenes, calibration and held-out evaluation use
//! frames rendered analytically here: a pinhole camera at the body origin looking along +x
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

use crate::float_ref::ObsMap;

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

/// First sample index of the held-out evaluation set.
pub const HELD_OUT: u64 = 1_000_000;

/// Activation range estimator for calibration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// Observed minimum and maximum.
    Minmax,
    /// The `p` and `100 - p` percentiles (p = 0.01 % by default) of all observed values.
    Percentile,
}

/// Collects the values of one tensor over calibration frames and reports its range.
#[derive(Clone, Debug, Default)]
pub struct RangeObserver {
    min: f32,
    max: f32,
    values: Vec<f32>,
    seen: bool,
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
        let stride = x.len().div_ceil(self.per_frame_cap.max(1)).max(1);
        self.values.extend(x.iter().step_by(stride));
    }

    /// The range `[lo, hi]`, always containing 0 (TFLite requires real 0 to be exact).
    pub fn range(&self, method: Method, percentile: f32) -> (f32, f32) {
        let (lo, hi) = match method {
            Method::Minmax => (self.min, self.max),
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
    fn ranges() {
        let mut r = RangeObserver::new();
        r.observe(&[1.0, 2.0, 3.0, 100.0]);
        assert_eq!(r.range(Method::Minmax, 0.01), (0.0, 100.0));
        let mut r = RangeObserver::new();
        let v: Vec<f32> = (0..10_001).map(|i| i as f32 - 5000.0).collect();
        r.observe(&v);
        let (lo, hi) = r.range(Method::Percentile, 1.0);
        assert!((lo + 4900.0).abs() < 2.0 && (hi - 4900.0).abs() < 2.0);
    }
}
