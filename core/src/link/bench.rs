//! The test bench's channel: depth frames and the planner configuration into a firmware image,
//! what each plan cost back out.
//!
//! This is **not** part of the flight-controller protocol. A co-processor on a drone receives
//! its depth frames from its camera interface; a test bench that flies the real firmware image
//! (the simulator driving QEMU) has to hand them over somehow, and this is how: a second byte
//! stream beside the flight-controller link, with frames large enough for a depth image.
//!
//! ```text
//! | 0xB5 0x59 | kind u8 | length u32 LE | payload (length bytes) | CRC-32C u32 LE |
//! ```
//!
//! The CRC covers kind, length and payload. Payloads:
//!
//! | kind | direction | payload |
//! |---|---|---|
//! | [`Kind::Configure`] | bench -> image | postcard [`PlannerConfig`]: start an episode with it (the planner forgets its previous plan) |
//! | [`Kind::Ready`] | image -> bench | postcard [`Ready`]: the planner is (or is not) configured |
//! | [`Kind::Frame`] | bench -> image | postcard [`FrameHeader`], then the frame's bytes: plan it from the state the header names, sent on the flight-controller link just before |
//! | [`Kind::Report`] | image -> bench | postcard [`Report`]: what planning that frame cost, in instructions |
//!
//! A frame is answered on the flight-controller link (a `PlanMsg`, or a `Fault` when the
//! planner refused) and then with a [`Report`] here. [`read_frame`] skips anything before the
//! two magic bytes, so a bench that connects mid-stream resynchronises on the next frame.
use crate::config::PlannerConfig;
use crate::preprocess::{DepthEncoding, DepthFrame};
use crc::{Crc, CRC_32_ISCSI};
use embedded_io::{Read, ReadExactError, Write};
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// The two bytes that open every frame.
pub const MAGIC: [u8; 2] = [0xB5, 0x59];
/// Magic, kind and length (bytes).
pub const HEADER_LEN: usize = 7;
/// CRC-32C bytes.
pub const CRC_LEN: usize = 4;
/// Largest postcard payload of the small messages ([`PlannerConfig`], [`Ready`], [`Report`],
/// [`FrameHeader`]), bytes.
pub const MAX_MESSAGE: usize = 128;

const CRC32C: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// What a frame carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// Bench -> image: a [`PlannerConfig`].
    Configure = 1,
    /// Image -> bench: [`Ready`].
    Ready = 2,
    /// Bench -> image: a [`FrameHeader`] and the frame's bytes.
    Frame = 3,
    /// Image -> bench: [`Report`].
    Report = 4,
}

impl Kind {
    /// The kind of a kind byte.
    pub const fn from_byte(b: u8) -> Option<Kind> {
        match b {
            1 => Some(Kind::Configure),
            2 => Some(Kind::Ready),
            3 => Some(Kind::Frame),
            4 => Some(Kind::Report),
            _ => None,
        }
    }
}

/// The image's answer to [`Kind::Configure`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct Ready {
    /// The configuration validated and the planner is ready to plan.
    pub configured: bool,
    /// The boot self-test passed (a planner whose self-test failed never plans).
    pub self_test_passed: bool,
    /// Arena the planner uses (bytes).
    pub arena_bytes: u32,
    /// Instructions of the boot (model validation and self-test).
    pub boot_instructions: u64,
    /// Length of the model blob in the image's flash (bytes).
    pub model_bytes: u32,
    /// The CRC-32 the blob stores (its bytes 16..20, checked at boot): which model it is.
    pub model_crc: u32,
}

/// A depth frame's geometry and encoding; the frame's bytes follow it in the payload.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct FrameHeader {
    /// The bench's frame number, echoed in the [`Report`].
    pub seq: u32,
    /// `seq` of the state to plan it from: the bench sends that state on the flight-controller
    /// link first, and the image waits for it there.
    pub state_seq: u32,
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// `32FC1` (metres) when set, else `16UC1` (millimetres).
    pub float32: bool,
    /// Pixels are big-endian.
    pub big_endian: bool,
    /// Bytes per row (0: packed).
    pub step: u32,
}

