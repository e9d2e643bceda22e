//! Depth preprocessing: a raw depth frame in, the network's 96 x 160 input out.
//!
//! Steps, following how upstream YOPO-MINCO prepares depth images at inference:
//!
//! 1. **Decode** a `16UC1` frame (millimetres, 0 = invalid) or a `32FC1` frame (metres,
//!    NaN/inf = invalid), little- or big-endian, with any row stride (`step`, bytes per row,
//!    as in `sensor_msgs/Image`).
//! 2. **Reprojection** into the network's camera ([`crate::camera`]): each of the 160 x 96
//!    network pixels samples the camera pixel nearest to its centre ([`Resample::Nearest`],
//!    the default) or the minimum valid depth over its footprint ([`Resample::MinDepth`]),
//!    through the tables of a [`Reprojection`] built once from the camera's intrinsics, depth
//!    unit and pitch ([`preprocess_with`]). Without a camera ([`preprocess`]) the frame size
//!    picks upstream's resize: the sizes of [`SUPPORTED_SIZES`] are mapped exactly as OpenCV's
//!    `INTER_NEAREST` (`src = floor(dst * src_size / dst_size)`) would; other sizes are
//!    rejected with [`PreprocessError::UnsupportedSize`] (they need their intrinsics). Network
//!    pixels outside the camera's view are holes, counted as invalid and filled in step 6.
//! 3. **Validity**: a sample is invalid if it is non-finite, or nearer than
//!    `min_valid_depth` (0.04 m upstream, which also covers 0 and negative values).
//! 4. **Clip and normalise**: `d = min(depth, max_depth) / max_depth` in `[0, 1]`.
//! 5. **Quantize** to the model input: `q = clamp(round(d / scale) + zp)` (the same
//!    conversion as the observation map, [`crate::nn::exec::quantize_value`]); or keep `f32`
//!    ([`preprocess_f32`], for the float reference).
//! 6. **Hole filling** (replaces upstream's `cv2.inpaint`, which also runs on 8-bit values):
//!    iterative 4-neighbour passes. In each pass every invalid pixel that has at least one
//!    valid 4-neighbour (valid *at the start of the pass*) takes the mean of those neighbours
//!    (integer mean rounded half up for `i8`, `f32` mean in the fixed order up, left, right,
//!    down); the filled pixels become valid for the next pass. A hole of radius `r` closes
//!    in `r` passes; since every pass only reads the previous pass's pixels, the result does
//!    not depend on scan order. At most `max_fill_passes` passes (16 by default); a pass
//!    finds its holes 32 at a time (the valid mask dilated by one pixel, minus itself) and
//!    visits only the rows that changed in the pass before or border one that did, so it
//!    costs one neighbour visit per hole it fills. Holes still open after them (wider than 32
//!    pixels) are closed by a **scan fill**: each invalid pixel takes the nearest valid pixel
//!    of its row (tie: mean), then rows without any valid pixel copy the nearest such row
//!    (tie: mean); O(pixels). So the worst case is bounded (16 passes + 2 scans). Bookkeeping
//!    is a 1 920-byte bitmask, 192 bytes of row flags and 320 bytes of row indices on the
//!    stack. A frame without any valid pixel is filled with `empty_fill` (0 = obstacle at the
//!    camera: the conservative choice).
//! 7. **Report** the invalid fraction (of the 15 360 network pixels, before filling; pixels
//!    out of the camera's view included) and the degraded flag
//!    (`invalid_fraction > degraded_fraction`, 0.5 by default).
//!
//! Memory: only caller-owned output buffers (15 360 bytes for `i8`) and ~4 KiB of stack.

pub use crate::camera::Resample;
use crate::camera::{Reprojection, Span, UPSTREAM_SIZES};
use crate::config::{PlannerConfig, INPUT_HEIGHT, INPUT_WIDTH};
use crate::nn::exec::quantize_value;
use crate::nn::graph::QuantParams;

/// Pixels of the network input (96 x 160).
pub const INPUT_PIXELS: usize = INPUT_HEIGHT * INPUT_WIDTH;
/// Frame sizes [`preprocess`] accepts without a camera `(width, height)`: upstream's resize.
pub const SUPPORTED_SIZES: [(u16, u16); 4] = UPSTREAM_SIZES;
const MASK_WORDS: usize = INPUT_PIXELS.div_ceil(32);
const MAX_PASSES: u16 = 256;

/// Pixel encoding of a raw depth frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthEncoding {
    /// `16UC1`: unsigned 16-bit depth, millimetres unless the camera says otherwise
    /// ([`crate::camera::Camera::units_per_metre`]), 0 = no measurement.
    Mono16Mm,
    /// `32FC1`: 32-bit float metres, NaN or infinite = no measurement.
    Float32M,
}

impl DepthEncoding {
    /// The encoding named by a ROS `sensor_msgs/Image::encoding` string (`16UC1`, `mono16`,
    /// `32FC1`), if supported.
    pub fn from_ros(encoding: &str) -> Option<Self> {
        match encoding {
            "16UC1" | "mono16" => Some(DepthEncoding::Mono16Mm),
            "32FC1" => Some(DepthEncoding::Float32M),
            _ => None,
        }
    }

    /// Bytes per pixel.
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            DepthEncoding::Mono16Mm => 2,
            DepthEncoding::Float32M => 4,
        }
    }
}

/// A borrowed raw depth frame (row 0 at the top, column 0 at the left = +y side).
#[derive(Clone, Copy, Debug)]
pub struct DepthFrame<'a> {
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// Pixel encoding.
    pub encoding: DepthEncoding,
    /// Bytes per row; 0 means tightly packed (`width * bytes_per_pixel`).
    pub step: usize,
    /// Pixel bytes are big-endian (`sensor_msgs/Image::is_bigendian`).
    pub big_endian: bool,
    /// Pixel data, at least `step * (height - 1) + width * bytes_per_pixel` bytes.
    pub data: &'a [u8],
}

/// Preprocessing parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PreprocessConfig {
    /// Depth range; farther values are clipped to it, and depth is normalised by it (m).
    pub max_depth: f32,
    /// Nearer values are invalid (m); upstream 0.04.
    pub min_valid_depth: f32,
    /// A frame whose invalid fraction exceeds this is degraded (0..1).
    pub degraded_fraction: f32,
    /// Normalised value written when no pixel is valid (0 = obstacle at the camera).
    pub empty_fill: f32,
    /// Most 4-neighbour mean passes (each closes holes by one pixel, 16 by default); holes
    /// still open after them are closed by the row/column scan fill. Bounds the time on
    /// pathological frames.
    pub max_fill_passes: u16,
    /// How a network pixel samples the camera image.
    pub resample: Resample,
}

impl PreprocessConfig {
    /// Upstream values: 20 m range, 0.04 m minimum, degraded above 50 % invalid.
    pub const UPSTREAM: PreprocessConfig = PreprocessConfig {
        max_depth: 20.0,
        min_valid_depth: 0.04,
        degraded_fraction: 0.5,
        empty_fill: 0.0,
        max_fill_passes: 16,
        resample: Resample::Nearest,
    };

    /// Upstream values with the range of a planner configuration.
    pub fn from_planner(config: &PlannerConfig) -> Self {
        PreprocessConfig {
            max_depth: config.max_depth,
            ..Self::UPSTREAM
        }
    }

    fn validate(&self) -> Result<(), PreprocessError> {
        let ok = self.max_depth.is_finite()
            && self.max_depth > 0.0
            && self.min_valid_depth.is_finite()
            && self.min_valid_depth >= 0.0
            && self.min_valid_depth < self.max_depth
            && (0.0..=1.0).contains(&self.degraded_fraction)
            && (0.0..=1.0).contains(&self.empty_fill);
        if ok {
            Ok(())
        } else {
            Err(PreprocessError::BadConfig)
        }
    }
}

impl Default for PreprocessConfig {
    fn default() -> Self {
        Self::UPSTREAM
    }
}

/// What preprocessing found in a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthStats {
    /// Invalid network pixels among the 15 360, before hole filling (out of view included).
    pub invalid_pixels: u32,
    /// Network pixels outside the camera's view (a part of `invalid_pixels`).
    pub out_of_view_pixels: u32,
    /// `invalid_pixels / 15 360`.
    pub invalid_fraction: f32,
    /// `invalid_fraction > degraded_fraction`.
    pub degraded: bool,
    /// Hole-filling passes run.
    pub fill_passes: u16,
    /// Pixels filled by the row/column scan after the neighbour passes (large holes).
    pub scan_filled_pixels: u32,
}

/// Why a frame was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PreprocessError {
    /// Without a camera, the frame size is not one of [`SUPPORTED_SIZES`].
    UnsupportedSize {
        /// Columns.
        width: u16,
        /// Rows.
        height: u16,
    },
    /// The frame's size is not the configured camera's.
    FrameSizeMismatch {
        /// Frame columns.
        width: u16,
        /// Frame rows.
        height: u16,
        /// Camera columns.
        camera_width: u16,
        /// Camera rows.
        camera_height: u16,
    },
    /// `step` is smaller than a packed row.
    StrideTooSmall {
        /// Step given.
        step: usize,
        /// Smallest valid step.
        min: usize,
    },
    /// `data` is shorter than the frame.
    DataTooShort {
        /// Bytes needed.
        need: usize,
        /// Bytes given.
        have: usize,
    },
    /// The output buffer is not 15 360 elements.
    OutputLength {
        /// Elements given.
        found: usize,
    },
    /// A configuration value is out of range (or the input scale is not positive).
    BadConfig,
}

