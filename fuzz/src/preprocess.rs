//! Target `preprocess`: raw depth frames of any geometry, encoding, byte order, stride and
//! content through depth preprocessing.
//!
//! Input layout (little-endian; missing bytes read as zero):
//!
//! | bytes | field |
//! |---|---|
//! | 1 | configuration: `0` upstream; `1` raw fields (`4 x f32 + u16`: max depth, min valid depth, degraded fraction, empty fill, fill passes); `2` upstream with degraded fraction and empty fill `b / 255` and fill passes (`u8, u8, u16`) |
//! | 1 | quantization: `0` the network input's (`1/255`, zero point `-128`), else any (`f32` scale, `i8` zero point follow) |
//! | 1 | geometry: `b % 8 < 4` one of the supported sizes (`SUPPORTED_SIZES[b % 8]`), else any `width, height` (`2 x u16` follow) |
//! | 1 | bit 0: `32FC1` (else `16UC1`); bit 1: big-endian; bit 2: tile the pixel bytes to fill the frame; bit 3: `step` given (`u16` padding after a packed row follows); bit 4: that `u16` is the raw `step` instead |
//! | rest | pixel bytes |
//!
//! Invariants:
//! - the frame is accepted exactly when its size is supported, its stride covers a row, its
//!   data covers the frame and the configuration and quantization are valid; otherwise the
//!   error is the first of those checks that fails;
//! - an oracle written here from the module documentation (OpenCV nearest index mapping,
//!   decoding, validity, clip and normalise) gives every valid sample and the invalid count;
//!   valid samples of the float path equal it, of the int8 path equal it quantized;
//! - both paths report the same statistics; `degraded` is `invalid_fraction >
//!   degraded_fraction`; fill passes stay within the configured bound; every output lies in
//!   the range of the valid samples and `empty_fill` (float: within `[0, 1]`).
use crate::bytes::{Reader, Writer};
use yopo_core::config::{INPUT_HEIGHT, INPUT_WIDTH};
use yopo_core::nn::exec::quantize_value;
use yopo_core::nn::graph::QuantParams;
use yopo_core::preprocess::{
    preprocess, preprocess_f32, DepthEncoding, DepthFrame, PreprocessConfig, PreprocessError,
    INPUT_PIXELS, SUPPORTED_SIZES,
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
    let (width, height) = match SUPPORTED_SIZES.get(usize::from(geometry % 8)) {
        Some(&s) => s,
        None => (r.u16(), r.u16()),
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
            let tile = data.clone();
            data = tile
                .iter()
                .copied()
                .cycle()
                .take(need.max(tile.len()))
                .collect();
        }
    }
    Frame {
        width,
        height,
        encoding,
        step,
        big_endian: flags & 2 != 0,
        data,
    }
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

/// The first check `preprocess` must fail, or `None` when the frame must be accepted.
pub fn expected_error(
    frame: &DepthFrame<'_>,
    config: &PreprocessConfig,
    quant: QuantParams,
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
    if !SUPPORTED_SIZES.contains(&(frame.width, frame.height)) {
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
    let config = read_config(&mut r);
    let quant = read_quant(&mut r);
    let frame = read_frame(&mut r);
    check_frame(&frame.view(), &config, quant);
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