impl FrameHeader {
    /// The header of `frame`, numbered `seq`, to plan from state `state_seq`.
    pub fn of(seq: u32, state_seq: u32, frame: &DepthFrame<'_>) -> FrameHeader {
        FrameHeader {
            seq,
            state_seq,
            width: frame.width,
            height: frame.height,
            float32: frame.encoding == DepthEncoding::Float32M,
            big_endian: frame.big_endian,
            step: u32::try_from(frame.step).unwrap_or(u32::MAX),
        }
    }

    /// The frame of this header over `data`.
    pub fn frame<'a>(&self, data: &'a [u8]) -> DepthFrame<'a> {
        DepthFrame {
            width: self.width,
            height: self.height,
            encoding: if self.float32 {
                DepthEncoding::Float32M
            } else {
                DepthEncoding::Mono16Mm
            },
            step: self.step as usize,
            big_endian: self.big_endian,
            data,
        }
    }
}

/// How planning one frame ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub enum Outcome {
    /// A plan was sent on the flight-controller link.
    #[default]
    Planned,
    /// The state the frame names did not arrive: nothing was planned or sent.
    NoState,
    /// The planner refused (a `PlannerError` fault was sent): the frame.
    RefusedFrame,
    /// The planner refused: the state.
    RefusedState,
    /// The planner refused for another reason (configuration, camera, arena, network).
    Refused,
    /// The planner is not configured, or its boot self-test failed.
    NotReady,
}

/// What planning one frame cost on the image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct Report {
    /// [`FrameHeader::seq`] of the frame.
    pub frame_seq: u32,
    /// `seq` of the `PlanMsg` sent for it.
    pub plan_seq: u32,
    /// `seq` of the state it was planned from.
    pub state_seq: u32,
    /// How it ended.
    pub outcome: Outcome,
    /// Instructions of preprocessing (resampling, quantization, hole filling).
    pub preprocess: u64,
    /// Instructions of the observation map and the network.
    pub backbone: u64,
    /// Instructions of decoding, MINCO, scoring and selection.
    pub decode: u64,
    /// Instructions of the dead-end recovery ([`crate::recovery::Recovery`]: steering the
    /// state, updating its memory, choosing the manoeuvre).
    pub recovery: u64,
    /// Instructions from the frame's last byte received to the plan handed to the link.
    pub total: u64,
}

// Every small message fits `MAX_MESSAGE`.
const _: () = assert!(
    PlannerConfig::POSTCARD_MAX_SIZE <= MAX_MESSAGE
        && Ready::POSTCARD_MAX_SIZE <= MAX_MESSAGE
        && FrameHeader::POSTCARD_MAX_SIZE <= MAX_MESSAGE
        && Report::POSTCARD_MAX_SIZE <= MAX_MESSAGE
);

/// Why a frame could not be read or written.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BenchError<E> {
    /// The stream failed.
    Io(E),
    /// The stream ended.
    Eof,
    /// The frame's length exceeds the caller's buffer (the stream is skipped to the next
    /// magic on the next read).
    Oversize {
        /// Payload length the header states.
        len: u32,
        /// Payload bytes the buffer holds.
        capacity: usize,
    },
    /// The CRC-32C does not match.
    BadCrc,
    /// An unknown kind byte.
    UnknownKind(u8),
    /// The payload is not the message its kind names.
    Payload,
}

impl<E: core::fmt::Display> core::fmt::Display for BenchError<E> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            BenchError::Io(e) => write!(f, "the bench stream failed: {e}"),
            BenchError::Eof => f.write_str("the bench stream ended"),
            BenchError::Oversize { len, capacity } => write!(
                f,
                "bench frame of {len} payload bytes, the buffer holds {capacity}"
            ),
            BenchError::BadCrc => f.write_str("bench frame CRC-32C does not match its bytes"),
            BenchError::UnknownKind(k) => write!(f, "bench frame of unknown kind {k}"),
            BenchError::Payload => {
                f.write_str("bench frame payload is not the message of its kind")
            }
        }
    }
}

impl<E: core::fmt::Debug + core::fmt::Display> core::error::Error for BenchError<E> {}

impl<E> From<ReadExactError<E>> for BenchError<E> {
    fn from(e: ReadExactError<E>) -> Self {
        match e {
            ReadExactError::UnexpectedEof => BenchError::Eof,
            ReadExactError::Other(e) => BenchError::Io(e),
        }
    }
}

