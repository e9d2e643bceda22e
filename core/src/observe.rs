//! The observation map: the drone's state as the network sees it.
//!
//! The network receives, beside the depth image, a 9 x 3 x 5 map: for every anchor cell `k`
//! the normalised velocity, acceleration and goal direction, each rotated into that anchor's
//! frame. The rotation is what lets the per-cell head be the same MLP for every cell: each
//! cell sees the state "as if looking along its own anchor".
//!
//! ## Normalisation (upstream `normalize_obs`)
//!
//! * velocity `v / vel_max`, acceleration `a / acc_max`, with the limits **at the deploy
//!   speed** ([`PlannerConfig::vel_max`], [`PlannerConfig::acc_max`]; upstream's test-time
//!   `LatticeParam` scales them the same way). Deployed at `v`, the flight is the training
//!   geometry on a time axis stretched by `alpha = train_speed / v`, so dividing by the deployed
//!   limits shows the network the state it was trained on; at the training speed both agree;
//! * goal: first clipped to `goal_length` with **z priority** (if `|g| > L`, `g_z` is clamped
//!   to `[-L, L]` and the horizontal part rescaled to length `sqrt(L^2 - g_z^2)`), then divided
//!   by `max(|g|, L)`, so a goal farther than `L` becomes a unit vector and a nearer goal
//!   shrinks towards zero.
//!
//! ## Rotation
//!
//! Each of the three row vectors `r` is mapped to the anchor frame, `r_p = Rbp^T r`
//! (upstream right-multiplies the 3 x 3 matrix of rows by `Rbp`). Channel order per cell:
//! `v_p (3), a_p (3), g_p (3)`.
use crate::anchor::anchors;
use crate::config::{ConfigError, PlannerConfig, N_ANCHORS, OBS_CHANNELS};

/// The drone's state at plan time, body FLU frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct State {
    /// Velocity (m/s).
    pub vel: [f32; 3],
    /// Acceleration (m/s^2); upstream feeds the last commanded acceleration.
    pub acc: [f32; 3],
    /// Goal position relative to the drone (m).
    pub goal: [f32; 3],
}

/// The network's state input, cell-major (HWC order of the 3 x 5 map): `obs[k][ch]` with `k`
/// the image index of the anchor and channels `v_p(3), a_p(3), g_p(3)`.
pub type ObsMap = [[f32; OBS_CHANNELS]; N_ANCHORS];

/// Why a state cannot be turned into an observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObserveError {
    /// A state field (named) contains NaN or an infinity.
    NonFinite(&'static str),
    /// A state field (named) is finite but so large that its normalised value overflows.
    Overflow(&'static str),
    /// The configuration does not validate.
    Config(ConfigError),
}

impl core::fmt::Display for ObserveError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ObserveError::NonFinite(name) => {
                write!(f, "state field `{name}` contains NaN or an infinity")
            }
            ObserveError::Overflow(name) => write!(
                f,
                "state field `{name}` is so large that its normalised value overflows f32"
            ),
            ObserveError::Config(e) => {
                write!(
                    f,
                    "the state cannot be normalised, the configuration is invalid: {e}"
                )
            }
        }
    }
}

impl core::error::Error for ObserveError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            ObserveError::Config(e) => Some(e),
            _ => None,
        }
    }
}

impl From<ConfigError> for ObserveError {
    fn from(e: ConfigError) -> Self {
        ObserveError::Config(e)
    }
}

/// Euclidean norm without intermediate overflow (scaled by the largest component).
pub(crate) fn norm3(v: [f32; 3]) -> f32 {
    let m = v[0].abs().max(v[1].abs()).max(v[2].abs());
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    let (x, y, z) = (v[0] / m, v[1] / m, v[2] / m);
    m * libm::sqrtf(x * x + y * y + z * z)
}

