//! Upstream checkpoints in: the state dict of upstream YOPO-MINCO's `YopoNetwork` as the float
//! weights of an architecture file that follows its layout (`weights/arch/upstream-r18.json`).
//!
//! ## Names
//!
//! Upstream's backbone is torchvision's ResNet under `image_backbone.cnn` (its own 1-channel
//! `conv1`, a 1 x 1 `output_layer` without bias); its head is `yopo_head.model`, three 1 x 1
//! convolutions at indices 0, 2 and 4 (ReLUs between them). Each of our tensors has one
//! upstream name:
//!
//! | ours | upstream |
//! |---|---|
//! | `conv1.weight` | `image_backbone.cnn.conv1.weight` |
//! | `conv1.bn.P` | `image_backbone.cnn.bn1.P` |
//! | `layerN.B.convK.weight` | `image_backbone.cnn.layerN.B.convK.weight` |
//! | `layerN.B.convK.bn.P` | `image_backbone.cnn.layerN.B.bnK.P` |
//! | `layerN.B.down.weight` | `image_backbone.cnn.layerN.B.downsample.0.weight` |
//! | `layerN.B.down.bn.P` | `image_backbone.cnn.layerN.B.downsample.1.P` |
//! | `out.weight` | `image_backbone.cnn.output_layer.weight` |
//! | `head.I.weight`, `head.I.bias` | `yopo_head.model.(2 I).weight`, `.bias` |
//!
//! with `P` one of `weight`, `bias`, `running_mean`, `running_var`.
//!
//! ## What is checked
//!
//! Every tensor the architecture needs must be present with its shape, in `float32`. Any
//! other tensor is an error unless it is a batch norm's `num_batches_tracked` (a training step
//! counter, unused at inference): a checkpoint of another network (YOPO-Simple's 10-channel
//! head, a ResNet-14) must not load as this one. Each error names the tensor. The values are
//! copied bit for bit; nothing is folded or converted here ([`crate::model::float_ref`] folds
//! batch norm as it does for every architecture).
//!
//! ## Formats
//!
//! - **PyTorch** `.pth` / `.pt` (`torch.save(model.state_dict())`, any container PyTorch has
//!   written), read with `pytorch-reader`, which parses the pickle without executing it (no
//!   arbitrary objects are built); `key` selects a state dict nested under a top-level key
//!   (`"state_dict"`, `"model"`).
//! - **safetensors** with upstream names.
//! - **ONNX** ([`read_onnx`]): the network as `torch.onnx.export` or `yopo export-onnx` writes
//!   it, matched by its graph rather than by names, batch norm kept or folded.
//!
//! [`upstream_state_dict`], [`write_safetensors`] and [`write_pth`] write such files from our
//! weights without PyTorch: the test fixtures, and a way to hand our weights to upstream code.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::model::arch::Arch;
use crate::model::float_ref::FloatParams;

/// Suffix of the batch-norm buffers that are skipped.
const NUM_BATCHES_TRACKED: &str = "num_batches_tracked";

/// The upstream name of our tensor `ours`, or `None` where the architecture has no upstream
/// counterpart (the compact network).
pub fn upstream_name(ours: &str) -> Option<String> {
    const CNN: &str = "image_backbone.cnn";
    if let Some(rest) = ours.strip_prefix("head.") {
        let (i, param) = rest.split_once('.')?;
        let i: usize = i.parse().ok()?;
        return matches!(param, "weight" | "bias")
            .then(|| format!("yopo_head.model.{}.{param}", 2 * i));
    }
    if ours == "out.weight" {
        return Some(format!("{CNN}.output_layer.weight"));
    }
    let bn_param = |p: &str| matches!(p, "weight" | "bias" | "running_mean" | "running_var");
    if let Some(p) = ours.strip_prefix("conv1.") {
        return match p.strip_prefix("bn.") {
            None => (p == "weight").then(|| format!("{CNN}.conv1.weight")),
            Some(p) => bn_param(p).then(|| format!("{CNN}.bn1.{p}")),
        };
    }
    // layerN.B.<conv>.(weight | bn.P)
    let mut parts = ours.splitn(4, '.');
    let (layer, block, conv, param) = (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
    if !layer.starts_with("layer") || block.parse::<usize>().is_err() {
        return None;
    }
    let (conv_name, bn_name) = match conv {
        "conv1" => ("conv1", "bn1"),
        "conv2" => ("conv2", "bn2"),
        "down" => ("downsample.0", "downsample.1"),
        _ => return None,
    };
    match param.strip_prefix("bn.") {
        None => (param == "weight").then(|| format!("{CNN}.{layer}.{block}.{conv_name}.weight")),
        Some(p) => bn_param(p).then(|| format!("{CNN}.{layer}.{block}.{bn_name}.{p}")),
    }
}

/// One tensor of a checkpoint: its shape and, for `float32`, its values; otherwise the
/// element type's name.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointTensor {
    /// Extents, outermost first.
    pub shape: Vec<usize>,
    /// The values (`float32` tensors) or the element type of another tensor.
    pub data: std::result::Result<Vec<f32>, String>,
}

