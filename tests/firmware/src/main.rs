//! The yopo firmware image: checks the embedded model (CRC, validation, the boot self-test),
//! then runs the full int8 planner (`yopo_core::planner`) on it over the golden cases, compares every plan byte and head hash with the expected
//! files, measures instructions per stage, the stack and the arena, and exits through
//! semihosting with the verdict as the exit code (0 = every case matches the host).
//!
//! The lines starting with `FW ` are parsed by `run-qemu.sh` for the budget table.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use yopo_core::blob::Model;
use yopo_core::config::PlannerConfig;
use yopo_core::nn::exec::Kernels;
use yopo_core::nn::graph::{Graph, Op};
use yopo_core::observe::{observation_map, State};
use yopo_core::planner::{Planner, Stage, DEPTH_BYTES};
use yopo_fw::board::{self, Counter};
use yopo_fw::golden::{self, MODEL_BLOB, PLAN_BYTES_MAX};

const INPUTS_LEN: usize = include_bytes!("../golden/inputs.bin").len();
const EXPECTED_LEN: usize = include_bytes!("../golden/expected.bin").len();

/// Golden inputs, test fixtures outside the flash budget (`GOLDEN` region of `memory-an500.x`).
#[link_section = ".golden.inputs"]
static INPUTS: [u8; INPUTS_LEN] = *include_bytes!("../golden/inputs.bin");

/// Expected plans and hashes, written by the host test.
#[link_section = ".golden.expected"]
static EXPECTED: [u8; EXPECTED_LEN] = *include_bytes!("../golden/expected.bin");

/// The buffer a case's frame is expanded into when it names an `upscale` (848 x 480 from a
/// stored 424 x 240), in the `FRAME` region (external memory, outside the RAM budget).
#[link_section = ".frame"]
static mut FRAME: [u8; golden::FRAME_BYTES_MAX] = [0; golden::FRAME_BYTES_MAX];

/// Planner arena: the quantized depth image and the activation arena, in `.bss` so the
/// linker counts it against the RAM budget. The compact architecture needs
/// 15 360 + 99 976 = 115 336 bytes; `Planner::arena_bytes` is checked at run time.
const ARENA_BYTES: usize = 115_336;
static mut ARENA: [u8; ARENA_BYTES] = [0; ARENA_BYTES];

/// Instructions per stage of one inference.
#[derive(Clone, Copy, Default)]
struct Stages {
    preprocess: u64,
    backbone: u64,
    decode: u64,
}

impl Stages {
    fn total(&self) -> u64 {
        self.preprocess + self.backbone + self.decode
    }

    fn max(self, o: Stages) -> Stages {
        Stages {
            preprocess: self.preprocess.max(o.preprocess),
            backbone: self.backbone.max(o.backbone),
            decode: self.decode.max(o.decode),
        }
    }
}

#[entry]
fn main() -> ! {
    let Some(cp) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = Counter::start(cp.SYST);
    // SAFETY: the only reference to ARENA, taken once, in `main`, which never returns.
    let arena: &mut [u8] = unsafe { &mut *core::ptr::addr_of_mut!(ARENA) };
    // SAFETY: the only reference to FRAME, taken once, as above.
    let frame_buf: &mut [u8] = unsafe { &mut *core::ptr::addr_of_mut!(FRAME) };
    let ok = run(&counter, arena, frame_buf);
    board::exit(ok)
}

