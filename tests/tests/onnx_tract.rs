//! The float network as ONNX in a Rust ONNX runtime: `yopo export-onnx`'s model, loaded and
//! optimised by tract, gives the float reference's head outputs within 1e-4 (the shipped
//! compact weights, batch norm folded and kept; random weights of the upstream ResNet-18).
//!
//! Built only with `--features tract` (`cargo test -p yopo-tests --features tract --test
//! onnx_tract`): tract is a large build, and CI runs the same check against onnxruntime
//! (`tests/tests/onnx_onnxruntime.rs`).
#![cfg(feature = "tract")]

use tract_onnx::prelude::*;
use yopo_core::config::{HEAD_CHANNELS, N_ANCHORS, OBS_CHANNELS};
use yopo_host::model::arch::{repo_path, Arch};
use yopo_host::model::calib::{synthetic_samples, HELD_OUT};
use yopo_host::model::float_ref::{FloatModel, FloatParams};
use yopo_host::model::init::random_params;
use yopo_host::model::onnx::{export, ExportOptions};

/// Largest |tract - float reference| over the head outputs of three held-out frames.
fn max_difference(arch: &Arch, params: &FloatParams, opts: ExportOptions) -> f32 {
    let bytes = export(arch, params, &opts).unwrap();
    let model = tract_onnx::onnx()
        .model_for_read(&mut bytes.as_slice())
        .unwrap()
        .into_optimized()
        .unwrap()
        .into_runnable()
        .unwrap();
    let float = FloatModel::new(arch, params).unwrap();
    let mut worst = 0.0f32;
    for s in synthetic_samples(HELD_OUT, 3) {
        let depth = Tensor::from_shape(&[1, 1, 96, 160], &s.depth).unwrap();
        // NCHW: channel-major over the 3 x 5 cells.
        let obs: Vec<f32> = (0..OBS_CHANNELS)
            .flat_map(|ch| s.obs.iter().map(move |cell| cell[ch]))
            .collect();
        let obs = Tensor::from_shape(&[1, OBS_CHANNELS, 3, 5], &obs).unwrap();
        let out = model.run(tvec!(depth.into(), obs.into())).unwrap();
        let theirs = out[0].as_slice::<f32>().unwrap();
        assert_eq!(theirs.len(), N_ANCHORS * HEAD_CHANNELS);
        let ours = float.forward(&s.depth, &s.obs).unwrap();
        for (i, &t) in theirs.iter().enumerate() {
            let (ch, k) = (i / N_ANCHORS, i % N_ANCHORS);
            worst = worst.max((ours[k * HEAD_CHANNELS + ch] - t).abs());
        }
    }
    worst
}

#[test]
fn tract_runs_the_export_as_the_float_reference_does() {
    let compact = Arch::load(&repo_path("weights/arch/compact.json")).unwrap();
    let shipped = FloatParams::load(&repo_path("weights/compact.safetensors")).unwrap();
    for keep_bn in [false, true] {
        let d = max_difference(&compact, &shipped, ExportOptions { keep_bn });
        println!("compact (batch norm kept: {keep_bn}): max |tract - float reference| = {d:.2e}");
        assert!(d <= 1e-4, "compact, keep_bn {keep_bn}: {d}");
    }
    let r18 = Arch::load(&repo_path("weights/arch/upstream-r18.json")).unwrap();
    let params = random_params(&r18, 7, &synthetic_samples(0, 2)).unwrap();
    let d = max_difference(&r18, &params, ExportOptions { keep_bn: true });
    println!("upstream-r18: max |tract - float reference| = {d:.2e}");
    assert!(d <= 1e-4, "upstream-r18: {d}");
}
