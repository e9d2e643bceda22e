//! Firmware in the loop: the Cortex-M7 co-processor image (`tests/firmware`, `coprocessor`)
//! flies 3 s of one benchmark episode in QEMU through `yopo sim --planner firmware`; every plan
//! equals the host core's and the image's own instruction counts agree with the timing model.
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target, so it is ignored by
//! `cargo test --workspace`; `.ci/run` runs it (`cargo test --workspace --test
//! firmware_in_the_loop -- --ignored`).
use clap::Parser;
use yopo_host::cli::Cli;
use yopo_host::model::arch::repo_path;

/// Runs `yopo sim --planner firmware` with the shipped `compact` weights (the image's default
/// model), one thread, no pictures and `args`, into a fresh directory; the run itself fails on any plan mismatch, bench failure or
/// QEMU error. Returns the directory and the image's figures (`firmware.json`).
fn fly_firmware(name: &str, args: &[&str]) -> (std::path::PathBuf, serde_json::Value) {
    let out = std::env::temp_dir().join(format!("yopo-fil-{name}-{}", std::process::id()));
    let out_s = out.display().to_string();
    let weights = repo_path("weights").display().to_string();
    let mut argv = vec![
        "yopo",
        "sim",
        "--planner",
        "firmware",
        "--weights-dir",
        &weights,
        "--model",
        "compact",
    ];
    argv.extend_from_slice(args);
    argv.extend_from_slice(&["--threads", "1", "--no-pictures", "--out", &out_s]);
    yopo_host::cli::run(Cli::parse_from(argv)).expect("the firmware run");
    let text = std::fs::read_to_string(out.join("firmware/firmware.json")).unwrap();
    (out, serde_json::from_str(&text).unwrap())
}

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (run by .ci/run)"]
fn the_image_flies_an_episode_and_every_plan_is_the_host_cores() {
    let (out, s) = fly_firmware("first", &["--episodes", "1", "--max-flight-s", "3"]);
    let plans = s["plans"].as_u64().unwrap();
    // 3 s at one plan per `ceil(compute / 33.3 ms)` 30 Hz frames, compute from the measured
    // worst case (`weights/timing/compact.json`, 480 MHz, CPI 1): within a third of that.
    let timing = std::fs::read_to_string(repo_path("weights/timing/compact.json")).unwrap();
    let timing: serde_json::Value = serde_json::from_str(&timing).unwrap();
    let compute_s = timing["inference_max"].as_f64().unwrap() / 480e6;
    let frames_per_plan = (compute_s * 30.0).ceil();
    let expected = 3.0 * 30.0 / frames_per_plan;
    let (lo, hi) = (
        (expected * 2.0 / 3.0) as u64,
        (expected * 4.0 / 3.0).ceil() as u64,
    );
    assert!(
        (lo..=hi).contains(&plans),
        "{plans} plans, expected about {expected}"
    );
    assert_eq!(s["mismatches"].as_u64(), Some(0));
    assert_eq!(s["images"].as_u64(), Some(1));
    // Heartbeats (due every 100 ms of the image's instruction clock) go out while the image
    // waits for a frame's state, between plans: with plans of at least 66.7 ms (two frames
    // apart) one is due at least every second wait.
    let heartbeats = s["heartbeats"].as_u64().unwrap();
    assert!(
        heartbeats + 1 >= plans / 2,
        "{heartbeats} heartbeats, {plans} plans"
    );
    for key in ["mean_vs_model_pct", "max_vs_model_pct"] {
        let pct = s[key].as_f64().unwrap();
        assert!(pct.abs() < 5.0, "{key} = {pct} %");
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// The image's dead-end recovery in the loop: in front of a wall (walls, seed 10000, 6 m/s) it
/// scans and detours, and every one of those plans (guidance included) is the host core's.
#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (run by .ci/run)"]
fn the_image_scans_and_detours_as_the_host_core_does() {
    let (out, s) = fly_firmware(
        "walls",
        &[
            "--mazes",
            "walls",
            "--seeds",
            "1",
            "--scenarios",
            "straight",
            "--speeds",
            "6",
            "--densities",
            "1",
            "--max-flight-s",
            "10",
        ],
    );
    assert_eq!(s["mismatches"].as_u64(), Some(0));
    let csv = std::fs::read_to_string(out.join("firmware/episodes.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    let field = |name: &str| -> u32 {
        let i = header.iter().position(|h| *h == name).unwrap();
        row[i].parse().unwrap()
    };
    assert!(field("scan_frames") >= 3, "{csv}");
    assert!(field("detour_frames") >= 10, "{csv}");
    let _ = std::fs::remove_dir_all(&out);
}