/// Every tensor of a checkpoint, by its name in the file.
pub type Checkpoint = BTreeMap<String, CheckpointTensor>;

fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

/// Reads a PyTorch checkpoint (`key`: a state dict nested under that top-level key).
pub fn read_pth(path: &Path, key: Option<&str>) -> Result<Checkpoint> {
    let reader = match key {
        Some(k) => pytorch_reader::PytorchReader::with_top_level_key(path, k),
        None => pytorch_reader::PytorchReader::new(path),
    }
    .with_context(|| format!("reading PyTorch checkpoint {}", path.display()))?;
    let mut out = Checkpoint::new();
    for (name, t) in reader.tensors() {
        let data = if t.dtype() == pytorch_reader::DType::F32 {
            // The reader gives native-endian bytes; this host is little-endian like the file.
            let bytes = t
                .read()
                .with_context(|| format!("reading tensor `{name}`"))?;
            Ok(bytes
                .chunks_exact(4)
                .map(|b| f32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
                .collect())
        } else {
            Err(format!("{:?}", t.dtype()))
        };
        out.insert(
            name.clone(),
            CheckpointTensor {
                shape: t.shape().to_vec(),
                data,
            },
        );
    }
    Ok(out)
}

/// Parses safetensors bytes with upstream names.
pub fn read_safetensors(bytes: &[u8]) -> Result<Checkpoint> {
    let st = SafeTensors::deserialize(bytes).context("parsing safetensors")?;
    let mut out = Checkpoint::new();
    for name in st.names() {
        let t = st.tensor(name)?;
        let data = if t.dtype() == Dtype::F32 {
            Ok(f32s(t.data()))
        } else {
            Err(format!("{:?}", t.dtype()))
        };
        out.insert(
            name.to_string(),
            CheckpointTensor {
                shape: t.shape().to_vec(),
                data,
            },
        );
    }
    Ok(out)
}

/// Reads a checkpoint file: PyTorch (a ZIP or legacy pickle container) or safetensors, told
/// apart by their first bytes.
pub fn read_checkpoint(path: &Path, key: Option<&str>) -> Result<Checkpoint> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    // safetensors starts with an 8-byte header length and then `{`.
    if bytes.get(8) == Some(&b'{') {
        if key.is_some() {
            bail!("--key selects a nested state dict of a PyTorch checkpoint; this is safetensors");
        }
        return read_safetensors(&bytes).with_context(|| format!("in {}", path.display()));
    }
    read_pth(path, key)
}

/// What [`to_params`] took and skipped.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ImportReport {
    /// Tensors copied into the architecture's weights.
    pub tensors: usize,
    /// Their elements.
    pub values: usize,
    /// `num_batches_tracked` buffers skipped.
    pub skipped_buffers: usize,
}

/// The float weights of `arch` from an upstream checkpoint, every name, shape and element type
/// checked (see the module documentation).
pub fn to_params(arch: &Arch, ckpt: &Checkpoint) -> Result<(FloatParams, ImportReport)> {
    let skeleton = FloatParams::zeros(arch);
    let mut params = FloatParams::default();
    let mut report = ImportReport::default();
    let mut used = std::collections::BTreeSet::new();
    if let Some(ours) = skeleton.tensors.keys().find(|k| upstream_name(k).is_none()) {
        bail!(
            "architecture `{}` has tensor `{ours}`, which has no upstream name: only \
             architectures in upstream's layout (weights/arch/upstream-r18.json) import",
            arch.name
        );
    }
    for (ours, want) in &skeleton.tensors {
        let theirs = upstream_name(ours).unwrap_or_default();
        let t = ckpt
            .get(&theirs)
            .with_context(|| format!("the checkpoint lacks `{theirs}` (our `{ours}`)"))?;
        if t.shape != want.shape {
            bail!(
                "`{theirs}` has shape {:?}, architecture `{}` needs {:?} (our `{ours}`)",
                t.shape,
                arch.name,
                want.shape
            );
        }
        let data = match &t.data {
            Ok(d) => d.clone(),
            Err(dtype) => bail!(
                "`{theirs}` is {dtype}; only float32 weights import (in PyTorch, \
                 `model.float()` before `torch.save`)"
            ),
        };
        report.tensors += 1;
        report.values += data.len();
        params.insert(ours.clone(), want.shape.clone(), data);
        used.insert(theirs);
    }
    let unexpected: Vec<&String> = ckpt
        .keys()
        .filter(|k| !used.contains(*k))
        .filter(|k| {
            let skip = k.ends_with(NUM_BATCHES_TRACKED);
            report.skipped_buffers += usize::from(skip);
            !skip
        })
        .collect();
    if !unexpected.is_empty() {
        let shown: Vec<&str> = unexpected.iter().take(5).map(|s| s.as_str()).collect();
        bail!(
            "the checkpoint has {} tensor(s) architecture `{}` does not use, e.g. `{}`: it is \
             not this network",
            unexpected.len(),
            arch.name,
            shown.join("`, `")
        );
    }
    Ok((params, report))
}

