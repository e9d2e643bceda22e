//! The depth camera: pinhole intrinsics, depth unit and mounting pitch, and the reprojection of
//! the network's camera into its image.
//!
//! # Two cameras
//!
//! The network sees a fixed virtual camera, [`NETWORK_CAMERA`]: 160 x 96 pixels looking along
//! body +x (FLU), image left = body +y, image up = body +z. It is the image upstream's network
//! was trained on: the simulator's 160 x 90 camera (`fx = fy = 80`, `cx = 80`, `cy = 45`, a
//! 90 deg horizontal field of view) resized to 160 x 96 with OpenCV's `INTER_NEAREST`, which
//! stretches rows by 16/15. As a pinhole that is `fx = 80`, `fy = 256/3`, `cx = 80`,
//! `cy = 48.5`; the half-row offset is what makes the geometric mapping below pick exactly the
//! rows `INTER_NEAREST` picks (`floor(v * 90 / 96)`).
//!
//! A real camera ([`Camera`]) has its own size, intrinsics, depth unit and mounting pitch.
//! Pixel coordinates follow OpenCV and ROS `CameraInfo`: pixel `(u, v)` (column, row) has its
//! centre at integer coordinates, row 0 is the top. [`Reprojection`] maps every network pixel
//! into the camera's image by the two cameras' geometry:
//!
//! ```text
//! network pixel (u, v) -> body ray (1, a, b)   a = (cx_n - u) / fx_n, b = (cy_n - v) / fy_n
//! camera pitched down by p:  forward = cos p - b sin p,  up = sin p + b cos p
//! camera column = cx - fx * a / forward,   camera row = cy - fy * up / forward
//! ```
//!
//! A network pixel samples the camera pixel nearest to its centre ([`Resample::Nearest`]), or
//! the minimum valid depth over its footprint ([`Resample::MinDepth`]: the camera pixels whose
//! centres lie inside the network pixel's edges, mapped the same way), so a thin pole or wire
//! survives downscaling. Network pixels that fall outside the camera's image are *out of view*:
//! preprocessing treats them as holes (hole filling closes them from the nearest measured
//! pixels) and counts them in the invalid fraction.
//!
//! # Tables
//!
//! [`Reprojection::new`] validates the camera once and precomputes, per network row, the
//! camera rows it samples and the fixed-point column mapping of that row (`Q32.32`
//! origin and scale: a pitched camera magnifies rows below the horizon differently). Per frame
//! the column spans are derived once per distinct row scale (once per frame at zero pitch) by
//! integer arithmetic, so the per-pixel work is index lookups. The table lives wherever the
//! caller keeps the [`Reprojection`] (about 2 KiB; [`crate::planner::Planner`] holds one).
//!
//! [`Camera::upstream_resize`] gives, for the four frame sizes the core accepted before
//! cameras had intrinsics, the intrinsics under which this mapping picks exactly the pixels of
//! OpenCV's `INTER_NEAREST` resize (upstream's preprocessing): the default for frames that come
//! without a camera.

use crate::config::{INPUT_HEIGHT, INPUT_WIDTH};

/// The virtual camera of the network input (see the module documentation).
pub const NETWORK_CAMERA: Intrinsics = Intrinsics {
    fx: 80.0,
    fy: 256.0 / 3.0,
    cx: 80.0,
    cy: 48.5,
};

/// Smallest and largest accepted camera image, `(width, height)` in pixels.
pub const MIN_SIZE: (u16, u16) = (64, 48);
/// See [`MIN_SIZE`].
pub const MAX_SIZE: (u16, u16) = (1920, 1080);
/// Largest accepted mounting pitch magnitude (rad): 45 deg.
pub const MAX_PITCH: f32 = core::f32::consts::FRAC_PI_4;
/// Smallest fraction of the network's rows, and of its columns in every row in view, that
/// the camera must see; narrower cameras are rejected ([`CameraError::FieldOfViewTooNarrow`]).
pub const MIN_COVERAGE: f32 = 0.5;
/// Largest accepted focal length (pixels); longer lenses cannot cover the network's view.
/// Also the largest accepted depth unit count ([`Camera::units_per_metre`]).
pub const MAX_FOCAL: f32 = 100_000.0;
/// Smallest accepted [`Camera::units_per_metre`]: one raw unit per kilometre. Below about
/// `2e-34` the largest `16UC1` value would convert to infinite metres.
pub const MIN_UNITS_PER_METRE: f32 = 0.001;

