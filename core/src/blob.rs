//! The weights blob: a validated, zero-copy container for one network.
//!
//! # Layout (all integers little-endian)
//!
//! | bytes | content |
//! |---|---|
//! | `0..4` | magic `b"YOPB"` |
//! | `4..6` | format version `u16` ([`FORMAT_VERSION`]) |
//! | `6..8` | flags `u16`, must be 0 |
//! | `8..12` | header length `H`, `u32` |
//! | `12..16` | weight section length `W`, `u32` |
//! | `16..20` | CRC-32 (IEEE 802.3, as zlib/PNG) of bytes `20..end` |
//! | `20..20+H` | header: the [`Graph`] in postcard |
//! | up to the next multiple of 4 | zero padding |
//! | `W` bytes | weight section: int8 weights, `i32` bias/multiplier/shift tables |
//! | with flag [`FLAG_KNOWN_ANSWER`]: `8 + align4(N)` bytes | the known answer: seed `u32`, head length `N` `u32`, the `N` int8 head bytes, zero padding |
//!
//! The only flag is [`FLAG_KNOWN_ANSWER`]: the blob ends with the int8 head output the network
//! gave, when it was written, for the input [`crate::self_test::input`] makes from the seed
//! (the boot self-test, [`Model::self_test`]). `N` must be the head output's length.
//!
//! The blob length must be exactly `align4(20 + H) + W`, plus the known answer's bytes. The weight section starts 4-aligned
//! relative to the blob, and every `i32` table in it is 4-aligned relative to the section, so a
//! 4-aligned blob has naturally aligned tables (the loader still reads them with
//! `from_le_bytes`, so alignment of the blob itself is not required).
//!
//! [`Model::from_bytes`] checks all of it, then the graph ([`Graph::validate`]: shapes,
//! connectivity, regions, values) and plans the arena. The weight bytes stay borrowed from the
//! input slice (typically `include_bytes!` in flash). [`write_into`] and [`ModelBuilder`] write
//! blobs without allocation; they are what the host quantizer and the tests use.

use crate::config::{HEAD_CHANNELS, N_ANCHORS, OBS_CHANNELS};
use crate::nn::arena::{self, ArenaError, Lifetime};
use crate::nn::exec::{self, Kernels, RunError};
use crate::nn::graph::{
    conv_out_dim, Add, ChannelParams, Conv2d, Graph, GraphError, Op, QuantParams, Region,
    SideInput, TensorDesc, MAX_TENSORS, OBS_INPUT,
};
use crate::nn::requantize::{quantize_multiplier, quantize_multiplier_pair};

/// Magic bytes at the start of every blob.
pub const MAGIC: [u8; 4] = *b"YOPB";
/// Blob container version understood by this loader.
pub const FORMAT_VERSION: u16 = 1;
/// Bytes of the fixed prefix before the postcard header.
pub const PREFIX_BYTES: usize = 20;

/// Flags bit: the blob ends with a known answer for the boot self-test.
pub const FLAG_KNOWN_ANSWER: u16 = 1;