/// The float weights of `arch` from an ONNX model of the same network (as `torch.onnx.export`
/// or `yopo export-onnx` writes it), matched by the graph, not by names: the `Conv` nodes in
/// graph order are `arch`'s convolutions in layer order (checked: count, weight shape, kernel,
/// stride, padding, no groups or dilation), each with its weight and bias constants
/// (initializers or `Constant` nodes) and, where its output feeds a `BatchNormalization`, that
/// node's scale, bias, mean and variance (its epsilon must be `arch`'s). Where the graph has a
/// convolution's batch norm folded into it (`torch.onnx.export`'s default constant folding),
/// the returned architecture has that convolution as `bias: true, bn: false` with the folded
/// weights. Other nodes (ReLU, Add, Concat) are not compared: the float reference runs `arch`'s
/// graph.
pub fn read_onnx(bytes: &[u8], arch: &Arch) -> Result<(Arch, FloatParams, ImportReport)> {
    use crate::model::arch::Layer;
    use crate::model::onnx::pb;
    use prost::Message;

    let model = pb::ModelProto::decode(bytes).context("parsing the ONNX protobuf")?;
    let graph = model.graph.context("the ONNX model has no graph")?;
    let tensor_values = |t: &pb::TensorProto| -> Result<(Vec<usize>, Vec<f32>)> {
        if t.data_location != 0 {
            bail!("tensor `{}` keeps its data in an external file", t.name);
        }
        if t.data_type != pb::FLOAT {
            bail!(
                "tensor `{}` has ONNX element type {}, not FLOAT (1)",
                t.name,
                t.data_type
            );
        }
        let dims = t
            .dims
            .iter()
            .map(|&d| usize::try_from(d).with_context(|| format!("tensor `{}`: dim {d}", t.name)))
            .collect::<Result<Vec<usize>>>()?;
        let data = if t.raw_data.is_empty() {
            t.float_data.clone()
        } else {
            f32s(&t.raw_data)
        };
        let n = dims
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .with_context(|| format!("tensor `{}`: shape {dims:?} overflows", t.name))?;
        if data.len() != n || (!t.raw_data.is_empty() && t.raw_data.len() != 4 * n) {
            bail!(
                "tensor `{}` holds {} values for shape {dims:?}",
                t.name,
                data.len()
            );
        }
        Ok((dims, data))
    };
    let mut constants: BTreeMap<String, &pb::TensorProto> = BTreeMap::new();
    for t in &graph.initializer {
        constants.insert(t.name.clone(), t);
    }
    for n in graph.node.iter().filter(|n| n.op_type == "Constant") {
        if let (Some(out), Some(t)) = (
            n.output.first(),
            n.attribute
                .iter()
                .find(|a| a.name == "value")
                .and_then(|a| a.t.as_ref()),
        ) {
            constants.insert(out.clone(), t);
        }
    }
    let constant = |name: &str, node: &str| -> Result<(Vec<usize>, Vec<f32>)> {
        let t = constants
            .get(name)
            .with_context(|| format!("node `{node}`: input `{name}` is not a constant"))?;
        tensor_values(t)
    };
    let convs: Vec<&pb::NodeProto> = graph.node.iter().filter(|n| n.op_type == "Conv").collect();
    let n_arch = arch.convs().count();
    if convs.len() != n_arch {
        bail!(
            "the graph has {} Conv nodes, architecture `{}` has {n_arch} convolutions",
            convs.len(),
            arch.name
        );
    }
    let mut out_arch = arch.clone();
    let mut params = FloatParams::default();
    let mut report = ImportReport::default();
    let mut insert = |params: &mut FloatParams, key: String, shape: Vec<usize>, data: Vec<f32>| {
        report.tensors += 1;
        report.values += data.len();
        params.insert(key, shape, data);
    };
    let mut conv_layers = out_arch.layers.iter_mut().filter_map(|l| match l {
        Layer::Conv(c) => Some(c),
        _ => None,
    });
    for node in convs {
        let Some(c) = conv_layers.next() else { break };
        let nm = if node.name.is_empty() {
            node.output.first().cloned().unwrap_or_default()
        } else {
            node.name.clone()
        };
        let (co, ci, k) = (c.out_channels, c.in_channels, c.kernel);
        let attr = |name: &str| node.attribute.iter().find(|a| a.name == name);
        let ints_of =
            |name: &str, default: Vec<i64>| attr(name).map_or(default, |a| a.ints.clone());
        let want = |v: usize, n: usize| vec![v as i64; n];
        let checks = [
            (
                "kernel_shape",
                ints_of("kernel_shape", want(k, 2)),
                want(k, 2),
            ),
            ("strides", ints_of("strides", want(1, 2)), want(c.stride, 2)),
            ("pads", ints_of("pads", want(0, 4)), want(c.pad, 4)),
            ("dilations", ints_of("dilations", want(1, 2)), want(1, 2)),
        ];
        for (name, got, expected) in checks {
            if got != expected {
                bail!(
                    "Conv node `{nm}` (our `{}`): {name} {got:?}, expected {expected:?}",
                    c.name
                );
            }
        }
        if attr("group").and_then(|a| a.i).unwrap_or(1) != 1 {
            bail!("Conv node `{nm}` (our `{}`): grouped convolution", c.name);
        }
        let w_name = node
            .input
            .get(1)
            .with_context(|| format!("Conv node `{nm}` has no weight"))?;
        let (dims, w) = constant(w_name, &nm)?;
        if dims != [co, ci, k, k] {
            bail!(
                "Conv node `{nm}` (our `{}`): weight shape {dims:?}, expected {:?}",
                c.name,
                [co, ci, k, k]
            );
        }
        let bias = match node.input.get(2).filter(|b| !b.is_empty()) {
            Some(b) => {
                let (dims, v) = constant(b, &nm)?;
                if dims != [co] {
                    bail!("Conv node `{nm}` (our `{}`): bias shape {dims:?}", c.name);
                }
                Some(v)
            }
            None => None,
        };
        let out = node
            .output
            .first()
            .with_context(|| format!("Conv node `{nm}` has no output"))?;
        let bn = graph
            .node
            .iter()
            .find(|n| n.op_type == "BatchNormalization" && n.input.first() == Some(out));
        insert(
            &mut params,
            format!("{}.weight", c.name),
            vec![co, ci, k, k],
            w,
        );
        match (c.bn, bn) {
            (true, Some(b)) => {
                let eps = b
                    .attribute
                    .iter()
                    .find(|a| a.name == "epsilon")
                    .and_then(|a| a.f)
                    .unwrap_or(1e-5);
                if eps != arch.bn_eps {
                    bail!("BatchNormalization after `{nm}`: epsilon {eps}, architecture `{}` folds with {}", arch.name, arch.bn_eps);
                }
                for (i, p) in ["weight", "bias", "running_mean", "running_var"]
                    .iter()
                    .enumerate()
                {
                    let input = b.input.get(i + 1).with_context(|| {
                        format!("BatchNormalization after `{nm}` lacks input {}", i + 1)
                    })?;
                    let (dims, v) = constant(input, &b.name)?;
                    if dims != [co] {
                        bail!("BatchNormalization after `{nm}`: `{p}` shape {dims:?}");
                    }
                    insert(&mut params, format!("{}.bn.{p}", c.name), vec![co], v);
                }
                match (c.bias, bias) {
                    (true, Some(v)) => insert(&mut params, format!("{}.bias", c.name), vec![co], v),
                    (false, None) => {}
                    (true, None) => bail!("Conv node `{nm}` (our `{}`) has no bias", c.name),
                    (false, Some(_)) => {
                        bail!("Conv node `{nm}` has a bias our `{}` does not", c.name)
                    }
                }
            }
            (true, None) => {
                // Folded: the convolution's own weights and bias are the folded ones.
                c.bn = false;
                c.bias = true;
                insert(
                    &mut params,
                    format!("{}.bias", c.name),
                    vec![co],
                    bias.unwrap_or_else(|| vec![0.0; co]),
                );
            }
            (false, Some(_)) => bail!(
                "Conv node `{nm}` is followed by a BatchNormalization our `{}` does not have",
                c.name
            ),
            (false, None) => match (c.bias, bias) {
                (true, Some(v)) => insert(&mut params, format!("{}.bias", c.name), vec![co], v),
                (false, None) => {}
                (true, None) => bail!("Conv node `{nm}` (our `{}`) has no bias", c.name),
                (false, Some(_)) => bail!("Conv node `{nm}` has a bias our `{}` does not", c.name),
            },
        }
    }
    if out_arch != *arch {
        out_arch.name = format!("{}-folded", arch.name);
    }
    out_arch.validate()?;
    Ok((out_arch, params, report))
}

