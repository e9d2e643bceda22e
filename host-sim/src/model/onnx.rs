//! ONNX export of the float network: an [`Arch`] with its float weights as a standard ONNX
//! model (opset 17, IR version 8) that Netron opens and onnxruntime or TensorRT run, with the
//! float reference's numbers.
//!
//! ## The graph
//!
//! | tensor | shape (NCHW) | meaning |
//! |---|---|---|
//! | input `depth` | `[1, 1, 96, 160]` | normalised depth in `[0, 1]` (1 = 20 m or more), row 0 at the top |
//! | input `obs` | `[1, 9, 3, 5]` | the observation map, `obs[0][ch][r][c]` = [`ObsMap`]`[r * 5 + c][ch]` |
//! | output: the last layer's name (`head` in the shipped files) | `[1, 35, 3, 5]` | raw head channels per anchor, `out[0][ch][r][c]` = [`HeadOut`]`[(r * 5 + c) * 35 + ch]` |
//!
//! The float reference is HWC; ONNX is NCHW, so only the layout of the three graph tensors
//! differs, never a value. Each architecture layer becomes the node(s) of the same name:
//! a `Conv` (weights `<name>.weight` OIHW and `<name>.bias`), then a `Relu` when the layer has
//! one; an `Add` (then `Relu`); a `Concat` on the channel axis. Batch norm is folded into the
//! convolution exactly as [`FoldedConv::fold`] folds it (the same `f32` operations, so the
//! exported weights are the reference's own), or, with [`ExportOptions::keep_bn`], kept as a
//! `BatchNormalization` node after the raw convolution, as `torch.onnx.export` writes a
//! network in eval mode without folding.
//!
//! ## The protobuf
//!
//! [`pb`] declares the part of `onnx.proto` this export writes (and `yopo import` reads), with prost's derive and the
//! field numbers of that file; proto3 leaves unset fields out of the bytes, so the subset is a
//! valid ONNX model. The tests decode what they write and onnxruntime runs it
//! (`tests/tests/onnx_onnxruntime.rs`).

use anyhow::{bail, Context, Result};
use prost::Message;

use crate::model::arch::{Arch, Conv, Layer, DEPTH, OBS};
use crate::model::float_ref::{FloatParams, FoldedConv, HeadOut, ObsMap};
use yopo_core::config::{GRID_COLS, GRID_ROWS, HEAD_CHANNELS, N_ANCHORS, OBS_CHANNELS};

/// ONNX operator set the graph is written against.
pub const OPSET: i64 = 17;
/// ONNX IR version of that operator set (ONNX 1.12).
pub const IR_VERSION: i64 = 8;

/// The part of `onnx.proto` (ONNX 1.12 and later) the export writes.
pub mod pb {
    /// `TensorProto.DataType.FLOAT`.
    pub const FLOAT: i32 = 1;
    /// `AttributeProto.AttributeType.FLOAT`.
    pub const ATTR_FLOAT: i32 = 1;
    /// `AttributeProto.AttributeType.INT`.
    pub const ATTR_INT: i32 = 2;
    /// `AttributeProto.AttributeType.INTS`.
    pub const ATTR_INTS: i32 = 7;

