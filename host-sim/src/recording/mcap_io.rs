//! MCAP: sequential reader over the `mcap` crate and the `yopo record` writer.
//!
//! Reading goes through [`mcap::MessageStream`], which walks the data section record by
//! record and decompresses chunks (none / zstd / lz4) as it meets them, so files without a
//! summary or chunk index read as well as fully indexed ones. A file that ends without its
//! closing magic (a recording that was cut short) is read up to its last complete record.
//!
//! Writing: one schema per type (`ros2msg` text), channels with message encoding `cdr`, the
//! `ros2` profile, zstd chunks and a full summary (chunk and message indexes, statistics), the
//! layout rosbag2's MCAP storage plugin writes and `ros2 bag info/play` reads.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::msgs::{self, CameraInfoMsg, Depth, OdometryMsg};
use super::{decode_message, MsgKind, RecordedMessage, RecordingError, Wire};

/// Messages announced by the file's statistics record, if it has a summary.
pub(crate) fn message_count(bytes: &[u8]) -> Option<u64> {
    mcap::Summary::read(bytes)
        .ok()
        .flatten()
        .and_then(|s| s.stats.map(|st| st.message_count))
}

/// Iterator over the messages of one or more MCAP files.
pub(crate) struct McapMessages<'a> {
    files: &'a [(PathBuf, Vec<u8>)],
    next_file: usize,
    current: Option<(&'a Path, mcap::MessageStream<'a>)>,
}

impl<'a> McapMessages<'a> {
    pub(crate) fn new(files: &'a [(PathBuf, Vec<u8>)]) -> Self {
        McapMessages {
            files,
            next_file: 0,
            current: None,
        }
    }
}

impl Iterator for McapMessages<'_> {
    type Item = Result<RecordedMessage, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if self.current.is_none() {
                let (path, bytes) = self.files.get(self.next_file)?;
                self.next_file += 1;
                let opts = mcap::read::Options::IgnoreEndMagic.into();
                match mcap::MessageStream::new_with_options(bytes, opts) {
                    Ok(s) => self.current = Some((path.as_path(), s)),
                    Err(source) => {
                        return Some(Err(RecordingError::Mcap {
                            path: path.clone(),
                            source,
                        }))
                    }
                }
            }
            let (path, stream) = self.current.as_mut()?;
            match stream.next() {
                None => self.current = None,
                Some(Err(source)) => {
                    let path = path.to_path_buf();
                    // A damaged container: stop reading this file.
                    self.current = None;
                    return Some(Err(RecordingError::Mcap { path, source }));
                }
                Some(Ok(m)) => return Some(convert(&m)),
            }
        }
    }
}

fn convert(m: &mcap::Message<'_>) -> Result<RecordedMessage, RecordingError> {
    let ch = &m.channel;
    let type_name = ch.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("");
    let wire = match ch.message_encoding.as_str() {
        "cdr" => Some(Wire::Cdr),
        "ros1" => Some(Wire::Ros1),
        _ => None,
    };
    match (MsgKind::from_type_name(type_name), wire) {
        (Some(kind), Some(wire)) => {
            decode_message(kind, wire, &m.data, &ch.topic, type_name, m.log_time)
        }
        _ => Ok(RecordedMessage::Skipped {
            time_ns: m.log_time,
            topic: ch.topic.clone(),
            what: format!("{type_name} / {}", ch.message_encoding),
        }),
    }
}

