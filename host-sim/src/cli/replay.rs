//! `yopo replay FILE`: feed a recording's depth frames to the planners, frame by frame, and
//! compare the int8 core planner with the float reference (see [`crate::recording::replay`]
//! for how each frame's state is built).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use yopo_core::camera::{Camera, Intrinsics, Reprojection};
use yopo_core::config::PlannerConfig;
use yopo_core::plan::Plan;
use yopo_core::preprocess::Resample;

use super::parse_vec3;
use crate::model::float_ref::FloatModel;
use crate::recording::compare::{anchor_text, compare, tail_point, Agreement};
use crate::recording::replay::{body_state, depth_stats};
use crate::recording::{tiff, Contents, RecordedFrame, Recording};
use crate::sim::planners::{FloatPlanner, Int8Planner};

/// `yopo replay` options.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Recording: `.mcap`, rosbag2 directory (MCAP storage), ROS 1 `.bag`, or a directory of
    /// PCL `*_depth.tiff` frames.
    pub file: PathBuf,
    /// Depth topic to replay (default: the one with the most frames).
    #[arg(long)]
    pub topic: Option<String>,
    /// Goal in the body frame at every frame, metres `x,y,z` (FLU).
    #[arg(long, value_parser = parse_vec3, default_value = "10,0,0", conflicts_with = "goal_odom")]
    pub goal: [f32; 3],
    /// Fixed goal in the odometry frame, metres `x,y,z` (needs odometry in the recording).
    #[arg(long, value_parser = parse_vec3)]
    pub goal_odom: Option<[f32; 3]>,
    /// Replay at most this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// Also write the per-frame table as CSV.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// int8 model blob (from `yopo quantize`) for the core planner.
    #[arg(long, value_name = "FILE")]
    pub blob: Option<PathBuf>,
    /// Float weights (safetensors) of `--arch` for the float reference planner.
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Architecture file of `--weights` / `--random-weights`.
    #[arg(long, default_value = "weights/arch/compact.json")]
    pub arch: PathBuf,
    /// Both planners from deterministic random (untrained) weights of `--arch` with this
    /// seed, quantized in-process: exercises the whole pipeline and measures float vs int8
    /// agreement; the plans themselves mean nothing.
    #[arg(long, value_name = "SEED", conflicts_with_all = ["blob", "weights"])]
    pub random_weights: Option<u64>,
    /// Deploy speed of the planner configuration, m/s.
    #[arg(long, default_value_t = 6.0)]
    pub speed: f32,
    /// Camera intrinsics `fx,fy,cx,cy` (pixels) instead of the recording's `CameraInfo` (or
    /// a PCL directory's `intrinsics.xml`).
    #[arg(long, value_parser = super::parse_intrinsics, allow_hyphen_values = true)]
    pub intrinsics: Option<[f32; 4]>,
    /// `16UC1` depth units per metre (1000: millimetres; 4000 for a 0.25 mm depth scale).
    /// Default: the PCL `z_multiplication_factor`, else millimetres.
    #[arg(long)]
    pub units_per_metre: Option<f32>,
    /// Camera mounting pitch, degrees, positive looks down.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub pitch: f32,
    /// Ignore the recording's intrinsics: resize frames as upstream does (only 160x90,
    /// 160x96, 480x270 and 640x480, all taken as 90 deg cameras).
    #[arg(long, conflicts_with = "intrinsics")]
    pub upstream_resize: bool,
    /// How a network pixel samples the camera: `nearest` or `min-depth` (the minimum valid
    /// depth over its footprint: thin obstacles survive downscaling).
    #[arg(long, default_value = "nearest", value_parser = super::parse_resample)]
    pub resample: Resample,
}

