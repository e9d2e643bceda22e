//! The primitive reads shared by the two ROS wire formats.
//!
//! ROS 2 messages travel as CDR ([`super::cdr`]), ROS 1 messages in the ROS 1 serialization
//! ([`super::ros1`]). The message layouts (`sensor_msgs/Image`, `nav_msgs/Odometry`,
//! `sensor_msgs/CameraInfo`) are the same field sequence in both, so the message decoders in
//! [`super::msgs`] are written once against this trait. The formats differ only in
//! alignment, string terminators, byte order and the `Header` (ROS 1 has a `seq` field and an
//! unsigned `secs`).

use std::fmt;

/// Why a message payload could not be decoded. Offsets count from the start of the payload
/// handed to the reader (for CDR: including the 4-byte encapsulation header).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DecodeError {
    /// The payload ended before a field: `need` bytes at `offset`, `len` bytes in all.
    Truncated {
        offset: usize,
        need: usize,
        len: usize,
    },
    /// The CDR encapsulation identifier is not plain CDR (`00 00` BE / `00 01` LE).
    /// XCDR2 (`00 06`..`00 0b`) and parameter lists (`00 02`/`00 03`) are not used by
    /// rosbag2 for these types.
    Encapsulation([u8; 2]),
    /// A string is not UTF-8.
    Utf8 { offset: usize },
    /// A sequence or string length that cannot fit in the payload.
    Length { offset: usize, len: u64 },
    /// The message decoded but its content is inconsistent (e.g. `step < width * bpp`).
    Invalid(String),
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Truncated { offset, need, len } => write!(
                f,
                "payload truncated: need {need} bytes at offset {offset}, payload is {len} bytes"
            ),
            DecodeError::Encapsulation(id) => write!(
                f,
                "unsupported CDR encapsulation {:02x} {:02x} (expected 00 00 or 00 01)",
                id[0], id[1]
            ),
            DecodeError::Utf8 { offset } => write!(f, "string at offset {offset} is not UTF-8"),
            DecodeError::Length { offset, len } => {
                write!(f, "length {len} at offset {offset} exceeds the payload")
            }
            DecodeError::Invalid(why) => write!(f, "invalid message: {why}"),
        }
    }
}

impl std::error::Error for DecodeError {}

/// `std_msgs/Header` as both ROS versions carry it (ROS 1 adds `seq`, dropped here).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// Stamp in nanoseconds since the Unix epoch (`sec * 1e9 + nanosec`).
    pub stamp_ns: i64,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

/// Primitive reads of one wire format. All reads are bounds-checked.
pub trait WireReader<'a> {
    fn u8(&mut self) -> Result<u8, DecodeError>;
    fn u32(&mut self) -> Result<u32, DecodeError>;
    fn i32(&mut self) -> Result<i32, DecodeError>;
    fn f64(&mut self) -> Result<f64, DecodeError>;
    /// A `string` field, without a terminator.
    fn string(&mut self) -> Result<&'a str, DecodeError>;
    /// A `uint8[]` field: length prefix then bytes.
    fn byte_seq(&mut self) -> Result<&'a [u8], DecodeError>;
    /// `std_msgs/Header`.
    fn header(&mut self) -> Result<Header, DecodeError>;

    /// A fixed-size `float64[N]` field (no length prefix in either format).
    fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], DecodeError> {
        let mut out = [0.0; N];
        for v in out.iter_mut() {
            *v = self.f64()?;
        }
        Ok(out)
    }

    /// A `float64[]` field: u32 length then elements.
    fn f64_seq(&mut self) -> Result<Vec<f64>, DecodeError> {
        let n = self.u32()?;
        // Each element takes 8 bytes: refuse lengths the payload cannot hold before allocating.
        if u64::from(n) * 8 > self.remaining() as u64 {
            return Err(DecodeError::Length {
                offset: self.offset(),
                len: u64::from(n),
            });
        }
        (0..n).map(|_| self.f64()).collect()
    }

    /// Bytes left in the payload.
    fn remaining(&self) -> usize;
    /// Current offset from the start of the payload.
    fn offset(&self) -> usize;
}

/// Bounds-checked take of `n` bytes at `pos` from `buf`.
pub(crate) fn take(buf: &[u8], pos: usize, n: usize) -> Result<&[u8], DecodeError> {
    pos.checked_add(n)
        .and_then(|end| buf.get(pos..end))
        .ok_or(DecodeError::Truncated {
            offset: pos,
            need: n,
            len: buf.len(),
        })
}

/// The `n` bytes of a length-prefixed field whose `u32` length was read at `at` and whose
/// bytes start at `pos`; a length past the end is reported at the length's offset.
pub(crate) fn take_len_prefixed(
    buf: &[u8],
    at: usize,
    pos: usize,
    n: usize,
) -> Result<&[u8], DecodeError> {
    take(buf, pos, n).map_err(|_| DecodeError::Length {
        offset: at,
        len: n as u64,
    })
}

/// Fixed-size array of the `n` bytes at `pos`.
pub(crate) fn take_array<const N: usize>(buf: &[u8], pos: usize) -> Result<[u8; N], DecodeError> {
    let s = take(buf, pos, N)?;
    let mut a = [0u8; N];
    a.copy_from_slice(s);
    Ok(a)
}
