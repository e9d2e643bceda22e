//! The fuzz corpora as ordinary tests (stable, no libFuzzer): every file under
//! `fuzz/corpus/<target>/` and `fuzz/regressions/<target>/` goes through the target's check
//! (`yopo_fuzz::<target>::check`), which asserts the target's invariants.
//!
//! The seed files (`seed-*`) are generated here from real inputs: tiny synthetic blobs, every
//! link message, MAVLink streams and frame records (unsigned and signed), head outputs of the
//! shipped model on simulator frames, simulator depth frames in both encodings. `UPDATE_CORPUS=1 cargo test -p yopo-tests --test fuzz_corpora` rewrites
//! them; without it the test checks that the committed seeds are what this file generates.
//! Files found by fuzzing (`cargo fuzz cmin`-ed) sit beside them under their hash names.
use glam::{Quat, Vec3};
use std::path::{Path, PathBuf};
use yopo_core::anchor::column_yaw;
use yopo_core::blob::Model;
use yopo_core::config::PlannerConfig;
use yopo_core::config::GRID_COLS;
use yopo_core::decode::RAW_LEN;
use yopo_core::link::{
    encode, Fault, FaultCode, Health, Heartbeat, Message, PlanMsg, PoseMsg, Role, StateMsg,
    MAX_ENCODED_FRAME,
};
use yopo_core::nn::synth::{tiny_model, TINY_WEIGHTS_BYTES};
use yopo_core::observe::State;
use yopo_core::plan::{plan_from_head, PlanFlags};
use yopo_core::planner::Planner;
use yopo_core::preprocess::{DepthEncoding, DepthFrame, INPUT_PIXELS};
use yopo_core::recovery::{Recovery, RecoveryConfig};
use yopo_core::self_test::{seal, sealed_len, DEFAULT_SEED};
use yopo_host::model::arch::repo_path;
use yopo_host::world::camera::DepthCamera;
use yopo_host::world::{MazeKind, World, WorldParams, START};

const REGEN: &str = "UPDATE_CORPUS=1 cargo test -p yopo-tests --test fuzz_corpora";

fn fuzz_dir() -> PathBuf {
    repo_path("fuzz")
}

/// A simulator frame: 160 x 90 millimetres and metres.
fn sim_frame(kind: MazeKind, seed: u64, yaw: f32) -> (Vec<u8>, Vec<u8>) {
    let world = World::generate(&WorldParams::new(kind, seed));
    let raw =
        DepthCamera::upstream().render(&world, START + Vec3::ZERO, Quat::from_rotation_z(yaw));
    assert_eq!((raw.width, raw.height), (160, 90));
    let mm = raw
        .millimetres
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let m = raw.metres.iter().flat_map(|v| v.to_le_bytes()).collect();
    (mm, m)
}

fn state(i: u32) -> State {
    let s = i as f32;
    State {
        vel: [3.0 + s, 0.5 - s, 0.1],
        acc: [0.2, -0.4 * s, 0.0],
        goal: [20.0, 4.0 * s - 2.0, 0.5],
    }
}

fn tiny_blob(seed: u64, width: usize) -> Vec<u8> {
    let mut w = vec![0u8; TINY_WEIGHTS_BYTES];
    let mut b = vec![0u8; TINY_WEIGHTS_BYTES + 64 * 1024];
    let n = tiny_model(seed, width, &mut w, &mut b).expect("tiny model");
    b.truncate(n);
    b
}

fn messages() -> Vec<(&'static str, Message)> {
    let st = StateMsg {
        seq: 7,
        timestamp_us: 1_234_567,
        vel: [3.0, 0.1, -0.2],
        acc: [0.5, 0.0, 0.1],
        goal: [15.0, -2.0, 0.5],
        pose: Some(PoseMsg {
            position: [4.0, -1.5, 2.0],
            attitude: [0.96, 0.0, 0.0, 0.28],
        }),
    };
    let cfg = PlannerConfig::UPSTREAM;
    let mut raw = [0.0f32; RAW_LEN];
    raw[7 * 35 + 14] = 2.0;
    let plan = plan_from_head(&cfg, &st.state(), &raw, None, PlanFlags::default());
    vec![
        ("state", Message::State(st)),
        ("plan", Message::Plan(PlanMsg::from_plan(8, &st, &plan))),
        (
            "heartbeat",
            Message::Heartbeat(Heartbeat {
                seq: 300,
                role: Role::Planner,
                health: Health::Degraded,
                uptime_ms: 99_000,
                rx_frames: 1_000_000,
                rx_errors: 3,
            }),
        ),
        (
            "fault",
            Message::Fault(Fault {
                seq: 2,
                code: FaultCode::DepthTimeout,
                detail: 120,
                timestamp_us: u64::MAX,
            }),
        ),
    ]
}

