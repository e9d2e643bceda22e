//! The executor: runs a validated [`Graph`] op by op in the caller's arena.
//!
//! 1. quantize the `f32` observation map into tensor 1 at its own scale,
//! 2. run each op with the chosen kernel set, reading the depth input from the caller's
//!    slice and every other tensor from its planned arena range ([`crate::nn::arena`]),
//! 3. dequantize the head output to `f32`.
//!
//! Nothing here allocates; every slice is obtained through checked accessors, so even an
//! inconsistent plan yields [`RunError::Corrupt`] rather than a panic.

use crate::config::{HEAD_CHANNELS, N_ANCHORS, OBS_CHANNELS};
use crate::nn::graph::{Graph, I32Table, Op, ParamTable, TensorDesc, DEPTH_INPUT, OBS_INPUT};
use crate::nn::reference::{AddQuant, ConvGeometry, ConvQuant, KernelError, SideOperand};
use crate::nn::{fast, reference};

/// Which kernel implementation runs the ops.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Kernels {
    /// Plain scalar kernels ([`crate::nn::reference`]).
    Reference,
    /// Blocked portable kernels ([`crate::nn::fast`]); the default.
    #[default]
    Fast,
}

/// Run-time failures of an inference.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunError {
    /// The caller's arena is smaller than the model needs.
    ArenaTooSmall {
        /// Bytes the model needs ([`crate::blob::Model::arena_bytes`]).
        need: usize,
        /// Bytes given.
        have: usize,
    },
    /// The quantized depth input has the wrong length (expected `96 * 160`).
    DepthLength {
        /// Elements expected.
        expected: usize,
        /// Elements given.
        found: usize,
    },
    /// An observation value is NaN or infinite.
    NonFiniteObservation {
        /// Anchor cell `k = row * 5 + col`.
        cell: u8,
        /// Channel (0..9).
        channel: u8,
    },
    /// A kernel rejected its operands (cannot happen for a validated model).
    Kernel {
        /// Op index.
        op: u16,
        /// What the kernel reported.
        error: KernelError,
    },
    /// Tensor ranges are inconsistent with the graph (cannot happen for a validated model).
    Corrupt {
        /// Op index.
        op: u16,
    },
}

impl core::fmt::Display for RunError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RunError::ArenaTooSmall { need, have } => write!(
                f,
                "inference arena too small: the model needs {need} bytes, {have} were given"
            ),
            RunError::DepthLength { expected, found } => write!(
                f,
                "quantized depth input has {found} elements, the model needs {expected}"
            ),
            RunError::NonFiniteObservation { cell, channel } => write!(
                f,
                "observation value of anchor cell {cell}, channel {channel} is NaN or infinite"
            ),
            RunError::Kernel { op, error } => {
                write!(f, "the kernel of op {op} rejected its operands: {error}")
            }
            RunError::Corrupt { op } => write!(
                f,
                "tensor ranges of op {op} are inconsistent with the graph (corrupt model plan)"
            ),
        }
    }
}

impl core::error::Error for RunError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            RunError::Kernel { error, .. } => Some(error),
            _ => None,
        }
    }
}

/// Quantizes one real value: `clamp(round_half_away(x / scale) + zp, -128, 127)`.
#[inline]
pub fn quantize_value(x: f32, scale: f32, zero_point: i8) -> i8 {
    let q = libm::roundf(x / scale) as i32; // saturating cast
    q.saturating_add(zero_point as i32)
        .clamp(i8::MIN as i32, i8::MAX as i32) as i8
}

/// Real value of a quantized one: `(q - zp) * scale`.
#[inline]
pub fn dequantize_value(q: i8, scale: f32, zero_point: i8) -> f32 {
    (q as i32 - zero_point as i32) as f32 * scale
}

/// Everything the executor needs besides the inputs.
pub(crate) struct Plan<'p> {
    pub graph: &'p Graph,
    pub weights: &'p [u8],
    /// Arena offset of each tensor (entry 0, the external depth input, unused).
    pub offsets: &'p [u32],
    pub arena_bytes: usize,
}

type Observer<'o> = Option<&'o mut dyn FnMut(u16, &TensorDesc, &[i8])>;

fn tensor_range(p: &Plan<'_>, id: u16) -> Option<(usize, usize)> {
    let t = p.graph.tensor(id)?;
    let start = *p.offsets.get(id as usize)? as usize;
    Some((start, start.checked_add(t.len())?))
}

