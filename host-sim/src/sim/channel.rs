//! A serial line with a seeded fault model: what a UART between the flight controller and the
//! co-processor does to the bytes of the link ([`super::soak`]).
//!
//! One [`Channel`] is one direction. Bytes leave the sender at the baud rate (8N1: 10 bits per
//! byte, [`Channel::send`] queues them behind what is still on the wire) and arrive
//! `delay_us` after their last bit. On the way, each byte independently
//!
//! * is dropped (`drop`), or duplicated (`duplicate`);
//! * has each of its bits flipped with probability `ber` (bit error rate);
//!
//! and, per byte sent, a **burst** starts with probability `burst_rate`: the next
//! `burst_bytes` bytes on the line are replaced by random bytes (a noise burst, a connector
//! glitch). A **truncation** (`truncate`, per frame) cuts a frame at a random byte and drops the
//! rest, as a sender reset mid-frame does. A **stall** (`stall_rate` per second) holds the line
//! for `stall_us`: nothing is delivered, bytes queue up behind it.
//!
//! Everything is drawn from one ChaCha8 stream per channel, so a soak is reproducible from its
//! seed. The channel counts what it did ([`ChannelStats`]) and logs when each burst ended, for
//! the recovery times.
use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What the line does to the bytes (probabilities per byte unless stated).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FaultModel {
    /// Line rate (bit/s, 8N1).
    pub baud: u32,
    /// Latency after the last bit of a byte (µs): drivers, DMA, FIFOs.
    pub delay_us: u64,
    /// Bit error rate: each bit flips with this probability.
    pub ber: f64,
    /// A byte is lost.
    pub drop: f64,
    /// A byte arrives twice.
    pub duplicate: f64,
    /// A noise burst starts at this byte.
    pub burst_rate: f64,
    /// Bytes a burst replaces with noise (inclusive range).
    pub burst_bytes: (u32, u32),
    /// A frame is cut at a random byte (probability per frame).
    pub truncate: f64,
    /// Stalls of the line per second of line time.
    pub stall_rate: f64,
    /// Length of a stall (µs).
    pub stall_us: u64,
}

impl FaultModel {
    /// A clean line at `baud` (200 µs of latency, no faults).
    pub const fn clean(baud: u32) -> FaultModel {
        FaultModel {
            baud,
            delay_us: 200,
            ber: 0.0,
            drop: 0.0,
            duplicate: 0.0,
            burst_rate: 0.0,
            burst_bytes: (0, 0),
            truncate: 0.0,
            stall_rate: 0.0,
            stall_us: 0,
        }
    }

    /// Checks that every figure is a probability or a sane size.
    pub fn validate(&self) -> anyhow::Result<()> {
        let p = [
            ("ber", self.ber),
            ("drop", self.drop),
            ("duplicate", self.duplicate),
            ("burst rate", self.burst_rate),
            ("truncate", self.truncate),
        ];
        for (name, v) in p {
            if !(0.0..=1.0).contains(&v) {
                anyhow::bail!("{name} must be a probability in [0, 1], got {v}");
            }
        }
        if self.baud < 1200 {
            anyhow::bail!("baud rate must be at least 1200, got {}", self.baud);
        }
        if !(self.stall_rate.is_finite() && self.stall_rate >= 0.0) {
            anyhow::bail!(
                "stall rate must be >= 0 per second, got {}",
                self.stall_rate
            );
        }
        if self.burst_bytes.0 > self.burst_bytes.1 {
            anyhow::bail!(
                "burst length range {}..={} is empty",
                self.burst_bytes.0,
                self.burst_bytes.1
            );
        }
        Ok(())
    }

    /// Time of one byte on the line (µs, 10 bits).
    pub fn byte_us(&self) -> f64 {
        10e6 / f64::from(self.baud)
    }
}

/// What a channel did to the bytes it carried.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ChannelStats {
    /// Bytes handed to the channel.
    pub bytes_sent: u64,
    /// Bytes delivered (duplicates and noise included).
    pub bytes_delivered: u64,
    /// Bits flipped by the bit error rate.
    pub bit_errors: u64,
    /// Bytes dropped.
    pub dropped: u64,
    /// Bytes duplicated.
    pub duplicated: u64,
    /// Noise bursts.
    pub bursts: u64,
    /// Bytes replaced by burst noise.
    pub burst_bytes: u64,
    /// Frames truncated.
    pub truncated: u64,
    /// Line stalls.
    pub stalls: u64,
}