/// `(target, name, bytes)` of every seed.
fn seeds() -> Vec<(&'static str, String, Vec<u8>)> {
    let mut out = Vec::new();
    for (seed, width) in [(1u64, 1usize), (2, 1)] {
        out.push((
            "blob",
            format!("tiny-{seed}-w{width}"),
            tiny_blob(seed, width),
        ));
    }
    // One with the boot self-test's known answer (the flag, the trailer, its length checks).
    let mut sealed = tiny_blob(3, 1);
    let model = Model::from_bytes(&sealed).expect("tiny model");
    let (len, need) = (sealed.len(), sealed_len(&model).expect("sealed length"));
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut depth = vec![0i8; INPUT_PIXELS];
    sealed.resize(need, 0);
    seal(&mut sealed, len, DEFAULT_SEED, &mut arena, &mut depth).expect("seal");
    out.push(("blob", "tiny-3-w1-sealed".into(), sealed));

    let mut stream = vec![0u8];
    for (name, msg) in messages() {
        let mut wire = [0u8; MAX_ENCODED_FRAME];
        let n = encode(&msg, &mut wire).expect("encode");
        out.push(("link", format!("frame-{name}"), wire[..n - 1].to_vec()));
        stream.extend_from_slice(&wire[..n]);
        // The raw frame (version, id, payload): COBS-decode the frame and drop the CRC.
        let mut raw = vec![0u8; n];
        let m = cobs::decode(&wire[..n - 1], &mut raw).expect("cobs");
        out.push(("link", format!("raw-{name}"), raw[..m - 4].to_vec()));
    }
    out.push(("link", "stream".into(), stream));
    for (name, bytes) in yopo_fuzz::mavlink::seeds() {
        out.push(("mavlink", name, bytes));
    }

    let frames = [
        ("forest", sim_frame(MazeKind::Forest, 1, 0.0)),
        ("walls", sim_frame(MazeKind::Walls, 2, 0.4)),
    ];
    for (name, (mm, m)) in &frames {
        out.push((
            "preprocess",
            format!("{name}-16uc1"),
            yopo_fuzz::preprocess::input(0, DepthEncoding::Mono16Mm, false, mm),
        ));
        out.push((
            "preprocess",
            format!("{name}-32fc1"),
            yopo_fuzz::preprocess::input(0, DepthEncoding::Float32M, false, m),
        ));
    }
    // A 640 x 480 frame tiled from one row of a simulator frame (flags bit 2).
    let mut tiled =
        yopo_fuzz::preprocess::input(3, DepthEncoding::Mono16Mm, false, &frames[0].1 .0[..320]);
    tiled[3] |= 4;
    out.push(("preprocess", "tiled-640x480".into(), tiled));
    // A D435-like camera (848 x 480, 87 deg, principal point off centre) and an L515-like one
    // pitched down (0.25 mm units), frames tiled from simulator rows.
    let d435 = [131, 128, 16, 246, 0, 0];
    let l515 = [170, 128, 8, 8, 1, 20];
    for (name, size, fields) in [("d435", (848, 480), d435), ("l515-pitch", (640, 480), l515)] {
        for min_depth in [false, true] {
            let mode = if min_depth { "min" } else { "nearest" };
            out.push((
                "preprocess",
                format!("{name}-{mode}"),
                yopo_fuzz::preprocess::camera_input(
                    size,
                    fields,
                    min_depth,
                    DepthEncoding::Mono16Mm,
                    true,
                    &frames[1].1 .0[320 * 40..320 * 41],
                ),
            ));
        }
    }

    // Planner inputs, and the shipped model's heads on them for the head target.
    let model = Model::from_bytes(yopo_fuzz::planner::BLOB).expect("shipped blob");
    for (i, (name, (mm, _))) in frames.iter().enumerate() {
        let st = state(i as u32);
        out.push((
            "planner",
            (*name).to_string(),
            yopo_fuzz::planner::input(&st, 0, DepthEncoding::Mono16Mm, mm),
        ));
        out.push((
            "planner",
            format!("{name}-d435-min"),
            yopo_fuzz::planner::camera_input(&st, (848, 480), d435, true, &mm[320 * 30..320 * 31]),
        ));
        let mut planner = Planner::new(PlannerConfig::UPSTREAM, model.clone()).expect("planner");
        let mut arena = vec![0u8; planner.arena_bytes()];
        let frame = DepthFrame {
            width: 160,
            height: 90,
            encoding: DepthEncoding::Mono16Mm,
            step: 0,
            big_endian: false,
            data: mm,
        };
        let report = planner.plan(&mut arena, &frame, &st).expect("plan");
        out.push((
            "head",
            format!("{name}-6ms"),
            yopo_fuzz::head::input(6.0, &st, &report.head, None),
        ));
        out.push((
            "head",
            format!("{name}-3ms-previous"),
            yopo_fuzz::head::input(3.0, &st, &report.head, Some([2.0, 0.5, 0.0])),
        ));
    }
    let mut special = [0.0f32; RAW_LEN];
    let values = [
        f32::NAN,
        f32::INFINITY,
        -f32::INFINITY,
        f32::MAX,
        -f32::MAX,
        1e-45,
        -0.0,
        40.0,
    ];
    for (i, v) in special.iter_mut().enumerate() {
        *v = values[i % values.len()];
    }
    out.push((
        "head",
        "special-values".into(),
        yopo_fuzz::head::input(6.0, &state(0), &special, None),
    ));
    out.push((
        "head",
        "zeros".into(),
        yopo_fuzz::head::input(6.0, &state(0), &[0.0; RAW_LEN], None),
    ));

    // Recovery flights: open, a dead end that gives up, a wall open to the right that the
    // camera turns to (the heading follows the plans at 90 deg/s, a plan every 100 ms).
    let all = (1u16 << 15) - 1;
    let open: Vec<_> = (0..30)
        .map(|_| (100_000, [2.0, 0.0, 0.0], [20.0, 0.0, 0.0], all))
        .collect();
    out.push(("recovery", "open".into(), yopo_fuzz::recovery::input(&open)));
    let dead: Vec<_> = (0..120)
        .map(|_| (100_000, [0.0; 3], [20.0, 0.0, 0.0], 0))
        .collect();
    out.push((
        "recovery",
        "dead-end".into(),
        yopo_fuzz::recovery::input(&dead),
    ));
    let cfg = PlannerConfig::UPSTREAM;
    let mut rec = Recovery::new(RecoveryConfig::DEFAULT, &cfg).expect("recovery");
    let mut heading = 0.0f32;
    let mut wall = Vec::new();
    for i in 0..150u64 {
        let mut m = 0u16;
        for c in 0..GRID_COLS {
            let b = (heading + column_yaw(&cfg, c) + std::f32::consts::PI)
                .rem_euclid(2.0 * std::f32::consts::PI)
                - std::f32::consts::PI;
            if (-2.1..-1.0).contains(&b) {
                m |= 0b100001000010000 >> (GRID_COLS - 1 - c);
            }
        }
        let goal = [20.0 * (-heading).cos(), 20.0 * (-heading).sin(), 0.0];
        let st = State {
            vel: [0.0; 3],
            acc: [0.0; 3],
            goal,
        };
        let plan = rec.update(
            i * 100_000,
            &cfg,
            &st,
            &plan_from_head(&cfg, &st, &[0.0; RAW_LEN], None, PlanFlags::default()),
            m,
        );
        if let Some(y) = plan.guidance.yaw_target() {
            heading += y.clamp(-0.157, 0.157);
        }
        wall.push((100_000, [0.0; 3], goal, m));
    }
    out.push((
        "recovery",
        "wall-open-right".into(),
        yopo_fuzz::recovery::input(&wall),
    ));
    // The memory: a turn in place in front of a near wall (points leave the view and are
    // gathered) with a path back into them, then a step ahead.
    let mut turn: Vec<_> = (0..20)
        .map(|i| {
            (
                100_000,
                [0.0, 0.0, 1.5],
                i as f32 * 0.15,
                [i as u8, 0xa0],
                [-1.0, 0.5, 0.0],
                [-1.0, 1.0, 0.0],
                [-2.0, 2.0],
            )
        })
        .collect();
    turn.push((
        100_000,
        [0.0; 3],
        0.0,
        [1, 0xa0],
        [0.0; 3],
        [1.0, 0.0, 0.0],
        [2.0, 0.0],
    ));
    out.push((
        "memory",
        "turn-by-a-wall".into(),
        yopo_fuzz::memory::input(&turn),
    ));
    out
}

