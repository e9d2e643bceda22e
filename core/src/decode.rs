//! Decode: 35 raw head channels per anchor cell -> one [`Candidate`].
//!
//! The head emits, per cell `k` (image order, HWC: `raw[k * 35 + ch]`), 35 unbounded values.
//! Decode squashes them into a trajectory that is bounded by construction (upstream
//! `pred_to_traj_params`). With `x_i = tanh(raw_i)` for `i < 14` and the cell's anchor
//! `(alpha, beta)`:
//!
//! | channels | quantity | formula |
//! |---|---|---|
//! | 0, 1, 2 | inner waypoint, spherical | yaw `alpha + x0 h_yaw`, pitch `beta + x1 h_pitch`, radius `(x2 + 1)/2 R` |
//! | 3, 4, 5 | tail position, spherical, free in the whole FOV | yaw `x3 hfov/2`, pitch `x4 vfov/2`, radius `(x5 + 1)/2 R` |
//! | 6, 7, 8 | tail velocity (body frame, no rotation) | `x * vel_max` |
//! | 9, 10, 11 | tail acceleration (body frame) | `x * acc_max` |
//! | 12, 13 | piece durations | `T_k = max((x + 1) T_init, T_min)` |
//! | 14 | score | `softplus(raw_14)` |
//! | 15..25 | corridor means | `mu_i = sigmoid(raw)` |
//! | 25..35 | corridor scales | `b_i = b_min + (b_max - b_min) sigmoid(raw)` |
//!
//! Spherical means `r (cos p cos y, cos p sin y, sin p)` in the body FLU frame at plan time;
//! `h_yaw`, `h_pitch` are the anchor half-cones (15 deg), `R = tail_radius_max` (10 m).
//! `vel_max`, `acc_max`, `T_init` are the deploy-speed values of [`PlannerConfig`].
//!
//! ## The one deliberate deviation
//!
//! Upstream clamps each duration at 0.1 s regardless of the deploy speed. Here the minimum is
//! scaled with the time scale like every other duration,
//! `T_min = min_piece_duration * train_speed / deploy_speed`
//! ([`PlannerConfig::min_piece_duration_deployed`]), so that decoding the same head output at
//! another deploy speed gives exactly the same spatial path, only re-timed. At the training
//! speed both rules agree.
//!
//! ## Robustness
//!
//! Every raw value is accepted: a cell containing NaN or an infinity decodes to
//! [`Candidate::INVALID`] (`valid = false`, every field a finite zero); finite values of any
//! magnitude (subnormals, `f32::MAX`) give finite outputs inside the frustum, because every
//! activation is bounded and computed in a numerically safe form (`libm::tanhf`; softplus as
//! `max(x, 0) + log1p(exp(-|x|))`; sigmoid without overflow). No NaN or infinity ever leaves
//! this module.
use crate::anchor::{anchors, rad, Anchor};
use crate::config::{PlannerConfig, CORRIDOR_BALLS, HEAD_CHANNELS, N_ANCHORS};

/// Length of the raw head output for all cells.
pub const RAW_LEN: usize = N_ANCHORS * HEAD_CHANNELS;

/// Raw head output, HWC: `raw[k * HEAD_CHANNELS + ch]`.
pub type RawHead = [f32; RAW_LEN];

/// One decoded candidate trajectory, body FLU frame at plan time (m, m/s, m/s^2, s).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Candidate {
    /// False when the cell's raw values were not all finite; every other field is then zero.
    pub valid: bool,
    /// Inner waypoint (m), inside the anchor's frustum.
    pub inner: [f32; 3],
    /// Tail position (m).
    pub tail_pos: [f32; 3],
    /// Tail velocity (m/s).
    pub tail_vel: [f32; 3],
    /// Tail acceleration (m/s^2).
    pub tail_acc: [f32; 3],
    /// Piece durations `[T0, T1]` (s), at least the deployed minimum piece duration.
    pub durations: [f32; 2],
    /// Score, `softplus >= 0`; higher is better.
    pub score: f32,
    /// Corridor means `mu` on the warped scale `1 - exp(-d / lambda)`, in (0, 1).
    pub corridor_mu: [f32; CORRIDOR_BALLS],
    /// Corridor scales `b`, in `[b_min, b_max]`.
    pub corridor_b: [f32; CORRIDOR_BALLS],
}

