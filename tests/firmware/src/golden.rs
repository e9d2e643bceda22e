//! Golden cases: depth frames and states in, plans and head hashes out, the same bytes on the
//! host and on the Cortex-M7.
//!
//! This file is shared: the firmware compiles it as `yopo_fw::golden`, the host test
//! (`tests/tests/firmware_golden.rs`) includes it with `#[path]`. It needs only `core`,
//! `serde`, `postcard` and `yopo_core`, and allocates nothing.
//!
//! Files (in `tests/firmware/golden/`, written by
//! `UPDATE_GOLDEN=1 cargo test -p yopo-tests --test firmware_golden`):
//!
//! * `inputs.bin`: [`InputsHeader`], then `count` postcard-encoded [`Case`]s back to back.
//! * `expected.bin`: [`ExpectedHeader`], then one postcard-encoded [`Expected`] per case.
//! * `expected.txt`: the same, for people (anchor, score, flags, hashes per case).
//!
//! A case's result is the postcard encoding of its [`yopo_core::plan::Plan`] (anchor,
//! polynomial coefficients of both pieces, durations, score, flags) and the 64-bit FNV-1a hash
//! of the bit patterns of all 525 head outputs; the run's hash chains all of them.

use serde::{Deserialize, Serialize};
use yopo_core::camera::{Camera, Intrinsics};
use yopo_core::observe::State;
use yopo_core::plan::Plan;
use yopo_core::planner::{PlanReport, Planner, PlannerError};
use yopo_core::preprocess::{DepthEncoding, DepthFrame, DepthStats, PreprocessConfig, Resample};

/// The model both sides run. Switching the firmware's model is this one line (then regenerate
/// the expected files, see `docs/INTEGRATION.md`).
pub const MODEL_BLOB: &[u8] = include_bytes!("../../../weights/compact-random.blob");

/// Version of the two file formats.
pub const FORMAT_VERSION: u32 = 2;

/// Largest frame a case may expand to (bytes): 848 x 480 `16UC1`.
pub const FRAME_BYTES_MAX: usize = 848 * 480 * 2;

/// The camera of a case: the planner is configured with it (`Planner::with_camera`) before the
/// case runs and keeps it for the cases after.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaseCamera {
    /// Intrinsics of the frame the planner sees (after `upscale`), pixels.
    pub fx: f32,
    /// See `fx`.
    pub fy: f32,
    /// See `fx`.
    pub cx: f32,
    /// See `fx`.
    pub cy: f32,
    /// `16UC1` units per metre.
    pub units_per_metre: f32,
    /// Mounting pitch (rad, positive looks down).
    pub pitch: f32,
    /// Minimum-depth resampling instead of nearest.
    pub min_depth: bool,
    /// The stored pixels are repeated `upscale` x `upscale` times (1: as stored), so a large
    /// camera profile is planned on without storing its full frame.
    pub upscale: u8,
}

/// Most bytes one plan takes in postcard (the encoding is varint-free for `f32`; 256 is ample).
pub const PLAN_BYTES_MAX: usize = 256;

/// Head of `inputs.bin`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputsHeader {
    /// [`FORMAT_VERSION`].
    pub version: u32,
    /// Number of [`Case`]s that follow.
    pub count: u32,
}

/// One golden input: a depth frame as a camera driver would hand it over, and the state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Case<'a> {
    /// Where it comes from (`sim/forest-0/...`, `pcl/...`).
    pub name: &'a str,
    /// Forget the previous plan before this case (a new sequence starts).
    pub reset: bool,
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// 0 = `16UC1` millimetres, 1 = `32FC1` metres.
    pub encoding: u8,
    /// Byte order of the pixels.
    pub big_endian: bool,
    /// Bytes per row (0 = packed).
    pub step: u32,
    /// Velocity, body FLU, m/s.
    pub vel: [f32; 3],
    /// Acceleration, body FLU, m/s^2.
    pub acc: [f32; 3],
    /// Goal, body FLU, m.
    pub goal: [f32; 3],
    /// The pixels.
    pub data: &'a [u8],
    /// The camera (`None`: the planner's current one, or upstream's resize).
    pub camera: Option<CaseCamera>,
}

