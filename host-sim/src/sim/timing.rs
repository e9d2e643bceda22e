//! When plans happen and when they take effect: the planner's timing model.
//!
//! The camera delivers a depth frame every 1/30 s. What the planner does with it depends on
//! where it runs:
//!
//! * [`Timing::Coprocessor`] (the default, `m7-480`): the planner is one core that plans one
//!   frame at a time, as on the flight co-processor. A frame that arrives while it is busy is
//!   dropped. The plan it makes is built on a state that is already
//!   [`Coprocessor::state_age_s`] old when the frame arrives, takes
//!   `instructions x CPI / clock` to compute, and then travels to the flight controller as one
//!   link frame (`PlanMsg`, COBS-framed, 10 bits per byte at the baud rate). It becomes active
//!   `state age + compute + wire` after the state it was made from. The replan period follows:
//!   the compute time rounded up to whole camera frames.
//! * [`Timing::Host`]: every frame is planned (pipelined, as a workstation could), and its plan
//!   becomes active a fixed latency after the frame (the research setting upstream used).
//!
//! The instruction count of `m7-480` is the flown architecture's measured firmware budget
//! ([`FirmwareBudget`], `weights/timing/<arch>.json`), which `tests/firmware/run-qemu.sh`
//! checks against the Cortex-M7 image in QEMU, so it cannot drift from the firmware.

use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

/// Camera frame rate of the simulator and of the upstream depth camera (Hz).
pub const CAMERA_HZ: f32 = 30.0;

/// A measured firmware budget of one architecture: instructions per stage on the Cortex-M7
/// (QEMU mps2-an500, `-icount shift=0`, Arm DSP kernels), worst case over the golden cases.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FirmwareBudget {
    /// Architecture name (`weights/arch/<arch>.json`).
    pub arch: String,
    /// What was measured (emulator, machine, kernels).
    pub measured_on: String,
    /// Depth preprocessing (resample, quantize, hole filling), worst case.
    pub preprocess: u64,
    /// Observation map and network, worst case.
    pub backbone: u64,
    /// Decode, MINCO, score and selection, worst case.
    pub decode: u64,
    /// Whole `Planner::plan`, worst case.
    pub inference_max: u64,
    /// Whole `Planner::plan`, mean over the golden cases.
    pub inference_mean: u64,
}

impl FirmwareBudget {
    /// The budget file of `arch` under `dir` (`weights/timing`).
    pub fn path(dir: &Path, arch: &str) -> std::path::PathBuf {
        dir.join(format!("{arch}.json"))
    }

    /// Reads a budget file.
    pub fn load(path: &Path) -> Result<FirmwareBudget> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the firmware budget {}", path.display()))?;
        let b: FirmwareBudget = serde_json::from_str(&text)
            .with_context(|| format!("parsing the firmware budget {}", path.display()))?;
        if b.inference_max == 0 || b.inference_max < b.preprocess.max(b.backbone) {
            bail!(
                "{}: inference_max {} is not the total of its stages",
                path.display(),
                b.inference_max
            );
        }
        Ok(b)
    }
}

/// A planner running on a co-processor of its own.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Coprocessor {
    /// Name for tables (`m7-480`, or `custom`).
    pub name: &'static str,
    /// Core clock (Hz).
    pub clock_hz: f64,
    /// Cycles per instruction.
    pub cpi: f64,
    /// Instructions per plan.
    pub instructions: u64,
    /// Link baud rate to the flight controller (bit/s, 8N1: 10 bits per byte).
    pub baud: u32,
    /// Age of the state when its frame arrives: estimator output, the state message on the
    /// link, the frame's own exposure-to-readout delay (s).
    pub state_age_s: f32,
}

impl Coprocessor {
    /// A 480 MHz Cortex-M7 at 1 cycle per instruction planning with `budget`'s worst case,
    /// linked at 460 800 baud, with a 10 ms state age.
    pub fn m7_480(budget: &FirmwareBudget) -> Coprocessor {
        Coprocessor {
            name: "m7-480",
            clock_hz: 480e6,
            cpi: 1.0,
            instructions: budget.inference_max,
            baud: 460_800,
            state_age_s: 0.010,
        }
    }

    /// Compute time of one plan (s).
    pub fn compute_s(&self) -> f64 {
        self.instructions as f64 * self.cpi / self.clock_hz
    }

    /// Time of `bytes` on the wire (s).
    pub fn wire_s(&self, bytes: usize) -> f64 {
        bytes as f64 * 10.0 / f64::from(self.baud)
    }

