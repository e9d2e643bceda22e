//! Target `preprocess`: raw depth frames of any geometry, encoding, byte order, stride and
//! content through depth preprocessing.
//!
//! Input layout (little-endian; missing bytes read as zero):
//!
//! | bytes | field |
//! |---|---|
//! | 1 | configuration: `0` upstream; `1` raw fields (`4 x f32 + u16`: max depth, min valid depth, degraded fraction, empty fill, fill passes); `2` upstream with degraded fraction and empty fill `b / 255` and fill passes (`u8, u8, u16`) |
//! | 1 | quantization: `0` the network input's (`1/255`, zero point `-128`), else any (`f32` scale, `i8` zero point follow) |
//! | 1 | geometry: `b % 8 < 4` one of the supported sizes (`SUPPORTED_SIZES[b % 8]`); `4, 5` any `width, height` (`2 x u16` follow), both without a camera; `6` a camera from bounded fields (see [`read_camera`]); `7` a camera from raw fields (`2 x u16` size, `6 x f32`: fx, fy, cx, cy, units per metre, pitch), then a resample byte (bit 0: min depth) |
//! | 1 | bit 0: `32FC1` (else `16UC1`); bit 1: big-endian; bit 2: tile the pixel bytes to fill the frame; bit 3: `step` given (`u16` padding after a packed row follows); bit 4: that `u16` is the raw `step` instead |
//! | rest | pixel bytes |
//!
//! Invariants without a camera:
//! - the frame is accepted exactly when its size is supported, its stride covers a row, its
//!   data covers the frame and the configuration and quantization are valid; otherwise the
//!   error is the first of those checks that fails;
//! - an oracle written here from the module documentation (OpenCV nearest index mapping,
//!   decoding, validity, clip and normalise) gives every valid sample and the invalid count;
//!   valid samples of the float path equal it, of the int8 path equal it quantized;
//! - both paths report the same statistics; `degraded` is `invalid_fraction >
//!   degraded_fraction`; fill passes stay within the configured bound; every output lies in
//!   the range of the valid samples and `empty_fill` (float: within `[0, 1]`).
//!
//! Invariants with a camera (`preprocess_with`):
//! - the camera is refused exactly when a field is out of range (the first in the documented
//!   order) or an `f64` model of the geometry written here sees less than half the network's
//!   rows or columns (a count within one pixel of the threshold may go either way);
//! - every table entry lies within `1e-6` px of that model: the nearest pixel within half a
//!   pixel of the mapped centre, footprints the pixels whose centres lie between the mapped
//!   edges; out-of-view pixels are exactly those the tables mark;
//! - every sample equals the oracle's over the tables (the nearest pixel, or the minimum of
//!   the valid pixels of the footprint, times the pitch's depth scale), the statistics count
//!   the invalid and out-of-view pixels, and the output range invariant above holds.
use crate::bytes::{Reader, Writer};
use yopo_core::camera::{
    Axis, Camera, CameraError, CameraField, Intrinsics, Reprojection, Span, MAX_FOCAL, MAX_PITCH,
    MAX_SIZE, MIN_COVERAGE, MIN_SIZE, MIN_UNITS_PER_METRE, NETWORK_CAMERA,
};
use yopo_core::config::{INPUT_HEIGHT, INPUT_WIDTH};
use yopo_core::nn::exec::quantize_value;
use yopo_core::nn::graph::QuantParams;
use yopo_core::preprocess::{
    preprocess, preprocess_f32, preprocess_with, preprocess_with_f32, DepthEncoding, DepthFrame,
    PreprocessConfig, PreprocessError, Resample, INPUT_PIXELS, SUPPORTED_SIZES,
};

/// The largest frame the harness tiles pixel bytes into (bytes).
const MAX_TILED: usize = 4 << 20;

/// An owned raw frame read from fuzz input.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// Pixel encoding.
    pub encoding: DepthEncoding,
    /// Bytes per row (0: packed).
    pub step: usize,
    /// Big-endian pixels.
    pub big_endian: bool,
    /// Pixel bytes.
    pub data: Vec<u8>,
    /// The camera and the resampling to use, if the input names one.
    pub camera: Option<(Camera, Resample)>,
}

impl Frame {
    /// The borrowed frame.
    pub fn view(&self) -> DepthFrame<'_> {
        DepthFrame {
            width: self.width,
            height: self.height,
            encoding: self.encoding,
            step: self.step,
            big_endian: self.big_endian,
            data: &self.data,
        }
    }
}

