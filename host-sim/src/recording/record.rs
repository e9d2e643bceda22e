//! Recording flights: depth frames, odometry and camera info of a simulated flight or a PCL
//! depth-TIFF sequence, written to a ROS 2 MCAP (what `yopo record` runs).
//!
//! Sources:
//! * default: a **flown episode** in a seeded world (`--world`, `--seed`): the closed loop
//!   ([`crate::sim`]) flies the privileged baseline planner from the start (0, 0, 2) to
//!   `--goal` at `--speed`, and the upstream camera's frames (160x90, 30 Hz) with the
//!   vehicle's odometry are recorded (see [`super::sim_record`]);
//! * `--scripted`: the same world and camera along a scripted reactive path
//!   ([`super::scripted`]) at `--rate` frames per second;
//! * `--from-tiff DIR`: a PCL depth-TIFF sequence (`*_depth.tiff` + `intrinsics.xml`), e.g.
//!   the real frames in `tests/data/pcl/`, converted to `16UC1` and/or `32FC1` images with
//!   their `CameraInfo` (no odometry: the camera was still).
//!
//! Topics: `/camera/depth/image_rect_raw` (16UC1 mm), `/camera/depth/image_metric` (32FC1 m),
//! `/camera/depth/camera_info`, `/odom` (frame `odom` -> `base_link`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use glam::Vec3;

use super::msgs::CameraInfoMsg;
use super::scripted::{self, ScriptParams};
use super::sim_record::{write_sim_frames, RecordingPlanner, SimFrame};
use super::tiff::{depth_tiffs_in, read_depth_tiff, PclIntrinsics};
use super::write::{create, write_frame, Encodings, TOPIC_CAMERA_INFO};
use crate::sim::baseline::{Baseline, BaselineParams};
use crate::sim::episode::{fly, EpisodeSpec, GoalSchedule, RenderFn, SimParams};
use crate::sim::planner::Pose;
use crate::world::camera::{DepthCamera, Intrinsics};
use crate::world::{MazeKind, World, WorldParams, START};

/// What to record: the source (a flight in a seeded world, or a TIFF directory), the
/// encodings and the output.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// An `.mcap` file, or any other name for a rosbag2 directory.
    pub out: PathBuf,
    /// Convert this PCL depth-TIFF directory instead of simulating.
    pub from_tiff: Option<PathBuf>,
    pub world: MazeKind,
    pub seed: u64,
    /// Goal, world frame, m.
    pub goal: [f32; 3],
    /// Deploy speed of the flown planner, cruise speed of the script, m/s.
    pub speed: f32,
    /// Fly the scripted reactive path instead of the closed loop with the baseline.
    pub scripted: bool,
    /// Frames per second of the scripted flight.
    pub rate: f32,
    /// Longest flight, s.
    pub timeout: f32,
    pub encoding: Encodings,
    /// Depth camera of a simulated flight.
    pub camera: Intrinsics,
    /// Progress on stderr.
    pub progress: bool,
}

/// Records what `opts` asks for and says what was written (one line, for a person).
pub fn record(opts: &RecordOptions) -> anyhow::Result<String> {
    match &opts.from_tiff {
        Some(dir) => record_tiffs(opts, dir),
        None => record_flight(opts),
    }
}

/// Frames of a simulated flight: the closed loop with the baseline, or the script.
pub fn simulate(args: &RecordOptions, world: &World, cam: &DepthCamera) -> anyhow::Result<Flown> {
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
        seed: args.seed,
    };
    let render: &RenderFn<'_> =
        &|w: &World, pose: Pose, _frame: u64| cam.render(w, pose.position, pose.attitude);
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

fn record_flight(args: &RecordOptions) -> anyhow::Result<String> {
    let world = World::generate(&WorldParams::new(args.world, args.seed));
    let cam = DepthCamera::new(args.camera, 20.0, 0.0);
    let spinner = crate::progress::spinner("flying", args.progress);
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
    let flown = simulate(args, &world, &cam)?;
    spinner.finish_and_clear();
    let mut rec = create(&args.out)?;
    let bar = crate::progress::bar(
        flown.frames.len() as u64,
        "recording",
        "frames",
        args.progress,
    );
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
    Ok(format!(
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
    ))
}

fn record_tiffs(args: &RecordOptions, dir: &Path) -> anyhow::Result<String> {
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
    let bar = crate::progress::bar(files.len() as u64, "recording", "frames", args.progress);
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
    Ok(format!(
        "wrote {} ({} frames from {}, {:.1} KiB, zstd chunks)",
        args.out.display(),
        files.len(),
        dir.display(),
        size as f64 / 1024.0
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::write::{TOPIC_DEPTH_M, TOPIC_DEPTH_MM};

    /// `yopo record` in a seeded world (scripted path and closed loop with the baseline): the
    /// file reads back to the frames the camera rendered, bit for bit, with the poses they were
    /// rendered from; recording twice gives the same bytes.
    #[test]
    fn simulated_flights_read_back_identical_and_reproducible() {
        use crate::recording::{Depth, Recording};
        use crate::world::camera::{to_millimetres, DepthCamera};
        use crate::world::{MazeKind, World, WorldParams};
        use std::path::PathBuf;
        let dir = std::env::temp_dir().join(format!("yopo-rec-sim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let world = World::generate(&WorldParams::new(MazeKind::Forest, 1));
        let cam = DepthCamera::upstream();
        for scripted in [true, false] {
            let args = |out: PathBuf| RecordOptions {
                progress: false,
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
                camera: Intrinsics::UPSTREAM,
            };
            let (a, b) = (
                dir.join(format!("a{scripted}.mcap")),
                dir.join(format!("b{scripted}.mcap")),
            );
            record(&args(a.clone())).unwrap();
            record(&args(b.clone())).unwrap();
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