impl core::fmt::Display for PreprocessError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            PreprocessError::UnsupportedSize { width, height } => {
                write!(f, "depth frame {width}x{height} is not a supported size (")?;
                for (i, (w, h)) in SUPPORTED_SIZES.iter().enumerate() {
                    let sep = match i {
                        0 => "",
                        _ if i + 1 == SUPPORTED_SIZES.len() => " or ",
                        _ => ", ",
                    };
                    write!(f, "{sep}{w}x{h}")?;
                }
                f.write_str("); other cameras need their intrinsics")
            }
            PreprocessError::FrameSizeMismatch {
                width,
                height,
                camera_width,
                camera_height,
            } => write!(
                f,
                "depth frame {width}x{height} does not match the configured camera \
                 ({camera_width}x{camera_height})"
            ),
            PreprocessError::StrideTooSmall { step, min } => write!(
                f,
                "depth frame row step of {step} bytes is smaller than a packed row ({min} bytes)"
            ),
            PreprocessError::DataTooShort { need, have } => write!(
                f,
                "depth frame data is {have} bytes, the frame needs {need} bytes"
            ),
            PreprocessError::OutputLength { found } => write!(
                f,
                "preprocessing output buffer has {found} elements, expected {INPUT_PIXELS} \
                 ({INPUT_HEIGHT} x {INPUT_WIDTH})"
            ),
            PreprocessError::BadConfig => f.write_str(
                "preprocessing configuration value out of range, or the input scale is not \
                 positive",
            ),
        }
    }
}

impl core::error::Error for PreprocessError {}

/// A sample type the pipeline can produce: `i8` (quantized) or `f32` (normalised).
trait Sample: Copy {
    /// The type takes the [`DepthLut`] (`from_lut` is `Some` for every value).
    const TABLE: bool;
    /// A running sum of at most four samples.
    type Sum: Copy;
    const ZERO: Self::Sum;
    fn add(sum: Self::Sum, v: Self) -> Self::Sum;
    /// The mean of `n` (1 to 4) samples of `sum`.
    fn mean_of(sum: Self::Sum, n: usize) -> Self;
    /// The value of a valid `16UC1` sample through the table, if this type uses it.
    fn from_lut(lut: &DepthLut, raw: u16) -> Option<Self>;
    /// The samples as the table's type (`Some` exactly when `TABLE`).
    fn as_i8(px: &mut [Self]) -> Option<&mut [i8]>;
}

impl Sample for i8 {
    const TABLE: bool = true;

    type Sum = i32;
    const ZERO: i32 = 0;

    fn add(sum: i32, v: i8) -> i32 {
        sum + i32::from(v)
    }

    fn mean_of(sum: i32, n: usize) -> i8 {
        let n = n.clamp(1, 4) as i32;
        // Round half up: floor((2 sum + n) / 2n).
        (2 * sum + n).div_euclid(2 * n).clamp(-128, 127) as i8
    }

    fn from_lut(lut: &DepthLut, raw: u16) -> Option<i8> {
        Some(lut.convert(raw))
    }

    fn as_i8(px: &mut [i8]) -> Option<&mut [i8]> {
        Some(px)
    }
}

impl Sample for f32 {
    const TABLE: bool = false;

    type Sum = f32;
    const ZERO: f32 = 0.0;

    fn add(sum: f32, v: f32) -> f32 {
        sum + v
    }

    fn mean_of(sum: f32, n: usize) -> f32 {
        sum / n.clamp(1, 4) as f32
    }

    fn from_lut(_: &DepthLut, _: u16) -> Option<f32> {
        None
    }

    fn as_i8(_: &mut [f32]) -> Option<&mut [i8]> {
        None
    }
}

fn frame_geometry(frame: &DepthFrame<'_>, reproj: &Reprojection) -> Result<usize, PreprocessError> {
    let camera = reproj.camera();
    if (frame.width, frame.height) != (camera.width, camera.height) {
        return Err(PreprocessError::FrameSizeMismatch {
            width: frame.width,
            height: frame.height,
            camera_width: camera.width,
            camera_height: camera.height,
        });
    }
    let row = frame.width as usize * frame.encoding.bytes_per_pixel();
    let step = if frame.step == 0 { row } else { frame.step };
    if step < row {
        return Err(PreprocessError::StrideTooSmall { step, min: row });
    }
    let need = step
        .checked_mul(frame.height as usize - 1)
        .and_then(|v| v.checked_add(row))
        .ok_or(PreprocessError::DataTooShort {
            need: usize::MAX,
            have: frame.data.len(),
        })?;
    if frame.data.len() < need {
        return Err(PreprocessError::DataTooShort {
            need,
            have: frame.data.len(),
        });
    }
    Ok(step)
}

/// One row of a frame's pixels (`width * bytes_per_pixel` bytes).
fn frame_row<'a>(frame: &DepthFrame<'a>, step: usize, y: u16) -> &'a [u8] {
    let row = frame.width as usize * frame.encoding.bytes_per_pixel();
    let at = usize::from(y) * step;
    frame.data.get(at..at + row).unwrap_or(&[])
}

fn mono16_at(row: &[u8], x: usize, big_endian: bool) -> Option<u16> {
    let b = row.get(2 * x..2 * x + 2)?;
    let raw = [*b.first()?, *b.get(1)?];
    Some(if big_endian {
        u16::from_be_bytes(raw)
    } else {
        u16::from_le_bytes(raw)
    })
}

fn float32_at(row: &[u8], x: usize, big_endian: bool) -> Option<f32> {
    let b = row.get(4 * x..4 * x + 4)?;
    let raw = [*b.first()?, *b.get(1)?, *b.get(2)?, *b.get(3)?];
    Some(if big_endian {
        f32::from_be_bytes(raw)
    } else {
        f32::from_le_bytes(raw)
    })
}

/// Metres of a `16UC1` value. Upstream divides (`depth / 1000.0`); `* 0.001` differs by 1 ULP
/// for most values.
fn mono16_metres(raw: u16, units_per_metre: f32) -> f32 {
    raw as f32 / units_per_metre
}

/// The smallest `16UC1` value that is valid (`raw / units >= min_valid`; division is
/// monotonic, so every larger value is valid too); 65 536 when none is.
fn mono16_min_valid(min_valid: f32, units_per_metre: f32) -> u32 {
    let mut r = libm::ceilf(min_valid * units_per_metre).clamp(0.0, 65_536.0) as u32;
    while r > 0 && mono16_metres((r - 1) as u16, units_per_metre) >= min_valid {
        r -= 1;
    }
    while r <= u32::from(u16::MAX) && mono16_metres(r as u16, units_per_metre) < min_valid {
        r += 1;
    }
    r
}

/// What one network pixel sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Sampled {
    /// Invalid or out of view.
    None,
    /// A valid `16UC1` value (at least [`mono16_min_valid`]).
    Raw(u16),
    /// A valid `32FC1` depth (m).
    Metres(f32),
}

/// Samples every pixel of one network row (camera rows `row`, columns `cols`) into `out`.
/// Returns the pixels out of view.
fn sample_row(
    frame: &DepthFrame<'_>,
    step: usize,
    config: &PreprocessConfig,
    min_raw: u32,
    row: Span,
    cols: &[Span; INPUT_WIDTH],
    out: &mut [Sampled; INPUT_WIDTH],
) -> u32 {
    let resample = config.resample;
    let be = frame.big_endian;
    out.fill(Sampled::None);
    if !row.sampled(resample) {
        return INPUT_WIDTH as u32;
    }
    let out_of_view = cols.iter().filter(|c| !c.sampled(resample)).count() as u32;
    let valid_m = |m: f32| m.is_finite() && m >= config.min_valid_depth;
    match (resample, frame.encoding) {
        (Resample::Nearest, DepthEncoding::Mono16Mm) => {
            let line = frame_row(frame, step, row.nearest);
            for (d, c) in out.iter_mut().zip(cols).filter(|(_, c)| c.in_view()) {
                if let Some(raw) = mono16_at(line, usize::from(c.nearest), be) {
                    if u32::from(raw) >= min_raw {
                        *d = Sampled::Raw(raw);
                    }
                }
            }
        }
        (Resample::Nearest, DepthEncoding::Float32M) => {
            let line = frame_row(frame, step, row.nearest);
            for (d, c) in out.iter_mut().zip(cols).filter(|(_, c)| c.in_view()) {
                if let Some(m) =
                    float32_at(line, usize::from(c.nearest), be).filter(|&m| valid_m(m))
                {
                    *d = Sampled::Metres(m);
                }
            }
        }
        (Resample::MinDepth, DepthEncoding::Mono16Mm) => {
            // Minimum over the footprint in raw units, invalid values excluded by offsetting:
            // `raw - min_raw` wraps every value below `min_raw` above every valid one.
            if min_raw > u32::from(u16::MAX) {
                return out_of_view;
            }
            let offset = min_raw as u16;
            let none = u16::MAX - offset; // largest offset value of a valid sample
            let mut acc = [u16::MAX; INPUT_WIDTH];
            for y in row.lo..row.hi {
                let line = frame_row(frame, step, y);
                for (a, c) in acc.iter_mut().zip(cols) {
                    let span = line
                        .get(2 * usize::from(c.lo)..2 * usize::from(c.hi))
                        .unwrap_or(&[]);
                    let m = if be {
                        min_offset(span, offset, u16::from_be_bytes)
                    } else {
                        min_offset(span, offset, u16::from_le_bytes)
                    };
                    *a = (*a).min(m);
                }
            }
            for ((d, a), c) in out.iter_mut().zip(acc).zip(cols) {
                if c.hi > c.lo && a <= none {
                    *d = Sampled::Raw(a.wrapping_add(offset));
                }
            }
        }
        (Resample::MinDepth, DepthEncoding::Float32M) => {
            let mut acc = [f32::INFINITY; INPUT_WIDTH];
            for y in row.lo..row.hi {
                let line = frame_row(frame, step, y);
                for (a, c) in acc.iter_mut().zip(cols) {
                    for x in usize::from(c.lo)..usize::from(c.hi) {
                        if let Some(m) = float32_at(line, x, be) {
                            if valid_m(m) && m < *a {
                                *a = m;
                            }
                        }
                    }
                }
            }
            for ((d, a), c) in out.iter_mut().zip(acc).zip(cols) {
                if c.hi > c.lo && a.is_finite() {
                    *d = Sampled::Metres(a);
                }
            }
        }
    }
    out_of_view
}

