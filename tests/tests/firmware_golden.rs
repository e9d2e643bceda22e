//! Golden determinism, host side: the int8 planner on the committed golden inputs gives the
//! committed expected bytes (postcard plan + head hash per case); the firmware image
//! (`tests/firmware`, run by `tests/firmware/run-qemu.sh`) checks the same files in QEMU, so
//! host == committed == Cortex-M7.
//!
//! Regenerate (after the model, the planner or the simulator changed on purpose):
//!
//! ```sh
//! UPDATE_GOLDEN=1 cargo test -p yopo-tests --test firmware_golden
//! ```
//!
//! Inputs: simulator frames (four maze kinds, both encodings, big endian with row padding, a
//! degraded frame, two with the D435-like errors the simulator flies with) and the three real PCL frames of `tests/data/pcl/`, the
//! latter decimated to 160 x 96 at exactly the pixels the planner's nearest resampling reads
//! from 640 x 480 (`decimated_real_frames_plan_like_native` proves the plans are identical).

#[path = "../firmware/src/golden.rs"]
#[allow(dead_code)]
mod golden;

use std::fmt::Write as _;
use std::path::PathBuf;

use glam::{Quat, Vec3};
use golden::{
    Case, CaseCamera, Expected, ExpectedHeader, InputsHeader, FORMAT_VERSION, MODEL_BLOB,
};
use yopo_core::blob::Model;
use yopo_core::config::PlannerConfig;
use yopo_core::nn::exec::Kernels;
use yopo_core::observe::observation_map;
use yopo_core::planner::{PlanReport, Planner, DEPTH_BYTES};
use yopo_core::preprocess::{DepthEncoding, DepthFrame};
use yopo_host::model::arch::repo_path;
use yopo_host::recording::tiff::read_depth_tiff;
use yopo_host::recording::Depth;
use yopo_host::sim::sensing::d435_noise;
use yopo_host::world::camera::{DepthCamera, Intrinsics, NoiseModel};
use yopo_host::world::{MazeKind, World, WorldParams, START};

const REGEN: &str = "UPDATE_GOLDEN=1 cargo test -p yopo-tests --test firmware_golden";

fn golden_dir() -> PathBuf {
    repo_path("tests/firmware/golden")
}

fn pcl_dir() -> PathBuf {
    repo_path("tests/data/pcl")
}

const PCL_FRAMES: [&str; 3] = [
    "frame_20121214T142255.814212_depth.tiff",
    "frame_20121214T142256.068683_depth.tiff",
    "frame_20121214T142256.332395_depth.tiff",
];

/// An owned [`Case`].
struct OwnedCase {
    name: String,
    reset: bool,
    width: u16,
    height: u16,
    encoding: u8,
    big_endian: bool,
    step: u32,
    vel: [f32; 3],
    acc: [f32; 3],
    goal: [f32; 3],
    data: Vec<u8>,
    camera: Option<CaseCamera>,
}

impl OwnedCase {
    /// A little-endian `16UC1` frame without row padding.
    fn mono16(
        name: &str,
        reset: bool,
        (width, height): (usize, usize),
        state: ([f32; 3], [f32; 3], [f32; 3]),
        data: Vec<u8>,
        camera: Option<CaseCamera>,
    ) -> OwnedCase {
        OwnedCase {
            name: name.to_string(),
            reset,
            width: width as u16,
            height: height as u16,
            encoding: 0,
            big_endian: false,
            step: 0,
            vel: state.0,
            acc: state.1,
            goal: state.2,
            data,
            camera,
        }
    }

    fn case(&self) -> Case<'_> {
        Case {
            name: &self.name,
            reset: self.reset,
            width: self.width,
            height: self.height,
            encoding: self.encoding,
            big_endian: self.big_endian,
            step: self.step,
            vel: self.vel,
            acc: self.acc,
            goal: self.goal,
            data: &self.data,
            camera: self.camera,
        }
    }
}

/// SplitMix64 of `x`: a per-pixel deterministic dropout decision.
fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

