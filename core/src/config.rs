//! Planner configuration: the upstream YOPO-MINCO defaults and deploy-speed scaling.
//!
//! The network is trained at one speed (`train_speed`, 6 m/s upstream) and deployed at
//! another (`deploy_speed`). Because the trajectory is piecewise polynomial, deploying at `v`
//! only rescales the time axis by `alpha = train_speed / v`: durations are multiplied by
//! `alpha`, velocity limits by `1/alpha`, acceleration limits by `1/alpha^2`; every spatial
//! quantity (radii, cones, corridor) is unchanged. See the report, "Time-Scale Invariance".
//!
//! Every field here is a configuration of the upstream contract; [`PlannerConfig::UPSTREAM`]
//! is the default, and [`PlannerConfig::validate`] rejects values the core cannot honour.

/// Rows of the anchor grid (vertical), fixed at compile time.
pub const GRID_ROWS: usize = 3;
/// Columns of the anchor grid (horizontal), fixed at compile time.
pub const GRID_COLS: usize = 5;
/// Number of homotopy anchors = candidates per frame.
pub const N_ANCHORS: usize = GRID_ROWS * GRID_COLS;
/// Corridor balls predicted per candidate.
pub const CORRIDOR_BALLS: usize = 10;
/// Observation channels per anchor: velocity, acceleration, goal (3 each).
pub const OBS_CHANNELS: usize = 9;
/// Raw head channels per anchor: 14 trajectory + 1 score + 2 x corridor balls.
pub const HEAD_CHANNELS: usize = 14 + 1 + 2 * CORRIDOR_BALLS;
/// Network input height (rows), pixels.
pub const INPUT_HEIGHT: usize = 96;
/// Network input width (columns), pixels.
pub const INPUT_WIDTH: usize = 160;

/// Planner configuration. All angles in degrees, distances in metres, times in seconds,
/// speeds in m/s, accelerations in m/s^2.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    postcard::experimental::max_size::MaxSize,
)]
pub struct PlannerConfig {
    /// Horizontal camera field of view covered by the anchor grid (deg). Also the range of the
    /// tail yaw (`+-hfov/2`).
    pub camera_hfov_deg: f32,
    /// Vertical camera field of view covered by the anchor grid (deg). Also the range of the
    /// tail pitch (`+-vfov/2`).
    pub camera_vfov_deg: f32,
    /// Half-cone of each anchor's frustum in yaw (deg).
    pub anchor_half_yaw_deg: f32,
    /// Half-cone of each anchor's frustum in pitch (deg).
    pub anchor_half_pitch_deg: f32,
    /// Maximum radius of the inner waypoint and of the tail position (m).
    pub tail_radius_max: f32,
    /// Goal clipping length for the observation (m).
    pub goal_length: f32,
    /// Maximum depth range; depth is normalised by it (m).
    pub max_depth: f32,
    /// Speed the network was trained at (m/s).
    pub train_speed: f32,
    /// Velocity limit at training speed (m/s); normalises the observed velocity.
    pub vel_max_train: f32,
    /// Acceleration limit at training speed (m/s^2); normalises the observed acceleration.
    pub acc_max_train: f32,
    /// Speed the planner is deployed at (m/s).
    pub deploy_speed: f32,
    /// Warp length of the corridor radius, `y = 1 - exp(-d / lambda)` (m).
    pub radius_warp_lambda: f32,
    /// Lower bound of the corridor scale `b`.
    pub radius_b_min: f32,
    /// Upper bound of the corridor scale `b`.
    pub radius_b_max: f32,
    /// Clearance a candidate's corridor must guarantee to be admitted (m).
    pub admission_radius: f32,
    /// Minimum duration of each MINCO piece at training speed (s); guards the solve.
    pub min_piece_duration: f32,
    /// Top-k continuity: among the `k` best admitted candidates pick the one whose inner
    /// waypoint is closest to the previous plan's. `1` disables it.
    pub topk: u8,
}

/// A configuration value the core cannot honour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfigError {
    /// A field is NaN, infinite, zero or negative where it must be positive.
    NotPositive(&'static str),
    /// A field is outside the range the core supports.
    OutOfRange(&'static str),
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ConfigError::NotPositive(name) => write!(
                f,
                "configuration field `{name}` must be a finite number greater than 0"
            ),
            ConfigError::OutOfRange(name) => write!(
                f,
                "configuration field `{name}` is outside the range the core supports"
            ),
        }
    }
}

impl core::error::Error for ConfigError {}

