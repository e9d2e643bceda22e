//! The graph format: a versioned, topologically ordered op list over int8 HWC tensors.
//!
//! # Tensors
//!
//! Tensor ids are implicit and single-assignment:
//!
//! | id | tensor | lives in |
//! |---|---|---|
//! | `0` ([`DEPTH_INPUT`]) | depth image, `96 x 160 x 1` | caller's input slice |
//! | `1` ([`OBS_INPUT`]) | observation map, `3 x 5 x 9`, quantized from `f32` at its **own** scale | arena |
//! | `2 + i` | output of op `i` | arena |
//!
//! The last op's output is the head, `3 x 5 x 35` HWC, dequantized to `f32`
//! (index `k * 35 + ch`, `k = row * 5 + col`). An op may only read tensors with a smaller id,
//! so the op list is its own topological order.
//!
//! # Ops
//!
//! * [`Conv2d`]: `kh x kw`, stride 1 or 2, explicit padding (padded taps are the input zero
//!   point, i.e. real 0), int32 bias, per-output-channel multiplier and shift, fused ReLU as
//!   the output clamp `[act_min, act_max]`. Weights int8 in `[-127, 127]`, layout OHWI. An
//!   optional [`SideInput`] adds a second input with its own weights and multipliers, summed
//!   before the one requantization: the head's first convolution reads the image features as
//!   the main input and the observation map as the side input.
//! * [`Add`]: residual add with per-input rescaling (TFLite's scheme, single rounding) and an
//!   optional ReLU clamp.
//!
//! All weight data lives in the blob's weight section and is addressed by [`Region`]s
//! (byte offset and length, relative to the section start). See `docs/ENGINE.md`.

use crate::config::{GRID_COLS, GRID_ROWS};
use crate::config::{HEAD_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH, N_ANCHORS, OBS_CHANNELS};
use crate::nn::requantize::{SHIFT_MAX, SHIFT_MIN};
use serde::{Deserialize, Serialize};

/// Version of the graph semantics; stored in the blob and checked by the loader.
pub const GRAPH_VERSION: u16 = 1;
/// Most ops a graph may hold (the upstream ResNet-18 needs 33).
pub const MAX_OPS: usize = 64;
/// Most tensors: the two inputs plus one per op.
pub const MAX_TENSORS: usize = MAX_OPS + 2;
/// Tensor id of the depth input.
pub const DEPTH_INPUT: u16 = 0;
/// Tensor id of the observation map input.
pub const OBS_INPUT: u16 = 1;
/// Most kernel taps (`kh * kw * c_in`) of one convolution input. With `|x - zp| <= 255` and
/// `|w| <= 127` one tap adds at most 32 385, so 16 384 taps plus a bias of at most `2^30`
/// keep the `i32` accumulator below `2^31`: it never wraps.
pub const MAX_TAPS: usize = 16_384;
/// Largest accepted bias magnitude (see [`MAX_TAPS`]).
pub const MAX_BIAS: i32 = 1 << 30;
/// Bytes per output channel in a [`Conv2d::params`] region: `bias, multiplier, shift`,
/// three little-endian `i32`.
pub const CHANNEL_PARAMS_BYTES: usize = 12;
/// Largest accepted tensor, bytes (= elements; 16 MiB, like
/// [`crate::nn::arena::MAX_ARENA_BYTES`]): sizes derived from a blob then stay far from
/// overflowing a 32-bit `usize`.
pub const MAX_TENSOR_BYTES: usize = 16 << 20;
/// Left shift applied to both inputs of an [`Add`] before rescaling (TFLite uses 20).
pub const ADD_LEFT_SHIFT: u32 = 20;

/// Per-tensor affine quantization: `real = (q - zero_point) * scale`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct QuantParams {
    /// Real value of one step; finite and `> 0`.
    pub scale: f32,
    /// Integer that represents real 0.
    pub zero_point: i8,
}

/// Shape and quantization of one activation tensor (HWC, int8).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TensorDesc {
    /// Rows.
    pub height: u16,
    /// Columns.
    pub width: u16,
    /// Channels (innermost).
    pub channels: u16,
    /// Quantization.
    pub quant: QuantParams,
}

impl TensorDesc {
    /// Elements (= bytes) of the tensor.
    pub fn len(&self) -> usize {
        let n = self.height as u64 * self.width as u64 * self.channels as u64;
        usize::try_from(n).unwrap_or(usize::MAX)
    }
    /// `true` if the tensor has no element (never in a valid graph).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A byte range of the weight section.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Region {
    /// Offset from the start of the weight section, bytes.
    pub offset: u32,
    /// Length, bytes.
    pub len: u32,
}

