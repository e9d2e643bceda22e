//! `yopo export-onnx`: the float network (an architecture file and its safetensors weights) as
//! a standard ONNX model, for Netron, onnxruntime or TensorRT (layout in
//! [`crate::model::onnx`]).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use crate::model::arch::{resolve, Arch};
use crate::model::float_ref::FloatParams;
use crate::model::onnx::{build, ExportOptions, OPSET};
use prost::Message;

/// `yopo export-onnx`.
#[derive(Args, Debug, Clone)]
pub struct ExportOnnxArgs {
    /// Architecture file.
    #[arg(long, default_value = "weights/arch/compact.json")]
    pub arch: PathBuf,
    /// Float weights (safetensors, the float reference's keys).
    #[arg(long, default_value = "weights/compact.safetensors")]
    pub weights: PathBuf,
    /// Output ONNX file.
    #[arg(long, default_value = "out/compact.onnx")]
    pub out: PathBuf,
    /// Keep batch norm as BatchNormalization nodes instead of folding it into the convolutions.
    #[arg(long)]
    pub keep_bn: bool,
}

/// Runs `yopo export-onnx`.
pub fn run(a: ExportOnnxArgs) -> Result<()> {
    let arch = Arch::load(&resolve(&a.arch))?;
    let params = FloatParams::load(&resolve(&a.weights))?;
    let model = build(&arch, &params, &ExportOptions { keep_bn: a.keep_bn })?;
    let bytes = model.encode_to_vec();
    if let Some(dir) = a.out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&a.out, &bytes).with_context(|| format!("writing {}", a.out.display()))?;
    let g = model.graph.unwrap_or_default();
    let out = g.output.first().map(|o| o.name.as_str()).unwrap_or("");
    println!(
        "wrote {} ({} bytes): `{}`, ONNX opset {OPSET}, {} nodes, {} weight tensors, batch norm {}",
        a.out.display(),
        bytes.len(),
        arch.name,
        g.node.len(),
        g.initializer.len(),
        if a.keep_bn { "kept" } else { "folded" }
    );
    println!("inputs `depth` [1, 1, 96, 160] and `obs` [1, 9, 3, 5], output `{out}` [1, 35, 3, 5] (NCHW)");
    Ok(())
}
