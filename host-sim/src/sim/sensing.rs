//! What the planner and the flight controller know, against what is true.
//!
//! [`Sensing::Ideal`] is the research setting: a noise-free depth camera and the true state.
//! [`Sensing::Realistic`] (the default) flies with the errors of a real vehicle, seeded per
//! episode:
//!
//! * **depth**: an Intel RealSense D435-like stereo camera ([`d435_noise`]): depth RMS error
//!   growing with `z^2` as the D4xx datasheet's formula
//!   `RMS = z^2 * subpixel / (focal_px * baseline)` (subpixel 0.08, baseline 50 mm, focal length
//!   of the 848 x 480 profile, 87 degree HFOV: 447 px), holes on the far side of depth edges
//!   (occlusion shadows of the left-right match) and on thin structures, a minimum range of
//!   0.28 m and no return beyond 10 m;
//! * **state** ([`StateErrors`]): the estimate of a visual-inertial EKF as PX4 or ArduPilot
//!   give it: velocity with a per-episode bias (sigma 0.05 m/s per axis) and white noise
//!   (sigma 0.05 m/s), attitude with a per-episode tilt and heading bias (sigma 1 and 2 degrees)
//!   and white noise (0.3 degrees), position drifting as a random walk (0.05 m per square root of
//!   a second per axis). The planner's goal is taken from the estimated position, and the flight
//!   controller tracks the plan in its estimated frame, so the drone is where the estimate is
//!   wrong. The state's age on arrival is part of the timing model ([`super::timing`]).

use glam::{EulerRot, Quat, Vec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

use crate::world::camera::NoiseModel;

/// The sensing model of a flight.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Sensing {
    /// Noise-free depth, true state.
    Ideal,
    /// D435-like depth, estimated state.
    Realistic,
}

impl Sensing {
    /// Command-line names.
    pub const NAMES: [&'static str; 2] = ["realistic", "ideal"];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Sensing::Ideal => "ideal",
            Sensing::Realistic => "realistic",
        }
    }
}

impl std::str::FromStr for Sensing {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "ideal" => Ok(Sensing::Ideal),
            "realistic" => Ok(Sensing::Realistic),
            _ => Err(format!("unknown sensing {s:?} (one of: realistic, ideal)")),
        }
    }
}

impl std::fmt::Display for Sensing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// D4xx RMS depth error per square metre of depth: `subpixel / (focal_px * baseline_m)`.
pub fn d4xx_sigma_quadratic(subpixel: f32, focal_px: f32, baseline_m: f32) -> f32 {
    subpixel / (focal_px * baseline_m)
}

/// The D435-like depth noise of `seed` (see the module docs).
pub fn d435_noise(seed: u64) -> NoiseModel {
    // 848 x 480 at 87 degrees HFOV: fx = 424 / tan(43.5 deg) = 447 px.
    let focal = 424.0 / (43.5f32).to_radians().tan();
    NoiseModel {
        seed,
        sigma_base: 0.002,
        sigma_quadratic: d4xx_sigma_quadratic(0.08, focal, 0.050),
        dropout: 0.01,
        edge_ratio: 0.15,
        edge_hole: 0.7,
        thin_hole: 0.5,
        min_range: 0.28,
        max_range: 10.0,
    }
}

/// One episode's state-estimate errors, drawn from its seed.
#[derive(Clone, Debug)]
pub struct StateErrors {
    rng: ChaCha8Rng,
    vel_bias: Vec3,
    att_bias: Quat,
    pos: Vec3,
    unit: Normal<f32>,
    enabled: bool,
}

/// The estimate at one instant: the errors to add to the truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Position error (m, world).
    pub pos: Vec3,
    /// Velocity error (m/s, world).
    pub vel: Vec3,
    /// Attitude error: estimated = true * `att` (body).
    pub att: Quat,
}