/// Clips the goal to length `goal_length` (m) with z priority; a nearer goal is unchanged.
pub fn clip_goal(goal: [f32; 3], goal_length: f32) -> [f32; 3] {
    let l = goal_length;
    if norm3(goal) <= l || !goal.iter().all(|x| x.is_finite()) {
        return goal;
    }
    let z = goal[2].clamp(-l, l);
    let want = libm::sqrtf((l * l - z * z).max(0.0));
    // Horizontal direction, scaled by the larger component first so nothing overflows.
    let m = goal[0].abs().max(goal[1].abs());
    if m > 0.0 {
        let (x, y) = (goal[0] / m, goal[1] / m);
        let s = want / libm::sqrtf(x * x + y * y);
        [x * s, y * s, z]
    } else {
        [0.0, 0.0, z]
    }
}

fn finite(v: [f32; 3], name: &'static str) -> Result<(), ObserveError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ObserveError::NonFinite(name))
    }
}

/// The normalised state rows `[v / vel_max, a / acc_max, g_clipped / max(|g|, L)]` (deployed limits),
/// body frame, before the per-anchor rotation.
pub fn normalized(config: &PlannerConfig, state: &State) -> Result<[[f32; 3]; 3], ObserveError> {
    config.validate()?;
    finite(state.vel, "vel")?;
    finite(state.acc, "acc")?;
    finite(state.goal, "goal")?;
    let (vel_max, acc_max) = (config.vel_max(), config.acc_max());
    let v = state.vel.map(|x| x / vel_max);
    let a = state.acc.map(|x| x / acc_max);
    let g = clip_goal(state.goal, config.goal_length);
    let d = norm3(g).max(config.goal_length);
    let g = g.map(|x| x / d);
    Ok([v, a, g])
}