/// 32 network pixels of a row through the one-loop path: the `16UC1` value of each camera
/// column of `at` in `line` (none past its end: out of view), valid from `min_raw` (at least 1)
/// on, converted by `lut`. Invalid pixels get an unspecified value (hole filling overwrites
/// every one). Returns the validity mask word.
#[inline(always)]
fn nearest_word(
    line: &[[u8; 2]],
    at: &[u16],
    px: &mut [i8],
    min_raw: u32,
    lut: &DepthLut,
    decode: fn([u8; 2]) -> u16,
) -> u32 {
    // Each pixel's bit enters at the top and moves down: after 32 pixels, pixel b is bit b.
    let mut word = 0u32;
    let last_invalid = min_raw as i32 - 1;
    // `DepthLut::convert` with the table's fields in locals (the loop has few registers).
    let (top, shift, bucket) = (lut.top, u32::from(lut.shift), &lut.bucket);
    for (slot, &x) in px.iter_mut().zip(at) {
        let raw = line.get(usize::from(x)).copied().map_or(0, decode);
        word = (word >> 1) | ((last_invalid - i32::from(raw)) as u32 & 0x8000_0000);
        let r = raw.min(top);
        let w = bucket
            .get(usize::from(r.wrapping_shr(shift)) & (LUT_LEN - 1))
            .copied()
            .unwrap_or(0);
        let from_step = ((w & 0xffff) as i32 - i32::from(r)) >> 31;
        *slot = ((w >> 16) ^ ((w >> 24) & from_step as u32)) as u8 as i8;
    }
    word
}

/// The minimum of `raw - offset` (wrapping) over the `16UC1` values of `bytes`.
#[inline(always)]
fn min_offset(bytes: &[u8], offset: u16, decode: fn([u8; 2]) -> u16) -> u16 {
    let (pairs, _) = bytes.as_chunks::<2>();
    pairs
        .iter()
        .map(|&b| decode(b).wrapping_sub(offset))
        .fold(u16::MAX, u16::min)
}

/// Buckets of a [`DepthLut`].
const LUT_LEN: usize = 512;

/// The exact `16UC1` value -> int8 network input conversion of one depth unit, configuration
/// and input quantization, as a table: `quantize(min(raw / units, max_depth) / max_depth)` is a
/// non-decreasing step function of `raw` with at most 256 steps, constant from the last step
/// (`top`) on, so buckets of `2^shift` values, narrower than the narrowest step, hold at most
/// one step each. One word per bucket: the last value before its step (bits 0-15; 65 535:
/// no step), the value before the step (bits 16-23) and its exclusive or with the value from
/// the step on (bits 24-31). Built by evaluating the conversion itself (binary search for
/// every step), so a lookup equals the float path bit for bit; 2 KiB, built once per
/// [`Preprocessor`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthLut {
    /// Values above it convert as it does (its bucket holds the last step).
    top: u16,
    shift: u8,
    bucket: [u32; LUT_LEN],
}