impl<'a> Case<'a> {
    /// The camera and resampling the planner is configured with before this case.
    pub fn camera(&self) -> Option<(Camera, Resample)> {
        let c = self.camera?;
        let up = u16::from(c.upscale.max(1));
        let camera = Camera {
            width: self.width.checked_mul(up)?,
            height: self.height.checked_mul(up)?,
            intrinsics: Intrinsics {
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
            },
            units_per_metre: c.units_per_metre,
            pitch: c.pitch,
        };
        let resample = if c.min_depth {
            Resample::MinDepth
        } else {
            Resample::Nearest
        };
        Some((camera, resample))
    }

    /// The frame, expanded into `buf` when the case has an `upscale` above 1 (`None` for an
    /// unknown encoding, or a `buf` too small).
    pub fn frame_in<'b>(&self, buf: &'b mut [u8]) -> Option<DepthFrame<'b>>
    where
        'a: 'b,
    {
        let up = usize::from(self.camera.map_or(1, |c| c.upscale.max(1)));
        let frame = self.frame()?;
        if up == 1 {
            return Some(frame);
        }
        let bpp = frame.encoding.bytes_per_pixel();
        let (w, h) = (usize::from(self.width), usize::from(self.height));
        let step = if self.step == 0 {
            w * bpp
        } else {
            self.step as usize
        };
        let out_row = w * up * bpp;
        let out = buf.get_mut(..out_row * h * up)?;
        for (y, row) in out.chunks_exact_mut(out_row).enumerate() {
            let src = self.data.get((y / up) * step..)?;
            for (x, px) in row.chunks_exact_mut(bpp).enumerate() {
                px.copy_from_slice(src.get((x / up) * bpp..(x / up + 1) * bpp)?);
            }
        }
        Some(DepthFrame {
            width: self.width * up as u16,
            height: self.height * up as u16,
            encoding: frame.encoding,
            step: 0,
            big_endian: frame.big_endian,
            data: out,
        })
    }

    /// The frame as stored (`None` for an unknown encoding byte).
    pub fn frame(&self) -> Option<DepthFrame<'a>> {
        let encoding = match self.encoding {
            0 => DepthEncoding::Mono16Mm,
            1 => DepthEncoding::Float32M,
            _ => return None,
        };
        Some(DepthFrame {
            width: self.width,
            height: self.height,
            encoding,
            step: self.step as usize,
            big_endian: self.big_endian,
            data: self.data,
        })
    }

    /// The state.
    pub fn state(&self) -> State {
        State {
            vel: self.vel,
            acc: self.acc,
            goal: self.goal,
        }
    }
}

/// Configures `planner` in place with `case`'s camera and resampling when the case names one.
pub fn configure(planner: &mut Planner<'_>, case: &Case<'_>) -> Result<(), PlannerError> {
    if let Some((camera, resample)) = case.camera() {
        planner.set_camera(&camera)?;
        planner.set_preprocess(PreprocessConfig {
            resample,
            ..PreprocessConfig::from_planner(planner.config())
        });
    }
    Ok(())
}

/// Head of `expected.bin`: which model and inputs the expectations belong to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExpectedHeader {
    /// [`FORMAT_VERSION`].
    pub version: u32,
    /// Length of [`MODEL_BLOB`].
    pub blob_len: u32,
    /// [`fnv1a`] of [`MODEL_BLOB`].
    pub blob_fnv: u64,
    /// [`fnv1a`] of `inputs.bin`.
    pub inputs_fnv: u64,
    /// Number of [`Expected`] records that follow.
    pub count: u32,
    /// [`chain`] of every case's plan bytes and head hash, in order.
    pub run_fnv: u64,
}

/// One case's expected result.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Expected<'a> {
    /// The case's name.
    pub name: &'a str,
    /// Postcard encoding of the [`Plan`].
    pub plan: &'a [u8],
    /// [`head_hash`] of the raw head.
    pub head_fnv: u64,
    /// Preprocessing statistics: invalid samples, fill passes, scan-filled pixels, degraded,
    /// out-of-view pixels.
    pub depth: [u32; 5],
}

/// 64-bit FNV-1a offset basis.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// Continues a 64-bit FNV-1a hash over `bytes`.
pub fn fnv1a_continue(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(FNV_PRIME);
    }
    h
}

