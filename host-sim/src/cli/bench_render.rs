//! `yopo bench-render`: depth rendering frames per second in the generated worlds.

use std::time::Instant;

use anyhow::Context;

use clap::Args;
use glam::{Quat, Vec3};

use super::choice;
use crate::world::camera::{DepthCamera, NoiseModel, RawDepth};
use crate::world::{MazeKind, World, WorldParams};

/// Measure depth rendering speed.
#[derive(Args, Debug)]
pub struct BenchRenderArgs {
    /// Maze types to measure (default: all).
    #[arg(long, num_args = 1.., value_parser = choice::<MazeKind>(&MazeKind::NAMES))]
    pub kind: Vec<MazeKind>,
    /// Frames per maze type.
    #[arg(long, default_value_t = 2000)]
    pub frames: usize,
    /// World seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Apply the default noise model (measures it too).
    #[arg(long)]
    pub noise: bool,
    /// Acceleration grid cell edge (m).
    #[arg(long, default_value_t = 2.0)]
    pub cell: f32,
}

/// Poses along the benchmark corridor: x from 0 to 40 m at 2 m, weaving in y and yaw.
fn corridor_pose(i: usize, n: usize) -> (Vec3, Quat) {
    let s = i as f32 / n.max(1) as f32;
    let x = 40.0 * s;
    let y = 1.5 * (0.9 * x).sin();
    let z = 2.0 + 0.3 * (0.5 * x).sin();
    let yaw = 0.4 * (0.7 * x).cos();
    (Vec3::new(x, y, z), Quat::from_rotation_z(yaw))
}

/// CPU time of the calling thread (s), from Linux `/proc/thread-self/schedstat`; `None`
/// elsewhere. On a shared machine it measures the renderer rather than the scheduler.
fn thread_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Runs `yopo bench-render`.
pub fn run(args: BenchRenderArgs) -> anyhow::Result<()> {
    let kinds = if args.kind.is_empty() {
        MazeKind::ALL.to_vec()
    } else {
        args.kind.clone()
    };
    let mut cam = DepthCamera::upstream();
    if args.noise {
        cam.noise = Some(NoiseModel::default());
    }
    println!(
        "depth rendering, {}x{} upstream camera, {} frames per world, seed {}, single thread{}",
        cam.intrinsics().width,
        cam.intrinsics().height,
        args.frames,
        args.seed,
        if args.noise { ", with noise" } else { "" }
    );
    println!(
        "{:<8} {:>7} {:>14} {:>13} {:>12} {:>11} {:>15}",
        "kind",
        "solids",
        "frames/s wall",
        "frames/s cpu",
        "ms/frame cpu",
        "valid px %",
        "sdf_grad/s cpu"
    );
    let mut frame = RawDepth::new(0, 0);
    for kind in kinds {
        let mut params = WorldParams::new(kind, args.seed);
        params.cell_size = args.cell;
        let world = World::try_generate(&params).context("invalid world parameters (--cell)")?;
        let n = args.frames.max(1);
        let mut valid = 0usize;
        let t0 = Instant::now();
        let c0 = thread_cpu_seconds();
        for i in 0..n {
            let (p, q) = corridor_pose(i, n);
            if args.noise {
                frame = cam.render_frame(&world, p, q, i as u64);
            } else {
                cam.render_into(&world, p, q, &mut frame);
            }
            valid += frame.millimetres.iter().filter(|&&m| m != 0).count();
        }
        let dt = t0.elapsed().as_secs_f64();
        let cpu = match (c0, thread_cpu_seconds()) {
            (Some(a), Some(b)) if b > a => b - a,
            _ => dt,
        };
        // Signed-distance queries at points in the arena between 0.5 and 4 m (a fixed LCG
        // stream, so every run queries the same points).
        let b = world.bounds();
        let mut s: u64 = 0x2545_F491_4F6C_DD1D;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let pts: Vec<Vec3> = (0..200_000)
            .map(|_| {
                Vec3::new(
                    b.min.x + (b.max.x - b.min.x) * next(),
                    b.min.y + (b.max.y - b.min.y) * next(),
                    0.5 + 3.5 * next(),
                )
            })
            .collect();
        let q0 = thread_cpu_seconds();
        let tq = Instant::now();
        let mut acc = 0.0f32;
        for &p in &pts {
            acc += world.sdf_grad(p).0;
        }
        let qdt = match (q0, thread_cpu_seconds()) {
            (Some(a), Some(b)) if b > a => b - a,
            _ => tq.elapsed().as_secs_f64(),
        };
        std::hint::black_box(acc);
        println!(
            "{:<8} {:>7} {:>14.0} {:>13.0} {:>12.3} {:>11.1} {:>15.2e}",
            kind.name(),
            world.primitives().len(),
            n as f64 / dt,
            n as f64 / cpu,
            1e3 * cpu / n as f64,
            100.0 * valid as f64 / (n * frame.metres.len()) as f64,
            pts.len() as f64 / qdt
        );
    }
    Ok(())
}
