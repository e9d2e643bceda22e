//! Frames: version, id, postcard payload, CRC-32C, COBS, `0x00`.
//!
//! ```text
//! raw frame:      | version u8 | id u8 | postcard payload (0..=MAX_PAYLOAD) | CRC-32C u32 LE |
//! on the wire:    | COBS(raw frame) (no 0x00 inside)                         | 0x00           |
//! ```
//!
//! The CRC covers version, id and payload. Senders may put a `0x00` in front of a frame too:
//! empty frames are ignored, and a leading delimiter cuts off any garbage the receiver saw
//! before it, so the frame after a glitch is never lost (the transports of this module do).
//!
//! Decoding checks, in this order: size ([`LinkError::Oversize`]), COBS
//! ([`LinkError::Cobs`]), length ([`LinkError::Truncated`]), CRC ([`LinkError::BadCrc`]),
//! version ([`LinkError::BadVersion`]), id ([`LinkError::UnknownMessage`]), payload
//! ([`LinkError::Postcard`], [`LinkError::TrailingBytes`]), canonical form
//! ([`LinkError::NonCanonical`]: the message re-encoded must give the very bytes received, so
//! an accepted frame has exactly one encoding), and field domains ([`LinkError::Invalid`]).
use super::message::{flag_bits, Fault, Heartbeat, Message, MessageId, PlanMsg, StateMsg};
use super::{LinkError, CRC_LEN, HEADER_LEN, MAX_ENCODED_FRAME, MAX_RAW_FRAME, PROTOCOL_VERSION};
use crc::{Crc, CRC_32_ISCSI};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// CRC-32C (Castagnoli): Hamming distance 6 over the frame lengths of this protocol (IEEE
/// CRC-32 has 5 there).
const CRC32C: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

fn serialize<T: Serialize>(m: &T, out: &mut [u8]) -> Result<usize, LinkError> {
    postcard::to_slice(m, out)
        .map(|b| b.len())
        .map_err(|_| LinkError::BufferTooSmall)
}

/// The raw frame (version, id, payload, CRC) of `msg` into `raw`; returns its length.
fn encode_raw(msg: &Message, raw: &mut [u8; MAX_RAW_FRAME]) -> Result<usize, LinkError> {
    let (head, body) = raw.split_at_mut(HEADER_LEN);
    head.copy_from_slice(&[PROTOCOL_VERSION, msg.id() as u8]);
    let n = match msg {
        Message::State(m) => serialize(m, body)?,
        Message::Plan(m) => serialize(m, body)?,
        Message::Heartbeat(m) => serialize(m, body)?,
        Message::Fault(m) => serialize(m, body)?,
    };
    let end = HEADER_LEN + n;
    let crc = CRC32C.checksum(raw.get(..end).ok_or(LinkError::BufferTooSmall)?);
    raw.get_mut(end..end + CRC_LEN)
        .ok_or(LinkError::BufferTooSmall)?
        .copy_from_slice(&crc.to_le_bytes());
    Ok(end + CRC_LEN)
}

/// Encodes `msg` as one wire frame (COBS bytes and the closing `0x00`) into `out`; returns
/// the number of bytes written (at most [`MAX_ENCODED_FRAME`], see
/// [`max_frame_len`](super::max_frame_len) per message).
pub fn encode(msg: &Message, out: &mut [u8]) -> Result<usize, LinkError> {
    let mut raw = [0u8; MAX_RAW_FRAME];
    let n = encode_raw(msg, &mut raw)?;
    let src = raw.get(..n).ok_or(LinkError::BufferTooSmall)?;
    let m = cobs::try_encode(src, out).map_err(|_| LinkError::BufferTooSmall)?;
    *out.get_mut(m).ok_or(LinkError::BufferTooSmall)? = 0;
    Ok(m + 1)
}

fn deserialize<T: DeserializeOwned>(payload: &[u8]) -> Result<T, LinkError> {
    match postcard::take_from_bytes::<T>(payload) {
        Ok((m, [])) => Ok(m),
        Ok((_, _)) => Err(LinkError::TrailingBytes),
        Err(e) => Err(LinkError::Postcard(e)),
    }
}