/// Largest accepted distance field (`tail_radius_max`, `goal_length`, `max_depth`), metres.
pub const MAX_DISTANCE: f32 = 1000.0;

impl PlannerConfig {
    /// The upstream YOPO-MINCO defaults (its trajectory-optimisation configuration,
    /// `traj_opt.yaml`).
    pub const UPSTREAM: PlannerConfig = PlannerConfig {
        camera_hfov_deg: 90.0,
        camera_vfov_deg: 60.0,
        anchor_half_yaw_deg: 15.0,
        anchor_half_pitch_deg: 15.0,
        tail_radius_max: 10.0,
        goal_length: 10.0,
        max_depth: 20.0,
        train_speed: 6.0,
        vel_max_train: 6.0,
        acc_max_train: 6.0,
        deploy_speed: 6.0,
        radius_warp_lambda: 2.0,
        radius_b_min: 0.02,
        radius_b_max: 0.5,
        admission_radius: 0.05,
        min_piece_duration: 0.1,
        topk: 1,
    };

    /// The upstream defaults deployed at `speed` m/s.
    pub const fn at_speed(speed: f32) -> PlannerConfig {
        let mut c = Self::UPSTREAM;
        c.deploy_speed = speed;
        c
    }

    /// Time scale `alpha = train_speed / deploy_speed`: deployed durations are training
    /// durations times `alpha`.
    pub fn time_scale(&self) -> f32 {
        self.train_speed / self.deploy_speed
    }

    /// Velocity limit at the deploy speed (m/s): `vel_max_train / alpha`.
    pub fn vel_max(&self) -> f32 {
        self.vel_max_train / self.time_scale()
    }

    /// Acceleration limit at the deploy speed (m/s^2): `acc_max_train / alpha^2`.
    pub fn acc_max(&self) -> f32 {
        let a = self.time_scale();
        self.acc_max_train / (a * a)
    }

    /// Nominal duration of one trajectory segment at training speed (s):
    /// `tail_radius_max / vel_max_train` (1.667 s upstream).
    pub fn segment_time_train(&self) -> f32 {
        self.tail_radius_max / self.vel_max_train
    }

    /// Initial (centre) duration of each of the two pieces at the deploy speed (s):
    /// `segment_time_train / 2 * alpha`.
    pub fn piece_duration_init(&self) -> f32 {
        0.5 * self.segment_time_train() * self.time_scale()
    }

    /// Minimum piece duration at the deploy speed (s).
    pub fn min_piece_duration_deployed(&self) -> f32 {
        self.min_piece_duration * self.time_scale()
    }

    /// Corridor admission threshold on the warped scale: `1 - exp(-admission_radius / lambda)`
    /// (0.02469 upstream).
    pub fn admission_threshold(&self) -> f32 {
        1.0 - libm::expf(-self.admission_radius / self.radius_warp_lambda)
    }