fn run(counter: &Counter, arena: &mut [u8], frame_buf: &mut [u8]) -> bool {
    let t0 = counter.instructions();
    let model = match Model::from_bytes(MODEL_BLOB) {
        Ok(m) => m,
        Err(e) => {
            hprintln!("model rejected: {:?}", e);
            return false;
        }
    };
    let load = counter.instructions() - t0;
    let macs = model.macs();
    let mut planner = match Planner::new(PlannerConfig::UPSTREAM, model) {
        Ok(p) => p,
        Err(e) => {
            hprintln!("planner: {:?}", e);
            return false;
        }
    };
    hprintln!("FW model_bytes {}", MODEL_BLOB.len());
    hprintln!("FW model_load_instructions {}", load);
    hprintln!("FW macs {}", macs);
    hprintln!("FW arena_need {}", planner.arena_bytes());
    hprintln!("FW arena_static {}", arena.len());
    if planner.arena_bytes() > arena.len() {
        hprintln!("arena too small");
        return false;
    }
    // Boot self-test: the blob's known input through the fast (DSP) kernels, compared bit for
    // bit with the answer the host's reference kernels stored in the blob. A firmware refuses to
    // plan when it fails (FaultCode::ModelInvalid, detail 1).
    let t = counter.instructions();
    let self_test = planner.self_test(arena);
    hprintln!("FW self_test_instructions {}", counter.instructions() - t);
    if let Err(e) = self_test {
        hprintln!("boot self-test failed: {}", e);
        return false;
    }
    hprintln!("boot self-test passed");

    let (inputs_header, cases) = match golden::inputs(&INPUTS) {
        Ok(x) => x,
        Err(e) => {
            hprintln!("inputs.bin: {:?}", e);
            return false;
        }
    };
    let (header, expected) = match golden::expected(&EXPECTED) {
        Ok(x) => x,
        Err(e) => {
            hprintln!("expected.bin: {:?}", e);
            return false;
        }
    };
    let mut ok = true;
    if header.blob_len as usize != MODEL_BLOB.len() || header.blob_fnv != golden::fnv1a(MODEL_BLOB)
    {
        hprintln!(
            "expected.bin was made with another model blob: regenerate (docs/INTEGRATION.md)"
        );
        ok = false;
    }
    if header.inputs_fnv != golden::fnv1a(&INPUTS) || header.count != inputs_header.count {
        hprintln!("expected.bin was made from other inputs: regenerate");
        ok = false;
    }

    // Stack of the planning itself, from here (start-up and model loading are above).
    board::repaint_stack();
    let mut run_fnv = golden::FNV_OFFSET;
    let mut worst = Stages::default();
    let mut sum = 0u64;
    let mut worst_total = 0u64;
    let mut n = 0u64;
    let mut camera_set = false;
    let (mut plan_stack, mut config_stack) = (0usize, 0usize);
    let mut cases_run = 0u32;
    for (case, want) in cases.zip(expected) {
        let (case, want) = match (case, want) {
            (Ok(c), Ok(w)) => (c, w),
            (c, w) => {
                hprintln!("golden record: {:?} {:?}", c.err(), w.err());
                return false;
            }
        };
        if case.camera.is_some() {
            // Configuration is measured apart from planning: its stack (the tables are built
            // on it once) and its instructions.
            plan_stack = plan_stack.max(board::stack_high_water().0);
            board::repaint_stack();
            let t = counter.instructions();
            if let Err(e) = golden::configure(&mut planner, &case) {
                hprintln!("{}: camera refused: {:?}", case.name, e);
                return false;
            }
            hprintln!(
                "FW camera_config_instructions {} {}",
                case.name,
                counter.instructions() - t
            );
            config_stack = config_stack.max(board::stack_high_water().0);
            board::repaint_stack();
        }
        let Some(frame) = case.frame_in(frame_buf) else {
            hprintln!("{}: unknown encoding", case.name);
            return false;
        };
        if case.reset {
            planner.reset();
        }
        let mut marks = [0u64; 5];
        let result = planner.plan_staged(arena, &frame, &case.state(), |s| {
            let i = match s {
                Stage::Preprocess => 0,
                Stage::HoleFill => 1,
                Stage::Backbone => 2,
                Stage::Decode => 3,
                Stage::Done => 4,
            };
            if let Some(m) = marks.get_mut(i) {
                *m = counter.instructions();
            }
        });
        let report = match result {
            Ok(r) => r,
            Err(e) => {
                hprintln!("{}: plan failed: {:?}", case.name, e);
                return false;
            }
        };
        if marks.windows(2).any(|w| w[1] < w[0]) {
            hprintln!(
                "{}: instruction counter went backwards: {:?}",
                case.name,
                marks
            );
            ok = false;
        }
        let stages = Stages {
            preprocess: marks[2].saturating_sub(marks[0]),
            backbone: marks[3].saturating_sub(marks[2]),
            decode: marks[4].saturating_sub(marks[3]),
        };
        let fill = marks[2].saturating_sub(marks[1]);
        // The worst case and the mean are over the upstream-camera cases (the simulator's
        // camera, what `yopo sim --timing m7-480` flies); the camera cases report their own.
        camera_set |= case.camera.is_some();
        if !camera_set {
            worst = worst.max(stages);
            sum += stages.total();
            worst_total = worst_total.max(stages.total());
            n += 1;
        }
        cases_run += 1;
        let mut buf = [0u8; PLAN_BYTES_MAX];
        let Some((plan, head_fnv, depth)) = golden::result(&report, &mut buf) else {
            hprintln!("{}: plan does not encode", case.name);
            return false;
        };
        run_fnv = golden::chain(run_fnv, plan, head_fnv);
        let same = want.name == case.name
            && want.plan == plan
            && want.head_fnv == head_fnv
            && want.depth == depth;
        ok &= same;
        hprintln!(
            "case {:<36} anchor {:>2} head {:016x} {} | instructions preprocess {} backbone {} decode+select {}",
            case.name,
            report.plan.anchor,
            head_fnv,
            if same { "MATCH" } else { "MISMATCH" },
            stages.preprocess,
            stages.backbone,
            stages.decode
        );
        hprintln!(
            "FW preprocess_case {} {} fill {}",
            case.name,
            stages.preprocess,
            fill
        );
        if !same {
            hprintln!(
                "  expected head {:016x} plan {:?}",
                want.head_fnv,
                want.plan
            );
            hprintln!("  got plan {:?}", plan);
        }
    }
    if cases_run != header.count {
        hprintln!("ran {} cases, expected {}", cases_run, header.count);
        ok = false;
    }
    ok &= run_fnv == header.run_fnv;
    hprintln!(
        "FW run_fnv {:016x} expected {:016x}",
        run_fnv,
        header.run_fnv
    );
    hprintln!("FW cases {}", n);
    hprintln!("FW instructions_preprocess_max {}", worst.preprocess);
    hprintln!("FW instructions_backbone_max {}", worst.backbone);
    hprintln!("FW instructions_decode_max {}", worst.decode);
    hprintln!("FW instructions_inference_mean {}", sum / n.max(1));
    hprintln!("FW instructions_inference_max {}", worst_total);
    // Backbone instructions per MAC, x1000 (fixed point: no float formatting needed).
    hprintln!(
        "FW backbone_milli_instructions_per_mac {}",
        worst.backbone * 1000 / macs.max(1) as u64
    );
    let plan_stack = plan_stack.max(board::stack_high_water().0);
    hprintln!("FW stack_plan_high_water {}", plan_stack);
    hprintln!("FW stack_camera_config_high_water {}", config_stack);

    // Per-layer profile of one more inference on the last case's quantized depth image (still
    // in the first DEPTH_BYTES of the arena).
    let state = State {
        vel: [2.0, 0.0, 0.0],
        acc: [0.0; 3],
        goal: [20.0, 0.0, 0.0],
    };
    ok &= profile_layers(counter, &planner, arena, &state);
    ok &= recovery_cost(counter, planner.config());

    let (used, area) = board::stack_high_water();
    let used = used.max(plan_stack).max(config_stack);
    hprintln!("FW stack_high_water {}", used);
    hprintln!("FW stack_area {}", area);
    if used >= area {
        hprintln!("stack overflow: the painted area is used up");
        ok = false;
    }
    hprintln!("FW verdict {}", if ok { "PASS" } else { "FAIL" });
    ok
}