/// One tensor of a state dict to write: upstream name, shape, values.
pub type NamedTensor = (String, Vec<usize>, Vec<f32>);

/// Our weights of `arch` under upstream's names, in the order of `arch`'s tensors, plus one
/// `num_batches_tracked` per batch norm (as `state_dict()` has them) when `buffers`.
pub fn upstream_state_dict(
    arch: &Arch,
    params: &FloatParams,
    buffers: bool,
) -> Result<(Vec<NamedTensor>, Vec<String>)> {
    let mut tensors = Vec::new();
    let mut counters = Vec::new();
    for (ours, t) in &FloatParams::zeros(arch).tensors {
        let theirs =
            upstream_name(ours).with_context(|| format!("no upstream name for `{ours}`"))?;
        let data = params.get(ours, &t.shape)?.to_vec();
        if buffers && ours.ends_with(".bn.running_var") {
            counters.push(theirs.replace("running_var", NUM_BATCHES_TRACKED));
        }
        tensors.push((theirs, t.shape.clone(), data));
    }
    Ok((tensors, counters))
}

/// safetensors bytes of a state dict (the `num_batches_tracked` counters as `I64` scalars).
pub fn write_safetensors(tensors: &[NamedTensor], counters: &[String]) -> Result<Vec<u8>> {
    let mut bytes: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, s, d)| {
            let b = d.iter().flat_map(|v| v.to_le_bytes()).collect();
            (n.clone(), Dtype::F32, s.clone(), b)
        })
        .collect();
    for c in counters {
        bytes.push((
            c.clone(),
            Dtype::I64,
            Vec::new(),
            0i64.to_le_bytes().to_vec(),
        ));
    }
    let views = bytes
        .iter()
        .map(|(n, dt, s, b)| Ok((n.clone(), TensorView::new(*dt, s.clone(), b)?)))
        .collect::<Result<Vec<_>>>()?;
    Ok(safetensors::serialize(views, None)?)
}