const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Why a blob (or a graph given to the builder) was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlobError {
    /// Shorter than the fixed prefix.
    TooShort {
        /// Bytes given.
        len: usize,
    },
    /// The first four bytes are not [`MAGIC`].
    BadMagic,
    /// The container version is not [`FORMAT_VERSION`].
    UnsupportedVersion {
        /// Version found.
        found: u16,
    },
    /// Reserved flags are set.
    BadFlags {
        /// Flags found.
        found: u16,
    },
    /// The blob length does not match the lengths in the prefix.
    LengthMismatch {
        /// Length the prefix implies.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// The CRC-32 does not match.
    CrcMismatch {
        /// CRC stored in the prefix.
        stored: u32,
        /// CRC of the bytes.
        computed: u32,
    },
    /// Padding between header and weights, or after the known answer, is not zero.
    NonZeroPadding,
    /// The known answer's length is not the head output's.
    KnownAnswerLength {
        /// Bytes of the head output.
        expected: usize,
        /// Bytes the blob states.
        found: usize,
    },
    /// The postcard header does not decode (or exceeds the op/tensor capacity).
    HeaderDecode,
    /// The postcard header is shorter than its declared length.
    TrailingHeaderBytes,
    /// The graph is invalid.
    Graph(GraphError),
    /// The arena plan failed.
    Arena(ArenaError),
    /// The output buffer of a writer is too small.
    BufferTooSmall {
        /// Bytes needed (or a lower bound).
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// The builder reached [`crate::nn::graph::MAX_OPS`].
    TooManyOps,
    /// A builder argument is invalid (unknown tensor, bad scale, shape).
    BadArgument,
}

impl From<GraphError> for BlobError {
    fn from(e: GraphError) -> Self {
        BlobError::Graph(e)
    }
}

impl core::fmt::Display for BlobError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            BlobError::TooShort { len } => write!(
                f,
                "weights blob is {len} bytes, shorter than its {PREFIX_BYTES}-byte prefix"
            ),
            BlobError::BadMagic => f.write_str("weights blob does not start with the magic YOPB"),
            BlobError::UnsupportedVersion { found } => write!(
                f,
                "weights blob format version {found} is not supported (this loader reads \
                 version {FORMAT_VERSION})"
            ),
            BlobError::BadFlags { found } => {
                write!(f, "weights blob sets reserved flags {found:#06x}")
            }
            BlobError::LengthMismatch { expected, found } => write!(
                f,
                "weights blob is {found} bytes, but its prefix implies {expected} bytes"
            ),
            BlobError::CrcMismatch { stored, computed } => write!(
                f,
                "weights blob CRC-32 mismatch: stored {stored:#010x}, computed {computed:#010x}"
            ),
            BlobError::NonZeroPadding => f.write_str(
                "weights blob padding (after the header or after the known answer) is not zero",
            ),
            BlobError::KnownAnswerLength { expected, found } => write!(
                f,
                "weights blob known answer is {found} bytes, the head output is {expected}"
            ),
            BlobError::HeaderDecode => f.write_str(
                "weights blob header does not decode, or has more ops or tensors than the core \
                 holds",
            ),
            BlobError::TrailingHeaderBytes => {
                f.write_str("weights blob header is shorter than its declared length")
            }
            BlobError::Graph(g) => write!(f, "weights blob graph is invalid: {g}"),
            BlobError::Arena(a) => write!(f, "weights blob arena planning failed: {a}"),
            BlobError::BufferTooSmall { need, have } => write!(
                f,
                "blob output buffer too small: need {need} bytes, have {have}"
            ),
            BlobError::TooManyOps => write!(
                f,
                "model builder reached the limit of {} ops",
                crate::nn::graph::MAX_OPS
            ),
            BlobError::BadArgument => f.write_str(
                "model builder argument is invalid (unknown tensor, bad scale or bad shape)",
            ),
        }
    }
}

impl core::error::Error for BlobError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            BlobError::Graph(g) => Some(g),
            BlobError::Arena(a) => Some(a),
            _ => None,
        }
    }
}

fn align4(n: usize) -> Option<usize> {
    n.checked_add(3).map(|v| v & !3)
}

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes([*b.get(at)?, *b.get(at + 1)?]))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes([
        *b.get(at)?,
        *b.get(at + 1)?,
        *b.get(at + 2)?,
        *b.get(at + 3)?,
    ]))
}

/// A validated network, ready to run. Weight bytes are borrowed from the blob.
#[derive(Clone, Debug)]
pub struct Model<'a> {
    graph: Graph,
    weights: &'a [u8],
    known_answer: Option<KnownAnswer<'a>>,
    offsets: [u32; MAX_TENSORS],
    arena_bytes: usize,
}