/// The camera the frames of `topic` come from, and where its intrinsics came from; `None`
/// for upstream's resize (`--upstream-resize`, or nothing known about the camera).
fn camera_for(
    args: &ReplayArgs,
    contents: &Contents,
    frame: &RecordedFrame,
) -> anyhow::Result<Option<(Camera, String)>> {
    if args.upstream_resize {
        return Ok(None);
    }
    let size = (
        u16::try_from(frame.width).context("frame width")?,
        u16::try_from(frame.height).context("frame height")?,
    );
    let pcl = tiff_intrinsics(&args.file)?;
    let units = args
        .units_per_metre
        .or(pcl.as_ref().map(|p| (1.0 / p.z_factor) as f32))
        .unwrap_or(1000.0);
    let make = |[fx, fy, cx, cy]: [f32; 4], source: String| {
        let camera = Camera {
            units_per_metre: units,
            pitch: args.pitch.to_radians(),
            ..Camera::new(size.0, size.1, Intrinsics { fx, fy, cx, cy })
        };
        Some((camera, source))
    };
    if let Some(k) = args.intrinsics {
        return Ok(make(k, "--intrinsics".into()));
    }
    // The first CameraInfo of the frame's size (the depth camera's; colour cameras differ).
    let info = contents.camera_info.iter().find(|c| {
        (c.info.width, c.info.height) == (frame.width, frame.height) && c.info.k[0] > 0.0
    });
    if let Some(c) = info {
        let k = c.info.k;
        let k = [k[0], k[4], k[2], k[5]].map(|v| v as f32);
        return Ok(make(k, format!("CameraInfo on {}", c.topic)));
    }
    if let Some(p) = pcl {
        let k = [p.fx, p.fy, p.cx, p.cy].map(|v| v as f32);
        return Ok(make(k, "intrinsics.xml".into()));
    }
    Ok(None)
}

/// A PCL directory's `intrinsics.xml`, if `path` is such a directory with one.
fn tiff_intrinsics(path: &std::path::Path) -> anyhow::Result<Option<tiff::PclIntrinsics>> {
    let xml = path.join("intrinsics.xml");
    if path.is_dir() && xml.is_file() {
        Ok(Some(tiff::PclIntrinsics::read(&xml)?))
    } else {
        Ok(None)
    }
}

fn load(args: &ReplayArgs) -> anyhow::Result<Contents> {
    if args.file.is_dir() && !tiff::depth_tiffs_in(&args.file)?.is_empty() {
        let mut c = Contents::default();
        for p in tiff::depth_tiffs_in(&args.file)? {
            let mut f = tiff::read_depth_tiff(&p)?;
            f.topic = "tiff".into();
            c.frames.push(f);
        }
        return Ok(c);
    }
    let rec = Recording::open(&args.file)?;
    eprintln!("{}: {}", args.file.display(), rec.format());
    Ok(rec.read_all(true)?)
}