impl Region {
    /// The bytes of this region, if it lies within `section`.
    pub fn get<'a>(&self, section: &'a [u8]) -> Option<&'a [u8]> {
        let start = self.offset as usize;
        section.get(start..start.checked_add(self.len as usize)?)
    }
}

/// Second input of a convolution, summed in the accumulator domain before requantization.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SideInput {
    /// Tensor id; same height and width as the main input, any channel count.
    pub input: u16,
    /// Int8 weights, OHWI with the convolution's kernel size.
    pub weights: Region,
    /// Per output channel one little-endian `i32` multiplier, applied with the channel's
    /// shift from [`Conv2d::params`] (see [`crate::nn::requantize::requantize_pair`]).
    pub multipliers: Region,
}

/// 2-D convolution. See the [module documentation](self).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Conv2d {
    /// Main input tensor id.
    pub input: u16,
    /// Kernel rows.
    pub kernel_h: u8,
    /// Kernel columns.
    pub kernel_w: u8,
    /// Stride (1 or 2), both axes.
    pub stride: u8,
    /// Zero-point rows added above the input.
    pub pad_top: u8,
    /// Zero-point rows added below the input.
    pub pad_bottom: u8,
    /// Zero-point columns added left of the input.
    pub pad_left: u8,
    /// Zero-point columns added right of the input.
    pub pad_right: u8,
    /// Output clamp minimum (the output zero point for a fused ReLU, -128 for none).
    pub act_min: i8,
    /// Output clamp maximum.
    pub act_max: i8,
    /// Int8 weights, OHWI, `c_out * kh * kw * c_in` bytes.
    pub weights: Region,
    /// Per output channel [`CHANNEL_PARAMS_BYTES`]: bias, multiplier, shift (LE `i32`, offset
    /// a multiple of 4).
    pub params: Region,
    /// Optional second input (the observation map of the split head convolution).
    pub side: Option<SideInput>,
}

/// Residual add: `out = clamp(zp_out + rq(rq(a') * m_a) + rq(b') * m_b) ...)`, TFLite's scheme
/// with single rounding; see [`crate::nn::reference::add`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Add {
    /// First input tensor id.
    pub a: u16,
    /// Second input tensor id (same shape).
    pub b: u16,
    /// Rescale of `(a - zp_a) << 20` to the common scale (real `s_a / (2 max(s_a, s_b))`).
    pub a_multiplier: i32,
    /// Shift of `a_multiplier`.
    pub a_shift: i32,
    /// Rescale of `(b - zp_b) << 20` to the common scale.
    pub b_multiplier: i32,
    /// Shift of `b_multiplier`.
    pub b_shift: i32,
    /// Rescale of the sum to the output (real `2 max(s_a, s_b) / (2^20 s_out)`).
    pub out_multiplier: i32,
    /// Shift of `out_multiplier`.
    pub out_shift: i32,
    /// Output clamp minimum.
    pub act_min: i8,
    /// Output clamp maximum.
    pub act_max: i8,
}

/// One operation; its output is tensor `2 + index`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Op {
    /// Convolution (optionally with a side input).
    Conv2d(Conv2d),
    /// Residual add.
    Add(Add),
}

/// A complete network: tensor table and op list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Graph {
    /// Graph semantics version ([`GRAPH_VERSION`]).
    pub version: u16,
    /// Tensor table: depth input, observation input, then one output per op.
    pub tensors: heapless::Vec<TensorDesc, MAX_TENSORS>,
    /// Ops in execution order.
    pub ops: heapless::Vec<Op, MAX_OPS>,
}

