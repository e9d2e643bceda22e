//! ROS 1 bag v2.0 reader over the `rosbag` crate.
//!
//! A bag is a sequence of chunks (uncompressed, bz2 or lz4) holding connection and message
//! data records, followed by an index section that repeats every connection. The connection
//! (`topic`, `type` such as `sensor_msgs/Image`) tells how to decode a message; messages use
//! the ROS 1 serialization ([`super::ros1`]). Connections are taken from the index section
//! first and from the chunks as they are met, so a bag whose index was lost still reads up to
//! its first unknown connection.

use std::collections::{HashMap, VecDeque};
use std::path::Path;

use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};

use super::{decode_message, MsgKind, RecordedMessage, RecordingError, Wire};

struct Conn {
    topic: String,
    type_name: String,
}

/// Messages announced by the bag's chunk-info records.
pub(crate) fn message_count(bag: &RosBag) -> Option<u64> {
    let mut n = 0u64;
    let mut seen = false;
    for r in bag.index_records() {
        if let Ok(IndexRecord::ChunkInfo(info)) = r {
            seen = true;
            n += info.entries().map(|e| u64::from(e.count)).sum::<u64>();
        }
    }
    seen.then_some(n)
}

/// Iterator over the messages of a bag, one chunk decoded at a time.
pub(crate) struct BagMessages<'a> {
    path: &'a Path,
    chunks: rosbag::ChunkRecordsIterator<'a>,
    conns: HashMap<u32, Conn>,
    pending: VecDeque<Result<RecordedMessage, RecordingError>>,
    done: bool,
}

impl<'a> BagMessages<'a> {
    pub(crate) fn new(path: &'a Path, bag: &'a RosBag) -> Self {
        let mut conns = HashMap::new();
        for r in bag.index_records() {
            if let Ok(IndexRecord::Connection(c)) = r {
                conns.insert(
                    c.id,
                    Conn {
                        topic: c.topic.to_owned(),
                        type_name: c.tp.to_owned(),
                    },
                );
            }
        }
        BagMessages {
            path,
            chunks: bag.chunk_records(),
            conns,
            pending: VecDeque::new(),
            done: false,
        }
    }

    fn bag_err(&self, source: rosbag::Error) -> RecordingError {
        RecordingError::Bag {
            path: self.path.to_path_buf(),
            source,
        }
    }

    /// Decodes the next chunk into `pending`; false at the end or after a container error.
    fn fill(&mut self) -> bool {
        while !self.done {
            let chunk = match self.chunks.next() {
                None => {
                    self.done = true;
                    return false;
                }
                Some(Err(e)) => {
                    self.done = true;
                    let e = self.bag_err(e);
                    self.pending.push_back(Err(e));
                    return true;
                }
                Some(Ok(ChunkRecord::IndexData(_))) => continue,
                Some(Ok(ChunkRecord::Chunk(chunk))) => chunk,
            };
            for rec in chunk.messages() {
                match rec {
                    Err(e) => {
                        let e = self.bag_err(e);
                        self.pending.push_back(Err(e));
                        break;
                    }
                    Ok(MessageRecord::Connection(c)) => {
                        self.conns.entry(c.id).or_insert_with(|| Conn {
                            topic: c.topic.to_owned(),
                            type_name: c.tp.to_owned(),
                        });
                    }
                    Ok(MessageRecord::MessageData(m)) => {
                        let item = match self.conns.get(&m.conn_id) {
                            None => Ok(RecordedMessage::Skipped {
                                time_ns: m.time,
                                topic: format!("<connection {}>", m.conn_id),
                                what: "unknown connection".into(),
                            }),
                            Some(c) => match MsgKind::from_type_name(&c.type_name) {
                                Some(kind) => decode_message(
                                    kind,
                                    Wire::Ros1,
                                    m.data,
                                    &c.topic,
                                    &c.type_name,
                                    m.time,
                                ),
                                None => Ok(RecordedMessage::Skipped {
                                    time_ns: m.time,
                                    topic: c.topic.clone(),
                                    what: c.type_name.clone(),
                                }),
                            },
                        };
                        self.pending.push_back(item);
                    }
                }
            }
            if !self.pending.is_empty() {
                return true;
            }
        }
        false
    }
}

impl Iterator for BagMessages<'_> {
    type Item = Result<RecordedMessage, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.pending.is_empty() && !self.fill() {
            return None;
        }
        self.pending.pop_front()
    }
}
