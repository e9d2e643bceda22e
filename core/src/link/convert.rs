//! World-frame estimates to the FLU body frame of the link.
//!
//! Flight controllers keep their estimates in a world frame and an attitude quaternion:
//!
//! | convention | world frame | body frame | attitude `q` rotates | typical stack |
//! |---|---|---|---|---|
//! | [`WorldFrame::Ned`] | x north, y east, z down | FRD (x forward, y right, z down) | FRD body -> NED world | PX4, ArduPilot |
//! | [`WorldFrame::Enu`] | x east, y north, z up | FLU (x forward, y left, z up) | FLU body -> ENU world | ROS (REP 103), MAVROS |
//!
//! A world vector `v_w` becomes body `v_b = q* v_w q` (the inverse rotation of the unit
//! quaternion); NED's FRD body is then turned into FLU by `(x, -y, -z)`. The goal is sent
//! relative to the vehicle: `q* (goal_w - position_w) q`.
//!
//! The quaternion is normalised here (one `libm::sqrtf`); the rotation itself is
//! micromath's [`Quaternion::rotate`], plain multiplies and adds (none of micromath's
//! approximate functions are used), so the result is the same on every target.
use super::message::{PoseMsg, StateMsg};
pub use micromath::vector::F32x3;
pub use micromath::Quaternion;

/// World frame of a flight controller's estimates (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorldFrame {
    /// North-east-down world, attitude of the FRD body.
    Ned,
    /// East-north-up world, attitude of the FLU body.
    Enu,
}

/// Why a world state could not be converted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvertError {
    /// A component is NaN or infinite.
    NonFinite,
    /// The attitude quaternion's squared norm is below [`MIN_QUATERNION_NORM_SQ`] or
    /// overflows: no rotation.
    DegenerateQuaternion,
}

impl core::fmt::Display for ConvertError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ConvertError::NonFinite => f.write_str(
                "a world-state value (attitude, position, velocity, acceleration or goal) is \
                     NaN or infinite, or overflows when rotated into the body frame",
            ),
            ConvertError::DegenerateQuaternion => write!(
                f,
                "attitude quaternion has a squared norm below {MIN_QUATERNION_NORM_SQ:e} or \
                 overflowing: it is no rotation"
            ),
        }
    }
}

impl core::error::Error for ConvertError {}

/// Smallest squared norm accepted for an attitude quaternion before normalisation.
pub const MIN_QUATERNION_NORM_SQ: f32 = 1e-6;

fn finite(v: &F32x3) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}

/// The unit quaternion of `q`.
pub fn normalized(q: Quaternion) -> Result<Quaternion, ConvertError> {
    let [w, x, y, z] = q.to_array();
    if !(w.is_finite() && x.is_finite() && y.is_finite() && z.is_finite()) {
        return Err(ConvertError::NonFinite);
    }
    let n2 = q.norm();
    // (NaN was refused above; an overflowing norm is infinite.)
    if n2 < MIN_QUATERNION_NORM_SQ || !n2.is_finite() {
        return Err(ConvertError::DegenerateQuaternion);
    }
    let s = 1.0 / libm::sqrtf(n2);
    Ok(Quaternion::new(w * s, x * s, y * s, z * s))
}

/// World vector -> FLU body vector, `attitude` already normalised.
fn to_body(frame: WorldFrame, unit: Quaternion, v: F32x3) -> F32x3 {
    let b = unit.conj().rotate(v);
    match frame {
        WorldFrame::Enu => b,
        WorldFrame::Ned => F32x3 {
            x: b.x,
            y: -b.y,
            z: -b.z,
        },
    }
}

/// One world-frame vector (velocity, acceleration, a displacement) in the FLU body frame.
pub fn body_from_world(
    frame: WorldFrame,
    attitude: Quaternion,
    v: F32x3,
) -> Result<F32x3, ConvertError> {
    if !finite(&v) {
        return Err(ConvertError::NonFinite);
    }
    let q = normalized(attitude)?;
    let b = to_body(frame, q, v);
    if !finite(&b) {
        return Err(ConvertError::NonFinite);
    }
    Ok(b)
}

/// The attitude that rotates FLU body vectors into the world frame, from a flight
/// controller's `attitude` of the `frame` convention: ENU's as it is; NED's FRD attitude
/// composed with the half turn about x that takes FLU to FRD (`q (0, 1, 0, 0)`: only a
/// permutation and sign changes of its components, exact).
pub fn flu_attitude(frame: WorldFrame, attitude: Quaternion) -> Quaternion {
    match frame {
        WorldFrame::Enu => attitude,
        WorldFrame::Ned => {
            let [w, x, y, z] = attitude.to_array();
            Quaternion::new(-x, w, z, -y)
        }
    }
}

/// The link's pose of a world-frame position and attitude (see [`flu_attitude`]).
pub fn pose_from_world(frame: WorldFrame, attitude: Quaternion, position: F32x3) -> PoseMsg {
    PoseMsg {
        position: arr(position),
        attitude: flu_attitude(frame, attitude).to_array(),
    }
}

