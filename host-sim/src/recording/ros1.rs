//! ROS 1 serialization reader: little-endian, **no alignment padding**, strings as a u32
//! byte length then the bytes (no NUL), `Header = {uint32 seq, time stamp, string frame_id}`
//! with `time = {uint32 secs, uint32 nsecs}`.
//!
//! Used for ROS 1 bags ([`super::bag`]) and for ROS 1 data converted to MCAP (channel
//! message encoding `ros1`).

use super::wire::{take_array, take_len_prefixed, DecodeError, Header, WireReader};

/// Reader over one ROS 1-serialized message.
pub struct Ros1Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Ros1Reader<'a> {
    pub fn new(buf: &'a [u8]) -> Self {
        Ros1Reader { buf, pos: 0 }
    }

    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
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

impl<'a> WireReader<'a> for Ros1Reader<'a> {
    fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.bytes::<1>()?[0])
    }

    fn u32(&mut self) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.bytes()?))
    }

    fn i32(&mut self) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.bytes()?))
    }

    fn f64(&mut self) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.bytes()?))
    }

    fn string(&mut self) -> Result<&'a str, DecodeError> {
        let (s, at) = self.len_prefixed()?;
        std::str::from_utf8(s).map_err(|_| DecodeError::Utf8 { offset: at })
    }

    fn byte_seq(&mut self) -> Result<&'a [u8], DecodeError> {
        Ok(self.len_prefixed()?.0)
    }

    fn header(&mut self) -> Result<Header, DecodeError> {
        let _seq = self.u32()?;
        let secs = self.u32()?;
        let nsecs = self.u32()?;
        let frame_id = self.string()?.to_owned();
        Ok(Header {
            stamp_ns: i64::from(secs) * 1_000_000_000 + i64::from(nsecs),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_unpadded_fields() {
        let mut b = Vec::new();
        b.extend_from_slice(&7u32.to_le_bytes()); // seq
        b.extend_from_slice(&3u32.to_le_bytes()); // secs
        b.extend_from_slice(&5u32.to_le_bytes()); // nsecs
        b.extend_from_slice(&3u32.to_le_bytes());
        b.extend_from_slice(b"cam");
        b.push(1); // u8, then an f64 with no padding
        b.extend_from_slice(&0.5f64.to_le_bytes());
        let mut r = Ros1Reader::new(&b);
        let h = r.header().unwrap();
        assert_eq!(h.stamp_ns, 3_000_000_005);
        assert_eq!(h.frame_id, "cam");
        assert_eq!(r.u8().unwrap(), 1);
        assert_eq!(r.f64().unwrap(), 0.5);
        assert_eq!(r.remaining(), 0);
        assert!(matches!(r.u8(), Err(DecodeError::Truncated { .. })));
    }
}
