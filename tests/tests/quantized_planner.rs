//! Cross-crate: the committed int8 blob of the compact network (`weights/compact-random.blob`,
//! written by `yopo quantize`) runs in the core planner on a simulator-camera frame, and its
//! head agrees with the host float reference of the same network on the same preprocessed
//! frame.

use glam::Quat;
use yopo_core::blob::{checksum, Model};
use yopo_core::config::PlannerConfig;
use yopo_core::nn::exec::Kernels;
use yopo_core::observe::{observation_map, State};
use yopo_core::planner::Planner;
use yopo_core::preprocess::{preprocess_f32, DepthEncoding, DepthFrame, PreprocessConfig};
use yopo_core::self_test::{SelfTestError, KNOWN_ANSWER_BYTES};
use yopo_host::model::arch::builder;
use yopo_host::model::calib::synthetic_samples;
use yopo_host::model::float_ref::FloatModel;
use yopo_host::world::camera::DepthCamera;
use yopo_host::world::{MazeKind, World, WorldParams, START};

static BLOB: &[u8] = include_bytes!("../../weights/compact-random.blob");

/// Both shipped blobs carry the boot self-test's known answer, and the host's kernels
/// reproduce it bit for bit; a known answer of another blob (same architecture, other weights)
/// is a mismatch. (On the Cortex-M7: `tests/firmware/src/bin/selftest.rs`.)
#[test]
fn the_shipped_blobs_pass_their_boot_self_test_and_not_each_others() {
    static TRAINED: &[u8] = include_bytes!("../../weights/compact.blob");
    let mut depth = vec![0i8; yopo_core::preprocess::INPUT_PIXELS];
    for blob in [BLOB, TRAINED] {
        let model = Model::from_bytes(blob).unwrap();
        let mut arena = vec![0u8; model.arena_bytes()];
        for kernels in [Kernels::Reference, Kernels::Fast] {
            model.self_test(kernels, &mut arena, &mut depth).unwrap();
        }
        let planner = Planner::new(PlannerConfig::UPSTREAM, model).unwrap();
        let mut arena = vec![0u8; planner.arena_bytes()];
        planner.self_test(&mut arena).unwrap();
    }
    // The random blob's weights under the trained blob's known answer.
    let answer_len = KNOWN_ANSWER_BYTES;
    let mut swapped = BLOB.to_vec();
    let at = swapped.len() - answer_len;
    swapped[at..].copy_from_slice(&TRAINED[TRAINED.len() - answer_len..]);
    let crc = checksum(&swapped).unwrap();
    swapped[16..20].copy_from_slice(&crc.to_le_bytes());
    let model = Model::from_bytes(&swapped).unwrap();
    let mut arena = vec![0u8; model.arena_bytes()];
    let r = model.self_test(Kernels::Fast, &mut arena, &mut depth);
    assert!(
        matches!(r, Err(SelfTestError::Mismatch { differing, .. }) if differing > 100),
        "{r:?}"
    );
}

#[test]
fn compact_blob_plans_and_matches_float_reference_on_a_sim_frame() {
    let cfg = PlannerConfig::UPSTREAM;
    let world = World::generate(&WorldParams::new(MazeKind::Forest, 0));
    let raw = DepthCamera::upstream().render(&world, START, Quat::IDENTITY);
    let bytes: Vec<u8> = raw
        .millimetres
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let frame = DepthFrame {
        width: raw.width as u16,
        height: raw.height as u16,
        encoding: DepthEncoding::Mono16Mm,
        step: 0,
        big_endian: false,
        data: &bytes,
    };
    let state = State {
        vel: [3.0, 0.2, 0.0],
        acc: [0.5, 0.0, 0.0],
        goal: [20.0, 0.0, 0.0],
    };

    // int8: the core planner end to end (preprocess, network, decode, select, MINCO).
    let model = Model::from_bytes(BLOB).expect("committed blob validates");
    let mut planner = Planner::new(cfg, model).expect("planner");
    let mut arena = vec![0u8; planner.arena_bytes()];
    let report = planner.plan(&mut arena, &frame, &state).expect("plan");
    assert!(report.plan.trajectory.duration() > 0.0);
    assert!(report.head.iter().all(|v| v.is_finite()));

    // float: the host reference of the same random network on the same preprocessed frame.
    let arch = builder::compact();
    let params =
        yopo_host::model::init::random_params(&arch, 1, &synthetic_samples(0, 8)).expect("weights");
    let float = FloatModel::new(&arch, &params).expect("float model");
    let mut depth = vec![0f32; 96 * 160];
    preprocess_f32(&frame, &PreprocessConfig::from_planner(&cfg), &mut depth).expect("preprocess");
    let obs = observation_map(&cfg, &state).expect("obs");
    let head = float.forward(&depth, &obs).expect("forward");

    let signal: f64 = head.iter().map(|v| (*v as f64).powi(2)).sum();
    let noise: f64 = head
        .iter()
        .zip(&report.head)
        .map(|(f, q)| ((f - q) as f64).powi(2))
        .sum();
    let sqnr = 10.0 * (signal / noise).log10();
    eprintln!(
        "int8 planner vs float reference head SQNR {sqnr:.2} dB, anchor {}",
        report.plan.anchor
    );
    assert!(sqnr > 10.0, "int8 vs float head SQNR {sqnr:.1} dB");
}