/// Pickle opcodes (protocol 2) the state-dict writer uses.
mod op {
    pub const PROTO: u8 = 0x80;
    pub const GLOBAL: u8 = b'c';
    pub const EMPTY_TUPLE: u8 = b')';
    pub const REDUCE: u8 = b'R';
    pub const MARK: u8 = b'(';
    pub const TUPLE: u8 = b't';
    pub const BINUNICODE: u8 = b'X';
    pub const BININT: u8 = b'J';
    pub const BINPERSID: u8 = b'Q';
    pub const NEWFALSE: u8 = 0x89;
    pub const SETITEMS: u8 = b'u';
    pub const STOP: u8 = b'.';
}

/// The pickle `torch.save` writes for a state dict (protocol 2): an `OrderedDict` of
/// `torch._utils._rebuild_tensor_v2(storage, 0, size, stride, False, OrderedDict())`, each
/// storage a persistent id `('storage', torch.<Type>Storage, key, 'cpu', numel)` whose bytes
/// are the archive entry `data/<key>`. `entries` are `(name, storage type, shape, key)`.
fn state_dict_pickle(entries: &[(String, &str, Vec<usize>, usize)]) -> Vec<u8> {
    let mut p = vec![op::PROTO, 2];
    let global = |p: &mut Vec<u8>, module: &str, name: &str| {
        p.push(op::GLOBAL);
        p.extend_from_slice(format!("{module}\n{name}\n").as_bytes());
    };
    let text = |p: &mut Vec<u8>, s: &str| {
        p.push(op::BINUNICODE);
        p.extend_from_slice(&(s.len() as u32).to_le_bytes());
        p.extend_from_slice(s.as_bytes());
    };
    let int = |p: &mut Vec<u8>, v: usize| {
        p.push(op::BININT);
        p.extend_from_slice(&(v as i32).to_le_bytes());
    };
    let ints = |p: &mut Vec<u8>, v: &[usize]| {
        p.push(op::MARK);
        for &x in v {
            p.push(op::BININT);
            p.extend_from_slice(&(x as i32).to_le_bytes());
        }
        p.push(op::TUPLE);
    };
    global(&mut p, "collections", "OrderedDict");
    p.extend_from_slice(&[op::EMPTY_TUPLE, op::REDUCE, op::MARK]);
    for (name, storage, shape, key) in entries {
        text(&mut p, name);
        global(&mut p, "torch._utils", "_rebuild_tensor_v2");
        p.push(op::MARK);
        // The storage's persistent id.
        p.push(op::MARK);
        text(&mut p, "storage");
        global(&mut p, "torch", storage);
        text(&mut p, &key.to_string());
        text(&mut p, "cpu");
        int(&mut p, shape.iter().product());
        p.extend_from_slice(&[op::TUPLE, op::BINPERSID]);
        int(&mut p, 0);
        ints(&mut p, shape);
        // Row-major strides.
        let strides: Vec<usize> = (0..shape.len())
            .map(|i| shape[i + 1..].iter().product())
            .collect();
        ints(&mut p, &strides);
        p.push(op::NEWFALSE);
        global(&mut p, "collections", "OrderedDict");
        p.extend_from_slice(&[op::EMPTY_TUPLE, op::REDUCE, op::TUPLE, op::REDUCE]);
    }
    p.extend_from_slice(&[op::SETITEMS, op::STOP]);
    p
}

