//! The 3x5 lattice of homotopy anchors.
//!
//! The network's 3x5 output grid tiles the camera's field of view. Each cell `k` owns one
//! *anchor*: a direction (yaw `alpha`, pitch `beta`) at the centre of its cell and a frustum of
//! half-cones `anchor_half_yaw_deg` x `anchor_half_pitch_deg` around it, inside which the
//! candidate's inner waypoint is placed (see [`crate::decode`]).
//!
//! ## Order
//!
//! Everything in this crate uses the network's **image order**: `k = r * GRID_COLS + c`, row `r`
//! from the top of the image, column `c` from the left. Image left is body `+y` and image top is
//! body `+z`, so with the upstream 90 x 60 deg field of view
//!
//! ```text
//! alpha(c) = hfov/2 - (hfov/cols) * (c + 1/2)  = 36, 18, 0, -18, -36 deg
//! beta(r)  = vfov/2 - (vfov/rows) * (r + 1/2)  = 20,  0, -20 deg
//! ```
//!
//! Upstream numbers its lattice the other way round (rows bottom to top, columns right to left);
//! [`lattice_id`] converts: `lattice_id(k) = N_ANCHORS - 1 - k`.
//!
//! ## Rotation
//!
//! `Rbp = Rz(alpha) * Ry(-beta)` maps anchor-frame ("primitive") vectors to the body frame; its
//! first column is the anchor direction `(cos b cos a, cos b sin a, sin b)`.
use crate::config::{PlannerConfig, GRID_COLS, GRID_ROWS, N_ANCHORS};

/// One homotopy anchor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Anchor {
    /// Yaw of the anchor direction in the body frame (rad, positive to the left, `+y`).
    pub yaw: f32,
    /// Pitch of the anchor direction in the body frame (rad, positive up, `+z`).
    pub pitch: f32,
    /// Row-major rotation body <- anchor: `v_body = rbp * v_anchor`.
    pub rbp: [[f32; 3]; 3],
}

impl Anchor {
    /// The anchor direction, a unit vector in the body frame.
    pub fn direction(&self) -> [f32; 3] {
        [self.rbp[0][0], self.rbp[1][0], self.rbp[2][0]]
    }

    /// `rbp^T * v`: a body-frame vector expressed in the anchor frame.
    pub fn to_anchor(&self, v: [f32; 3]) -> [f32; 3] {
        let r = &self.rbp;
        [
            r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
            r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
            r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
        ]
    }

    /// `rbp * v`: an anchor-frame vector expressed in the body frame.
    pub fn to_body(&self, v: [f32; 3]) -> [f32; 3] {
        let r = &self.rbp;
        [
            r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
        ]
    }
}

/// Degrees to radians.
pub(crate) fn rad(deg: f32) -> f32 {
    deg * (core::f32::consts::PI / 180.0)
}

/// Yaw of anchor column `c` (rad): `hfov/2 - hfov/cols * (c + 1/2)`.
pub fn column_yaw(config: &PlannerConfig, c: usize) -> f32 {
    let spacing = config.camera_hfov_deg / GRID_COLS as f32;
    rad(0.5 * config.camera_hfov_deg - spacing * (c as f32 + 0.5))
}

/// Pitch of anchor row `r` (rad): `vfov/2 - vfov/rows * (r + 1/2)`.
pub fn row_pitch(config: &PlannerConfig, r: usize) -> f32 {
    let spacing = config.camera_vfov_deg / GRID_ROWS as f32;
    rad(0.5 * config.camera_vfov_deg - spacing * (r as f32 + 0.5))
}

/// `Rz(yaw) * Ry(-pitch)`, row-major.
pub fn rotation(yaw: f32, pitch: f32) -> [[f32; 3]; 3] {
    let (sa, ca) = libm::sincosf(yaw);
    let (sb, cb) = libm::sincosf(pitch);
    [
        [ca * cb, -sa, -ca * sb],
        [sa * cb, ca, -sa * sb],
        [sb, 0.0, cb],
    ]
}

/// All anchors in image order (`k = r * GRID_COLS + c`).
pub fn anchors(config: &PlannerConfig) -> [Anchor; N_ANCHORS] {
    let mut out = [Anchor {
        yaw: 0.0,
        pitch: 0.0,
        rbp: [[0.0; 3]; 3],
    }; N_ANCHORS];
    for (k, a) in out.iter_mut().enumerate() {
        let (r, c) = (k / GRID_COLS, k % GRID_COLS);
        let yaw = column_yaw(config, c);
        let pitch = row_pitch(config, r);
        *a = Anchor {
            yaw,
            pitch,
            rbp: rotation(yaw, pitch),
        };
    }
    out
}