/// Bytes a frame of this geometry needs, if it fits `usize`.
fn needed(width: u16, height: u16, bpp: usize, step: usize) -> Option<usize> {
    let row = width as usize * bpp;
    let step = if step == 0 { row } else { step };
    step.checked_mul((height as usize).saturating_sub(1))?
        .checked_add(row)
}

/// Reads the frame header and takes the rest of `r` as pixel bytes.
pub fn read_frame(r: &mut Reader<'_>) -> Frame {
    let geometry = r.u8();
    let camera = match geometry % 8 {
        6 => Some(read_camera(r)),
        7 => {
            let (width, height) = (r.u16(), r.u16());
            let [fx, fy, cx, cy, units_per_metre, pitch] = r.f32s();
            Some(Camera {
                width,
                height,
                intrinsics: Intrinsics { fx, fy, cx, cy },
                units_per_metre,
                pitch,
            })
        }
        _ => None,
    };
    let camera = camera.map(|c| {
        let resample = if r.u8() & 1 != 0 {
            Resample::MinDepth
        } else {
            Resample::Nearest
        };
        (c, resample)
    });
    let (width, height) = match (camera, SUPPORTED_SIZES.get(usize::from(geometry % 8))) {
        (Some((c, _)), _) => (c.width, c.height),
        (None, Some(&s)) => s,
        (None, None) => (r.u16(), r.u16()),
    };
    let flags = r.u8();
    let encoding = if flags & 1 != 0 {
        DepthEncoding::Float32M
    } else {
        DepthEncoding::Mono16Mm
    };
    let bpp = encoding.bytes_per_pixel();
    let step = match (flags & 8 != 0, flags & 16 != 0) {
        (false, _) => 0,
        (true, false) => width as usize * bpp + r.u16() as usize,
        (true, true) => r.u16() as usize,
    };
    let mut data = r.rest().to_vec();
    *r = Reader::new(&[]);
    if flags & 4 != 0 && !data.is_empty() {
        if let Some(need) = needed(width, height, bpp, step).filter(|&n| n <= MAX_TILED) {
            // `repeat` copies by doubling, a few `memcpy`s instead of a loop over bytes
            // that coverage instrumentation would trace compare by compare.
            let len = data.len();
            data = data.repeat(need.div_ceil(len));
            data.truncate(need.max(len));
        }
    }
    Frame {
        width,
        height,
        encoding,
        step,
        big_endian: flags & 2 != 0,
        data,
        camera,
    }
}

/// A camera from bounded fields (most of them valid): size `64 + u16 % 1857` x
/// `48 + u16 % 1033`; `fx = width / 2 * (0.4 + u8 / 200)`, `fy = fx * (0.8 + u8 / 640)`;
/// principal point at the centre plus `i8 / 8` px each; units per metre `[1000, 4000, 1,
/// 10000][u8 % 4]`; pitch `i8 / 127 * 0.9` rad (beyond 45 deg is refused).
pub fn read_camera(r: &mut Reader<'_>) -> Camera {
    let width = 64 + r.u16() % 1857;
    let height = 48 + r.u16() % 1033;
    let fx = f32::from(width) / 2.0 * (0.4 + f32::from(r.u8()) / 200.0);
    let fy = fx * (0.8 + f32::from(r.u8()) / 640.0);
    let cx = (f32::from(width) - 1.0) / 2.0 + f32::from(r.u8() as i8) / 8.0;
    let cy = (f32::from(height) - 1.0) / 2.0 + f32::from(r.u8() as i8) / 8.0;
    let units_per_metre = [1000.0, 4000.0, 1.0, 10_000.0][usize::from(r.u8() % 4)];
    let pitch = f32::from(r.u8() as i8) / 127.0 * 0.9;
    Camera {
        width,
        height,
        intrinsics: Intrinsics { fx, fy, cx, cy },
        units_per_metre,
        pitch,
    }
}

/// Writes the fields [`read_camera`] reads that give `width x height` with the given bytes.
pub fn write_camera(w: &mut Writer, width: u16, height: u16, fields: [u8; 6], min_depth: bool) {
    w.u16(width - 64).u16(height - 48);
    for b in fields {
        w.u8(b);
    }
    w.u8(u8::from(min_depth));
}