/// Frame sizes the core plans on without a configured camera (see
/// [`Camera::upstream_resize`]).
pub const UPSTREAM_SIZES: [(u16, u16); 4] = [(160, 90), (160, 96), (480, 270), (640, 480)];

/// Pinhole intrinsics in pixels, OpenCV convention (pixel centres at integer coordinates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length along image columns (pixels).
    pub fx: f32,
    /// Focal length along image rows (pixels).
    pub fy: f32,
    /// Principal point column (pixels).
    pub cx: f32,
    /// Principal point row (pixels).
    pub cy: f32,
}

/// A depth camera as mounted on the vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Image columns.
    pub width: u16,
    /// Image rows.
    pub height: u16,
    /// Pinhole intrinsics (pixels), e.g. from `sensor_msgs/CameraInfo.k`.
    pub intrinsics: Intrinsics,
    /// `16UC1` raw units per metre: 1000 for millimetres (ROS REP 118), 4000 for a 0.25 mm
    /// depth scale; within [`MIN_UNITS_PER_METRE`]`..=`[`MAX_FOCAL`]. `32FC1` frames are
    /// metres and ignore it.
    pub units_per_metre: f32,
    /// Mounting pitch about body +y (rad), positive looks down; at most [`MAX_PITCH`].
    pub pitch: f32,
}

/// A [`Camera`] field, named in errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraField {
    /// [`Intrinsics::fx`].
    Fx,
    /// [`Intrinsics::fy`].
    Fy,
    /// [`Intrinsics::cx`].
    Cx,
    /// [`Intrinsics::cy`].
    Cy,
    /// [`Camera::units_per_metre`].
    UnitsPerMetre,
    /// [`Camera::pitch`].
    Pitch,
}

impl CameraField {
    /// The field's name as written in the API.
    pub const fn name(self) -> &'static str {
        match self {
            CameraField::Fx => "fx",
            CameraField::Fy => "fy",
            CameraField::Cx => "cx",
            CameraField::Cy => "cy",
            CameraField::UnitsPerMetre => "units_per_metre",
            CameraField::Pitch => "pitch",
        }
    }
}

/// An image axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Columns (horizontal field of view).
    Columns,
    /// Rows (vertical field of view).
    Rows,
}

/// Why a camera was rejected.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CameraError {
    /// The image size is outside [`MIN_SIZE`]..=[`MAX_SIZE`].
    SizeOutOfRange {
        /// Columns.
        width: u16,
        /// Rows.
        height: u16,
    },
    /// A field is NaN or infinite.
    NotFinite {
        /// Which.
        field: CameraField,
    },
    /// A focal length is zero, negative or larger than [`MAX_FOCAL`], the depth unit is
    /// outside [`MIN_UNITS_PER_METRE`]`..=`[`MAX_FOCAL`], or the pitch exceeds [`MAX_PITCH`].
    OutOfRange {
        /// Which.
        field: CameraField,
        /// Its value.
        value: f32,
    },
    /// The principal point lies outside the image.
    PrincipalPointOutside {
        /// Which coordinate.
        field: CameraField,
        /// Its value (pixels).
        value: f32,
    },
    /// The camera sees less than [`MIN_COVERAGE`] of the network's field of view along an
    /// axis.
    FieldOfViewTooNarrow {
        /// Along which axis.
        axis: Axis,
        /// Fraction of the network's rows (or of its columns, in the worst row) in view.
        covered: f32,
    },
}