#[allow(clippy::too_many_arguments)]
fn sim_case(
    name: &str,
    kind: MazeKind,
    seed: u64,
    offset: Vec3,
    yaw: f32,
    encoding: u8,
    big_endian: bool,
    dropout: f32,
    reset: bool,
    state: ([f32; 3], [f32; 3], [f32; 3]),
) -> OwnedCase {
    let world = World::generate(&WorldParams::new(kind, seed));
    let raw = DepthCamera::upstream().render(&world, START + offset, Quat::from_rotation_z(yaw));
    let (w, h) = (raw.width, raw.height);
    let bpp = if encoding == 0 { 2 } else { 4 };
    // Big-endian frames get 16 bytes of row padding, as some drivers align rows.
    let step = if big_endian { w * bpp + 16 } else { 0 };
    let mut data = Vec::new();
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let hole = dropout > 0.0
                && (mix(i as u64 ^ seed) >> 40) as f32 / (1u64 << 24) as f32 > 1.0 - dropout;
            let px: Vec<u8> = match (encoding, big_endian) {
                (0, false) => (if hole { 0 } else { raw.millimetres[i] })
                    .to_le_bytes()
                    .to_vec(),
                (0, true) => (if hole { 0 } else { raw.millimetres[i] })
                    .to_be_bytes()
                    .to_vec(),
                (_, false) => (if hole { f32::NAN } else { raw.metres[i] })
                    .to_le_bytes()
                    .to_vec(),
                (_, true) => (if hole { f32::NAN } else { raw.metres[i] })
                    .to_be_bytes()
                    .to_vec(),
            };
            data.extend_from_slice(&px);
        }
        if step > 0 {
            data.resize(data.len() + (step - w * bpp), 0);
        }
    }
    OwnedCase {
        name: name.to_string(),
        reset,
        width: w as u16,
        height: h as u16,
        encoding,
        big_endian,
        step: step as u32,
        vel: state.0,
        acc: state.1,
        goal: state.2,
        data,
        camera: None,
    }
}

/// An upstream-camera frame with the D435-like errors `yopo sim` flies with (its realistic
/// sensing: noise, edge and thin-structure holes, no return beyond 10 m), as `16UC1`: the
/// wide no-return regions of open scenes are the hole filling's most expensive input.
fn sim_d435_case(
    name: &str,
    kind: MazeKind,
    seed: u64,
    state: ([f32; 3], [f32; 3], [f32; 3]),
) -> OwnedCase {
    let world = World::generate(&WorldParams::new(kind, seed));
    let mut cam = DepthCamera::upstream();
    cam.noise = Some(d435_noise(seed));
    let raw = cam.render_frame(&world, START, Quat::IDENTITY, 0);
    let data = raw
        .millimetres
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    OwnedCase::mono16(name, true, (raw.width, raw.height), state, data, None)
}

/// A frame of `intrinsics` (pitched down by `pitch`), with the simulator's default sensor
/// noise, as `16UC1` in `units_per_metre`; the case's camera is `intrinsics` scaled by
/// `upscale` (the firmware repeats each pixel `upscale` x `upscale` times).
#[allow(clippy::too_many_arguments)]
fn camera_case(
    name: &str,
    kind: MazeKind,
    seed: u64,
    intrinsics: Intrinsics,
    pitch: f32,
    units_per_metre: f32,
    upscale: u8,
    min_depth: bool,
    reset: bool,
    state: ([f32; 3], [f32; 3], [f32; 3]),
) -> OwnedCase {
    let world = World::generate(&WorldParams::new(kind, seed));
    let mut cam = DepthCamera::new(intrinsics, 20.0, pitch);
    cam.noise = Some(NoiseModel {
        seed,
        ..NoiseModel::default()
    });
    let raw = cam.render_frame(&world, START, Quat::IDENTITY, 0);
    let data: Vec<u8> = raw
        .metres
        .iter()
        .flat_map(|&m| {
            let v = if m.is_finite() && m > 0.0 {
                (m * units_per_metre).round().min(65535.0) as u16
            } else {
                0
            };
            v.to_le_bytes()
        })
        .collect();
    let k = intrinsics.scaled(usize::from(upscale), 1);
    OwnedCase::mono16(
        name,
        reset,
        (raw.width, raw.height),
        state,
        data,
        Some(CaseCamera {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            units_per_metre,
            pitch,
            min_depth,
            upscale,
        }),
    )
}