/// The 9 x 3 x 5 observation map for `state` (see the module docs).
pub fn observation_map(config: &PlannerConfig, state: &State) -> Result<ObsMap, ObserveError> {
    let rows = normalized(config, state)?;
    let mut out: ObsMap = [[0.0; OBS_CHANNELS]; N_ANCHORS];
    for (cell, anchor) in out.iter_mut().zip(anchors(config).iter()) {
        for (chunk, row) in cell.chunks_exact_mut(3).zip(rows.iter()) {
            for (o, x) in chunk.iter_mut().zip(anchor.to_anchor(*row)) {
                *o = x;
            }
        }
    }
    let names = ["vel", "acc", "goal"];
    for cell in &out {
        for (chunk, name) in cell.chunks_exact(3).zip(names) {
            if !chunk.iter().all(|x| x.is_finite()) {
                return Err(ObserveError::Overflow(name));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    #[test]
    fn time_scaled_state_gives_the_same_observation() {
        // At 3 m/s (alpha = 2) velocity scales by 1/2 and acceleration by 1/4 relative to the
        // same geometry flown at the training speed: the network must see the same map.
        let fast = PlannerConfig::UPSTREAM;
        let slow = PlannerConfig::at_speed(3.0);
        let s6 = State {
            vel: [4.0, -1.0, 0.5],
            acc: [2.0, 1.0, -0.5],
            goal: [12.0, 3.0, 1.0],
        };
        let s3 = State {
            vel: s6.vel.map(|x| x / 2.0),
            acc: s6.acc.map(|x| x / 4.0),
            goal: s6.goal,
        };
        assert_eq!(
            observation_map(&fast, &s6).unwrap(),
            observation_map(&slow, &s3).unwrap()
        );
    }

    #[test]
    fn goal_clipping_has_z_priority() {
        // Far goal: z kept (within L), xy shrunk so that |g| = L.
        let g = clip_goal([30.0, 40.0, 6.0], 10.0);
        assert!((g[2] - 6.0).abs() < 1e-6);
        assert!((norm3(g) - 10.0).abs() < 1e-5);
        assert!((g[0] / g[1] - 0.75).abs() < 1e-6);
        // Goal far above: z clamped to L, no horizontal part left.
        let g = clip_goal([3.0, 0.0, 50.0], 10.0);
        assert_eq!(g, [0.0, 0.0, 10.0]);
        // Near goal unchanged.
        assert_eq!(clip_goal([1.0, 2.0, 3.0], 10.0), [1.0, 2.0, 3.0]);
        // Huge but finite goal does not overflow.
        let g = clip_goal([f32::MAX, f32::MAX, 0.0], 10.0);
        assert!((norm3(g) - 10.0).abs() < 1e-4);
    }

    #[test]
    fn normalisation_matches_upstream() {
        let c = PlannerConfig::UPSTREAM;
        let s = State {
            vel: [6.0, -3.0, 0.0],
            acc: [0.0, 1.5, -6.0],
            goal: [5.0, 0.0, 0.0],
        };
        let [v, a, g] = normalized(&c, &s).unwrap();
        assert_eq!(v, [1.0, -0.5, 0.0]);
        assert_eq!(a, [0.0, 0.25, -1.0]);
        // |g| = 5 < L: divided by L.
        assert_eq!(g, [0.5, 0.0, 0.0]);
        let s = State {
            goal: [0.0, 40.0, 0.0],
            ..s
        };
        let [_, _, g] = normalized(&c, &s).unwrap();
        assert!((g[1] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn map_is_the_rotated_state_per_anchor() {
        let c = PlannerConfig::UPSTREAM;
        let s = State {
            vel: [3.0, 1.0, -0.5],
            acc: [0.5, 0.0, 1.0],
            goal: [20.0, 5.0, 2.0],
        };
        let rows = normalized(&c, &s).unwrap();
        let map = observation_map(&c, &s).unwrap();
        let an = anchors(&c);
        for (k, cell) in map.iter().enumerate() {
            for (j, row) in rows.iter().enumerate() {
                let back = an[k].to_body([cell[3 * j], cell[3 * j + 1], cell[3 * j + 2]]);
                for ax in 0..3 {
                    assert!((back[ax] - row[ax]).abs() < 1e-6);
                }
            }
        }
        // Centre anchor: identity rotation.
        for j in 0..3 {
            for ax in 0..3 {
                assert!((map[7][3 * j + ax] - rows[j][ax]).abs() < 1e-6);
            }
        }
        // A velocity along anchor 0's direction is "straight ahead" for cell 0.
        let d = an[0].direction();
        let s = State {
            vel: [6.0 * d[0], 6.0 * d[1], 6.0 * d[2]],
            ..State::default()
        };
        let map = observation_map(&c, &s).unwrap();
        assert!((map[0][0] - 1.0).abs() < 1e-6);
        assert!(map[0][1].abs() < 1e-6 && map[0][2].abs() < 1e-6);
    }

    #[test]
    fn rejects_invalid_inputs_with_typed_errors() {
        let c = PlannerConfig::UPSTREAM;
        let bad = |vel, acc, goal| observation_map(&c, &State { vel, acc, goal });
        let z = [0.0; 3];
        assert_eq!(
            bad([f32::NAN, 0.0, 0.0], z, z),
            Err(ObserveError::NonFinite("vel"))
        );
        assert_eq!(
            bad(z, [0.0, f32::INFINITY, 0.0], z),
            Err(ObserveError::NonFinite("acc"))
        );
        assert_eq!(
            bad(z, z, [0.0, 0.0, f32::NEG_INFINITY]),
            Err(ObserveError::NonFinite("goal"))
        );
        // Huge but finite: finite observation with the upstream limits ...
        let m = bad([f32::MAX, f32::MAX, f32::MAX], z, z).unwrap();
        assert!(m.iter().flatten().all(|x| x.is_finite()));
        // ... and a typed error where normalising overflows.
        let mut small = c;
        small.vel_max_train = 0.5;
        let s = State {
            vel: [f32::MAX, 0.0, 0.0],
            ..State::default()
        };
        assert_eq!(
            observation_map(&small, &s),
            Err(ObserveError::Overflow("vel"))
        );
        assert!(bad(z, z, [f32::MAX, -f32::MAX, f32::MAX]).is_ok());
        let mut cfg = c;
        cfg.goal_length = 0.0;
        assert_eq!(
            observation_map(&cfg, &State::default()),
            Err(ObserveError::Config(ConfigError::NotPositive(
                "goal_length"
            )))
        );
    }
}