    /// `ModelProto`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct ModelProto {
        /// IR version.
        #[prost(int64, tag = "1")]
        pub ir_version: i64,
        /// Producer tool.
        #[prost(string, tag = "2")]
        pub producer_name: String,
        /// Its version.
        #[prost(string, tag = "3")]
        pub producer_version: String,
        /// Reverse-DNS model namespace.
        #[prost(string, tag = "4")]
        pub domain: String,
        /// Model version.
        #[prost(int64, tag = "5")]
        pub model_version: i64,
        /// Free text.
        #[prost(string, tag = "6")]
        pub doc_string: String,
        /// The graph.
        #[prost(message, optional, tag = "7")]
        pub graph: Option<GraphProto>,
        /// Operator sets used.
        #[prost(message, repeated, tag = "8")]
        pub opset_import: Vec<OperatorSetIdProto>,
        /// Key-value metadata.
        #[prost(message, repeated, tag = "14")]
        pub metadata_props: Vec<StringStringEntryProto>,
    }

    /// `OperatorSetIdProto`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct OperatorSetIdProto {
        /// Operator domain (empty: the default `ai.onnx`).
        #[prost(string, tag = "1")]
        pub domain: String,
        /// Operator set version.
        #[prost(int64, tag = "2")]
        pub version: i64,
    }

    /// `StringStringEntryProto`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct StringStringEntryProto {
        /// Key.
        #[prost(string, tag = "1")]
        pub key: String,
        /// Value.
        #[prost(string, tag = "2")]
        pub value: String,
    }

    /// `GraphProto`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct GraphProto {
        /// Nodes in topological order.
        #[prost(message, repeated, tag = "1")]
        pub node: Vec<NodeProto>,
        /// Graph name.
        #[prost(string, tag = "2")]
        pub name: String,
        /// Constant tensors (the weights).
        #[prost(message, repeated, tag = "5")]
        pub initializer: Vec<TensorProto>,
        /// Free text.
        #[prost(string, tag = "10")]
        pub doc_string: String,
        /// Graph inputs.
        #[prost(message, repeated, tag = "11")]
        pub input: Vec<ValueInfoProto>,
        /// Graph outputs.
        #[prost(message, repeated, tag = "12")]
        pub output: Vec<ValueInfoProto>,
    }

    /// `NodeProto`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct NodeProto {
        /// Input tensor names.
        #[prost(string, repeated, tag = "1")]
        pub input: Vec<String>,
        /// Output tensor names.
        #[prost(string, repeated, tag = "2")]
        pub output: Vec<String>,
        /// Node name.
        #[prost(string, tag = "3")]
        pub name: String,
        /// Operator.
        #[prost(string, tag = "4")]
        pub op_type: String,
        /// Attributes.
        #[prost(message, repeated, tag = "5")]
        pub attribute: Vec<AttributeProto>,
    }

    /// `AttributeProto` (the float, int, ints and tensor kinds).
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct AttributeProto {
        /// Attribute name.
        #[prost(string, tag = "1")]
        pub name: String,
        /// Float value.
        #[prost(float, optional, tag = "2")]
        pub f: Option<f32>,
        /// Int value.
        #[prost(int64, optional, tag = "3")]
        pub i: Option<i64>,
        /// Tensor value (a `Constant` node's `value`; read only).
        #[prost(message, optional, tag = "5")]
        pub t: Option<TensorProto>,
        /// Ints value.
        #[prost(int64, repeated, tag = "8")]
        pub ints: Vec<i64>,
        /// Which of the values is set (`ATTR_*`).
        #[prost(int32, tag = "20")]
        pub r#type: i32,
    }

    /// `TensorProto` (dense, little-endian `raw_data`).
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TensorProto {
        /// Shape.
        #[prost(int64, repeated, tag = "1")]
        pub dims: Vec<i64>,
        /// Element type (`FLOAT`).
        #[prost(int32, tag = "2")]
        pub data_type: i32,
        /// Elements of a `FLOAT` tensor written without `raw_data`.
        #[prost(float, repeated, tag = "4")]
        pub float_data: Vec<f32>,
        /// Name.
        #[prost(string, tag = "8")]
        pub name: String,
        /// Elements, row-major, little-endian.
        #[prost(bytes = "vec", tag = "9")]
        pub raw_data: Vec<u8>,
        /// Where the data is: 0 in this message, 1 in an external file (read: refused).
        #[prost(int32, tag = "14")]
        pub data_location: i32,
    }

    /// `ValueInfoProto`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct ValueInfoProto {
        /// Tensor name.
        #[prost(string, tag = "1")]
        pub name: String,
        /// Its type.
        #[prost(message, optional, tag = "2")]
        pub r#type: Option<TypeProto>,
        /// Free text.
        #[prost(string, tag = "3")]
        pub doc_string: String,
    }

    /// `TypeProto` with its `tensor_type` member (the one-member `oneof` is wire-identical).
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TypeProto {
        /// Tensor type.
        #[prost(message, optional, tag = "1")]
        pub tensor_type: Option<TypeProtoTensor>,
    }

    /// `TypeProto.Tensor`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TypeProtoTensor {
        /// Element type.
        #[prost(int32, tag = "1")]
        pub elem_type: i32,
        /// Shape.
        #[prost(message, optional, tag = "2")]
        pub shape: Option<TensorShapeProto>,
    }

    /// `TensorShapeProto`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TensorShapeProto {
        /// Dimensions.
        #[prost(message, repeated, tag = "1")]
        pub dim: Vec<Dimension>,
    }

    /// `TensorShapeProto.Dimension` with a fixed size (`dim_value` of the `oneof`).
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct Dimension {
        /// Size.
        #[prost(int64, optional, tag = "1")]
        pub dim_value: Option<i64>,
    }
}