impl<'a> Model<'a> {
    /// Parses and validates a blob (see the [module documentation](self)).
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Model<'a>, BlobError> {
        if bytes.len() < PREFIX_BYTES {
            return Err(BlobError::TooShort { len: bytes.len() });
        }
        let short = BlobError::TooShort { len: bytes.len() };
        if bytes.get(0..4) != Some(&MAGIC[..]) {
            return Err(BlobError::BadMagic);
        }
        let version = u16_at(bytes, 4).ok_or(short)?;
        if version != FORMAT_VERSION {
            return Err(BlobError::UnsupportedVersion { found: version });
        }
        let flags = u16_at(bytes, 6).ok_or(short)?;
        if flags & !FLAG_KNOWN_ANSWER != 0 {
            return Err(BlobError::BadFlags { found: flags });
        }
        let header_len = u32_at(bytes, 8).ok_or(short)? as usize;
        let weights_len = u32_at(bytes, 12).ok_or(short)? as usize;
        let stored = u32_at(bytes, 16).ok_or(short)?;
        let header_end = PREFIX_BYTES.checked_add(header_len);
        let weights_start = header_end.and_then(align4);
        let weights_end = weights_start.and_then(|s| s.checked_add(weights_len));
        // The known answer's length field, where the blob is long enough to hold it (a blob too
        // short for it fails the length check below).
        let answer_len = match weights_end {
            Some(end) if flags & FLAG_KNOWN_ANSWER != 0 => {
                let n = end.checked_add(4).and_then(|at| u32_at(bytes, at));
                n.and_then(|n| align4(n as usize)?.checked_add(KNOWN_ANSWER_PREFIX))
            }
            _ => Some(0),
        };
        let expected = weights_end
            .zip(answer_len)
            .and_then(|(e, a)| e.checked_add(a));
        let (Some(header_end), Some(weights_start), Some(weights_end), Some(expected)) =
            (header_end, weights_start, weights_end, expected)
        else {
            return Err(BlobError::LengthMismatch {
                expected: usize::MAX,
                found: bytes.len(),
            });
        };
        if expected != bytes.len() {
            return Err(BlobError::LengthMismatch {
                expected,
                found: bytes.len(),
            });
        }
        let body = bytes.get(PREFIX_BYTES..).ok_or(short)?;
        let computed = CRC32.checksum(body);
        if computed != stored {
            return Err(BlobError::CrcMismatch { stored, computed });
        }
        let pad = bytes.get(header_end..weights_start).ok_or(short)?;
        if pad.iter().any(|&b| b != 0) {
            return Err(BlobError::NonZeroPadding);
        }
        let header = bytes.get(PREFIX_BYTES..header_end).ok_or(short)?;
        let weights = bytes.get(weights_start..weights_end).ok_or(short)?;
        let (graph, rest) =
            postcard::take_from_bytes::<Graph>(header).map_err(|_| BlobError::HeaderDecode)?;
        if !rest.is_empty() {
            return Err(BlobError::TrailingHeaderBytes);
        }
        let mut model = Self::from_graph(graph, weights)?;
        if flags & FLAG_KNOWN_ANSWER != 0 {
            let answer = bytes.get(weights_end..).ok_or(short)?;
            model.known_answer = Some(KnownAnswer::parse(answer, model.head_len())?);
        }
        Ok(model)
    }

    /// Validates a graph and its weight section directly (no container), e.g. on the host
    /// before writing a blob.
    pub fn from_graph(graph: Graph, weights: &'a [u8]) -> Result<Model<'a>, BlobError> {
        graph.validate(weights)?;
        let (offsets, arena_bytes) = plan_arena(&graph)?;
        Ok(Model {
            graph,
            weights,
            known_answer: None,
            offsets,
            arena_bytes,
        })
    }

    /// The known answer of the boot self-test, where the blob has one ([`FLAG_KNOWN_ANSWER`]).
    pub fn known_answer(&self) -> Option<&KnownAnswer<'a>> {
        self.known_answer.as_ref()
    }

    /// Bytes of the int8 head output tensor.
    pub fn head_len(&self) -> usize {
        self.graph
            .tensor(self.graph.output_id())
            .map_or(0, |t| t.len())
    }

    /// Arena bytes [`Model::run`] needs: the greedy lifetime plan of all activation tensors
    /// except the caller's depth input.
    pub fn arena_bytes(&self) -> usize {
        self.arena_bytes
    }

    /// Checks an arena length against [`Model::arena_bytes`].
    pub fn check_arena(&self, have: usize) -> Result<(), RunError> {
        if have < self.arena_bytes {
            return Err(RunError::ArenaTooSmall {
                need: self.arena_bytes,
                have,
            });
        }
        Ok(())
    }

    /// The graph.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The weight section.
    pub fn weights(&self) -> &'a [u8] {
        self.weights
    }

    /// Arena offset of tensor `id` (meaningless for the depth input, id 0).
    pub fn tensor_offset(&self, id: u16) -> Option<usize> {
        self.offsets.get(id as usize).map(|&o| o as usize)
    }

    /// Quantization of the depth input (`real = depth / max_depth` in `[0, 1]`).
    pub fn depth_quant(&self) -> QuantParams {
        self.graph.tensors.first().map_or(
            QuantParams {
                scale: 1.0,
                zero_point: 0,
            },
            |t| t.quant,
        )
    }

    /// Quantization of the observation map input.
    pub fn obs_quant(&self) -> QuantParams {
        self.graph
            .tensor(OBS_INPUT)
            .map_or(self.depth_quant(), |t| t.quant)
    }

    /// Quantization of the head output.
    pub fn output_quant(&self) -> QuantParams {
        self.graph
            .tensor(self.graph.output_id())
            .map_or(self.depth_quant(), |t| t.quant)
    }

    /// Multiply-accumulates per inference.
    pub fn macs(&self) -> u64 {
        self.graph.macs()
    }

    /// Runs one inference with the fast kernels.
    ///
    /// `depth_q`: the 96 x 160 depth image, row-major, quantized with [`Model::depth_quant`]
    /// (see [`crate::preprocess`]). `obs`: the observation map, cell-major (`k = row * 5 +
    /// col`), channels `v_p, a_p, g_p`. `out`: the raw head, HWC, index `k * 35 + ch`.
    pub fn run(
        &self,
        arena: &mut [u8],
        depth_q: &[i8],
        obs: &[[f32; OBS_CHANNELS]; N_ANCHORS],
        out: &mut [f32; N_ANCHORS * HEAD_CHANNELS],
    ) -> Result<(), RunError> {
        self.run_with(Kernels::Fast, arena, depth_q, obs, out)
    }

    /// [`Model::run`] with a chosen kernel set.
    pub fn run_with(
        &self,
        kernels: Kernels,
        arena: &mut [u8],
        depth_q: &[i8],
        obs: &[[f32; OBS_CHANNELS]; N_ANCHORS],
        out: &mut [f32; N_ANCHORS * HEAD_CHANNELS],
    ) -> Result<(), RunError> {
        exec::run(&self.plan(), arena, depth_q, obs, out, kernels, None)
    }

    /// [`Model::run_with`], calling `observer(tensor_id, desc, data)` after the observation
    /// map is quantized and after every op: per-layer comparisons (SQNR) on the host.
    pub fn run_traced(
        &self,
        kernels: Kernels,
        arena: &mut [u8],
        depth_q: &[i8],
        obs: &[[f32; OBS_CHANNELS]; N_ANCHORS],
        out: &mut [f32; N_ANCHORS * HEAD_CHANNELS],
        observer: &mut dyn FnMut(u16, &TensorDesc, &[i8]),
    ) -> Result<(), RunError> {
        exec::run(
            &self.plan(),
            arena,
            depth_q,
            obs,
            out,
            kernels,
            Some(observer),
        )
    }

    /// The int8 head output of the last inference in `arena` (the bytes the known answer
    /// holds), or `None` for an arena shorter than the model's.
    pub fn head_output<'b>(&self, arena: &'b [u8]) -> Option<&'b [u8]> {
        let start = self.tensor_offset(self.graph.output_id())?;
        arena.get(start..start.checked_add(self.head_len())?)
    }

    fn plan(&self) -> exec::Plan<'_> {
        exec::Plan {
            graph: &self.graph,
            weights: self.weights,
            offsets: &self.offsets,
            arena_bytes: self.arena_bytes,
        }
    }
}