impl core::fmt::Display for CameraError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            CameraError::SizeOutOfRange { width, height } => write!(
                f,
                "camera image {width}x{height} is outside {}x{} to {}x{}",
                MIN_SIZE.0, MIN_SIZE.1, MAX_SIZE.0, MAX_SIZE.1
            ),
            CameraError::NotFinite { field } => {
                write!(f, "camera {} is not a finite number", field.name())
            }
            CameraError::OutOfRange { field, value } => match field {
                CameraField::Pitch => write!(
                    f,
                    "camera pitch {value} rad is beyond +-{MAX_PITCH} rad (45 deg)"
                ),
                CameraField::UnitsPerMetre => write!(
                    f,
                    "camera units_per_metre = {value} must be between {MIN_UNITS_PER_METRE} \
                     and {MAX_FOCAL}"
                ),
                _ => write!(
                    f,
                    "camera {} = {value} must be positive and at most {MAX_FOCAL}",
                    field.name()
                ),
            },
            CameraError::PrincipalPointOutside { field, value } => write!(
                f,
                "camera principal point {} = {value} px lies outside the image",
                field.name()
            ),
            CameraError::FieldOfViewTooNarrow { axis, covered } => write!(
                f,
                "camera sees {:.0} % of the network's {} (at least {:.0} % needed): its field \
                 of view is too narrow for the planner",
                covered * 100.0,
                match axis {
                    Axis::Columns => "columns",
                    Axis::Rows => "rows",
                },
                MIN_COVERAGE * 100.0
            ),
        }
    }
}

impl core::error::Error for CameraError {}

impl core::fmt::Display for Camera {
    /// `848x480, fx 421.50 fy 421.50 cx 424.20 cy 238.90 (89.9 x 59.3 deg), 1000 units/m,
    /// pitch 0.0 deg`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let k = &self.intrinsics;
        write!(
            f,
            "{}x{}, fx {:.2} fy {:.2} cx {:.2} cy {:.2} ({:.1} x {:.1} deg), {} units/m, pitch {:.1} deg",
            self.width,
            self.height,
            k.fx,
            k.fy,
            k.cx,
            k.cy,
            self.hfov().to_degrees(),
            self.vfov().to_degrees(),
            self.units_per_metre,
            self.pitch.to_degrees()
        )
    }
}

impl Camera {
    /// A camera with `intrinsics`, millimetre depth and no pitch.
    pub const fn new(width: u16, height: u16, intrinsics: Intrinsics) -> Camera {
        Camera {
            width,
            height,
            intrinsics,
            units_per_metre: 1000.0,
            pitch: 0.0,
        }
    }

    /// The camera under which the reprojection picks exactly the pixels OpenCV's
    /// `INTER_NEAREST` resize to 160 x 96 picks (`src = floor(dst * src_size / dst_size)`),
    /// for the frame sizes of [`UPSTREAM_SIZES`] (the upstream simulator's 160 x 90, the
    /// network's 160 x 96, RealSense-style 480 x 270 and 640 x 480): all are treated as 90 deg
    /// horizontal field of view, stretched vertically to the network's rows, as upstream does.
    /// `None` for other sizes: those need their real intrinsics.
    pub fn upstream_resize(width: u16, height: u16) -> Option<Camera> {
        // cx = W / 2 makes columns map to u * W / 160 exactly. The rows map with scale
        // H / 96 = fy / fy_n; cy puts every sample at least 1/32 row inside the pixel that
        // `floor(v * H / 96)` names (see the unit test against that formula).
        let (fy, cy) = match (width, height) {
            (160, 90) => (80.0, 45.0),
            (160, 96) => (NETWORK_CAMERA.fy, 48.5),
            (480, 270) => (240.0, 135.9375),
            (640, 480) => (1280.0 / 3.0, 242.5),
            _ => return None,
        };
        let half = f32::from(width) / 2.0;
        Some(Camera::new(
            width,
            height,
            Intrinsics {
                fx: half,
                fy,
                cx: half,
                cy,
            },
        ))
    }

    /// Horizontal field of view (rad), `2 atan(width / (2 fx))` (`libm`).
    pub fn hfov(&self) -> f32 {
        2.0 * libm::atanf(f32::from(self.width) / (2.0 * self.intrinsics.fx))
    }

