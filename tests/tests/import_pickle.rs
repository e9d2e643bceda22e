//! The PyTorch checkpoints `yopo import --fixture` writes, read by a peer no one here wrote:
//! CPython's own `pickle` and `zipfile` (`tests/import/torch_pickle_check.py` unpickles the
//! state dict as `torch.load` does, with stand-ins for the torch globals, and checks every
//! storage entry against its element count). Every tensor comes back with its upstream name,
//! storage type, shape and row-major strides.
//!
//! Needs Python 3 (no packages), so it is ignored by `cargo test --workspace`; `.ci/run` runs
//! it (`cargo test --workspace --test import_pickle -- --ignored`).
use std::process::Command;

use yopo_host::model::arch::{repo_path, Arch};
use yopo_host::model::calib::synthetic_samples;
use yopo_host::model::import::{upstream_state_dict, write_pth};
use yopo_host::model::init::random_params;

#[test]
#[ignore = "needs python3 (.ci/run runs it)"]
fn cpython_unpickles_the_state_dict() {
    let arch = Arch::load(&repo_path("weights/arch/upstream-r18.json")).unwrap();
    let params = random_params(&arch, 2, &synthetic_samples(0, 1)).unwrap();
    let (tensors, counters) = upstream_state_dict(&arch, &params, true).unwrap();
    let path = std::env::temp_dir().join(format!("yopo-r18-{}.pth", std::process::id()));
    std::fs::write(&path, write_pth(&tensors, &counters).unwrap()).unwrap();
    let out = Command::new("python3")
        .arg(repo_path("tests/import/torch_pickle_check.py"))
        .arg(&path)
        .output()
        .expect("python3");
    std::fs::remove_file(&path).ok();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let state: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(state.len(), tensors.len() + counters.len());
    for (name, shape, _) in &tensors {
        let t = state[name].as_array().unwrap();
        assert_eq!(t[0], "FloatStorage", "{name}");
        let got: Vec<usize> = t[1]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(&got, shape, "{name}");
        let strides: Vec<u64> = t[2]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        let want: Vec<u64> = (0..shape.len())
            .map(|i| shape[i + 1..].iter().product::<usize>() as u64)
            .collect();
        assert_eq!(strides, want, "{name}");
    }
    for name in &counters {
        assert_eq!(state[name].as_array().unwrap()[0], "LongStorage", "{name}");
    }
}
