//! The obstacle memory's costs on the Cortex-M7 (QEMU mps2-an500, `-icount shift=0`).
//!
//! [`ObstacleMemory`] with its default configuration turns in place in front of a wall 2 m away
//! that fills every cell of the image, a plan every 100 ms, 9 degrees per plan, so that its
//! points leave the camera's view and are gathered. The image measures the worst `remember`
//! and `gather` over the turn and one `clear` of a trajectory that passes every gathered point
//! at a distance (every sample against every point: the most one veto test costs), and checks
//! that points were gathered, the list stayed within its capacity and the trajectory is clear.
//!
//! `FW memory_*` lines: the budget table's "other binaries" (the simulator's timing charges
//! them to plans flown with the memory). Exit code 0 only if every check holds. Run it with
//! `run-qemu.sh`.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use yopo_fw::board::{self, Counter};

/// Runs the scripted turn and the clear test (see the module docs); `false` on a failed check.
fn memory_cost(counter: &Counter) -> bool {
    let config = &yopo_core::config::PlannerConfig::UPSTREAM;
    use yopo_core::memory::{MemoryConfig, ObstacleMemory, Pose, Quaternion, NEAR_POINTS};
    use yopo_core::minco::{Pva, Trajectory};
    use yopo_core::nn::graph::QuantParams;
    let Ok(mut memory) = ObstacleMemory::new(MemoryConfig::DEFAULT) else {
        hprintln!("memory: the default configuration was refused");
        return false;
    };
    // A wall 2 m away over the whole image (q = -102 is 2.04 m at this scale).
    let quant = QuantParams {
        scale: 1.0 / 255.0,
        zero_point: -128,
    };
    let image = [-102i8; yopo_core::preprocess::INPUT_PIXELS];
    let (mut remember, mut gather, mut near) = (0u64, 0u64, 0usize);
    for i in 0..40u64 {
        let yaw = i as f32 * 9.0 * core::f32::consts::PI / 180.0;
        let (s, c) = libm::sincosf(0.5 * yaw);
        let pose = Pose {
            position: [0.0; 3],
            attitude: Quaternion::new(c, 0.0, 0.0, s),
        };
        let t0 = counter.instructions();
        let added = memory.remember(i * 100_000, &pose, &image, quant, config.max_depth);
        let t1 = counter.instructions();
        let gathered = memory.gather(i * 100_000, &pose, config);
        let t2 = counter.instructions();
        remember = remember.max(t1 - t0);
        gather = gather.max(t2 - t1);
        match (added, gathered) {
            (Ok(_), Ok(n)) => near = near.max(n),
            _ => {
                hprintln!("memory: the scripted turn was refused");
                return false;
            }
        }
    }
    // Hovering far above the points: nothing blocks, every sample meets every point.
    let head = Pva::at_rest([0.0, 0.0, 0.0]);
    let tail = Pva::at_rest([0.0, 0.0, 30.0]);
    let Ok(up) = Trajectory::solve(&head, [0.0, 0.0, 15.0], &tail, [1.0, 1.0]) else {
        hprintln!("memory: the test trajectory did not solve");
        return false;
    };
    let t0 = counter.instructions();
    let clear = memory.clear(&up);
    let check = counter.instructions() - t0;
    hprintln!("FW memory_remember_instructions_max {}", remember);
    hprintln!("FW memory_gather_instructions_max {}", gather);
    hprintln!("FW memory_clear_instructions {}", check);
    hprintln!("FW memory_near_points {}", memory.near().len());
    hprintln!("FW memory_bytes {}", core::mem::size_of::<ObstacleMemory>());
    if !clear || near == 0 || memory.near().len() > NEAR_POINTS {
        hprintln!("memory: clear {} near {}", clear, near);
        return false;
    }
    true
}

#[entry]
fn main() -> ! {
    let Some(cp) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = Counter::start(cp.SYST);
    let ok = memory_cost(&counter);
    hprintln!("memory: {}", if ok { "PASS" } else { "FAIL" });
    board::exit(ok)
}