/// The CRC-32 a blob stores at bytes `16..20`: of `blob[20..]` (`None` for a blob shorter than
/// its prefix). For tools that patch a blob and must reseal it.
pub fn checksum(blob: &[u8]) -> Option<u32> {
    blob.get(PREFIX_BYTES..).map(|body| CRC32.checksum(body))
}

/// Bytes of the known answer before its head bytes: seed and length.
pub const KNOWN_ANSWER_PREFIX: usize = 8;

/// The boot self-test's known answer, borrowed from the blob ([`FLAG_KNOWN_ANSWER`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KnownAnswer<'a> {
    /// Seed of the input ([`crate::self_test::input`]).
    pub seed: u32,
    /// The int8 head output (HWC, as [`Model::head_output`]) the network gave for that input
    /// when the blob was written.
    pub head: &'a [u8],
}

impl<'a> KnownAnswer<'a> {
    /// Parses the known answer at the end of a blob whose length has been checked.
    fn parse(bytes: &'a [u8], head_len: usize) -> Result<KnownAnswer<'a>, BlobError> {
        let short = BlobError::TooShort { len: bytes.len() };
        let seed = u32_at(bytes, 0).ok_or(short)?;
        let n = u32_at(bytes, 4).ok_or(short)? as usize;
        if n != head_len {
            return Err(BlobError::KnownAnswerLength {
                expected: head_len,
                found: n,
            });
        }
        let end = KNOWN_ANSWER_PREFIX.checked_add(n).ok_or(short)?;
        let head = bytes.get(KNOWN_ANSWER_PREFIX..end).ok_or(short)?;
        let pad = bytes.get(end..).ok_or(short)?;
        if pad.iter().any(|&b| b != 0) {
            return Err(BlobError::NonZeroPadding);
        }
        Ok(KnownAnswer { seed, head })
    }
}

/// Tensor lifetimes of a validated graph, planned into arena offsets.
fn plan_arena(graph: &Graph) -> Result<([u32; MAX_TENSORS], usize), BlobError> {
    let n_ops = graph.ops.len();
    let n = graph.tensors.len();
    let mut life = [Lifetime::default(); MAX_TENSORS];
    for (id, (l, t)) in life.iter_mut().zip(&graph.tensors).enumerate() {
        // Tensor 0 is the caller's depth input: not in the arena.
        let size = if id == 0 { 0 } else { t.len() };
        let first = id.saturating_sub(2) as u16;
        *l = Lifetime {
            size,
            first,
            last: first,
        };
    }
    let mut touch = |id: u16, step: usize| {
        if let Some(l) = life.get_mut(id as usize) {
            l.last = l.last.max(step as u16);
        }
    };
    for (i, op) in graph.ops.iter().enumerate() {
        match op {
            Op::Conv2d(c) => {
                touch(c.input, i);
                if let Some(s) = &c.side {
                    touch(s.input, i);
                }
            }
            Op::Add(a) => {
                touch(a.a, i);
                touch(a.b, i);
            }
        }
    }
    // The head output is read after the last op (dequantization).
    touch(graph.output_id(), n_ops);
    let mut offsets = [0usize; MAX_TENSORS];
    let mut order = [0u16; MAX_TENSORS];
    let lifetimes = life
        .get(..n)
        .ok_or(BlobError::Arena(ArenaError::Capacity))?;
    let need = arena::plan(lifetimes, &mut offsets, &mut order).map_err(BlobError::Arena)?;
    let mut out = [0u32; MAX_TENSORS];
    for (o, &v) in out.iter_mut().zip(&offsets) {
        *o = u32::try_from(v).map_err(|_| BlobError::Arena(ArenaError::Overflow))?;
    }
    Ok((out, need))
}

/// OHWI weight count `out_c * kh * kw * in_c`; [`BlobError::BadArgument`] where it would
/// overflow `usize` (reachable on 32-bit targets: `u16` channels and `u8` kernels).
pub(crate) fn weight_count(
    out_c: usize,
    kh: usize,
    kw: usize,
    in_c: usize,
) -> Result<usize, BlobError> {
    out_c
        .checked_mul(kh)
        .and_then(|v| v.checked_mul(kw))
        .and_then(|v| v.checked_mul(in_c))
        .ok_or(BlobError::BadArgument)
}

/// `dst.copy_from_slice(src)` without the length panic.
pub(crate) fn copy_exact(dst: &mut [u8], src: &[u8]) -> Result<(), BlobError> {
    if dst.len() != src.len() {
        return Err(BlobError::BadArgument);
    }
    dst.copy_from_slice(src);
    Ok(())
}

/// Bytes [`write_into`] will produce for `graph` and a weight section of `weights_len` bytes.
pub fn encoded_len(graph: &Graph, weights_len: usize) -> Result<usize, BlobError> {
    let header = postcard::serialize_with_flavor(graph, postcard::ser_flavors::Size::default())
        .map_err(|_| BlobError::HeaderDecode)?;
    PREFIX_BYTES
        .checked_add(header)
        .and_then(align4)
        .and_then(|s| s.checked_add(weights_len))
        .ok_or(BlobError::BadArgument)
}

/// Writes a blob for `graph` and its weight section into `out`; returns the bytes written.
/// The result is checked with [`Model::from_bytes`] before returning, so a writer never
/// produces a blob the loader rejects.
pub fn write_into(out: &mut [u8], graph: &Graph, weights: &[u8]) -> Result<usize, BlobError> {
    let total = encoded_len(graph, weights.len())?;
    if out.len() < total {
        return Err(BlobError::BufferTooSmall {
            need: total,
            have: out.len(),
        });
    }
    let out = out.get_mut(..total).ok_or(BlobError::BadArgument)?;
    out.fill(0);
    let header_len = {
        let dst = out.get_mut(PREFIX_BYTES..).ok_or(BlobError::BadArgument)?;
        postcard::to_slice(graph, dst)
            .map_err(|_| BlobError::BadArgument)?
            .len()
    };
    let weights_start = PREFIX_BYTES
        .checked_add(header_len)
        .and_then(align4)
        .ok_or(BlobError::BadArgument)?;
    // `encoded_len` sized `out` from the same header, so the tail is exactly the weights; a
    // mismatch (a postcard that serializes differently twice) is an error, not a panic.
    copy_exact(
        out.get_mut(weights_start..).ok_or(BlobError::BadArgument)?,
        weights,
    )?;
    let weights_len = u32::try_from(weights.len()).map_err(|_| BlobError::BadArgument)?;
    let header_len32 = u32::try_from(header_len).map_err(|_| BlobError::BadArgument)?;
    let prefix = out.get_mut(..16).ok_or(BlobError::BadArgument)?;
    let fields: [&[u8]; 5] = [
        &MAGIC,
        &FORMAT_VERSION.to_le_bytes(),
        &0u16.to_le_bytes(),
        &header_len32.to_le_bytes(),
        &weights_len.to_le_bytes(),
    ];
    let mut at = 0;
    for f in fields {
        prefix
            .get_mut(at..at + f.len())
            .ok_or(BlobError::BadArgument)?
            .copy_from_slice(f);
        at += f.len();
    }
    let crc = CRC32.checksum(out.get(PREFIX_BYTES..).ok_or(BlobError::BadArgument)?);
    out.get_mut(16..20)
        .ok_or(BlobError::BadArgument)?
        .copy_from_slice(&crc.to_le_bytes());
    Model::from_bytes(out)?;
    Ok(total)
}

/// Appends weight data to a caller-owned buffer, returning [`Region`]s.
#[derive(Debug)]
pub struct WeightWriter<'b> {
    buf: &'b mut [u8],
    len: usize,
}