/// What is wrong with a graph. `op` is the op index, `tensor` a tensor id.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraphError {
    /// The graph version is not [`GRAPH_VERSION`].
    UnsupportedGraphVersion {
        /// Version found.
        found: u16,
    },
    /// The graph has no op.
    Empty,
    /// The tensor table does not have `ops + 2` entries.
    TensorCount {
        /// `ops + 2`.
        expected: usize,
        /// Entries found.
        found: usize,
    },
    /// A tensor has a zero dimension or more than [`MAX_TENSOR_BYTES`] elements.
    BadShape {
        /// Tensor id.
        tensor: u16,
    },
    /// A scale is not finite and positive.
    BadScale {
        /// Tensor id.
        tensor: u16,
    },
    /// The depth or observation input does not have the contract shape.
    InputShape {
        /// Tensor id.
        tensor: u16,
    },
    /// The last tensor is not `3 x 5 x 35`.
    OutputShape,
    /// An op reads a tensor that is not produced before it (or does not exist).
    BadInput {
        /// Op index.
        op: u16,
        /// Tensor id read.
        tensor: u16,
    },
    /// Kernel size, stride or padding is unsupported.
    BadGeometry {
        /// Op index.
        op: u16,
    },
    /// The declared output shape is not what the op computes, or add inputs differ.
    ShapeMismatch {
        /// Op index.
        op: u16,
    },
    /// More than [`MAX_TAPS`] taps.
    TooManyTaps {
        /// Op index.
        op: u16,
    },
    /// A region lies outside the weight section.
    RegionOutOfBounds {
        /// Op index.
        op: u16,
    },
    /// A region has the wrong length for the op's shapes.
    RegionLength {
        /// Op index.
        op: u16,
        /// Bytes expected.
        expected: usize,
        /// Bytes found.
        found: usize,
    },
    /// An `i32` region's offset is not a multiple of 4.
    Misaligned {
        /// Op index.
        op: u16,
    },
    /// A weight is -128 (symmetric weights are in `[-127, 127]`).
    WeightOutOfRange {
        /// Op index.
        op: u16,
    },
    /// A multiplier is negative or a shift outside `[-31, 30]`.
    BadRequant {
        /// Op index.
        op: u16,
        /// Output channel (0 for an add).
        channel: u16,
    },
    /// A bias magnitude exceeds [`MAX_BIAS`].
    BiasOutOfRange {
        /// Op index.
        op: u16,
        /// Output channel.
        channel: u16,
    },
    /// `act_min > act_max`.
    BadActivation {
        /// Op index.
        op: u16,
    },
}

impl core::fmt::Display for GraphError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            GraphError::UnsupportedGraphVersion { found } => write!(
                f,
                "graph version {found} is not supported (this core runs version {GRAPH_VERSION})"
            ),
            GraphError::Empty => f.write_str("the graph has no op"),
            GraphError::TensorCount { expected, found } => write!(
                f,
                "the tensor table has {found} entries, expected {expected} (two inputs plus one \
                 output per op)"
            ),
            GraphError::BadShape { tensor } => write!(
                f,
                "tensor {tensor} has a zero dimension or more than {MAX_TENSOR_BYTES} elements"
            ),
            GraphError::BadScale { tensor } => {
                write!(
                    f,
                    "tensor {tensor} has a scale that is not finite and positive"
                )
            }
            GraphError::InputShape { tensor } if tensor == DEPTH_INPUT => write!(
                f,
                "the depth input (tensor {tensor}) is not {INPUT_HEIGHT} x {INPUT_WIDTH} x 1"
            ),
            GraphError::InputShape { tensor } => write!(
                f,
                "the observation input (tensor {tensor}) is not {GRID_ROWS} x {GRID_COLS} x \
                 {OBS_CHANNELS}"
            ),
            GraphError::OutputShape => write!(
                f,
                "the head output (last tensor) is not {GRID_ROWS} x {GRID_COLS} x {HEAD_CHANNELS}"
            ),
            GraphError::BadInput { op, tensor } => write!(
                f,
                "op {op} reads tensor {tensor}, which does not exist or is not produced before it"
            ),
            GraphError::BadGeometry { op } => {
                write!(
                    f,
                    "op {op} has an unsupported kernel size, stride or padding"
                )
            }
            GraphError::ShapeMismatch { op } => write!(
                f,
                "op {op} declares an output shape it does not compute, or its inputs differ in \
                 shape"
            ),
            GraphError::TooManyTaps { op } => {
                write!(f, "op {op} has more than {MAX_TAPS} kernel taps")
            }
            GraphError::RegionOutOfBounds { op } => {
                write!(
                    f,
                    "a weight region of op {op} lies outside the weight section"
                )
            }
            GraphError::RegionLength {
                op,
                expected,
                found,
            } => write!(
                f,
                "a weight region of op {op} is {found} bytes, its shapes need {expected}"
            ),
            GraphError::Misaligned { op } => write!(
                f,
                "an i32 region of op {op} starts at an offset that is not a multiple of 4"
            ),
            GraphError::WeightOutOfRange { op } => write!(
                f,
                "op {op} has a weight of -128 (symmetric int8 weights are in -127..=127)"
            ),
            GraphError::BadRequant { op, channel } => write!(
                f,
                "op {op}, output channel {channel}: negative multiplier or shift outside \
                 {SHIFT_MIN}..={SHIFT_MAX}"
            ),
            GraphError::BiasOutOfRange { op, channel } => write!(
                f,
                "op {op}, output channel {channel}: bias magnitude exceeds {MAX_BIAS}"
            ),
            GraphError::BadActivation { op } => write!(
                f,
                "op {op} has an activation minimum above its activation maximum"
            ),
        }
    }
}

