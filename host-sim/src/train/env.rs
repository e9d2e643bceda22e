//! What a training sample is and what the costs may ask of the world it was rendered in.
//!
//! Frames: the network sees the body FLU frame (x forward, y left, z up) of the camera pose;
//! the costs evaluate trajectory samples in the world frame (ENU-like, z up, metres) by
//! `p_world = position + attitude * p_body`.

/// One training sample: the network input plus the pose that ties it to its world.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Depth, `INPUT_HEIGHT * INPUT_WIDTH` values in [0, 1] (metres / 20), row-major: exactly
    /// the network input (what `yopo_core::preprocess` produces from the rendered frame).
    pub depth: Vec<f32>,
    /// Velocity in the body frame, m/s.
    pub vel: [f32; 3],
    /// Acceleration in the body frame, m/s^2.
    pub acc: [f32; 3],
    /// Goal in the body frame, metres (not yet clipped to the goal length).
    pub goal: [f32; 3],
    /// Body origin in the world frame, metres.
    pub position: [f32; 3],
    /// Attitude world-from-body, unit quaternion `[x, y, z, w]`.
    pub attitude: [f32; 4],
    /// Index of the sample's world in its dataset.
    pub world: u32,
}

impl Sample {
    /// The synthetic sample `i`: the analytic scene and random state of
    /// [`crate::model::calib`] at the body origin, level (for tests and export checks that
    /// must not depend on the simulator).
    pub fn synthetic(i: u64) -> Sample {
        let [vel, acc, goal] = crate::model::calib::random_state(i);
        Sample {
            depth: crate::model::calib::synthetic_depth(i),
            vel,
            acc,
            goal,
            position: [0.0; 3],
            attitude: [0.0, 0.0, 0.0, 1.0],
            world: 0,
        }
    }
}

/// The fields the costs read. Values and gradients are in the world frame.
pub trait CostField: Sync {
    /// Signed distance (m) from world point `p` to the nearest obstacle of world `world`
    /// (negative inside), and its gradient d(sdf)/dp (unit length almost everywhere).
    fn sdf(&self, world: u32, p: [f32; 3]) -> (f32, [f32; 3]);

    /// Cost-to-go (m) from world point `p` to the goal of sample `sample` (geodesic around
    /// large obstacles, from fast marching) and its gradient, or `None` where no field is
    /// available (the costs then fall back to the Euclidean goal term).
    fn goal_cost(&self, sample: usize, p: [f32; 3]) -> Option<(f32, [f32; 3])>;
}