/// A flight controller's state estimate in its world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldState {
    /// World frame and attitude convention.
    pub frame: WorldFrame,
    /// Attitude (body -> world, see [`WorldFrame`]), any non-zero norm.
    pub attitude: Quaternion,
    /// Position (m), world frame.
    pub position: F32x3,
    /// Velocity (m/s), world frame.
    pub velocity: F32x3,
    /// Kinematic acceleration, gravity removed (m/s^2), world frame.
    pub acceleration: F32x3,
    /// Goal position (m), world frame.
    pub goal: F32x3,
}

fn arr(v: F32x3) -> [f32; 3] {
    [v.x, v.y, v.z]
}

impl StateMsg {
    /// The state message of a world-frame estimate: velocity, acceleration and the goal
    /// relative to the vehicle, rotated into the FLU body frame, and the pose
    /// ([`pose_from_world`]).
    pub fn from_world(
        seq: u32,
        timestamp_us: u64,
        w: &WorldState,
    ) -> Result<StateMsg, ConvertError> {
        let rel = F32x3 {
            x: w.goal.x - w.position.x,
            y: w.goal.y - w.position.y,
            z: w.goal.z - w.position.z,
        };
        if !finite(&w.position) || !finite(&w.goal) {
            return Err(ConvertError::NonFinite);
        }
        Ok(StateMsg {
            seq,
            timestamp_us,
            vel: arr(body_from_world(w.frame, w.attitude, w.velocity)?),
            acc: arr(body_from_world(w.frame, w.attitude, w.acceleration)?),
            goal: arr(body_from_world(w.frame, w.attitude, rel)?),
            pose: Some(pose_from_world(w.frame, w.attitude, w.position)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::FRAC_1_SQRT_2;

    fn v(x: f32, y: f32, z: f32) -> F32x3 {
        F32x3 { x, y, z }
    }

    fn close(a: F32x3, b: [f32; 3]) {
        let d = [a.x - b[0], a.y - b[1], a.z - b[2]];
        assert!(d.iter().all(|e| e.abs() < 1e-6), "{a:?} != {b:?}");
    }

    const IDENTITY: Quaternion = Quaternion::new(1.0, 0.0, 0.0, 0.0);
    /// 90 degrees about world z (ENU: yaw left to face north; NED: yaw right to face east).
    const YAW90: Quaternion = Quaternion::new(FRAC_1_SQRT_2, 0.0, 0.0, FRAC_1_SQRT_2);
    /// 90 degrees about body x (roll).
    const ROLL90: Quaternion = Quaternion::new(FRAC_1_SQRT_2, FRAC_1_SQRT_2, 0.0, 0.0);
    /// 90 degrees about body y (pitch).
    const PITCH90: Quaternion = Quaternion::new(FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2, 0.0);

    #[test]
    fn enu_known_rotations() {
        use WorldFrame::Enu;
        // Level, facing east: east is forward, north is left, up is up.
        close(
            body_from_world(Enu, IDENTITY, v(1.0, 0.0, 0.0)).unwrap(),
            [1.0, 0.0, 0.0],
        );
        close(
            body_from_world(Enu, IDENTITY, v(0.0, 1.0, 0.0)).unwrap(),
            [0.0, 1.0, 0.0],
        );
        // Yawed to face north: north is forward, east is to the right.
        close(
            body_from_world(Enu, YAW90, v(0.0, 1.0, 0.0)).unwrap(),
            [1.0, 0.0, 0.0],
        );
        close(
            body_from_world(Enu, YAW90, v(1.0, 0.0, 0.0)).unwrap(),
            [0.0, -1.0, 0.0],
        );
        // Rolled 90 degrees about x (left side up): world up is body left.
        close(
            body_from_world(Enu, ROLL90, v(0.0, 0.0, 1.0)).unwrap(),
            [0.0, 1.0, 0.0],
        );
        // Pitched 90 degrees about y (FLU: nose down): world up is body backward.
        close(
            body_from_world(Enu, PITCH90, v(0.0, 0.0, 1.0)).unwrap(),
            [-1.0, 0.0, 0.0],
        );
    }

    #[test]
    fn ned_known_rotations() {
        use WorldFrame::Ned;
        // Level, facing north: north forward, east right (-y), down is -z.
        close(
            body_from_world(Ned, IDENTITY, v(1.0, 0.0, 0.0)).unwrap(),
            [1.0, 0.0, 0.0],
        );
        close(
            body_from_world(Ned, IDENTITY, v(0.0, 1.0, 0.0)).unwrap(),
            [0.0, -1.0, 0.0],
        );
        close(
            body_from_world(Ned, IDENTITY, v(0.0, 0.0, 1.0)).unwrap(),
            [0.0, 0.0, -1.0],
        );
        // Yawed 90 degrees (heading east): east forward, north to the left.
        close(
            body_from_world(Ned, YAW90, v(0.0, 1.0, 0.0)).unwrap(),
            [1.0, 0.0, 0.0],
        );
        close(
            body_from_world(Ned, YAW90, v(1.0, 0.0, 0.0)).unwrap(),
            [0.0, 1.0, 0.0],
        );
        // Pitched 90 degrees nose up (FRD about y): body forward is world up, so up (-z NED)
        // is forward.
        close(
            body_from_world(Ned, PITCH90, v(0.0, 0.0, -1.0)).unwrap(),
            [1.0, 0.0, 0.0],
        );
    }

    #[test]
    fn ned_and_enu_of_one_pose_agree() {
        // A pose given in ENU/FLU, re-expressed in NED/FRD: q_ned = R * q_enu * F, with R the
        // ENU -> NED world change (x<->y swap, z flip: 180 deg about (1,1,0)/sqrt2) and F the
        // FRD -> FLU body change (180 deg about x).
        let r = Quaternion::new(0.0, FRAC_1_SQRT_2, FRAC_1_SQRT_2, 0.0);
        let f = Quaternion::new(0.0, 1.0, 0.0, 0.0);
        let mut seed = 12345u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0
        };
        for _ in 0..100 {
            let q_enu = normalized(Quaternion::new(rnd(), rnd(), rnd(), rnd())).unwrap();
            let q_ned = r * q_enu * f;
            let (e, n, u) = (rnd() * 5.0, rnd() * 5.0, rnd() * 5.0);
            let a = body_from_world(WorldFrame::Enu, q_enu, v(e, n, u)).unwrap();
            let b = body_from_world(WorldFrame::Ned, q_ned, v(n, e, -u)).unwrap();
            let d = [a.x - b.x, a.y - b.y, a.z - b.z];
            assert!(d.iter().all(|x| x.abs() < 1e-4), "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn state_from_world_uses_the_goal_relative_to_the_vehicle() {
        let w = WorldState {
            frame: WorldFrame::Enu,
            attitude: YAW90.scale(3.0), // any norm
            position: v(10.0, 20.0, 2.0),
            velocity: v(0.0, 4.0, 0.0),
            acceleration: v(-1.0, 0.0, 0.5),
            goal: v(10.0, 50.0, 2.0),
        };
        let s = StateMsg::from_world(3, 99, &w).unwrap();
        assert_eq!((s.seq, s.timestamp_us), (3, 99));
        close(v(s.vel[0], s.vel[1], s.vel[2]), [4.0, 0.0, 0.0]);
        close(v(s.acc[0], s.acc[1], s.acc[2]), [0.0, 1.0, 0.5]);
        let g = v(s.goal[0], s.goal[1], s.goal[2]);
        assert!((g.x - 30.0).abs() < 1e-5 && g.y.abs() < 1e-5 && g.z.abs() < 1e-5);
        let pose = s.pose.unwrap();
        assert_eq!(pose.position, [10.0, 20.0, 2.0]);
        assert_eq!(pose.attitude, YAW90.scale(3.0).to_array());
    }

    #[test]
    fn the_pose_attitude_rotates_flu_body_vectors_into_the_world() {
        // A body vector through the FLU attitude lands where the same vector, as FRD
        // (x, -y, -z), lands through the flight controller's NED attitude.
        let qs = [
            IDENTITY,
            YAW90,
            ROLL90,
            PITCH90,
            Quaternion::new(0.3, -0.5, 0.7, 0.2),
        ];
        for q in qs {
            let unit = normalized(q).unwrap();
            let flu = flu_attitude(WorldFrame::Ned, unit);
            for b in [v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), v(0.2, -0.4, 3.0)] {
                let a = flu.rotate(b);
                let want = unit.rotate(v(b.x, -b.y, -b.z));
                close(a, [want.x, want.y, want.z]);
                // ... and back: the inverse of what `body_from_world` does.
                let back = body_from_world(WorldFrame::Ned, unit, a).unwrap();
                close(back, [b.x, b.y, b.z]);
            }
            assert_eq!(flu_attitude(WorldFrame::Enu, q), q);
        }
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let e = WorldFrame::Enu;
        let zero = Quaternion::new(0.0, 0.0, 0.0, 0.0);
        let nan = Quaternion::new(f32::NAN, 0.0, 0.0, 0.0);
        let huge = Quaternion::new(f32::MAX, f32::MAX, 0.0, 0.0);
        assert_eq!(
            body_from_world(e, zero, v(1.0, 0.0, 0.0)),
            Err(ConvertError::DegenerateQuaternion)
        );
        assert_eq!(
            body_from_world(e, nan, v(1.0, 0.0, 0.0)),
            Err(ConvertError::NonFinite)
        );
        assert_eq!(
            body_from_world(e, huge, v(1.0, 0.0, 0.0)),
            Err(ConvertError::DegenerateQuaternion)
        );
        assert_eq!(
            body_from_world(e, IDENTITY, v(f32::INFINITY, 0.0, 0.0)),
            Err(ConvertError::NonFinite)
        );
        assert_eq!(
            body_from_world(e, IDENTITY, v(f32::MAX, f32::MAX, 0.0)).map(|_| ()),
            Ok(())
        );
    }
}