/// Borrow of input tensor `id` while the output range `[lo_len, hi_start)` is mutably borrowed.
fn input_slice<'x>(
    p: &Plan<'_>,
    id: u16,
    depth: &'x [i8],
    lo: &'x [i8],
    hi: &'x [i8],
    hi_start: usize,
) -> Option<&'x [i8]> {
    if id == DEPTH_INPUT {
        return Some(depth);
    }
    let (s, e) = tensor_range(p, id)?;
    if e <= lo.len() {
        lo.get(s..e)
    } else if s >= hi_start {
        hi.get(s - hi_start..e - hi_start)
    } else {
        None
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn run(
    p: &Plan<'_>,
    arena: &mut [u8],
    depth: &[i8],
    obs: &[[f32; OBS_CHANNELS]; N_ANCHORS],
    out: &mut [f32; N_ANCHORS * HEAD_CHANNELS],
    kernels: Kernels,
    mut observer: Observer<'_>,
) -> Result<(), RunError> {
    if arena.len() < p.arena_bytes {
        return Err(RunError::ArenaTooSmall {
            need: p.arena_bytes,
            have: arena.len(),
        });
    }
    let depth_len = p.graph.tensor(DEPTH_INPUT).map_or(0, |t| t.len());
    if depth.len() != depth_len {
        return Err(RunError::DepthLength {
            expected: depth_len,
            found: depth.len(),
        });
    }
    let arena: &mut [i8] = bytemuck::must_cast_slice_mut(arena);
    let corrupt0 = RunError::Corrupt { op: 0 };

    // 1. Observation map at its own scale.
    let obs_t = *p.graph.tensor(OBS_INPUT).ok_or(corrupt0)?;
    let (s, e) = tensor_range(p, OBS_INPUT).ok_or(corrupt0)?;
    let obs_q = arena.get_mut(s..e).ok_or(corrupt0)?;
    for (cell, (q_cell, x_cell)) in obs_q.chunks_exact_mut(OBS_CHANNELS).zip(obs).enumerate() {
        for (ch, (q, &x)) in q_cell.iter_mut().zip(x_cell).enumerate() {
            if !x.is_finite() {
                return Err(RunError::NonFiniteObservation {
                    cell: cell as u8,
                    channel: ch as u8,
                });
            }
            *q = quantize_value(x, obs_t.quant.scale, obs_t.quant.zero_point);
        }
    }
    if let Some(f) = observer.as_mut() {
        f(OBS_INPUT, &obs_t, obs_q);
    }

    // 2. Ops.
    for (i, op) in p.graph.ops.iter().enumerate() {
        let op_id = i as u16;
        let corrupt = RunError::Corrupt { op: op_id };
        let out_id = op_id + 2;
        let out_t = *p.graph.tensor(out_id).ok_or(corrupt)?;
        let (os, oe) = tensor_range(p, out_id).ok_or(corrupt)?;
        let (lo, rest) = arena.split_at_mut_checked(os).ok_or(corrupt)?;
        let (dst, hi) = rest.split_at_mut_checked(oe - os).ok_or(corrupt)?;
        let (lo, hi): (&[i8], &[i8]) = (lo, hi);
        let kerr = |error| RunError::Kernel { op: op_id, error };
        match op {
            Op::Conv2d(c) => {
                let in_t = p.graph.tensor(c.input).ok_or(corrupt)?;
                let input = input_slice(p, c.input, depth, lo, hi, oe).ok_or(corrupt)?;
                let w: &[i8] = bytemuck::must_cast_slice(c.weights.get(p.weights).ok_or(corrupt)?);
                let params = ParamTable(c.params.get(p.weights).ok_or(corrupt)?);
                let g = ConvGeometry {
                    in_h: in_t.height as usize,
                    in_w: in_t.width as usize,
                    in_c: in_t.channels as usize,
                    out_h: out_t.height as usize,
                    out_w: out_t.width as usize,
                    out_c: out_t.channels as usize,
                    kernel_h: c.kernel_h as usize,
                    kernel_w: c.kernel_w as usize,
                    stride: c.stride as usize,
                    pad_top: c.pad_top as usize,
                    pad_left: c.pad_left as usize,
                };
                let q = ConvQuant {
                    in_zp: in_t.quant.zero_point as i32,
                    out_zp: out_t.quant.zero_point as i32,
                    act_min: c.act_min as i32,
                    act_max: c.act_max as i32,
                };
                let side = match &c.side {
                    None => None,
                    Some(sd) => {
                        let st = p.graph.tensor(sd.input).ok_or(corrupt)?;
                        Some(SideOperand {
                            input: input_slice(p, sd.input, depth, lo, hi, oe).ok_or(corrupt)?,
                            in_c: st.channels as usize,
                            in_zp: st.quant.zero_point as i32,
                            weights: bytemuck::must_cast_slice(
                                sd.weights.get(p.weights).ok_or(corrupt)?,
                            ),
                            multipliers: I32Table(sd.multipliers.get(p.weights).ok_or(corrupt)?),
                        })
                    }
                };
                match kernels {
                    Kernels::Reference => {
                        reference::conv2d(&g, &q, input, w, params, side.as_ref(), dst)
                    }
                    Kernels::Fast => fast::conv2d(&g, &q, input, w, params, side.as_ref(), dst),
                }
                .map_err(kerr)?;
            }
            Op::Add(a) => {
                let ta = p.graph.tensor(a.a).ok_or(corrupt)?;
                let tb = p.graph.tensor(a.b).ok_or(corrupt)?;
                let xa = input_slice(p, a.a, depth, lo, hi, oe).ok_or(corrupt)?;
                let xb = input_slice(p, a.b, depth, lo, hi, oe).ok_or(corrupt)?;
                let q = AddQuant {
                    a_zp: ta.quant.zero_point as i32,
                    b_zp: tb.quant.zero_point as i32,
                    out_zp: out_t.quant.zero_point as i32,
                    a: (a.a_multiplier, a.a_shift),
                    b: (a.b_multiplier, a.b_shift),
                    out: (a.out_multiplier, a.out_shift),
                    act_min: a.act_min as i32,
                    act_max: a.act_max as i32,
                };
                match kernels {
                    Kernels::Reference => reference::add(&q, xa, xb, dst),
                    Kernels::Fast => fast::add(&q, xa, xb, dst),
                }
                .map_err(kerr)?;
            }
        }
        if let Some(f) = observer.as_mut() {
            f(out_id, &out_t, dst);
        }
    }

    // 3. Head output to f32.
    let out_id = p.graph.output_id();
    let out_t = p.graph.tensor(out_id).ok_or(corrupt0)?;
    let (s, e) = tensor_range(p, out_id).ok_or(corrupt0)?;
    let head = arena.get(s..e).ok_or(corrupt0)?;
    if head.len() != out.len() {
        return Err(corrupt0);
    }
    for (o, &q) in out.iter_mut().zip(head) {
        *o = dequantize_value(q, out_t.quant.scale, out_t.quant.zero_point);
    }
    Ok(())
}