impl core::error::Error for GraphError {}

/// Computed output size of one axis: `floor((n + pad - k) / s) + 1`.
pub fn conv_out_dim(n: usize, k: usize, stride: usize, pad: usize) -> Option<usize> {
    let padded = n.checked_add(pad)?;
    if stride == 0 || padded < k {
        return None;
    }
    Some((padded - k) / stride + 1)
}

fn read_i32(bytes: &[u8], index: usize) -> Option<i32> {
    let start = index.checked_mul(4)?;
    let b = bytes.get(start..start.checked_add(4)?)?;
    Some(i32::from_le_bytes([
        *b.first()?,
        *b.get(1)?,
        *b.get(2)?,
        *b.get(3)?,
    ]))
}

/// Per-output-channel `bias, multiplier, shift` of a [`Conv2d::params`] region.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct ChannelParams {
    /// Int32 bias at the accumulator scale `s_in * s_w[c]`.
    pub bias: i32,
    /// Q31 multiplier, `[0, 2^31)`.
    pub multiplier: i32,
    /// Shift, `[-31, 30]`.
    pub shift: i32,
}

impl ChannelParams {
    /// Little-endian encoding, [`CHANNEL_PARAMS_BYTES`] bytes.
    pub fn to_le_bytes(&self) -> [u8; CHANNEL_PARAMS_BYTES] {
        let mut out = [0u8; CHANNEL_PARAMS_BYTES];
        for (dst, v) in out
            .chunks_exact_mut(4)
            .zip([self.bias, self.multiplier, self.shift])
        {
            dst.copy_from_slice(&v.to_le_bytes());
        }
        out
    }
}

/// A borrowed table of [`ChannelParams`] in their little-endian encoding.
#[derive(Clone, Copy, Debug)]
pub struct ParamTable<'a>(pub &'a [u8]);

impl ParamTable<'_> {
    /// Parameters of output channel `c`, if present.
    #[inline]
    pub fn get(&self, c: usize) -> Option<ChannelParams> {
        let base = c.checked_mul(3)?;
        Some(ChannelParams {
            bias: read_i32(self.0, base)?,
            multiplier: read_i32(self.0, base + 1)?,
            shift: read_i32(self.0, base + 2)?,
        })
    }
    /// Channels in the table.
    pub fn len(&self) -> usize {
        self.0.len() / CHANNEL_PARAMS_BYTES
    }
    /// `true` if the table is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A borrowed table of little-endian `i32` (side-input multipliers).
#[derive(Clone, Copy, Debug)]
pub struct I32Table<'a>(pub &'a [u8]);

impl I32Table<'_> {
    /// Entry `i`, if present.
    #[inline]
    pub fn get(&self, i: usize) -> Option<i32> {
        read_i32(self.0, i)
    }
}

fn shape(t: &TensorDesc) -> (usize, usize, usize) {
    (t.height as usize, t.width as usize, t.channels as usize)
}

fn requant_ok(multiplier: i32, shift: i32) -> bool {
    multiplier >= 0 && (SHIFT_MIN..=SHIFT_MAX).contains(&shift)
}

impl Graph {
    /// An empty graph of the current version with the two contract inputs.
    pub fn new(depth: QuantParams, obs: QuantParams) -> Self {
        let mut tensors = heapless::Vec::new();
        // Capacity is MAX_TENSORS >= 2: these pushes cannot fail.
        let _ = tensors.push(TensorDesc {
            height: INPUT_HEIGHT as u16,
            width: INPUT_WIDTH as u16,
            channels: 1,
            quant: depth,
        });
        let _ = tensors.push(TensorDesc {
            height: GRID_ROWS as u16,
            width: GRID_COLS as u16,
            channels: OBS_CHANNELS as u16,
            quant: obs,
        });
        Graph {
            version: GRAPH_VERSION,
            tensors,
            ops: heapless::Vec::new(),
        }
    }

    /// Tensor `id`.
    pub fn tensor(&self, id: u16) -> Option<&TensorDesc> {
        self.tensors.get(id as usize)
    }