/// A PyTorch checkpoint (the ZIP container of PyTorch 1.6 and later, as `torch.save` writes
/// it: `archive/data.pkl`, `archive/data/<key>` per storage, `archive/version`,
/// `archive/byteorder`; entries stored, not compressed) of a state dict.
pub fn write_pth(tensors: &[NamedTensor], counters: &[String]) -> Result<Vec<u8>> {
    let mut entries = Vec::new();
    let mut storages: Vec<Vec<u8>> = Vec::new();
    for (name, shape, data) in tensors {
        entries.push((name.clone(), "FloatStorage", shape.clone(), storages.len()));
        storages.push(data.iter().flat_map(|v| v.to_le_bytes()).collect());
    }
    for name in counters {
        entries.push((name.clone(), "LongStorage", Vec::new(), storages.len()));
        storages.push(0i64.to_le_bytes().to_vec());
    }
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let stored = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .with_alignment(64);
    zip.start_file("archive/data.pkl", stored)?;
    zip.write_all(&state_dict_pickle(&entries))?;
    zip.start_file("archive/byteorder", stored)?;
    zip.write_all(b"little")?;
    for (key, bytes) in storages.iter().enumerate() {
        zip.start_file(format!("archive/data/{key}"), stored)?;
        zip.write_all(bytes)?;
    }
    zip.start_file("archive/version", stored)?;
    zip.write_all(b"3\n")?;
    Ok(zip.finish()?.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arch::repo_path;
    use crate::model::calib::synthetic_samples;
    use crate::model::init::random_params;

    fn r18() -> (Arch, FloatParams) {
        let arch = Arch::load(&repo_path("weights/arch/upstream-r18.json")).unwrap();
        let params = random_params(&arch, 5, &synthetic_samples(0, 1)).unwrap();
        (arch, params)
    }

    fn tmp(name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("yopo-import-{}-{name}", std::process::id()));
        std::fs::write(&p, bytes).unwrap();
        p
    }

    #[test]
    fn every_tensor_has_one_upstream_name() {
        let (arch, _) = r18();
        let names: Vec<String> = FloatParams::zeros(&arch)
            .tensors
            .keys()
            .map(|k| upstream_name(k).unwrap())
            .collect();
        let unique: std::collections::BTreeSet<&String> = names.iter().collect();
        assert_eq!(unique.len(), names.len());
        // 25 convolution weights, 3 head biases, 21 batch norms of 4 tensors each.
        assert_eq!(names.len(), 25 + 3 + 21 * 4);
        assert_eq!(
            upstream_name("head.2.bias").unwrap(),
            "yopo_head.model.4.bias"
        );
        assert_eq!(
            upstream_name("layer3.0.down.bn.running_var").unwrap(),
            "image_backbone.cnn.layer3.0.downsample.1.running_var"
        );
        assert_eq!(
            upstream_name("conv1.bn.weight").unwrap(),
            "image_backbone.cnn.bn1.weight"
        );
        assert_eq!(upstream_name("stem.weight"), None);
        assert_eq!(upstream_name("layer1.0.conv3.weight"), None);
    }

    #[test]
    fn pth_and_safetensors_import_the_same_weights_bit_for_bit() {
        let (arch, params) = r18();
        let (tensors, counters) = upstream_state_dict(&arch, &params, true).unwrap();
        assert_eq!(counters.len(), 21);
        let pth = tmp("r18.pth", &write_pth(&tensors, &counters).unwrap());
        let st = tmp(
            "r18.safetensors",
            &write_safetensors(&tensors, &counters).unwrap(),
        );
        let (a, ra) = to_params(&arch, &read_checkpoint(&pth, None).unwrap()).unwrap();
        let (b, rb) = to_params(&arch, &read_checkpoint(&st, None).unwrap()).unwrap();
        let bits = |p: &FloatParams| -> Vec<(String, Vec<u32>)> {
            p.tensors
                .iter()
                .map(|(k, t)| (k.clone(), t.data.iter().map(|v| v.to_bits()).collect()))
                .collect()
        };
        assert_eq!(bits(&a), bits(&params));
        assert_eq!(bits(&b), bits(&params));
        assert_eq!(ra, rb);
        assert_eq!(ra.skipped_buffers, 21);
        // The element count of upstream's official YOPO-MINCO state dict, its 21 step counters
        // included.
        assert_eq!(ra.values + ra.skipped_buffers, 11_310_712);
        std::fs::remove_file(pth).ok();
        std::fs::remove_file(st).ok();
    }

    #[test]
    fn mismatches_name_the_tensor() {
        let (arch, params) = r18();
        let (tensors, counters) = upstream_state_dict(&arch, &params, true).unwrap();
        let ckpt = read_safetensors(&write_safetensors(&tensors, &counters).unwrap()).unwrap();
        let err = |c: &Checkpoint| format!("{:#}", to_params(&arch, c).unwrap_err());
        // Missing.
        let mut c = ckpt.clone();
        c.remove("image_backbone.cnn.layer2.1.bn2.running_mean");
        assert!(err(&c).contains("lacks `image_backbone.cnn.layer2.1.bn2.running_mean`"));
        // Another head (YOPO-Simple's 10 channels).
        let mut c = ckpt.clone();
        c.get_mut("yopo_head.model.4.weight").unwrap().shape = vec![10, 256, 1, 1];
        assert!(err(&c).contains("`yopo_head.model.4.weight` has shape [10, 256, 1, 1]"));
        // Half precision.
        let mut c = ckpt.clone();
        c.get_mut("image_backbone.cnn.conv1.weight").unwrap().data = Err("F16".into());
        assert!(err(&c).contains("`image_backbone.cnn.conv1.weight` is F16"));
        // A tensor of another network.
        let mut c = ckpt.clone();
        c.insert(
            "image_backbone.cnn.fc.weight".into(),
            CheckpointTensor {
                shape: vec![1],
                data: Ok(vec![0.0]),
            },
        );
        assert!(err(&c).contains("`image_backbone.cnn.fc.weight`"));
        // An architecture outside upstream's layout.
        let compact = Arch::load(&repo_path("weights/arch/compact.json")).unwrap();
        let e = format!("{:#}", to_params(&compact, &ckpt).unwrap_err());
        assert!(e.contains("no upstream name"), "{e}");
    }

    #[test]
    fn damaged_pth_files_are_errors_not_panics() {
        let (arch, params) = r18();
        let (tensors, counters) = upstream_state_dict(&arch, &params, true).unwrap();
        // A small state dict (the head only) keeps the many mutated copies cheap.
        let head: Vec<NamedTensor> = tensors
            .into_iter()
            .filter(|t| t.0.starts_with("yopo_head.model.4"))
            .collect();
        let good = write_pth(&head, &counters[..1]).unwrap();
        let mut rng = fastrand_like(0x7054);
        let (mut refused, mut read) = (0, 0);
        for case in 0..300 {
            let mut bytes = good.clone();
            if case % 3 == 0 {
                bytes.truncate((rng() as usize) % bytes.len());
            } else {
                for _ in 0..1 + case % 4 {
                    let i = (rng() as usize) % bytes.len();
                    bytes[i] ^= 1 << (rng() % 8);
                }
            }
            let path = tmp("mutated.pth", &bytes);
            match read_checkpoint(&path, None) {
                Ok(_) => read += 1,
                Err(_) => refused += 1,
            }
        }
        assert!(refused > 100, "refused {refused}, read {read}");
    }

    fn bits(p: &FloatParams) -> Vec<(String, Vec<u32>)> {
        p.tensors
            .iter()
            .map(|(k, t)| (k.clone(), t.data.iter().map(|v| v.to_bits()).collect()))
            .collect()
    }

    #[test]
    fn onnx_with_batch_norm_imports_the_weights_bit_for_bit_whatever_the_names() {
        use crate::model::onnx::{build, ExportOptions};
        use prost::Message;
        let (arch, params) = r18();
        let mut model = build(&arch, &params, &ExportOptions { keep_bn: true }).unwrap();
        let (a, p, report) = read_onnx(&model.encode_to_vec(), &arch).unwrap();
        assert_eq!(a, arch);
        assert_eq!(bits(&p), bits(&params));
        assert_eq!(report.tensors, 112);
        // Anonymous constant names, as torch.onnx.export gives folded or renamed weights.
        let g = model.graph.as_mut().unwrap();
        let rename: BTreeMap<String, String> = g
            .initializer
            .iter()
            .enumerate()
            .map(|(i, t)| (t.name.clone(), format!("onnx::Conv_{i}")))
            .collect();
        for t in &mut g.initializer {
            t.name = rename[&t.name].clone();
        }
        for n in &mut g.node {
            for i in &mut n.input {
                if let Some(r) = rename.get(i) {
                    *i = r.clone();
                }
            }
        }
        let (_, p2, _) = read_onnx(&model.encode_to_vec(), &arch).unwrap();
        assert_eq!(bits(&p2), bits(&params));
    }

    #[test]
    fn onnx_with_folded_batch_norm_runs_as_the_original() {
        use crate::model::float_ref::FloatModel;
        use crate::model::onnx::{export, ExportOptions};
        let (arch, params) = r18();
        let bytes = export(&arch, &params, &ExportOptions { keep_bn: false }).unwrap();
        let (a, p, _) = read_onnx(&bytes, &arch).unwrap();
        for (folded, c) in a.convs().zip(arch.convs()) {
            assert_eq!(
                (folded.bn, folded.bias),
                (false, c.bn || c.bias),
                "{}",
                c.name
            );
        }
        let s = &synthetic_samples(crate::model::calib::HELD_OUT, 1)[0];
        let want = FloatModel::new(&arch, &params)
            .unwrap()
            .forward(&s.depth, &s.obs)
            .unwrap();
        let got = FloatModel::new(&a, &p)
            .unwrap()
            .forward(&s.depth, &s.obs)
            .unwrap();
        let b = |h: &[f32]| h.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(b(&got), b(&want));
    }

    #[test]
    fn onnx_mismatches_name_the_node() {
        use crate::model::onnx::{build, pb, ExportOptions};
        use prost::Message;
        let (arch, params) = r18();
        let model = build(&arch, &params, &ExportOptions { keep_bn: true }).unwrap();
        let err =
            |m: &pb::ModelProto| format!("{:#}", read_onnx(&m.encode_to_vec(), &arch).unwrap_err());
        let mut m = model.clone();
        let conv = m
            .graph
            .as_mut()
            .unwrap()
            .node
            .iter_mut()
            .find(|n| n.name == "layer2.0.conv1")
            .unwrap();
        conv.attribute
            .iter_mut()
            .find(|a| a.name == "strides")
            .unwrap()
            .ints = vec![1, 1];
        let e = err(&m);
        assert!(
            e.contains("`layer2.0.conv1`") && e.contains("strides [1, 1]"),
            "{e}"
        );
        let mut m = model.clone();
        m.graph.as_mut().unwrap().node.retain(|n| n.name != "out");
        assert!(err(&m).contains("24 Conv nodes"), "{}", err(&m));
        let mut m = model.clone();
        m.graph.as_mut().unwrap().initializer[0].data_location = 1;
        assert!(err(&m).contains("external file"), "{}", err(&m));
        let mut m = model.clone();
        let bn = m
            .graph
            .as_mut()
            .unwrap()
            .node
            .iter_mut()
            .find(|n| n.op_type == "BatchNormalization")
            .unwrap();
        bn.attribute[0].f = Some(1e-3);
        assert!(err(&m).contains("epsilon 0.001"), "{}", err(&m));
        assert!(read_onnx(b"not a protobuf \xff\xff", &arch).is_err());
    }

    #[test]
    fn damaged_onnx_files_are_errors_not_panics() {
        use crate::model::onnx::{export, ExportOptions};
        let arch = Arch::load(&repo_path("weights/arch/compact.json")).unwrap();
        let params = random_params(&arch, 4, &synthetic_samples(0, 1)).unwrap();
        let good = export(&arch, &params, &ExportOptions { keep_bn: true }).unwrap();
        assert!(read_onnx(&good, &arch).is_ok());
        // Mutations in the first 64 KiB hit the graph's structure and the first weights.
        let mut rng = fastrand_like(0x0E1);
        let mut refused = 0;
        for case in 0..300 {
            let mut bytes = good.clone();
            if case % 3 == 0 {
                bytes.truncate((rng() as usize) % bytes.len());
            } else {
                for _ in 0..1 + case % 4 {
                    let i = (rng() as usize) % bytes.len().min(65_536);
                    bytes[i] ^= 1 << (rng() % 8);
                }
            }
            refused += usize::from(read_onnx(&bytes, &arch).is_err());
        }
        assert!(refused > 100, "refused {refused}");
    }

    /// A xorshift64 stream (the test needs no statistical quality).
    fn fastrand_like(seed: u64) -> impl FnMut() -> u64 {
        let mut s = seed;
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        }
    }
}