/// Serialises the tests that read the corpus (regeneration writes it).
static FILES: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn seed_corpora_are_what_their_sources_give() {
    let _files = FILES.lock().unwrap_or_else(|e| e.into_inner());
    let update = std::env::var_os("UPDATE_CORPUS").is_some_and(|v| v != "0");
    for (target, name, bytes) in seeds() {
        let p = fuzz_dir()
            .join("corpus")
            .join(target)
            .join(format!("seed-{name}"));
        if update {
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(&p, &bytes).unwrap();
        } else {
            let have = std::fs::read(&p)
                .unwrap_or_else(|e| panic!("{}: {e} (regenerate: {REGEN})", p.display()));
            assert!(
                have == bytes,
                "{} is stale (regenerate: {REGEN})",
                p.display()
            );
        }
    }
}

#[test]
fn corpora_and_regressions_hold_the_invariants() {
    let _files = FILES.lock().unwrap_or_else(|e| e.into_inner());
    let mut failures = Vec::new();
    for (target, check) in yopo_fuzz::TARGETS {
        let mut n = 0;
        for sub in ["corpus", "regressions"] {
            for p in files(&fuzz_dir().join(sub).join(target)) {
                let data = std::fs::read(&p).unwrap();
                if std::panic::catch_unwind(|| check(&data)).is_err() {
                    failures.push(p.display().to_string());
                }
                n += 1;
            }
        }
        assert!(
            n > 0,
            "no corpus for fuzz target {target} (regenerate: {REGEN})"
        );
        println!("{target}: {n} inputs");
    }
    assert!(
        failures.is_empty(),
        "inputs that break an invariant: {failures:?}"
    );
}

