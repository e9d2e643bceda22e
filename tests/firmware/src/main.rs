//! The yopo firmware image: runs the full int8 planner (`yopo_core::planner`) on the embedded
//! model and exits through semihosting with the verdict as the exit code.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use yopo_core::blob::Model;
use yopo_core::config::PlannerConfig;
use yopo_core::observe::State;
use yopo_core::planner::{Planner, Stage};
use yopo_core::preprocess::{DepthEncoding, DepthFrame};
use yopo_fw::board::{self, Counter};

/// The model the image embeds (in flash). Switching models is this one line.
static BLOB: &[u8] = include_bytes!("../../../weights/compact-random.blob");

/// Planner arena (quantized depth image + activation arena), in `.bss`. The compact
/// architecture needs 15 360 + 99 976 bytes; the image checks `Planner::arena_bytes` at run time.
const ARENA_BYTES: usize = 116 * 1024;
static mut ARENA: [u8; ARENA_BYTES] = [0; ARENA_BYTES];

#[entry]
fn main() -> ! {
    let Some(cp) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = Counter::start(cp.SYST);
    // SAFETY: the only reference to ARENA, taken once, in `main`, which never returns.
    let arena: &mut [u8] = unsafe { &mut *core::ptr::addr_of_mut!(ARENA) };

    let model = match Model::from_bytes(BLOB) {
        Ok(m) => m,
        Err(e) => {
            hprintln!("model rejected: {:?}", e);
            board::exit(false)
        }
    };
    let mut planner = match Planner::new(PlannerConfig::UPSTREAM, model) {
        Ok(p) => p,
        Err(e) => {
            hprintln!("planner: {:?}", e);
            board::exit(false)
        }
    };
    hprintln!(
        "arena need {} have {} ; {} MACs",
        planner.arena_bytes(),
        arena.len(),
        planner.model().macs()
    );

    // A wall at 6 m with a near column: 160 x 96, 16UC1 millimetres.
    static mut FRAME: [u8; 160 * 96 * 2] = [0; 160 * 96 * 2];
    // SAFETY: the only reference to FRAME.
    let frame_bytes: &mut [u8] = unsafe { &mut *core::ptr::addr_of_mut!(FRAME) };
    for (i, px) in frame_bytes.chunks_exact_mut(2).enumerate() {
        let x = i % 160;
        let mm: u16 = if (60..80).contains(&x) { 2000 } else { 6000 };
        px.copy_from_slice(&mm.to_le_bytes());
    }
    let frame = DepthFrame {
        width: 160,
        height: 96,
        encoding: DepthEncoding::Mono16Mm,
        step: 0,
        big_endian: false,
        data: frame_bytes,
    };
    let state = State {
        vel: [2.0, 0.0, 0.0],
        acc: [0.0; 3],
        goal: [20.0, 0.0, 0.0],
    };
    let mut marks = [0u64; 4];
    let result = planner.plan_staged(arena, &frame, &state, |s| {
        let i = match s {
            Stage::Preprocess => 0,
            Stage::Backbone => 1,
            Stage::Decode => 2,
            Stage::Done => 3,
        };
        if let Some(m) = marks.get_mut(i) {
            *m = counter.instructions();
        }
    });
    match result {
        Ok(report) => {
            hprintln!(
                "plan anchor {} score {} duration {} flags {:?}",
                report.plan.anchor,
                report.plan.score,
                report.plan.duration(),
                report.plan.flags
            );
            hprintln!(
                "instructions: preprocess {} backbone {} decode+select {}",
                marks[1] - marks[0],
                marks[2] - marks[1],
                marks[3] - marks[2]
            );
            let (used, area) = board::stack_high_water();
            hprintln!("stack high-water {} of {} bytes", used, area);
            board::exit(true)
        }
        Err(e) => {
            hprintln!("plan failed: {:?}", e);
            board::exit(false)
        }
    }
}
