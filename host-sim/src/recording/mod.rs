//! # Recordings: ROS 2 MCAP, ROS 1 bags and real depth TIFFs
//!
//! Replay needs depth frames, the vehicle's odometry and the camera intrinsics from whatever
//! a user recorded. This module reads them from
//!
//! * **ROS 2 MCAP** (rosbag2's default storage since Iron; a rosbag2 directory or a bare
//!   `.mcap`): CDR messages, little- or big-endian encapsulation, chunks uncompressed / zstd /
//!   lz4 or no chunks at all; read sequentially, so files without a summary or index (the
//!   `fastwrite` preset, a recording cut short) still read.
//! * **ROS 1 data in MCAP** (channel message encoding `ros1`, schema encoding `ros1msg`).
//! * **ROS 1 bags v2.0** (chunks uncompressed / bz2 / lz4).
//! * **PCL depth TIFFs** ([`tiff`]): 16-bit millimetre frames of a real structured-light
//!   camera, the project's real-data test frames.
//!
//! and writes MCAP ([`mcap_io::McapRecorder`]) from the simulator for `yopo record`.
//!
//! Messages are recognised by their schema / connection type name, so topic names are free:
//! `sensor_msgs/{msg/,}Image` with encoding `16UC1` (mm) or `32FC1` (m) becomes a
//! [`RecordedFrame`], `nav_msgs/{msg/,}Odometry` a [`RecordedOdometry`],
//! `sensor_msgs/{msg/,}CameraInfo` a [`RecordedCameraInfo`]; anything else (colour images,
//! tf, IMU) is reported as [`RecordedMessage::Skipped`]. A message that fails to decode
//! yields an error item and the iteration goes on with the next message.
//!
//! ```no_run
//! use yopo_host::recording::{Recording, RecordedMessage};
//! let rec = Recording::open("flight.mcap")?;
//! for msg in rec.messages() {
//!     if let RecordedMessage::Frame(f) = msg? {
//!         println!("{} {} {}x{} {}", f.time_ns, f.topic, f.width, f.height, f.encoding());
//!     }
//! }
//! # Ok::<(), yopo_host::recording::RecordingError>(())
//! ```

pub mod bag;
pub mod cdr;
pub mod compare;
pub mod mcap_io;
pub mod msgs;
pub mod record;
pub mod replay;
pub mod ros1;
pub mod scripted;
pub mod sim_record;
pub mod tiff;
pub mod wire;
pub mod write;

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

pub use msgs::{CameraInfoMsg, Depth, OdometryMsg};
pub use wire::DecodeError;

use msgs::ImageMsg;
use yopo_core::preprocess::DepthEncoding;

use crate::world::camera::CoreFrame;
use wire::WireReader;

/// One depth frame of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedFrame {
    /// Log (receive) time, ns since the Unix epoch: MCAP `log_time`, bag record time.
    pub time_ns: u64,
    /// Acquisition stamp from the message header, ns since the Unix epoch.
    pub stamp_ns: i64,
    pub topic: String,
    /// Optical frame of the camera (z forward, x right, y down).
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    /// Row-major pixels, row 0 at the top.
    pub depth: Depth,
}

impl RecordedFrame {
    /// The frame packed for the core planner; frames wider or taller than 65535 pixels are
    /// refused.
    pub fn core_frame(&self) -> anyhow::Result<CoreFrame> {
        let encoding = match self.depth {
            Depth::Mono16Mm(_) => DepthEncoding::Mono16Mm,
            Depth::Float32M(_) => DepthEncoding::Float32M,
        };
        CoreFrame::pack(
            self.width as usize,
            self.height as usize,
            encoding,
            self.depth.to_le_bytes(),
        )
    }