    /// Vertical field of view (rad), `2 atan(height / (2 fy))` (`libm`).
    pub fn vfov(&self) -> f32 {
        2.0 * libm::atanf(f32::from(self.height) / (2.0 * self.intrinsics.fy))
    }

    /// Checks every field (not the coverage of the network's view: [`Reprojection::new`]).
    pub fn validate(&self) -> Result<(), CameraError> {
        let (w, h) = (self.width, self.height);
        if !(MIN_SIZE.0..=MAX_SIZE.0).contains(&w) || !(MIN_SIZE.1..=MAX_SIZE.1).contains(&h) {
            return Err(CameraError::SizeOutOfRange {
                width: w,
                height: h,
            });
        }
        let k = &self.intrinsics;
        let fields = [
            (CameraField::Fx, k.fx),
            (CameraField::Fy, k.fy),
            (CameraField::Cx, k.cx),
            (CameraField::Cy, k.cy),
            (CameraField::UnitsPerMetre, self.units_per_metre),
            (CameraField::Pitch, self.pitch),
        ];
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(CameraError::NotFinite { field });
            }
        }
        for (field, value, min) in [
            (CameraField::Fx, k.fx, 0.0),
            (CameraField::Fy, k.fy, 0.0),
            (
                CameraField::UnitsPerMetre,
                self.units_per_metre,
                MIN_UNITS_PER_METRE,
            ),
        ] {
            let at_least = if min > 0.0 { value >= min } else { value > 0.0 };
            if !(at_least && value <= MAX_FOCAL) {
                return Err(CameraError::OutOfRange { field, value });
            }
        }
        for (field, value, size) in [(CameraField::Cx, k.cx, w), (CameraField::Cy, k.cy, h)] {
            // The image spans -0.5 ..= size - 0.5 in pixel-centre coordinates.
            if !(-0.5..=f32::from(size) - 0.5).contains(&value) {
                return Err(CameraError::PrincipalPointOutside { field, value });
            }
        }
        if self.pitch.abs() > MAX_PITCH {
            return Err(CameraError::OutOfRange {
                field: CameraField::Pitch,
                value: self.pitch,
            });
        }
        Ok(())
    }
}

/// Camera pixels one network pixel samples along one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Span {
    /// The camera pixel nearest to the network pixel's centre ([`Span::OUT`] if outside).
    pub nearest: u16,
    /// First camera pixel of the footprint.
    pub lo: u16,
    /// One past the last camera pixel of the footprint (`lo == hi`: out of view).
    pub hi: u16,
}

impl Span {
    /// `nearest` of a network pixel outside the camera's image.
    pub const OUT: u16 = u16::MAX;
    const NONE: Span = Span {
        nearest: Span::OUT,
        lo: 0,
        hi: 0,
    };

    /// The network pixel sees the camera's image.
    pub const fn in_view(&self) -> bool {
        self.nearest != Span::OUT
    }

    /// From the camera coordinates of a network pixel's centre and edges (`lo_edge <=
    /// hi_edge`), clipped to `size` pixels. The footprint holds the pixels whose centres lie in
    /// `[lo_edge, hi_edge)`, at least the nearest one when that is in view; a network pixel
    /// whose centre is outside but whose footprint reaches in keeps the footprint (for
    /// [`Resample::MinDepth`]) and is out of view for [`Resample::Nearest`].
    fn from_edges(centre: i64, lo_edge: i64, hi_edge: i64, size: u16) -> Span {
        let size = i64::from(size);
        Span::from_bounds(
            floor_q32(centre.saturating_add(HALF_Q32)),
            ceil_q32(lo_edge).clamp(0, size),
            ceil_q32(hi_edge).clamp(0, size),
            size,
        )
    }