/// What [`export`] writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExportOptions {
    /// Keep batch norm as `BatchNormalization` nodes (raw convolution weights) instead of
    /// folding it into the convolutions.
    pub keep_bn: bool,
}

fn ints(name: &str, v: &[usize]) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.into(),
        ints: v.iter().map(|&x| x as i64).collect(),
        r#type: pb::ATTR_INTS,
        ..Default::default()
    }
}

fn int(name: &str, v: i64) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.into(),
        i: Some(v),
        r#type: pb::ATTR_INT,
        ..Default::default()
    }
}

fn float(name: &str, v: f32) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.into(),
        f: Some(v),
        r#type: pb::ATTR_FLOAT,
        ..Default::default()
    }
}

fn tensor(name: String, dims: &[usize], data: &[f32]) -> pb::TensorProto {
    pb::TensorProto {
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: pb::FLOAT,
        name,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

fn value_info(name: &str, dims: [usize; 4], doc: &str) -> pb::ValueInfoProto {
    pb::ValueInfoProto {
        name: name.into(),
        r#type: Some(pb::TypeProto {
            tensor_type: Some(pb::TypeProtoTensor {
                elem_type: pb::FLOAT,
                shape: Some(pb::TensorShapeProto {
                    dim: dims
                        .iter()
                        .map(|&d| pb::Dimension {
                            dim_value: Some(d as i64),
                        })
                        .collect(),
                }),
            }),
        }),
        doc_string: doc.into(),
    }
}

fn node(op: &str, name: &str, input: Vec<String>, output: String) -> pb::NodeProto {
    pb::NodeProto {
        input,
        output: vec![output],
        name: name.into(),
        op_type: op.into(),
        attribute: Vec::new(),
    }
}

/// The folded weights of `f` back in OIHW order.
fn folded_oihw(f: &FoldedConv) -> Vec<f32> {
    let c = &f.conv;
    let (co, ci, k) = (c.out_channels, c.in_channels, c.kernel);
    let mut w = vec![0.0f32; f.w_kc.len()];
    for o in 0..co {
        for i in 0..ci {
            for y in 0..k {
                for x in 0..k {
                    w[((o * ci + i) * k + y) * k + x] = f.w_kc[((y * k + x) * ci + i) * co + o];
                }
            }
        }
    }
    w
}

/// The nodes and weights of one convolution layer; its output tensor is `c.name`.
fn conv_nodes(
    c: &Conv,
    params: &FloatParams,
    eps: f32,
    opts: &ExportOptions,
    nodes: &mut Vec<pb::NodeProto>,
    weights: &mut Vec<pb::TensorProto>,
) -> Result<()> {
    let (co, ci, k) = (c.out_channels, c.in_channels, c.kernel);
    let wname = format!("{}.weight", c.name);
    let bname = format!("{}.bias", c.name);
    let bn = opts.keep_bn && c.bn;
    if bn {
        weights.push(tensor(
            wname.clone(),
            &[co, ci, k, k],
            params.get(&wname, &[co, ci, k, k])?,
        ));
        if c.bias {
            weights.push(tensor(bname.clone(), &[co], params.get(&bname, &[co])?));
        }
    } else {
        let f = FoldedConv::fold(c, params, eps)?;
        weights.push(tensor(wname.clone(), &[co, ci, k, k], &folded_oihw(&f)));
        // Folding gives a bias where batch norm was; a convolution with neither has none.
        if c.bias || c.bn {
            weights.push(tensor(bname.clone(), &[co], &f.bias));
        }
    }
    let mut inputs = vec![c.input.clone(), wname];
    if c.bias || (c.bn && !bn) {
        inputs.push(bname);
    }
    let last = |suffix: &str, is_last: bool| {
        if is_last {
            c.name.clone()
        } else {
            format!("{}.{suffix}", c.name)
        }
    };
    let conv_out = last("conv", !bn && !c.relu);
    let mut conv = node("Conv", &c.name, inputs, conv_out.clone());
    conv.attribute = vec![
        ints("kernel_shape", &[k, k]),
        ints("strides", &[c.stride, c.stride]),
        ints("pads", &[c.pad, c.pad, c.pad, c.pad]),
        ints("dilations", &[1, 1]),
        int("group", 1),
    ];
    nodes.push(conv);
    let mut x = conv_out;
    if bn {
        let names = ["weight", "bias", "running_mean", "running_var"];
        let mut ins = vec![x];
        for n in names {
            let key = format!("{}.bn.{n}", c.name);
            weights.push(tensor(key.clone(), &[co], params.get(&key, &[co])?));
            ins.push(key);
        }
        let out = last("bn", !c.relu);
        let mut b = node(
            "BatchNormalization",
            &format!("{}.bn", c.name),
            ins,
            out.clone(),
        );
        b.attribute = vec![float("epsilon", eps)];
        nodes.push(b);
        x = out;
    }
    if c.relu {
        nodes.push(node(
            "Relu",
            &format!("{}.relu", c.name),
            vec![x],
            c.name.clone(),
        ));
    }
    Ok(())
}

