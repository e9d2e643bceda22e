//! Architecture files: the network graph as data (`weights/arch/*.json`).
//!
//! An architecture file names every layer of the backbone and head, in execution order, with
//! its shape parameters. Weights are not in it: they live in a safetensors file (float) or a
//! blob (int8) keyed by the layer names. Four files ship:
//!
//! * `weights/arch/upstream-r18.json`: the upstream YOPO-MINCO network (ResNet-18 on 96x160,
//!   7x7 s2 stem, no max-pool, four stride-2 BasicBlock stages, 1x1 output conv 512->64,
//!   observation concat, per-cell head 73->256->256->35);
//! * `weights/arch/compact.json`: the MCU network with the same input/output contract, see
//!   `docs/ARCHITECTURE.md`;
//! * `weights/arch/rt-wide.json` (the default network) and `rt-deep.json`: the two real-time
//!   candidates of 11.9 M MACs, a plan every second 30 Hz frame on the Cortex-M7.
//!
//! ## Schema (version 1)
//!
//! ```json
//! { "format": "yopo-arch", "version": 1, "name": "compact",
//!   "input": { "height": 96, "width": 160, "channels": 1 },
//!   "obs_channels": 9, "bn_eps": 1e-5,
//!   "layers": [
//!     { "op": "conv", "name": "stem", "input": "depth", "in_channels": 1, "out_channels": 16,
//!       "kernel": 5, "stride": 2, "pad": 2, "bias": false, "bn": true, "relu": true },
//!     { "op": "add", "name": "s1.0", "inputs": ["s1.0.conv2", "s1.0.down"], "relu": true },
//!     { "op": "concat", "name": "cat", "inputs": ["obs", "out"] } ] }
//! ```
//!
//! Tensors are named after the layer that produces them; `depth` (the HxWx1 normalised depth
//! image, values in [0, 1]) and `obs` (the 3x5x9 observation map) are the graph inputs. The
//! last layer's tensor is the raw head output (3x5x35). All tensors are HWC.
//!
//! Float weights for a `conv` layer `name` are `name.weight` (`[out, in, k, k]`, PyTorch
//! OIHW), `name.bias` (`[out]`, when `bias`) and, when `bn`, the batch-norm parameters
//! `name.bn.weight`, `name.bn.bias`, `name.bn.running_mean`, `name.bn.running_var` (`[out]`),
//! folded at load time: `y = gamma * (x - mean) / sqrt(var + eps) + beta`.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use yopo_core::config::{
    GRID_COLS, GRID_ROWS, HEAD_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH, OBS_CHANNELS,
};

/// Schema version this code reads and writes.
pub const ARCH_VERSION: u32 = 1;
/// Value of the `format` field.
pub const ARCH_FORMAT: &str = "yopo-arch";
/// Name of the depth input tensor.
pub const DEPTH: &str = "depth";
/// Name of the observation map input tensor.
pub const OBS: &str = "obs";

/// Graph input shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputShape {
    /// Rows (pixels).
    pub height: usize,
    /// Columns (pixels).
    pub width: usize,
    /// Channels (1: depth).
    pub channels: usize,
}

/// A 2-D convolution (dense, square kernel, symmetric zero padding), optionally followed by
/// batch norm (folded at load) and ReLU.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Conv {
    /// Layer name = output tensor name = weight key prefix.
    pub name: String,
    /// Input tensor name.
    pub input: String,
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Kernel size (square).
    pub kernel: usize,
    /// Stride (1 or 2).
    pub stride: usize,
    /// Zero padding on every side (pixels).
    pub pad: usize,
    /// Whether the convolution has its own bias.
    pub bias: bool,
    /// Whether batch norm follows (folded into weight and bias at load).
    pub bn: bool,
    /// Whether ReLU follows.
    pub relu: bool,
}

/// Element-wise sum of two tensors of equal shape (residual connection), optionally followed by
/// ReLU.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Add {
    /// Layer name = output tensor name.
    pub name: String,
    /// The two summands.
    pub inputs: [String; 2],
    /// Whether ReLU follows.
    pub relu: bool,
}

/// Channel concatenation of tensors with equal spatial size, in the listed order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Concat {
    /// Layer name = output tensor name.
    pub name: String,
    /// Inputs in channel order (upstream: `["obs", <features>]`, observation first).
    pub inputs: Vec<String>,
}