/// Runs `yopo replay`.
pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let contents = load(&args)?;
    let topics = contents.depth_topics();
    anyhow::ensure!(
        !topics.is_empty(),
        "{}: no depth frames (16UC1/32FC1 sensor_msgs/Image); skipped: {:?}",
        args.file.display(),
        contents.skipped
    );
    let topic = match &args.topic {
        Some(t) => {
            anyhow::ensure!(
                topics.contains_key(t.as_str()),
                "no depth frames on {t}; depth topics: {topics:?}"
            );
            t.clone()
        }
        // Most frames; ties go to the first topic by name.
        None => topics
            .iter()
            .min_by_key(|(_, n)| std::cmp::Reverse(**n))
            .map(|(t, _)| (*t).to_owned())
            .context("no depth topic")?,
    };
    if args.goal_odom.is_some() && contents.odometry.is_empty() {
        anyhow::bail!("--goal-odom needs odometry, the recording has none");
    }
    eprintln!(
        "depth topics {topics:?}; replaying {topic}; {} odometry, {} camera_info, {} undecodable",
        contents.odometry.len(),
        contents.camera_info.len(),
        contents.errors.len()
    );
    for e in contents.errors.iter().take(5) {
        eprintln!("  undecodable: {e}");
    }
    if let Some(ci) = contents.camera_info.first() {
        let k = ci.info.k;
        eprintln!(
            "camera_info {}x{}: fx {:.2} fy {:.2} cx {:.2} cy {:.2} ({})",
            ci.info.width, ci.info.height, k[0], k[4], k[2], k[5], ci.info.distortion_model
        );
    }
    let config = PlannerConfig::at_speed(args.speed);
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("--speed {}: {e}", args.speed))?;
    let (blob, float_model) = load_models(&args)?;
    let first = contents
        .frames
        .iter()
        .find(|f| f.topic == topic)
        .context("no frame on the topic")?;
    let camera = camera_for(&args, &contents, first)?;
    match &camera {
        Some((c, source)) => {
            let r = Reprojection::new(c)
                .with_context(|| format!("the camera from {source} cannot be planned with"))?;
            let (rows, cols) = r.coverage();
            eprintln!(
                "camera from {source}: {c}; sees {rows} of the network's 96 rows and at least \
                 {cols} of its 160 columns; {:?} sampling",
                args.resample
            );
        }
        None => eprintln!(
            "camera: none known, frames resized as upstream does (90 deg cameras of 160x90, \
             160x96, 480x270 or 640x480; give --intrinsics for others)"
        ),
    }
    let camera = camera.map(|(c, _)| c);
    let mut int8 = blob
        .as_deref()
        .map(|b| Int8Planner::new(b, config)?.with_camera(camera.as_ref(), args.resample))
        .transpose()?;
    let mut float = float_model
        .as_ref()
        .map(|m| FloatPlanner::new(m, config).with_camera(camera.as_ref(), args.resample))
        .transpose()?;
    match (&int8, &float) {
        (None, None) => eprintln!(
            "planner: none given (--blob, --weights or --random-weights SEED); reporting the \
             planner inputs only"
        ),
        _ => eprintln!(
            "planners: {}{}{}",
            int8.as_ref()
                .map(|p| format!("int8 core planner (arena {} bytes)", p.arena_bytes()))
                .unwrap_or_default(),
            if int8.is_some() && float.is_some() {
                " + "
            } else {
                ""
            },
            if float.is_some() {
                "float reference"
            } else {
                ""
            }
        ),
    }
    if args.random_weights.is_some() {
        eprintln!("  random untrained weights: the plans mean nothing; the agreement does");
    }

    let frames: Vec<&RecordedFrame> = contents
        .frames
        .iter()
        .filter(|f| f.topic == topic)
        .take(args.max_frames.unwrap_or(usize::MAX))
        .collect();
    let mut csv = String::from(
        "frame,time_s,width,height,encoding,no_depth_fraction,min_m,max_m,mean_m,\
         vel_x,vel_y,vel_z,acc_x,acc_y,acc_z,goal_x,goal_y,goal_z,odom_age_s,\
         int8_anchor,int8_score,int8_flags,int8_tail_x,int8_tail_y,int8_tail_z,\
         float_anchor,float_score,float_flags,float_tail_x,float_tail_y,float_tail_z,\
         same_anchor,max_waypoint_diff_m,tail_diff_m\n",
    );
    // Writes to a locked stdout; a closed pipe (`| head`) ends the table quietly.
    let mut out = std::io::stdout().lock();
    let mut table_open = writeln!(
        out,
        "{:>5} {:>8} {:>8} {:>5} {:>6} {:>6} {:>6} {:>17} {:>17}  plans: anchor score flags \
         tail [m] (per planner), agreement",
        "frame",
        "t [s]",
        "size",
        "enc",
        "no dep",
        "min m",
        "max m",
        "vel body [m/s]",
        "goal body [m]",
    )
    .is_ok();
    let t0 = frames.first().map(|f| f.time_ns).unwrap_or(0);
    let mut agree = Agreement::default();
    let (mut t_int8, mut t_float, mut planned) = (0.0f64, 0.0f64, 0usize);
    for (i, f) in frames.iter().enumerate() {
        let s = depth_stats(f);
        let st = body_state(&contents.odometry, f.time_ns, args.goal, args.goal_odom);
        let t = (f.time_ns.saturating_sub(t0)) as f64 * 1e-9;
        let state = yopo_core::observe::State {
            vel: st.vel,
            acc: st.acc,
            goal: st.goal,
        };
        let core = f.core_frame()?;
        let frame = core.frame();
        let p8 = int8
            .as_mut()
            .map(|p| timed(&mut t_int8, || p.plan(&frame, &state)));
        let pf = float
            .as_mut()
            .map(|p| timed(&mut t_float, || p.plan(&frame, &state)));
        planned += usize::from(matches!(p8, Some(Ok(_))) || matches!(pf, Some(Ok(_))));
        let plan_text = |p: &Option<anyhow::Result<Plan>>, name: &str| match p {
            None => String::new(),
            Some(Ok(p)) => {
                let tp = tail_point(p);
                format!(
                    " {name} {:>2} {:>7.3} {:<3} ({:>5.2},{:>5.2},{:>5.2})",
                    anchor_text(p),
                    p.score,
                    p.flags,
                    tp[0],
                    tp[1],
                    tp[2]
                )
            }
            Some(Err(e)) => format!(" {name} error: {e}"),
        };
        let diff = match (&p8, &pf) {
            (Some(Ok(a)), Some(Ok(b))) => {
                let d = compare(a, b);
                agree.add(&d);
                Some(d)
            }
            _ => None,
        };
        table_open = table_open
            && writeln!(
                out,
                "{i:>5} {t:>8.3} {:>8} {:>5} {:>5.1}% {:>6.3} {:>6.3} {:>5.2},{:>5.2},{:>5.2} {:>5.1},{:>5.1},{:>5.1} {}{}{}",
                format!("{}x{}", f.width, f.height),
                f.encoding(),
                100.0 * s.invalid_fraction,
                s.min_m,
                s.max_m,
                st.vel[0],
                st.vel[1],
                st.vel[2],
                st.goal[0],
                st.goal[1],
                st.goal[2],
                plan_text(&p8, "int8"),
                plan_text(&pf, "float"),
                diff.map(|d| format!(
                    "  {} dwp {:.3} m",
                    if d.same_anchor { "same" } else { "DIFF" },
                    d.max_waypoint_m
                ))
                .unwrap_or_default()
            )
            .is_ok();
        let plan_csv = |p: &Option<anyhow::Result<Plan>>| match p {
            Some(Ok(p)) => {
                let tp = tail_point(p);
                format!(
                    "{},{},{},{},{},{}",
                    anchor_text(p),
                    p.score,
                    p.flags,
                    tp[0],
                    tp[1],
                    tp[2]
                )
            }
            _ => ",,,,,".into(),
        };
        let _ = writeln!(
            csv,
            "{i},{t:.6},{},{},{},{:.6},{},{},{:.6},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            f.width,
            f.height,
            f.encoding(),
            s.invalid_fraction,
            s.min_m,
            s.max_m,
            s.mean_m,
            st.vel[0],
            st.vel[1],
            st.vel[2],
            st.acc[0],
            st.acc[1],
            st.acc[2],
            st.goal[0],
            st.goal[1],
            st.goal[2],
            st.odom_age_s.map(|a| format!("{a:.6}")).unwrap_or_default(),
            plan_csv(&p8),
            plan_csv(&pf),
            diff.map(|d| format!("{},{},{}", d.same_anchor, d.max_waypoint_m, d.tail_m))
                .unwrap_or_else(|| ",,".into())
        );
    }
    drop(out);
    if planned > 0 {
        let n = planned as f64;
        eprintln!(
            "{} frames planned; host time per frame{}: {}{}",
            planned,
            if cfg!(debug_assertions) {
                " (debug build: slow, use --release)"
            } else {
                ""
            },
            int8.as_ref()
                .map(|_| format!("int8 {:.2} ms ", 1e3 * t_int8 / n))
                .unwrap_or_default(),
            float
                .as_ref()
                .map(|_| format!("float {:.2} ms", 1e3 * t_float / n))
                .unwrap_or_default()
        );
    }
    if agree.frames > 0 {
        println!(
            "float vs int8 over {} frames: same anchor {:.1} % ({} of {}), max waypoint \
             difference mean {:.3} m, max {:.3} m, tail difference mean {:.3} m",
            agree.frames,
            100.0 * agree.same_anchor_fraction(),
            agree.same_anchor,
            agree.frames,
            agree.sum_waypoint_m / agree.frames as f64,
            agree.max_waypoint_m,
            agree.sum_tail_m / agree.frames as f64
        );
    }
    if let Some(p) = &args.csv {
        std::fs::write(p, csv).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

/// Runs `f`, adding its wall time to `acc` (s).
fn timed<T>(acc: &mut f64, f: impl FnOnce() -> T) -> T {
    let t = std::time::Instant::now();
    let r = f();
    *acc += t.elapsed().as_secs_f64();
    r
}

/// The int8 blob and the float model the options ask for.
fn load_models(args: &ReplayArgs) -> anyhow::Result<(Option<Vec<u8>>, Option<FloatModel>)> {
    use crate::model::arch::{resolve, Arch};
    if let Some(seed) = args.random_weights {
        let arch = Arch::load(&resolve(&args.arch))?;
        let (blob, float) = crate::sim::planners::random_models(&arch, seed)?;
        return Ok((Some(blob), Some(float)));
    }
    let blob = match &args.blob {
        Some(b) => Some(crate::sim::planners::load_blob(&resolve(b))?),
        None => None,
    };
    let float = match &args.weights {
        Some(w) => {
            let arch = Arch::load(&resolve(&args.arch))?;
            Some(FloatModel::load(&arch, &resolve(w))?)
        }
        None => None,
    };
    Ok((blob, float))
}