impl<'b> WeightWriter<'b> {
    /// An empty section over `buf`.
    pub fn new(buf: &'b mut [u8]) -> Self {
        WeightWriter { buf, len: 0 }
    }

    /// Bytes written so far.
    pub fn bytes(&self) -> &[u8] {
        self.buf.get(..self.len).unwrap_or(&[])
    }

    fn push_with(
        &mut self,
        align: usize,
        n: usize,
        mut fill: impl FnMut(&mut [u8]),
    ) -> Result<Region, BlobError> {
        let start = self
            .len
            .checked_next_multiple_of(align)
            .ok_or(BlobError::BadArgument)?;
        let end = start.checked_add(n).ok_or(BlobError::BadArgument)?;
        let have = self.buf.len();
        let dst = self
            .buf
            .get_mut(self.len..end)
            .ok_or(BlobError::BufferTooSmall { need: end, have })?;
        dst.fill(0);
        fill(dst.get_mut(start - self.len..).unwrap_or(&mut []));
        self.len = end;
        Ok(Region {
            offset: u32::try_from(start).map_err(|_| BlobError::BadArgument)?,
            len: u32::try_from(n).map_err(|_| BlobError::BadArgument)?,
        })
    }

    /// Appends int8 weights (no alignment).
    pub fn push_i8(&mut self, values: &[i8]) -> Result<Region, BlobError> {
        self.push_i8_iter(values.len(), values.iter().copied())
    }