/// The `mavlink` harness itself (its invariant checks must hold on real frames and catch a
/// frame taken without the key).
mod mavlink_harness {
    use yopo_core::link::mavlink::signing::SigningState;
    use yopo_core::link::mavlink::{MavlinkConfig, MavlinkEndpoint};
    use yopo_fuzz::mavlink::{build, check, feed, seeds, KEY, MESSAGES, STREAM_KEY};

    fn signed_heartbeat(signer: &mut SigningState) -> Vec<u8> {
        let (id, extra) = MESSAGES[0];
        build(id, extra, (1, 1), 0, &[0; 9], Some(signer))
    }

    fn endpoint(key: yopo_core::link::mavlink::Signing) -> MavlinkEndpoint {
        MavlinkEndpoint::new(MavlinkConfig {
            signing: Some(key),
            ..MavlinkConfig::DEFAULT
        })
    }

    #[test]
    fn the_seeds_fly_an_estimate_and_a_goal_in() {
        for (name, bytes) in seeds() {
            check(&bytes);
            if name.starts_with("built") {
                continue;
            }
            let signed = name.ends_with("-signed");
            let mut ep = if signed {
                endpoint(STREAM_KEY)
            } else {
                MavlinkEndpoint::new(MavlinkConfig::DEFAULT)
            };
            feed(&mut ep, &bytes[1..], 0, false);
            let s = ep.stats();
            if signed {
                // Signed with a key the stream endpoint does not have: all refused.
                assert_eq!((s.rx_frames, s.rx_bad_signature), (0, 8), "{name}");
            } else {
                // The other system's ODOMETRY is the one refusal.
                assert_eq!((s.rx_frames, s.rx_errors), (7, 1), "{name}");
                assert!(ep.goal().is_some() && ep.state().is_some(), "{name}");
            }
        }
    }

    #[test]
    fn built_frames_are_taken_and_their_replays_refused() {
        let mut ep = endpoint(KEY);
        let hb = signed_heartbeat(&mut SigningState::new());
        assert_eq!(feed(&mut ep, &hb, 0, true), 1);
        assert!(ep.autopilot_age_us(0).is_some());
        let before = ep.stats();
        assert_eq!(feed(&mut ep, &hb, 0, true), 1);
        assert_eq!(ep.stats().rx_replayed, before.rx_replayed + 1);
    }

    #[test]
    #[should_panic(expected = "an unsigned-by-us frame was taken")]
    fn the_check_catches_a_frame_taken_without_our_signature() {
        let mut ep = endpoint(KEY);
        let hb = signed_heartbeat(&mut SigningState::new());
        // A frame signed with the endpoint's key fed as if from the untrusted stream.
        feed(&mut ep, &hb, 0, false);
    }
}
