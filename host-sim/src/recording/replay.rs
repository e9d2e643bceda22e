//! Replaying recordings: the planner's input at each recorded depth frame (what `yopo replay`
//! feeds the planners, frame by frame).
//!
//! Per frame, the planner input is built from the recording:
//! * **depth**: the frame as recorded (16UC1 mm or 32FC1 m). The camera is assumed to be
//!   mounted looking along body +x (optical z = body x), as the planner's camera is.
//! * **velocity**: `twist.linear` of the latest odometry at or before the frame (nav_msgs
//!   puts the twist in `child_frame_id`, the body frame; REP 103 body frames are FLU).
//! * **acceleration**: finite difference of the world-frame velocity of the two odometry
//!   messages around the frame, rotated into the body frame; zero without two messages.
//! * **goal**: `--goal` in the body frame (default 10 m straight ahead), or `--goal-odom`, a
//!   fixed point in the odometry frame, moved into the body frame with the odometry pose.

use super::{RecordedFrame, RecordedOdometry};

/// Body-frame state of the vehicle at a frame, from odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// Body-frame (FLU) velocity, m/s.
    pub vel: [f32; 3],
    /// Body-frame acceleration, m/s^2.
    pub acc: [f32; 3],
    /// Goal relative to the vehicle in the body frame, m.
    pub goal: [f32; 3],
    /// Age of the odometry used, s (negative: the first odometry came after the frame);
    /// `None` when the recording has no odometry (velocity and acceleration are then zero).
    pub odom_age_s: Option<f64>,
}

/// Rotates `v` by the unit quaternion `q = (x, y, z, w)`.
pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [x, y, z, w] = q;
    // v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z).
    let c1 = [
        y * v[2] - z * v[1],
        z * v[0] - x * v[2],
        x * v[1] - y * v[0],
    ];
    let c2 = [
        y * c1[2] - z * c1[1],
        z * c1[0] - x * c1[2],
        x * c1[1] - y * c1[0],
    ];
    [
        v[0] + 2.0 * (w * c1[0] + c2[0]),
        v[1] + 2.0 * (w * c1[1] + c2[1]),
        v[2] + 2.0 * (w * c1[2] + c2[2]),
    ]
}

/// Inverse rotation (conjugate quaternion).
pub fn rotate_inv(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    rotate([-q[0], -q[1], -q[2], q[3]], v)
}

fn normalised(q: [f64; 4]) -> [f64; 4] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n > 0.0 && n.is_finite() {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        [0.0, 0.0, 0.0, 1.0]
    }
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

/// The planner's body-frame state at log time `t_ns` (odometry sorted by time).
pub fn body_state(
    odometry: &[RecordedOdometry],
    t_ns: u64,
    goal_body: [f32; 3],
    goal_odom: Option<[f32; 3]>,
) -> BodyState {
    // Latest odometry at or before t, else the first one.
    let idx = odometry.partition_point(|o| o.time_ns <= t_ns);
    let cur = idx.checked_sub(1).or((!odometry.is_empty()).then_some(0));
    let Some(k) = cur else {
        return BodyState {
            vel: [0.0; 3],
            acc: [0.0; 3],
            goal: goal_body,
            odom_age_s: None,
        };
    };
    let o = &odometry[k].odom;
    let q = normalised(o.orientation);
    let acc = match (k.checked_sub(1), odometry.get(k + 1)) {
        // Prefer the pair that brackets t: (k, k+1), else (k-1, k).
        (_, Some(next)) if odometry[k].time_ns <= t_ns => accel(&odometry[k], next),
        (Some(p), _) => accel(&odometry[p], &odometry[k]),
        _ => [0.0; 3],
    };
    let acc = rotate_inv(q, acc);
    let goal = match goal_odom {
        Some(g) => {
            let d = [
                f64::from(g[0]) - o.position[0],
                f64::from(g[1]) - o.position[1],
                f64::from(g[2]) - o.position[2],
            ];
            f32x3(rotate_inv(q, d))
        }
        None => goal_body,
    };
    BodyState {
        vel: f32x3(o.linear),
        acc: f32x3(acc),
        goal,
        odom_age_s: Some((t_ns as f64 - odometry[k].time_ns as f64) * 1e-9),
    }
}