    /// Appends exactly `n` int8 weights taken from `values` (no alignment); fails without
    /// writing anything if `values` yields fewer than `n`.
    pub fn push_i8_iter(
        &mut self,
        n: usize,
        values: impl IntoIterator<Item = i8>,
    ) -> Result<Region, BlobError> {
        let before = self.len;
        let mut count = 0usize;
        let mut values = values.into_iter();
        let r = self.push_with(1, n, |dst| {
            for (d, v) in dst.iter_mut().zip(values.by_ref()) {
                *d = v as u8;
                count += 1;
            }
        })?;
        if count != n {
            self.len = before;
            return Err(BlobError::BadArgument);
        }
        Ok(r)
    }

    /// Appends little-endian `i32` values, 4-aligned.
    pub fn push_i32(&mut self, values: &[i32]) -> Result<Region, BlobError> {
        let n = values.len().checked_mul(4).ok_or(BlobError::BadArgument)?;
        self.push_with(4, n, |dst| {
            for (d, v) in dst.chunks_exact_mut(4).zip(values) {
                d.copy_from_slice(&v.to_le_bytes());
            }
        })
    }

    /// Appends a per-channel parameter table, 4-aligned.
    pub fn push_params(&mut self, values: &[ChannelParams]) -> Result<Region, BlobError> {
        let n = values.len().checked_mul(12).ok_or(BlobError::BadArgument)?;
        self.push_with(4, n, |dst| {
            for (d, v) in dst.chunks_exact_mut(12).zip(values) {
                d.copy_from_slice(&v.to_le_bytes());
            }
        })
    }
}

/// Kernel geometry and activation of a convolution for [`ModelBuilder::conv`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvSpec {
    /// Kernel rows.
    pub kernel_h: u8,
    /// Kernel columns.
    pub kernel_w: u8,
    /// Stride (1 or 2).
    pub stride: u8,
    /// Padding `[top, bottom, left, right]`.
    pub pad: [u8; 4],
    /// Fused ReLU.
    pub relu: bool,
}

impl ConvSpec {
    /// A `k x k` convolution with PyTorch-style symmetric padding `pad` on every side.
    pub const fn square(k: u8, stride: u8, pad: u8, relu: bool) -> Self {
        ConvSpec {
            kernel_h: k,
            kernel_w: k,
            stride,
            pad: [pad; 4],
            relu,
        }
    }
}

