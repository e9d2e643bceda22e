//! Float reference of the YOPO network: f32 forward of an [`Arch`] from float weights.
//!
//! This is the yardstick the int8 engine of `yopo_core::nn` is measured against, so it shares
//! no code with it: plain f32, HWC tensors, batch norm folded into each convolution at load
//! time, convolution as im2col + a register-tiled matrix product (4 pixels x 16 output
//! channels per tile, auto-vectorised; AVX2 where the CPU has it, chosen at run time, with the
//! same bits as the portable build).
//!
//! Weights come from safetensors ([`FloatParams`]), in the PyTorch layout the architecture
//! file documents (`name.weight` OIHW, `name.bias`, `name.bn.*`).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use yopo_core::config::{HEAD_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH, N_ANCHORS, OBS_CHANNELS};

use crate::model::arch::{Arch, Conv, Layer, Shape, DEPTH, OBS};

/// The 3x5x9 observation map, cell-major (HWC): `obs[k][ch]`, k = r*5 + c.
pub use yopo_core::observe::ObsMap;

/// Raw head output, HWC: index = k*35 + ch.
pub type HeadOut = [f32; N_ANCHORS * HEAD_CHANNELS];

/// A named f32 tensor with its shape.
#[derive(Clone, Debug, PartialEq)]
pub struct FTensor {
    /// Shape (PyTorch order).
    pub shape: Vec<usize>,
    /// Row-major data.
    pub data: Vec<f32>,
}

/// Float weights by name (the contents of a safetensors file).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FloatParams {
    /// Tensors by key.
    pub tensors: BTreeMap<String, FTensor>,
}

impl FloatParams {
    /// Parses safetensors bytes (F32 tensors only).
    pub fn from_safetensors(bytes: &[u8]) -> Result<FloatParams> {
        let st = SafeTensors::deserialize(bytes).context("parsing safetensors")?;
        let mut tensors = BTreeMap::new();
        for name in st.names() {
            let t = st.tensor(name)?;
            if t.dtype() != Dtype::F32 {
                bail!("tensor `{name}` is {:?}, only F32 is supported", t.dtype());
            }
            let data = t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            tensors.insert(
                name.to_string(),
                FTensor {
                    shape: t.shape().to_vec(),
                    data,
                },
            );
        }
        Ok(FloatParams { tensors })
    }

    /// Reads a safetensors file.
    pub fn load(path: &Path) -> Result<FloatParams> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        Self::from_safetensors(&bytes).with_context(|| format!("in {}", path.display()))
    }

    /// Serializes to safetensors bytes, with optional metadata.
    pub fn to_safetensors(
        &self,
        metadata: Option<std::collections::HashMap<String, String>>,
    ) -> Result<Vec<u8>> {
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(k, t)| {
                (
                    k.clone(),
                    t.shape.clone(),
                    t.data.iter().flat_map(|v| v.to_le_bytes()).collect(),
                )
            })
            .collect();
        let views = bytes
            .iter()
            .map(|(k, s, b)| Ok((k.clone(), TensorView::new(Dtype::F32, s.clone(), b)?)))
            .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
        Ok(safetensors::serialize(views, metadata)?)
    }

    /// Writes a safetensors file.
    pub fn save(
        &self,
        path: &Path,
        metadata: Option<std::collections::HashMap<String, String>>,
    ) -> Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(path, self.to_safetensors(metadata)?)
            .with_context(|| format!("writing {}", path.display()))
    }

    /// Placeholder parameters of `arch`'s shapes: zero weights and biases, identity batch norm
    /// (gamma 1, beta 0, mean 0, variance 1). For shape-only uses: a skeleton to load a
    /// checkpoint into, an arena plan.
    pub fn zeros(arch: &crate::model::arch::Arch) -> FloatParams {
        let mut p = FloatParams::default();
        for c in arch.convs() {
            let (o, i, k) = (c.out_channels, c.in_channels, c.kernel);
            p.insert(
                format!("{}.weight", c.name),
                vec![o, i, k, k],
                vec![0.0; o * i * k * k],
            );
            if c.bias {
                p.insert(format!("{}.bias", c.name), vec![o], vec![0.0; o]);
            }
            if c.bn {
                for (n, v) in [
                    ("weight", 1.0),
                    ("bias", 0.0),
                    ("running_mean", 0.0),
                    ("running_var", 1.0),
                ] {
                    p.insert(format!("{}.bn.{n}", c.name), vec![o], vec![v; o]);
                }
            }
        }
        p
    }

    /// Inserts a tensor.
    pub fn insert(&mut self, key: String, shape: Vec<usize>, data: Vec<f32>) {
        self.tensors.insert(key, FTensor { shape, data });
    }

    /// A tensor of the expected shape.
    pub fn get(&self, key: &str, shape: &[usize]) -> Result<&[f32]> {
        let t = self
            .tensors
            .get(key)
            .with_context(|| format!("weights lack tensor `{key}`"))?;
        if t.shape != shape {
            bail!("tensor `{key}` has shape {:?}, expected {shape:?}", t.shape);
        }
        Ok(&t.data)
    }
}

