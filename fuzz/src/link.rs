//! Target `link`: flight-controller link frames (COBS, CRC-32C, version, id, postcard).
//!
//! The input is used three ways:
//! 1. as the COBS bytes of one frame (without the closing `0x00`): [`decode`];
//! 2. as a byte stream through the streaming [`Decoder`], split at every `0x00`;
//! 3. as a raw frame (version, id, postcard payload) that the harness closes with a correct
//!    CRC-32C and COBS-encodes, so that mutations reach the message parsers.
//!
//! Invariants: an accepted frame re-encodes to exactly the bytes received (one encoding per
//! message); the streaming decoder gives, frame by frame, what one-shot decoding gives; a raw
//! frame with a correct checksum is refused only for its version, id or payload (never for
//! COBS, CRC or length); accepted plans carry no reserved flag bit.
use yopo_core::link::{
    decode, encode, Decoder, LinkError, Message, DECODER_BUFFER_LEN, MAX_ENCODED_FRAME,
    MAX_RAW_FRAME,
};

/// The link checksum: CRC-32C (Castagnoli), little-endian after the payload.
const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// The wire frame (COBS bytes, no closing `0x00`) of a raw frame `version, id, payload`,
/// with its CRC-32C appended.
pub fn frame_raw(raw: &[u8]) -> Vec<u8> {
    let mut v = raw.to_vec();
    v.extend_from_slice(&CRC32C.checksum(raw).to_le_bytes());
    let mut out = vec![0u8; cobs::max_encoding_length(v.len())];
    let n = cobs::encode(&v, &mut out);
    out.truncate(n);
    out
}

/// The wire bytes of `msg` (with the closing `0x00`).
pub fn wire(msg: &Message) -> Vec<u8> {
    let mut out = [0u8; MAX_ENCODED_FRAME];
    let n = encode(msg, &mut out).expect("every message fits a frame");
    out[..n].to_vec()
}

/// Invariants of one accepted frame `cobs` (no closing `0x00`).
fn accepted(cobs: &[u8], msg: &Message) {
    let again = wire(msg);
    assert_eq!(
        &again[..again.len() - 1],
        cobs,
        "an accepted frame re-encodes differently"
    );
    if let Message::Plan(p) = msg {
        assert_eq!(p.flags & yopo_core::link::message::flag_bits::RESERVED, 0);
    }
}

/// Runs the target on `data`.
pub fn check(data: &[u8]) {
    // 1. One frame.
    if let Ok(msg) = decode(data) {
        accepted(data, &msg);
    }

    // 2. The stream, against one-shot decoding of each piece between delimiters.
    let mut buf = [0u8; DECODER_BUFFER_LEN];
    let mut dec = Decoder::new(&mut buf);
    let mut streamed = Vec::new();
    for &b in data {
        if let Some(r) = dec.push(b) {
            streamed.push(r);
        }
    }
    let pieces: Vec<&[u8]> = data.split(|&b| b == 0).collect();
    // The last piece has no delimiter yet: still pending in the decoder.
    let closed = &pieces[..pieces.len() - 1];
    let expected: Vec<_> = closed
        .iter()
        .filter(|p| !p.is_empty())
        .map(|p| {
            if p.len() > DECODER_BUFFER_LEN {
                (Err(LinkError::Oversize), *p)
            } else {
                (decode(p), *p)
            }
        })
        .collect();
    assert_eq!(
        streamed.len(),
        expected.len(),
        "frames seen by the stream decoder"
    );
    for (s, (e, piece)) in streamed.iter().zip(&expected) {
        match (s, e) {
            (Ok(a), Ok(b)) => {
                assert_eq!(wire(a), wire(b));
                accepted(piece, a);
            }
            (Err(a), Err(b)) => assert_eq!(a, b),
            _ => panic!("stream {s:?} vs one-shot {e:?}"),
        }
    }

    // 3. A raw frame with a correct checksum.
    if data.len() + 4 <= MAX_RAW_FRAME {
        let framed = frame_raw(data);
        match decode(&framed) {
            Ok(msg) => accepted(&framed, &msg),
            Err(LinkError::Cobs | LinkError::BadCrc | LinkError::Oversize) => {
                panic!("a well-formed raw frame was refused at the framing layer")
            }
            Err(LinkError::Truncated) => assert!(data.len() < 2, "{data:?}"),
            Err(_) => {}
        }
    }
}