/// Builds a [`Graph`] and its weight section op by op in caller-owned memory, computing output
/// shapes; [`ModelBuilder::finish`] writes the blob. Tensor ids returned by each method are
/// the op's output. Used by the host quantizer and by tests.
#[derive(Debug)]
pub struct ModelBuilder<'b> {
    graph: Graph,
    weights: WeightWriter<'b>,
}

fn check_scale(q: &QuantParams) -> Result<(), BlobError> {
    if q.scale.is_finite() && q.scale > 0.0 {
        Ok(())
    } else {
        Err(BlobError::BadArgument)
    }
}

fn act_range(relu: bool, zp: i8) -> (i8, i8) {
    if relu {
        (zp, i8::MAX)
    } else {
        (i8::MIN, i8::MAX)
    }
}

impl<'b> ModelBuilder<'b> {
    /// A graph with the depth and observation inputs, its weights written into `weights_buf`.
    pub fn new(
        weights_buf: &'b mut [u8],
        depth: QuantParams,
        obs: QuantParams,
    ) -> Result<Self, BlobError> {
        check_scale(&depth)?;
        check_scale(&obs)?;
        Ok(ModelBuilder {
            graph: Graph::new(depth, obs),
            weights: WeightWriter::new(weights_buf),
        })
    }

    /// The graph so far.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The weight section so far.
    pub fn weights(&self) -> &[u8] {
        self.weights.bytes()
    }

    fn push(&mut self, op: Op, out: TensorDesc) -> Result<u16, BlobError> {
        if self.graph.ops.is_full() || self.graph.tensors.is_full() {
            return Err(BlobError::TooManyOps);
        }
        self.graph.ops.push(op).map_err(|_| BlobError::TooManyOps)?;
        self.graph
            .tensors
            .push(out)
            .map_err(|_| BlobError::TooManyOps)?;
        Ok(self.graph.output_id())
    }

    fn conv_out(
        &self,
        input: u16,
        spec: &ConvSpec,
        out_c: usize,
        q: QuantParams,
    ) -> Result<TensorDesc, BlobError> {
        check_scale(&q)?;
        let t = self.graph.tensor(input).ok_or(BlobError::BadArgument)?;
        let [pt, pb, pl, pr] = spec.pad;
        let oh = conv_out_dim(
            t.height as usize,
            spec.kernel_h as usize,
            spec.stride as usize,
            pt as usize + pb as usize,
        );
        let ow = conv_out_dim(
            t.width as usize,
            spec.kernel_w as usize,
            spec.stride as usize,
            pl as usize + pr as usize,
        );
        let (Some(oh), Some(ow)) = (oh, ow) else {
            return Err(BlobError::BadArgument);
        };
        Ok(TensorDesc {
            height: u16::try_from(oh).map_err(|_| BlobError::BadArgument)?,
            width: u16::try_from(ow).map_err(|_| BlobError::BadArgument)?,
            channels: u16::try_from(out_c).map_err(|_| BlobError::BadArgument)?,
            quant: q,
        })
    }

    fn conv_op(
        &mut self,
        input: u16,
        spec: &ConvSpec,
        out: &TensorDesc,
        weights: impl IntoIterator<Item = i8>,
        params: &[ChannelParams],
        side: Option<SideInput>,
    ) -> Result<u16, BlobError> {
        let in_c = self
            .graph
            .tensor(input)
            .ok_or(BlobError::BadArgument)?
            .channels as usize;
        let n = weight_count(
            out.channels as usize,
            spec.kernel_h as usize,
            spec.kernel_w as usize,
            in_c,
        )?;
        let w = self.weights.push_i8_iter(n, weights)?;
        let p = self.weights.push_params(params)?;
        let (act_min, act_max) = act_range(spec.relu, out.quant.zero_point);
        let [pad_top, pad_bottom, pad_left, pad_right] = spec.pad;
        let op = Op::Conv2d(Conv2d {
            input,
            kernel_h: spec.kernel_h,
            kernel_w: spec.kernel_w,
            stride: spec.stride,
            pad_top,
            pad_bottom,
            pad_left,
            pad_right,
            act_min,
            act_max,
            weights: w,
            params: p,
            side,
        });
        self.push(op, *out)
    }

    /// Appends a convolution of tensor `input`: `weights` OHWI int8 in `[-127, 127]`
    /// (`c_out * kh * kw * c_in` values, from a slice or any iterator), one [`ChannelParams`]
    /// per output channel (their count is `c_out`). Returns the output id.
    pub fn conv(
        &mut self,
        input: u16,
        spec: ConvSpec,
        out_quant: QuantParams,
        weights: impl IntoIterator<Item = i8>,
        params: &[ChannelParams],
    ) -> Result<u16, BlobError> {
        let out = self.conv_out(input, &spec, params.len(), out_quant)?;
        self.conv_op(input, &spec, &out, weights, params, None)
    }

