//! Trajectory tracking: feed-forward acceleration plus PD on position and velocity, at 50 Hz.
//!
//! `a_cmd = a_ref + kp (p_ref - p) + kd (v_ref - v)`, with the position error clipped to
//! [`Gains::max_pos_error`] so that a large deviation (a plan switch, a brake) does not ask for
//! an unbounded acceleration. The vehicle ([`super::quad`]) turns `a_cmd` into thrust within
//! its limits. All vectors in the world frame.

use glam::Vec3;

/// A point of a reference trajectory in the world frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefPoint {
    /// Position (m).
    pub pos: Vec3,
    /// Velocity (m/s).
    pub vel: Vec3,
    /// Acceleration (m/s^2).
    pub acc: Vec3,
    /// Jerk (m/s^3).
    pub jerk: Vec3,
}

/// PD gains of the tracking controller.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Gains {
    /// Position gain (1/s^2).
    pub kp: f32,
    /// Velocity gain (1/s).
    pub kd: f32,
    /// Clip of the position error (m).
    pub max_pos_error: f32,
}

impl Default for Gains {
    /// Natural frequency 3 rad/s, damping 0.85.
    fn default() -> Self {
        Gains {
            kp: 9.0,
            kd: 5.1,
            max_pos_error: 1.5,
        }
    }
}

/// Control period of the flight controller loop (s): 50 Hz as upstream.
pub const CONTROL_DT: f32 = 0.02;

/// Acceleration command tracking `r` from position `pos` and velocity `vel`.
pub fn acc_command(g: &Gains, r: &RefPoint, pos: Vec3, vel: Vec3) -> Vec3 {
    let ep = (r.pos - pos).clamp_length_max(g.max_pos_error);
    r.acc + g.kp * ep + g.kd * (r.vel - vel)
}

#[cfg(test)]
mod tests {
    use super::super::quad::{Command, QuadParams, QuadState};
    use super::*;

    /// A smooth figure-eight in the horizontal plane at 2 m altitude, ~3 m/s peak speed.
    fn figure_eight(t: f32) -> RefPoint {
        let w = 0.6f32;
        let (s1, c1) = (w * t).sin_cos();
        let (s2, c2) = (2.0 * w * t).sin_cos();
        RefPoint {
            pos: Vec3::new(4.0 * s1, 2.0 * s2, 2.0),
            vel: Vec3::new(4.0 * w * c1, 4.0 * w * c2, 0.0),
            acc: Vec3::new(-4.0 * w * w * s1, -8.0 * w * w * s2, 0.0),
            jerk: Vec3::new(-4.0 * w * w * w * c1, -16.0 * w * w * w * c2, 0.0),
        }
    }

    #[test]
    fn tracks_a_figure_eight_within_10_cm() {
        let params = QuadParams::default();
        let gains = Gains::default();
        let r0 = figure_eight(0.0);
        let mut s = QuadState::hover(r0.pos, 0.0);
        s.vel = r0.vel;
        let physics_dt = 1.0 / 600.0;
        let mut cmd = Command {
            acc: Vec3::ZERO,
            yaw: 0.0,
        };
        let mut worst: f32 = 0.0;
        for tick in 0..(600 * 15) {
            let t = tick as f32 * physics_dt;
            if tick % 12 == 0 {
                let r = figure_eight(t);
                cmd.acc = acc_command(&gains, &r, s.pos, s.vel);
                if t > 2.0 {
                    worst = worst.max((r.pos - s.pos).length());
                }
            }
            s.step(&params, &cmd, physics_dt);
        }
        assert!(worst < 0.10, "tracking error {worst} m");
        assert!(worst > 0.0, "a real model lags a little");
    }

    #[test]
    fn position_error_is_clipped() {
        let g = Gains::default();
        let r = RefPoint {
            pos: Vec3::new(100.0, 0.0, 0.0),
            ..RefPoint::default()
        };
        let a = acc_command(&g, &r, Vec3::ZERO, Vec3::ZERO);
        assert!((a.length() - g.kp * g.max_pos_error).abs() < 1e-4);
    }
}
