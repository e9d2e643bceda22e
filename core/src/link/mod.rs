//! The flight-controller link: versioned messages, frames, transports.
//!
//! The planner co-processor and the flight controller exchange four messages
//! ([`message`]): the vehicle [`StateMsg`] in (100 Hz), the [`PlanMsg`] out (one per depth
//! frame), a [`Heartbeat`] both ways (10 Hz) and [`Fault`] events. Each is a postcard payload in
//! a frame with a version byte, a message id and a CRC-32C, COBS-encoded and closed by `0x00`
//! ([`frame`]):
//!
//! ```text
//! | COBS( version | id | postcard payload | CRC-32C LE ) | 0x00 |
//! ```
//!
//! Every size is known at compile time ([`MAX_PAYLOAD`], [`MAX_RAW_FRAME`],
//! [`MAX_ENCODED_FRAME`], [`max_frame_len`]), so buffers are plain arrays. The streaming
//! [`Decoder`] works in a caller-owned buffer, answers every bad frame with a typed
//! [`LinkError`] and resynchronises on the next delimiter; nothing in this module panics.
//!
//! Transports: [`uart::UartLink`] over any `embedded-io` `Read + Write` byte stream (UART,
//! USB CDC, a TCP socket on the host), and [`spi`] for a flight controller that is SPI master
//! ([`spi::SpiController`] over `embedded-hal` `SpiDevice`) talking to the co-processor as SPI
//! peripheral ([`spi::SpiPeripheral`], raising a data-ready `OutputPin` when it has a frame).
//!
//! Watchdogs ([`watch`]): the planner refuses states that are not finite or whose timestamps go
//! backwards or jump, and raises a timeout (with a braking plan to send) when states stop; the
//! flight controller declares the planner lost when its heartbeats stop.
//!
//! Autopilots as they are (`mavlink`, cargo feature `mavlink`): a MAVLink 2
//! endpoint that reads PX4's or ArduPilot's estimate and streams setpoints sampled from the
//! plan, over the same byte streams.
//!
//! Test benches ([`bench`]): a second byte stream, not part of this protocol, that carries depth
//! frames and the planner's configuration into a firmware image and its instruction counts back.
//!
//! Frames: every vector on the link is in the FLU body frame (x forward, y left, z up; m,
//! m/s, m/s^2) at the state's timestamp; [`convert`] builds a [`StateMsg`] from NED or ENU world
//! estimates and an attitude quaternion.
//!
//! ```
//! use yopo_core::link::{encode, Decoder, Heartbeat, Message, DECODER_BUFFER_LEN, MAX_ENCODED_FRAME};
//!
//! let mut wire = [0u8; MAX_ENCODED_FRAME];
//! let hb = Message::Heartbeat(Heartbeat { seq: 7, ..Heartbeat::default() });
//! let n = encode(&hb, &mut wire).unwrap();
//!
//! let mut buf = [0u8; DECODER_BUFFER_LEN];
//! let mut decoder = Decoder::new(&mut buf);
//! let (got, rest) = decoder.feed(&wire[..n]);
//! assert_eq!(got, Some(Ok(hb)));
//! assert!(rest.is_empty());
//! ```
pub mod bench;
pub mod convert;
pub mod frame;
#[cfg(feature = "mavlink")]
pub mod mavlink;
pub mod message;
pub mod spi;
pub mod uart;
pub mod watch;

pub use frame::{decode, encode, Decoder};
pub use message::{
    Fault, FaultCode, Health, Heartbeat, Message, MessageId, PlanMsg, PoseMsg, Role, StateMsg,
};

/// Protocol version: the first byte of every raw frame. A receiver refuses other versions
/// ([`LinkError::BadVersion`]). Version 2 added [`FaultCode::InferenceOverrun`]; version 3
/// added the plan's guidance ([`PlanMsg::manoeuvre`], [`PlanMsg::yaw`]) and
/// [`FaultCode::NoWayOn`]; version 4 added the state's pose ([`StateMsg::pose`], for the
/// planner's obstacle memory).
pub const PROTOCOL_VERSION: u8 = 4;

/// Version and id bytes.
pub const HEADER_LEN: usize = 2;
/// CRC-32C bytes.
pub const CRC_LEN: usize = 4;

const fn max(a: usize, b: usize) -> usize {
    if a > b {
        a
    } else {
        b
    }
}

