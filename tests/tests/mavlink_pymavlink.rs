//! MAVLink with a peer no one here wrote: pymavlink plays a PX4-like autopilot against the
//! planner's MAVLink companion (`tests/mavlink/autopilot.py` holds the checks: frames pymavlink
//! accepts, 50 Hz setpoints equal to the core's plan samples, NED signs, the onboard
//! controller's heartbeat, a goal for another component ignored; signed, every frame verified
//! by pymavlink with the key and spoofed goals and a replayed estimate refused).
//!
//! Needs Python 3 with `pymavlink`, so it is ignored by `cargo test --workspace`; `.ci/run`
//! installs pymavlink and runs it (`cargo test --workspace --test mavlink_pymavlink --
//! --ignored`).
use std::net::UdpSocket;
use std::process::Command;
use std::time::Duration;
use yopo_core::config::PlannerConfig;
use yopo_core::link::mavlink::{MavlinkConfig, Signing};
use yopo_host::model::arch::repo_path;
use yopo_host::sim::companion::{
    parse_key, serve, signing_timestamp_now, CompanionOptions, CompanionReport,
};
use yopo_host::sim::planners::{load_blob, Int8Planner};
use yopo_host::world::{MazeKind, World, WorldParams};

/// Serves the companion to `tests/mavlink/autopilot.py` (signed with `key` when given).
fn fly(key: Option<&str>) -> CompanionReport {
    let blob = load_blob(&repo_path("weights/compact.blob")).unwrap();
    let mut planner = Int8Planner::new(&blob, PlannerConfig::at_speed(3.0)).unwrap();
    let world = World::generate(&WorldParams::new(MazeKind::Forest, 1));
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = socket.local_addr().unwrap().port();
    let log = std::env::temp_dir().join(format!(
        "yopo-mavlink-{}-{}.jsonl",
        std::process::id(),
        key.is_some()
    ));
    let signing = key.map(|k| Signing {
        key: parse_key(k).unwrap(),
        link_id: 0,
        initial_timestamp: signing_timestamp_now(),
    });
    let options = CompanionOptions {
        mavlink: MavlinkConfig {
            signing,
            ..MavlinkConfig::DEFAULT
        },
        frame_period: Duration::from_millis(100),
        // The script's DURATION_S: its two legs and a margin.
        duration: Duration::from_secs_f64(9.5),
        autopilot_timeout: Duration::from_secs(3),
        log: Some(log.clone()),
    };
    let script = repo_path("tests/mavlink/autopilot.py");
    let key_args: Vec<String> = key
        .map(|k| vec!["--key".to_string(), k.to_string()])
        .unwrap_or_default();
    let autopilot = std::thread::spawn({
        let log = log.clone();
        move || {
            Command::new("python3")
                .arg(script)
                .args(key_args)
                .args(["--port", &port.to_string(), "--log"])
                .arg(&log)
                .status()
        }
    });
    let report = serve(&socket, &mut planner, &world, &options).unwrap();
    let status = autopilot.join().unwrap().expect("running python3");
    assert!(
        status.success(),
        "the pymavlink autopilot's checks failed ({status})"
    );
    assert!(
        report.estimates > 300 && report.goals >= 8 && report.plans > 40,
        "{report:?}"
    );
    let _ = std::fs::remove_file(&log);
    report
}

#[test]
#[ignore = "needs python3 with pymavlink (run by .ci/run)"]
fn pymavlink_flies_the_companion() {
    let report = fly(None);
    assert_eq!(report.rx_errors, 0, "{report:?}");
}

#[test]
#[ignore = "needs python3 with pymavlink (run by .ci/run)"]
fn signed_pymavlink_flies_the_companion_and_spoofs_are_refused() {
    let report = fly(Some(
        "5d41402abc4b2a76b9719d911017c592aaf54b1e8d9f0f1c1f1e1d1c1b1a1918",
    ));
    // Once a second: an unsigned goal, a goal signed with a wrong key, and (after the first
    // 1.5 s) a replayed estimate. Nothing else is refused.
    assert!(
        report.rx_unsigned >= 8 && report.rx_bad_signature >= 8 && report.rx_replayed >= 6,
        "{report:?}"
    );
    assert_eq!(
        report.rx_errors,
        report.rx_unsigned + report.rx_bad_signature + report.rx_replayed,
        "{report:?}"
    );
}