/// Writes a frame header (supported size index `size`, packed rows) and its pixels.
pub fn write_frame(
    w: &mut Writer,
    size: u8,
    encoding: DepthEncoding,
    big_endian: bool,
    pixels: &[u8],
) {
    let flags = u8::from(encoding == DepthEncoding::Float32M) | (u8::from(big_endian) << 1);
    w.u8(size).u8(flags).raw(pixels);
}

fn read_config(r: &mut Reader<'_>) -> PreprocessConfig {
    let mut c = PreprocessConfig::UPSTREAM;
    match r.u8() % 3 {
        0 => {}
        1 => {
            c.max_depth = r.f32();
            c.min_valid_depth = r.f32();
            c.degraded_fraction = r.f32();
            c.empty_fill = r.f32();
            c.max_fill_passes = r.u16();
        }
        _ => {
            c.degraded_fraction = f32::from(r.u8()) / 255.0;
            c.empty_fill = f32::from(r.u8()) / 255.0;
            c.max_fill_passes = r.u16();
        }
    }
    c
}

/// The network input's depth quantization (`yopo-core`'s synthetic models and the shipped
/// blob use it).
pub const DEPTH_QUANT: QuantParams = QuantParams {
    scale: 1.0 / 255.0,
    zero_point: -128,
};

fn read_quant(r: &mut Reader<'_>) -> QuantParams {
    match r.u8() {
        0 => DEPTH_QUANT,
        _ => QuantParams {
            scale: r.f32(),
            zero_point: r.u8() as i8,
        },
    }
}

/// An input of this target: upstream configuration, the network's quantization and a frame
/// of a supported size (index into `SUPPORTED_SIZES`), packed rows.
pub fn input(size: u8, encoding: DepthEncoding, big_endian: bool, pixels: &[u8]) -> Vec<u8> {
    let mut w = Writer::default();
    w.u8(0).u8(0);
    write_frame(&mut w, size, encoding, big_endian, pixels);
    w.bytes
}

/// An input of this target with a bounded camera ([`read_camera`] fields), upstream
/// configuration, the network's quantization, packed rows; `tile` repeats `pixels` over the
/// frame.
pub fn camera_input(
    size: (u16, u16),
    fields: [u8; 6],
    min_depth: bool,
    encoding: DepthEncoding,
    tile: bool,
    pixels: &[u8],
) -> Vec<u8> {
    let mut w = Writer::default();
    w.u8(0).u8(0).u8(6);
    write_camera(&mut w, size.0, size.1, fields, min_depth);
    w.u8(u8::from(encoding == DepthEncoding::Float32M) | (u8::from(tile) << 2));
    w.raw(pixels);
    w.bytes
}

/// The first check `preprocess` must fail, or `None` when the frame must be accepted.
pub fn expected_error(
    frame: &DepthFrame<'_>,
    config: &PreprocessConfig,
    quant: QuantParams,
) -> Option<PreprocessError> {
    expected_error_of(frame, config, quant, true)
}

/// [`expected_error`], with the size check (`sized`: without a camera) or without it (the
/// frame has the camera's size).
pub fn expected_error_of(
    frame: &DepthFrame<'_>,
    config: &PreprocessConfig,
    quant: QuantParams,
    sized: bool,
) -> Option<PreprocessError> {
    let config_ok = config.max_depth.is_finite()
        && config.max_depth > 0.0
        && config.min_valid_depth.is_finite()
        && config.min_valid_depth >= 0.0
        && config.min_valid_depth < config.max_depth
        && (0.0..=1.0).contains(&config.degraded_fraction)
        && (0.0..=1.0).contains(&config.empty_fill);
    if !(quant.scale.is_finite() && quant.scale > 0.0 && config_ok) {
        return Some(PreprocessError::BadConfig);
    }
    if sized && !SUPPORTED_SIZES.contains(&(frame.width, frame.height)) {
        return Some(PreprocessError::UnsupportedSize {
            width: frame.width,
            height: frame.height,
        });
    }
    let bpp = frame.encoding.bytes_per_pixel();
    let row = frame.width as usize * bpp;
    let step = if frame.step == 0 { row } else { frame.step };
    if step < row {
        return Some(PreprocessError::StrideTooSmall { step, min: row });
    }
    match needed(frame.width, frame.height, bpp, frame.step) {
        None => Some(PreprocessError::DataTooShort {
            need: usize::MAX,
            have: frame.data.len(),
        }),
        Some(need) if frame.data.len() < need => Some(PreprocessError::DataTooShort {
            need,
            have: frame.data.len(),
        }),
        Some(_) => None,
    }
}

