//! `yopo world` (picture of a world and what the camera sees) and `yopo bench-render`
//! (rendering frames per second).

use super::{MazeKind, Primitive, World, WorldParams, FAR_GOAL, GOAL, START, SWITCH_GOAL};
use crate::camera::{DepthCamera, Intrinsics, NoiseModel, RawDepth};
use anyhow::Context;
use glam::{Quat, Vec2, Vec3};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Draw a world from above and the depth frame seen from the start.
#[derive(clap::Args, Debug)]
pub struct WorldArgs {
    /// Maze type.
    #[arg(long, value_enum, default_value_t = MazeKind::Forest)]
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

/// Measure depth rendering speed.
#[derive(clap::Args, Debug)]
pub struct BenchRenderArgs {
    /// Maze types to measure (default: all).
    #[arg(long, value_enum, num_args = 1..)]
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

/// `yopo bench-render`.
pub fn run_bench_render(args: &BenchRenderArgs) -> anyhow::Result<()> {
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

/// RGB raster with simple fills.
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<[u8; 3]>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Self {
            w,
            h,
            px: vec![[255, 255, 255]; w * h],
        }
    }

    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[y as usize * self.w + x as usize] = c;
        }
    }

    fn disc(&mut self, x: f32, y: f32, r: f32, c: [u8; 3]) {
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f32 <= r * r {
                    self.set(x as i64 + dx, y as i64 + dy, c);
                }
            }
        }
    }

    fn line(&mut self, a: Vec2, b: Vec2, c: [u8; 3]) {
        let n = (b - a).abs().max_element().ceil().max(1.0) as usize;
        for i in 0..=n {
            let p = a + (b - a) * (i as f32 / n as f32);
            self.set(p.x as i64, p.y as i64, c);
        }
    }

    fn save(&self, path: &Path) -> anyhow::Result<()> {
        let file =
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut enc =
            png::Encoder::new(std::io::BufWriter::new(file), self.w as u32, self.h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let data: Vec<u8> = self.px.iter().flatten().copied().collect();
        enc.write_header()?.write_image_data(&data)?;
        Ok(())
    }
}

/// Grey level of a depth: near bright, far dark; no return dark blue, too close / NaN red.
fn depth_colour(d: f32, max: f32) -> [u8; 3] {
    if d == f32::INFINITY {
        [20, 30, 70]
    } else if !d.is_finite() {
        [200, 30, 30]
    } else {
        let g = (255.0 * (1.0 - (d / max).clamp(0.0, 1.0))) as u8;
        [g, g, g]
    }
}

/// Draw the top-down map and the start frame.
fn picture(world: &World, frame: &RawDepth, max_depth: f32, hfov: f32) -> Canvas {
    let scale = 10.0; // pixels per metre
    let b = world.bounds();
    let margin = 10.0;
    let map_w = ((b.max.x - b.min.x) * scale + 2.0 * margin) as usize;
    let map_h = ((b.max.y - b.min.y) * scale + 2.0 * margin) as usize;
    let dscale = 3;
    let (dw, dh) = (frame.width * dscale, frame.height * dscale);
    let mut cv = Canvas::new(map_w + dw + 20, map_h.max(dh + 20));
    // World (x right, y up) -> pixel.
    let to_px = |p: Vec2| {
        Vec2::new(
            margin + (p.x - b.min.x) * scale,
            margin + (b.max.y - p.y) * scale,
        )
    };
    let to_world = |x: usize, y: usize| {
        Vec2::new(
            b.min.x + (x as f32 + 0.5 - margin) / scale,
            b.max.y - (y as f32 + 0.5 - margin) / scale,
        )
    };
    // Footprints: light for solids entirely above or below the 1-3 m flight band.
    for (prim, ob) in world.primitives().iter().zip(world.obstacles()) {
        let in_band = ob.z_min < 3.0 && ob.z_max > 1.0;
        let colour = match prim {
            Primitive::Sphere { .. } if !in_band => [170, 215, 170],
            _ if !in_band => [200, 200, 200],
            _ => [150, 150, 150],
        };
        let bb = prim.aabb();
        let (p0, p1) = (to_px(bb.min.truncate()), to_px(bb.max.truncate()));
        let (x0, x1) = (
            p0.x.min(p1.x).max(0.0) as usize,
            p0.x.max(p1.x) as usize + 1,
        );
        let (y0, y1) = (
            p0.y.min(p1.y).max(0.0) as usize,
            p0.y.max(p1.y) as usize + 1,
        );
        for y in y0..y1.min(map_h) {
            for x in x0..x1.min(map_w) {
                if ob.footprint.contains(to_world(x, y)) {
                    cv.px[y * cv.w + x] = colour;
                }
            }
        }
    }
    // The slice of the solids at the flight height z = 2 m, exactly from the signed distance.
    for y in 0..map_h {
        for x in 0..map_w {
            let q = to_world(x, y);
            if world.sdf(q.extend(START.z)) < 0.0 {
                cv.px[y * cv.w + x] = [30, 30, 30];
            }
        }
    }
    // Camera field of view from the start, start and goals.
    let s = to_px(START.truncate());
    for a in [-0.5 * hfov, 0.5 * hfov] {
        let e = START.truncate() + Vec2::new(a.cos(), a.sin()) * max_depth;
        cv.line(s, to_px(e), [60, 60, 220]);
    }
    cv.disc(s.x, s.y, 5.0, [0, 170, 0]);
    for g in [GOAL, FAR_GOAL, SWITCH_GOAL] {
        let p = to_px(g.truncate());
        cv.disc(p.x, p.y, 5.0, [220, 0, 0]);
    }
    // Depth frame, scaled up, to the right.
    let ox = map_w + 10;
    for v in 0..dh {
        for u in 0..dw {
            let c = depth_colour(frame.at(u / dscale, v / dscale), max_depth);
            cv.set((ox + u) as i64, (10 + v) as i64, c);
        }
    }
    cv
}

fn write_mono16(path: &Path, frame: &RawDepth) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(
        std::io::BufWriter::new(file),
        frame.width as u32,
        frame.height as u32,
    );
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let data: Vec<u8> = frame
        .millimetres
        .iter()
        .flat_map(|m| m.to_be_bytes())
        .collect();
    enc.write_header()?.write_image_data(&data)?;
    Ok(())
}

/// `yopo world`.
pub fn run_world(args: &WorldArgs) -> anyhow::Result<()> {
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
            super::Part::Primitive(i) => format!("solid {i}"),
            super::Part::Ground => "ground".to_string(),
            super::Part::Ceiling => "ceiling".to_string(),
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
        "start frame: {} of {} pixels with a return; picture: {} (left: top view, dark = solid at z = 2 m, \
         grey = footprints, green = start, red = goals; right: depth, near = bright)",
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
