//! `yopo soak`: fly the closed loop through the link over faulty serial lines and check that
//! no corrupted frame, no plan that was never sent and no stale plan is ever acted on
//! ([`crate::sim::soak`]).
//!
//! ```sh
//! yopo soak                                   # 100 000 frames at the default faults
//! yopo soak --frames 1000000 --out soak.md    # the figures of docs/INTEGRATION.md
//! yopo soak --ber 0 --drop 0 --duplicate 0 --bursts-per-s 0 --truncate 0 --stalls-per-s 0
//! ```
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use yopo_core::config::PlannerConfig;
use yopo_core::link::watch::WatchConfig;

use super::choice;
use crate::model::arch::resolve;
use crate::progress;
use crate::sim::channel::FaultModel;
use crate::sim::planners::load_blob;
use crate::sim::soak::{self, markdown, SoakParams};
use crate::sim::timing::{Coprocessor, FirmwareBudget};
use crate::world::MazeKind;

/// Arguments of `yopo soak`.
#[derive(Args, Debug)]
pub struct SoakArgs {
    /// Link frames to send, both directions together.
    #[arg(long, default_value_t = 100_000)]
    pub frames: u64,
    /// Seed of the lines' faults and of the worlds.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Line rate (bit/s, 8N1), both directions.
    #[arg(long, default_value_t = 921_600)]
    pub baud: u32,
    /// Bit error rate of both lines.
    #[arg(long, default_value_t = 1e-4)]
    pub ber: f64,
    /// Probability that a byte is lost.
    #[arg(long, default_value_t = 1e-4)]
    pub drop: f64,
    /// Probability that a byte arrives twice.
    #[arg(long, default_value_t = 1e-4)]
    pub duplicate: f64,
    /// Noise bursts per second of transmission (the line's busy time; each replaces 4-64
    /// bytes with noise). At the default rates the state line is busy about 7 % of the time.
    #[arg(long, default_value_t = 2.0)]
    pub bursts_per_s: f64,
    /// Probability that a frame is cut short.
    #[arg(long, default_value_t = 1e-3)]
    pub truncate: f64,
    /// Line stalls per second.
    #[arg(long, default_value_t = 0.05)]
    pub stalls_per_s: f64,
    /// Length of a stall (ms).
    #[arg(long, default_value_t = 80)]
    pub stall_ms: u64,
    /// Restart the co-processor at this time (s); negative: never.
    #[arg(long, default_value_t = 60.0, allow_negative_numbers = true)]
    pub restart_planner_at: f64,
    /// Restart the flight controller's link task at this time (s); negative: never.
    #[arg(long, default_value_t = 120.0, allow_negative_numbers = true)]
    pub restart_fc_at: f64,
    /// Maze of the worlds flown.
    #[arg(long, default_value_t = MazeKind::Forest, value_parser = choice::<MazeKind>(&MazeKind::NAMES))]
    pub maze: MazeKind,
    /// Deploy speed (m/s).
    #[arg(long, default_value_t = 3.0)]
    pub speed: f32,
    /// The int8 blob flown.
    #[arg(long, default_value = "weights/compact.blob")]
    pub blob: PathBuf,
    /// The firmware budget that sets the co-processor's compute time (M7 at 480 MHz).
    #[arg(long, default_value = "weights/timing/compact.json")]
    pub timing: PathBuf,
    /// Also write the tables (Markdown) to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the whole report as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `yopo soak`; fails when a check fails.
pub fn run(a: SoakArgs) -> Result<()> {
    let budget = FirmwareBudget::load(&resolve(&a.timing))?;
    let m7 = Coprocessor::m7_480(&budget);
    let byte_s = 10.0 / f64::from(a.baud.max(1));
    let line = FaultModel {
        ber: a.ber,
        drop: a.drop,
        duplicate: a.duplicate,
        // Bursts per second of transmission, as a probability per byte sent.
        burst_rate: (a.bursts_per_s * byte_s).min(1.0),
        burst_bytes: (4, 64),
        truncate: a.truncate,
        stall_rate: a.stalls_per_s,
        stall_us: a.stall_ms * 1000,
        ..FaultModel::clean(a.baud)
    };
    if a.frames == 0 {
        bail!("--frames must be at least 1");
    }
    let at = |s: f64| (s >= 0.0).then_some(s);
    let params = SoakParams {
        frames: a.frames,
        seed: a.seed,
        maze: a.maze,
        config: PlannerConfig::at_speed(a.speed),
        up: line,
        down: line,
        restart_planner_at_s: at(a.restart_planner_at),
        restart_fc_at_s: at(a.restart_fc_at),
        compute_us: (m7.compute_s() * 1e6).round() as u64,
        watch: WatchConfig::DEFAULT,
        episode_timeout_s: 30.0,
    };
    let blob = load_blob(&resolve(&a.blob))?;
    let bar = progress::bar(a.frames, "soak", "frames", !a.quiet);
    let started = std::time::Instant::now();
    let report = soak::run(&params, &blob, |n| bar.set_position(n.min(a.frames)))?;
    bar.finish_and_clear();
    let md = markdown(&params, &report);
    println!("{md}");
    println!(
        "({:.0} s of flight in {:.0} s of wall time; co-processor compute {:.1} ms per plan)",
        report.seconds,
        started.elapsed().as_secs_f64(),
        params.compute_us as f64 / 1000.0
    );
    if let Some(p) = &a.out {
        std::fs::write(p, &md).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &a.json {
        let j = serde_json::to_string_pretty(&report)?;
        std::fs::write(p, j).with_context(|| format!("writing {}", p.display()))?;
    }
    match report.verdict() {
        Ok(()) => {
            println!("soak passed: no corrupted frame, no unsent plan, no stale plan acted on");
            Ok(())
        }
        Err(e) => bail!("soak failed: {e}"),
    }
}