/// The oracle: each output sample's normalised depth, `None` where invalid.
pub fn oracle(frame: &DepthFrame<'_>, config: &PreprocessConfig) -> Vec<Option<f32>> {
    let bpp = frame.encoding.bytes_per_pixel();
    let step = if frame.step == 0 {
        frame.width as usize * bpp
    } else {
        frame.step
    };
    let (sw, sh) = (frame.width as usize, frame.height as usize);
    let mut out = Vec::with_capacity(INPUT_PIXELS);
    for dy in 0..INPUT_HEIGHT {
        for dx in 0..INPUT_WIDTH {
            let (x, y) = (dx * sw / INPUT_WIDTH, dy * sh / INPUT_HEIGHT);
            let at = y * step + x * bpp;
            let b = &frame.data[at..at + bpp];
            let d = match (frame.encoding, frame.big_endian) {
                (DepthEncoding::Mono16Mm, false) => {
                    u16::from_le_bytes([b[0], b[1]]) as f32 / 1000.0
                }
                (DepthEncoding::Mono16Mm, true) => u16::from_be_bytes([b[0], b[1]]) as f32 / 1000.0,
                (DepthEncoding::Float32M, false) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                (DepthEncoding::Float32M, true) => f32::from_be_bytes([b[0], b[1], b[2], b[3]]),
            };
            let valid = d.is_finite() && d >= config.min_valid_depth;
            out.push(valid.then(|| d.min(config.max_depth) / config.max_depth));
        }
    }
    out
}

/// Runs the target on `data`.
pub fn check(data: &[u8]) {
    let mut r = Reader::new(data);
    let mut config = read_config(&mut r);
    let quant = read_quant(&mut r);
    let frame = read_frame(&mut r);
    match frame.camera {
        None => check_frame(&frame.view(), &config, quant),
        Some((camera, resample)) => {
            config.resample = resample;
            check_camera_frame(&frame.view(), &camera, &config, quant);
        }
    }
}

/// The error [`Camera::validate`] must give, in its documented order.
pub fn expected_camera_error(c: &Camera) -> Option<CameraError> {
    let (w, h) = (c.width, c.height);
    if !(MIN_SIZE.0..=MAX_SIZE.0).contains(&w) || !(MIN_SIZE.1..=MAX_SIZE.1).contains(&h) {
        return Some(CameraError::SizeOutOfRange {
            width: w,
            height: h,
        });
    }
    let k = c.intrinsics;
    let all = [
        (CameraField::Fx, k.fx),
        (CameraField::Fy, k.fy),
        (CameraField::Cx, k.cx),
        (CameraField::Cy, k.cy),
        (CameraField::UnitsPerMetre, c.units_per_metre),
        (CameraField::Pitch, c.pitch),
    ];
    if let Some(&(field, _)) = all.iter().find(|(_, v)| !v.is_finite()) {
        return Some(CameraError::NotFinite { field });
    }
    for ((field, value), min) in [(all[0], 0.0), (all[1], 0.0), (all[4], MIN_UNITS_PER_METRE)] {
        let at_least = if min > 0.0 { value >= min } else { value > 0.0 };
        if !(at_least && value <= MAX_FOCAL) {
            return Some(CameraError::OutOfRange { field, value });
        }
    }
    for ((field, value), size) in [(all[2], w), (all[3], h)] {
        if !(value >= -0.5 && value <= f32::from(size) - 0.5) {
            return Some(CameraError::PrincipalPointOutside { field, value });
        }
    }
    if c.pitch.abs() > MAX_PITCH {
        return Some(CameraError::OutOfRange {
            field: CameraField::Pitch,
            value: c.pitch,
        });
    }
    None
}

/// The geometry of the module documentation of `yopo_core::camera`, in `f64`: camera row of
/// network row coordinate `v`, and the column scale and depth scale of that row.
struct Geometry {
    c: Camera,
}