/// Writes a ROS 2 MCAP recording (CDR messages, zstd chunks).
pub struct McapRecorder {
    writer: mcap::Writer<BufWriter<File>>,
    image_schema: u16,
    odom_schema: u16,
    info_schema: u16,
    channels: BTreeMap<String, u16>,
    /// Per topic in order of first message: type name and message count.
    topics: Vec<(String, &'static str, u64)>,
    time_range: Option<(u64, u64)>,
    sequence: u32,
    path: PathBuf,
    /// The rosbag2 directory to write `metadata.yaml` into, when recording a bag directory.
    bag_dir: Option<PathBuf>,
}

impl McapRecorder {
    /// Creates (truncates) `path`.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|source| RecordingError::Io {
            path: path.clone(),
            source,
        })?;
        let mcap_err = |source| RecordingError::Mcap {
            path: path.clone(),
            source,
        };
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("yopo ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let image_schema = writer
            .add_schema(
                "sensor_msgs/msg/Image",
                "ros2msg",
                msgs::image_schema().as_bytes(),
            )
            .map_err(mcap_err)?;
        let odom_schema = writer
            .add_schema(
                "nav_msgs/msg/Odometry",
                "ros2msg",
                msgs::odometry_schema().as_bytes(),
            )
            .map_err(mcap_err)?;
        let info_schema = writer
            .add_schema(
                "sensor_msgs/msg/CameraInfo",
                "ros2msg",
                msgs::camera_info_schema().as_bytes(),
            )
            .map_err(mcap_err)?;
        Ok(McapRecorder {
            writer,
            image_schema,
            odom_schema,
            info_schema,
            channels: BTreeMap::new(),
            topics: Vec::new(),
            time_range: None,
            sequence: 0,
            path,
            bag_dir: None,
        })
    }

    /// Creates a rosbag2 directory `dir` (MCAP storage): `dir/<name>_0.mcap` now and
    /// `dir/metadata.yaml` (version 5, readable by Humble and later) on [`Self::finish`], so
    /// `ros2 bag info/play dir` work without reindexing.
    pub fn create_bag_dir(dir: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(|source| RecordingError::Io {
            path: dir.clone(),
            source,
        })?;
        let name = dir
            .file_name()
            .and_then(|n| n.to_str())
            .filter(|n| !n.is_empty() && *n != "." && *n != "..")
            .unwrap_or("recording")
            .to_owned();
        let mut rec = Self::create(dir.join(format!("{name}_0.mcap")))?;
        rec.bag_dir = Some(dir);
        Ok(rec)
    }

    /// The rosbag2 `metadata.yaml` describing what was written so far.
    fn metadata_yaml(&self) -> String {
        let file = self
            .path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        let (start, end) = self.time_range.unwrap_or((0, 0));
        let (dur, n) = (end - start, self.topics.iter().map(|t| t.2).sum::<u64>());
        let mut y = format!(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  \
             duration:\n    nanoseconds: {dur}\n  starting_time:\n    \
             nanoseconds_since_epoch: {start}\n  message_count: {n}\n  \
             topics_with_message_count:\n"
        );
        for (topic, type_name, count) in &self.topics {
            y += &format!(
                "    - topic_metadata:\n        name: \"{topic}\"\n        type: {type_name}\n        \
                 serialization_format: cdr\n        offered_qos_profiles: \"\"\n      \
                 message_count: {count}\n"
            );
        }
        y += &format!(
            "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    \
             - {file}\n  files:\n    - path: {file}\n      starting_time:\n        \
             nanoseconds_since_epoch: {start}\n      duration:\n        nanoseconds: {dur}\n      \
             message_count: {n}\n"
        );
        y
    }

    fn err(&self, source: mcap::McapError) -> RecordingError {
        RecordingError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn channel(
        &mut self,
        topic: &str,
        schema: u16,
        type_name: &'static str,
    ) -> Result<u16, RecordingError> {
        if let Some(&id) = self.channels.get(topic) {
            if let Some(t) = self.topics.iter_mut().find(|t| t.0 == topic) {
                t.2 += 1;
            }
            return Ok(id);
        }
        self.topics.push((topic.to_owned(), type_name, 1));
        // rosbag2 stores the QoS of each topic in the channel metadata; an empty list makes
        // `ros2 bag play` use its defaults (reliable, volatile).
        let meta = BTreeMap::from([("offered_qos_profiles".to_owned(), String::new())]);
        let id = self
            .writer
            .add_channel(schema, topic, "cdr", &meta)
            .map_err(|e| self.err(e))?;
        self.channels.insert(topic.to_owned(), id);
        Ok(id)
    }

    fn write(&mut self, channel_id: u16, time_ns: u64, data: &[u8]) -> Result<(), RecordingError> {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: time_ns,
            publish_time: time_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.time_range = Some(match self.time_range {
            None => (time_ns, time_ns),
            Some((a, b)) => (a.min(time_ns), b.max(time_ns)),
        });
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| self.err(e))
    }

    /// Writes a depth `sensor_msgs/msg/Image` (step = width * bpp, little-endian pixels).
    #[allow(clippy::too_many_arguments)]
    pub fn write_depth(
        &mut self,
        topic: &str,
        time_ns: u64,
        stamp_ns: i64,
        frame_id: &str,
        width: u32,
        height: u32,
        depth: &Depth,
    ) -> Result<(), RecordingError> {
        let ch = self.channel(topic, self.image_schema, "sensor_msgs/msg/Image")?;
        let data = msgs::encode_image_cdr(stamp_ns, frame_id, width, height, depth);
        self.write(ch, time_ns, &data)
    }

    /// Writes `nav_msgs/msg/Odometry`.
    pub fn write_odometry(
        &mut self,
        topic: &str,
        time_ns: u64,
        odom: &OdometryMsg,
    ) -> Result<(), RecordingError> {
        let ch = self.channel(topic, self.odom_schema, "nav_msgs/msg/Odometry")?;
        self.write(ch, time_ns, &msgs::encode_odometry_cdr(odom))
    }

    /// Writes `sensor_msgs/msg/CameraInfo`.
    pub fn write_camera_info(
        &mut self,
        topic: &str,
        time_ns: u64,
        info: &CameraInfoMsg,
    ) -> Result<(), RecordingError> {
        let ch = self.channel(topic, self.info_schema, "sensor_msgs/msg/CameraInfo")?;
        self.write(ch, time_ns, &msgs::encode_camera_info_cdr(info))
    }

    /// Path of the MCAP file being written.
    pub fn mcap_path(&self) -> &Path {
        &self.path
    }

    /// Writes the summary and footer, flushes the file, and for a bag directory writes
    /// `metadata.yaml`.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        self.writer.finish().map_err(|e| self.err(e))?;
        if let Some(dir) = &self.bag_dir {
            let p = dir.join("metadata.yaml");
            std::fs::write(&p, self.metadata_yaml())
                .map_err(|source| RecordingError::Io { path: p, source })?;
        }
        let path = self.path.clone();
        self.writer
            .into_inner()
            .into_inner()
            .map_err(|e| RecordingError::Io {
                path,
                source: e.into_error(),
            })?
            .sync_all()
            .map_err(|source| RecordingError::Io {
                path: self.path.clone(),
                source,
            })
    }
}