    /// From the nearest pixel and the footprint `[lo, hi)` (clipped to `0..=size`).
    fn from_bounds(nearest: i64, lo: i64, hi: i64, size: i64) -> Span {
        let near_in = (0..size).contains(&nearest);
        let (lo, hi) = if hi > lo {
            // An exactly half-integer centre at unit scale rounds onto the upper edge.
            if near_in {
                (lo.min(nearest), hi.max(nearest + 1))
            } else {
                (lo, hi)
            }
        } else if near_in {
            (nearest, nearest + 1)
        } else {
            return Span::NONE;
        };
        Span {
            nearest: if near_in {
                u16::try_from(nearest).unwrap_or(Span::OUT)
            } else {
                Span::OUT
            },
            lo: u16::try_from(lo).unwrap_or(0),
            hi: u16::try_from(hi).unwrap_or(0),
        }
    }

    /// In view for `resample`: [`Span::in_view`] for [`Resample::Nearest`], a non-empty
    /// footprint for [`Resample::MinDepth`].
    pub const fn sampled(&self, resample: Resample) -> bool {
        match resample {
            Resample::Nearest => self.in_view(),
            Resample::MinDepth => self.hi > self.lo,
        }
    }
}

impl Default for Span {
    /// Out of view.
    fn default() -> Span {
        Span::NONE
    }
}

/// How a network pixel is sampled from the camera's image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Resample {
    /// The camera pixel nearest to the network pixel's centre (upstream's `INTER_NEAREST`).
    #[default]
    Nearest,
    /// The minimum valid depth over the network pixel's footprint in the camera image: thin
    /// obstacles survive downscaling; costs one read per camera pixel in the network's view.
    MinDepth,
}

/// `2 * NETWORK_CAMERA.cx`, an integer: column offsets `u - cx_n` are whole or half pixels.
const NETWORK_CX_TWICE: i64 = 160;
const _: () = assert!(NETWORK_CAMERA.cx * 2.0 == NETWORK_CX_TWICE as f32);

const ONE_Q32: i64 = 1 << 32;
const HALF_Q32: i64 = 1 << 31;

fn floor_q32(x: i64) -> i64 {
    x >> 32
}

fn ceil_q32(x: i64) -> i64 {
    -((-x.max(i64::MIN + 1)) >> 32)
}

/// `x` in `Q32.32`, saturated to +-2^30 pixels (far outside any image).
fn to_q32(x: f64) -> i64 {
    let lim = (1u64 << 30) as f64;
    let x = if x.is_nan() { lim } else { x.clamp(-lim, lim) };
    libm::round(x * ONE_Q32 as f64) as i64
}

/// The network-to-camera mapping of one validated [`Camera`] (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reprojection {
    camera: Camera,
    rows: [Span; INPUT_HEIGHT],
    /// Camera column of network row `v`, column `u`: `col_origin + col_scale[v] * (u - cx_n)`,
    /// `Q32.32` pixels.
    col_origin: i64,
    col_scale: [i64; INPUT_HEIGHT],
    /// Network depth per camera depth in network row `v`: `1 / forward` (a pitched camera
    /// measures along its own axis, the network along body +x); `None` at zero pitch.
    depth_scale: Option<[f32; INPUT_HEIGHT]>,
    rows_in_view: u16,
    min_cols_in_view: u16,
}