/// A convolution with BN folded, weights in `[kh][kw][ci][co]` order (im2col row x output
/// channel), ready for the blocked product.
#[derive(Clone, Debug, PartialEq)]
pub struct FoldedConv {
    /// Shape parameters.
    pub conv: Conv,
    /// `[kh][kw][ci][co]` weights.
    pub w_kc: Vec<f32>,
    /// Bias per output channel (BN folded in).
    pub bias: Vec<f32>,
    /// `w_kc` as the kernel's 16-channel tiles, `[tile][depth][16]`.
    w_tiles: Vec<Vec<[f32; TILE_CO]>>,
    /// `bias` in the same tiles, zero past the last channel.
    bias_tiles: Vec<[f32; TILE_CO]>,
}

impl FoldedConv {
    /// Folds a conv's float parameters: `w' = w * gamma / sqrt(var + eps)`,
    /// `b' = (b - mean) * gamma / sqrt(var + eps) + beta`.
    pub fn fold(conv: &Conv, params: &FloatParams, eps: f32) -> Result<FoldedConv> {
        let (co, ci, k) = (conv.out_channels, conv.in_channels, conv.kernel);
        let w = params.get(&format!("{}.weight", conv.name), &[co, ci, k, k])?;
        let mut bias = if conv.bias {
            params.get(&format!("{}.bias", conv.name), &[co])?.to_vec()
        } else {
            vec![0.0; co]
        };
        let mut scale = vec![1.0f32; co];
        if conv.bn {
            let p = |n: &str| params.get(&format!("{}.bn.{n}", conv.name), &[co]);
            let (g, b, m, v) = (
                p("weight")?,
                p("bias")?,
                p("running_mean")?,
                p("running_var")?,
            );
            for o in 0..co {
                if v[o].is_nan() || v[o] < 0.0 {
                    bail!("{}.bn.running_var[{o}] is negative or NaN", conv.name);
                }
                scale[o] = g[o] / (v[o] + eps).sqrt();
                bias[o] = (bias[o] - m[o]) * scale[o] + b[o];
            }
        }
        Ok(FoldedConv::new(
            conv.clone(),
            oihw_to_kc(w, co, ci, k, &scale),
            bias,
        ))
    }

    /// A convolution from `[kh][kw][ci][co]` weights and its bias.
    pub fn new(conv: Conv, w_kc: Vec<f32>, bias: Vec<f32>) -> FoldedConv {
        let w_tiles = weight_tiles(&w_kc, conv.out_channels);
        let bias_tiles = weight_tiles(&bias, conv.out_channels)
            .into_iter()
            .flatten()
            .collect();
        FoldedConv {
            conv,
            w_kc,
            bias,
            w_tiles,
            bias_tiles,
        }
    }
}

/// Reorders OIHW weights to `[kh][kw][ci][co]`, multiplying output channel `o` by `scale[o]`.
pub fn oihw_to_kc(w: &[f32], co: usize, ci: usize, k: usize, scale: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0; w.len()];
    for o in 0..co {
        for i in 0..ci {
            for y in 0..k {
                for x in 0..k {
                    out[((y * k + x) * ci + i) * co + o] =
                        w[((o * ci + i) * k + y) * k + x] * scale[o];
                }
            }
        }
    }
    out
}

/// Output shape of a conv on `s`.
pub fn conv_out_shape(s: Shape, c: &Conv) -> Shape {
    Shape {
        h: (s.h + 2 * c.pad - c.kernel) / c.stride + 1,
        w: (s.w + 2 * c.pad - c.kernel) / c.stride + 1,
        c: c.out_channels,
    }
}