    /// ROS encoding of the frame: `16UC1` (mm) or `32FC1` (m).
    pub fn encoding(&self) -> &'static str {
        self.depth.encoding()
    }

    /// Fraction of pixels without a valid depth.
    pub fn invalid_fraction(&self) -> f64 {
        let n = self.depth.len();
        if n == 0 {
            return 1.0;
        }
        let bad = (0..n).filter(|&i| self.depth.metres(i).is_none()).count();
        bad as f64 / n as f64
    }
}

/// One odometry message of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedOdometry {
    /// Log time, ns since the Unix epoch.
    pub time_ns: u64,
    pub topic: String,
    pub odom: OdometryMsg,
}

/// One camera-info message of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedCameraInfo {
    /// Log time, ns since the Unix epoch.
    pub time_ns: u64,
    pub topic: String,
    pub info: CameraInfoMsg,
}

/// One message of a recording, in file order.
#[derive(Debug, Clone, PartialEq)]
pub enum RecordedMessage {
    Frame(RecordedFrame),
    Odometry(RecordedOdometry),
    CameraInfo(RecordedCameraInfo),
    /// A message replay does not use (other type, or an image that is not depth).
    Skipped {
        time_ns: u64,
        topic: String,
        /// Type name, plus the encoding for non-depth images.
        what: String,
    },
}

impl RecordedMessage {
    /// Log time, ns.
    pub fn time_ns(&self) -> u64 {
        match self {
            RecordedMessage::Frame(m) => m.time_ns,
            RecordedMessage::Odometry(m) => m.time_ns,
            RecordedMessage::CameraInfo(m) => m.time_ns,
            RecordedMessage::Skipped { time_ns, .. } => *time_ns,
        }
    }
}

/// Container formats that [`Recording::open`] recognises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// MCAP (one file, or the `.mcap` files of a rosbag2 directory in name order).
    Mcap,
    /// ROS 1 bag v2.0.
    Bag1,
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Format::Mcap => "MCAP",
            Format::Bag1 => "ROS 1 bag v2.0",
        })
    }
}

/// Why a recording could not be opened or read.
#[derive(Debug)]
pub enum RecordingError {
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Neither MCAP nor a ROS 1 v2.0 bag; `what` says what was found.
    UnknownFormat { path: PathBuf, what: String },
    /// The MCAP container is damaged.
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    /// The bag container is damaged.
    Bag {
        path: PathBuf,
        source: rosbag::Error,
    },
    /// One message could not be decoded.
    Decode {
        topic: String,
        type_name: String,
        time_ns: u64,
        source: DecodeError,
    },
    /// A TIFF depth frame could not be read.
    Tiff { path: PathBuf, why: String },
}

impl fmt::Display for RecordingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RecordingError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            RecordingError::UnknownFormat { path, what } => {
                write!(f, "{}: not a recording yopo reads ({what})", path.display())
            }
            RecordingError::Mcap { path, source } => {
                write!(f, "{}: damaged MCAP: {source}", path.display())
            }
            RecordingError::Bag { path, source } => {
                write!(f, "{}: damaged ROS 1 bag: {source}", path.display())
            }
            RecordingError::Decode {
                topic,
                type_name,
                time_ns,
                source,
            } => write!(
                f,
                "message on {topic} ({type_name}) at {time_ns} ns: {source}"
            ),
            RecordingError::Tiff { path, why } => write!(f, "{}: {why}", path.display()),
        }
    }
}

impl std::error::Error for RecordingError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            RecordingError::Io { source, .. } => Some(source),
            RecordingError::Mcap { source, .. } => Some(source),
            RecordingError::Bag { source, .. } => Some(source),
            RecordingError::Decode { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Message types replay understands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum MsgKind {
    Image,
    Odometry,
    CameraInfo,
}

impl MsgKind {
    /// From a ROS 2 (`pkg/msg/Type`) or ROS 1 (`pkg/Type`) type name.
    pub(crate) fn from_type_name(name: &str) -> Option<Self> {
        match name {
            "sensor_msgs/msg/Image" | "sensor_msgs/Image" => Some(MsgKind::Image),
            "nav_msgs/msg/Odometry" | "nav_msgs/Odometry" => Some(MsgKind::Odometry),
            "sensor_msgs/msg/CameraInfo" | "sensor_msgs/CameraInfo" => Some(MsgKind::CameraInfo),
            _ => None,
        }
    }
}

/// Wire format of a message payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Wire {
    Cdr,
    Ros1,
}

