//! `yopo record`: write depth frames, odometry and camera info to a ROS 2 MCAP.
//!
//! Sources:
//! * default: a **flown episode** in a seeded world (`--world`, `--seed`): the closed loop
//!   ([`crate::sim`]) flies the privileged baseline planner from the start (0, 0, 2) to
//!   `--goal` at `--speed`, and the upstream camera's frames (160x90, 30 Hz) with the
//!   vehicle's odometry are recorded (see [`super::sim_record`]);
//! * `--scripted`: the same world and camera along a scripted reactive path
//!   ([`super::scripted`]) at `--rate` frames per second;
//! * `--from-tiff DIR`: a PCL depth-TIFF sequence (`*_depth.tiff` + `intrinsics.xml`), e.g.
//!   the real frames in `../shared/third_party_depth/pcl_grabber_sequences/`, converted to
//!   `16UC1` and/or `32FC1` images with their `CameraInfo` (no odometry: the camera was still).
//!
//! Topics: `/camera/depth/image_rect_raw` (16UC1 mm), `/camera/depth/image_metric` (32FC1 m),
//! `/camera/depth/camera_info`, `/odom` (frame `odom` -> `base_link`).

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, ValueEnum};

use glam::Vec3;

use super::mcap_io::McapRecorder;
use super::msgs::{CameraInfoMsg, Depth};
use super::scripted::{self, ScriptParams};
use super::sim_record::{write_sim_frames, RecordingPlanner, SimFrame};
use super::tiff::{depth_tiffs_in, read_depth_tiff, PclIntrinsics};
use super::{RecordedFrame, RecordingError};
use crate::camera::{to_millimetres, DepthCamera};
use crate::sim::baseline::{Baseline, BaselineParams};
use crate::sim::episode::{fly, EpisodeSpec, GoalSchedule, RenderFn, SimParams};
use crate::sim::planner::Pose;
use crate::world::{MazeKind, World, WorldParams, START};

/// Topic of 16UC1 frames.
pub const TOPIC_DEPTH_MM: &str = "/camera/depth/image_rect_raw";
/// Topic of 32FC1 frames.
pub const TOPIC_DEPTH_M: &str = "/camera/depth/image_metric";
/// Topic of the camera info.
pub const TOPIC_CAMERA_INFO: &str = "/camera/depth/camera_info";
/// Topic of the odometry.
pub const TOPIC_ODOM: &str = "/odom";

/// Which depth encodings to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Encodings {
    /// `16UC1` millimetres on `/camera/depth/image_rect_raw` (what RealSense publishes).
    Mm,
    /// `32FC1` metres on `/camera/depth/image_metric` (what simulators publish).
    M,
    /// Both.
    Both,
}

impl Encodings {
    fn mm(self) -> bool {
        matches!(self, Encodings::Mm | Encodings::Both)
    }
    fn m(self) -> bool {
        matches!(self, Encodings::M | Encodings::Both)
    }
}

/// `yopo record` options.
#[derive(Debug, Parser)]
pub struct RecordArgs {
    /// Output: an `.mcap` file, or any other name for a rosbag2 directory (MCAP storage:
    /// `NAME/NAME_0.mcap` + `metadata.yaml`, what `ros2 bag play NAME` expects).
    #[arg(long, short, default_value = "yopo-record.mcap")]
    pub out: PathBuf,
    /// Convert a PCL depth-TIFF sequence (directory with `*_depth.tiff` and
    /// `intrinsics.xml`) instead of simulating.
    #[arg(long, value_name = "DIR")]
    pub from_tiff: Option<PathBuf>,
    /// World type.
    #[arg(long, value_enum, default_value_t = MazeKind::Forest)]
    pub world: MazeKind,
    /// World seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Goal in the world frame, metres `x,y,z` (start: 0,0,2).
    #[arg(long, value_parser = super::replay::parse_vec3, default_value = "20,0,2")]
    pub goal: [f32; 3],
    /// Speed, m/s (deploy speed of the flown planner, cruise speed of the script).
    #[arg(long, default_value_t = 3.0)]
    pub speed: f32,
    /// Fly the scripted reactive path instead of the closed loop with the baseline planner.
    #[arg(long)]
    pub scripted: bool,
    /// Frames per second of the scripted flight (the closed loop renders at its 30 Hz).
    #[arg(long, default_value_t = 30.0)]
    pub rate: f32,
    /// Longest flight, s.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f32,
    /// Depth encodings to write.
    #[arg(long, value_enum, default_value_t = Encodings::Both)]
    pub encoding: Encodings,
}