impl Geometry {
    fn forward(&self, v: f64) -> (f64, f64) {
        let n = NETWORK_CAMERA;
        let b = (f64::from(n.cy) - v) / f64::from(n.fy);
        let p = f64::from(self.c.pitch);
        (p.cos() - b * p.sin(), p.sin() + b * p.cos())
    }
    fn row(&self, v: f64) -> f64 {
        let (fwd, up) = self.forward(v);
        f64::from(self.c.intrinsics.cy) - f64::from(self.c.intrinsics.fy) * up / fwd
    }
    /// Camera column of network column coordinate `u` in network row `v` (the row's centre).
    fn col(&self, u: f64, v: usize) -> f64 {
        let n = NETWORK_CAMERA;
        let (fwd, _) = self.forward(v as f64);
        let k = self.c.intrinsics;
        f64::from(k.cx) + f64::from(k.fx) / (f64::from(n.fx) * fwd) * (u - f64::from(n.cx))
    }
}

const EPS: f64 = 1e-6;

/// `span` agrees with the mapped centre and edges (`size` pixels) within [`EPS`].
fn check_span(span: Span, centre: f64, lo: f64, hi: f64, size: u16, what: &str) {
    let size = f64::from(size);
    let inside = |x: f64| x >= -0.5 && x < size - 0.5;
    if span.in_view() {
        assert!(
            inside(centre + EPS) || inside(centre - EPS),
            "{what}: {span:?} {centre}"
        );
        assert!(
            (f64::from(span.nearest) - centre).abs() <= 0.5 + EPS,
            "{what}: nearest {} for {centre}",
            span.nearest
        );
    } else {
        assert!(
            !inside(centre + EPS) || !inside(centre - EPS),
            "{what}: {centre} out?"
        );
    }
    if span.hi > span.lo {
        let (a, b) = (f64::from(span.lo), f64::from(span.hi) - 1.0);
        let holds = |x: f64| x >= lo - EPS && x < hi + EPS;
        let near = |x: f64| span.in_view() && x == f64::from(span.nearest);
        assert!(holds(a) || near(a), "{what}: lo {a} outside [{lo}, {hi})");
        assert!(holds(b) || near(b), "{what}: hi {b} outside [{lo}, {hi})");
        // Nothing left out: the pixels just beyond are outside the edges or the image.
        assert!(a - 1.0 < lo + EPS || a == 0.0, "{what}: {a} {lo}");
        assert!(b + 1.0 >= hi - EPS || b + 1.0 >= size, "{what}: {b} {hi}");
    } else {
        assert!(!span.in_view(), "{what}: empty footprint in view");
    }
}