impl Estimate {
    /// No error.
    pub const EXACT: Estimate = Estimate {
        pos: Vec3::ZERO,
        vel: Vec3::ZERO,
        att: Quat::IDENTITY,
    };
}

impl StateErrors {
    /// Velocity noise and bias sigma (m/s).
    pub const VEL_SIGMA: f32 = 0.05;
    /// Roll and pitch bias sigma (deg).
    pub const TILT_BIAS_DEG: f32 = 1.0;
    /// Heading bias sigma (deg).
    pub const YAW_BIAS_DEG: f32 = 2.0;
    /// Attitude white noise sigma (deg).
    pub const ATT_NOISE_DEG: f32 = 0.3;
    /// Position random walk (m per square root of a second, per axis).
    pub const POS_WALK: f32 = 0.05;

    /// The errors of an episode with `seed`; all zero unless `sensing` is realistic.
    pub fn new(sensing: Sensing, seed: u64) -> StateErrors {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x57A7_E5E7);
        let unit = Normal::new(0.0f32, 1.0).unwrap_or_else(|_| unreachable!());
        let mut n = || unit.sample(&mut rng);
        let vel_bias = Vec3::new(n(), n(), n()) * Self::VEL_SIGMA;
        let (r, p, y) = (
            (n() * Self::TILT_BIAS_DEG).to_radians(),
            (n() * Self::TILT_BIAS_DEG).to_radians(),
            (n() * Self::YAW_BIAS_DEG).to_radians(),
        );
        StateErrors {
            rng,
            vel_bias,
            att_bias: Quat::from_euler(EulerRot::ZYX, y, p, r),
            pos: Vec3::ZERO,
            unit,
            enabled: sensing == Sensing::Realistic,
        }
    }

    /// Advances the position random walk by `dt` s and draws this instant's errors.
    pub fn step(&mut self, dt: f32) -> Estimate {
        if !self.enabled {
            return Estimate::EXACT;
        }
        let s = Self::POS_WALK * dt.max(0.0).sqrt();
        let mut n = || self.unit.sample(&mut self.rng);
        self.pos += Vec3::new(n(), n(), n()) * s;
        let vel = self.vel_bias + Vec3::new(n(), n(), n()) * Self::VEL_SIGMA;
        let a = Self::ATT_NOISE_DEG.to_radians();
        let noise = Quat::from_euler(EulerRot::ZYX, n() * a, n() * a, n() * a);
        Estimate {
            pos: self.pos,
            vel,
            att: self.att_bias * noise,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d435_error_grows_with_the_square_of_depth() {
        let n = d435_noise(1);
        // D435 at 848 x 480: about 2 % of depth at 4 m (the datasheet's order of magnitude).
        let sigma = |z: f32| n.sigma_base + n.sigma_quadratic * z * z;
        assert!((0.04..0.08).contains(&sigma(4.0)), "{}", sigma(4.0));
        assert!((sigma(8.0) - n.sigma_base) / (sigma(4.0) - n.sigma_base) > 3.9);
    }

    #[test]
    fn state_errors_are_seeded_and_ideal_is_exact() {
        let mut a = StateErrors::new(Sensing::Realistic, 7);
        let mut b = StateErrors::new(Sensing::Realistic, 7);
        let mut c = StateErrors::new(Sensing::Realistic, 8);
        let (x, y, z) = (a.step(0.02), b.step(0.02), c.step(0.02));
        assert_eq!(x, y);
        assert_ne!(x, z);
        assert!(x.vel.length() < 0.5 && x.pos.length() < 0.1);
        let mut i = StateErrors::new(Sensing::Ideal, 7);
        assert_eq!(i.step(0.02), Estimate::EXACT);
    }

    #[test]
    fn names_round_trip() {
        for s in [Sensing::Ideal, Sensing::Realistic] {
            assert_eq!(s.name().parse::<Sensing>(), Ok(s));
        }
        assert!("perfect".parse::<Sensing>().is_err());
    }
}