/// Largest postcard payload of any message (bytes).
pub const MAX_PAYLOAD: usize = max(
    max(
        MessageId::State.max_payload(),
        MessageId::Plan.max_payload(),
    ),
    max(
        MessageId::Heartbeat.max_payload(),
        MessageId::Fault.max_payload(),
    ),
);

/// Largest raw frame: header, payload, CRC (bytes).
pub const MAX_RAW_FRAME: usize = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;

/// Largest frame on the wire: COBS of the raw frame plus the closing `0x00` (bytes).
pub const MAX_ENCODED_FRAME: usize = max_encoded(MAX_RAW_FRAME);

/// Decoder buffer that holds every frame (the COBS bytes without the delimiter).
pub const DECODER_BUFFER_LEN: usize = MAX_ENCODED_FRAME - 1;

const fn max_encoded(raw: usize) -> usize {
    cobs::max_encoding_length(raw) + 1
}

/// Largest wire frame of one message (bytes, closing `0x00` included).
pub const fn max_frame_len(id: MessageId) -> usize {
    max_encoded(HEADER_LEN + id.max_payload() + CRC_LEN)
}

// A raw frame fits one COBS block: one overhead byte, and COBS is a bijection there.
const _: () = assert!(MAX_RAW_FRAME < 254);

/// Why a frame was refused (or could not be encoded).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LinkError {
    /// The frame (or the decoder's buffer) is longer than any frame of the protocol.
    Oversize,
    /// The COBS encoding is broken (a block runs past the end of the frame).
    Cobs,
    /// The frame is shorter than its header and CRC.
    Truncated,
    /// The CRC-32C does not match.
    BadCrc,
    /// A well-formed frame of another protocol version (the version byte).
    BadVersion(u8),
    /// A well-formed frame of an unknown message id.
    UnknownMessage(u8),
    /// The payload does not decode as the message of its id.
    Postcard(postcard::Error),
    /// The payload has bytes after the message.
    TrailingBytes,
    /// The payload decodes but is not the message's one encoding (for example an over-long
    /// varint).
    NonCanonical,
    /// A field is outside its domain (reserved plan-flag bits set, a non-finite plan yaw).
    Invalid,
    /// Encoding: the output buffer is too small.
    BufferTooSmall,
}

impl core::fmt::Display for LinkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LinkError::Oversize => write!(
                f,
                "frame is longer than any frame of the protocol (at most {MAX_ENCODED_FRAME} \
                 bytes with its delimiter) or than the decoder's buffer"
            ),
            LinkError::Cobs => {
                f.write_str("frame has a broken COBS encoding (a block runs past its end)")
            }
            LinkError::Truncated => write!(
                f,
                "frame is shorter than its {HEADER_LEN}-byte header and {CRC_LEN}-byte CRC"
            ),
            LinkError::BadCrc => f.write_str("frame CRC-32C does not match its bytes"),
            LinkError::BadVersion(v) => write!(
                f,
                "frame of protocol version {v}, this end speaks version {PROTOCOL_VERSION}"
            ),
            LinkError::UnknownMessage(id) => write!(f, "frame has unknown message id {id:#04x}"),
            LinkError::Postcard(e) => {
                write!(f, "payload does not decode as the message of its id: {e}")
            }
            LinkError::TrailingBytes => f.write_str("payload has bytes after the message"),
            LinkError::NonCanonical => f.write_str(
                "payload is not the message's canonical encoding (for example an over-long \
                 varint)",
            ),
            LinkError::Invalid => {
                f.write_str("a message field is outside its domain (reserved plan-flag bits set)")
            }
            LinkError::BufferTooSmall => {
                f.write_str("the output buffer is too small for the encoded frame")
            }
        }
    }
}

impl core::error::Error for LinkError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            LinkError::Postcard(e) => Some(e),
            _ => None,
        }
    }
}

/// Accepted and rejected frame counts of one receiver (for [`Heartbeat`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames accepted (wrapping).
    pub rx_frames: u32,
    /// Frames rejected (wrapping).
    pub rx_errors: u32,
}

impl LinkStats {
    /// Counts one decoder result.
    pub fn count(&mut self, r: &Result<Message, LinkError>) {
        match r {
            Ok(_) => self.rx_frames = self.rx_frames.wrapping_add(1),
            Err(_) => self.rx_errors = self.rx_errors.wrapping_add(1),
        }
    }
}

#[cfg(test)]
mod tests;