/// One layer of the graph.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Layer {
    /// Convolution.
    Conv(Conv),
    /// Residual add.
    Add(Add),
    /// Channel concat.
    Concat(Concat),
}

impl Layer {
    /// The layer's (and its output tensor's) name.
    pub fn name(&self) -> &str {
        match self {
            Layer::Conv(c) => &c.name,
            Layer::Add(a) => &a.name,
            Layer::Concat(c) => &c.name,
        }
    }

    /// Names of the tensors this layer reads.
    pub fn inputs(&self) -> Vec<&str> {
        match self {
            Layer::Conv(c) => vec![c.input.as_str()],
            Layer::Add(a) => a.inputs.iter().map(String::as_str).collect(),
            Layer::Concat(c) => c.inputs.iter().map(String::as_str).collect(),
        }
    }
}

/// Shape of a tensor (HWC).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Rows.
    pub h: usize,
    /// Columns.
    pub w: usize,
    /// Channels.
    pub c: usize,
}

impl Shape {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.h * self.w * self.c
    }
    /// Whether the tensor is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A whole architecture file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Arch {
    /// Always [`ARCH_FORMAT`].
    pub format: String,
    /// Schema version, [`ARCH_VERSION`].
    pub version: u32,
    /// Human name (`upstream-r18`, `compact`).
    pub name: String,
    /// Depth input shape.
    pub input: InputShape,
    /// Observation channels (9).
    pub obs_channels: usize,
    /// Batch-norm epsilon used when folding.
    pub bn_eps: f32,
    /// Layers in execution order.
    pub layers: Vec<Layer>,
}

/// Per-layer cost of an architecture.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerCost {
    /// Layer name.
    pub name: String,
    /// Operation (`conv k3 s2`, `add`, `concat`).
    pub op: String,
    /// Output shape.
    pub out: Shape,
    /// Multiply-accumulates per frame.
    pub macs: u64,
    /// Parameters after BN folding (weights + biases).
    pub params: u64,
}

impl Arch {
    /// Parses and validates an architecture file.
    pub fn from_json(text: &str) -> Result<Arch> {
        let a: Arch = serde_json::from_str(text).context("architecture JSON")?;
        a.validate()?;
        Ok(a)
    }

