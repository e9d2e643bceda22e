//! The float network as ONNX, run by a peer no one here wrote: `yopo export-onnx`'s model in
//! onnxruntime (`tests/onnx/onnxruntime_peer.py run`: the onnx checker's full check, then one
//! thread, default graph optimisations) gives the float reference's head outputs within 1e-4,
//! for the shipped compact weights (batch norm folded and kept) and for random weights of the
//! upstream ResNet-18 network.
//!
//! Needs Python 3 with `onnx` and `onnxruntime`, so it is ignored by `cargo test --workspace`;
//! `.ci/run` installs both and runs it (`cargo test --workspace --test onnx_onnxruntime --
//! --ignored`).
use std::process::Command;

use yopo_host::model::arch::{repo_path, Arch};
use yopo_host::model::calib::{synthetic_samples, HELD_OUT};
use yopo_host::model::float_ref::{FloatModel, FloatParams};
use yopo_host::model::init::random_params;
use yopo_host::model::onnx::{export, frames_file, head_outputs, ExportOptions};

/// Largest |onnxruntime - float reference| over the head outputs of a few frames.
fn max_difference(name: &str, arch: &Arch, params: &FloatParams, opts: ExportOptions) -> f32 {
    let dir = std::env::temp_dir().join(format!("yopo-onnx-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("model.onnx");
    std::fs::write(&model, export(arch, params, &opts).unwrap()).unwrap();
    let samples = synthetic_samples(HELD_OUT, 3);
    let frames: Vec<_> = samples
        .iter()
        .map(|s| (s.depth.as_slice(), &s.obs))
        .collect();
    let frames_path = dir.join("frames.f32");
    std::fs::write(&frames_path, frames_file(&frames)).unwrap();
    let out = dir.join("out.f32");
    let run = Command::new("python3")
        .arg(repo_path("tests/onnx/onnxruntime_peer.py"))
        .arg("run")
        .arg("--model")
        .arg(&model)
        .arg("--frames")
        .arg(&frames_path)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("python3");
    assert!(
        run.status.success(),
        "onnxruntime peer failed (pip install onnx onnxruntime):\n{}{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    print!("{name}: {}", String::from_utf8_lossy(&run.stdout));
    let theirs = head_outputs(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(theirs.len(), samples.len());
    let float = FloatModel::new(arch, params).unwrap();
    let mut worst = 0.0f32;
    for (s, t) in samples.iter().zip(&theirs) {
        let ours = float.forward(&s.depth, &s.obs).unwrap();
        let scale = ours.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(scale > 1e-3, "{name}: the head output is all but zero");
        for (a, b) in ours.iter().zip(t) {
            worst = worst.max((a - b).abs());
        }
    }
    std::fs::remove_dir_all(&dir).ok();
    println!("{name}: max |onnxruntime - float reference| = {worst:.2e}");
    worst
}

#[test]
#[ignore = "needs python3 with onnx and onnxruntime (.ci/run installs them)"]
fn onnxruntime_runs_the_export_as_the_float_reference_does() {
    let compact = Arch::load(&repo_path("weights/arch/compact.json")).unwrap();
    let shipped = FloatParams::load(&repo_path("weights/compact.safetensors")).unwrap();
    for keep_bn in [false, true] {
        let name = if keep_bn { "compact-bn" } else { "compact" };
        let d = max_difference(name, &compact, &shipped, ExportOptions { keep_bn });
        assert!(d <= 1e-4, "{name}: {d}");
    }
    let r18 = Arch::load(&repo_path("weights/arch/upstream-r18.json")).unwrap();
    let params = random_params(&r18, 7, &synthetic_samples(0, 2)).unwrap();
    let d = max_difference(
        "upstream-r18",
        &r18,
        &params,
        ExportOptions { keep_bn: true },
    );
    assert!(d <= 1e-4, "upstream-r18: {d}");
}