/// Decodes one payload of a known kind.
pub(crate) fn decode_message(
    kind: MsgKind,
    wire: Wire,
    data: &[u8],
    topic: &str,
    type_name: &str,
    time_ns: u64,
) -> Result<RecordedMessage, RecordingError> {
    let res = match wire {
        Wire::Cdr => cdr::CdrReader::new(data).and_then(|mut r| decode_kind(kind, &mut r)),
        Wire::Ros1 => decode_kind(kind, &mut ros1::Ros1Reader::new(data)),
    };
    let topic = topic.to_owned();
    match res {
        Ok(Decoded::Image(ImageMsg::Depth {
            header,
            width,
            height,
            depth,
        })) => Ok(RecordedMessage::Frame(RecordedFrame {
            time_ns,
            stamp_ns: header.stamp_ns,
            topic,
            frame_id: header.frame_id,
            width,
            height,
            depth,
        })),
        Ok(Decoded::Image(ImageMsg::NotDepth { encoding })) => Ok(RecordedMessage::Skipped {
            time_ns,
            topic,
            what: format!("{type_name} ({encoding})"),
        }),
        Ok(Decoded::Odometry(odom)) => Ok(RecordedMessage::Odometry(RecordedOdometry {
            time_ns,
            topic,
            odom,
        })),
        Ok(Decoded::CameraInfo(info)) => Ok(RecordedMessage::CameraInfo(RecordedCameraInfo {
            time_ns,
            topic,
            info,
        })),
        Err(source) => Err(RecordingError::Decode {
            topic,
            type_name: type_name.to_owned(),
            time_ns,
            source,
        }),
    }
}

enum Decoded {
    Image(ImageMsg),
    Odometry(OdometryMsg),
    CameraInfo(CameraInfoMsg),
}

fn decode_kind<'a, R: WireReader<'a>>(kind: MsgKind, r: &mut R) -> Result<Decoded, DecodeError> {
    Ok(match kind {
        MsgKind::Image => Decoded::Image(msgs::decode_image(r)?),
        MsgKind::Odometry => Decoded::Odometry(msgs::decode_odometry(r)?),
        MsgKind::CameraInfo => Decoded::CameraInfo(msgs::decode_camera_info(r)?),
    })
}

/// An opened recording.
pub struct Recording {
    path: PathBuf,
    source: Source,
}

enum Source {
    /// Bytes of each MCAP file (a rosbag2 directory may hold several) with its path.
    Mcap(Vec<(PathBuf, Vec<u8>)>),
    Bag(Box<rosbag::RosBag>),
}

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const BAG2_MAGIC: &[u8] = b"#ROSBAG V2.0\n";