/// A PCL 640 x 480 frame as millimetres.
fn pcl_millimetres(file: &str) -> (u32, u32, Vec<u16>) {
    let f = read_depth_tiff(pcl_dir().join(file)).expect("real PCL frame (tests/data/pcl)");
    match f.depth {
        Depth::Mono16Mm(mm) => (f.width, f.height, mm),
        Depth::Float32M(_) => panic!("PCL frames are 16UC1"),
    }
}

/// The PCL frame decimated to 160 x 96 at the pixels nearest resampling reads from 640 x 480
/// (`src = floor(dst * 640 / 160)`, `floor(dst * 480 / 96)`).
fn pcl_decimated(file: &str) -> Vec<u8> {
    let (w, h, mm) = pcl_millimetres(file);
    assert_eq!((w, h), (640, 480));
    let mut data = Vec::with_capacity(160 * 96 * 2);
    for dy in 0..96usize {
        for dx in 0..160usize {
            let (sx, sy) = (dx * 640 / 160, dy * 480 / 96);
            data.extend_from_slice(&mm[sy * 640 + sx].to_le_bytes());
        }
    }
    data
}

fn build_cases() -> Vec<OwnedCase> {
    let mut cases = vec![
        sim_case(
            "sim/forest-0/start",
            MazeKind::Forest,
            0,
            Vec3::ZERO,
            0.0,
            0,
            false,
            0.0,
            true,
            ([2.0, 0.0, 0.0], [0.0; 3], [20.0, 0.0, 0.0]),
        ),
        sim_case(
            "sim/forest-0/ahead",
            MazeKind::Forest,
            0,
            Vec3::new(1.5, 0.3, 0.0),
            0.1,
            0,
            false,
            0.0,
            false,
            ([3.0, 0.2, 0.0], [0.5, 0.0, 0.0], [18.5, -1.0, 0.0]),
        ),
        sim_case(
            "sim/walls-1/start-32FC1",
            MazeKind::Walls,
            1,
            Vec3::ZERO,
            0.0,
            1,
            false,
            0.03,
            true,
            ([1.0, 0.0, 0.1], [0.0; 3], [15.0, 5.0, 1.0]),
        ),
        sim_case(
            "sim/columns-2/degraded",
            MazeKind::Columns,
            2,
            Vec3::ZERO,
            -0.2,
            0,
            false,
            0.6,
            true,
            ([4.0, -0.5, 0.0], [0.0, 1.0, 0.0], [30.0, 0.0, -1.0]),
        ),
        sim_case(
            "sim/cave-3/big-endian-padded",
            MazeKind::Cave,
            3,
            Vec3::ZERO,
            0.0,
            0,
            true,
            0.02,
            true,
            ([2.5, 0.0, -0.2], [-0.3, 0.0, 0.0], [12.0, 2.0, 0.5]),
        ),
        sim_d435_case(
            "sim/forest-0/d435-sensing",
            MazeKind::Forest,
            0,
            ([3.0, 0.0, 0.0], [0.0; 3], [20.0, 0.0, 0.0]),
        ),
        sim_d435_case(
            "sim/columns-2/d435-sensing",
            MazeKind::Columns,
            2,
            ([3.0, 0.3, 0.0], [0.0; 3], [20.0, -2.0, 0.0]),
        ),
    ];
    for (i, file) in PCL_FRAMES.iter().enumerate() {
        cases.push(OwnedCase {
            name: format!("pcl/{}", file.trim_end_matches("_depth.tiff")),
            reset: i == 0,
            width: 160,
            height: 96,
            encoding: 0,
            big_endian: false,
            step: 0,
            vel: [1.0, 0.0, 0.0],
            acc: [0.0; 3],
            goal: [5.0, 0.0, 0.0],
            data: pcl_decimated(file),
            camera: None,
        });
    }
    // Real camera profiles (last: the planner keeps a configured camera). A D435-like 848 x 480
    // frame (rendered at 424 x 240, each pixel repeated 2 x 2), nearest and minimum depth, and
    // an L515-like 0.25 mm camera pitched down 10 deg.
    let d435 = Intrinsics::D435.scaled(1, 2);
    let state = ([2.0, 0.0, 0.0], [0.0; 3], [20.0, 1.0, 0.0]);
    cases.push(camera_case(
        "d435/forest-4/848x480-nearest",
        MazeKind::Forest,
        4,
        d435,
        0.0,
        1000.0,
        2,
        false,
        true,
        state,
    ));
    cases.push(camera_case(
        "d435/forest-4/848x480-min-depth",
        MazeKind::Forest,
        4,
        d435,
        0.0,
        1000.0,
        2,
        true,
        true,
        state,
    ));
    let l515 = Intrinsics {
        width: 424,
        height: 240,
        fx: 302.8,
        fy: 302.8,
        cx: 210.9,
        cy: 121.4,
    };
    cases.push(camera_case(
        "l515-like/columns-5/424x240-pitch-10deg",
        MazeKind::Columns,
        5,
        l515,
        10f32.to_radians(),
        4000.0,
        1,
        false,
        true,
        ([3.0, 0.0, 0.0], [0.0; 3], [25.0, -2.0, 0.0]),
    ));
    cases
}