/// The invariants with a camera.
pub fn check_camera_frame(
    frame: &DepthFrame<'_>,
    camera: &Camera,
    config: &PreprocessConfig,
    quant: QuantParams,
) {
    let geo = Geometry { c: *camera };
    let reproj = match Reprojection::new(camera) {
        Ok(r) => r,
        Err(e) => {
            if let Some(x) = expected_camera_error(camera) {
                assert_eq!(e, x);
                return;
            }
            let CameraError::FieldOfViewTooNarrow { axis, covered } = e else {
                panic!("refused a valid camera: {e:?}");
            };
            // The model's coverage along that axis, with one pixel of slack for rounding.
            let (n, total) = match axis {
                Axis::Rows => (
                    (0..INPUT_HEIGHT)
                        .filter(|&v| {
                            let q = geo.row(v as f64);
                            q >= -0.5 && q < f64::from(camera.height) - 0.5
                        })
                        .count(),
                    INPUT_HEIGHT,
                ),
                Axis::Columns => (
                    (0..INPUT_HEIGHT)
                        .filter(|&v| {
                            let q = geo.row(v as f64);
                            q >= -0.5 && q < f64::from(camera.height) - 0.5
                        })
                        .map(|v| {
                            (0..INPUT_WIDTH)
                                .filter(|&u| {
                                    let q = geo.col(u as f64, v);
                                    q >= -0.5 && q < f64::from(camera.width) - 0.5
                                })
                                .count()
                        })
                        .min()
                        .unwrap_or(0),
                    INPUT_WIDTH,
                ),
            };
            assert!(covered < MIN_COVERAGE, "{e:?}");
            assert!(
                (n as f32 - 1.0) / (total as f32) < MIN_COVERAGE,
                "refused, but the model sees {n} of {total}: {e:?}"
            );
            return;
        }
    };
    assert_eq!(
        expected_camera_error(camera),
        None,
        "invalid camera accepted"
    );
    // The tables against the geometry.
    let mut cols = [Span::default(); INPUT_WIDTH];
    let mut spans = Vec::with_capacity(INPUT_HEIGHT);
    for v in 0..INPUT_HEIGHT {
        let row = reproj.row(v).expect("96 rows");
        let vf = v as f64;
        check_span(
            row,
            geo.row(vf),
            geo.row(vf - 0.5),
            geo.row(vf + 0.5),
            camera.height,
            "row",
        );
        reproj.column_spans(v, &mut cols);
        for (u, c) in cols.iter().enumerate() {
            let uf = u as f64;
            check_span(
                *c,
                geo.col(uf, v),
                geo.col(uf - 0.5, v),
                geo.col(uf + 0.5, v),
                camera.width,
                "column",
            );
        }
        match reproj.depth_scale(v) {
            None => assert_eq!(camera.pitch, 0.0),
            Some(s) => {
                let want = 1.0 / geo.forward(vf).0;
                assert!((f64::from(s) - want).abs() <= 1e-6 * want, "{s} {want}");
            }
        }
        spans.push((row, cols));
    }

    let mut q = vec![0i8; INPUT_PIXELS];
    let mut f = vec![0f32; INPUT_PIXELS];
    let rq = preprocess_with(frame, &reproj, config, quant, &mut q);
    let rf = preprocess_with_f32(frame, &reproj, config, &mut f);
    // The frame has the camera's size (the input gives no other).
    if let Some(e) = expected_error_of(frame, config, quant, false) {
        assert_eq!(rq, Err(e));
        let quant_only = e == PreprocessError::BadConfig
            && expected_error_of(frame, config, DEPTH_QUANT, false)
                != Some(PreprocessError::BadConfig);
        if !quant_only {
            assert_eq!(rf, Err(e));
        }
        return;
    }
    let (sq, sf) = match (rq, rf) {
        (Ok(a), Ok(b)) => (a, b),
        other => panic!("refused a valid frame: {other:?}"),
    };
    assert_eq!(sq, sf, "int8 and float paths found different statistics");
    // The oracle over the tables.
    let bpp = frame.encoding.bytes_per_pixel();
    let step = if frame.step == 0 {
        frame.width as usize * bpp
    } else {
        frame.step
    };
    let units = camera.units_per_metre;
    let metres = |x: u16, y: u16| -> Option<f32> {
        let at = usize::from(y) * step + usize::from(x) * bpp;
        let b = &frame.data[at..at + bpp];
        let d = match (frame.encoding, frame.big_endian) {
            (DepthEncoding::Mono16Mm, false) => u16::from_le_bytes([b[0], b[1]]) as f32 / units,
            (DepthEncoding::Mono16Mm, true) => u16::from_be_bytes([b[0], b[1]]) as f32 / units,
            (DepthEncoding::Float32M, false) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            (DepthEncoding::Float32M, true) => f32::from_be_bytes([b[0], b[1], b[2], b[3]]),
        };
        (d.is_finite() && d >= config.min_valid_depth).then_some(d)
    };
    let mut truth = Vec::with_capacity(INPUT_PIXELS);
    let mut out_of_view = 0u32;
    for (v, (row, cols)) in spans.iter().enumerate() {
        for c in cols {
            let sampled = row.sampled(config.resample) && c.sampled(config.resample);
            if !sampled {
                out_of_view += 1;
                truth.push(None);
                continue;
            }
            let d = match config.resample {
                Resample::Nearest => metres(c.nearest, row.nearest),
                Resample::MinDepth => (row.lo..row.hi)
                    .flat_map(|y| (c.lo..c.hi).map(move |x| (x, y)))
                    .filter_map(|(x, y)| metres(x, y))
                    .reduce(f32::min),
            };
            let d = d.map(|d| reproj.depth_scale(v).map_or(d, |s| d * s));
            truth.push(d.map(|d| d.min(config.max_depth) / config.max_depth));
        }
    }
    let invalid = truth.iter().filter(|v| v.is_none()).count() as u32;
    assert_eq!(sq.out_of_view_pixels, out_of_view);
    check_samples(&truth, invalid, &sq, &q, &f, config, quant);
}