impl Recording {
    /// Opens an `.mcap` file, a rosbag2 directory with MCAP storage, or a ROS 1 `.bag`
    /// (recognised by content, not by name).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let path = path.as_ref().to_path_buf();
        let io = |source| RecordingError::Io {
            path: path.clone(),
            source,
        };
        if path.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(&path)
                .map_err(io)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .collect();
            files.sort();
            let mcaps: Vec<PathBuf> = files
                .iter()
                .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
                .cloned()
                .collect();
            if mcaps.is_empty() {
                let what = if files
                    .iter()
                    .any(|p| p.extension().is_some_and(|e| e == "db3"))
                {
                    "rosbag2 sqlite3 storage (.db3) is not supported; convert it with \
                     `ros2 bag convert` to MCAP storage"
                } else {
                    "directory without .mcap files"
                };
                return Err(RecordingError::UnknownFormat {
                    path,
                    what: what.into(),
                });
            }
            let mut out = Vec::new();
            for p in mcaps {
                let bytes = std::fs::read(&p).map_err(|source| RecordingError::Io {
                    path: p.clone(),
                    source,
                })?;
                check_mcap_magic(&p, &bytes)?;
                out.push((p, bytes));
            }
            return Ok(Recording {
                path,
                source: Source::Mcap(out),
            });
        }
        let mut head = [0u8; 13];
        let n = {
            use std::io::Read;
            let mut f = std::fs::File::open(&path).map_err(io)?;
            let mut n = 0;
            while n < head.len() {
                match f.read(&mut head[n..]).map_err(io)? {
                    0 => break,
                    k => n += k,
                }
            }
            n
        };
        let head = &head[..n];
        if head.starts_with(MCAP_MAGIC) {
            let bytes = std::fs::read(&path).map_err(io)?;
            Ok(Recording {
                source: Source::Mcap(vec![(path.clone(), bytes)]),
                path,
            })
        } else if head.starts_with(BAG2_MAGIC) {
            let bag = rosbag::RosBag::new(&path).map_err(io)?;
            Ok(Recording {
                path,
                source: Source::Bag(Box::new(bag)),
            })
        } else {
            let what = if head.starts_with(b"#ROSBAG V1") {
                "ROS 1 bag v1.x (only v2.0 is supported; `rosbag fix` upgrades it)".to_owned()
            } else if head.starts_with(b"SQLite format 3") {
                "a rosbag2 sqlite3 file; convert it to MCAP with `ros2 bag convert`".to_owned()
            } else {
                format!("first bytes {head:02x?}")
            };
            Err(RecordingError::UnknownFormat { path, what })
        }
    }

    /// The path given to [`Recording::open`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Container format.
    pub fn format(&self) -> Format {
        match self.source {
            Source::Mcap(_) => Format::Mcap,
            Source::Bag(_) => Format::Bag1,
        }
    }

    /// Number of messages the file's index announces (all topics), if it has one.
    pub fn message_count_hint(&self) -> Option<u64> {
        match &self.source {
            Source::Mcap(files) => files
                .iter()
                .map(|(_, b)| mcap_io::message_count(b))
                .sum::<Option<u64>>(),
            Source::Bag(bag) => bag::message_count(bag),
        }
    }

    /// All messages in file order (MCAP: record order; bag: chunk order).
    pub fn messages(&self) -> Messages<'_> {
        Messages {
            inner: match &self.source {
                Source::Mcap(files) => {
                    MessagesInner::Mcap(Box::new(mcap_io::McapMessages::new(files)))
                }
                Source::Bag(bag) => MessagesInner::Bag(bag::BagMessages::new(&self.path, bag)),
            },
        }
    }

    /// Reads everything, sorted by log time, with a progress bar on stderr when `progress`.
    /// Messages that fail to decode are counted in [`Contents::errors`], not fatal; a damaged
    /// container is.
    pub fn read_all(&self, progress: bool) -> Result<Contents, RecordingError> {
        let bar = match self.message_count_hint() {
            Some(n) => crate::progress::bar(n, "reading", "messages", progress),
            None => crate::progress::spinner("reading", progress),
        };
        bar.set_message(self.path.display().to_string());
        let mut c = Contents::default();
        for m in self.messages() {
            bar.inc(1);
            match m {
                Ok(RecordedMessage::Frame(f)) => c.frames.push(f),
                Ok(RecordedMessage::Odometry(o)) => c.odometry.push(o),
                Ok(RecordedMessage::CameraInfo(i)) => c.camera_info.push(i),
                Ok(RecordedMessage::Skipped { topic, what, .. }) => {
                    *c.skipped.entry(format!("{topic} [{what}]")).or_default() += 1
                }
                Err(e @ RecordingError::Decode { .. }) => c.errors.push(e.to_string()),
                Err(e) => {
                    bar.abandon();
                    return Err(e);
                }
            }
        }
        bar.finish_and_clear();
        c.frames.sort_by_key(|f| f.time_ns);
        c.odometry.sort_by_key(|o| o.time_ns);
        c.camera_info.sort_by_key(|i| i.time_ns);
        Ok(c)
    }
}

