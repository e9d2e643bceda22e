//! Quadrotor model: a point mass with thrust-vector attitude.
//!
//! The vehicle is a point mass pushed by a collective thrust along its body z axis plus gravity.
//! Its attitude is reduced to what the flight matters for:
//!
//! * the **thrust direction** (body z axis in the world frame) turns toward the commanded one
//!   at most at [`QuadParams::max_tilt_rate`] (a body-rate limit on roll/pitch),
//! * the **specific thrust** (m/s^2) follows the commanded one with a first-order lag
//!   [`QuadParams::thrust_tau`] and is clamped to `[min_thrust, max_thrust]`,
//! * the **tilt** (angle between thrust and world z) is limited to [`QuadParams::max_tilt`],
//! * the **yaw** is set by the yaw policy, which rate-limits it itself.
//!
//! This is not a full rigid body (no rotor dynamics, no moments of inertia): the inner attitude
//! loop of a real flight controller is modelled by its closed-loop limits. It is enough to make
//! tracking imperfect in the way that matters for a local planner: lag in acceleration, bounded
//! acceleration, and a camera that tilts with the acceleration.
//!
//! World frame: right-handed, z up, metres, seconds.

use glam::{Mat3, Quat, Vec3};

/// Gravity (m/s^2), along world -z.
pub const GRAVITY: f32 = 9.81;

/// Limits of the quadrotor model.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct QuadParams {
    /// Maximum specific thrust (m/s^2); 2.5 g is a typical racing-class quadrotor.
    pub max_thrust: f32,
    /// Minimum specific thrust (m/s^2); rotors never stop in flight.
    pub min_thrust: f32,
    /// Maximum tilt of the thrust axis from world z (rad).
    pub max_tilt: f32,
    /// Maximum rate at which the thrust axis turns (rad/s): the roll/pitch body-rate limit.
    pub max_tilt_rate: f32,
    /// Time constant of the thrust response (s).
    pub thrust_tau: f32,
    /// Linear drag coefficient (1/s): acceleration `-drag * v`.
    pub drag: f32,
}

impl Default for QuadParams {
    fn default() -> Self {
        QuadParams {
            max_thrust: 2.5 * GRAVITY,
            min_thrust: 0.2 * GRAVITY,
            max_tilt: 60f32.to_radians(),
            max_tilt_rate: 8.0,
            thrust_tau: 0.03,
            drag: 0.05,
        }
    }
}

/// What the tracking controller asks of the vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// Desired acceleration in the world frame (m/s^2), gravity not included.
    pub acc: Vec3,
    /// Desired yaw (rad, about world z, 0 = +x).
    pub yaw: f32,
}

/// State of the vehicle in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadState {
    /// Position (m).
    pub pos: Vec3,
    /// Velocity (m/s).
    pub vel: Vec3,
    /// Acceleration of the last step (m/s^2).
    pub acc: Vec3,
    /// Unit thrust axis (body z) in the world frame.
    pub thrust_dir: Vec3,
    /// Specific thrust (m/s^2).
    pub thrust: f32,
    /// Yaw (rad).
    pub yaw: f32,
}

impl QuadState {
    /// Hovering at `pos` with heading `yaw`.
    pub fn hover(pos: Vec3, yaw: f32) -> Self {
        QuadState {
            pos,
            vel: Vec3::ZERO,
            acc: Vec3::ZERO,
            thrust_dir: Vec3::Z,
            thrust: GRAVITY,
            yaw,
        }
    }

    /// Body attitude (body FLU -> world): body z along the thrust axis, body x the yaw heading
    /// projected onto the plane normal to the thrust.
    pub fn attitude(&self) -> Quat {
        attitude_from(self.thrust_dir, self.yaw)
    }

