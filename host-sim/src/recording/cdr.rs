//! CDR (OMG XCDR1, "plain CDR") as ROS 2 serializes messages: reader and little-endian writer.
//!
//! A payload starts with a 4-byte encapsulation header: `00 01 00 00` (CDR_LE) or
//! `00 00 00 00` (CDR_BE; then every integer and float is big-endian). After it, each
//! primitive is aligned to its own size (f64 to 8) **relative to the first byte after the
//! header**, never relative to the file or the record. Strings are a u32 length that counts the
//! terminating NUL, the bytes, then the NUL. Sequences are a u32 element count then the
//! elements; fixed arrays (`float64[9]`) have no count.
//!
//! Hand-written rather than serde-based: it is slice-only and borrows strings and `uint8[]`
//! data straight from the payload, which is what a depth-image reader wants (no copy of a
//! 600 KB frame just to look at it).

use super::wire::{take, take_array, take_len_prefixed, DecodeError, Header, WireReader};

/// Reader over one CDR payload (encapsulation header included).
pub struct CdrReader<'a> {
    buf: &'a [u8],
    /// Absolute offset in `buf`.
    pos: usize,
    big_endian: bool,
}

/// Bytes of the encapsulation header; alignment is relative to the end of it.
const ENCAP: usize = 4;

impl<'a> CdrReader<'a> {
    /// Parses the encapsulation header.
    pub fn new(buf: &'a [u8]) -> Result<Self, DecodeError> {
        let id: [u8; 2] = take_array(buf, 0)?;
        let big_endian = match id {
            [0, 0] => true,
            [0, 1] => false,
            other => return Err(DecodeError::Encapsulation(other)),
        };
        // Bytes 2..4 are options (unused by ROS 2); require that they are present.
        take(buf, 2, 2)?;
        Ok(CdrReader {
            buf,
            pos: ENCAP,
            big_endian,
        })
    }

    /// Whether the payload is big-endian (`00 00` encapsulation).
    pub fn is_big_endian(&self) -> bool {
        self.big_endian
    }

    fn align(&mut self, n: usize) -> Result<(), DecodeError> {
        let rel = self.pos - ENCAP;
        let pad = (n - rel % n) % n;
        take(self.buf, self.pos, pad)?;
        self.pos += pad;
        Ok(())
    }

    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        self.align(N)?;
        let a = take_array::<N>(self.buf, self.pos)?;
        self.pos += N;
        Ok(a)
    }

    fn len_prefixed(&mut self) -> Result<(&'a [u8], usize), DecodeError> {
        let at = self.pos;
        let n = self.u32()? as usize;
        let s = take_len_prefixed(self.buf, at, self.pos, n)?;
        self.pos += n;
        Ok((s, at))
    }
}

impl<'a> WireReader<'a> for CdrReader<'a> {
    fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.bytes::<1>()?[0])
    }

    fn u32(&mut self) -> Result<u32, DecodeError> {
        let b = self.bytes::<4>()?;
        Ok(if self.big_endian {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }

    fn i32(&mut self) -> Result<i32, DecodeError> {
        let b = self.bytes::<4>()?;
        Ok(if self.big_endian {
            i32::from_be_bytes(b)
        } else {
            i32::from_le_bytes(b)
        })
    }

    fn f64(&mut self) -> Result<f64, DecodeError> {
        let b = self.bytes::<8>()?;
        Ok(if self.big_endian {
            f64::from_be_bytes(b)
        } else {
            f64::from_le_bytes(b)
        })
    }

    fn string(&mut self) -> Result<&'a str, DecodeError> {
        let (s, at) = self.len_prefixed()?;
        // The length counts the NUL; tolerate writers that emit 0 for an empty string.
        let s = s.strip_suffix(&[0]).unwrap_or(s);
        std::str::from_utf8(s).map_err(|_| DecodeError::Utf8 { offset: at })
    }

    fn byte_seq(&mut self) -> Result<&'a [u8], DecodeError> {
        Ok(self.len_prefixed()?.0)
    }

    fn header(&mut self) -> Result<Header, DecodeError> {
        let sec = self.i32()?;
        let nanosec = self.u32()?;
        let frame_id = self.string()?.to_owned();
        Ok(Header {
            stamp_ns: i64::from(sec) * 1_000_000_000 + i64::from(nanosec),
            frame_id,
        })
    }

    fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.pos)
    }

    fn offset(&self) -> usize {
        self.pos
    }
}

