//! The upstream yaw policy (`calculate_yaw` of the YOPO-MINCO ROS node), restated.
//!
//! The camera must see where the drone is going and where the goal is. The desired heading
//! blends the velocity heading `psi_v` and the goal heading `psi_g`:
//!
//! ```text
//! d   = wrap(psi_g - psi_v)
//! w   = min(2 |d| / pi, 1)          // 0 when flying at the goal, 1 when it is 90 deg off or more
//! psi = psi_v + w d
//! ```
//!
//! so the drone looks along its velocity when that points at the goal and turns toward the goal
//! when the velocity points away from it. The yaw then moves toward `psi` at most at
//! [`YawPolicy::rate_limit`] (0.5 pi rad/s) and is held when the goal is nearer than
//! [`YawPolicy::hold_radius`] (0.5 m). Below [`YawPolicy::min_speed`] the velocity heading is
//! undefined and the goal heading is used. Angles in rad about world z, 0 = +x.

use super::quad::wrap_angle;
use glam::Vec3;

/// Parameters of the yaw policy.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct YawPolicy {
    /// Maximum yaw rate (rad/s).
    pub rate_limit: f32,
    /// Goal distance below which the yaw is held (m).
    pub hold_radius: f32,
    /// Horizontal speed below which the velocity heading is ignored (m/s).
    pub min_speed: f32,
}

impl Default for YawPolicy {
    fn default() -> Self {
        YawPolicy {
            rate_limit: 0.5 * std::f32::consts::PI,
            hold_radius: 0.5,
            min_speed: 0.3,
        }
    }
}

impl YawPolicy {
    /// Desired heading before rate limiting, or `None` when the yaw is to be held.
    pub fn target(&self, vel: Vec3, to_goal: Vec3) -> Option<f32> {
        let g = Vec3::new(to_goal.x, to_goal.y, 0.0);
        if to_goal.length() < self.hold_radius || g.length() < 1e-6 {
            return None;
        }
        let psi_g = g.y.atan2(g.x);
        let vh = Vec3::new(vel.x, vel.y, 0.0);
        if vh.length() < self.min_speed {
            return Some(psi_g);
        }
        let psi_v = vh.y.atan2(vh.x);
        let d = wrap_angle(psi_g - psi_v);
        let w = (2.0 * d.abs() / std::f32::consts::PI).min(1.0);
        Some(wrap_angle(psi_v + w * d))
    }

    /// Next yaw after `dt` seconds from `yaw`, given the world velocity and the vector from the
    /// drone to the goal.
    pub fn update(&self, yaw: f32, vel: Vec3, to_goal: Vec3, dt: f32) -> f32 {
        match self.target(vel, to_goal) {
            None => yaw,
            Some(psi) => {
                let step = wrap_angle(psi - yaw).clamp(-self.rate_limit * dt, self.rate_limit * dt);
                wrap_angle(yaw + step)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::{FRAC_PI_2, PI};

    #[test]
    fn looks_along_velocity_when_it_points_at_the_goal() {
        let p = YawPolicy::default();
        let psi = p.target(Vec3::new(3.0, 0.0, 0.0), Vec3::new(10.0, 0.0, 0.0));
        assert_eq!(psi, Some(0.0));
    }

    #[test]
    fn blends_by_two_delta_over_pi() {
        let p = YawPolicy::default();
        // Velocity at 0, goal at 45 deg: w = 0.5, psi = 22.5 deg.
        let psi = p
            .target(Vec3::new(3.0, 0.0, 0.0), Vec3::new(5.0, 5.0, 0.0))
            .unwrap();
        assert!((psi - PI / 8.0).abs() < 1e-5, "{psi}");
        // Goal behind (>= 90 deg off): look at the goal.
        let psi = p
            .target(Vec3::new(3.0, 0.0, 0.0), Vec3::new(-5.0, 5.0, 0.0))
            .unwrap();
        assert!((psi - 3.0 * PI / 4.0).abs() < 1e-5, "{psi}");
    }

    #[test]
    fn rate_limited_and_held_near_goal() {
        let p = YawPolicy::default();
        // Goal straight left, hovering: turn toward +90 deg at 0.5 pi rad/s.
        let mut yaw = 0.0;
        for _ in 0..50 {
            yaw = p.update(yaw, Vec3::ZERO, Vec3::new(0.0, 10.0, 0.0), 0.02);
        }
        // 1 s at 0.5 pi rad/s reaches exactly pi/2.
        assert!((yaw - FRAC_PI_2).abs() < 1e-4, "{yaw}");
        let yaw2 = p.update(
            0.4,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 0.3, 0.0),
            0.02,
        );
        assert_eq!(yaw2, 0.4);
    }

    #[test]
    fn turns_the_short_way_across_pi() {
        let p = YawPolicy::default();
        let yaw = p.update(3.1, Vec3::ZERO, Vec3::new(-10.0, -0.5, 0.0), 0.02);
        // Goal heading is about -3.09 rad: the short way is through +pi.
        assert!(!(-3.0..=3.1).contains(&yaw), "{yaw}");
    }
}