/// Writes one frame of `kind` whose payload is the concatenation of `parts`.
pub fn write_frame<W: Write>(w: &mut W, kind: Kind, parts: &[&[u8]]) -> Result<(), W::Error> {
    let len: usize = parts.iter().map(|p| p.len()).sum();
    let [l0, l1, l2, l3] = (len as u32).to_le_bytes();
    let header = [MAGIC[0], MAGIC[1], kind as u8, l0, l1, l2, l3];
    let mut digest = CRC32C.digest();
    digest.update(&[kind as u8, l0, l1, l2, l3]);
    for p in parts {
        digest.update(p);
    }
    w.write_all(&header)?;
    for p in parts {
        w.write_all(p)?;
    }
    w.write_all(&digest.finalize().to_le_bytes())?;
    w.flush()
}

/// Writes a frame of `kind` whose payload is the postcard encoding of `msg`, then `tail`.
pub fn write_message<W: Write, T: Serialize>(
    w: &mut W,
    kind: Kind,
    msg: &T,
    tail: &[u8],
) -> Result<(), W::Error> {
    let mut buf = [0u8; MAX_MESSAGE];
    // Every message of this module fits MAX_MESSAGE (asserted above), so this never fails
    // for them; any other type that does not fit is written as an empty payload, which the
    // receiver refuses as `Payload`.
    let head = postcard::to_slice(msg, &mut buf)
        .map(|b| &*b)
        .unwrap_or(&[]);
    write_frame(w, kind, &[head, tail])
}

/// Reads the next frame into `buf` (skipping anything before its magic): its kind and payload.
pub fn read_frame<'b, R: Read>(
    r: &mut R,
    buf: &'b mut [u8],
) -> Result<(Kind, &'b [u8]), BenchError<R::Error>> {
    // Hunt for the magic: a byte at a time, so a partial magic followed by the real one is found.
    let mut last = 0u8;
    loop {
        let mut b = [0u8; 1];
        r.read_exact(&mut b)?;
        if last == MAGIC[0] && b[0] == MAGIC[1] {
            break;
        }
        last = b[0];
    }
    let mut rest = [0u8; HEADER_LEN - 2];
    r.read_exact(&mut rest)?;
    let len = u32::from_le_bytes([rest[1], rest[2], rest[3], rest[4]]);
    let capacity = buf.len();
    let payload = buf
        .get_mut(..len as usize)
        .ok_or(BenchError::Oversize { len, capacity })?;
    r.read_exact(payload)?;
    let mut crc = [0u8; CRC_LEN];
    r.read_exact(&mut crc)?;
    let mut digest = CRC32C.digest();
    digest.update(&rest);
    digest.update(payload);
    if digest.finalize() != u32::from_le_bytes(crc) {
        return Err(BenchError::BadCrc);
    }
    let kind = Kind::from_byte(rest[0]).ok_or(BenchError::UnknownKind(rest[0]))?;
    Ok((kind, payload))
}

/// The message at the start of `payload` and the bytes after it.
pub fn take_message<'a, T: Deserialize<'a>, E>(
    payload: &'a [u8],
) -> Result<(T, &'a [u8]), BenchError<E>> {
    postcard::take_from_bytes(payload).map_err(|_| BenchError::Payload)
}