/// One direction of the serial line (see the module documentation).
pub struct Channel {
    model: FaultModel,
    rng: ChaCha8Rng,
    /// Bytes in flight: (arrival time µs, byte), in arrival order.
    line: VecDeque<(u64, u8)>,
    /// When the line is free for the next byte (µs, fractional).
    free_at: f64,
    /// Noise bytes still to put on the line for the current burst.
    burst_left: u32,
    /// The line is held until this time.
    stalled_until: u64,
    /// Time of the next stall.
    next_stall: u64,
    stats: ChannelStats,
    /// When each burst's last byte arrives (µs).
    burst_ends: Vec<u64>,
}

impl Channel {
    /// A channel with `model`, seeded.
    pub fn new(model: FaultModel, seed: u64) -> Channel {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let next_stall = next_event(&mut rng, 0, model.stall_rate);
        Channel {
            model,
            rng,
            line: VecDeque::new(),
            free_at: 0.0,
            burst_left: 0,
            stalled_until: 0,
            next_stall,
            stats: ChannelStats::default(),
            burst_ends: Vec::new(),
        }
    }

    /// Queues one frame's bytes at `now_us`.
    pub fn send(&mut self, now_us: u64, frame: &[u8]) {
        let m = self.model;
        self.stats.bytes_sent += frame.len() as u64;
        let keep = if m.truncate > 0.0 && self.rng.random_bool(m.truncate) && frame.len() > 1 {
            self.stats.truncated += 1;
            self.rng.random_range(1..frame.len())
        } else {
            frame.len()
        };
        self.free_at = self.free_at.max(now_us as f64);
        for &b in frame.get(..keep).unwrap_or(frame) {
            if m.burst_rate > 0.0 && self.burst_left == 0 && self.rng.random_bool(m.burst_rate) {
                self.burst_left = self
                    .rng
                    .random_range(m.burst_bytes.0..=m.burst_bytes.1.max(m.burst_bytes.0));
                if self.burst_left > 0 {
                    self.stats.bursts += 1;
                }
            }
            let mut byte = b;
            let mut noise = false;
            if self.burst_left > 0 {
                byte = self.rng.random();
                self.burst_left -= 1;
                self.stats.burst_bytes += 1;
                noise = true;
            } else if m.drop > 0.0 && self.rng.random_bool(m.drop) {
                self.stats.dropped += 1;
                // A dropped byte still took its time on the line (a framing error).
                self.free_at += m.byte_us();
                continue;
            }
            if m.ber > 0.0 {
                for bit in 0..8 {
                    if self.rng.random_bool(m.ber) {
                        byte ^= 1 << bit;
                        self.stats.bit_errors += 1;
                    }
                }
            }
            let copies = if m.duplicate > 0.0 && self.rng.random_bool(m.duplicate) {
                self.stats.duplicated += 1;
                2
            } else {
                1
            };
            for _ in 0..copies {
                self.free_at += m.byte_us();
                let at = self.free_at.ceil() as u64 + m.delay_us;
                self.line.push_back((at, byte));
            }
            if noise && self.burst_left == 0 {
                self.burst_ends
                    .push(self.free_at.ceil() as u64 + m.delay_us);
            }
        }
    }

    /// Moves the bytes that have arrived by `now_us` into `out`.
    pub fn recv(&mut self, now_us: u64, out: &mut Vec<u8>) {
        while now_us >= self.next_stall {
            self.stalled_until = self.next_stall + self.model.stall_us;
            self.stats.stalls += 1;
            // Everything on the line waits for the stall.
            for (at, _) in self.line.iter_mut() {
                *at = (*at).max(self.stalled_until);
            }
            self.free_at = self.free_at.max(self.stalled_until as f64);
            self.next_stall = next_event(&mut self.rng, self.next_stall, self.model.stall_rate);
        }
        if now_us < self.stalled_until {
            return;
        }
        while let Some(&(at, b)) = self.line.front() {
            if at > now_us {
                break;
            }
            out.push(b);
            self.line.pop_front();
            self.stats.bytes_delivered += 1;
        }
    }

    /// Drops every byte on the line (the receiving end restarted and lost its FIFO).
    pub fn flush(&mut self) {
        self.line.clear();
    }

    /// What the channel did so far.
    pub fn stats(&self) -> ChannelStats {
        self.stats
    }

    /// Arrival times of the last byte of every burst so far (µs).
    pub fn burst_ends(&self) -> &[u64] {
        &self.burst_ends
    }
}

