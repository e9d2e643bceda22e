//! `yopo record`: write depth frames, odometry and camera info to a ROS 2 MCAP.
//!
//! Sources:
//! * `--from-tiff DIR`: a PCL depth-TIFF sequence (`*_depth.tiff` + `intrinsics.xml`), e.g.
//!   the real frames in `../shared/third_party_depth/pcl_grabber_sequences/`, converted to
//!   `16UC1` and/or `32FC1` images with their `CameraInfo` (no odometry: the camera was still).
//!
//! Topics: `/camera/depth/image_rect_raw` (16UC1 mm), `/camera/depth/image_metric` (32FC1 m),
//! `/camera/depth/camera_info`, `/odom` (frame `odom` -> `base_link`).

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};

use super::mcap_io::McapRecorder;
use super::msgs::{CameraInfoMsg, Depth};
use super::tiff::{depth_tiffs_in, read_depth_tiff, PclIntrinsics};
use super::RecordedFrame;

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
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Output: an `.mcap` file, or any other name for a rosbag2 directory (MCAP storage:
    /// `NAME/NAME_0.mcap` + `metadata.yaml`, what `ros2 bag play NAME` expects).
    #[arg(long, short, default_value = "yopo-record.mcap")]
    pub out: PathBuf,
    /// Convert a PCL depth-TIFF sequence (directory with `*_depth.tiff` and
    /// `intrinsics.xml`).
    #[arg(long, value_name = "DIR")]
    pub from_tiff: Option<PathBuf>,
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

/// Writes one frame in the requested encodings. `frame.depth` may be either encoding; the
/// other is derived (mm -> m exactly as [`mm_to_m`]; m -> mm rounded, invalid -> 0, clamped
/// to 65535).
pub fn write_frame(
    rec: &mut McapRecorder,
    enc: Encodings,
    frame: &RecordedFrame,
) -> anyhow::Result<()> {
    let (mm, m) = match &frame.depth {
        Depth::Mono16Mm(v) => (Depth::Mono16Mm(v.clone()), Depth::Float32M(mm_to_m(v))),
        Depth::Float32M(v) => (
            Depth::Mono16Mm(
                v.iter()
                    .map(|&x| {
                        if x.is_finite() && x > 0.0 {
                            (x * 1000.0).round().min(65535.0) as u16
                        } else {
                            0
                        }
                    })
                    .collect(),
            ),
            Depth::Float32M(v.clone()),
        ),
    };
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
        }
    }
    Ok(())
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
    let Some(dir) = &args.from_tiff else {
        anyhow::bail!(
            "no frame source: pass --from-tiff DIR (a PCL depth-TIFF sequence, e.g. \
             ../shared/third_party_depth/pcl_grabber_sequences)"
        );
    };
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