    /// Checks the numbers.
    pub fn validate(&self) -> Result<()> {
        if !(self.clock_hz.is_finite() && self.clock_hz > 0.0) {
            bail!("clock must be positive, got {} Hz", self.clock_hz);
        }
        if !(self.cpi.is_finite() && self.cpi > 0.0) {
            bail!("cycles per instruction must be positive, got {}", self.cpi);
        }
        if self.instructions == 0 {
            bail!("instructions per plan must be positive");
        }
        if self.baud == 0 {
            bail!("baud rate must be positive");
        }
        if !(self.state_age_s.is_finite() && (0.0..=1.0).contains(&self.state_age_s)) {
            bail!("state age must be in [0, 1] s, got {}", self.state_age_s);
        }
        if self.compute_s() > 10.0 {
            bail!("one plan would take {:.1} s", self.compute_s());
        }
        Ok(())
    }
}

/// The timing model of a flight.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Timing {
    /// Every frame planned; each plan active `latency_s` after its frame.
    Host {
        /// Frame to active plan (s).
        latency_s: f32,
    },
    /// One plan at a time on a co-processor; frames that arrive while it is busy are dropped.
    Coprocessor(Coprocessor),
}

impl Timing {
    /// The research setting: every 30 Hz frame planned, 20 ms to an active plan.
    pub const HOST: Timing = Timing::Host { latency_s: 0.02 };

    /// Short name (`host`, `m7-480`, `custom`).
    pub fn name(&self) -> &'static str {
        match self {
            Timing::Host { .. } => "host",
            Timing::Coprocessor(c) => c.name,
        }
    }

    /// Checks the numbers.
    pub fn validate(&self) -> Result<()> {
        match self {
            Timing::Host { latency_s } => {
                if !(latency_s.is_finite() && (0.0..=1.0).contains(latency_s)) {
                    bail!("latency must be in [0, 1] s, got {latency_s}");
                }
                Ok(())
            }
            Timing::Coprocessor(c) => c.validate(),
        }
    }

    /// The same model with a plan of `instructions` (a count the planner measured itself);
    /// the host timing does not depend on it.
    pub fn with_instructions(self, instructions: Option<u64>) -> Timing {
        match (self, instructions) {
            (Timing::Coprocessor(c), Some(n)) if n > 0 => Timing::Coprocessor(Coprocessor {
                instructions: n,
                ..c
            }),
            (t, _) => t,
        }
    }

    /// The same model with `extra` instructions added to every plan's count (the co-processor
    /// only; the host timing does not depend on it).
    pub fn plus_instructions(self, extra: u64) -> Timing {
        match self {
            Timing::Coprocessor(c) => Timing::Coprocessor(Coprocessor {
                instructions: c.instructions.saturating_add(extra),
                ..c
            }),
            t => t,
        }
    }

    /// Whether a frame arriving at `tick` is planned, when the planner is free from `free_at`
    /// on (the host plans every frame).
    pub fn accepts(&self, tick: u32, free_at: u32) -> bool {
        match self {
            Timing::Host { .. } => true,
            Timing::Coprocessor(_) => tick >= free_at,
        }
    }

    /// The delays of one plan, in ticks of a `hz` clock, for a plan of `wire_bytes` encoded
    /// bytes on the link.
    pub fn delays(&self, hz: u32, wire_bytes: usize) -> Delays {
        // A thousandth of a tick of slack: 0.3 s (an f32) is 180 ticks, not 181.
        let ticks = |s: f64| (s * f64::from(hz) - 1e-3).ceil().max(0.0) as u32;
        match self {
            Timing::Host { latency_s } => Delays {
                busy: 0,
                active_after: ticks(f64::from(*latency_s)),
                state_age: 0,
            },
            Timing::Coprocessor(c) => Delays {
                busy: ticks(c.compute_s()),
                active_after: ticks(c.compute_s() + c.wire_s(wire_bytes)),
                state_age: ticks(f64::from(c.state_age_s)),
            },
        }
    }
}