    /// Reads, parses and validates an architecture file.
    pub fn load(path: &Path) -> Result<Arch> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading architecture {}", path.display()))?;
        Arch::from_json(&text).with_context(|| format!("in {}", path.display()))
    }

    /// Pretty JSON (what the committed files contain).
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Checks names, channel counts and the input/output contract; returns the shape of every
    /// tensor (inputs first, then one per layer).
    pub fn shapes(&self) -> Result<HashMap<String, Shape>> {
        let mut shapes = HashMap::new();
        shapes.insert(
            DEPTH.to_string(),
            Shape {
                h: self.input.height,
                w: self.input.width,
                c: self.input.channels,
            },
        );
        shapes.insert(
            OBS.to_string(),
            Shape {
                h: GRID_ROWS,
                w: GRID_COLS,
                c: self.obs_channels,
            },
        );
        for layer in &self.layers {
            let name = layer.name();
            if shapes.contains_key(name) {
                bail!("layer `{name}`: duplicate tensor name");
            }
            let mut ins = Vec::new();
            for i in layer.inputs() {
                match shapes.get(i) {
                    Some(s) => ins.push(*s),
                    None => bail!("layer `{name}`: input `{i}` is not defined before it"),
                }
            }
            let out = match layer {
                Layer::Conv(c) => {
                    let s = ins[0];
                    if s.c != c.in_channels {
                        bail!(
                            "layer `{name}`: input has {} channels, in_channels = {}",
                            s.c,
                            c.in_channels
                        );
                    }
                    if c.kernel == 0 || c.stride == 0 || c.out_channels == 0 {
                        bail!("layer `{name}`: kernel, stride and out_channels must be > 0");
                    }
                    if !(1..=2).contains(&c.stride) || c.pad >= c.kernel {
                        bail!("layer `{name}`: stride must be 1 or 2 and pad < kernel");
                    }
                    let hp = s.h + 2 * c.pad;
                    let wp = s.w + 2 * c.pad;
                    if hp < c.kernel || wp < c.kernel {
                        bail!("layer `{name}`: kernel larger than the padded input");
                    }
                    Shape {
                        h: (hp - c.kernel) / c.stride + 1,
                        w: (wp - c.kernel) / c.stride + 1,
                        c: c.out_channels,
                    }
                }
                Layer::Add(_) => {
                    if ins[0] != ins[1] {
                        bail!(
                            "layer `{name}`: summands differ in shape ({:?} vs {:?})",
                            ins[0],
                            ins[1]
                        );
                    }
                    ins[0]
                }
                Layer::Concat(_) => {
                    let first = ins.first().copied().context("concat without inputs")?;
                    if ins.iter().any(|s| s.h != first.h || s.w != first.w) {
                        bail!("layer `{name}`: inputs differ in spatial size");
                    }
                    Shape {
                        h: first.h,
                        w: first.w,
                        c: ins.iter().map(|s| s.c).sum(),
                    }
                }
            };
            shapes.insert(name.to_string(), out);
        }
        Ok(shapes)
    }

    /// Validates the file against the schema and the planner contract (96x160x1 depth in,
    /// 3x5x9 observation, 3x5x35 raw head out).
    pub fn validate(&self) -> Result<()> {
        if self.format != ARCH_FORMAT {
            bail!("format is `{}`, expected `{ARCH_FORMAT}`", self.format);
        }
        if self.version != ARCH_VERSION {
            bail!(
                "schema version {} is not supported (this build reads {ARCH_VERSION})",
                self.version
            );
        }
        if self.input.height != INPUT_HEIGHT
            || self.input.width != INPUT_WIDTH
            || self.input.channels != 1
        {
            bail!(
                "input must be {INPUT_HEIGHT}x{INPUT_WIDTH}x1, is {}x{}x{}",
                self.input.height,
                self.input.width,
                self.input.channels
            );
        }
        if self.obs_channels != OBS_CHANNELS {
            bail!("obs_channels must be {OBS_CHANNELS}");
        }
        if !(self.bn_eps.is_finite() && self.bn_eps > 0.0) {
            bail!("bn_eps must be finite and > 0");
        }
        let shapes = self.shapes()?;
        let last = self.layers.last().context("no layers")?;
        let out = shapes[last.name()];
        if out
            != (Shape {
                h: GRID_ROWS,
                w: GRID_COLS,
                c: HEAD_CHANNELS,
            })
        {
            bail!("output `{}` is {:?}, must be 3x5x35", last.name(), out);
        }
        if !self
            .layers
            .iter()
            .flat_map(|l| l.inputs())
            .any(|i| i == OBS)
        {
            bail!("the observation map `obs` is never used");
        }
        Ok(())
    }

    /// The output tensor's name (the last layer).
    pub fn output(&self) -> &str {
        self.layers.last().map(Layer::name).unwrap_or("")
    }

    /// MACs and parameters per layer.
    pub fn costs(&self) -> Result<Vec<LayerCost>> {
        let shapes = self.shapes()?;
        Ok(self
            .layers
            .iter()
            .map(|l| {
                let out = shapes[l.name()];
                let (op, macs, params) = match l {
                    Layer::Conv(c) => {
                        let k = (c.kernel * c.kernel * c.in_channels) as u64;
                        let macs = out.len() as u64 * k;
                        let has_bias = c.bias || c.bn;
                        let params = k * c.out_channels as u64
                            + if has_bias { c.out_channels as u64 } else { 0 };
                        (format!("conv k{} s{}", c.kernel, c.stride), macs, params)
                    }
                    Layer::Add(_) => ("add".to_string(), 0, 0),
                    Layer::Concat(_) => ("concat".to_string(), 0, 0),
                };
                LayerCost {
                    name: l.name().to_string(),
                    op,
                    out,
                    macs,
                    params,
                }
            })
            .collect())
    }

    /// Peak bytes of live int8 activations (graph inputs included), from tensor lifetimes: a
    /// tensor is live from the layer that produces it to the last layer that reads it. This is
    /// the lower bound a perfect allocator reaches; the engine's planner reports its own
    /// (placement-aware) figure.
    pub fn peak_live_bytes(&self) -> Result<usize> {
        let shapes = self.shapes()?;
        let mut last_use: HashMap<&str, usize> = HashMap::new();
        for (i, l) in self.layers.iter().enumerate() {
            for input in l.inputs() {
                last_use.insert(input, i);
            }
        }
        let n = self.layers.len();
        last_use.insert(self.output(), n);
        let mut peak = 0;
        for i in 0..self.layers.len() {
            // Live while layer i runs: its inputs, its output, and everything produced earlier
            // and read later.
            let mut live = 0;
            let produced_at = |name: &str| -> Option<usize> {
                if name == DEPTH || name == OBS {
                    Some(0)
                } else {
                    self.layers.iter().position(|l| l.name() == name)
                }
            };
            for (name, shape) in &shapes {
                let Some(p) = produced_at(name) else { continue };
                let end = last_use.get(name.as_str()).copied().unwrap_or(p);
                let start = if name == DEPTH || name == OBS { 0 } else { p };
                if start <= i && i <= end {
                    live += shape.len();
                }
            }
            peak = peak.max(live);
        }
        Ok(peak)
    }

    /// The conv layers, in order.
    pub fn convs(&self) -> impl Iterator<Item = &Conv> {
        self.layers.iter().filter_map(|l| match l {
            Layer::Conv(c) => Some(c),
            _ => None,
        })
    }
}

