//! MAVLink 2 message signing: who may change the planner's state and goal.
//!
//! A signed frame carries 13 bytes after its checksum: the link id (1), a timestamp (6, little
//! endian, in units of 10 µs since 2015-01-01 00:00:00 UTC) and a signature (6): the first 48
//! bits of
//!
//! ```text
//! SHA-256(secret_key[32] || 0xFD || header[9] || payload || checksum[2] || link_id || timestamp[6])
//! ```
//!
//! with the incompatibility flag `0x01` set in the header (so the checksum covers it). A frame is
//! authentic when its signature matches the shared secret key; it is fresh when its timestamp is
//! above the last one accepted from the same stream (link id, system id, component id), or, for
//! a stream not seen before, no more than one minute older than the newest timestamp this side
//! knows. That newest timestamp ([`SigningState::timestamp`]) moves forward with every
//! authentic frame, with every frame signed here and with the local clock from
//! [`Signing::initial_timestamp`].
//!
//! The key lives in the configuration; its `Debug` prints no key bytes. Verification is on the
//! `sha2` crate (`no_std`, no allocation).
use sha2::{Digest, Sha256};

/// Bytes after the checksum of a signed frame.
pub const SIGNATURE_BLOCK: usize = 13;
/// A stream not seen before may be this much older than the newest timestamp (10 µs units):
/// one minute.
pub const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// Streams remembered for replay protection; the least recently heard is forgotten first.
pub const STREAMS: usize = 8;
/// 2^48: signing timestamps are 48 bits.
const TIMESTAMP_LIMIT: u64 = 1 << 48;

/// The 32-byte secret key shared by the planner, the autopilot and the ground station.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct SecretKey(pub [u8; 32]);

impl core::fmt::Debug for SecretKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("SecretKey(..)")
    }
}

/// Signing of the planner's link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Signing {
    /// The shared secret.
    pub key: SecretKey,
    /// Link id written into this side's signatures (one per physical link of the planner).
    pub link_id: u8,
    /// The signing clock at local time 0 (10 µs units since 2015-01-01 UTC), from an RTC, a
    /// GPS time, or the last timestamp used, persisted; 0 when none is known (the clock then
    /// starts from the first authentic frame's timestamp).
    pub initial_timestamp: u64,
}

/// Why a frame failed the signature checks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SignatureError {
    /// Signing is on and the frame is not signed.
    Unsigned,
    /// The signature does not match the key.
    BadSignature,
    /// The timestamp is not above its stream's last one, or a new stream's is too old.
    Replayed,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Stream {
    link_id: u8,
    system: u8,
    component: u8,
    timestamp: u64,
    /// Order of last use, for forgetting the least recently heard stream.
    heard: u32,
}

/// Replay protection and the signing clock.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SigningState {
    /// Newest timestamp known (10 µs units since 2015-01-01 UTC).
    pub timestamp: u64,
    streams: [Option<Stream>; STREAMS],
    heard: u32,
}

impl SigningState {
    /// No stream heard yet.
    pub const fn new() -> Self {
        SigningState {
            timestamp: 0,
            streams: [None; STREAMS],
            heard: 0,
        }
    }

    fn clock(&mut self, signing: &Signing, now_us: u64) {
        let local = signing.initial_timestamp.saturating_add(now_us / 10);
        self.timestamp = self.timestamp.max(local);
    }

    /// Checks the signed frame `frame` (header to signature, nothing after) received at
    /// `now_us` (local clock) and, if it is authentic and fresh, remembers its timestamp.
    pub fn verify(
        &mut self,
        signing: &Signing,
        frame: &[u8],
        now_us: u64,
    ) -> Result<(), SignatureError> {
        let n = frame.len();
        let (Some(signed), Some(block)) = (
            frame.get(..n.saturating_sub(6)),
            n.checked_sub(SIGNATURE_BLOCK).and_then(|s| frame.get(s..)),
        ) else {
            return Err(SignatureError::BadSignature);
        };
        let (link_id, ts, sig) = match block {
            [l, t @ .., s0, s1, s2, s3, s4, s5] => (*l, t, [*s0, *s1, *s2, *s3, *s4, *s5]),
            _ => return Err(SignatureError::BadSignature),
        };
        let mut t8 = [0u8; 8];
        if let Some(dst) = t8.get_mut(..6) {
            dst.copy_from_slice(ts);
        }
        let timestamp = u64::from_le_bytes(t8);
        if signature(&signing.key, signed) != sig {
            return Err(SignatureError::BadSignature);
        }
        let (system, component) = (
            frame.get(5).copied().unwrap_or(0),
            frame.get(6).copied().unwrap_or(0),
        );
        self.clock(signing, now_us);
        let known = self
            .streams
            .iter_mut()
            .flatten()
            .find(|s| (s.link_id, s.system, s.component) == (link_id, system, component));
        self.heard = self.heard.wrapping_add(1);
        match known {
            Some(s) if timestamp <= s.timestamp => return Err(SignatureError::Replayed),
            Some(s) => {
                s.timestamp = timestamp;
                s.heard = self.heard;
            }
            None => {
                if timestamp.saturating_add(NEW_STREAM_WINDOW) < self.timestamp {
                    return Err(SignatureError::Replayed);
                }
                let stream = Stream {
                    link_id,
                    system,
                    component,
                    timestamp,
                    heard: self.heard,
                };
                let heard = self.heard;
                // A free slot, else the one heard least recently (the largest age).
                if let Some(slot) = self.streams.iter_mut().min_by_key(|s| match s {
                    None => (0, 0),
                    Some(s) => (1, u32::MAX - heard.wrapping_sub(s.heard)),
                }) {
                    *slot = Some(stream);
                }
            }
        }
        self.timestamp = self.timestamp.max(timestamp);
        Ok(())
    }