    /// Advances the state by `dt` seconds under `cmd`.
    pub fn step(&mut self, params: &QuadParams, cmd: &Command, dt: f32) {
        let (dir_des, thrust_des) = thrust_setpoint(params, cmd.acc);
        // Turn the thrust axis toward the setpoint, at most max_tilt_rate * dt.
        let angle = self.thrust_dir.angle_between(dir_des);
        let max_step = params.max_tilt_rate * dt;
        if angle > 1e-6 {
            let frac = (max_step / angle).min(1.0);
            self.thrust_dir = self.thrust_dir.slerp(dir_des, frac).normalize();
        }
        let k = 1.0 - (-dt / params.thrust_tau).exp();
        self.thrust += (thrust_des - self.thrust) * k;
        self.acc = self.thrust * self.thrust_dir - GRAVITY * Vec3::Z - params.drag * self.vel;
        // Semi-implicit Euler.
        self.vel += self.acc * dt;
        self.pos += self.vel * dt;
        self.yaw = wrap_angle(cmd.yaw);
    }
}

/// Thrust axis and magnitude that realise the world acceleration `acc` within the limits.
/// When the tilt limit binds the vertical component is kept (altitude first).
pub fn thrust_setpoint(params: &QuadParams, acc: Vec3) -> (Vec3, f32) {
    let mut f = acc + GRAVITY * Vec3::Z;
    if f.z < params.min_thrust * params.max_tilt.cos() {
        f.z = params.min_thrust * params.max_tilt.cos();
    }
    let horiz = Vec3::new(f.x, f.y, 0.0);
    let max_h = f.z * params.max_tilt.tan();
    let h = horiz.length();
    if h > max_h {
        f = horiz * (max_h / h) + Vec3::Z * f.z;
    }
    let mag = f.length().clamp(params.min_thrust, params.max_thrust);
    (f.normalize_or(Vec3::Z), mag)
}

/// Attitude with body z along `thrust_dir` and heading `yaw`.
pub fn attitude_from(thrust_dir: Vec3, yaw: f32) -> Quat {
    let z = thrust_dir.normalize_or(Vec3::Z);
    let heading = Vec3::new(yaw.cos(), yaw.sin(), 0.0);
    let y = z.cross(heading).normalize_or(Vec3::Y);
    let x = y.cross(z);
    Quat::from_mat3(&Mat3::from_cols(x, y, z)).normalize()
}

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_angle(a: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    let mut w = a.rem_euclid(two_pi);
    if w > std::f32::consts::PI {
        w -= two_pi;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_stays_put() {
        let p = QuadParams::default();
        let mut s = QuadState::hover(Vec3::new(1.0, 2.0, 3.0), 0.3);
        let cmd = Command {
            acc: Vec3::ZERO,
            yaw: 0.3,
        };
        for _ in 0..1000 {
            s.step(&p, &cmd, 0.005);
        }
        assert!(
            (s.pos - Vec3::new(1.0, 2.0, 3.0)).length() < 1e-3,
            "{:?}",
            s.pos
        );
    }

    #[test]
    fn tilt_and_thrust_limits_hold() {
        let p = QuadParams::default();
        let (dir, mag) = thrust_setpoint(&p, Vec3::new(100.0, 0.0, 0.0));
        assert!(dir.angle_between(Vec3::Z) <= p.max_tilt + 1e-4);
        assert!(mag <= p.max_thrust + 1e-4);
        // Free fall is not allowed: thrust stays above the minimum.
        let (_, mag) = thrust_setpoint(&p, Vec3::new(0.0, 0.0, -50.0));
        assert!(mag >= p.min_thrust - 1e-4);
    }

    #[test]
    fn attitude_camera_looks_along_heading() {
        let q = attitude_from(Vec3::Z, std::f32::consts::FRAC_PI_2);
        let fwd = q * Vec3::X;
        assert!((fwd - Vec3::Y).length() < 1e-5, "{fwd:?}");
        // Tilted forward to accelerate along +x: the camera pitches down (x axis gets -z).
        let q = attitude_from(Vec3::new(0.5, 0.0, 1.0).normalize(), 0.0);
        assert!((q * Vec3::X).z < -0.1);
        assert!(((q * Vec3::Z) - Vec3::new(0.5, 0.0, 1.0).normalize()).length() < 1e-5);
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0f32, -3.2, 0.0, 3.2, 7.0] {
            let w = wrap_angle(a);
            assert!(w > -std::f32::consts::PI - 1e-6 && w <= std::f32::consts::PI + 1e-6);
            assert!(
                ((w - a) / std::f32::consts::TAU).fract().abs() < 1e-4
                    || ((w - a) / std::f32::consts::TAU).fract().abs() > 1.0 - 1e-4
            );
        }
    }
}