/// Everything replay uses from a recording, each list sorted by log time.
#[derive(Debug, Default)]
pub struct Contents {
    pub frames: Vec<RecordedFrame>,
    pub odometry: Vec<RecordedOdometry>,
    pub camera_info: Vec<RecordedCameraInfo>,
    /// Message count per `topic [type]` of the messages that were skipped.
    pub skipped: BTreeMap<String, usize>,
    /// Messages that failed to decode (one line each).
    pub errors: Vec<String>,
}

impl Contents {
    /// Depth topics with their frame counts.
    pub fn depth_topics(&self) -> BTreeMap<&str, usize> {
        let mut m = BTreeMap::new();
        for f in &self.frames {
            *m.entry(f.topic.as_str()).or_default() += 1;
        }
        m
    }
}

/// Iterator over the messages of a [`Recording`].
pub struct Messages<'a> {
    inner: MessagesInner<'a>,
}

enum MessagesInner<'a> {
    Mcap(Box<mcap_io::McapMessages<'a>>),
    Bag(bag::BagMessages<'a>),
}

impl Iterator for Messages<'_> {
    type Item = Result<RecordedMessage, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        match &mut self.inner {
            MessagesInner::Mcap(m) => m.next(),
            MessagesInner::Bag(b) => b.next(),
        }
    }
}

fn check_mcap_magic(path: &Path, bytes: &[u8]) -> Result<(), RecordingError> {
    if bytes.starts_with(MCAP_MAGIC) {
        Ok(())
    } else {
        Err(RecordingError::UnknownFormat {
            path: path.to_path_buf(),
            what: "file named .mcap without the MCAP magic".into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Payloads of every message of a known kind in an MCAP fixture.
    fn fixture_payloads(name: &str) -> Vec<(MsgKind, Vec<u8>)> {
        let path = format!("{}/../tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
        let bytes = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .filter_map(|m| {
                let m = m.unwrap();
                let name = m.channel.schema.as_ref()?.name.clone();
                let kind = MsgKind::from_type_name(&name)?;
                Some((kind, m.data.into_owned()))
            })
            .collect()
    }

    /// Truncations, bit flips and length-field corruptions of real messages decode to a
    /// value or a typed error, never a panic (a deterministic stand-in for the fuzzer).
    #[test]
    fn corrupted_payloads_never_panic() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let mut errors = 0usize;
        for (file, wire) in [
            ("ros2_plain/ros2_plain.mcap", Wire::Cdr),
            ("ros2_cdr_be_unchunked.mcap", Wire::Cdr),
            ("ros1_in_mcap_lz4.mcap", Wire::Ros1),
        ] {
            for (kind, data) in fixture_payloads(file) {
                for cut in 0..data.len().min(200) {
                    if decode_message(kind, wire, &data[..cut], "t", "x", 0).is_err() {
                        errors += 1;
                    }
                }
                for _ in 0..200 {
                    let mut d = data.clone();
                    let i = (rnd() as usize) % d.len();
                    // Flip one bit, or smash a 4-byte window (hits length fields).
                    if rnd() % 2 == 0 {
                        d[i] ^= 1 << (rnd() % 8);
                    } else {
                        let v = (rnd() as u32).to_le_bytes();
                        for (k, b) in v.iter().enumerate() {
                            if let Some(x) = d.get_mut(i + k) {
                                *x = *b;
                            }
                        }
                    }
                    let _ = decode_message(kind, wire, &d, "t", "x", 0);
                }
            }
        }
        assert!(errors > 1000, "{errors}");
    }
}