    /// Signs the unsigned MAVLink 2 frame in `buf[..n]` (header to checksum) of a message with
    /// CRC extra `extra_crc`, sent at `now_us`: sets the signed flag, computes the checksum
    /// again over it, and appends the signature block ([`SigningState::sign`]). The new
    /// length, or `None` when `buf` has no room or the frame is shorter than a header.
    pub fn sign_frame(
        &mut self,
        signing: &Signing,
        buf: &mut [u8],
        n: usize,
        extra_crc: u8,
        now_us: u64,
    ) -> Option<usize> {
        const X25: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_MCRF4XX);
        let crc_at = n.checked_sub(2).filter(|&c| c >= 10)?;
        *buf.get_mut(2)? |= 0x01;
        let mut crc = X25.digest();
        crc.update(buf.get(1..crc_at)?);
        crc.update(&[extra_crc]);
        buf.get_mut(crc_at..n)?
            .copy_from_slice(&crc.finalize().to_le_bytes());
        self.sign(signing, buf, n, now_us)
    }

    /// Signs the frame in `buf[..n]` (header to checksum, with the signed flag already set and
    /// the checksum over it) sent at `now_us`: writes the 13-byte block after it and returns
    /// the new length, or `None` when `buf` has no room for it.
    pub fn sign(
        &mut self,
        signing: &Signing,
        buf: &mut [u8],
        n: usize,
        now_us: u64,
    ) -> Option<usize> {
        self.clock(signing, now_us);
        let timestamp = self.timestamp % TIMESTAMP_LIMIT;
        self.timestamp = self.timestamp.saturating_add(1);
        let end = n.checked_add(SIGNATURE_BLOCK)?;
        let frame = buf.get_mut(..end)?;
        let t = timestamp.to_le_bytes();
        let (head, block) = frame.split_at_mut(n);
        let (id_ts, sig) = block.split_at_mut(7);
        let (id, ts) = id_ts.split_first_mut()?;
        *id = signing.link_id;
        ts.copy_from_slice(t.get(..6)?);
        let mut signed = Sha256::new();
        signed.update(signing.key.0);
        signed.update(&*head);
        signed.update([*id]);
        signed.update(&*ts);
        sig.copy_from_slice(signed.finalize().get(..6)?);
        Some(end)
    }
}

impl Default for SigningState {
    fn default() -> Self {
        SigningState::new()
    }
}