impl Reprojection {
    /// Validates `camera` and builds its tables; rejects a camera that sees less than
    /// [`MIN_COVERAGE`] of the network's rows or columns.
    // Out of line: its tables are built in its own stack frame, not in the planner's.
    #[inline(never)]
    pub fn new(camera: &Camera) -> Result<Reprojection, CameraError> {
        camera.validate()?;
        let n = NETWORK_CAMERA;
        let k = camera.intrinsics;
        let (sin_p, cos_p) = (
            libm::sin(f64::from(camera.pitch)),
            libm::cos(f64::from(camera.pitch)),
        );
        let (fx, fy, cx, cy) = (
            f64::from(k.fx),
            f64::from(k.fy),
            f64::from(k.cx),
            f64::from(k.cy),
        );
        let (fxn, fyn, cyn) = (f64::from(n.fx), f64::from(n.fy), f64::from(n.cy));
        // The body ray of network row coordinate `v` (pixel-centre units) in the camera: its
        // forward and up components per unit body +x. Forward stays positive: |b| < 0.6 and
        // |pitch| <= 45 deg.
        let ray = |v: f64| {
            let b = (cyn - v) / fyn;
            (cos_p - b * sin_p, sin_p + b * cos_p)
        };
        let row_at = |v: f64| {
            let (forward, up) = ray(v);
            cy - fy * up / forward
        };
        let mut rows = [Span::NONE; INPUT_HEIGHT];
        let mut col_scale = [0i64; INPUT_HEIGHT];
        let mut depth_scale = [1f32; INPUT_HEIGHT];
        for (v, ((span, scale), ds)) in rows
            .iter_mut()
            .zip(col_scale.iter_mut())
            .zip(depth_scale.iter_mut())
            .enumerate()
        {
            let vf = v as f64;
            *span = Span::from_edges(
                to_q32(row_at(vf)),
                to_q32(row_at(vf - 0.5)),
                to_q32(row_at(vf + 0.5)),
                camera.height,
            );
            let (forward, _) = ray(vf);
            *scale = to_q32(fx / (fxn * forward));
            *ds = (1.0 / forward) as f32;
        }
        let mut r = Reprojection {
            camera: *camera,
            rows,
            col_origin: to_q32(cx),
            col_scale,
            depth_scale: (camera.pitch != 0.0).then_some(depth_scale),
            rows_in_view: 0,
            min_cols_in_view: INPUT_WIDTH as u16,
        };
        let mut cols = [Span::NONE; INPUT_WIDTH];
        let mut cols_of = None;
        let mut in_view = 0;
        for v in 0..INPUT_HEIGHT {
            if !r.rows.get(v).is_some_and(Span::in_view) {
                continue;
            }
            r.rows_in_view += 1;
            if !cols_of.is_some_and(|c| r.same_columns(c, v)) {
                r.column_spans(v, &mut cols);
                cols_of = Some(v);
                in_view = cols.iter().filter(|s| s.in_view()).count() as u16;
            }
            r.min_cols_in_view = r.min_cols_in_view.min(in_view);
        }
        if r.rows_in_view == 0 {
            r.min_cols_in_view = 0;
        }
        let rows_cov = f32::from(r.rows_in_view) / INPUT_HEIGHT as f32;
        let cols_cov = f32::from(r.min_cols_in_view) / INPUT_WIDTH as f32;
        if rows_cov < MIN_COVERAGE {
            return Err(CameraError::FieldOfViewTooNarrow {
                axis: Axis::Rows,
                covered: rows_cov,
            });
        }
        if cols_cov < MIN_COVERAGE {
            return Err(CameraError::FieldOfViewTooNarrow {
                axis: Axis::Columns,
                covered: cols_cov,
            });
        }
        Ok(r)
    }