fn encode_inputs(cases: &[OwnedCase]) -> Vec<u8> {
    let mut out = postcard::to_stdvec(&InputsHeader {
        version: FORMAT_VERSION,
        count: cases.len() as u32,
    })
    .unwrap();
    for c in cases {
        out.extend(postcard::to_stdvec(&c.case()).unwrap());
    }
    out
}

/// One case's result: (plan bytes, head hash, depth fields, report).
type Outcome = (Vec<u8>, u64, [u32; 5], PlanReport);

/// Runs the planner over the cases in order, as the firmware does.
fn run_cases(inputs: &[u8]) -> Vec<(String, Outcome)> {
    let model = Model::from_bytes(MODEL_BLOB).expect("model blob validates");
    let mut planner = Planner::new(PlannerConfig::UPSTREAM, model).expect("planner");
    let mut arena = vec![0u8; planner.arena_bytes()];
    let (_, records) = golden::inputs(inputs).expect("inputs.bin parses");
    let mut out = Vec::new();
    let mut buf = vec![0u8; golden::FRAME_BYTES_MAX];
    for case in records {
        let case = case.expect("case decodes");
        golden::configure(&mut planner, &case).expect("the case's camera");
        if case.reset {
            planner.reset();
        }
        let frame = case.frame_in(&mut buf).expect("known encoding");
        let report = planner
            .plan(&mut arena, &frame, &case.state())
            .unwrap_or_else(|e| panic!("{}: {e}", case.name));
        let mut buf = [0u8; golden::PLAN_BYTES_MAX];
        let (plan, head, depth) = golden::result(&report, &mut buf).expect("plan encodes");
        out.push((case.name.to_string(), (plan.to_vec(), head, depth, report)));
    }
    out
}