/// 64-bit FNV-1a of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    fnv1a_continue(FNV_OFFSET, bytes)
}

/// FNV-1a over the little-endian bit patterns of the head outputs.
pub fn head_hash(head: &[f32]) -> u64 {
    head.iter().fold(FNV_OFFSET, |h, v| {
        fnv1a_continue(h, &v.to_bits().to_le_bytes())
    })
}

/// The run hash after one more case: FNV-1a over the plan bytes and the head hash.
pub fn chain(run: u64, plan: &[u8], head_fnv: u64) -> u64 {
    fnv1a_continue(fnv1a_continue(run, plan), &head_fnv.to_le_bytes())
}

/// The depth statistics as stored in [`Expected::depth`] (all zero without preprocessing).
pub fn depth_fields(stats: Option<&DepthStats>) -> [u32; 5] {
    match stats {
        Some(s) => [
            s.invalid_pixels,
            u32::from(s.fill_passes),
            s.scan_filled_pixels,
            u32::from(s.degraded),
            s.out_of_view_pixels,
        ],
        None => [0; 5],
    }
}

/// Encodes `plan` into `buf`; the encoded bytes.
pub fn encode_plan<'b>(plan: &Plan, buf: &'b mut [u8]) -> Option<&'b mut [u8]> {
    postcard::to_slice(plan, buf).ok()
}

/// A case's result in the comparable form: `(plan bytes written into buf, head hash, depth)`.
pub fn result<'b>(report: &PlanReport, buf: &'b mut [u8]) -> Option<(&'b [u8], u64, [u32; 5])> {
    let plan = encode_plan(&report.plan, buf)?;
    Some((
        plan,
        head_hash(&report.head),
        depth_fields(report.depth.as_ref()),
    ))
}

/// Iterates postcard records of type `T` back to back in `bytes`, after a header `H`.
pub struct Records<'a, H, T> {
    rest: &'a [u8],
    left: u32,
    index: u32,
    _types: core::marker::PhantomData<(H, T)>,
}

/// Why a golden file does not parse.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FormatError {
    /// The header did not decode.
    Header,
    /// The version is not [`FORMAT_VERSION`].
    Version(u32),
    /// Record `index` did not decode.
    Record(u32),
    /// Bytes left after the last record.
    Trailing,
}

/// Splits `inputs.bin` into its header and cases.
pub fn inputs(
    bytes: &[u8],
) -> Result<(InputsHeader, Records<'_, InputsHeader, Case<'_>>), FormatError> {
    let (h, rest): (InputsHeader, _) =
        postcard::take_from_bytes(bytes).map_err(|_| FormatError::Header)?;
    if h.version != FORMAT_VERSION {
        return Err(FormatError::Version(h.version));
    }
    Ok((
        h,
        Records {
            rest,
            left: h.count,
            index: 0,
            _types: core::marker::PhantomData,
        },
    ))
}

/// Splits `expected.bin` into its header and records.
pub fn expected(
    bytes: &[u8],
) -> Result<(ExpectedHeader, Records<'_, ExpectedHeader, Expected<'_>>), FormatError> {
    let (h, rest): (ExpectedHeader, _) =
        postcard::take_from_bytes(bytes).map_err(|_| FormatError::Header)?;
    if h.version != FORMAT_VERSION {
        return Err(FormatError::Version(h.version));
    }
    Ok((
        h,
        Records {
            rest,
            left: h.count,
            index: 0,
            _types: core::marker::PhantomData,
        },
    ))
}

impl<'a, H, T: Deserialize<'a>> Iterator for Records<'a, H, T> {
    type Item = Result<T, FormatError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.left == 0 {
            if self.rest.is_empty() {
                return None;
            }
            self.rest = &[];
            return Some(Err(FormatError::Trailing));
        }
        self.left -= 1;
        let index = self.index;
        self.index += 1;
        match postcard::take_from_bytes::<T>(self.rest) {
            Ok((t, rest)) => {
                self.rest = rest;
                Some(Ok(t))
            }
            Err(_) => {
                self.left = 0;
                self.rest = &[];
                Some(Err(FormatError::Record(index)))
            }
        }
    }
}