/// Builds architecture descriptions programmatically (the committed JSON files are generated
/// by these and tested to match).
pub mod builder {
    use super::*;

    /// Incremental graph builder with ResNet helpers.
    pub struct Builder {
        layers: Vec<Layer>,
        channels: HashMap<String, usize>,
    }

    impl Default for Builder {
        fn default() -> Self {
            Self::new()
        }
    }

    impl Builder {
        /// An empty graph with the `depth` (1 channel) and `obs` (9) inputs.
        pub fn new() -> Builder {
            let mut channels = HashMap::new();
            channels.insert(DEPTH.to_string(), 1);
            channels.insert(OBS.to_string(), OBS_CHANNELS);
            Builder {
                layers: Vec::new(),
                channels,
            }
        }

        fn ch(&self, t: &str) -> usize {
            self.channels.get(t).copied().unwrap_or(0)
        }

        /// Appends a conv; returns its output tensor name.
        #[allow(clippy::too_many_arguments)]
        pub fn conv(
            &mut self,
            name: &str,
            input: &str,
            out_channels: usize,
            kernel: usize,
            stride: usize,
            bias: bool,
            bn: bool,
            relu: bool,
        ) -> String {
            let c = Conv {
                name: name.to_string(),
                input: input.to_string(),
                in_channels: self.ch(input),
                out_channels,
                kernel,
                stride,
                pad: kernel / 2,
                bias,
                bn,
                relu,
            };
            self.channels.insert(name.to_string(), out_channels);
            self.layers.push(Layer::Conv(c));
            name.to_string()
        }

        /// Appends a residual add; returns its output tensor name.
        pub fn add(&mut self, name: &str, a: &str, b: &str, relu: bool) -> String {
            let c = self.ch(a);
            self.channels.insert(name.to_string(), c);
            self.layers.push(Layer::Add(Add {
                name: name.to_string(),
                inputs: [a.to_string(), b.to_string()],
                relu,
            }));
            name.to_string()
        }

        /// Appends a concat; returns its output tensor name.
        pub fn concat(&mut self, name: &str, inputs: &[&str]) -> String {
            let c = inputs.iter().map(|i| self.ch(i)).sum();
            self.channels.insert(name.to_string(), c);
            self.layers.push(Layer::Concat(Concat {
                name: name.to_string(),
                inputs: inputs.iter().map(|s| s.to_string()).collect(),
            }));
            name.to_string()
        }

        /// A torchvision BasicBlock: conv3x3(stride)+BN+ReLU, conv3x3+BN, plus the identity or a
        /// 1x1(stride)+BN downsample, add, ReLU.
        pub fn basic_block(
            &mut self,
            name: &str,
            input: &str,
            planes: usize,
            stride: usize,
        ) -> String {
            let c1 = self.conv(
                &format!("{name}.conv1"),
                input,
                planes,
                3,
                stride,
                false,
                true,
                true,
            );
            let c2 = self.conv(
                &format!("{name}.conv2"),
                &c1,
                planes,
                3,
                1,
                false,
                true,
                false,
            );
            let short = if stride != 1 || self.ch(input) != planes {
                self.conv(
                    &format!("{name}.down"),
                    input,
                    planes,
                    1,
                    stride,
                    false,
                    true,
                    false,
                )
            } else {
                input.to_string()
            };
            self.add(name, &c2, &short, true)
        }