/// Upstream lattice id of image index `k`: `N_ANCHORS - 1 - k`, or `None` when
/// `k >= N_ANCHORS` (like [`cell`]).
pub const fn lattice_id(k: usize) -> Option<usize> {
    if k < N_ANCHORS {
        Some(N_ANCHORS - 1 - k)
    } else {
        None
    }
}

/// Image index of upstream lattice id `id` (the mapping is its own inverse); `None` when
/// `id >= N_ANCHORS`.
pub const fn image_index(id: usize) -> Option<usize> {
    lattice_id(id)
}

/// `(row, column)` of image index `k`, or `None` when `k >= N_ANCHORS`.
pub const fn cell(k: usize) -> Option<(usize, usize)> {
    if k < N_ANCHORS {
        Some((k / GRID_COLS, k % GRID_COLS))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deg(r: f32) -> f32 {
        r * 180.0 / core::f32::consts::PI
    }

    #[test]
    fn upstream_angles_in_image_order() {
        let a = anchors(&PlannerConfig::UPSTREAM);
        let yaws = [36.0, 18.0, 0.0, -18.0, -36.0];
        let pitches = [20.0, 0.0, -20.0];
        for (k, an) in a.iter().enumerate() {
            let (r, c) = cell(k).unwrap();
            assert!((deg(an.yaw) - yaws[c]).abs() < 1e-4, "k={k}");
            assert!((deg(an.pitch) - pitches[r]).abs() < 1e-4, "k={k}");
        }
        // Top-left of the image looks up and to the left.
        let d = a[0].direction();
        assert!(d[1] > 0.0 && d[2] > 0.0);
        // Centre cell looks straight ahead.
        let d = a[7].direction();
        assert!((d[0] - 1.0).abs() < 1e-6 && d[1].abs() < 1e-6 && d[2].abs() < 1e-6);
    }

    #[test]
    fn grid_spacing_follows_the_config() {
        let mut c = PlannerConfig::UPSTREAM;
        c.camera_hfov_deg = 100.0;
        c.camera_vfov_deg = 45.0;
        let a = anchors(&c);
        assert!((deg(a[0].yaw) - 40.0).abs() < 1e-4);
        assert!((deg(a[0].pitch) - 15.0).abs() < 1e-4);
        assert!((deg(a[14].yaw) + 40.0).abs() < 1e-4);
    }

    #[test]
    fn rotation_is_orthonormal_and_matches_euler_zyx() {
        for an in anchors(&PlannerConfig::UPSTREAM) {
            let r = an.rbp;
            for i in 0..3 {
                for j in 0..3 {
                    let dot: f32 = (0..3).map(|m| r[m][i] * r[m][j]).sum();
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-6);
                }
            }
            let d = an.direction();
            let (a, b) = (an.yaw, an.pitch);
            let want = [
                libm::cosf(b) * libm::cosf(a),
                libm::cosf(b) * libm::sinf(a),
                libm::sinf(b),
            ];
            for i in 0..3 {
                assert!((d[i] - want[i]).abs() < 1e-6);
            }
            let x = an.to_body(an.to_anchor([0.3, -1.0, 2.0]));
            assert!((x[0] - 0.3).abs() < 1e-6 && (x[1] + 1.0).abs() < 1e-6);
            assert!((an.to_anchor(d)[0] - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn lattice_id_reverses_image_order() {
        assert_eq!(lattice_id(0), Some(14));
        assert_eq!(lattice_id(14), Some(0));
        // Out of range is `None`, not a silent 0 (which is a real anchor).
        assert_eq!(lattice_id(15), None);
        assert_eq!(lattice_id(usize::MAX), None);
        assert_eq!(image_index(99), None);
        for k in 0..N_ANCHORS {
            assert_eq!(lattice_id(k).and_then(image_index), Some(k));
        }
        // Upstream lattice: id = i*5 + j, i bottom->top, j right->left, alpha_j = -36 + 18 j.
        let a = anchors(&PlannerConfig::UPSTREAM);
        for i in 0..GRID_ROWS {
            for j in 0..GRID_COLS {
                let k = image_index(i * GRID_COLS + j).unwrap();
                assert!((deg(a[k].yaw) - (-36.0 + 18.0 * j as f32)).abs() < 1e-4);
                assert!((deg(a[k].pitch) - (-20.0 + 20.0 * i as f32)).abs() < 1e-4);
            }
        }
        assert_eq!(cell(15), None);
    }
}
