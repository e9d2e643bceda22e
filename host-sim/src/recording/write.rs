//! Writing recordings: the topic names and depth encodings `yopo record` writes, one frame in
//! either or both encodings, and the output file or rosbag2 directory.

use super::mcap_io::McapRecorder;
use super::msgs::Depth;
use super::{RecordedFrame, RecordingError};
use crate::world::camera::to_millimetres;

/// Topic of 16UC1 frames.
pub const TOPIC_DEPTH_MM: &str = "/camera/depth/image_rect_raw";
/// Topic of 32FC1 frames.
pub const TOPIC_DEPTH_M: &str = "/camera/depth/image_metric";
/// Topic of the camera info.
pub const TOPIC_CAMERA_INFO: &str = "/camera/depth/camera_info";
/// Topic of the odometry.
pub const TOPIC_ODOM: &str = "/odom";

/// Which depth encodings to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encodings {
    /// `16UC1` millimetres on `/camera/depth/image_rect_raw` (what RealSense publishes).
    Mm,
    /// `32FC1` metres on `/camera/depth/image_metric` (what simulators publish).
    M,
    /// Both.
    Both,
}

impl Encodings {
    /// Writes the 16UC1 topic.
    pub fn mm(self) -> bool {
        matches!(self, Encodings::Mm | Encodings::Both)
    }
    /// Writes the 32FC1 topic.
    pub fn m(self) -> bool {
        matches!(self, Encodings::M | Encodings::Both)
    }
}

impl Encodings {
    /// Command-line names, in order.
    pub const NAMES: [&'static str; 3] = ["mm", "m", "both"];
}

impl std::str::FromStr for Encodings {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mm" => Ok(Encodings::Mm),
            "m" => Ok(Encodings::M),
            "both" => Ok(Encodings::Both),
            _ => Err(format!("unknown encoding {s:?} (one of: mm, m, both)")),
        }
    }
}

impl std::fmt::Display for Encodings {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Encodings::Mm => "mm",
            Encodings::M => "m",
            Encodings::Both => "both",
        })
    }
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
pub fn create(out: &std::path::Path) -> Result<McapRecorder, RecordingError> {
    Ok(if out.extension().is_some_and(|e| e == "mcap") {
        McapRecorder::create(out)?
    } else {
        McapRecorder::create_bag_dir(out)?
    })
}