/// Little-endian CDR writer (encapsulation `00 01 00 00`), the byte layout rosbag2 records.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// Starts a payload with the CDR_LE encapsulation header.
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// As [`CdrWriter::new`], reserving `cap` bytes.
    pub fn with_capacity(cap: usize) -> Self {
        let mut buf = Vec::with_capacity(cap + ENCAP);
        buf.extend_from_slice(&[0, 1, 0, 0]);
        CdrWriter { buf }
    }

    fn align(&mut self, n: usize) {
        let rel = self.buf.len() - ENCAP;
        let pad = (n - rel % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a fixed array (no count).
    pub fn f64_array(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }

    /// Writes a `float64[]` sequence (count then elements).
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.u32(len_u32(v.len()));
        self.f64_array(v);
    }

    /// Writes a string: length including NUL, bytes, NUL.
    pub fn string(&mut self, s: &str) {
        self.u32(len_u32(s.len() + 1));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// Writes a `uint8[]` sequence.
    pub fn byte_seq(&mut self, b: &[u8]) {
        self.u32(len_u32(b.len()));
        self.buf.extend_from_slice(b);
    }

    /// Writes `std_msgs/Header` (`builtin_interfaces/Time` then `frame_id`).
    pub fn header(&mut self, stamp_ns: i64, frame_id: &str) {
        let sec = stamp_ns.div_euclid(1_000_000_000);
        let nanosec = stamp_ns.rem_euclid(1_000_000_000);
        self.i32(i32::try_from(sec).unwrap_or(if sec < 0 { i32::MIN } else { i32::MAX }));
        self.u32(nanosec as u32);
        self.string(frame_id);
    }

    /// The finished payload.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Lengths on the wire are u32; the writer is only given in-memory messages far below 4 GiB.
fn len_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hand-checked example of `recordings.md` (5x4 16UC1 Image, LE).
    fn example_image() -> Vec<u8> {
        let mut b = vec![0, 1, 0, 0];
        b.extend_from_slice(&12i32.to_le_bytes());
        b.extend_from_slice(&0x149a_a435u32.to_le_bytes());
        let frame = b"camera_depth_optical_frame\0";
        b.extend_from_slice(&(frame.len() as u32).to_le_bytes());
        b.extend_from_slice(frame);
        b.push(0); // pad to 4 (payload offset 39 -> 40)
        b.extend_from_slice(&4u32.to_le_bytes());
        b.extend_from_slice(&5u32.to_le_bytes());
        b.extend_from_slice(&6u32.to_le_bytes());
        b.extend_from_slice(b"16UC1\0");
        b.push(0); // is_bigendian
        b.push(0); // pad
        b.extend_from_slice(&10u32.to_le_bytes());
        b.extend_from_slice(&40u32.to_le_bytes());
        for i in 0..20u16 {
            b.extend_from_slice(&(500 + 100 * i).to_le_bytes());
        }
        b
    }

    #[test]
    fn reads_documented_image_layout() {
        let b = example_image();
        let mut r = CdrReader::new(&b).unwrap();
        let h = r.header().unwrap();
        assert_eq!(h.frame_id, "camera_depth_optical_frame");
        assert_eq!(h.stamp_ns, 12 * 1_000_000_000 + 0x149a_a435);
        assert_eq!((r.u32().unwrap(), r.u32().unwrap()), (4, 5));
        assert_eq!(r.string().unwrap(), "16UC1");
        assert_eq!(r.u8().unwrap(), 0);
        assert_eq!(r.u32().unwrap(), 10);
        let data = r.byte_seq().unwrap();
        assert_eq!(&data[..4], &[0xf4, 0x01, 0x58, 0x02]);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn writer_reproduces_documented_layout() {
        let mut w = CdrWriter::new();
        w.header(
            12 * 1_000_000_000 + 0x149a_a435,
            "camera_depth_optical_frame",
        );
        w.u32(4);
        w.u32(5);
        w.string("16UC1");
        w.u8(0);
        w.u32(10);
        let data: Vec<u8> = (0..20u16)
            .flat_map(|i| (500 + 100 * i).to_le_bytes())
            .collect();
        w.byte_seq(&data);
        assert_eq!(w.finish(), example_image());
    }

    #[test]
    fn f64_aligns_to_8_relative_to_payload() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(1.5);
        let b = w.finish();
        // 4 header + 1 + 7 pad + 8.
        assert_eq!(b.len(), 20);
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.5);
    }

    #[test]
    fn big_endian_encapsulation() {
        let mut b = vec![0, 0, 0, 0];
        b.extend_from_slice(&0x0102_0304u32.to_be_bytes());
        b.extend_from_slice(&[0; 4]);
        b.extend_from_slice(&(-2.25f64).to_be_bytes());
        let mut r = CdrReader::new(&b).unwrap();
        assert!(r.is_big_endian());
        assert_eq!(r.u32().unwrap(), 0x0102_0304);
        assert_eq!(r.f64().unwrap(), -2.25);
    }

    #[test]
    fn typed_errors_never_panic() {
        assert_eq!(
            CdrReader::new(&[0, 7, 0, 0]).err(),
            Some(DecodeError::Encapsulation([0, 7]))
        );
        assert!(matches!(
            CdrReader::new(&[0]).err(),
            Some(DecodeError::Truncated { .. })
        ));
        // A string whose length runs past the end.
        let mut b = vec![0, 1, 0, 0];
        b.extend_from_slice(&1000u32.to_le_bytes());
        let mut r = CdrReader::new(&b).unwrap();
        assert!(matches!(r.string(), Err(DecodeError::Length { .. })));
        // A sequence count too large for the payload is refused before allocating.
        let mut r = CdrReader::new(&b).unwrap();
        assert!(matches!(r.f64_seq(), Err(DecodeError::Length { .. })));
        // Every truncation of a valid payload is an error, not a panic.
        let full = example_image();
        for n in 0..full.len() {
            let part = &full[..n];
            let res = CdrReader::new(part).and_then(|mut r| {
                r.header()?;
                r.u32()?;
                r.u32()?;
                r.string()?;
                r.u8()?;
                r.u32()?;
                r.byte_seq().map(|_| ())
            });
            assert!(res.is_err(), "prefix {n} decoded");
        }
    }
}
