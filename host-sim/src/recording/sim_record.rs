//! Recording simulated flights: what the camera saw and how the vehicle moved, as the
//! messages a real vehicle would log.
//!
//! Two pose sources:
//! * a **flown episode** of the closed loop ([`crate::sim::episode::fly`]): the planner under
//!   test is wrapped in [`RecordingPlanner`], which keeps every frame's depth and state (the
//!   simulator asks it for a depth frame at the 30 Hz frame rate) and forwards to the wrapped
//!   planner unchanged;
//! * a **scripted flight** ([`super::scripted`]), rendered at a chosen frame rate.
//!
//! Either way the result is a list of [`SimFrame`]s written by [`write_sim_frames`]: depth
//! images (16UC1 and/or 32FC1), `nav_msgs/Odometry` at each frame (`odom` -> `base_link`,
//! pose in the world frame, twist in the body frame), and `CameraInfo`. Times start at
//! [`T0_NS`] so that a recording is byte-for-byte reproducible.

use glam::{Quat, Vec3};

use super::mcap_io::McapRecorder;
use super::msgs::{CameraInfoMsg, Depth, OdometryMsg};
use super::wire::Header;
use super::write::{write_frame, Encodings, TOPIC_CAMERA_INFO, TOPIC_ODOM};
use super::{RecordedFrame, RecordingError};
use crate::sim::planner::{Plan, Planner, PlannerInput, Pose};
use crate::world::camera::Intrinsics;

/// Log time of the first message of a simulated recording: 2023-11-14 22:13:20 UTC
/// (1.7e9 s), fixed so that recordings are reproducible.
pub const T0_NS: u64 = 1_700_000_000 * 1_000_000_000;

/// `CameraInfo` (no distortion) of the simulated camera.
pub fn camera_info(cam: &Intrinsics, stamp_ns: i64, frame_id: &str) -> CameraInfoMsg {
    let (fx, fy, cx, cy) = (
        f64::from(cam.fx),
        f64::from(cam.fy),
        f64::from(cam.cx),
        f64::from(cam.cy),
    );
    CameraInfoMsg {
        header: Header {
            stamp_ns,
            frame_id: frame_id.to_owned(),
        },
        width: cam.width as u32,
        height: cam.height as u32,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

/// One captured frame of a simulated flight.
#[derive(Debug, Clone, PartialEq)]
pub struct SimFrame {
    /// Time since the start of the flight, s.
    pub t: f32,
    /// Pose at frame time (world; attitude body FLU -> world).
    pub pose: Pose,
    /// Velocity, body frame, m/s.
    pub vel_body: [f32; 3],
    /// Depth, metres, row-major `width x height` (as the simulator's camera renders it).
    pub depth_m: Vec<f32>,
}

/// Wraps a planner and keeps every frame the simulator hands it.
pub struct RecordingPlanner<P> {
    inner: P,
    frames: Vec<SimFrame>,
}

impl<P: Planner> RecordingPlanner<P> {
    pub fn new(inner: P) -> Self {
        RecordingPlanner {
            inner,
            frames: Vec::new(),
        }
    }

    /// The frames captured so far.
    pub fn frames(&self) -> &[SimFrame] {
        &self.frames
    }

    /// The captured frames, consuming the wrapper.
    pub fn into_frames(self) -> Vec<SimFrame> {
        self.frames
    }
}

impl<P: Planner> Planner for RecordingPlanner<P> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    /// Always true: the recording needs the frame even when the wrapped planner does not.
    fn needs_depth(&self) -> bool {
        true
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.frames.clear();
    }

    fn plan(&mut self, input: &PlannerInput<'_>) -> Plan {
        self.frames.push(SimFrame {
            t: input.time,
            pose: input.pose,
            vel_body: input.vel,
            depth_m: input.depth.map(|d| d.metres.clone()).unwrap_or_default(),
        });
        self.inner.plan(input)
    }
}

/// Body angular velocity taking attitude `a` to `b` in `dt`, rad/s.
fn angular_velocity(a: Quat, b: Quat, dt: f32) -> Vec3 {
    if dt <= 0.0 {
        return Vec3::ZERO;
    }
    let mut d = a.inverse() * b;
    if d.w < 0.0 {
        d = -d;
    }
    let (axis, angle) = d.to_axis_angle();
    if angle.is_finite() && angle > 0.0 {
        axis * (angle / dt)
    } else {
        Vec3::ZERO
    }
}

/// Writes `frames` (sorted by time) with odometry and camera info at every frame. Returns
/// the number of depth images written.
pub fn write_sim_frames(
    rec: &mut McapRecorder,
    enc: Encodings,
    cam: &Intrinsics,
    frames: &[SimFrame],
    progress: &indicatif::ProgressBar,
) -> Result<usize, RecordingError> {
    let optical = "camera_depth_optical_frame";
    let mut images = 0;
    let n = cam.width * cam.height;
    for (i, f) in frames.iter().enumerate() {
        // Whole microseconds: the simulator's f32 clock carries no more.
        let time_ns = T0_NS + (f64::from(f.t) * 1e6).round() as u64 * 1000;
        let stamp = time_ns as i64;
        if f.depth_m.len() == n {
            let frame = RecordedFrame {
                time_ns,
                stamp_ns: stamp,
                topic: String::new(),
                frame_id: optical.into(),
                width: cam.width as u32,
                height: cam.height as u32,
                depth: Depth::Float32M(f.depth_m.clone()),
            };
            images += write_frame(rec, enc, &frame)?;
            rec.write_camera_info(
                TOPIC_CAMERA_INFO,
                time_ns,
                &camera_info(cam, stamp, optical),
            )?;
        }
        let omega = match (
            i.checked_sub(1).and_then(|k| frames.get(k)),
            frames.get(i + 1),
        ) {
            (_, Some(next)) => angular_velocity(f.pose.attitude, next.pose.attitude, next.t - f.t),
            (Some(prev), None) => {
                angular_velocity(prev.pose.attitude, f.pose.attitude, f.t - prev.t)
            }
            (None, None) => Vec3::ZERO,
        };
        // Kept as rendered when already unit (so the frame re-renders bit for bit from the
        // recorded pose); normalised otherwise.
        let q = f.pose.attitude;
        let q = if (q.length() - 1.0).abs() < 1e-5 {
            q
        } else {
            q.normalize()
        };
        let p = f.pose.position;
        let odom = OdometryMsg {
            header: Header {
                stamp_ns: stamp,
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            position: [p.x.into(), p.y.into(), p.z.into()],
            orientation: [q.x.into(), q.y.into(), q.z.into(), q.w.into()],
            linear: f.vel_body.map(f64::from),
            angular: [omega.x.into(), omega.y.into(), omega.z.into()],
        };
        rec.write_odometry(TOPIC_ODOM, time_ns, &odom)?;
        progress.inc(1);
    }
    Ok(images)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angular_velocity_of_a_yaw_step() {
        let a = Quat::from_rotation_z(0.1);
        let b = Quat::from_rotation_z(0.4);
        let w = angular_velocity(a, b, 0.5);
        assert!((w.z - 0.6).abs() < 1e-4 && w.x.abs() < 1e-5, "{w:?}");
        // The shorter way round across the quaternion sign flip.
        let w = angular_velocity(Quat::from_rotation_z(3.1), Quat::from_rotation_z(-3.1), 1.0);
        assert!((w.z - (std::f32::consts::TAU - 6.2)).abs() < 1e-3, "{w:?}");
        assert_eq!(angular_velocity(a, b, 0.0), Vec3::ZERO);
    }
}