impl DepthLut {
    /// The table for `units_per_metre`, `config` and `quant`; `None` when the steps are too
    /// narrow for 512 buckets (conversion then stays in `f32`). Out of line, as
    /// `Reprojection::new`: built in its own stack frame.
    #[inline(never)]
    pub fn new(
        units_per_metre: f32,
        config: &PreprocessConfig,
        quant: QuantParams,
    ) -> Option<Self> {
        let q = |raw: u32| {
            let m = mono16_metres(raw.min(u32::from(u16::MAX)) as u16, units_per_metre);
            quantize_value(
                m.min(config.max_depth) / config.max_depth,
                quant.scale,
                quant.zero_point,
            )
        };
        let min_raw = mono16_min_valid(config.min_valid_depth, units_per_metre);
        let max = u32::from(u16::MAX);
        let word = |before: i8, step: Option<(u32, i8)>| {
            let (last_before, after) = step.map_or((max, before), |(at, q)| (at - 1, q));
            last_before | u32::from(before as u8) << 16 | u32::from((before ^ after) as u8) << 24
        };
        // The first value of every step from `min_raw` on, by binary search (none when no
        // value is valid: the table is then never read).
        let first_above = |from: u32, level: i8| {
            let (mut lo, mut hi) = (from, max + 1); // q(lo) <= level < q(hi) (hi virtual)
            while hi - lo > 1 {
                let mid = lo + (hi - lo) / 2;
                if q(mid) > level {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            hi
        };
        let mut steps = [0u32; 257];
        let mut n = 0;
        let mut at = min_raw;
        while at <= max && n < steps.len() {
            let next = first_above(at, q(at));
            if next > max {
                break;
            }
            if let Some(s) = steps.get_mut(n) {
                *s = next;
            }
            n += 1;
            at = next;
        }
        let steps = steps.get(..n).unwrap_or(&[]);
        let top = steps.last().copied().unwrap_or(min_raw);
        let narrowest = steps
            .windows(2)
            .map(|w| w.get(1).copied().unwrap_or(0) - w.first().copied().unwrap_or(0))
            .min()
            .unwrap_or(max + 1);
        let shift = (31 - narrowest.max(1).leading_zeros()).min(15) as u8;
        let buckets = (top >> shift) as usize + 1;
        if buckets > LUT_LEN {
            return None;
        }
        let mut lut = DepthLut {
            top: top.min(max) as u16,
            shift,
            bucket: [word(q(max), None); LUT_LEN],
        };
        let mut next_step = steps.iter().copied().peekable();
        for (b, slot) in lut.bucket.iter_mut().enumerate().take(buckets) {
            let start = ((b as u32) << shift).max(min_raw);
            let end = (b as u32 + 1) << shift;
            while next_step.next_if(|&s| s <= start).is_some() {}
            let step = next_step.next_if(|&s| s < end).map(|s| (s, q(s)));
            *slot = word(q(start), step);
        }
        Some(lut)
    }

    /// The int8 input of a valid `16UC1` value (one at least the configuration's minimum).
    #[inline(always)]
    pub fn convert(&self, raw: u16) -> i8 {
        let r = raw.min(self.top);
        // `top >> shift` is a bucket (checked at construction): the mask never changes it.
        let b = usize::from(r.wrapping_shr(u32::from(self.shift))) & (LUT_LEN - 1);
        let w = self.bucket.get(b).copied().unwrap_or(0);
        // All ones from the step on, else zero: the sign of `last_before - r`.
        let from_step = ((w & 0xffff) as i32 - i32::from(r)) >> 31;
        ((w >> 16) ^ ((w >> 24) & from_step as u32)) as u8 as i8
    }
}

/// Mask words per image row (160 pixels = 5 words: rows never share a word).
const ROW_WORDS: usize = INPUT_WIDTH / 32;
const _: () = assert!(INPUT_WIDTH.is_multiple_of(32));

/// One hole of a fill pass at pixel `i`: the mean of the neighbours whose bits are set, summed
/// in the documented order up, left, right, down (the order of the `f32` sum).
#[inline(always)]
fn fill_hole<T: Sample>(out: &mut [T], i: usize, [up, left, right, down]: [bool; 4]) {
    let mut sum = T::ZERO;
    let mut n = 0;
    let neighbours = [
        (up, i.wrapping_sub(INPUT_WIDTH)),
        (left, i.wrapping_sub(1)),
        (right, i + 1),
        (down, i + INPUT_WIDTH),
    ];
    for (has, j) in neighbours {
        if let (true, Some(&v)) = (has, out.get(j)) {
            sum = T::add(sum, v);
            n += 1;
        }
    }
    if let (Some(slot), true) = (out.get_mut(i), n > 0) {
        *slot = T::mean_of(sum, n);
    }
}

/// [`fill_hole`] for pixel `x` of a row (`here`) with the rows above and below, the neighbour
/// masks' bit `b` saying which neighbours are valid: the same sum in the same order.
#[inline(always)]
fn fill_row_hole<T: Sample>(
    here: &mut [T; INPUT_WIDTH],
    up: Option<&[T; INPUT_WIDTH]>,
    down: Option<&[T; INPUT_WIDTH]>,
    x: usize,
    masks: [u32; 4],
    b: usize,
) {
    let [has_up, has_left, has_right, has_down] = masks.map(|m| (m >> b) & 1 != 0);
    let mut sum = T::ZERO;
    let mut n = 0;
    let mut take = |v: Option<&T>| {
        if let Some(&v) = v {
            sum = T::add(sum, v);
            n += 1;
        }
    };
    take(up.filter(|_| has_up).and_then(|r| r.get(x)));
    take(
        x.checked_sub(1)
            .filter(|_| has_left)
            .and_then(|l| here.get(l)),
    );
    take(here.get(x + 1).filter(|_| has_right));
    take(down.filter(|_| has_down).and_then(|r| r.get(x)));
    if let (Some(slot), true) = (here.get_mut(x), n > 0) {
        *slot = T::mean_of(sum, n);
    }
}

/// One pass of hole filling, the reference: every invalid pixel with a valid 4-neighbour takes
/// the mean of its valid neighbours, all read from the pixels valid before the pass. Returns the
/// pixels filled, which are valid from then on.
fn fill_pass_reference<T: Sample>(out: &mut [T], valid: &mut [u32; MASK_WORDS]) -> u32 {
    let mut filled = [0u32; MASK_WORDS];
    let mut count = 0;
    for i in 0..INPUT_PIXELS {
        let (y, x) = (i / INPUT_WIDTH, i % INPUT_WIDTH);
        if bit(valid, i) {
            continue;
        }
        let has = [
            y > 0 && bit(valid, i - INPUT_WIDTH),
            x > 0 && bit(valid, i - 1),
            x + 1 < INPUT_WIDTH && bit(valid, i + 1),
            y + 1 < INPUT_HEIGHT && bit(valid, i + INPUT_WIDTH),
        ];
        if has.contains(&true) {
            fill_hole(out, i, has);
            set_bit(&mut filled, i);
            count += 1;
        }
    }
    for (v, f) in valid.iter_mut().zip(filled) {
        *v |= f;
    }
    count
}

/// The rows whose pixels changed in the last fill pass: only their holes and their
/// neighbour rows' holes can become fillable in the next one.
struct ChangedRows([bool; INPUT_HEIGHT]);

impl ChangedRows {
    /// Before the first pass: every row may have holes to fill.
    fn all() -> Self {
        ChangedRows([true; INPUT_HEIGHT])
    }

    fn near(&self, y: usize) -> bool {
        let at = |r: Option<usize>| r.and_then(|r| self.0.get(r)).copied().unwrap_or(false);
        at(y.checked_sub(1)) || at(Some(y)) || at(Some(y + 1))
    }
}

/// [`fill_pass_reference`] a row and a mask word at a time: the holes a pass can fill are the
/// valid mask dilated by one pixel minus itself, found 32 at a time with the neighbours' bits.
/// Rows without holes, and rows of which neither they nor a neighbour row changed in the
/// last pass (`changed`, updated for the next one), are skipped. Each row keeps its mask from
/// before the pass for the row below it, so the mask is updated in place.
fn fill_pass<T: Sample>(
    out: &mut [T],
    valid: &mut [u32; MASK_WORDS],
    changed: &mut ChangedRows,
) -> u32 {
    let mut count = 0;
    let mut now = ChangedRows([false; INPUT_HEIGHT]);
    let mut above = [0u32; ROW_WORDS];
    for (y, row_changed) in now.0.iter_mut().enumerate() {
        let here: [u32; ROW_WORDS] = valid
            .get(y * ROW_WORDS..(y + 1) * ROW_WORDS)
            .and_then(|r| r.try_into().ok())
            .unwrap_or([u32::MAX; ROW_WORDS]);
        if !changed.near(y) || here.iter().all(|&w| w == u32::MAX) {
            above = here;
            continue;
        }
        let below: [u32; ROW_WORDS] = valid
            .get((y + 1) * ROW_WORDS..(y + 2) * ROW_WORDS)
            .and_then(|r| r.try_into().ok())
            .unwrap_or([0; ROW_WORDS]);
        // The row and its neighbours as fixed-size rows (a missing neighbour row is never
        // read: its mask bits are 0).
        let (before, rest) = out.split_at_mut(y * INPUT_WIDTH);
        let (here_px, after) = rest.split_at_mut(INPUT_WIDTH.min(rest.len()));
        let Ok(here_px) = <&mut [T; INPUT_WIDTH]>::try_from(here_px) else {
            break;
        };
        let up_px = before.last_chunk::<INPUT_WIDTH>();
        let down_px = after.first_chunk::<INPUT_WIDTH>();
        // Bit b of word c is pixel x = 32 c + b: its left neighbour is bit b - 1 (bit 31 of
        // the previous word), its right neighbour bit b + 1 (bit 0 of the next word).
        let mut prev = 0u32;
        let mut row_count = 0;
        for c in 0..ROW_WORDS {
            let w = here.get(c).copied().unwrap_or(u32::MAX);
            let next = here.get(c + 1).copied().unwrap_or(0);
            let last = prev;
            prev = w;
            if w == u32::MAX {
                continue;
            }
            let left = (w << 1) | (last >> 31);
            let right = (w >> 1) | (next << 31);
            let up = above.get(c).copied().unwrap_or(0);
            let down = below.get(c).copied().unwrap_or(0);
            let front = (left | right | up | down) & !w;
            if front == 0 {
                continue;
            }
            let mut holes = front;
            while holes != 0 {
                let b = (holes.trailing_zeros() & 31) as usize;
                holes &= holes - 1;
                let x = 32 * c + b;
                fill_row_hole(here_px, up_px, down_px, x, [up, left, right, down], b);
                row_count += 1;
            }
            if let Some(slot) = valid.get_mut(y * ROW_WORDS + c) {
                *slot = w | front;
            }
        }
        *row_changed = row_count > 0;
        count += row_count;
        above = here;
    }
    *changed = now;
    count
}

fn bit(mask: &[u32; MASK_WORDS], i: usize) -> bool {
    mask.get(i / 32).is_some_and(|w| w & (1 << (i % 32)) != 0)
}

fn set_bit(mask: &mut [u32; MASK_WORDS], i: usize) {
    if let Some(w) = mask.get_mut(i / 32) {
        *w |= 1 << (i % 32);
    }
}

/// Nearest of two candidates at distances `da`, `db` (either may be missing); a tie takes
/// their mean.
fn nearest<T: Sample>(a: Option<(usize, T)>, b: Option<(usize, T)>) -> Option<T> {
    match (a, b) {
        (Some((da, va)), Some((db, vb))) => Some(if da < db {
            va
        } else if db < da {
            vb
        } else {
            T::mean_of(T::add(T::add(T::ZERO, va), vb), 2)
        }),
        (Some((_, v)), None) | (None, Some((_, v))) => Some(v),
        (None, None) => None,
    }
}

/// Closes every remaining hole (the image has at least one valid pixel): each invalid pixel
/// of a row with valid pixels takes the nearest valid pixel of its row (tie: mean of both);
/// then each row without any valid pixel copies the nearest such row (tie: mean). O(pixels).
fn scan_fill<T: Sample>(out: &mut [T], valid: &[u32; MASK_WORDS]) {
    let mut row_ok = [false; INPUT_HEIGHT];
    for (y, (row, ok)) in out
        .chunks_exact_mut(INPUT_WIDTH)
        .zip(row_ok.iter_mut())
        .enumerate()
    {
        let base = y * INPUT_WIDTH;
        // A row without holes has nothing to fill (and has valid pixels).
        let words = valid.get(y * ROW_WORDS..(y + 1) * ROW_WORDS);
        if words.is_some_and(|w| w.iter().all(|&m| m == u32::MAX)) {
            *ok = true;
            continue;
        }
        let mut left: [Option<u8>; INPUT_WIDTH] = [None; INPUT_WIDTH];
        let mut right: [Option<u8>; INPUT_WIDTH] = [None; INPUT_WIDTH];
        let mut last = None;
        for (x, l) in left.iter_mut().enumerate() {
            if bit(valid, base + x) {
                last = Some(x as u8);
            }
            *l = last;
        }
        last = None;
        for (x, r) in right.iter_mut().enumerate().rev() {
            if bit(valid, base + x) {
                last = Some(x as u8);
            }
            *r = last;
        }
        *ok = last.is_some();
        if !*ok {
            continue;
        }
        for x in 0..INPUT_WIDTH {
            if bit(valid, base + x) {
                continue;
            }
            let pick = |i: Option<&Option<u8>>| {
                let j = (*i?)? as usize;
                Some((j.abs_diff(x), *row.get(j)?))
            };
            if let Some(v) = nearest(pick(left.get(x)), pick(right.get(x))) {
                if let Some(slot) = row.get_mut(x) {
                    *slot = v;
                }
            }
        }
    }
    for y in 0..INPUT_HEIGHT {
        if row_ok.get(y).copied().unwrap_or(true) {
            continue;
        }
        let above = (0..y)
            .rev()
            .find(|&r| row_ok.get(r).copied().unwrap_or(false));
        let below = (y + 1..INPUT_HEIGHT).find(|&r| row_ok.get(r).copied().unwrap_or(false));
        for x in 0..INPUT_WIDTH {
            let pick = |r: Option<usize>| {
                let r = r?;
                Some((r.abs_diff(y), *out.get(r * INPUT_WIDTH + x)?))
            };
            if let Some(v) = nearest(pick(above), pick(below)) {
                if let Some(slot) = out.get_mut(y * INPUT_WIDTH + x) {
                    *slot = v;
                }
            }
        }
    }
}

// The private driver of both sample types; the public entry points take few arguments. Out of
// line: its masks and row tables live in its own stack frame, not beside the network's.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn run<T: Sample>(
    frame: &DepthFrame<'_>,
    reproj: &Reprojection,
    config: &PreprocessConfig,
    lut: Option<&DepthLut>,
    fast: bool,
    out: &mut [T],
    convert: impl Fn(f32) -> T,
    mut on_fill: impl FnMut(),
) -> Result<DepthStats, PreprocessError> {
    check_call(config, out.len())?;
    let step = frame_geometry(frame, reproj)?;
    let units = reproj.camera().units_per_metre;
    let min_raw = mono16_min_valid(config.min_valid_depth, units);
    // `valid` is the set of pixels with a value (measured or filled).
    let mut valid = [0u32; MASK_WORDS];
    let mut invalid = 0u32;
    let mut out_of_view_pixels = 0u32;
    let mut cols = [Span::default(); INPUT_WIDTH];
    let mut cols_of: Option<usize> = None;
    // The nearest camera column of every network column (out of view: past any row).
    let mut columns = [u16::MAX; INPUT_WIDTH];
    let mut cols_out_of_view = 0u32;
    let mut sampled = [Sampled::None; INPUT_WIDTH];
    let empty = convert(config.empty_fill);
    // One loop per row for the common case (nearest, `16UC1`, the conversion table); the
    // general path below is its reference (`fast_rows: false` in the tests).
    let fast_rows = fast
        && T::TABLE
        && lut.is_some()
        && min_raw > 0
        && config.resample == Resample::Nearest
        && frame.encoding == DepthEncoding::Mono16Mm;
    // The same for `32FC1` frames (any sample type): nearest samples straight to the output.
    let fast_float =
        fast && config.resample == Resample::Nearest && frame.encoding == DepthEncoding::Float32M;
    let normalise = |d: f32| convert(d.min(config.max_depth) / config.max_depth);
    let valid_m = |m: f32| m.is_finite() && m >= config.min_valid_depth;
    for (v, row) in out.chunks_exact_mut(INPUT_WIDTH).enumerate() {
        if !cols_of.is_some_and(|r| reproj.same_columns(r, v)) {
            reproj.column_spans(v, &mut cols);
            cols_of = Some(v);
            for (x, c) in columns.iter_mut().zip(&cols) {
                *x = if c.in_view() { c.nearest } else { u16::MAX };
            }
            cols_out_of_view = cols.iter().filter(|c| !c.in_view()).count() as u32;
        }
        let span = reproj.row(v).unwrap_or_default();
        let scale = reproj.depth_scale(v);
        let lut = lut.filter(|_| scale.is_none());
        if let (Some(l), true, true) = (lut, fast_rows, span.in_view()) {
            // The common case as one loop: nearest 16UC1 samples straight to int8, 32 pixels
            // (one mask word) at a time.
            let (line, _) = frame_row(frame, step, span.nearest).as_chunks::<2>();
            let words = valid
                .get_mut(v * ROW_WORDS..(v + 1) * ROW_WORDS)
                .unwrap_or(&mut []);
            for ((mask, px), at) in words
                .iter_mut()
                .zip(row.chunks_exact_mut(32))
                .zip(columns.chunks_exact(32))
            {
                let word = match T::as_i8(px) {
                    Some(px) if frame.big_endian => {
                        nearest_word(line, at, px, min_raw, l, u16::from_be_bytes)
                    }
                    Some(px) => nearest_word(line, at, px, min_raw, l, u16::from_le_bytes),
                    None => 0,
                };
                *mask = word;
                invalid += 32 - word.count_ones();
            }
            out_of_view_pixels += cols_out_of_view;
            continue;
        }
        if fast_float && span.in_view() {
            // As `sample_row` and the conversion below for a `32FC1` row, 32 pixels (one mask
            // word) at a time.
            let line = frame_row(frame, step, span.nearest);
            let words = valid
                .get_mut(v * ROW_WORDS..(v + 1) * ROW_WORDS)
                .unwrap_or(&mut []);
            for ((mask, px), at) in words
                .iter_mut()
                .zip(row.chunks_exact_mut(32))
                .zip(columns.chunks_exact(32))
            {
                let mut word = 0u32;
                for (b, (slot, &c)) in px.iter_mut().zip(at).enumerate() {
                    let m = (c != u16::MAX)
                        .then(|| float32_at(line, usize::from(c), frame.big_endian))
                        .flatten()
                        .filter(|&m| valid_m(m));
                    match m {
                        Some(m) => {
                            *slot = normalise(scale.map_or(m, |k| m * k));
                            word |= 1 << b;
                        }
                        None => *slot = empty,
                    }
                }
                *mask = word;
                invalid += 32 - word.count_ones();
            }
            out_of_view_pixels += cols_out_of_view;
            continue;
        }
        out_of_view_pixels += sample_row(frame, step, config, min_raw, span, &cols, &mut sampled);
        let mut word = 0u32;
        for (u, (slot, s)) in row.iter_mut().zip(&sampled).enumerate() {
            let value = match (*s, lut) {
                (Sampled::None, _) => None,
                (Sampled::Raw(raw), l) => l.and_then(|l| T::from_lut(l, raw)).or_else(|| {
                    let m = mono16_metres(raw, units);
                    Some(normalise(scale.map_or(m, |k| m * k)))
                }),
                (Sampled::Metres(m), _) => Some(normalise(scale.map_or(m, |k| m * k))),
            };
            let i = v * INPUT_WIDTH + u;
            match value {
                Some(x) => {
                    *slot = x;
                    word |= 1 << (i % 32);
                }
                None => {
                    *slot = empty;
                    invalid += 1;
                }
            }
            if i % 32 == 31 {
                if let Some(w) = valid.get_mut(i / 32) {
                    *w = word;
                }
                word = 0;
            }
        }
    }
    on_fill();
    if invalid == INPUT_PIXELS as u32 {
        // Nothing to fill from (the one-loop rows leave holes unspecified).
        out.fill(empty);
    }
    let mut passes = 0u16;
    let mut remaining = invalid;
    if invalid > 0 && invalid < INPUT_PIXELS as u32 {
        let cap = config.max_fill_passes.min(MAX_PASSES);
        let mut changed = ChangedRows::all();
        while remaining > 0 && passes < cap {
            passes += 1;
            let filled = if fast {
                fill_pass(out, &mut valid, &mut changed)
            } else {
                fill_pass_reference(out, &mut valid)
            };
            remaining -= filled.min(remaining);
        }
    }
    let mut scan_filled_pixels = 0;
    if remaining > 0 && invalid < INPUT_PIXELS as u32 {
        scan_fill(out, &valid);
        scan_filled_pixels = remaining;
    }
    let invalid_fraction = invalid as f32 / INPUT_PIXELS as f32;
    Ok(DepthStats {
        invalid_pixels: invalid,
        out_of_view_pixels,
        invalid_fraction,
        degraded: invalid_fraction > config.degraded_fraction,
        fill_passes: passes,
        scan_filled_pixels,
    })
}

/// A camera's reprojection, the preprocessing parameters and the model's input quantization,
/// checked once, with the conversion table of `16UC1` frames ([`DepthLut`]): what a
/// [`crate::planner::Planner`] keeps to preprocess every frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Preprocessor {
    reprojection: Reprojection,
    config: PreprocessConfig,
    quant: QuantParams,
    lut: Option<DepthLut>,
    /// The one-loop row of the common case (off: every row takes the general path, the
    /// reference the tests compare it with).
    fast: bool,
}