/// The delays of one plan, in physics ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Delays {
    /// From the frame until the planner takes frames again.
    pub busy: u32,
    /// From the frame until its plan is active on the flight controller.
    pub active_after: u32,
    /// By which the state the plan is made from predates the frame.
    pub state_age: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn budget() -> FirmwareBudget {
        FirmwareBudget {
            arch: "test".into(),
            measured_on: "test".into(),
            preprocess: 8_000_000,
            backbone: 60_000_000,
            decode: 70_000,
            inference_max: 68_500_000,
            inference_mean: 64_000_000,
        }
    }

    #[test]
    fn the_m7_plans_every_fifth_frame_and_drops_the_rest() {
        let t = Timing::Coprocessor(Coprocessor::m7_480(&budget()));
        t.validate().unwrap();
        // 68.5 M instructions at 480 MHz: 142.7 ms; frames every 20 ticks at 600 Hz.
        let d = t.delays(600, 200);
        assert_eq!(d.busy, 86); // ceil(0.14271 * 600)
                                // compute + 200 bytes at 460 800 baud (4.34 ms).
        assert_eq!(d.active_after, 89);
        assert_eq!(d.state_age, 6);
        assert!(t.accepts(0, 0));
        for tick in [20, 40, 60, 80] {
            assert!(!t.accepts(tick, d.busy));
        }
        assert!(t.accepts(100, d.busy));
    }

    #[test]
    fn a_measured_count_replaces_the_budget_of_a_coprocessor_only() {
        let t = Timing::Coprocessor(Coprocessor::m7_480(&budget()));
        let measured = t.with_instructions(Some(48_000_000));
        // 100 ms at 480 MHz: 60 ticks at 600 Hz.
        assert_eq!(measured.delays(600, 0).busy, 60);
        assert_eq!(t.with_instructions(None), t);
        assert_eq!(t.with_instructions(Some(0)), t);
        assert_eq!(Timing::HOST.with_instructions(Some(1)), Timing::HOST);
    }

    #[test]
    fn the_memory_adds_its_work_to_a_coprocessor_plan_only() {
        let t = Timing::Coprocessor(Coprocessor::m7_480(&budget()));
        let Timing::Coprocessor(plus) = t.plus_instructions(1_000) else {
            panic!("not a co-processor");
        };
        assert_eq!(plus.instructions, 68_501_000);
        assert_eq!(Timing::HOST.plus_instructions(1_000), Timing::HOST);
        let m = MemoryCost::M7;
        assert_eq!(m.plan(false, 0, 20), m.gather);
        assert_eq!(
            m.plan(true, 3, 20),
            m.gather + m.remember + 60 * m.clear_per_sample
        );
        // One clear of 20 samples is at least what the image measured.
        assert!(20 * m.clear_per_sample >= 85_960);
    }

    #[test]
    fn the_host_plans_every_frame() {
        assert!(Timing::HOST.accepts(40, 1000));
        let d = Timing::HOST.delays(600, 0);
        assert_eq!(
            d,
            Delays {
                busy: 0,
                active_after: 12,
                state_age: 0
            }
        );
    }

    #[test]
    fn bad_numbers_are_refused() {
        let mut c = Coprocessor::m7_480(&budget());
        c.clock_hz = 0.0;
        assert!(c.validate().is_err());
        let mut c = Coprocessor::m7_480(&budget());
        c.state_age_s = f32::NAN;
        assert!(c.validate().is_err());
        assert!(Timing::Host { latency_s: -1.0 }.validate().is_err());
    }

    #[test]
    fn budget_files_are_checked() {
        let dir = std::env::temp_dir().join(format!("yopo-budget-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = FirmwareBudget::path(&dir, "test");
        std::fs::write(&p, serde_json::to_string(&budget()).unwrap()).unwrap();
        assert_eq!(FirmwareBudget::load(&p).unwrap(), budget());
        let mut bad = budget();
        bad.inference_max = 1;
        std::fs::write(&p, serde_json::to_string(&bad).unwrap()).unwrap();
        assert!(FirmwareBudget::load(&p).is_err());
        std::fs::write(&p, "{").unwrap();
        assert!(FirmwareBudget::load(&p).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// What the obstacle memory ([`yopo_core::memory`]) costs the Cortex-M7 (instructions), worst
/// cases measured by `tests/firmware/run-qemu.sh` (the kernels image's `memory_*` lines: a
/// turn before a wall 2 m away that fills every cell, the gathered list full).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryCost {
    /// One `remember` of a frame.
    pub remember: u64,
    /// One `gather` (every plan).
    pub gather: u64,
    /// One `clear` per trajectory sample, against a full gathered list.
    pub clear_per_sample: u64,
}

impl MemoryCost {
    /// The measured figures.
    pub const M7: MemoryCost = MemoryCost {
        remember: REMEMBER_M7,
        gather: GATHER_M7,
        clear_per_sample: CLEAR_PER_SAMPLE_M7,
    };

    /// One plan's cost: a gather, a remember when the frame was remembered, and `tried`
    /// trajectories checked over `samples` samples each.
    pub fn plan(&self, remembered: bool, tried: u32, samples: u32) -> u64 {
        let remember = if remembered { self.remember } else { 0 };
        self.gather + remember + u64::from(tried) * u64::from(samples) * self.clear_per_sample
    }
}

/// `memory_remember_instructions_max` of the memory image.
const REMEMBER_M7: u64 = 390_080;
/// `memory_gather_instructions_max` of the memory image.
const GATHER_M7: u64 = 34_120;
/// `memory_clear_instructions` of the memory image over its 20 samples (the default 1 s
/// horizon at 50 ms), rounded up.
const CLEAR_PER_SAMPLE_M7: u64 = 85_960_u64.div_ceil(20);