        /// The YOPO head on a 3x5 feature map: 1x1 output conv to 64 (no bias, no activation),
        /// observation concat (obs first), per-cell 1x1 convs `73 -> hidden -> hidden -> 35`.
        pub fn yopo_head(&mut self, features: &str, hidden: usize) -> String {
            let out = self.conv("out", features, 64, 1, 1, false, false, false);
            let cat = self.concat("cat", &[OBS, &out]);
            let h0 = self.conv("head.0", &cat, hidden, 1, 1, true, false, true);
            let h1 = self.conv("head.1", &h0, hidden, 1, 1, true, false, true);
            self.conv("head.2", &h1, HEAD_CHANNELS, 1, 1, true, false, false)
        }

        /// Finishes the graph.
        pub fn finish(self, name: &str) -> Arch {
            Arch {
                format: ARCH_FORMAT.to_string(),
                version: ARCH_VERSION,
                name: name.to_string(),
                input: InputShape {
                    height: INPUT_HEIGHT,
                    width: INPUT_WIDTH,
                    channels: 1,
                },
                obs_channels: OBS_CHANNELS,
                bn_eps: 1e-5,
                layers: self.layers,
            }
        }
    }

    /// Every built-in architecture, in the order `yopo arch` reports them; each is committed
    /// as `weights/arch/<name>.json`.
    pub fn builtin() -> [Arch; 4] {
        [compact(), rt_wide(), rt_deep(), upstream_r18()]
    }

    /// Upstream YOPO-MINCO: ResNet-18 (7x7 s2 stem 1->64, no max-pool, stages [2,2,2,2] of
    /// 64/128/256/512 planes, all stride 2), output 1x1 512->64, head 73->256->256->35.
    pub fn upstream_r18() -> Arch {
        let mut b = Builder::new();
        let mut x = b.conv("conv1", DEPTH, 64, 7, 2, false, true, true);
        for (i, planes) in [64, 128, 256, 512].into_iter().enumerate() {
            for j in 0..2 {
                let stride = if j == 0 { 2 } else { 1 };
                x = b.basic_block(&format!("layer{}.{j}", i + 1), &x, planes, stride);
            }
        }
        b.yopo_head(&x, 256);
        b.finish("upstream-r18")
    }

    /// The compact MCU network (see `docs/ARCHITECTURE.md`): 5x5 s2 stem 1->16, stride-2
    /// BasicBlock stages of 20 / 48 (x2) / 96 / 128 planes down to 3x5, then the upstream head.
    pub fn compact() -> Arch {
        let mut b = Builder::new();
        let mut x = b.conv("stem", DEPTH, 16, 5, 2, false, true, true);
        x = b.basic_block("s1.0", &x, 20, 2);
        x = b.basic_block("s2.0", &x, 48, 2);
        x = b.basic_block("s2.1", &x, 48, 1);
        x = b.basic_block("s3.0", &x, 96, 2);
        x = b.basic_block("s4.0", &x, 128, 2);
        b.yopo_head(&x, 256);
        b.finish("compact")
    }

    /// Real-time candidate A, wide stages: 5x5 s2 stem 1->8 (48x80), 3x3 s2 8->16 (24x40),
    /// stride-2 BasicBlock stages of 32 / 64 / 96 planes down to 3x5, the head with 192 hidden
    /// channels. 11.9 M MACs.
    pub fn rt_wide() -> Arch {
        let mut b = Builder::new();
        let mut x = b.conv("stem", DEPTH, 8, 5, 2, false, true, true);
        x = b.conv("s0", &x, 16, 3, 2, false, true, true);
        x = b.basic_block("s1.0", &x, 32, 2);
        x = b.basic_block("s2.0", &x, 64, 2);
        x = b.basic_block("s3.0", &x, 96, 2);
        b.yopo_head(&x, 192);
        b.finish("rt-wide")
    }

    /// Real-time candidate B, deep stages: the same stem and stride-2 convolution, BasicBlock
    /// stages of 24 / 48 (x2) / 96 planes down to 3x5, the upstream head (256 hidden).
    /// 11.9 M MACs.
    pub fn rt_deep() -> Arch {
        let mut b = Builder::new();
        let mut x = b.conv("stem", DEPTH, 8, 5, 2, false, true, true);
        x = b.conv("s0", &x, 16, 3, 2, false, true, true);
        x = b.basic_block("s1.0", &x, 24, 2);
        x = b.basic_block("s2.0", &x, 48, 2);
        x = b.basic_block("s2.1", &x, 48, 1);
        x = b.basic_block("s3.0", &x, 96, 2);
        b.yopo_head(&x, 256);
        b.finish("rt-deep")
    }
}