impl Preprocessor {
    /// Checks `config` and `quant` and builds the conversion table.
    #[inline(never)]
    pub fn new(
        reprojection: Reprojection,
        config: PreprocessConfig,
        quant: QuantParams,
    ) -> Result<Self, PreprocessError> {
        check_quant(quant)?;
        config.validate()?;
        Ok(Preprocessor {
            lut: DepthLut::new(reprojection.camera().units_per_metre, &config, quant),
            reprojection,
            config,
            quant,
            fast: true,
        })
    }

    /// The same, every row through the general sampling path (the reference of the one-loop
    /// row; for tests).
    pub fn reference(self) -> Self {
        Preprocessor {
            fast: false,
            ..self
        }
    }

    /// The same parameters for another camera (the table is kept when the depth unit is the
    /// same).
    #[inline(never)]
    pub fn with_reprojection(self, reprojection: Reprojection) -> Self {
        if reprojection.camera().units_per_metre == self.reprojection.camera().units_per_metre {
            Preprocessor {
                reprojection,
                ..self
            }
        } else {
            Preprocessor {
                lut: DepthLut::new(
                    reprojection.camera().units_per_metre,
                    &self.config,
                    self.quant,
                ),
                reprojection,
                ..self
            }
        }
    }

    /// The camera's reprojection.
    pub fn reprojection(&self) -> &Reprojection {
        &self.reprojection
    }

    /// The parameters.
    pub fn config(&self) -> &PreprocessConfig {
        &self.config
    }

    /// Preprocesses `frame` into the quantized network input `out` (96 x 160, row-major).
    pub fn run(
        &self,
        frame: &DepthFrame<'_>,
        out: &mut [i8],
    ) -> Result<DepthStats, PreprocessError> {
        self.run_staged(frame, out, || {})
    }

    /// [`Preprocessor::run`], calling `on_fill` when sampling is done and hole filling starts
    /// (not on errors).
    pub fn run_staged(
        &self,
        frame: &DepthFrame<'_>,
        out: &mut [i8],
        on_fill: impl FnMut(),
    ) -> Result<DepthStats, PreprocessError> {
        let (scale, zp) = (self.quant.scale, self.quant.zero_point);
        run(
            frame,
            &self.reprojection,
            &self.config,
            self.lut.as_ref(),
            self.fast,
            out,
            |d| quantize_value(d, scale, zp),
            on_fill,
        )
    }
}

/// The reprojection [`preprocess`] uses for a frame without a camera.
fn upstream_reprojection(frame: &DepthFrame<'_>) -> Result<Reprojection, PreprocessError> {
    Reprojection::upstream_resize(frame.width, frame.height).ok_or(
        PreprocessError::UnsupportedSize {
            width: frame.width,
            height: frame.height,
        },
    )
}

fn check_quant(quant: QuantParams) -> Result<(), PreprocessError> {
    if quant.scale.is_finite() && quant.scale > 0.0 {
        Ok(())
    } else {
        Err(PreprocessError::BadConfig)
    }
}

/// Preprocesses `frame`, taken by the camera of `reproj`, into the quantized network input
/// `out` (96 x 160, row-major) with the model's depth quantization (`Model::depth_quant`).
/// See the module documentation. Builds the [`Preprocessor`] per call; keep one to
/// preprocess many frames.
pub fn preprocess_with(
    frame: &DepthFrame<'_>,
    reproj: &Reprojection,
    config: &PreprocessConfig,
    quant: QuantParams,
    out: &mut [i8],
) -> Result<DepthStats, PreprocessError> {
    Preprocessor::new(*reproj, *config, quant)?.run(frame, out)
}

/// [`preprocess_with`] into normalised depth in `[0, 1]` (96 x 160, row-major), for the float
/// reference: the same sampling, validity and hole filling, in `f32`.
pub fn preprocess_with_f32(
    frame: &DepthFrame<'_>,
    reproj: &Reprojection,
    config: &PreprocessConfig,
    out: &mut [f32],
) -> Result<DepthStats, PreprocessError> {
    run(frame, reproj, config, None, false, out, |d| d, || {})
}

/// [`preprocess_with`] for a frame without a camera: one of [`SUPPORTED_SIZES`], resized as
/// upstream does ([`crate::camera::Camera::upstream_resize`]; the tables are built per call).
pub fn preprocess(
    frame: &DepthFrame<'_>,
    config: &PreprocessConfig,
    quant: QuantParams,
    out: &mut [i8],
) -> Result<DepthStats, PreprocessError> {
    check_quant(quant)?;
    check_call(config, out.len())?;
    preprocess_with(frame, &upstream_reprojection(frame)?, config, quant, out)
}

/// [`preprocess_with_f32`] for a frame without a camera (see [`preprocess`]).
pub fn preprocess_f32(
    frame: &DepthFrame<'_>,
    config: &PreprocessConfig,
    out: &mut [f32],
) -> Result<DepthStats, PreprocessError> {
    check_call(config, out.len())?;
    preprocess_with_f32(frame, &upstream_reprojection(frame)?, config, out)
}