    /// Checks every field; the core relies on a validated configuration.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            (self.camera_hfov_deg, "camera_hfov_deg"),
            (self.camera_vfov_deg, "camera_vfov_deg"),
            (self.anchor_half_yaw_deg, "anchor_half_yaw_deg"),
            (self.anchor_half_pitch_deg, "anchor_half_pitch_deg"),
            (self.tail_radius_max, "tail_radius_max"),
            (self.goal_length, "goal_length"),
            (self.max_depth, "max_depth"),
            (self.train_speed, "train_speed"),
            (self.vel_max_train, "vel_max_train"),
            (self.acc_max_train, "acc_max_train"),
            (self.deploy_speed, "deploy_speed"),
            (self.radius_warp_lambda, "radius_warp_lambda"),
            (self.radius_b_min, "radius_b_min"),
            (self.radius_b_max, "radius_b_max"),
            (self.admission_radius, "admission_radius"),
            (self.min_piece_duration, "min_piece_duration"),
        ];
        for (v, name) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::NotPositive(name));
            }
        }
        if self.camera_hfov_deg >= 180.0 {
            return Err(ConfigError::OutOfRange("camera_hfov_deg"));
        }
        if self.camera_vfov_deg >= 180.0 {
            return Err(ConfigError::OutOfRange("camera_vfov_deg"));
        }
        // The anchor frustum must stay within a hemisphere so that pitch stays in (-90, 90).
        if self.camera_vfov_deg / 2.0 + self.anchor_half_pitch_deg >= 90.0 {
            return Err(ConfigError::OutOfRange("anchor_half_pitch_deg"));
        }
        if self.radius_b_min > self.radius_b_max {
            return Err(ConfigError::OutOfRange("radius_b_min"));
        }
        if !(0.1..=50.0).contains(&self.deploy_speed) {
            return Err(ConfigError::OutOfRange("deploy_speed"));
        }
        if self.topk == 0 || self.topk as usize > N_ANCHORS {
            return Err(ConfigError::OutOfRange("topk"));
        }
        let distances = [
            (self.tail_radius_max, "tail_radius_max"),
            (self.goal_length, "goal_length"),
            (self.max_depth, "max_depth"),
        ];
        for (v, name) in distances {
            if v > MAX_DISTANCE {
                return Err(ConfigError::OutOfRange(name));
            }
        }
        // Derived durations MINCO must accept: the deployed floor of a piece, and the longest
        // decoded piece (twice the initial duration).
        let t_min = self.min_piece_duration_deployed();
        if !(t_min.is_finite() && t_min >= crate::minco::MIN_DURATION) {
            return Err(ConfigError::OutOfRange("min_piece_duration"));
        }
        let t_max = 2.0 * self.piece_duration_init();
        if !(t_max.is_finite() && t_max <= crate::minco::MAX_DURATION) {
            return Err(ConfigError::OutOfRange("tail_radius_max"));
        }
        Ok(())
    }
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self::UPSTREAM
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upstream_defaults_validate_and_derive_upstream_numbers() {
        let c = PlannerConfig::UPSTREAM;
        c.validate().unwrap();
        assert_eq!(HEAD_CHANNELS, 35);
        assert!((c.segment_time_train() - 10.0 / 6.0).abs() < 1e-6);
        assert!((c.piece_duration_init() - 5.0 / 6.0).abs() < 1e-6);
        assert!((c.admission_threshold() - 0.024_690_088).abs() < 1e-6);
    }

    #[test]
    fn deploy_speed_scales_time_not_space() {
        let c = PlannerConfig::at_speed(3.0);
        c.validate().unwrap();
        assert!((c.time_scale() - 2.0).abs() < 1e-6);
        assert!((c.vel_max() - 3.0).abs() < 1e-6);
        // acc_max = 6 (v/6)^2
        assert!((c.acc_max() - 1.5).abs() < 1e-6);
        assert!((c.piece_duration_init() - 5.0 / 3.0).abs() < 1e-6);
        assert_eq!(c.tail_radius_max, PlannerConfig::UPSTREAM.tail_radius_max);
    }

    #[test]
    fn rejects_bad_values() {
        let mut c = PlannerConfig::UPSTREAM;
        c.deploy_speed = f32::NAN;
        assert_eq!(c.validate(), Err(ConfigError::NotPositive("deploy_speed")));
        let mut c = PlannerConfig::UPSTREAM;
        c.topk = 0;
        assert_eq!(c.validate(), Err(ConfigError::OutOfRange("topk")));
        let mut c = PlannerConfig::UPSTREAM;
        c.radius_b_min = 1.0;
        assert_eq!(c.validate(), Err(ConfigError::OutOfRange("radius_b_min")));
    }

    #[test]
    fn rejects_values_minco_would_reject() {
        // Every deploy speed validate accepts keeps the upstream durations inside MINCO's range.
        for speed in [0.1, 1.0, 6.0, 50.0] {
            PlannerConfig::at_speed(speed).validate().unwrap();
        }
        // alpha = 0.1 / 50: deployed minimum piece 0.2 ms < MINCO's 1 ms (accepted before).
        let mut c = PlannerConfig::at_speed(50.0);
        c.train_speed = 0.1;
        assert_eq!(
            c.validate(),
            Err(ConfigError::OutOfRange("min_piece_duration"))
        );
        // Longest decoded piece 2 * 0.5 * (900 / 0.1) = 9000 s > MINCO's 1000 s.
        let mut c = PlannerConfig::UPSTREAM;
        (c.tail_radius_max, c.vel_max_train) = (900.0, 0.1);
        assert_eq!(
            c.validate(),
            Err(ConfigError::OutOfRange("tail_radius_max"))
        );
        for (field, name) in [(0, "tail_radius_max"), (1, "goal_length"), (2, "max_depth")] {
            let mut c = PlannerConfig::UPSTREAM;
            *[&mut c.tail_radius_max, &mut c.goal_length, &mut c.max_depth][field] = 1001.0;
            assert_eq!(c.validate(), Err(ConfigError::OutOfRange(name)));
        }
    }
}