/// The message that is the whole of `payload`.
pub fn message<'a, T: Deserialize<'a>, E>(payload: &'a [u8]) -> Result<T, BenchError<E>> {
    match take_message(payload)? {
        (m, []) => Ok(m),
        _ => Err(BenchError::Payload),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::convert::Infallible;

    /// A byte stream over a fixed buffer.
    struct Wire {
        bytes: [u8; 512],
        len: usize,
        pos: usize,
    }

    impl Wire {
        fn new() -> Self {
            Wire {
                bytes: [0; 512],
                len: 0,
                pos: 0,
            }
        }
    }

    impl embedded_io::ErrorType for Wire {
        type Error = Infallible;
    }

    impl Write for Wire {
        fn write(&mut self, buf: &[u8]) -> Result<usize, Infallible> {
            let n = buf.len().min(self.bytes.len() - self.len);
            self.bytes[self.len..self.len + n].copy_from_slice(&buf[..n]);
            self.len += n;
            Ok(n)
        }
        fn flush(&mut self) -> Result<(), Infallible> {
            Ok(())
        }
    }

    impl Read for Wire {
        fn read(&mut self, buf: &mut [u8]) -> Result<usize, Infallible> {
            // One byte per call: the reader must not depend on chunking.
            if self.pos == self.len || buf.is_empty() {
                return Ok(0);
            }
            buf[0] = self.bytes[self.pos];
            self.pos += 1;
            Ok(1)
        }
    }

    #[test]
    fn frames_round_trip_after_garbage_and_a_false_magic() {
        let mut w = Wire::new();
        w.write_all(&[7, 0xB5, 0xB5, 0x00, 0xB5]).unwrap();
        let header = FrameHeader {
            seq: 9,
            state_seq: 3,
            width: 4,
            height: 2,
            float32: false,
            big_endian: true,
            step: 0,
        };
        let pixels = [1u8, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16];
        write_message(&mut w, Kind::Frame, &header, &pixels).unwrap();
        let report = Report {
            frame_seq: 9,
            outcome: Outcome::RefusedFrame,
            total: 1 << 40,
            ..Report::default()
        };
        write_message(&mut w, Kind::Report, &report, &[]).unwrap();

        let mut buf = [0u8; 64];
        let (kind, payload) = read_frame(&mut w, &mut buf).unwrap();
        assert_eq!(kind, Kind::Frame);
        let (h, data): (FrameHeader, _) = take_message::<_, Infallible>(payload).unwrap();
        assert_eq!((h, data), (header, &pixels[..]));
        let frame = h.frame(data);
        assert_eq!(FrameHeader::of(9, 3, &frame), header);

        let (kind, payload) = read_frame(&mut w, &mut buf).unwrap();
        assert_eq!(kind, Kind::Report);
        assert_eq!(message::<Report, Infallible>(payload), Ok(report));
        assert_eq!(read_frame(&mut w, &mut buf), Err(BenchError::Eof));
    }

    #[test]
    fn corrupted_oversized_and_unknown_frames_are_refused() {
        let ready = Ready {
            configured: true,
            self_test_passed: true,
            arena_bytes: 115_336,
            boot_instructions: 56_000_000,
            model_bytes: 601_276,
            model_crc: 0xDEAD_BEEF,
        };
        let mut w = Wire::new();
        write_message(&mut w, Kind::Ready, &ready, &[]).unwrap();
        let n = w.len;
        // Every single bit flip after the magic is caught (CRC, or a length past the end).
        for bit in 16..n * 8 {
            let mut c = Wire::new();
            c.write_all(&w.bytes[..n]).unwrap();
            c.bytes[bit / 8] ^= 1 << (bit % 8);
            let mut buf = [0u8; 64];
            assert!(read_frame(&mut c, &mut buf).is_err(), "bit {bit}");
        }
        let mut small = [0u8; 2];
        let mut c = Wire::new();
        c.write_all(&w.bytes[..n]).unwrap();
        assert!(matches!(
            read_frame(&mut c, &mut small),
            Err(BenchError::Oversize { capacity: 2, .. })
        ));
        let mut c = Wire::new();
        write_frame(&mut c, Kind::Ready, &[&[1, 2]]).unwrap();
        c.bytes[2] = 99;
        // Recompute the CRC over the changed kind.
        let mut d = CRC32C.digest();
        d.update(&c.bytes[2..HEADER_LEN + 2]);
        let crc = d.finalize().to_le_bytes();
        c.bytes[HEADER_LEN + 2..HEADER_LEN + 6].copy_from_slice(&crc);
        let mut buf = [0u8; 64];
        assert_eq!(
            read_frame(&mut c, &mut buf),
            Err(BenchError::UnknownKind(99))
        );
        // A payload that is not the named message, or has bytes after it.
        assert_eq!(message::<Ready, Infallible>(&[2]), Err(BenchError::Payload));
        let mut one = [0u8; MAX_MESSAGE];
        let len = postcard::to_slice(&ready, &mut one).unwrap().len();
        assert_eq!(message::<Ready, Infallible>(&one[..len]), Ok(ready));
        assert_eq!(
            message::<Ready, Infallible>(&one[..len + 1]),
            Err(BenchError::Payload)
        );
    }
}