/// The checks that come before the frame's: configuration, then the output's length.
fn check_call(config: &PreprocessConfig, out_len: usize) -> Result<(), PreprocessError> {
    config.validate()?;
    if out_len != INPUT_PIXELS {
        return Err(PreprocessError::OutputLength { found: out_len });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec;
    use std::vec::Vec;

    const Q: QuantParams = QuantParams {
        scale: 1.0 / 255.0,
        zero_point: -128,
    };

    fn mono16(w: usize, h: usize, f: impl Fn(usize, usize) -> u16, be: bool) -> Vec<u8> {
        let mut v = Vec::with_capacity(w * h * 2);
        for y in 0..h {
            for x in 0..w {
                let d = f(x, y);
                v.extend_from_slice(&if be { d.to_be_bytes() } else { d.to_le_bytes() });
            }
        }
        v
    }

    fn frame(w: u16, h: u16, enc: DepthEncoding, data: &[u8]) -> DepthFrame<'_> {
        DepthFrame {
            width: w,
            height: h,
            encoding: enc,
            step: 0,
            big_endian: false,
            data,
        }
    }

    #[test]
    fn mono16_millimetres_divide_like_upstream() {
        // Every u16 value through the reader: bit-equal to upstream's `mm / 1000.0`.
        let w = 256usize;
        let data = mono16(w, 256, |x, y| (y * w + x) as u16, false);
        let f = frame(w as u16, 256, DepthEncoding::Mono16Mm, &data);
        let mut ulp_off = 0;
        for mm in 0..=u16::MAX as usize {
            let row = frame_row(&f, w * 2, (mm / w) as u16);
            let got = mono16_metres(mono16_at(row, mm % w, false).unwrap(), 1000.0);
            assert_eq!(got.to_bits(), (mm as f32 / 1000.0).to_bits(), "{mm}");
            ulp_off += usize::from(got.to_bits() != (mm as f32 * 0.001).to_bits());
        }
        assert!(
            ulp_off > 10_000,
            "the multiply would differ often: {ulp_off}"
        );
    }

    #[test]
    fn nearest_index_mapping_matches_opencv() {
        // Each pixel's value encodes its source coordinates.
        for &(w, h) in &SUPPORTED_SIZES {
            let (w, h) = (w as usize, h as usize);
            let mut data = Vec::new();
            for y in 0..h {
                for x in 0..w {
                    data.extend_from_slice(&((y * 1000 + x) as f32 * 1e-3 + 0.05).to_le_bytes());
                }
            }
            let cfg = PreprocessConfig {
                max_depth: 1000.0,
                ..PreprocessConfig::UPSTREAM
            };
            let mut out = vec![0f32; INPUT_PIXELS];
            let f = frame(w as u16, h as u16, DepthEncoding::Float32M, &data);
            let st = preprocess_f32(&f, &cfg, &mut out).unwrap();
            assert_eq!(st.invalid_pixels, 0);
            for dy in [0, 1, 47, 95] {
                for dx in [0, 1, 80, 159] {
                    let (sx, sy) = (dx * w / 160, dy * h / 96);
                    let want = ((sy * 1000 + sx) as f32 * 1e-3 + 0.05) / 1000.0;
                    assert_eq!(out[dy * 160 + dx], want, "{w}x{h} ({dx},{dy})");
                }
            }
        }
    }

    #[test]
    fn clip_normalise_quantize() {
        let data = mono16(
            160,
            96,
            |x, _| [0, 30, 40, 10_000, 20_000, 65_535][x % 6],
            false,
        );
        let mut out = vec![0i8; INPUT_PIXELS];
        let f = frame(160, 96, DepthEncoding::Mono16Mm, &data);
        let st = preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut out).unwrap();
        // 0 mm and 30 mm are invalid (< 0.04 m): two of six columns.
        let invalid_cols = (0..160).filter(|x| x % 6 < 2).count();
        assert_eq!(st.invalid_pixels as usize, invalid_cols * 96);
        assert_eq!(out[2], quantize_value(0.002, Q.scale, Q.zero_point));
        assert_eq!(out[3], quantize_value(0.5, Q.scale, Q.zero_point)); // 10 m
        assert_eq!(out[4], 127);
        assert_eq!(out[5], 127); // clipped at 20 m
        assert!(!st.degraded);
    }

    #[test]
    fn float_invalid_values_and_big_endian() {
        let vals = [f32::NAN, f32::INFINITY, -1.0, 0.01, 5.0, f32::NEG_INFINITY];
        let mut data = Vec::new();
        for _y in 0..90 {
            for x in 0..160 {
                data.extend_from_slice(&vals[x % 6].to_be_bytes());
            }
        }
        let mut f = frame(160, 90, DepthEncoding::Float32M, &data);
        f.big_endian = true;
        let mut out = vec![0f32; INPUT_PIXELS];
        let st = preprocess_f32(&f, &PreprocessConfig::UPSTREAM, &mut out).unwrap();
        let valid_cols = (0..160).filter(|x| x % 6 == 4).count();
        assert_eq!(st.invalid_pixels as usize, (160 - valid_cols) * 96);
        assert!(st.degraded);
        // Every hole is filled from the 5 m columns.
        assert!(out.iter().all(|&v| v == 0.25), "{:?}", &out[..12]);
    }

    #[test]
    fn hole_filling_is_local_and_deterministic() {
        // Left half 2 m, right half 10 m, a hole of 10x10 in the middle of each half.
        let data = mono16(
            160,
            96,
            |x, y| {
                let hole =
                    (40..50).contains(&y) && ((30..40).contains(&x) || (110..120).contains(&x));
                if hole {
                    0
                } else if x < 80 {
                    2000
                } else {
                    10_000
                }
            },
            true,
        );
        let mut f = frame(160, 96, DepthEncoding::Mono16Mm, &data);
        f.big_endian = true;
        let mut a = vec![0i8; INPUT_PIXELS];
        let st = preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut a).unwrap();
        assert_eq!(st.invalid_pixels, 200);
        assert_eq!(st.fill_passes, 5);
        assert_eq!(st.scan_filled_pixels, 0);
        // With a pass cap of 2 the 6x6 cores of the 10x10 holes are closed by the scan fill.
        let capped = PreprocessConfig {
            max_fill_passes: 2,
            ..PreprocessConfig::UPSTREAM
        };
        let mut c = vec![0i8; INPUT_PIXELS];
        let st2 = preprocess(&f, &capped, Q, &mut c).unwrap();
        assert_eq!((st2.fill_passes, st2.scan_filled_pixels), (2, 2 * 36));
        assert_eq!(c, a);
        let near = quantize_value(0.1, Q.scale, Q.zero_point);
        let far = quantize_value(0.5, Q.scale, Q.zero_point);
        assert!(a[..INPUT_PIXELS]
            .chunks(160)
            .all(|r| r[..80].iter().all(|&v| v == near)));
        assert!(a.chunks(160).all(|r| r[80..].iter().all(|&v| v == far)));
    }

    #[test]
    fn scan_fill_closes_large_regions_nearest_first() {
        // Only column 10 (2 m) and column 150 (10 m) of rows 20..30 are valid.
        let data = mono16(
            160,
            96,
            |x, y| match (x, (20..30).contains(&y)) {
                (10, true) => 2000,
                (150, true) => 10_000,
                _ => 0,
            },
            false,
        );
        let f = frame(160, 96, DepthEncoding::Mono16Mm, &data);
        let mut out = vec![0f32; INPUT_PIXELS];
        let cfg = PreprocessConfig {
            max_fill_passes: 0,
            ..PreprocessConfig::UPSTREAM
        };
        let st = preprocess_f32(&f, &cfg, &mut out).unwrap();
        assert_eq!(st.scan_filled_pixels as usize, INPUT_PIXELS - 20);
        for y in [0, 25, 95] {
            let row = &out[y * 160..(y + 1) * 160];
            assert_eq!(row[0], 0.1);
            assert_eq!(row[79], 0.1); // 69 from column 10, 71 from column 150
            assert_eq!(row[80], 0.3); // tie: 70 and 70 -> mean
            assert_eq!(row[81], 0.5);
            assert_eq!(row[159], 0.5);
        }
        // The default pass count fills the same frame without panicking and within bounds.
        let st = preprocess_f32(&f, &PreprocessConfig::UPSTREAM, &mut out).unwrap();
        assert_eq!(st.fill_passes, 16);
        assert!(out.iter().all(|&v| (0.1..=0.5).contains(&v)));
    }

    #[test]
    fn stride_and_errors() {
        // Padded rows (step 400 > 320).
        let mut data = vec![0xEEu8; 400 * 95 + 320];
        for y in 0..96 {
            for x in 0..160 {
                data[y * 400 + x * 2..y * 400 + x * 2 + 2].copy_from_slice(&5000u16.to_le_bytes());
            }
        }
        let mut f = frame(160, 96, DepthEncoding::Mono16Mm, &data);
        f.step = 400;
        let mut out = vec![0i8; INPUT_PIXELS];
        let st = preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut out).unwrap();
        assert_eq!(st.invalid_pixels, 0);
        assert!(out
            .iter()
            .all(|&v| v == quantize_value(0.25, Q.scale, Q.zero_point)));

        f.step = 300;
        assert_eq!(
            preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut out),
            Err(PreprocessError::StrideTooSmall {
                step: 300,
                min: 320
            })
        );
        f.step = 400;
        f.data = &data[..data.len() - 1];
        assert!(matches!(
            preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut out),
            Err(PreprocessError::DataTooShort { .. })
        ));
        f.data = &data;
        f.width = 320;
        f.height = 240;
        assert_eq!(
            preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut out),
            Err(PreprocessError::UnsupportedSize {
                width: 320,
                height: 240
            })
        );
        f.width = 160;
        f.height = 96;
        assert_eq!(
            preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut out[1..]),
            Err(PreprocessError::OutputLength {
                found: INPUT_PIXELS - 1
            })
        );
        let bad = PreprocessConfig {
            max_depth: f32::NAN,
            ..PreprocessConfig::UPSTREAM
        };
        assert_eq!(
            preprocess(&f, &bad, Q, &mut out),
            Err(PreprocessError::BadConfig)
        );
    }

    #[test]
    fn empty_frame_is_degraded_and_conservative() {
        let data = vec![0u8; 640 * 480 * 2];
        let f = frame(640, 480, DepthEncoding::Mono16Mm, &data);
        let mut out = vec![0i8; INPUT_PIXELS];
        let st = preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut out).unwrap();
        assert_eq!(st.invalid_pixels as usize, INPUT_PIXELS);
        assert_eq!(st.invalid_fraction, 1.0);
        assert_eq!(st.scan_filled_pixels, 0);
        assert!(st.degraded);
        assert!(out.iter().all(|&v| v == -128));
    }

    #[test]
    fn random_frames_never_panic() {
        let mut rng = fastrand::Rng::with_seed(99);
        let mut out = vec![0i8; INPUT_PIXELS];
        for _ in 0..40 {
            let (w, h) = SUPPORTED_SIZES[rng.usize(0..4)];
            let enc = if rng.bool() {
                DepthEncoding::Mono16Mm
            } else {
                DepthEncoding::Float32M
            };
            let n = w as usize * h as usize * enc.bytes_per_pixel();
            let data: Vec<u8> = (0..n).map(|_| rng.u8(..)).collect();
            let mut f = frame(w, h, enc, &data);
            f.big_endian = rng.bool();
            let st = preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut out).unwrap();
            assert!(st.invalid_fraction >= 0.0 && st.invalid_fraction <= 1.0);
            // Truncated data is an error, not a panic.
            f.data = &data[..rng.usize(0..n)];
            assert!(preprocess(&f, &PreprocessConfig::UPSTREAM, Q, &mut out).is_err());
        }
    }

    use crate::camera::{Camera, Intrinsics, Reprojection, NETWORK_CAMERA};

    /// Common depth-camera profiles: (name, camera). Intrinsics from the datasheet fields of
    /// view (D435/D455: 87 x 58 deg; L515: 70 x 55 deg, 0.25 mm units), principal points a
    /// little off centre as on calibrated units.
    fn profiles() -> Vec<(&'static str, Camera)> {
        let cam = |w: u16, h: u16, hfov_deg: f32, dx: f32, dy: f32, units: f32| {
            let fx = f32::from(w) / 2.0 / libm::tanf(hfov_deg.to_radians() / 2.0);
            Camera {
                units_per_metre: units,
                ..Camera::new(
                    w,
                    h,
                    Intrinsics {
                        fx,
                        fy: fx,
                        cx: (f32::from(w) - 1.0) / 2.0 + dx,
                        cy: (f32::from(h) - 1.0) / 2.0 + dy,
                    },
                )
            }
        };
        vec![
            ("d435-848x480", cam(848, 480, 87.0, 2.1, -1.3, 1000.0)),
            ("d435-424x240", cam(424, 240, 87.0, 1.0, -0.6, 1000.0)),
            ("d435-640x360", cam(640, 360, 87.0, -1.5, 0.8, 1000.0)),
            ("d455-1280x720", cam(1280, 720, 87.0, 3.2, 2.0, 1000.0)),
            ("l515-640x480", cam(640, 480, 70.0, 0.7, 1.1, 4000.0)),
            ("tof-64x48", cam(64, 48, 90.0, 0.0, 0.0, 1000.0)),
            ("wide-1920x1080", cam(1920, 1080, 100.0, 0.0, 0.0, 1000.0)),
        ]
    }

    /// Body-frame ray of camera pixel `(x, y)` with unit forward component *in the camera*.
    fn camera_ray(cam: &Camera, x: f32, y: f32) -> [f32; 3] {
        let k = cam.intrinsics;
        let (a, b) = ((k.cx - x) / k.fx, (k.cy - y) / k.fy);
        let (s, c) = (libm::sinf(cam.pitch), libm::cosf(cam.pitch));
        // forward = (c, 0, -s), up = (s, 0, c) in body FLU.
        [c + b * s, a, -s + b * c]
    }

    /// A slanted wall `x = 4 + 0.3 y` (body FLU): distance along `ray` scaled so that it is
    /// the depth along the ray's own forward axis.
    fn wall(ray: [f32; 3]) -> f32 {
        4.0 / (ray[0] - 0.3 * ray[1])
    }

    /// A `16UC1` frame of `scene` (camera depth of each pixel) for `cam`.
    fn render(cam: &Camera, scene: impl Fn(usize, usize) -> f32) -> Vec<u8> {
        let (w, h) = (cam.width as usize, cam.height as usize);
        mono16(
            w,
            h,
            |x, y| libm::roundf(scene(x, y) * cam.units_per_metre).clamp(0.0, 65535.0) as u16,
            false,
        )
    }

    #[test]
    fn the_conversion_table_equals_the_float_conversion_for_every_value() {
        let configs = [
            (1000.0, PreprocessConfig::UPSTREAM, Q),
            (4000.0, PreprocessConfig::UPSTREAM, Q),
            (
                1000.0,
                PreprocessConfig {
                    max_depth: 7.5,
                    min_valid_depth: 0.3,
                    ..PreprocessConfig::UPSTREAM
                },
                QuantParams {
                    scale: 0.0061,
                    zero_point: -100,
                },
            ),
            (10.0, PreprocessConfig::UPSTREAM, Q),
            (1.0, PreprocessConfig::UPSTREAM, Q),
            // No step at all, and a single one: the widest buckets.
            (
                1000.0,
                PreprocessConfig::UPSTREAM,
                QuantParams {
                    scale: 10.0,
                    zero_point: 3,
                },
            ),
            (
                1000.0,
                PreprocessConfig::UPSTREAM,
                QuantParams {
                    scale: 0.9,
                    zero_point: 0,
                },
            ),
        ];
        for (units, cfg, quant) in configs {
            let lut = DepthLut::new(units, &cfg, quant).unwrap();
            let min_raw = mono16_min_valid(cfg.min_valid_depth, units);
            for raw in min_raw..=u32::from(u16::MAX) {
                let raw = raw as u16;
                let m = mono16_metres(raw, units);
                let want = quantize_value(
                    m.min(cfg.max_depth) / cfg.max_depth,
                    quant.scale,
                    quant.zero_point,
                );
                assert_eq!(lut.convert(raw), want, "units {units} raw {raw}");
            }
            // The boundary of validity is the float comparison's.
            assert!(
                min_raw == 0 || mono16_metres((min_raw - 1) as u16, units) < cfg.min_valid_depth
            );
            assert!(mono16_metres(min_raw.min(65535) as u16, units) >= cfg.min_valid_depth);
        }
    }

    #[test]
    fn a_plane_comes_out_at_its_distance_through_every_camera() {
        for (name, base) in profiles() {
            for pitch in [0.0f32, 0.15, -0.1] {
                let cam = Camera { pitch, ..base };
                let r = Reprojection::new(&cam).unwrap();
                let data = render(&cam, |x, y| wall(camera_ray(&cam, x as f32, y as f32)));
                let f = frame(cam.width, cam.height, DepthEncoding::Mono16Mm, &data);
                let cfg = PreprocessConfig::UPSTREAM;
                let mut out = vec![0f32; INPUT_PIXELS];
                let st = preprocess_with_f32(&f, &r, &cfg, &mut out).unwrap();
                assert_eq!(st.invalid_pixels, st.out_of_view_pixels, "{name}");
                let mut cols = [Span::default(); INPUT_WIDTH];
                let mut checked = 0;
                for v in 0..INPUT_HEIGHT {
                    let row = r.row(v).unwrap();
                    r.column_spans(v, &mut cols);
                    for (u, c) in cols.iter().enumerate() {
                        if !(row.in_view() && c.in_view()) {
                            continue;
                        }
                        // The network's own ray: its depth is along body +x.
                        let n = NETWORK_CAMERA;
                        let ray = [1.0, (n.cx - u as f32) / n.fx, (n.cy - v as f32) / n.fy];
                        let want = wall(ray);
                        let got = out[v * INPUT_WIDTH + u] * 20.0;
                        // One camera pixel of the wall's slope (d depth / d a = 0.3 d^2 / 4,
                        // one pixel is 1 / fx in a; the nearest pixel is half a pixel away in
                        // each axis), one row of the pitch's depth scale (taken at the network
                        // ray), the depth unit's rounding, f32 noise.
                        let tol = want * want * 0.3 / (4.0 * cam.intrinsics.fx)
                            + want * libm::sinf(pitch.abs()) / cam.intrinsics.fy
                            + 0.5 / cam.units_per_metre
                            + 1e-4;
                        assert!(
                            (got - want).abs() <= tol,
                            "{name} pitch {pitch} ({u},{v}): {got} vs {want} (tol {tol})"
                        );
                        checked += 1;
                    }
                }
                assert!(checked as u32 + st.out_of_view_pixels == INPUT_PIXELS as u32);
                assert!(checked > INPUT_PIXELS / 2, "{name}: {checked}");
            }
        }
    }

    /// The i8 mean of 1 to 4 samples rounds half up (`floor(sum / n + 1/2)`, in exact rational
    /// arithmetic) for every sum they can have.
    #[test]
    fn the_i8_mean_rounds_half_up() {
        for n in 1..=4usize {
            let k = n as i32;
            for sum in -128 * k..=127 * k {
                let want = (f64::from(sum) / f64::from(k) + 0.5)
                    .floor()
                    .clamp(-128.0, 127.0) as i8;
                assert_eq!(<i8 as Sample>::mean_of(sum, n), want, "sum {sum} n {n}");
            }
        }
    }

    #[test]
    fn the_one_loop_row_equals_the_general_path() {
        let mut rng = fastrand::Rng::with_seed(11);
        let mut cams: Vec<Camera> = profiles().into_iter().map(|p| p.1).collect();
        cams.extend(
            SUPPORTED_SIZES
                .iter()
                .map(|&(w, h)| Camera::upstream_resize(w, h).unwrap()),
        );
        for (i, cam) in cams.iter().enumerate() {
            let r = Reprojection::new(cam).unwrap();
            let n = cam.width as usize * cam.height as usize;
            for be in [false, true] {
                // Depths with holes (0) and too-near values, in either byte order.
                let data: Vec<u8> = (0..n)
                    .flat_map(|_| {
                        let v = match rng.u8(0..10) {
                            0 => 0,
                            1 => rng.u16(1..40),
                            _ => rng.u16(40..30_000),
                        };
                        if be {
                            v.to_be_bytes()
                        } else {
                            v.to_le_bytes()
                        }
                    })
                    .collect();
                let mut f = frame(cam.width, cam.height, DepthEncoding::Mono16Mm, &data);
                f.big_endian = be;
                let cfg = PreprocessConfig::UPSTREAM;
                let fast = Preprocessor::new(r, cfg, Q).unwrap();
                // The one-loop row against the general path, statistics and every byte.
                let same_i8 = |f: &DepthFrame<'_>, what: &str| {
                    let (mut a, mut b) = (vec![0i8; INPUT_PIXELS], vec![0i8; INPUT_PIXELS]);
                    let sa = fast.run(f, &mut a).unwrap();
                    let sb = fast.reference().run(f, &mut b).unwrap();
                    assert_eq!((sa, a), (sb, b), "{what} camera {i} be {be}");
                };
                same_i8(&f, "16UC1");
                // `32FC1`: holes (0, NaN, infinities), too-near and far values, both sample
                // types.
                let data: Vec<u8> = (0..n)
                    .flat_map(|_| {
                        let m = match rng.u8(0..12) {
                            0 => 0.0,
                            1 => f32::NAN,
                            2 => [f32::INFINITY, f32::NEG_INFINITY][rng.usize(0..2)],
                            3 => rng.f32() * 0.3,
                            4 => 15.0 + rng.f32() * 20.0,
                            _ => 0.2 + rng.f32() * 15.0,
                        };
                        if be {
                            m.to_be_bytes()
                        } else {
                            m.to_le_bytes()
                        }
                    })
                    .collect();
                let mut f = frame(cam.width, cam.height, DepthEncoding::Float32M, &data);
                f.big_endian = be;
                same_i8(&f, "32FC1");
                let (mut fa, mut fb) = (vec![0f32; INPUT_PIXELS], vec![0f32; INPUT_PIXELS]);
                let sa = run(&f, &r, &cfg, None, true, &mut fa, |d| d, || {}).unwrap();
                let sb = run(&f, &r, &cfg, None, false, &mut fb, |d| d, || {}).unwrap();
                assert_eq!(sa, sb, "32FC1 f32 camera {i} be {be}");
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fa), bits(&fb), "32FC1 f32 camera {i} be {be}");
            }
        }
    }

    /// Random masks from sparse holes to one large hole and almost none valid, in both sample
    /// types: the word-at-a-time pass equals the per-pixel reference, pass after pass until
    /// every hole is filled.
    #[test]
    fn the_row_fill_pass_equals_the_reference() {
        fn check<T: Sample + PartialEq + core::fmt::Debug>(
            rng: &mut fastrand::Rng,
            value: impl Fn(&mut fastrand::Rng) -> T,
        ) {
            for case in 0..60 {
                let mut valid = [0u32; MASK_WORDS];
                let p_valid = [0.9, 0.5, 0.1, 0.01][case % 4];
                let (y0, x0) = (rng.usize(0..INPUT_HEIGHT), rng.usize(0..INPUT_WIDTH));
                let (h, w) = (rng.usize(0..60), rng.usize(0..120));
                for i in 0..INPUT_PIXELS {
                    let (y, x) = (i / INPUT_WIDTH, i % INPUT_WIDTH);
                    let in_hole = (y0..y0 + h).contains(&y) && (x0..x0 + w).contains(&x);
                    if !in_hole && rng.f32() < p_valid {
                        set_bit(&mut valid, i);
                    }
                }
                let out: Vec<T> = (0..INPUT_PIXELS).map(|_| value(rng)).collect();
                let (mut a, mut b) = (out.clone(), out);
                let (mut va, mut vb) = (valid, valid);
                // Until nothing is left to fill (or nothing can be: no valid pixel at all).
                let mut changed = ChangedRows::all();
                for pass in 0..MAX_PASSES {
                    let fa = fill_pass(&mut a, &mut va, &mut changed);
                    let fb = fill_pass_reference(&mut b, &mut vb);
                    assert_eq!((fa, va), (fb, vb), "case {case} pass {pass}");
                    assert_eq!(a, b, "case {case} pass {pass}");
                    if fb == 0 {
                        break;
                    }
                }
            }
        }
        let mut rng = fastrand::Rng::with_seed(5);
        check(&mut rng, |r| r.i8(..));
        check(&mut rng, |r| r.f32());
    }

    /// The one-loop rows leave holes unspecified: a frame without one valid pixel still comes
    /// out as the configured empty value everywhere, as through the general path.
    #[test]
    fn a_frame_without_valid_pixels_is_empty_through_the_one_loop_rows() {
        let cam = profiles()[0].1;
        let r = Reprojection::new(&cam).unwrap();
        let n = cam.width as usize * cam.height as usize;
        let data: Vec<u8> = (0..n).flat_map(|i| [(i % 3) as u8, 0]).collect(); // 0-2 mm
        let f = frame(cam.width, cam.height, DepthEncoding::Mono16Mm, &data);
        let fast = Preprocessor::new(r, PreprocessConfig::UPSTREAM, Q).unwrap();
        let (mut a, mut b) = (vec![7i8; INPUT_PIXELS], vec![7i8; INPUT_PIXELS]);
        let sa = fast.run(&f, &mut a).unwrap();
        let sb = fast.reference().run(&f, &mut b).unwrap();
        assert_eq!((sa, &a), (sb, &b));
        assert_eq!(sa.invalid_pixels, INPUT_PIXELS as u32);
        let empty = quantize_value(PreprocessConfig::UPSTREAM.empty_fill, Q.scale, Q.zero_point);
        assert!(a.iter().all(|&v| v == empty));
    }

    #[test]
    fn a_thin_pole_survives_downscaling_with_min_depth() {
        let cam = profiles()[0].1; // 848 x 480
        let r = Reprojection::new(&cam).unwrap();
        // Choose a camera column that no network column samples by nearest.
        let mut cols = [Span::default(); INPUT_WIDTH];
        r.column_spans(48, &mut cols);
        let pole = (300..500u16)
            .find(|x| cols.iter().all(|c| c.nearest != *x))
            .unwrap();
        let data = render(&cam, |x, _| if x == usize::from(pole) { 2.0 } else { 12.0 });
        let f = frame(cam.width, cam.height, DepthEncoding::Mono16Mm, &data);
        let u = cols
            .iter()
            .position(|c| (c.lo..c.hi).contains(&pole))
            .unwrap();
        let mut near = vec![0f32; INPUT_PIXELS];
        preprocess_with_f32(&f, &r, &PreprocessConfig::UPSTREAM, &mut near).unwrap();
        assert!(
            near.iter().all(|&d| d == 0.6),
            "nearest never sees the pole"
        );
        let min = PreprocessConfig {
            resample: Resample::MinDepth,
            ..PreprocessConfig::UPSTREAM
        };
        let mut pooled = vec![0f32; INPUT_PIXELS];
        preprocess_with_f32(&f, &r, &min, &mut pooled).unwrap();
        for v in 0..INPUT_HEIGHT {
            if r.row(v).unwrap().hi > r.row(v).unwrap().lo {
                assert_eq!(pooled[v * INPUT_WIDTH + u], 0.1, "row {v}");
            }
        }
        // Every other pixel stays at the wall (hole filling only closes the out-of-view rim).
        let pole_pixels = pooled.iter().filter(|&&d| d == 0.1).count();
        assert!((80..=96).contains(&pole_pixels), "{pole_pixels}");
    }

    #[test]
    fn min_depth_ignores_invalid_samples_and_is_never_farther_than_nearest() {
        let cam = profiles()[4].1; // L515-like, 0.25 mm units
        let r = Reprojection::new(&cam).unwrap();
        let mut rng = fastrand::Rng::with_seed(7);
        let mut data = render(&cam, |x, y| wall(camera_ray(&cam, x as f32, y as f32)));
        // Dropouts (0) and too-near values (1 unit = 0.25 mm) must not win the minimum.
        for px in data.chunks_exact_mut(2) {
            match rng.u8(0..10) {
                0 => px.copy_from_slice(&0u16.to_le_bytes()),
                1 => px.copy_from_slice(&1u16.to_le_bytes()),
                _ => {}
            }
        }
        let f = frame(cam.width, cam.height, DepthEncoding::Mono16Mm, &data);
        let mut near = vec![0f32; INPUT_PIXELS];
        let sn = preprocess_with_f32(&f, &r, &PreprocessConfig::UPSTREAM, &mut near).unwrap();
        let min = PreprocessConfig {
            resample: Resample::MinDepth,
            ..PreprocessConfig::UPSTREAM
        };
        let mut pooled = vec![0f32; INPUT_PIXELS];
        let sp = preprocess_with_f32(&f, &r, &min, &mut pooled).unwrap();
        assert!(sn.invalid_pixels > sp.invalid_pixels);
        assert_eq!(sp.invalid_pixels, sp.out_of_view_pixels);
        // Minimum of the wall over a footprint: within a footprint of the nearest, not below
        // the nearest wall distance of 4 m, never the 0.25 mm junk.
        for (p, n) in pooled.iter().zip(&near) {
            assert!(*p * 20.0 > 3.0, "{p}");
            assert!(*p <= *n + 0.01, "{p} {n}");
        }
        // The same in 32FC1 (metres, NaN dropouts) gives the same minima.
        let mut fdata = Vec::new();
        for px in data.chunks_exact(2) {
            let raw = u16::from_le_bytes([px[0], px[1]]);
            let m = if raw == 0 {
                f32::NAN
            } else {
                raw as f32 / 4000.0
            };
            fdata.extend_from_slice(&m.to_le_bytes());
        }
        let ff = frame(cam.width, cam.height, DepthEncoding::Float32M, &fdata);
        let mut pooled_f = vec![0f32; INPUT_PIXELS];
        preprocess_with_f32(&ff, &r, &min, &mut pooled_f).unwrap();
        assert_eq!(pooled_f, pooled);
    }

    #[test]
    fn camera_frames_of_any_size_plan_and_wrong_sizes_are_refused() {
        let mut rng = fastrand::Rng::with_seed(3);
        let mut out = vec![0i8; INPUT_PIXELS];
        for _ in 0..30 {
            let w = rng.u16(64..=1920);
            let h = rng.u16(48..=1080);
            let fx = f32::from(w) / 2.0 * rng.f32().mul_add(0.6, 0.5);
            let cam = Camera::new(
                w,
                h,
                Intrinsics {
                    fx,
                    fy: fx * rng.f32().mul_add(0.2, 0.9),
                    cx: f32::from(w) / 2.0,
                    cy: f32::from(h) / 2.0,
                },
            );
            let Ok(r) = Reprojection::new(&cam) else {
                continue;
            };
            let data: Vec<u8> = (0..w as usize * h as usize * 2)
                .map(|_| rng.u8(..))
                .collect();
            let f = frame(w, h, DepthEncoding::Mono16Mm, &data);
            for resample in [Resample::Nearest, Resample::MinDepth] {
                let cfg = PreprocessConfig {
                    resample,
                    ..PreprocessConfig::UPSTREAM
                };
                preprocess_with(&f, &r, &cfg, Q, &mut out).unwrap();
            }
            let other = frame(w - 1, h, DepthEncoding::Mono16Mm, &data);
            assert!(matches!(
                preprocess_with(&other, &r, &PreprocessConfig::UPSTREAM, Q, &mut out),
                Err(PreprocessError::FrameSizeMismatch { .. })
            ));
        }
    }
}