/// A path relative to the repository root (works from any working directory of the checkout
/// the binary was built in).
pub fn repo_path(rel: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// `p` itself if it exists (or is absolute), else `p` relative to the repository root.
pub fn resolve(p: &Path) -> std::path::PathBuf {
    if p.is_absolute() || p.exists() {
        p.to_path_buf()
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
    }
}

/// Budgets of the compact architecture: what fits the Cortex-M7 target (MACs for the frame
/// time, parameters for flash, the activation arena for SRAM).
pub mod budget {
    /// MACs per frame.
    pub const MAX_MACS: u64 = 40_000_000;
    /// Parameters.
    pub const MAX_PARAMS: u64 = 600_000;
    /// Activation arena, bytes (int8).
    pub const MAX_ARENA: usize = 256 * 1024;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_file(rel: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
    }

    #[test]
    fn committed_files_match_builders() {
        for arch in builder::builtin() {
            let file = format!("weights/arch/{}.json", arch.name);
            let loaded = Arch::load(&repo_file(&file)).unwrap();
            assert_eq!(
                loaded, arch,
                "{file} is stale: regenerate with `yopo arch --write-builtin`"
            );
        }
    }

    #[test]
    fn upstream_r18_matches_published_sizes() {
        let a = builder::upstream_r18();
        let costs = a.costs().unwrap();
        let macs: u64 = costs.iter().map(|c| c.macs).sum();
        // Upstream ResNet-18 YOPO: ~536.9 M MACs (backbone 535.5 M + head 1.4 M).
        assert!((536_000_000..538_000_000).contains(&macs), "{macs}");
        // 11,291,235 conv weights/biases; BN folding adds one bias per BN channel (9,728 / 2).
        let params: u64 = costs.iter().map(|c| c.params).sum();
        assert_eq!(params, 11_291_235 + 9_728 / 2);
        let shapes = a.shapes().unwrap();
        assert_eq!(
            shapes["conv1"],
            Shape {
                h: 48,
                w: 80,
                c: 64
            }
        );
        assert_eq!(shapes["layer4.1"], Shape { h: 3, w: 5, c: 512 });
        assert_eq!(shapes["cat"], Shape { h: 3, w: 5, c: 73 });
    }

    #[test]
    fn compact_meets_budgets() {
        let a = builder::compact();
        let costs = a.costs().unwrap();
        let macs: u64 = costs.iter().map(|c| c.macs).sum();
        let params: u64 = costs.iter().map(|c| c.params).sum();
        assert!(macs <= budget::MAX_MACS, "{macs} MACs");
        assert!(params <= budget::MAX_PARAMS, "{params} params");
        assert!(a.peak_live_bytes().unwrap() <= budget::MAX_ARENA);
    }

    /// The real-time candidates keep the upstream contract in at most 12 M MACs (the
    /// real-time network's budget; the Cortex-M7 instruction budgets are `run-qemu.sh`'s).
    #[test]
    fn real_time_candidates_fit_twelve_million_macs() {
        for a in [builder::rt_wide(), builder::rt_deep()] {
            let macs: u64 = a.costs().unwrap().iter().map(|c| c.macs).sum();
            assert!(
                (11_000_000..=12_000_000).contains(&macs),
                "{}: {macs}",
                a.name
            );
            let shapes = a.shapes().unwrap();
            assert_eq!(shapes["cat"], Shape { h: 3, w: 5, c: 73 }, "{}", a.name);
            assert!(a.peak_live_bytes().unwrap() <= budget::MAX_ARENA);
        }
    }

    #[test]
    fn rejects_broken_graphs() {
        let mut a = builder::compact();
        a.version = 2;
        assert!(a.validate().is_err());
        let mut a = builder::compact();
        if let Some(Layer::Conv(c)) = a.layers.get_mut(1) {
            c.in_channels = 3;
        }
        assert!(a.validate().is_err());
        let mut a = builder::compact();
        a.layers.pop();
        assert!(a.validate().is_err());
        assert!(Arch::from_json("{\"format\":\"yopo-arch\"}").is_err());
    }
}