/// The ONNX model of `arch` with weights `params`, as a protobuf message.
pub fn build(arch: &Arch, params: &FloatParams, opts: &ExportOptions) -> Result<pb::ModelProto> {
    arch.validate()?;
    let mut nodes = Vec::new();
    let mut weights = Vec::new();
    for layer in &arch.layers {
        match layer {
            Layer::Conv(c) => conv_nodes(c, params, arch.bn_eps, opts, &mut nodes, &mut weights)?,
            Layer::Add(a) => {
                let sum = if a.relu {
                    format!("{}.sum", a.name)
                } else {
                    a.name.clone()
                };
                nodes.push(node("Add", &a.name, a.inputs.to_vec(), sum.clone()));
                if a.relu {
                    nodes.push(node(
                        "Relu",
                        &format!("{}.relu", a.name),
                        vec![sum],
                        a.name.clone(),
                    ));
                }
            }
            Layer::Concat(c) => {
                let mut n = node("Concat", &c.name, c.inputs.clone(), c.name.clone());
                n.attribute = vec![int("axis", 1)];
                nodes.push(n);
            }
        }
    }
    let out = arch.layers.last().context("empty graph")?.name();
    if out == DEPTH || out == OBS {
        bail!("the graph's output is one of its inputs");
    }
    let (h, w) = (arch.input.height, arch.input.width);
    let graph = pb::GraphProto {
        node: nodes,
        name: arch.name.clone(),
        initializer: weights,
        doc_string: format!("YOPO planner network `{}` (yopo architecture file)", arch.name),
        input: vec![
            value_info(
                DEPTH,
                [1, 1, h, w],
                "normalised depth in [0, 1] (1 = 20 m or more), row 0 at the top",
            ),
            value_info(
                OBS,
                [1, arch.obs_channels, GRID_ROWS, GRID_COLS],
                "observation map per anchor: body-frame velocity, acceleration and goal in the anchor's frame",
            ),
        ],
        output: vec![value_info(
            out,
            [1, HEAD_CHANNELS, GRID_ROWS, GRID_COLS],
            "raw head channels per anchor (decode with yopo_core::decode)",
        )],
    };
    Ok(pb::ModelProto {
        ir_version: IR_VERSION,
        producer_name: "yopo".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        domain: "org.yopo".into(),
        model_version: 1,
        doc_string: "YOPO-MINCO planner network, float (exported by `yopo export-onnx`)".into(),
        graph: Some(graph),
        opset_import: vec![pb::OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        metadata_props: vec![
            pb::StringStringEntryProto {
                key: "yopo.arch".into(),
                value: arch.name.clone(),
            },
            pb::StringStringEntryProto {
                key: "yopo.batch_norm".into(),
                value: if opts.keep_bn { "kept" } else { "folded" }.into(),
            },
        ],
    })
}

/// The ONNX model of `arch` with weights `params`, serialized.
pub fn export(arch: &Arch, params: &FloatParams, opts: &ExportOptions) -> Result<Vec<u8>> {
    Ok(build(arch, params, opts)?.encode_to_vec())
}

/// The frames file of `tests/onnx/onnxruntime_peer.py`: per frame the 96 x 160 depth values
/// (row-major) and the observation map in NCHW (`[9][3][5]`), `f32` little-endian.
pub fn frames_file(frames: &[(&[f32], &ObsMap)]) -> Vec<u8> {
    let mut out = Vec::new();
    for (depth, obs) in frames {
        out.extend(depth.iter().flat_map(|v| v.to_le_bytes()));
        for ch in 0..OBS_CHANNELS {
            for cell in obs.iter() {
                out.extend(cell[ch].to_le_bytes());
            }
        }
    }
    out
}

/// Head outputs written by the peer (`n * 35 * 3 * 5` `f32`, NCHW) as the float reference's
/// [`HeadOut`]s (HWC).
pub fn head_outputs(bytes: &[u8]) -> Result<Vec<HeadOut>> {
    let per = N_ANCHORS * HEAD_CHANNELS * 4;
    if bytes.is_empty() || !bytes.len().is_multiple_of(per) {
        bail!(
            "{} bytes of head outputs, not a multiple of {per}",
            bytes.len()
        );
    }
    Ok(bytes
        .chunks_exact(per)
        .map(|frame| {
            let mut out = [0.0f32; N_ANCHORS * HEAD_CHANNELS];
            for (i, b) in frame.chunks_exact(4).enumerate() {
                let (ch, k) = (i / N_ANCHORS, i % N_ANCHORS);
                out[k * HEAD_CHANNELS + ch] = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
            out
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arch::repo_path;
    use crate::model::calib::synthetic_samples;
    use crate::model::init::random_params;

    fn compact() -> (Arch, FloatParams) {
        let arch = Arch::load(&repo_path("weights/arch/compact.json")).unwrap();
        let params = random_params(&arch, 3, &synthetic_samples(0, 2)).unwrap();
        (arch, params)
    }

    #[test]
    fn the_bytes_decode_to_the_graph_of_the_architecture() {
        let (arch, params) = compact();
        for keep_bn in [false, true] {
            let opts = ExportOptions { keep_bn };
            let bytes = export(&arch, &params, &opts).unwrap();
            let m = pb::ModelProto::decode(bytes.as_slice()).unwrap();
            assert_eq!(m, build(&arch, &params, &opts).unwrap());
            assert_eq!((m.ir_version, m.opset_import[0].version), (8, 17));
            let g = m.graph.unwrap();
            let convs: Vec<&Conv> = arch.convs().collect();
            let n_op = |op: &str| g.node.iter().filter(|n| n.op_type == op).count();
            assert_eq!(n_op("Conv"), convs.len());
            let bns = convs.iter().filter(|c| c.bn).count();
            assert_eq!(n_op("BatchNormalization"), if keep_bn { bns } else { 0 });
            // Every node input is a graph input, a weight or an earlier node's output.
            let mut known: Vec<String> = g.input.iter().map(|v| v.name.clone()).collect();
            known.extend(g.initializer.iter().map(|t| t.name.clone()));
            for n in &g.node {
                for i in &n.input {
                    assert!(known.contains(i), "node {} reads undefined `{i}`", n.name);
                }
                known.extend(n.output.iter().cloned());
            }
            // Every architecture layer's tensor exists under its own name.
            for l in &arch.layers {
                assert!(known.iter().any(|k| k == l.name()), "{}", l.name());
            }
            assert_eq!(g.output[0].name, arch.layers.last().unwrap().name());
        }
    }

    #[test]
    fn folded_weights_are_the_float_references_own() {
        let (arch, params) = compact();
        let g = build(&arch, &params, &ExportOptions::default())
            .unwrap()
            .graph
            .unwrap();
        let c = arch.convs().next().unwrap();
        let f = FoldedConv::fold(c, &params, arch.bn_eps).unwrap();
        let w = g
            .initializer
            .iter()
            .find(|t| t.name == format!("{}.weight", c.name))
            .unwrap();
        let data: Vec<f32> = w
            .raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let (co, ci, k) = (c.out_channels, c.in_channels, c.kernel);
        assert_eq!(w.dims, vec![co as i64, ci as i64, k as i64, k as i64]);
        let back = crate::model::float_ref::oihw_to_kc(&data, co, ci, k, &vec![1.0; co]);
        assert_eq!(back, f.w_kc);
    }

    #[test]
    fn missing_weights_name_the_tensor() {
        let (arch, mut params) = compact();
        let c = arch.convs().nth(1).unwrap().name.clone();
        params.tensors.remove(&format!("{c}.weight"));
        let e = export(&arch, &params, &ExportOptions::default()).unwrap_err();
        assert!(format!("{e:#}").contains(&format!("{c}.weight")), "{e:#}");
    }
}