/// World-frame acceleration between two odometry messages, m/s^2.
fn accel(a: &RecordedOdometry, b: &RecordedOdometry) -> [f64; 3] {
    let dt = (b.time_ns as f64 - a.time_ns as f64) * 1e-9;
    if dt <= 0.0 {
        return [0.0; 3];
    }
    let va = rotate(normalised(a.odom.orientation), a.odom.linear);
    let vb = rotate(normalised(b.odom.orientation), b.odom.linear);
    [
        (vb[0] - va[0]) / dt,
        (vb[1] - va[1]) / dt,
        (vb[2] - va[2]) / dt,
    ]
}

/// Depth statistics of a frame (valid pixels only), metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthStats {
    pub invalid_fraction: f64,
    pub min_m: f32,
    pub max_m: f32,
    pub mean_m: f64,
}

/// Depth statistics of a frame.
pub fn depth_stats(f: &RecordedFrame) -> DepthStats {
    let n = f.depth.len();
    let (mut valid, mut sum) = (0usize, 0.0f64);
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for i in 0..n {
        if let Some(m) = f.depth.metres(i) {
            valid += 1;
            sum += f64::from(m);
            lo = lo.min(m);
            hi = hi.max(m);
        }
    }
    DepthStats {
        invalid_fraction: if n == 0 {
            1.0
        } else {
            (n - valid) as f64 / n as f64
        },
        min_m: if valid == 0 { f32::NAN } else { lo },
        max_m: if valid == 0 { f32::NAN } else { hi },
        mean_m: if valid == 0 {
            f64::NAN
        } else {
            sum / valid as f64
        },
    }
}

#[cfg(test)]
mod tests {
    use super::super::msgs::OdometryMsg;
    use super::super::wire::Header;
    use super::*;

    fn odom(t_ns: u64, yaw: f64, pos: [f64; 3], vel_body: [f64; 3]) -> RecordedOdometry {
        RecordedOdometry {
            time_ns: t_ns,
            topic: "/odom".into(),
            odom: OdometryMsg {
                header: Header::default(),
                child_frame_id: "base_link".into(),
                position: pos,
                orientation: [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()],
                linear: vel_body,
                angular: [0.0; 3],
            },
        }
    }

    #[test]
    fn rotation_of_yaw_quaternion() {
        let q = [
            0.0,
            0.0,
            (0.5f64 * std::f64::consts::FRAC_PI_2).sin(),
            (0.5f64 * std::f64::consts::FRAC_PI_2).cos(),
        ];
        let v = rotate(q, [1.0, 0.0, 0.0]);
        assert!((v[0]).abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12);
        let b = rotate_inv(q, v);
        assert!((b[0] - 1.0).abs() < 1e-12 && b[1].abs() < 1e-12);
    }

    #[test]
    fn state_from_odometry() {
        // Yawed 90 deg left, flying forward (body x) at 1 then 2 m/s over 0.5 s:
        // world acceleration (0, 2, 0), body acceleration (2, 0, 0).
        let yaw = std::f64::consts::FRAC_PI_2;
        let o = vec![
            odom(1_000_000_000, yaw, [0.0; 3], [1.0, 0.0, 0.0]),
            odom(1_500_000_000, yaw, [0.0, 1.0, 0.0], [2.0, 0.0, 0.0]),
        ];
        let s = body_state(&o, 1_200_000_000, [10.0, 0.0, 0.0], None);
        assert_eq!(s.vel, [1.0, 0.0, 0.0]);
        assert!(
            (s.acc[0] - 2.0).abs() < 1e-5 && s.acc[1].abs() < 1e-5,
            "{:?}",
            s.acc
        );
        assert_eq!(s.goal, [10.0, 0.0, 0.0]);
        assert!((s.odom_age_s.unwrap() - 0.2).abs() < 1e-9);
        // A goal 5 m north (+y) of the origin in the odom frame is 5 m ahead of a
        // drone at the origin that faces north.
        let s = body_state(&o, 1_000_000_000, [10.0, 0.0, 0.0], Some([0.0, 5.0, 0.0]));
        assert!(
            (s.goal[0] - 5.0).abs() < 1e-5 && s.goal[1].abs() < 1e-5,
            "{:?}",
            s.goal
        );
        // No odometry: zero state, body goal.
        let s = body_state(&[], 0, [3.0, 0.0, 0.0], None);
        assert_eq!((s.vel, s.acc, s.odom_age_s), ([0.0; 3], [0.0; 3], None));
    }

    #[test]
    fn vec3_parser() {}
}