impl Candidate {
    /// The invalid candidate: `valid = false`, all fields zero.
    pub const INVALID: Candidate = Candidate {
        valid: false,
        inner: [0.0; 3],
        tail_pos: [0.0; 3],
        tail_vel: [0.0; 3],
        tail_acc: [0.0; 3],
        durations: [0.0; 2],
        score: 0.0,
        corridor_mu: [0.0; CORRIDOR_BALLS],
        corridor_b: [0.0; CORRIDOR_BALLS],
    };

    /// Lower corridor bound `min_i (mu_i - b_i)` on the warped scale (what admission tests).
    /// NaN if any ball is NaN (`f32::min` alone would skip it and overstate the bound).
    pub fn corridor_lower_bound(&self) -> f32 {
        self.corridor_mu
            .iter()
            .zip(self.corridor_b.iter())
            .map(|(m, b)| m - b)
            .fold(f32::INFINITY, |acc, v| {
                if acc.is_nan() || v.is_nan() {
                    f32::NAN
                } else {
                    acc.min(v)
                }
            })
    }
}

/// `max(x, 0) + log1p(exp(-|x|))`: no overflow for any finite `x`.
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + libm::log1pf(libm::expf(-x.abs()))
}

/// Logistic sigmoid without overflow for any finite `x`.
pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + libm::expf(-x))
    } else {
        let e = libm::expf(x);
        e / (1.0 + e)
    }
}

/// `r (cos p cos y, cos p sin y, sin p)`.
pub fn spherical(yaw: f32, pitch: f32, r: f32) -> [f32; 3] {
    let (sy, cy) = libm::sincosf(yaw);
    let (sp, cp) = libm::sincosf(pitch);
    [r * cp * cy, r * cp * sy, r * sp]
}

/// Decodes one cell's 35 raw channels with its anchor.
pub fn decode_cell(
    config: &PlannerConfig,
    anchor: &Anchor,
    raw: &[f32; HEAD_CHANNELS],
) -> Candidate {
    if !raw.iter().all(|x| x.is_finite()) {
        return Candidate::INVALID;
    }
    let mut x = [0.0f32; 14];
    for (xi, r) in x.iter_mut().zip(raw.iter()) {
        *xi = libm::tanhf(*r);
    }
    let [x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12, x13] = x;
    let reach = config.tail_radius_max;
    let inner = spherical(
        anchor.yaw + x0 * rad(config.anchor_half_yaw_deg),
        anchor.pitch + x1 * rad(config.anchor_half_pitch_deg),
        0.5 * (x2 + 1.0) * reach,
    );
    let tail_pos = spherical(
        x3 * rad(0.5 * config.camera_hfov_deg),
        x4 * rad(0.5 * config.camera_vfov_deg),
        0.5 * (x5 + 1.0) * reach,
    );
    let (vmax, amax) = (config.vel_max(), config.acc_max());
    let t_init = config.piece_duration_init();
    let t_min = config.min_piece_duration_deployed();
    let duration = |x: f32| ((x + 1.0) * t_init).max(t_min);
    let mut c = Candidate {
        valid: true,
        inner,
        tail_pos,
        tail_vel: [x6 * vmax, x7 * vmax, x8 * vmax],
        tail_acc: [x9 * amax, x10 * amax, x11 * amax],
        durations: [duration(x12), duration(x13)],
        score: 0.0,
        corridor_mu: [0.0; CORRIDOR_BALLS],
        corridor_b: [0.0; CORRIDOR_BALLS],
    };
    let rest = raw.get(14..).unwrap_or(&[]);
    if let Some((score, balls)) = rest.split_first() {
        c.score = softplus(*score);
        let (mu, b) = balls.split_at(CORRIDOR_BALLS.min(balls.len()));
        for (o, r) in c.corridor_mu.iter_mut().zip(mu) {
            *o = sigmoid(*r);
        }
        let (b_min, b_max) = (config.radius_b_min, config.radius_b_max);
        for (o, r) in c.corridor_b.iter_mut().zip(b) {
            *o = b_min + (b_max - b_min) * sigmoid(*r);
        }
    }
    // Belt and braces: a configuration that validates cannot produce non-finite values here,
    // but nothing non-finite may leave decode.
    let finite = [c.score]
        .iter()
        .chain(c.inner.iter())
        .chain(c.tail_pos.iter())
        .chain(c.tail_vel.iter())
        .chain(c.tail_acc.iter())
        .chain(c.durations.iter())
        .chain(c.corridor_mu.iter())
        .chain(c.corridor_b.iter())
        .all(|v| v.is_finite());
    if finite {
        c
    } else {
        Candidate::INVALID
    }
}