/// Metres (f32) of a millimetre frame: 0 -> NaN (REP 117 "invalid").
pub fn mm_to_m(mm: &[u16]) -> Vec<f32> {
    mm.iter()
        .map(|&v| {
            if v == 0 {
                f32::NAN
            } else {
                f32::from(v) / 1000.0
            }
        })
        .collect()
}

/// Writes one frame in the requested encodings and returns how many images that was.
/// `frame.depth` may be either encoding; the other is derived (mm -> m as [`mm_to_m`];
/// m -> mm as the camera's 16UC1 buffer, [`to_millimetres`]: rounded, invalid -> 0).
pub fn write_frame(
    rec: &mut McapRecorder,
    enc: Encodings,
    frame: &RecordedFrame,
) -> Result<usize, RecordingError> {
    let (mm, m) = match &frame.depth {
        Depth::Mono16Mm(v) => (Depth::Mono16Mm(v.clone()), Depth::Float32M(mm_to_m(v))),
        Depth::Float32M(v) => (
            Depth::Mono16Mm(v.iter().map(|&x| to_millimetres(x)).collect()),
            Depth::Float32M(v.clone()),
        ),
    };
    let mut n = 0;
    for (on, topic, d) in [
        (enc.mm(), TOPIC_DEPTH_MM, &mm),
        (enc.m(), TOPIC_DEPTH_M, &m),
    ] {
        if on {
            rec.write_depth(
                topic,
                frame.time_ns,
                frame.stamp_ns,
                &frame.frame_id,
                frame.width,
                frame.height,
                d,
            )?;
            n += 1;
        }
    }
    Ok(n)
}

/// An `.mcap` path is a plain file; anything else a rosbag2 directory.
pub fn create(out: &std::path::Path) -> anyhow::Result<McapRecorder> {
    Ok(if out.extension().is_some_and(|e| e == "mcap") {
        McapRecorder::create(out)?
    } else {
        McapRecorder::create_bag_dir(out)?
    })
}

fn progress(n: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(n);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} frames ({eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(what.to_owned());
    bar
}

/// Runs `yopo record`.
pub fn run(args: RecordArgs) -> anyhow::Result<()> {
    match &args.from_tiff {
        Some(dir) => run_tiff(&args, dir),
        None => run_world(&args),
    }
}

/// Frames of a simulated flight: the closed loop with the baseline, or the script.
pub fn simulate(args: &RecordArgs, world: &World, cam: &DepthCamera) -> anyhow::Result<Flown> {
    let goal = Vec3::from_array(args.goal);
    let d = goal - START;
    let start_yaw = d.y.atan2(d.x);
    if args.scripted {
        anyhow::ensure!(
            args.rate > 0.0 && args.rate <= 1000.0,
            "--rate must be in (0, 1000] Hz"
        );
        let mut sp = ScriptParams::new(START, goal, args.speed);
        sp.max_time = args.timeout;
        let flight = scripted::fly(world, &sp);
        let every = ((1.0 / args.rate) / sp.dt).round().max(1.0) as usize;
        let frames = flight
            .samples
            .iter()
            .step_by(every)
            .map(|s| {
                let pose = Pose {
                    position: s.position,
                    attitude: s.attitude(),
                };
                SimFrame {
                    t: s.t,
                    pose,
                    vel_body: s.velocity_body().to_array(),
                    depth_m: cam.render(world, pose.position, pose.attitude).metres,
                }
            })
            .collect();
        return Ok(Flown {
            frames,
            outcome: format!("{:?}", flight.end).to_lowercase(),
            min_clearance: flight.min_clearance,
        });
    }
    let config = yopo_core::config::PlannerConfig::at_speed(args.speed);
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("--speed {}: {e}", args.speed))?;
    let mut planner = RecordingPlanner::new(Baseline::new(config, BaselineParams::default()));
    let spec = EpisodeSpec {
        start: START,
        start_yaw,
        goals: GoalSchedule {
            first: goal,
            switch: None,
        },
        timeout: args.timeout,
    };
    let render: &RenderFn<'_> =
        &|w: &World, pose: Pose| cam.render(w, pose.position, pose.attitude);
    let log = fly(
        world,
        &mut planner,
        &spec,
        &SimParams::default(),
        Some(render),
    );
    Ok(Flown {
        frames: planner.into_frames(),
        outcome: log.metrics.outcome.name().to_owned(),
        min_clearance: log.metrics.min_clearance,
    })
}