    /// The mapping [`Camera::upstream_resize`] gives for a frame size, if it is one of
    /// [`UPSTREAM_SIZES`].
    pub fn upstream_resize(width: u16, height: u16) -> Option<Reprojection> {
        Reprojection::new(&Camera::upstream_resize(width, height)?).ok()
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Camera rows sampled by network row `v` (`None` past the last row).
    pub fn row(&self, v: usize) -> Option<Span> {
        self.rows.get(v).copied()
    }

    /// Network rows in view, and the fewest network columns in view in any of them.
    pub fn coverage(&self) -> (u16, u16) {
        (self.rows_in_view, self.min_cols_in_view)
    }

    /// The factor from the camera's depth to the network's depth (along body +x) in network
    /// row `v`: `None` at zero pitch, where the two are the same.
    pub fn depth_scale(&self, v: usize) -> Option<f32> {
        self.depth_scale.as_ref().and_then(|d| d.get(v).copied())
    }

    /// Whether rows `a` and `b` share one column mapping (always at zero pitch).
    pub(crate) fn same_columns(&self, a: usize, b: usize) -> bool {
        self.col_scale.get(a) == self.col_scale.get(b)
    }

    /// The camera columns sampled by each network column of network row `v`, into `out`.
    pub fn column_spans(&self, v: usize, out: &mut [Span; INPUT_WIDTH]) {
        let scale = self.col_scale.get(v).copied().unwrap_or(0);
        // Network column u has its centre at u - cx_n and edges at +-0.5 from it (cx_n = 80):
        // the camera column at half-pixel offset k from the principal point is
        // origin + k * scale / 2, stepped by additions from the left edge of column 0.
        let half = scale / 2;
        let size = i64::from(self.camera.width);
        let k0 = -NETWORK_CX_TWICE - 1;
        let mut edge = self.col_origin.saturating_add(half.saturating_mul(k0));
        let mut lo = ceil_q32(edge).clamp(0, size);
        for span in out.iter_mut() {
            let centre = edge.saturating_add(half);
            edge = centre.saturating_add(half);
            let hi = ceil_q32(edge).clamp(0, size);
            *span = Span::from_bounds(floor_q32(centre.saturating_add(HALF_Q32)), lo, hi, size);
            lo = hi;
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    /// OpenCV `INTER_NEAREST`: `floor(dst * src / dst_size)`.
    fn opencv(dst: usize, src: usize, dst_size: usize) -> u16 {
        (dst * src / dst_size) as u16
    }

    #[test]
    fn upstream_sizes_pick_exactly_the_pixels_of_inter_nearest() {
        for (w, h) in UPSTREAM_SIZES {
            let r = Reprojection::upstream_resize(w, h).unwrap();
            assert_eq!(r.coverage(), (96, 160), "{w}x{h}");
            let mut cols = [Span::NONE; INPUT_WIDTH];
            for v in 0..INPUT_HEIGHT {
                let row = r.row(v).unwrap();
                assert_eq!(row.nearest, opencv(v, h as usize, 96), "{w}x{h} row {v}");
                r.column_spans(v, &mut cols);
                for (u, c) in cols.iter().enumerate() {
                    assert_eq!(c.nearest, opencv(u, w as usize, 160), "{w}x{h} col {u}");
                }
            }
        }
        assert!(Camera::upstream_resize(848, 480).is_none());
    }

    #[test]
    fn footprints_partition_the_image_and_contain_the_nearest_pixel() {
        // 848x480 at 87 deg: every camera pixel in view belongs to exactly one footprint.
        let cam = Camera::new(
            848,
            480,
            Intrinsics {
                fx: 446.9,
                fy: 446.9,
                cx: 425.6,
                cy: 238.2,
            },
        );
        let r = Reprojection::new(&cam).unwrap();
        let mut cols = [Span::NONE; INPUT_WIDTH];
        r.column_spans(40, &mut cols);
        let mut next = cols[0].lo;
        for c in &cols {
            if c.hi > c.lo {
                assert_eq!(c.lo, next);
                next = c.hi;
            }
            if c.in_view() {
                assert!((c.lo..c.hi).contains(&c.nearest), "{c:?}");
            }
        }
        // Outer columns are out of view (87 deg < 90 deg); about 5 rows too.
        assert!(!cols[0].in_view() && !cols[159].in_view());
        let (rows, min_cols) = r.coverage();
        assert!(
            (85..96).contains(&rows) && (148..158).contains(&min_cols),
            "{rows} {min_cols}"
        );
        // Upsampling (a 64x48 camera): footprints may be empty, then hold the nearest pixel.
        let small = Camera::new(
            64,
            48,
            Intrinsics {
                fx: 32.0,
                fy: 32.0,
                cx: 31.5,
                cy: 23.5,
            },
        );
        let r = Reprojection::new(&small).unwrap();
        r.column_spans(50, &mut cols);
        for c in cols.iter().filter(|c| c.in_view()) {
            assert_eq!((c.lo, c.hi), (c.nearest, c.nearest + 1));
        }
    }

    #[test]
    fn pitch_moves_the_horizon_and_widens_rows_below_it() {
        let mut cam = Camera::new(
            848,
            480,
            Intrinsics {
                fx: 424.0,
                fy: 424.0,
                cx: 423.5,
                cy: 239.5,
            },
        );
        let level = Reprojection::new(&cam).unwrap();
        cam.pitch = 0.2; // looking down: the body horizon is above the image centre
        let down = Reprojection::new(&cam).unwrap();
        // Network row 48 looks atan(0.5 / fy_n) above the body horizon (cy_n = 48.5).
        let horizon = 48;
        let want = 239.5 - 424.0 * libm::tan(0.2 + libm::atan(0.5 / f64::from(NETWORK_CAMERA.fy)));
        let got = f64::from(down.row(horizon).unwrap().nearest);
        assert!((got - want).abs() <= 1.0, "{got} {want}");
        assert!(level.row(horizon).unwrap().nearest > down.row(horizon).unwrap().nearest);
        // Below the horizon the camera sees the ground nearer its axis: columns closer in.
        assert!(!down.same_columns(10, 90));
        assert!(level.same_columns(10, 90));
        let (mut a, mut b) = ([Span::NONE; INPUT_WIDTH], [Span::NONE; INPUT_WIDTH]);
        down.column_spans(90, &mut a);
        level.column_spans(90, &mut b);
        assert!(a[10].nearest > b[10].nearest);
    }

    #[test]
    fn every_field_is_validated() {
        let good = Camera::upstream_resize(640, 480).unwrap();
        assert!(good.validate().is_ok());
        assert_eq!(
            std::format!("{}", Camera::upstream_resize(160, 90).unwrap()),
            "160x90, fx 80.00 fy 80.00 cx 80.00 cy 45.00 (90.0 x 58.7 deg), 1000 units/m, pitch 0.0 deg"
        );
        let mut c = good;
        c.width = 63;
        assert!(matches!(
            c.validate(),
            Err(CameraError::SizeOutOfRange { .. })
        ));
        c = good;
        c.height = 1081;
        assert!(matches!(
            c.validate(),
            Err(CameraError::SizeOutOfRange { .. })
        ));
        type Setter = fn(&mut Camera, f32);
        let cases: [(Setter, CameraField); 6] = [
            (|c, x| c.intrinsics.fx = x, CameraField::Fx),
            (|c, x| c.intrinsics.fy = x, CameraField::Fy),
            (|c, x| c.intrinsics.cx = x, CameraField::Cx),
            (|c, x| c.intrinsics.cy = x, CameraField::Cy),
            (|c, x| c.units_per_metre = x, CameraField::UnitsPerMetre),
            (|c, x| c.pitch = x, CameraField::Pitch),
        ];
        for (set, field) in cases {
            let mut c = good;
            set(&mut c, f32::NAN);
            assert_eq!(c.validate(), Err(CameraError::NotFinite { field }));
            let mut c = good;
            set(&mut c, -1e4);
            let e = c.validate().unwrap_err();
            match e {
                CameraError::OutOfRange { field: f, .. }
                | CameraError::PrincipalPointOutside { field: f, .. } => assert_eq!(f, field),
                other => panic!("{other:?}"),
            }
        }
        // A depth unit so coarse that large 16UC1 values would be infinite metres.
        for (units, ok) in [(1.55e-36, false), (0.000_999, false), (0.001, true)] {
            let mut c = good;
            c.units_per_metre = units;
            assert_eq!(c.validate().is_ok(), ok, "{units}");
        }
        // A narrow lens: 640 px at fx = 1200 sees 30 deg of the network's 90.
        let mut narrow = good;
        narrow.intrinsics.fx = 1200.0;
        assert!(matches!(
            Reprojection::new(&narrow),
            Err(CameraError::FieldOfViewTooNarrow {
                axis: Axis::Columns,
                ..
            })
        ));
        let mut flat = good;
        flat.intrinsics.fy = 2000.0;
        assert!(matches!(
            Reprojection::new(&flat),
            Err(CameraError::FieldOfViewTooNarrow {
                axis: Axis::Rows,
                ..
            })
        ));
    }
}