/// The dead-end recovery's cost per plan (`Recovery::steer` + `Recovery::update`), worst case
/// over a scripted flight that visits every phase: tracking, a stall, a scan that turns the
/// camera (following the plans' yaw at 90 deg/s, a plan every 100 ms), a detour along an
/// opening on the right, back to tracking, a dead end that gives up, and then a new goal
/// 2 m away that it stops on (the arrival's MINCO solve).
fn recovery_cost(counter: &Counter, config: &PlannerConfig) -> bool {
    use yopo_core::config::{GRID_COLS, GRID_ROWS};
    use yopo_core::plan::{Manoeuvre, Plan, PlanFlags};
    use yopo_core::recovery::{Recovery, RecoveryConfig};
    let Ok(mut rec) = Recovery::new(RecoveryConfig::DEFAULT, config) else {
        hprintln!("recovery: the default configuration was refused");
        return false;
    };
    let deg = core::f32::consts::PI / 180.0;
    let mut heading = 0.0f32;
    let (mut worst, mut seen) = (0u64, [false; 4]);
    for i in 0..400u64 {
        // Seconds 0-1 open, 1-20 a wall with an opening from -120 to -60 deg of the goal, the
        // goal ahead opening at 20 s, then closed from 25 s.
        let t = i as f32 * 0.1;
        let open = |b: f32| match t {
            t if t < 1.0 => true,
            t if t < 20.0 => (-120.0 * deg..=-60.0 * deg).contains(&b),
            t if t < 25.0 => libm::fabsf(b) < 20.0 * deg,
            _ => false,
        };
        let mut admitted = 0u16;
        for c in 0..GRID_COLS {
            let b = libm::remainderf(
                heading + yopo_core::anchor::column_yaw(config, c),
                2.0 * core::f32::consts::PI,
            );
            if open(b) {
                for r in 0..GRID_ROWS {
                    admitted |= 1 << (r * GRID_COLS + c);
                }
            }
        }
        let (s, c) = libm::sincosf(-heading);
        let state = State {
            vel: [0.0; 3],
            acc: [0.0; 3],
            goal: [20.0 * c, 20.0 * s, 0.0],
        };
        let plan = Plan::stop(config, &yopo_core::minco::Pva::default(), PlanFlags::NONE);
        let t0 = counter.instructions();
        let steered = rec.steer(&state);
        let out = rec.update(i * 100_000, config, &state, &plan, admitted);
        worst = worst.max(counter.instructions() - t0);
        core::hint::black_box(steered);
        if let Some(slot) = Manoeuvre::ALL
            .iter()
            .position(|m| *m == out.guidance.manoeuvre)
            .and_then(|k| seen.get_mut(k))
        {
            *slot = true;
        }
        if let Some(y) = out.guidance.yaw_target() {
            heading += y.clamp(-9.0 * deg, 9.0 * deg);
        }
    }
    // A new goal 2 m away, every candidate admitted, the drone moving: the stop at the goal.
    let mut arrived = 0;
    for i in 0..10u64 {
        let state = State {
            vel: [1.0, 0.5, 0.0],
            acc: [0.0; 3],
            goal: [2.0 - 0.1 * i as f32, 0.3, -0.2],
        };
        let plan = Plan::stop(config, &yopo_core::minco::Pva::default(), PlanFlags::NONE);
        let t0 = counter.instructions();
        let steered = rec.steer(&state);
        let out = rec.update((400 + i) * 100_000, config, &state, &plan, 0x7fff);
        worst = worst.max(counter.instructions() - t0);
        core::hint::black_box(steered);
        arrived += usize::from(rec.arriving() && out.trajectory != plan.trajectory);
    }
    if arrived != 10 {
        hprintln!(
            "recovery: {} of 10 plans near the goal stopped on it",
            arrived
        );
        return false;
    }
    hprintln!("FW recovery_instructions_max {}", worst);
    hprintln!("FW recovery_bytes {}", core::mem::size_of::<Recovery>());
    if seen != [true; 4] {
        hprintln!(
            "recovery: the scripted flight did not visit every manoeuvre: {:?}",
            seen
        );
        return false;
    }
    true
}