/// The 48-bit signature of `signed` (the frame from its start marker to its timestamp).
fn signature(key: &SecretKey, signed: &[u8]) -> [u8; 6] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(signed);
    let d = h.finalize();
    let mut s = [0u8; 6];
    if let Some(src) = d.get(..6) {
        s.copy_from_slice(src);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `sha256(b"yopo")`, the key of the pymavlink frame below.
    const KEY_HEX: &str = "edcbcc075f50ee7b0d03adb63a1ad3e42545414d6d8735c7027d9d234f754f87";
    /// A quadrotor's HEARTBEAT signed by pymavlink 2.4 (system 1, component 1, sequence 0,
    /// link id 3, timestamp 0x0102_0304_0506).
    const PYMAVLINK_FRAME_HEX: &str =
        "fd09010000010100000000000000020c000403514503060504030201a34809e482e9";

    fn hex<const N: usize>(h: &str) -> [u8; N] {
        let mut k = [0u8; N];
        for (i, b) in k.iter_mut().enumerate() {
            *b = u8::from_str_radix(&h[2 * i..2 * i + 2], 16).unwrap();
        }
        k
    }

    fn key() -> SecretKey {
        SecretKey(hex(KEY_HEX))
    }

    #[test]
    fn pymavlink_signatures_verify_and_match_ours() {
        let frame: [u8; 34] = hex(PYMAVLINK_FRAME_HEX);
        let s = signing();
        let mut rx = SigningState::new();
        assert_eq!(rx.verify(&s, &frame, 0), Ok(()));
        assert_eq!(rx.timestamp, 0x0102_0304_0506);
        // Signing its first 21 bytes here at the same timestamp gives pymavlink's bytes.
        let mut tx = SigningState::new();
        tx.timestamp = 0x0102_0304_0506;
        let mut buf = [0u8; 34];
        buf[..21].copy_from_slice(&frame[..21]);
        assert_eq!(tx.sign(&s, &mut buf, 21, 0), Some(34));
        assert_eq!(buf, frame);
    }

    fn signing() -> Signing {
        Signing {
            key: key(),
            link_id: 3,
            initial_timestamp: 0,
        }
    }

    /// An unsigned-looking frame body: header (signed flag set), 9-byte payload, checksum.
    fn body() -> [u8; 21] {
        let mut f = [0u8; 21];
        f[0] = 0xFD;
        f[1] = 9;
        f[2] = 0x01;
        f[5] = 1;
        f[6] = 1;
        f
    }

    #[test]
    fn a_frame_signed_here_verifies_once() {
        let s = signing();
        let mut tx = SigningState::new();
        let mut buf = [0u8; 64];
        buf[..21].copy_from_slice(&body());
        let n = tx.sign(&s, &mut buf, 21, 1_000).unwrap();
        assert_eq!(n, 34);
        // Timestamp from the local clock: 1 000 µs is 100 units.
        assert_eq!(&buf[22..28], &100u64.to_le_bytes()[..6]);
        let mut rx = SigningState::new();
        assert_eq!(rx.verify(&s, &buf[..n], 0), Ok(()));
        assert_eq!(rx.timestamp, 100);
        // The same frame again is a replay.
        assert_eq!(rx.verify(&s, &buf[..n], 0), Err(SignatureError::Replayed));
        // The next one signed is newer.
        let m = tx.sign(&s, &mut buf, 21, 1_000).unwrap();
        assert_eq!(rx.verify(&s, &buf[..m], 0), Ok(()));
        // Any flipped bit fails the signature.
        for bit in 0..(m * 8) {
            let mut g = buf;
            g[bit / 8] ^= 1 << (bit % 8);
            let mut fresh = SigningState::new();
            assert_eq!(
                fresh.verify(&s, &g[..m], 0),
                Err(SignatureError::BadSignature),
                "bit {bit}"
            );
        }
        // Another key.
        let mut other = s;
        other.key.0[0] ^= 1;
        let mut fresh = SigningState::new();
        let k = tx.sign(&s, &mut buf, 21, 1_000).unwrap();
        assert_eq!(
            fresh.verify(&other, &buf[..k], 0),
            Err(SignatureError::BadSignature)
        );
    }

    #[test]
    fn new_streams_may_be_a_minute_old_and_no_more() {
        let s = signing();
        let mut tx = SigningState::new();
        let mut rx = SigningState::new();
        // The receiver's clock is at 2 minutes.
        rx.timestamp = 2 * NEW_STREAM_WINDOW;
        let mut buf = [0u8; 64];
        buf[..21].copy_from_slice(&body());
        tx.timestamp = NEW_STREAM_WINDOW - 1;
        let n = tx.sign(&s, &mut buf, 21, 0).unwrap();
        assert_eq!(rx.verify(&s, &buf[..n], 0), Err(SignatureError::Replayed));
        tx.timestamp = NEW_STREAM_WINDOW;
        let n = tx.sign(&s, &mut buf, 21, 0).unwrap();
        assert_eq!(rx.verify(&s, &buf[..n], 0), Ok(()));
        // The stream is known now: anything newer than its last passes.
        let n = tx.sign(&s, &mut buf, 21, 0).unwrap();
        assert_eq!(rx.verify(&s, &buf[..n], 0), Ok(()));
    }

    #[test]
    fn streams_are_told_apart_and_the_least_recent_forgotten() {
        let s = signing();
        let mut rx = SigningState::new();
        let mut tx = SigningState::new();
        let mut buf = [0u8; 64];
        let mut frames = [[0u8; 34]; STREAMS + 1];
        for (c, f) in frames.iter_mut().enumerate() {
            let mut b = body();
            b[6] = c as u8;
            buf[..21].copy_from_slice(&b);
            let n = tx.sign(&s, &mut buf, 21, 0).unwrap();
            f.copy_from_slice(&buf[..n]);
        }
        // Component 0's frame, then every other component's: all accepted, each a new stream.
        for f in &frames {
            assert_eq!(rx.verify(&s, f, 0), Ok(()));
        }
        // Component 0 was heard least recently and is forgotten: its replay is now a new
        // stream within the minute, so it passes; component 8's replay does not.
        assert_eq!(rx.verify(&s, &frames[0], 0), Ok(()));
        assert_eq!(
            rx.verify(&s, &frames[STREAMS], 0),
            Err(SignatureError::Replayed)
        );
    }

    #[test]
    fn short_frames_are_refused() {
        let mut rx = SigningState::new();
        for n in 0..SIGNATURE_BLOCK + 1 {
            assert_eq!(
                rx.verify(&signing(), &[0u8; 32][..n], 0),
                Err(SignatureError::BadSignature)
            );
        }
        let mut tiny = [0u8; 20];
        assert_eq!(SigningState::new().sign(&signing(), &mut tiny, 10, 0), None);
    }

    #[test]
    fn the_key_is_not_printed() {
        extern crate std;
        let d = std::format!("{:?}", signing());
        assert!(!d.contains("237"), "{d}");
        assert!(d.contains("SecretKey(..)"), "{d}");
    }
}