/// The invariants for one frame, configuration and quantization.
pub fn check_frame(frame: &DepthFrame<'_>, config: &PreprocessConfig, quant: QuantParams) {
    let mut q = vec![0i8; INPUT_PIXELS];
    let mut f = vec![0f32; INPUT_PIXELS];
    let rq = preprocess(frame, config, quant, &mut q);
    let rf = preprocess_f32(frame, config, &mut f);
    let expected = expected_error(frame, config, quant);
    if let Some(e) = expected {
        assert_eq!(rq, Err(e));
        // The float path has no quantization: only a bad configuration fails it so.
        let quant_only = e == PreprocessError::BadConfig
            && expected_error(frame, config, DEPTH_QUANT) != Some(PreprocessError::BadConfig);
        if !quant_only {
            assert_eq!(rf, Err(e));
        }
        return;
    }
    let (sq, sf) = (rq.expect("accepted"), rf.expect("accepted"));
    assert_eq!(sq, sf, "int8 and float paths found different statistics");
    let truth = oracle(frame, config);
    let invalid = truth.iter().filter(|v| v.is_none()).count() as u32;
    assert_eq!(sq.out_of_view_pixels, 0);
    check_samples(&truth, invalid, &sq, &q, &f, config, quant);
}

/// The statistics and every sample against the oracle's `truth`.
fn check_samples(
    truth: &[Option<f32>],
    invalid: u32,
    sq: &yopo_core::preprocess::DepthStats,
    q: &[i8],
    f: &[f32],
    config: &PreprocessConfig,
    quant: QuantParams,
) {
    assert_eq!(sq.invalid_pixels, invalid);
    assert_eq!(sq.invalid_fraction, invalid as f32 / INPUT_PIXELS as f32);
    assert_eq!(sq.degraded, sq.invalid_fraction > config.degraded_fraction);
    assert!(sq.fill_passes <= config.max_fill_passes);
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for (i, t) in truth.iter().enumerate() {
        if let Some(d) = *t {
            assert_eq!(f[i].to_bits(), d.to_bits(), "float sample {i}");
            assert_eq!(
                q[i],
                quantize_value(d, quant.scale, quant.zero_point),
                "int8 sample {i}"
            );
            lo = lo.min(d);
            hi = hi.max(d);
        }
    }
    if invalid as usize == INPUT_PIXELS {
        (lo, hi) = (config.empty_fill, config.empty_fill);
    }
    let (qlo, qhi) = (
        quantize_value(lo, quant.scale, quant.zero_point),
        quantize_value(hi, quant.scale, quant.zero_point),
    );
    assert!((0.0..=1.0).contains(&lo) && (0.0..=1.0).contains(&hi));
    // Float means of three or four samples may round one ulp past the extreme sample.
    let (flo, fhi) = (lo - 1e-6, hi + 1e-6);
    for i in 0..INPUT_PIXELS {
        assert!(
            f[i] >= flo && f[i] <= fhi,
            "float sample {i} = {} outside [{lo}, {hi}]",
            f[i]
        );
        assert!(
            q[i] >= qlo && q[i] <= qhi,
            "int8 sample {i} = {} outside [{qlo}, {qhi}]",
            q[i]
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Random cameras (bounded and raw fields) with tiled random pixels, both resamplings.
    #[test]
    fn random_cameras_hold_the_invariants() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut accepted, mut refused) = (0, 0);
        for i in 0..50 {
            let mut w = Writer::default();
            w.u8(0).u8(0).u8(if i % 10 == 9 { 7 } else { 6 });
            if i % 10 == 9 {
                w.u16(next() as u16 % 400).u16(next() as u16 % 300);
                for _ in 0..6 {
                    w.raw(&(next() as u32).to_le_bytes());
                }
            } else {
                // Sizes up to 400 x 300 keep the test quick (the fuzzer goes to 1920 x 1080).
                w.u16(next() as u16 % 337).u16(next() as u16 % 253);
                for _ in 0..6 {
                    w.u8(next() as u8);
                }
            }
            w.u8(next() as u8 & 1);
            let flags = 4 | (next() as u8 & 3);
            w.u8(flags);
            let pixels: Vec<u8> = (0..96).map(|_| next() as u8).collect();
            w.raw(&pixels);
            let mut r = Reader::new(&w.bytes);
            let _ = read_config(&mut r);
            let _ = read_quant(&mut r);
            let frame = read_frame(&mut r);
            let (camera, _) = frame.camera.expect("camera input");
            match Reprojection::new(&camera) {
                Ok(_) => accepted += 1,
                Err(_) => refused += 1,
            }
            check(&w.bytes);
        }
        assert!(
            accepted > 20 && refused > 5,
            "{accepted} accepted, {refused} refused"
        );
    }
}