/// Multiply-accumulates of op `i` (0 for adds).
fn op_macs(graph: &Graph, i: usize) -> u64 {
    let (Some(Op::Conv2d(c)), Some(out)) = (graph.ops.get(i), graph.tensors.get(i + 2)) else {
        return 0;
    };
    let channels = |id: u16| {
        graph
            .tensors
            .get(usize::from(id))
            .map_or(0, |t| u64::from(t.channels))
    };
    let mut cin = channels(c.input);
    if let Some(side) = &c.side {
        cin += channels(side.input);
    }
    u64::from(out.height)
        * u64::from(out.width)
        * u64::from(out.channels)
        * u64::from(c.kernel_h)
        * u64::from(c.kernel_w)
        * cin
}

/// Prints `FW-layer` lines: instructions and instructions per MAC of every op.
fn profile_layers(
    counter: &Counter,
    planner: &Planner<'_>,
    arena: &mut [u8],
    state: &State,
) -> bool {
    let Some((depth, model_arena)) = arena.split_at_mut_checked(DEPTH_BYTES) else {
        return false;
    };
    // SAFETY: i8 and u8 have the same size and alignment and every bit pattern is valid for both.
    let depth_q: &[i8] =
        unsafe { core::slice::from_raw_parts(depth.as_ptr().cast::<i8>(), depth.len()) };
    let Some(depth_q) = depth_q.get(..yopo_core::preprocess::INPUT_PIXELS) else {
        return false;
    };
    let Ok(obs) = observation_map(planner.config(), state) else {
        return false;
    };
    let model = planner.model();
    let graph = model.graph();
    let mut head = [0f32; yopo_core::config::N_ANCHORS * yopo_core::config::HEAD_CHANNELS];
    let mut last = counter.instructions();
    let mut total = 0u64;
    let result = model.run_traced(
        Kernels::Fast,
        model_arena,
        depth_q,
        &obs,
        &mut head,
        &mut |id, desc, _| {
            let now = counter.instructions();
            let spent = now - last;
            total += spent;
            if id < 2 {
                // The observation map, written before op 0.
                hprintln!("FW-layer input {} instructions {}", id, spent);
                last = counter.instructions();
                return;
            }
            let i = usize::from(id) - 2;
            let macs = op_macs(graph, i);
            let kind = match graph.ops.get(i) {
                Some(Op::Conv2d(c)) => (c.kernel_h, c.kernel_w, c.stride, 'c'),
                Some(Op::Add(_)) => (0, 0, 0, 'a'),
                None => (0, 0, 0, '?'),
            };
            hprintln!(
                "FW-layer op {:>2} {} {}x{}/{} out {}x{}x{} macs {:>9} instructions {:>10} per-mac-milli {}",
                i,
                if kind.3 == 'c' { "conv" } else { "add " },
                kind.0,
                kind.1,
                kind.2,
                desc.height,
                desc.width,
                desc.channels,
                macs,
                spent,
                (spent * 1000).checked_div(macs).unwrap_or(0)
            );
            last = counter.instructions();
        },
    );
    hprintln!("FW layers_total_instructions {}", total);
    result.is_ok()
}