/// Decodes all cells (image order). A configuration that does not validate yields 15 invalid
/// candidates.
pub fn decode_all(config: &PlannerConfig, raw: &RawHead) -> [Candidate; N_ANCHORS] {
    let mut out = [Candidate::INVALID; N_ANCHORS];
    if config.validate().is_err() {
        return out;
    }
    let anchors = anchors(config);
    for ((o, anchor), cell) in out
        .iter_mut()
        .zip(anchors.iter())
        .zip(raw.chunks_exact(HEAD_CHANNELS))
    {
        if let Ok(cell) = <&[f32; HEAD_CHANNELS]>::try_from(cell) {
            *o = decode_cell(config, anchor, cell);
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use crate::minco::{Pva, Trajectory};
    use proptest::prelude::*;

    fn deg(r: f32) -> f32 {
        r * 180.0 / core::f32::consts::PI
    }

    /// Every field finite, inner waypoint inside the frustum, everything within its bounds.
    fn check(config: &PlannerConfig, anchor: &Anchor, c: &Candidate) {
        let score = [c.score];
        let all = c
            .inner
            .iter()
            .chain(&c.tail_pos)
            .chain(&c.tail_vel)
            .chain(&c.tail_acc)
            .chain(&c.durations)
            .chain(&c.corridor_mu)
            .chain(&c.corridor_b)
            .chain(score.iter());
        for v in all {
            assert!(v.is_finite(), "{c:?}");
        }
        if !c.valid {
            assert_eq!(*c, Candidate::INVALID);
            return;
        }
        let r = libm::sqrtf(c.inner.iter().map(|x| x * x).sum());
        assert!(
            (0.0..=config.tail_radius_max * (1.0 + 1e-6)).contains(&r),
            "r={r}"
        );
        if r > 1e-3 {
            let yaw = libm::atan2f(c.inner[1], c.inner[0]);
            let pitch = libm::asinf((c.inner[2] / r).clamp(-1.0, 1.0));
            let tol = 1e-3; // deg: f32 rounding of the round trip through atan2/asin
            assert!(
                (deg(yaw - anchor.yaw)).abs() <= config.anchor_half_yaw_deg + tol,
                "yaw {} anchor {}",
                deg(yaw),
                deg(anchor.yaw)
            );
            assert!(
                (deg(pitch - anchor.pitch)).abs() <= config.anchor_half_pitch_deg + tol,
                "pitch {} anchor {}",
                deg(pitch),
                deg(anchor.pitch)
            );
        }
        let rt = libm::sqrtf(c.tail_pos.iter().map(|x| x * x).sum());
        assert!(rt <= config.tail_radius_max * (1.0 + 1e-6));
        for v in c.tail_vel {
            assert!(v.abs() <= config.vel_max());
        }
        for v in c.tail_acc {
            assert!(v.abs() <= config.acc_max());
        }
        for t in c.durations {
            assert!(t >= config.min_piece_duration_deployed());
            assert!(t <= 2.0 * config.piece_duration_init() * (1.0 + 1e-6));
        }
        assert!(c.score >= 0.0);
        for (m, b) in c.corridor_mu.iter().zip(&c.corridor_b) {
            assert!((0.0..=1.0).contains(m));
            assert!((config.radius_b_min..=config.radius_b_max).contains(b));
        }
    }

    const SPECIAL: [f32; 16] = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
        -f32::MAX,
        f32::MIN_POSITIVE,
        -f32::MIN_POSITIVE,
        1e-45, // smallest subnormal
        -1e-45,
        0.0,
        -0.0,
        1.0,
        -1.0,
        88.8, // exp overflows just above
        -104.0,
        1e20,
    ];

    #[test]
    fn special_values_in_every_channel() {
        let config = PlannerConfig::UPSTREAM;
        let an = anchors(&config);
        for &v in &SPECIAL {
            for ch in 0..HEAD_CHANNELS {
                let mut raw = [0.3f32; RAW_LEN];
                for k in 0..N_ANCHORS {
                    raw[k * HEAD_CHANNELS + ch] = v;
                }
                let out = decode_all(&config, &raw);
                for (k, c) in out.iter().enumerate() {
                    check(&config, &an[k], c);
                    assert_eq!(c.valid, v.is_finite());
                }
            }
            // The whole cell at the special value.
            let raw = [v; RAW_LEN];
            for (k, c) in decode_all(&config, &raw).iter().enumerate() {
                check(&config, &an[k], c);
            }
        }
    }

    fn any_f32() -> impl Strategy<Value = f32> {
        prop_oneof![
            4 => -10.0f32..10.0,
            2 => any::<f32>(), // every bit pattern: NaN, infinities, subnormals
            1 => proptest::sample::select(SPECIAL.to_vec()),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn every_output_is_finite_and_inside_its_frustum(
            raw in proptest::collection::vec(any_f32(), RAW_LEN),
            speed in 0.5f32..12.0,
        ) {
            let config = PlannerConfig::at_speed(speed);
            let raw: RawHead = raw.try_into().unwrap();
            let an = anchors(&config);
            for (k, c) in decode_all(&config, &raw).iter().enumerate() {
                check(&config, &an[k], c);
                let cell = &raw[k * HEAD_CHANNELS..(k + 1) * HEAD_CHANNELS];
                prop_assert_eq!(c.valid, cell.iter().all(|x| x.is_finite()));
            }
        }
    }

    #[test]
    fn activations_are_safe() {
        assert_eq!(softplus(f32::MAX), f32::MAX);
        assert_eq!(softplus(-f32::MAX), 0.0);
        assert!((softplus(0.0) - core::f32::consts::LN_2).abs() < 1e-7);
        assert_eq!(sigmoid(f32::MAX), 1.0);
        assert_eq!(sigmoid(-f32::MAX), 0.0);
        assert_eq!(sigmoid(0.0), 0.5);
        assert!((sigmoid(2.0) - 1.0 / (1.0 + libm::expf(-2.0))).abs() < 1e-7);
    }

    #[test]
    fn zero_raw_decodes_to_the_anchor_centre() {
        let config = PlannerConfig::UPSTREAM;
        let raw = [0.0f32; RAW_LEN];
        let an = anchors(&config);
        for (k, c) in decode_all(&config, &raw).iter().enumerate() {
            assert!(c.valid);
            let d = an[k].direction();
            for ax in 0..3 {
                assert!((c.inner[ax] - 5.0 * d[ax]).abs() < 1e-5);
            }
            assert!((c.tail_pos[0] - 5.0).abs() < 1e-5);
            assert_eq!(c.tail_vel, [0.0; 3]);
            assert!((c.durations[0] - 5.0 / 6.0).abs() < 1e-6);
            assert!((c.score - core::f32::consts::LN_2).abs() < 1e-6);
            assert!((c.corridor_mu[0] - 0.5).abs() < 1e-7);
            assert!((c.corridor_b[0] - 0.26).abs() < 1e-6);
        }
    }

    #[test]
    fn upstream_formulas_on_a_known_cell() {
        let config = PlannerConfig::UPSTREAM;
        let an = anchors(&config);
        let mut cell = [0.0f32; HEAD_CHANNELS];
        for (i, v) in cell.iter_mut().enumerate() {
            *v = 0.1 * i as f32 - 1.5;
        }
        let c = decode_cell(&config, &an[3], &cell);
        let t = |i: usize| libm::tanhf(cell[i]);
        let yaw = an[3].yaw + t(0) * rad(15.0);
        let pitch = an[3].pitch + t(1) * rad(15.0);
        let r = (t(2) + 1.0) * 5.0;
        let want = spherical(yaw, pitch, r);
        assert_eq!(c.inner, want);
        let want = spherical(t(3) * rad(45.0), t(4) * rad(30.0), (t(5) + 1.0) * 5.0);
        assert_eq!(c.tail_pos, want);
        assert_eq!(c.tail_vel, [t(6) * 6.0, t(7) * 6.0, t(8) * 6.0]);
        assert_eq!(c.tail_acc, [t(9) * 6.0, t(10) * 6.0, t(11) * 6.0]);
        assert!((c.durations[0] - ((t(12) + 1.0) * 5.0 / 6.0).max(0.1)).abs() < 1e-7);
        assert_eq!(c.score, softplus(cell[14]));
        assert_eq!(c.corridor_mu[3], sigmoid(cell[18]));
        assert!((c.corridor_b[9] - (0.02 + 0.48 * sigmoid(cell[34]))).abs() < 1e-7);
        // Duration clamp: x12 = tanh(-3) = -0.995 -> 0.0041 s -> clamped to 0.1 s.
        cell[12] = -3.0;
        assert_eq!(decode_cell(&config, &an[3], &cell).durations[0], 0.1);
        let l = c.corridor_lower_bound();
        let want = (0..10)
            .map(|i| c.corridor_mu[i] - c.corridor_b[i])
            .fold(f32::INFINITY, f32::min);
        assert_eq!(l, want);
    }

    #[test]
    fn invalid_config_gives_invalid_candidates() {
        let mut config = PlannerConfig::UPSTREAM;
        config.deploy_speed = -1.0;
        let out = decode_all(&config, &[0.0; RAW_LEN]);
        assert!(out.iter().all(|c| *c == Candidate::INVALID));
    }

    /// The deviation: decoding the same raw output at another deploy speed gives the same
    /// spatial path, re-timed, including where the duration clamp is active.
    #[test]
    fn deploy_speed_only_retimes_the_path() {
        let train = PlannerConfig::UPSTREAM;
        let mut raw = [0.0f32; RAW_LEN];
        let mut seed = 12345u32;
        for v in raw.iter_mut() {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            *v = (seed >> 8) as f32 / (1u32 << 24) as f32 * 6.0 - 3.0;
        }
        // Force the clamp on some cells.
        raw[12] = -4.0;
        raw[HEAD_CHANNELS + 13] = -4.0;
        let base = decode_all(&train, &raw);
        for speed in [1.0f32, 3.0, 9.0] {
            let deploy = PlannerConfig::at_speed(speed);
            let alpha = deploy.time_scale();
            let other = decode_all(&deploy, &raw);
            for (a, b) in base.iter().zip(&other) {
                assert_eq!(a.inner, b.inner);
                assert_eq!(a.tail_pos, b.tail_pos);
                for i in 0..2 {
                    assert!(
                        (b.durations[i] - alpha * a.durations[i]).abs() < 1e-6 * b.durations[i]
                    );
                }
                // Same path: head state re-timed as well (velocity / alpha, acc / alpha^2).
                let head = Pva {
                    p: [0.0; 3],
                    v: [3.0, 0.5, -0.2],
                    a: [1.0, -0.5, 0.3],
                };
                let head_b = Pva {
                    p: head.p,
                    v: head.v.map(|x| x / alpha),
                    a: head.a.map(|x| x / (alpha * alpha)),
                };
                let tail = |c: &Candidate| Pva {
                    p: c.tail_pos,
                    v: c.tail_vel,
                    a: c.tail_acc,
                };
                let ta = Trajectory::solve(&head, a.inner, &tail(a), a.durations).unwrap();
                let tb = Trajectory::solve(&head_b, b.inner, &tail(b), b.durations).unwrap();
                for s in 0..=40 {
                    let t = ta.duration() * s as f32 / 40.0;
                    let (pa, pb) = (ta.position(t), tb.position(alpha * t));
                    for ax in 0..3 {
                        assert!((pa[ax] - pb[ax]).abs() < 1e-4 * pa[ax].abs().max(1.0));
                    }
                }
            }
        }
    }
}