fn encode_expected(inputs: &[u8], results: &[(String, Outcome)]) -> (Vec<u8>, String) {
    let run_fnv = results
        .iter()
        .fold(golden::FNV_OFFSET, |h, (_, (p, head, _, _))| {
            golden::chain(h, p, *head)
        });
    let header = ExpectedHeader {
        version: FORMAT_VERSION,
        blob_len: MODEL_BLOB.len() as u32,
        blob_fnv: golden::fnv1a(MODEL_BLOB),
        inputs_fnv: golden::fnv1a(inputs),
        count: results.len() as u32,
        run_fnv,
    };
    let mut bin = postcard::to_stdvec(&header).unwrap();
    let mut txt = String::new();
    writeln!(
        txt,
        "# yopo golden plans ({REGEN})\n# model {} bytes fnv {:016x}; inputs fnv {:016x}; run fnv {:016x}",
        header.blob_len, header.blob_fnv, header.inputs_fnv, header.run_fnv
    )
    .unwrap();
    writeln!(
        txt,
        "# name | anchor score duration_s | flags | head fnv | plan fnv (bytes) | invalid passes scan degraded out-of-view"
    )
    .unwrap();
    for (name, (plan, head, depth, report)) in results {
        bin.extend(
            postcard::to_stdvec(&Expected {
                name,
                plan,
                head_fnv: *head,
                depth: *depth,
            })
            .unwrap(),
        );
        let f = report.plan.flags;
        let flags: Vec<&str> = [
            (f.braking, "braking"),
            (f.all_invalid, "all_invalid"),
            (f.degraded_input, "degraded_input"),
            (f.state_invalid, "state_invalid"),
            (f.solve_failed, "solve_failed"),
            (f.continuity, "continuity"),
            (f.invalid_config, "invalid_config"),
        ]
        .iter()
        .filter(|(on, _)| *on)
        .map(|(_, n)| *n)
        .collect();
        writeln!(
            txt,
            "{name} | {} {:.6} {:.4} | {} | {head:016x} | {:016x} ({} B) | {} {} {} {} {}",
            report.plan.anchor,
            report.plan.score,
            report.plan.duration(),
            if flags.is_empty() {
                "-".to_string()
            } else {
                flags.join(",")
            },
            golden::fnv1a(plan),
            plan.len(),
            depth[0],
            depth[1],
            depth[2],
            depth[3],
            depth[4]
        )
        .unwrap();
    }
    (bin, txt)
}

fn read(name: &str) -> Vec<u8> {
    let p = golden_dir().join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e} (regenerate: {REGEN})", p.display()))
}

/// Serialises the tests that read the golden files (regeneration writes them).
static FILES: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn update() -> bool {
    std::env::var_os("UPDATE_GOLDEN").is_some_and(|v| v != "0")
}

#[test]
fn golden_plans_match_the_committed_bytes() {
    let _files = FILES.lock().unwrap_or_else(|e| e.into_inner());
    let inputs = if update() {
        let inputs = encode_inputs(&build_cases());
        std::fs::create_dir_all(golden_dir()).unwrap();
        std::fs::write(golden_dir().join("inputs.bin"), &inputs).unwrap();
        inputs
    } else {
        read("inputs.bin")
    };
    let results = run_cases(&inputs);
    assert!(results.len() >= 8);
    let (bin, txt) = encode_expected(&inputs, &results);
    if update() {
        std::fs::write(golden_dir().join("expected.bin"), &bin).unwrap();
        std::fs::write(golden_dir().join("expected.txt"), &txt).unwrap();
        eprintln!(
            "wrote {} ({} cases)\n{txt}",
            golden_dir().display(),
            results.len()
        );
    }
    let committed = read("expected.bin");
    let (header, records) = golden::expected(&committed).expect("expected.bin parses");
    assert_eq!(
        (header.blob_len, header.blob_fnv),
        (MODEL_BLOB.len() as u32, golden::fnv1a(MODEL_BLOB)),
        "expected.bin belongs to another model blob; regenerate: {REGEN}"
    );
    assert_eq!(
        header.inputs_fnv,
        golden::fnv1a(&inputs),
        "inputs.bin changed; regenerate: {REGEN}"
    );
    let records: Vec<Expected<'_>> = records.map(|r| r.expect("record decodes")).collect();
    assert_eq!(records.len(), results.len());
    for (e, (name, (plan, head, depth, _))) in records.iter().zip(&results) {
        assert_eq!(e.name, name);
        assert_eq!(e.plan, plan.as_slice(), "{name}: plan bytes differ");
        assert_eq!(e.head_fnv, *head, "{name}: head hash differs");
        assert_eq!(e.depth, *depth, "{name}: preprocessing statistics differ");
    }
    assert_eq!(bin, committed);
    // Not degenerate: the cases exercise different anchors, the degraded flag and continuity.
    let anchors: std::collections::BTreeSet<u8> =
        results.iter().map(|r| r.1 .3.plan.anchor).collect();
    assert!(
        anchors.len() >= 2,
        "all cases pick the same anchor: {anchors:?}"
    );
    assert!(results.iter().any(|r| r.1 .3.plan.flags.degraded_input));
}