    /// Id of the head output tensor (the last one).
    pub fn output_id(&self) -> u16 {
        (self.tensors.len().saturating_sub(1)) as u16
    }

    /// Multiply-accumulates of one inference (convolutions only).
    pub fn macs(&self) -> u64 {
        let mut total = 0u64;
        for (i, op) in self.ops.iter().enumerate() {
            if let (Op::Conv2d(c), Some(out)) = (op, self.tensors.get(i + 2)) {
                // Saturating: `macs` may be called on an unvalidated graph.
                let k = u64::from(c.kernel_h).saturating_mul(u64::from(c.kernel_w));
                let mut cin = self.tensor(c.input).map_or(0, |t| u64::from(t.channels));
                if let Some(s) = &c.side {
                    cin = cin
                        .saturating_add(self.tensor(s.input).map_or(0, |t| u64::from(t.channels)));
                }
                let macs = (out.len() as u64).saturating_mul(k).saturating_mul(cin);
                total = total.saturating_add(macs);
            }
        }
        total
    }

    /// Number of weights and biases.
    pub fn parameters(&self) -> u64 {
        let mut total = 0u64;
        for op in &self.ops {
            if let Op::Conv2d(c) = op {
                total = total
                    .saturating_add(u64::from(c.weights.len))
                    .saturating_add(u64::from(c.params.len) / CHANNEL_PARAMS_BYTES as u64);
                if let Some(s) = &c.side {
                    total = total.saturating_add(u64::from(s.weights.len));
                }
            }
        }
        total
    }

    /// Checks the graph against the contract and the weight section: versions, shapes,
    /// connectivity, regions (bounds, lengths, alignment) and every weight, bias, multiplier
    /// and shift value. After `Ok`, the executor cannot index out of bounds or overflow.
    pub fn validate(&self, weights: &[u8]) -> Result<(), GraphError> {
        if self.version != GRAPH_VERSION {
            return Err(GraphError::UnsupportedGraphVersion {
                found: self.version,
            });
        }
        if self.ops.is_empty() {
            return Err(GraphError::Empty);
        }
        let expected = self.ops.len() + 2;
        if self.tensors.len() != expected {
            return Err(GraphError::TensorCount {
                expected,
                found: self.tensors.len(),
            });
        }
        for (id, t) in self.tensors.iter().enumerate() {
            let id = id as u16;
            let n = t.height as u64 * t.width as u64 * t.channels as u64;
            if n == 0 || n > MAX_TENSOR_BYTES as u64 {
                return Err(GraphError::BadShape { tensor: id });
            }
            if !(t.quant.scale.is_finite() && t.quant.scale > 0.0) {
                return Err(GraphError::BadScale { tensor: id });
            }
        }
        let depth = self.tensor(DEPTH_INPUT).ok_or(GraphError::Empty)?;
        if shape(depth) != (INPUT_HEIGHT, INPUT_WIDTH, 1) {
            return Err(GraphError::InputShape {
                tensor: DEPTH_INPUT,
            });
        }
        let obs = self.tensor(OBS_INPUT).ok_or(GraphError::Empty)?;
        if shape(obs) != (GRID_ROWS, GRID_COLS, OBS_CHANNELS) {
            return Err(GraphError::InputShape { tensor: OBS_INPUT });
        }
        let out = self.tensor(self.output_id()).ok_or(GraphError::Empty)?;
        if shape(out) != (GRID_ROWS, GRID_COLS, HEAD_CHANNELS)
            || out.len() != N_ANCHORS * HEAD_CHANNELS
        {
            return Err(GraphError::OutputShape);
        }
        for (i, op) in self.ops.iter().enumerate() {
            self.validate_op(i, op, weights)?;
        }
        Ok(())
    }

    fn input_of(&self, op: u16, tensor: u16) -> Result<&TensorDesc, GraphError> {
        if tensor >= op + 2 {
            return Err(GraphError::BadInput { op, tensor });
        }
        self.tensor(tensor)
            .ok_or(GraphError::BadInput { op, tensor })
    }