/// Output channels per tile of the float kernel (two 8-lane AVX vectors of `f32`).
const TILE_CO: usize = 16;
/// Output pixels per tile: 4 x 16 accumulators stay in registers through the depth loop.
const TILE_PIX: usize = 4;

/// Accumulators of one tile, `[pixel][output channel]`.
type Acc = [[f32; TILE_CO]; TILE_PIX];

/// `acc[p][t] += rows[p][j] * w[j][t]` for every depth index `j`, in order. Each output's sum
/// runs over `j` ascending with one multiply and one add per term (Rust never fuses them), so
/// the portable and the AVX2 build of this body give the same bits, and so does every machine.
#[inline(always)]
fn tile_body(rows: [&[f32]; TILE_PIX], w: &[[f32; TILE_CO]], acc: &mut Acc) {
    let mut a = *acc;
    let [r0, r1, r2, r3] = rows;
    for ((((wv, &x0), &x1), &x2), &x3) in w.iter().zip(r0).zip(r1).zip(r2).zip(r3) {
        for (a, xv) in a.iter_mut().zip([x0, x1, x2, x3]) {
            for (a, &wv) in a.iter_mut().zip(wv) {
                *a += xv * wv;
            }
        }
    }
    *acc = a;
}

fn tile_portable(rows: [&[f32]; TILE_PIX], w: &[[f32; TILE_CO]], acc: &mut Acc) {
    tile_body(rows, w, acc)
}

/// [`tile_body`] compiled for AVX2 (8 lanes instead of SSE2's 4; no FMA, so the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn tile_avx2(rows: [&[f32]; TILE_PIX], w: &[[f32; TILE_CO]], acc: &mut Acc) {
    tile_body(rows, w, acc)
}

fn tile(rows: [&[f32]; TILE_PIX], w: &[[f32; TILE_CO]], acc: &mut Acc) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: this CPU has AVX2 (detected just above), all `tile_avx2` requires.
        return unsafe { tile_avx2(rows, w, acc) };
    }
    tile_portable(rows, w, acc)
}

/// `[kh][kw][ci][co]` weights as [`TILE_CO`]-channel tiles `[tile][depth][TILE_CO]`, output
/// channels past `co` zero.
fn weight_tiles(w_kc: &[f32], co: usize) -> Vec<Vec<[f32; TILE_CO]>> {
    (0..co.div_ceil(TILE_CO))
        .map(|t| {
            w_kc.chunks_exact(co.max(1))
                .map(|row| {
                    let mut tile = [0.0f32; TILE_CO];
                    let cols = row.get(t * TILE_CO..).unwrap_or(&[]);
                    for (d, &v) in tile.iter_mut().zip(cols) {
                        *d = v;
                    }
                    tile
                })
                .collect()
        })
        .collect()
}