/// A simulated flight's frames and how it ended.
pub struct Flown {
    pub frames: Vec<SimFrame>,
    /// `arrived`, `collided`, `timeout` / `timedout`.
    pub outcome: String,
    /// Smallest signed distance along the flight, m.
    pub min_clearance: f32,
}

fn run_world(args: &RecordArgs) -> anyhow::Result<()> {
    let world = World::generate(&WorldParams::new(args.world, args.seed));
    let cam = DepthCamera::upstream();
    let spinner = indicatif::ProgressBar::new_spinner();
    spinner.set_message(format!(
        "flying {} seed {} ({})",
        args.world,
        args.seed,
        if args.scripted {
            "scripted"
        } else {
            "closed loop, baseline planner"
        }
    ));
    spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    let flown = simulate(args, &world, &cam)?;
    spinner.finish_and_clear();
    let mut rec = create(&args.out)?;
    let bar = progress(flown.frames.len() as u64, "recording");
    let images = write_sim_frames(
        &mut rec,
        args.encoding,
        cam.intrinsics(),
        &flown.frames,
        &bar,
    )?;
    bar.finish_and_clear();
    let mcap = rec.mcap_path().to_path_buf();
    rec.finish()?;
    let size = std::fs::metadata(&mcap).map(|m| m.len()).unwrap_or(0);
    let last = flown.frames.last().map(|f| f.t).unwrap_or(0.0);
    println!(
        "wrote {}: {} frames ({} images), {:.1} s of flight in {} seed {} ({}, {}, min clearance {:.2} m), {:.1} KiB",
        args.out.display(),
        flown.frames.len(),
        images,
        last,
        args.world,
        args.seed,
        if args.scripted { "scripted" } else { "baseline" },
        flown.outcome,
        flown.min_clearance,
        size as f64 / 1024.0
    );
    Ok(())
}