    fn validate_op(&self, index: usize, op: &Op, weights: &[u8]) -> Result<(), GraphError> {
        let i = index as u16;
        let out = self.tensor(i + 2).ok_or(GraphError::TensorCount {
            expected: self.ops.len() + 2,
            found: self.tensors.len(),
        })?;
        match op {
            Op::Conv2d(c) => {
                let input = self.input_of(i, c.input)?;
                let (kh, kw, s) = (c.kernel_h as usize, c.kernel_w as usize, c.stride as usize);
                if kh == 0
                    || kw == 0
                    || !(1..=2).contains(&s)
                    || c.pad_top as usize >= kh
                    || c.pad_bottom as usize >= kh
                    || c.pad_left as usize >= kw
                    || c.pad_right as usize >= kw
                {
                    return Err(GraphError::BadGeometry { op: i });
                }
                if c.act_min > c.act_max {
                    return Err(GraphError::BadActivation { op: i });
                }
                let oh = conv_out_dim(
                    input.height as usize,
                    kh,
                    s,
                    c.pad_top as usize + c.pad_bottom as usize,
                );
                let ow = conv_out_dim(
                    input.width as usize,
                    kw,
                    s,
                    c.pad_left as usize + c.pad_right as usize,
                );
                if oh != Some(out.height as usize) || ow != Some(out.width as usize) {
                    return Err(GraphError::ShapeMismatch { op: i });
                }
                let cout = out.channels as usize;
                let taps = kh * kw * input.channels as usize; // <= 255 * 255 * 65535 < 2^32
                if taps > MAX_TAPS {
                    return Err(GraphError::TooManyTaps { op: i });
                }
                // cout * taps <= 65535 * 16384 < 2^30.
                check_weights(i, c.weights, cout * taps, weights)?;
                let params = check_region(i, c.params, cout * CHANNEL_PARAMS_BYTES, true, weights)?;
                let table = ParamTable(params);
                for ch in 0..cout {
                    let p = table
                        .get(ch)
                        .ok_or(GraphError::RegionOutOfBounds { op: i })?;
                    if !requant_ok(p.multiplier, p.shift) {
                        return Err(GraphError::BadRequant {
                            op: i,
                            channel: ch as u16,
                        });
                    }
                    if p.bias.unsigned_abs() > MAX_BIAS as u32 {
                        return Err(GraphError::BiasOutOfRange {
                            op: i,
                            channel: ch as u16,
                        });
                    }
                }
                if let Some(side) = &c.side {
                    let st = self.input_of(i, side.input)?;
                    if st.height != input.height || st.width != input.width {
                        return Err(GraphError::ShapeMismatch { op: i });
                    }
                    let side_taps = kh * kw * st.channels as usize;
                    if side_taps > MAX_TAPS {
                        return Err(GraphError::TooManyTaps { op: i });
                    }
                    check_weights(i, side.weights, cout * side_taps, weights)?;
                    let mults =
                        I32Table(check_region(i, side.multipliers, cout * 4, true, weights)?);
                    for ch in 0..cout {
                        let m = mults
                            .get(ch)
                            .ok_or(GraphError::RegionOutOfBounds { op: i })?;
                        if m < 0 {
                            return Err(GraphError::BadRequant {
                                op: i,
                                channel: ch as u16,
                            });
                        }
                    }
                }
            }
            Op::Add(a) => {
                let ta = self.input_of(i, a.a)?;
                let tb = self.input_of(i, a.b)?;
                if shape(ta) != shape(out) || shape(tb) != shape(out) {
                    return Err(GraphError::ShapeMismatch { op: i });
                }
                if a.act_min > a.act_max {
                    return Err(GraphError::BadActivation { op: i });
                }
                for (m, s) in [
                    (a.a_multiplier, a.a_shift),
                    (a.b_multiplier, a.b_shift),
                    (a.out_multiplier, a.out_shift),
                ] {
                    if !requant_ok(m, s) {
                        return Err(GraphError::BadRequant { op: i, channel: 0 });
                    }
                }
            }
        }
        Ok(())
    }
}

fn check_region(
    op: u16,
    r: Region,
    expected: usize,
    aligned: bool,
    weights: &[u8],
) -> Result<&[u8], GraphError> {
    if r.len as usize != expected {
        return Err(GraphError::RegionLength {
            op,
            expected,
            found: r.len as usize,
        });
    }
    if aligned && !r.offset.is_multiple_of(4) {
        return Err(GraphError::Misaligned { op });
    }
    r.get(weights).ok_or(GraphError::RegionOutOfBounds { op })
}

fn check_weights(op: u16, r: Region, expected: usize, weights: &[u8]) -> Result<(), GraphError> {
    let w = check_region(op, r, expected, false, weights)?;
    if w.contains(&0x80) {
        return Err(GraphError::WeightOutOfRange { op });
    }
    Ok(())
}