    /// Appends a split convolution: main input `input` with `weights`/`params`, plus the side
    /// input `side` (e.g. the observation map, [`OBS_INPUT`]) with `side_weights` (OHWI) and one
    /// multiplier per output channel, sharing the channel's shift.
    #[allow(clippy::too_many_arguments)]
    pub fn conv_with_side(
        &mut self,
        input: u16,
        side: u16,
        spec: ConvSpec,
        out_quant: QuantParams,
        weights: impl IntoIterator<Item = i8>,
        params: &[ChannelParams],
        side_weights: &[i8],
        side_multipliers: &[i32],
    ) -> Result<u16, BlobError> {
        let out = self.conv_out(input, &spec, params.len(), out_quant)?;
        let sw = self.weights.push_i8(side_weights)?;
        let sm = self.weights.push_i32(side_multipliers)?;
        let s = SideInput {
            input: side,
            weights: sw,
            multipliers: sm,
        };
        self.conv_op(input, &spec, &out, weights, params, Some(s))
    }

    /// Appends a residual add `a + b` (same shape) requantized to `out_quant`, with an optional
    /// ReLU. Multipliers are derived from the three scales (TFLite's scheme).
    pub fn add(
        &mut self,
        a: u16,
        b: u16,
        out_quant: QuantParams,
        relu: bool,
    ) -> Result<u16, BlobError> {
        check_scale(&out_quant)?;
        let ta = *self.graph.tensor(a).ok_or(BlobError::BadArgument)?;
        let tb = *self.graph.tensor(b).ok_or(BlobError::BadArgument)?;
        let [(am, ash), (bm, bsh), (om, osh)] =
            add_multipliers(ta.quant.scale, tb.quant.scale, out_quant.scale)
                .ok_or(BlobError::BadArgument)?;
        let (act_min, act_max) = act_range(relu, out_quant.zero_point);
        let out = TensorDesc {
            quant: out_quant,
            ..ta
        };
        self.push(
            Op::Add(Add {
                a,
                b,
                a_multiplier: am,
                a_shift: ash,
                b_multiplier: bm,
                b_shift: bsh,
                out_multiplier: om,
                out_shift: osh,
                act_min,
                act_max,
            }),
            out,
        )
    }

    /// Validates the graph and writes the blob into `out`; returns its length.
    pub fn finish(&self, out: &mut [u8]) -> Result<usize, BlobError> {
        write_into(out, &self.graph, self.weights.bytes())
    }

    /// Validates the graph without writing a blob (for running it directly).
    pub fn model(&self) -> Result<Model<'_>, BlobError> {
        Model::from_graph(self.graph.clone(), self.weights.bytes())
    }
}

/// TFLite's add rescaling for scales `s_a`, `s_b`, `s_out`: `[(m_a, shift_a), (m_b, shift_b),
/// (m_out, shift_out)]` for the reals `s_a / (2 m)`, `s_b / (2 m)` and `2 m / (2^20 s_out)`
/// with `m = max(s_a, s_b)`.
pub fn add_multipliers(s_a: f32, s_b: f32, s_out: f32) -> Option<[(i32, i32); 3]> {
    let (a, b, o) = (s_a as f64, s_b as f64, s_out as f64);
    if !(a > 0.0 && b > 0.0 && o > 0.0) {
        return None;
    }
    let twice_max = 2.0 * if a > b { a } else { b };
    let ra = quantize_multiplier(a / twice_max)?;
    let rb = quantize_multiplier(b / twice_max)?;
    let ro =
        quantize_multiplier(twice_max / (o * (1u64 << crate::nn::graph::ADD_LEFT_SHIFT) as f64))?;
    Some([ra, rb, ro])
}

/// Per-channel requantization of a convolution from float scales: the `(multiplier, shift)`
/// of `s_in * s_w[c] / s_out`.
pub fn conv_multiplier(s_in: f32, s_w: f32, s_out: f32) -> Option<(i32, i32)> {
    quantize_multiplier(s_in as f64 * s_w as f64 / s_out as f64)
}

/// The split head convolution's pair for channel `c`: `(m_main, m_side, shift)` of the reals
/// `s_feat * s_w[c] / s_out` and `s_obs * s_wobs[c] / s_out`.
pub fn side_multipliers(
    s_feat: f32,
    s_w: f32,
    s_obs: f32,
    s_wobs: f32,
    s_out: f32,
) -> Option<(i32, i32, i32)> {
    let o = s_out as f64;
    quantize_multiplier_pair(
        s_feat as f64 * s_w as f64 / o,
        s_obs as f64 * s_wobs as f64 / o,
    )
}
