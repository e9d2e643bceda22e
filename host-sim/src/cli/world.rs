//! `yopo world`: a generated world from above and the depth frame the camera sees from the
//! start (PNG), with the clearance at the start and the goal.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use glam::{Quat, Vec3};

use super::choice;
use crate::world::camera::{DepthCamera, Intrinsics, NoiseModel};
use crate::world::picture::{picture, write_mono16};
use crate::world::{MazeKind, Part, World, WorldParams, GOAL, START};

/// Draw a world from above and the depth frame seen from the start.
#[derive(Args, Debug)]
pub struct WorldArgs {
    /// Maze type.
    #[arg(long, default_value_t = MazeKind::Forest, value_parser = choice::<MazeKind>(&MazeKind::NAMES))]
    pub kind: MazeKind,
    /// World seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Obstacle density multiplier (1 = nominal).
    #[arg(long, default_value_t = 1.0)]
    pub density: f32,
    /// Output PNG: top-down map (left) and the depth frame from the start (right).
    #[arg(long, default_value = "out/world.png")]
    pub out: PathBuf,
    /// Camera mounting pitch (deg, positive looks down).
    #[arg(long, default_value_t = 0.0)]
    pub pitch: f32,
    /// Apply the default noise and holes model to the depth frame.
    #[arg(long)]
    pub noise: bool,
    /// Also write the raw frame as a 16-bit PNG of millimetres (16UC1, 0 = no return).
    #[arg(long)]
    pub depth16: Option<PathBuf>,
}

/// Runs `yopo world`.
pub fn run(args: WorldArgs) -> anyhow::Result<()> {
    let mut params = WorldParams::new(args.kind, args.seed);
    params.density = args.density;
    let world = World::try_generate(&params).context("invalid world parameters (--density)")?;
    let mut cam = DepthCamera::new(Intrinsics::UPSTREAM, 20.0, args.pitch.to_radians());
    if args.noise {
        cam.noise = Some(NoiseModel {
            seed: args.seed,
            ..NoiseModel::default()
        });
    }
    let frame = cam.render_frame(&world, START, Quat::IDENTITY, 0);
    if let Some(dir) = args.out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    picture(&world, &frame, cam.max_depth, cam.intrinsics().hfov()).save(&args.out)?;
    let valid = frame.millimetres.iter().filter(|&&m| m != 0).count();
    let clearance = |q: Vec3| {
        let (d, part) = world.sdf_part(q);
        let what = match part {
            Part::Primitive(i) => format!("solid {i}"),
            Part::Ground => "ground".to_string(),
            Part::Ceiling => "ceiling".to_string(),
        };
        let solids = world
            .primitives()
            .iter()
            .map(|p| p.sdf(q))
            .fold(f32::INFINITY, f32::min);
        format!("{d:.2} m ({what}; nearest solid {solids:.2} m)")
    };
    println!(
        "{} world, seed {}, density {}: {} solids; clearance at start {}, at goal {}",
        args.kind,
        args.seed,
        args.density,
        world.primitives().len(),
        clearance(START),
        clearance(GOAL)
    );
    println!(
        "start frame: {} of {} pixels with a return; picture: {} (top view with legend; depth frame)",
        valid,
        frame.millimetres.len(),
        args.out.display()
    );
    if let Some(p) = &args.depth16 {
        write_mono16(p, &frame)?;
        println!("16UC1 frame (millimetres): {}", p.display());
    }
    Ok(())
}