/// f32 convolution, HWC in and out: for each run of [`TILE_PIX`] output pixels, their im2col
/// rows (the input pixels themselves for a 1 x 1 stride-1 convolution), then per [`TILE_CO`]
/// output channels a register tile of accumulators that starts at the bias and adds the
/// products in depth order.
pub fn conv2d(x: &[f32], s: Shape, f: &FoldedConv) -> Vec<f32> {
    let c = &f.conv;
    let o = conv_out_shape(s, c);
    let (k, ci, co) = (c.kernel, s.c, o.c);
    let kk = k * k * ci;
    let tiles = &f.w_tiles;
    let mut out = vec![0.0f32; o.len()];
    let direct = k == 1 && c.stride == 1 && c.pad == 0;
    let mut col = vec![0.0f32; if direct { 0 } else { TILE_PIX * kk }];
    let zeros = vec![0.0f32; kk];
    let npix = o.h * o.w;
    for p0 in (0..npix).step_by(TILE_PIX) {
        let nb = TILE_PIX.min(npix - p0);
        if !direct {
            for (b, row) in col.chunks_exact_mut(kk).enumerate().take(nb) {
                let (oy, ox) = ((p0 + b) / o.w, (p0 + b) % o.w);
                // Taps `kx_lo..kx_hi` of a kernel row are inside the image and contiguous in
                // the input: one copy each row.
                let x0 = (ox * c.stride) as isize - c.pad as isize;
                let kx_lo = (-x0).clamp(0, k as isize) as usize;
                let kx_hi = (s.w as isize - x0).clamp(kx_lo as isize, k as isize) as usize;
                for (ky, dst) in row.chunks_exact_mut(k * ci).enumerate() {
                    let iy = (oy * c.stride + ky) as isize - c.pad as isize;
                    if iy < 0 || iy >= s.h as isize || kx_lo == kx_hi {
                        dst.fill(0.0);
                        continue;
                    }
                    let src = (iy as usize * s.w + (x0 + kx_lo as isize) as usize) * ci;
                    let span = (kx_hi - kx_lo) * ci;
                    dst[..kx_lo * ci].fill(0.0);
                    dst[kx_lo * ci..kx_hi * ci].copy_from_slice(&x[src..src + span]);
                    dst[kx_hi * ci..].fill(0.0);
                }
            }
        }
        let rows: [&[f32]; TILE_PIX] = std::array::from_fn(|b| {
            if b >= nb {
                zeros.as_slice()
            } else if direct {
                &x[(p0 + b) * kk..(p0 + b + 1) * kk]
            } else {
                &col[b * kk..(b + 1) * kk]
            }
        });
        for (t, (w, bias)) in tiles.iter().zip(&f.bias_tiles).enumerate() {
            let o0 = t * TILE_CO;
            let mut acc: Acc = [*bias; TILE_PIX];
            tile(rows, w, &mut acc);
            let n = TILE_CO.min(co - o0);
            for (b, a) in acc.iter().enumerate().take(nb) {
                let at = (p0 + b) * co + o0;
                out[at..at + n].copy_from_slice(&a[..n]);
            }
        }
    }
    if c.relu {
        relu(&mut out);
    }
    out
}