#[test]
fn golden_inputs_are_what_their_sources_give() {
    let _files = FILES.lock().unwrap_or_else(|e| e.into_inner());
    let inputs = encode_inputs(&build_cases());
    assert!(
        inputs == read("inputs.bin"),
        "the simulator or the PCL frames no longer give tests/firmware/golden/inputs.bin; regenerate: {REGEN}"
    );
}

#[test]
fn decimated_real_frames_plan_like_native() {
    let model = Model::from_bytes(MODEL_BLOB).unwrap();
    let mut native = Planner::new(PlannerConfig::UPSTREAM, model.clone()).unwrap();
    let mut small = Planner::new(PlannerConfig::UPSTREAM, model).unwrap();
    let mut arena = vec![0u8; native.arena_bytes()];
    let state = golden::Case {
        name: "",
        reset: true,
        width: 0,
        height: 0,
        encoding: 0,
        big_endian: false,
        step: 0,
        vel: [1.0, 0.0, 0.0],
        acc: [0.0; 3],
        goal: [5.0, 0.0, 0.0],
        data: &[],
        camera: None,
    }
    .state();
    for file in PCL_FRAMES {
        let (w, h, mm) = pcl_millimetres(file);
        let bytes: Vec<u8> = mm.iter().flat_map(|v| v.to_le_bytes()).collect();
        let frame = |width, height, data| DepthFrame {
            width,
            height,
            encoding: DepthEncoding::Mono16Mm,
            step: 0,
            big_endian: false,
            data,
        };
        let a = native
            .plan(&mut arena, &frame(w as u16, h as u16, &bytes), &state)
            .unwrap();
        let dec = pcl_decimated(file);
        let b = small
            .plan(&mut arena, &frame(160, 96, &dec), &state)
            .unwrap();
        assert_eq!(a.head.map(f32::to_bits), b.head.map(f32::to_bits), "{file}");
        assert_eq!(a.plan, b.plan, "{file}");
        assert_eq!(a.depth, b.depth, "{file}");
    }
}

/// The committed head hashes are also what the plain reference kernels give (the fast kernels
/// on the host and the DSP kernel on the Cortex-M7 must equal the reference anyway; this ties
/// the golden files to the definition). Two cases, to keep the dev-profile test short.
#[test]
fn golden_heads_are_the_reference_kernels_heads() {
    let _files = FILES.lock().unwrap_or_else(|e| e.into_inner());
    let inputs = read("inputs.bin");
    let committed = read("expected.bin");
    let (_, expected) = golden::expected(&committed).unwrap();
    let expected: Vec<Expected<'_>> = expected.map(|r| r.unwrap()).collect();
    let model = Model::from_bytes(MODEL_BLOB).unwrap();
    let mut planner = Planner::new(PlannerConfig::UPSTREAM, model.clone()).unwrap();
    let mut arena = vec![0u8; planner.arena_bytes()];
    let mut model_arena = vec![0u8; model.arena_bytes()];
    let (_, cases) = golden::inputs(&inputs).unwrap();
    let mut checked = 0;
    for (case, want) in cases.map(|c| c.unwrap()).zip(&expected) {
        if case.camera.is_some() {
            break; // the camera cases come last; the two checked ones are before them
        }
        if case.reset {
            planner.reset();
        }
        // The planner leaves the quantized depth image in the first DEPTH_BYTES of its arena.
        planner
            .plan(&mut arena, &case.frame().unwrap(), &case.state())
            .unwrap();
        if !(case.name.ends_with("/start") || case.name.ends_with("/degraded")) {
            continue;
        }
        let depth: Vec<i8> = arena[..DEPTH_BYTES][..96 * 160]
            .iter()
            .map(|&b| b as i8)
            .collect();
        let obs = observation_map(&PlannerConfig::UPSTREAM, &case.state()).unwrap();
        let mut head = [0f32; 525];
        model
            .run_with(
                Kernels::Reference,
                &mut model_arena,
                &depth,
                &obs,
                &mut head,
            )
            .unwrap();
        assert_eq!(golden::head_hash(&head), want.head_fnv, "{}", case.name);
        checked += 1;
    }
    assert_eq!(checked, 2);
}