/// Decodes one frame: its COBS bytes without the closing `0x00` (a received slice between
/// two delimiters). A slice that contains a `0x00` is not one frame ([`LinkError::Cobs`]).
pub fn decode(encoded: &[u8]) -> Result<Message, LinkError> {
    if encoded.len() >= MAX_ENCODED_FRAME {
        return Err(LinkError::Oversize);
    }
    // `cobs::decode` stops at the first delimiter and ignores what follows it; a frame has none.
    if encoded.contains(&0) {
        return Err(LinkError::Cobs);
    }
    let mut raw = [0u8; MAX_RAW_FRAME];
    let n = match cobs::decode(encoded, &mut raw) {
        Ok(n) => n,
        Err(cobs::DecodeError::TargetBufTooSmall) => return Err(LinkError::Oversize),
        Err(cobs::DecodeError::EmptyFrame) => return Err(LinkError::Truncated),
        Err(cobs::DecodeError::InvalidFrame { .. }) => return Err(LinkError::Cobs),
    };
    let raw = raw.get(..n).ok_or(LinkError::Oversize)?;
    if n < HEADER_LEN + CRC_LEN {
        return Err(LinkError::Truncated);
    }
    let (body, crc) = raw.split_at(n - CRC_LEN);
    let mut crc_bytes = [0u8; CRC_LEN];
    crc_bytes.copy_from_slice(crc);
    if CRC32C.checksum(body) != u32::from_le_bytes(crc_bytes) {
        return Err(LinkError::BadCrc);
    }
    let (head, payload) = body.split_at(HEADER_LEN);
    let (&version, &id) = match head {
        [v, i] => (v, i),
        _ => return Err(LinkError::Truncated),
    };
    if version != PROTOCOL_VERSION {
        return Err(LinkError::BadVersion(version));
    }
    let id = MessageId::from_byte(id).ok_or(LinkError::UnknownMessage(id))?;
    let msg = match id {
        MessageId::State => Message::State(deserialize::<StateMsg>(payload)?),
        MessageId::Plan => Message::Plan(deserialize::<PlanMsg>(payload)?),
        MessageId::Heartbeat => Message::Heartbeat(deserialize::<Heartbeat>(payload)?),
        MessageId::Fault => Message::Fault(deserialize::<Fault>(payload)?),
    };
    // One encoding per message: postcard would accept over-long varints.
    let mut again = [0u8; MAX_RAW_FRAME];
    let m = encode_raw(&msg, &mut again).map_err(|_| LinkError::NonCanonical)?;
    if again.get(..m) != Some(raw) {
        return Err(LinkError::NonCanonical);
    }
    if let Message::Plan(p) = &msg {
        if p.flags & flag_bits::RESERVED != 0 || !p.yaw.is_finite() {
            return Err(LinkError::Invalid);
        }
    }
    Ok(msg)
}

/// Streaming frame decoder over a caller-owned buffer.
///
/// Bytes go in one at a time ([`Decoder::push`]) or as slices ([`Decoder::feed`]); each
/// `0x00` closes a frame and yields its message or its typed error. After any error the
/// decoder is ready for the next frame: it resynchronises on the delimiter. A frame longer
/// than the buffer is dropped up to its delimiter and reported once as
/// [`LinkError::Oversize`]. Runs of `0x00` (idle fill, SPI padding) yield nothing.
///
/// A buffer of [`DECODER_BUFFER_LEN`](super::DECODER_BUFFER_LEN) bytes holds every frame of
/// the protocol.
#[derive(Debug)]
pub struct Decoder<'b> {
    buf: &'b mut [u8],
    len: usize,
    discarding: bool,
}

impl<'b> Decoder<'b> {
    /// A decoder collecting frames in `buf`.
    pub fn new(buf: &'b mut [u8]) -> Self {
        Decoder {
            buf,
            len: 0,
            discarding: false,
        }
    }

    /// Bytes of the frame in progress.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Drops the frame in progress.
    pub fn reset(&mut self) {
        self.len = 0;
        self.discarding = false;
    }

    /// One received byte; `Some` when it closed a frame.
    pub fn push(&mut self, byte: u8) -> Option<Result<Message, LinkError>> {
        if byte == 0 {
            let (len, discarding) = (self.len, self.discarding);
            self.reset();
            if discarding {
                return Some(Err(LinkError::Oversize));
            }
            if len == 0 {
                return None;
            }
            return Some(decode(self.buf.get(..len).unwrap_or(&[])));
        }
        if !self.discarding {
            match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                }
                None => self.discarding = true,
            }
        }
        None
    }

    /// Received bytes, up to the first closed frame: returns its result (if any) and the
    /// bytes not consumed yet (feed them again).
    pub fn feed<'a>(&mut self, input: &'a [u8]) -> (Option<Result<Message, LinkError>>, &'a [u8]) {
        for (i, &b) in input.iter().enumerate() {
            if let Some(r) = self.push(b) {
                return (Some(r), input.get(i + 1..).unwrap_or(&[]));
            }
        }
        (None, &[])
    }

    /// Every closed frame in `input`, to `on_message`.
    pub fn feed_all(
        &mut self,
        input: &[u8],
        mut on_message: impl FnMut(Result<Message, LinkError>),
    ) {
        for &b in input {
            if let Some(r) = self.push(b) {
                on_message(r);
            }
        }
    }
}