/// In-place ReLU.
pub fn relu(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

/// The float network: an architecture with folded float weights.
#[derive(Clone, Debug)]
pub struct FloatModel {
    /// The architecture.
    pub arch: Arch,
    /// Folded conv per layer (`None` for add / concat).
    pub convs: Vec<Option<FoldedConv>>,
    /// Shape of each layer's output, in layer order.
    pub shapes: Vec<Shape>,
}

/// Every tensor of one forward pass, in layer order (inputs are not included).
pub type Activations = Vec<Vec<f32>>;

impl FloatModel {
    /// Builds the model from an architecture and float parameters (BN folded here).
    pub fn new(arch: &Arch, params: &FloatParams) -> Result<FloatModel> {
        arch.validate()?;
        let shapes = arch.shapes()?;
        let convs = arch
            .layers
            .iter()
            .map(|l| match l {
                Layer::Conv(c) => FoldedConv::fold(c, params, arch.bn_eps).map(Some),
                _ => Ok(None),
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(FloatModel {
            arch: arch.clone(),
            convs,
            shapes: arch.layers.iter().map(|l| shapes[l.name()]).collect(),
        })
    }

    /// Loads the weights from a safetensors file.
    pub fn load(arch: &Arch, weights: &Path) -> Result<FloatModel> {
        Self::new(arch, &FloatParams::load(weights)?)
    }

    /// Index of the layer producing tensor `name`.
    pub fn layer_index(&self, name: &str) -> Option<usize> {
        self.arch.layers.iter().position(|l| l.name() == name)
    }

    /// Shape of a tensor by name.
    pub fn shape_of(&self, name: &str) -> Option<Shape> {
        match name {
            DEPTH => Some(Shape {
                h: INPUT_HEIGHT,
                w: INPUT_WIDTH,
                c: 1,
            }),
            OBS => Some(Shape {
                h: 3,
                w: 5,
                c: OBS_CHANNELS,
            }),
            _ => self.layer_index(name).map(|i| self.shapes[i]),
        }
    }

    /// Runs layer `i` on its input tensors (in the layer's input order).
    pub fn run_layer(&self, i: usize, inputs: &[&[f32]]) -> Vec<f32> {
        match &self.arch.layers[i] {
            Layer::Conv(c) => {
                let s = self
                    .shape_of(&c.input)
                    .unwrap_or(Shape { h: 0, w: 0, c: 0 });
                match &self.convs[i] {
                    Some(f) => conv2d(inputs[0], s, f),
                    None => Vec::new(),
                }
            }
            Layer::Add(a) => {
                let mut out: Vec<f32> = inputs[0]
                    .iter()
                    .zip(inputs[1])
                    .map(|(x, y)| x + y)
                    .collect();
                if a.relu {
                    relu(&mut out);
                }
                out
            }
            Layer::Concat(c) => {
                let shapes: Vec<Shape> = c.inputs.iter().filter_map(|n| self.shape_of(n)).collect();
                let s = self.shapes[i];
                let mut out = Vec::with_capacity(s.len());
                for p in 0..s.h * s.w {
                    for (t, sh) in inputs.iter().zip(&shapes) {
                        out.extend_from_slice(&t[p * sh.c..(p + 1) * sh.c]);
                    }
                }
                out
            }
        }
    }

    /// Forward pass keeping every layer's output.
    pub fn forward_all(&self, depth_01: &[f32], obs: &ObsMap) -> Result<Activations> {
        if depth_01.len() != INPUT_HEIGHT * INPUT_WIDTH {
            bail!(
                "depth has {} values, expected {}",
                depth_01.len(),
                INPUT_HEIGHT * INPUT_WIDTH
            );
        }
        let obs_flat: Vec<f32> = obs.iter().flatten().copied().collect();
        let mut acts: Activations = Vec::with_capacity(self.arch.layers.len());
        for (i, l) in self.arch.layers.iter().enumerate() {
            let ins: Vec<&[f32]> = l
                .inputs()
                .iter()
                .map(|n| match *n {
                    DEPTH => depth_01,
                    OBS => obs_flat.as_slice(),
                    n => self
                        .layer_index(n)
                        .map(|j| acts[j].as_slice())
                        .unwrap_or(&[]),
                })
                .collect();
            let out = self.run_layer(i, &ins);
            acts.push(out);
        }
        Ok(acts)
    }

    /// Forward pass: 96x160 depth in [0, 1] (row-major) and the observation map to the 525 raw
    /// head outputs (HWC, index = k*35 + ch).
    pub fn forward(&self, depth_01: &[f32], obs: &ObsMap) -> Result<HeadOut> {
        let acts = self.forward_all(depth_01, obs)?;
        let last = acts.last().context("empty graph")?;
        let mut out = [0.0f32; N_ANCHORS * HEAD_CHANNELS];
        if last.len() != out.len() {
            bail!("head output has {} values", last.len());
        }
        out.copy_from_slice(last);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Direct convolution straight from the definition, OIHW weights.
    #[allow(clippy::too_many_arguments)]
    fn naive(
        x: &[f32],
        s: Shape,
        w: &[f32],
        b: &[f32],
        co: usize,
        k: usize,
        st: usize,
        pad: usize,
    ) -> Vec<f32> {
        let oh = (s.h + 2 * pad - k) / st + 1;
        let ow = (s.w + 2 * pad - k) / st + 1;
        let mut out = vec![0.0; oh * ow * co];
        for oy in 0..oh {
            for ox in 0..ow {
                for o in 0..co {
                    let mut acc = b[o] as f64;
                    for i in 0..s.c {
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * st + ky) as isize - pad as isize;
                                let ix = (ox * st + kx) as isize - pad as isize;
                                if iy >= 0 && ix >= 0 && (iy as usize) < s.h && (ix as usize) < s.w
                                {
                                    let xv = x[(iy as usize * s.w + ix as usize) * s.c + i];
                                    acc += xv as f64 * w[((o * s.c + i) * k + ky) * k + kx] as f64;
                                }
                            }
                        }
                    }
                    out[(oy * ow + ox) * co + o] = acc as f32;
                }
            }
        }
        out
    }

    #[test]
    fn conv_matches_direct_convolution() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for &(h, w, ci, co, k, st) in &[
            (7, 9, 3, 5, 3, 1),
            (8, 11, 2, 7, 3, 2),
            (10, 6, 1, 4, 5, 2),
            (9, 9, 4, 3, 7, 2),
            (3, 5, 73, 17, 1, 1),
            (6, 10, 5, 9, 1, 2),
            (3, 5, 73, 35, 1, 1),
            (5, 7, 16, 48, 3, 2),
            (4, 4, 8, 16, 3, 1),
        ] {
            let s = Shape { h, w, c: ci };
            let x: Vec<f32> = (0..s.len()).map(|_| rng.random_range(-1.0..1.0)).collect();
            let wt: Vec<f32> = (0..co * ci * k * k)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let b: Vec<f32> = (0..co).map(|_| rng.random_range(-1.0..1.0)).collect();
            let conv = Conv {
                name: "c".into(),
                input: "x".into(),
                in_channels: ci,
                out_channels: co,
                kernel: k,
                stride: st,
                pad: k / 2,
                bias: true,
                bn: false,
                relu: false,
            };
            let f = FoldedConv::new(conv, oihw_to_kc(&wt, co, ci, k, &vec![1.0; co]), b.clone());
            let got = conv2d(&x, s, &f);
            let want = naive(&x, s, &wt, &b, co, k, st, k / 2);
            assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g - w).abs() < 1e-4,
                    "{g} vs {w} for {h}x{w}x{ci}->{co} k{k} s{st}"
                );
            }
        }
    }

    #[test]
    fn avx2_tile_gives_the_portable_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for kk in [1, 37, 576] {
            let rows: Vec<Vec<f32>> = (0..TILE_PIX)
                .map(|_| (0..kk).map(|_| rng.random_range(-1.0..1.0)).collect())
                .collect();
            let w: Vec<[f32; TILE_CO]> = (0..kk)
                .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)))
                .collect();
            let acc: Acc = std::array::from_fn(|_| std::array::from_fn(|_| rng.random()));
            let rows: [&[f32]; TILE_PIX] = std::array::from_fn(|b| rows[b].as_slice());
            let mut portable = acc;
            tile_portable(rows, &w, &mut portable);
            assert_ne!(portable, acc);
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                let mut avx2 = acc;
                // SAFETY: AVX2 detected just above.
                unsafe { tile_avx2(rows, &w, &mut avx2) };
                let bits = |a: &Acc| a.concat().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&avx2), bits(&portable), "kk {kk}");
            }
        }
    }

    #[test]
    fn bn_folding_matches_unfolded() {
        let conv = Conv {
            name: "c".into(),
            input: "x".into(),
            in_channels: 2,
            out_channels: 3,
            kernel: 3,
            stride: 1,
            pad: 1,
            bias: false,
            bn: true,
            relu: false,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut p = FloatParams::default();
        let mut r = |n: usize, lo: f32, hi: f32| {
            (0..n)
                .map(|_| rng.random_range(lo..hi))
                .collect::<Vec<f32>>()
        };
        let w = r(54, -1.0, 1.0);
        let (g, beta, m, v) = (
            r(3, 0.5, 2.0),
            r(3, -1.0, 1.0),
            r(3, -1.0, 1.0),
            r(3, 0.1, 3.0),
        );
        let x = r(5 * 4 * 2, -1.0, 1.0);
        p.insert("c.weight".into(), vec![3, 2, 3, 3], w.clone());
        for (n, t) in [
            ("weight", &g),
            ("bias", &beta),
            ("running_mean", &m),
            ("running_var", &v),
        ] {
            p.insert(format!("c.bn.{n}"), vec![3], t.clone());
        }
        let f = FoldedConv::fold(&conv, &p, 1e-5).unwrap();
        let s = Shape { h: 5, w: 4, c: 2 };
        let got = conv2d(&x, s, &f);
        let raw = naive(&x, s, &w, &[0.0; 3], 3, 3, 1, 1);
        for (i, (g_, r_)) in got.iter().zip(&raw).enumerate() {
            let o = i % 3;
            let want = (r_ - m[o]) / (v[o] + 1e-5).sqrt() * g[o] + beta[o];
            assert!((g_ - want).abs() < 1e-4);
        }
    }

    #[test]
    fn safetensors_round_trip() {
        let mut p = FloatParams::default();
        p.insert(
            "a.weight".into(),
            vec![2, 1, 3, 3],
            (0..18).map(|i| i as f32 * 0.5 - 3.0).collect(),
        );
        p.insert("a.bias".into(), vec![2], vec![f32::MIN_POSITIVE, -0.0]);
        let bytes = p.to_safetensors(None).unwrap();
        let q = FloatParams::from_safetensors(&bytes).unwrap();
        assert_eq!(p, q);
        assert!(q.get("a.weight", &[2, 1, 3, 3]).is_ok());
        assert!(q.get("a.weight", &[2, 1, 3]).is_err());
        assert!(q.get("missing", &[1]).is_err());
        assert!(FloatParams::from_safetensors(&bytes[..bytes.len() - 1]).is_err());
    }
}