#[cfg(test)]
mod tests {
    use super::super::cdr::CdrReader;
    use super::super::msgs::{decode_camera_info, decode_image, decode_odometry, ImageMsg};
    use super::super::wire::WireReader;
    use super::*;

    /// The writer's CDR is byte-identical to what rosbags (an independent serializer) wrote
    /// into the committed fixture, for every message it can express (unpadded LE images,
    /// zero covariances, no binning/ROI).
    #[test]
    fn cdr_writer_matches_rosbags_bytes() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/data/ros2_plain/ros2_plain.mcap"
        );
        let bytes = std::fs::read(path).unwrap();
        let mut checked = [0usize; 3];
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().unwrap().name.clone();
            let mut r = CdrReader::new(&m.data).unwrap();
            let again = match schema.as_str() {
                "sensor_msgs/msg/Image" => match decode_image(&mut r).unwrap() {
                    ImageMsg::Depth {
                        header,
                        width,
                        height,
                        depth,
                    } => {
                        // Frame 1 has padded rows and frame 2 is big-endian: the writer
                        // emits neither.
                        let mut raw = CdrReader::new(&m.data).unwrap();
                        raw.header().unwrap();
                        let (_, w) = (raw.u32().unwrap(), raw.u32().unwrap());
                        raw.string().unwrap();
                        let big = raw.u8().unwrap();
                        let step = raw.u32().unwrap() as usize;
                        let bpp = if depth.encoding() == "16UC1" { 2 } else { 4 };
                        let plain = big == 0 && step == w as usize * bpp;
                        if !plain {
                            continue;
                        }
                        checked[0] += 1;
                        msgs::encode_image_cdr(
                            header.stamp_ns,
                            &header.frame_id,
                            width,
                            height,
                            &depth,
                        )
                    }
                    ImageMsg::NotDepth { .. } => continue,
                },
                "nav_msgs/msg/Odometry" => {
                    checked[1] += 1;
                    msgs::encode_odometry_cdr(&decode_odometry(&mut r).unwrap())
                }
                "sensor_msgs/msg/CameraInfo" => {
                    checked[2] += 1;
                    msgs::encode_camera_info_cdr(&decode_camera_info(&mut r).unwrap())
                }
                other => panic!("unexpected schema {other}"),
            };
            assert_eq!(again, m.data.as_ref(), "{schema} at {}", m.log_time);
        }
        assert!(
            checked[0] >= 2 && checked[1] == 3 && checked[2] == 3,
            "{checked:?}"
        );
    }
}