/// The next event of a Poisson process of `rate` per second after `t_us` (`u64::MAX` if none).
fn next_event(rng: &mut ChaCha8Rng, t_us: u64, rate: f64) -> u64 {
    if rate <= 0.0 {
        return u64::MAX;
    }
    let u: f64 = rng.random_range(f64::EPSILON..1.0);
    t_us.saturating_add((-u.ln() / rate * 1e6) as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drain(c: &mut Channel, until: u64) -> Vec<u8> {
        let mut out = Vec::new();
        c.recv(until, &mut out);
        out
    }

    #[test]
    fn a_clean_line_delivers_every_byte_in_order_at_the_baud_rate() {
        let m = FaultModel::clean(921_600);
        let mut c = Channel::new(m, 1);
        let frame: Vec<u8> = (0..=255).collect();
        c.send(1_000, &frame);
        // 256 bytes at 10.85 µs each: the last arrives at 1000 + 2778 + 200 µs.
        let last = 1_000 + (256.0 * m.byte_us()).ceil() as u64 + m.delay_us;
        assert!(drain(&mut c, 1_000).is_empty());
        let early = drain(&mut c, last - 50);
        assert!(!early.is_empty() && early.len() < 256);
        let mut all = early;
        all.extend(drain(&mut c, last));
        assert_eq!(all, frame);
        assert_eq!(c.stats().bytes_delivered, 256);
    }

    #[test]
    fn faults_happen_at_their_rates_and_the_same_seed_gives_the_same_bytes() {
        let m = FaultModel {
            ber: 1e-3,
            drop: 1e-3,
            duplicate: 1e-3,
            burst_rate: 1e-4,
            burst_bytes: (8, 16),
            ..FaultModel::clean(921_600)
        };
        let run = |seed| {
            let mut c = Channel::new(m, seed);
            let frame = [0x55u8; 100];
            let mut got = Vec::new();
            for i in 0..10_000u64 {
                c.send(i * 2_000, &frame);
                c.recv(i * 2_000 + 1_999, &mut got);
            }
            (c.stats(), got)
        };
        let (s, got) = run(7);
        assert_eq!(run(7).1, got, "reproducible from the seed");
        assert_ne!(run(8).1, got);
        let n = 1_000_000f64;
        let near = |x: u64, expect: f64| (x as f64 - expect).abs() < 5.0 * expect.sqrt() + 5.0;
        assert!(near(s.dropped, n * 1e-3), "{s:?}");
        assert!(near(s.duplicated, n * 1e-3), "{s:?}");
        assert!(near(s.bit_errors, 8.0 * n * 1e-3), "{s:?}");
        assert!(near(s.bursts, n * 1e-4), "{s:?}");
        assert_eq!(got.len() as u64, s.bytes_delivered);
        assert_eq!(
            s.bytes_delivered,
            s.bytes_sent - s.dropped + s.duplicated,
            "{s:?}"
        );
    }

    #[test]
    fn a_stall_holds_the_line_and_a_truncation_cuts_a_frame() {
        let m = FaultModel {
            stall_rate: 1.0,
            stall_us: 300_000,
            ..FaultModel::clean(115_200)
        };
        let mut c = Channel::new(m, 3);
        let mut got = Vec::new();
        let mut longest_gap = 0u64;
        let mut last_arrival = 0u64;
        for ms in 0..20_000u64 {
            if ms % 10 == 0 {
                c.send(ms * 1000, &[1, 2, 3, 4]);
            }
            let before = got.len();
            c.recv(ms * 1000, &mut got);
            if got.len() > before {
                longest_gap = longest_gap.max(ms * 1000 - last_arrival);
                last_arrival = ms * 1000;
            }
        }
        assert!(c.stats().stalls >= 5, "{:?}", c.stats());
        assert!(longest_gap >= 290_000, "gap {longest_gap} µs");
        assert_eq!(got.len(), 4 * 2000, "a stall delays, it does not lose");

        let cut = FaultModel {
            truncate: 1.0,
            ..FaultModel::clean(921_600)
        };
        let mut c = Channel::new(cut, 4);
        c.send(0, &[9; 50]);
        let got = drain(&mut c, 1_000_000);
        assert!(!got.is_empty() && got.len() < 50);
        assert_eq!(c.stats().truncated, 1);
        assert!(FaultModel { ber: 2.0, ..cut }.validate().is_err());
    }
}