fn run_tiff(args: &RecordArgs, dir: &std::path::Path) -> anyhow::Result<()> {
    let files = depth_tiffs_in(dir)?;
    anyhow::ensure!(
        !files.is_empty(),
        "{}: no *_depth.tiff files",
        dir.display()
    );
    let intr_path = dir.join("intrinsics.xml");
    let intrinsics = if intr_path.exists() {
        Some(PclIntrinsics::read(&intr_path)?)
    } else {
        eprintln!(
            "note: {} missing, writing no CameraInfo",
            intr_path.display()
        );
        None
    };
    let mut rec = create(&args.out)?;
    let bar = progress(files.len() as u64, "recording");
    for f in &files {
        let frame = read_depth_tiff(f)?;
        write_frame(&mut rec, args.encoding, &frame)
            .with_context(|| format!("writing {}", f.display()))?;
        if let Some(i) = &intrinsics {
            let mut info: CameraInfoMsg = i.camera_info(frame.width, frame.height);
            info.header.stamp_ns = frame.stamp_ns;
            info.header.frame_id = frame.frame_id.clone();
            rec.write_camera_info(TOPIC_CAMERA_INFO, frame.time_ns, &info)?;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mcap = rec.mcap_path().to_path_buf();
    rec.finish()?;
    let size = std::fs::metadata(&mcap).map(|m| m.len()).unwrap_or(0);
    println!(
        "wrote {} ({} frames from {}, {:.1} KiB, zstd chunks)",
        args.out.display(),
        files.len(),
        dir.display(),
        size as f64 / 1024.0
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `yopo record` in a seeded world (scripted path and closed loop with the baseline): the
    /// file reads back to the frames the camera rendered, bit for bit, with the poses they were
    /// rendered from; recording twice gives the same bytes.
    #[test]
    fn simulated_flights_read_back_identical_and_reproducible() {
        use crate::camera::{to_millimetres, DepthCamera};
        use crate::recording::{Depth, Recording};
        use crate::world::{MazeKind, World, WorldParams};
        use std::path::PathBuf;
        let dir = std::env::temp_dir().join(format!("yopo-rec-sim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let world = World::generate(&WorldParams::new(MazeKind::Forest, 1));
        let cam = DepthCamera::upstream();
        for scripted in [true, false] {
            let args = |out: PathBuf| RecordArgs {
                out,
                from_tiff: None,
                encoding: Encodings::Both,
                world: MazeKind::Forest,
                seed: 1,
                goal: [20.0, 0.0, 2.0],
                speed: 3.0,
                scripted,
                rate: 10.0,
                timeout: 1.5,
            };
            let (a, b) = (
                dir.join(format!("a{scripted}.mcap")),
                dir.join(format!("b{scripted}.mcap")),
            );
            run(args(a.clone())).unwrap();
            run(args(b.clone())).unwrap();
            assert_eq!(
                std::fs::read(&a).unwrap(),
                std::fs::read(&b).unwrap(),
                "not reproducible"
            );

            let flown = simulate(&args(a.clone()), &world, &cam).unwrap();
            let c = Recording::open(&a).unwrap().read_all(false).unwrap();
            let n = flown.frames.len();
            assert!(n >= 10, "{n} frames");
            assert_eq!(
                (c.frames.len(), c.odometry.len(), c.camera_info.len()),
                (2 * n, n, n)
            );
            let m: Vec<_> = c
                .frames
                .iter()
                .filter(|f| f.topic == TOPIC_DEPTH_M)
                .collect();
            let mm: Vec<_> = c
                .frames
                .iter()
                .filter(|f| f.topic == TOPIC_DEPTH_MM)
                .collect();
            for (((sim, fm), fmm), odom) in flown.frames.iter().zip(&m).zip(&mm).zip(&c.odometry) {
                assert_eq!((fm.width, fm.height), (160, 90));
                assert!(fm.depth.bits_eq(&Depth::Float32M(sim.depth_m.clone())));
                let want_mm: Vec<u16> = sim.depth_m.iter().map(|&d| to_millimetres(d)).collect();
                assert!(fmm.depth.bits_eq(&Depth::Mono16Mm(want_mm)));
                assert_eq!(fm.time_ns, odom.time_ns);
                // Re-render from the recorded pose: the same frame.
                let p = odom.odom.position.map(|v| v as f32);
                let q = odom.odom.orientation.map(|v| v as f32);
                let again =
                    cam.render(&world, glam::Vec3::from_array(p), glam::Quat::from_array(q));
                assert!(
                    Depth::Float32M(again.metres).bits_eq(&Depth::Float32M(sim.depth_m.clone())),
                    "frame at {} not reproducible from its odometry",
                    fm.time_ns
                );
            }
            let k = c.camera_info[0].info.k;
            assert_eq!((k[0], k[2], k[4], k[5]), (80.0, 80.0, 80.0, 45.0));
            // The vehicle moved forward.
            let (p0, p1) = (
                &c.odometry[0].odom.position,
                &c.odometry[n - 1].odom.position,
            );
            assert!(p1[0] - p0[0] > 0.3, "{p0:?} -> {p1:?}");
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}
