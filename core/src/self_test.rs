//! The boot self-test: one known input through the network, compared bit for bit with the
//! answer stored in the blob.
//!
//! A blob written with a known answer ([`FLAG_KNOWN_ANSWER`]) ends with the int8 head output
//! that the reference kernels gave, when the blob was written, for the input [`input`] makes
//! from the blob's seed. At boot, [`Model::self_test`] (or [`crate::planner::Planner::self_test`],
//! in the planner's own arena) runs that input with the kernels that will fly and compares
//! every byte. The CRC-32 already refuses a blob whose bytes changed; the self-test also catches
//! what a checksum cannot: a kernel that the target's compiler or a new optimisation made
//! compute something else, a blob from another build with a valid CRC, or weights rewritten
//! together with their CRC. A firmware that gets [`SelfTestError::Mismatch`] refuses to plan and
//! reports `FaultCode::ModelInvalid` (detail 1).
//!
//! The input is the same on every platform: a xorshift32 stream gives the depth pixels over the
//! whole int8 range and observation values `k / 2^23 - 1` in `[-1, 1)`, exact in `f32`.
//!
//! [`seal`] writes the known answer into a blob (the host quantizer does it for every blob).
//!
//! ```
//! use yopo_core::blob::Model;
//! use yopo_core::nn::exec::Kernels;
//! use yopo_core::nn::synth::{tiny_model, TINY_WEIGHTS_BYTES};
//! use yopo_core::preprocess::INPUT_PIXELS;
//! use yopo_core::self_test::{seal, sealed_len, DEFAULT_SEED};
//!
//! let mut weights = vec![0u8; TINY_WEIGHTS_BYTES];
//! let mut blob = vec![0u8; TINY_WEIGHTS_BYTES + 16 * 1024];
//! let n = tiny_model(7, 1, &mut weights, &mut blob).unwrap();
//! let model = Model::from_bytes(&blob[..n]).unwrap();
//! let (mut arena, mut depth) = (vec![0u8; model.arena_bytes()], vec![0i8; INPUT_PIXELS]);
//! assert!(sealed_len(&model).unwrap() <= blob.len());
//! let n = seal(&mut blob, n, DEFAULT_SEED, &mut arena, &mut depth).unwrap();
//!
//! let sealed = Model::from_bytes(&blob[..n]).unwrap();
//! assert_eq!(sealed.self_test(Kernels::Fast, &mut arena, &mut depth), Ok(()));
//! ```
use crate::blob::{
    checksum, encoded_len, BlobError, Model, FLAG_KNOWN_ANSWER, KNOWN_ANSWER_PREFIX,
};
use crate::config::{HEAD_CHANNELS, N_ANCHORS, OBS_CHANNELS};
use crate::nn::exec::{Kernels, RunError};

/// The seed [`seal`] is called with by the host tools.
pub const DEFAULT_SEED: u32 = 0x5E1F_7E57;

/// Bytes of the head output: the contract's 3 x 5 anchors x 35 channels, int8.
pub const HEAD_BYTES: usize = N_ANCHORS * HEAD_CHANNELS;

/// Why a self-test (or sealing a blob) failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SelfTestError {
    /// The blob carries no known answer ([`FLAG_KNOWN_ANSWER`] is not set).
    NoKnownAnswer,
    /// The network did not run (arena or depth scratch too small).
    Run(RunError),
    /// The head output differs from the known answer.
    Mismatch {
        /// First differing byte (HWC index `anchor * 35 + channel`).
        index: usize,
        /// The known answer's value there.
        expected: i8,
        /// The value computed now.
        found: i8,
        /// How many of the head bytes differ.
        differing: usize,
    },
    /// Sealing: the blob does not validate, or the buffer cannot hold the known answer.
    Blob(BlobError),
}

impl core::fmt::Display for SelfTestError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SelfTestError::NoKnownAnswer => {
                f.write_str("model self-test: the blob carries no known answer")
            }
            SelfTestError::Run(e) => write!(f, "model self-test: the network did not run: {e}"),
            SelfTestError::Mismatch {
                index,
                expected,
                found,
                differing,
            } => write!(
                f,
                "model self-test failed: {differing} of {HEAD_BYTES} head bytes differ from the \
                 known answer (first at {index}: expected {expected}, computed {found})"
            ),
            SelfTestError::Blob(e) => write!(f, "model self-test: {e}"),
        }
    }
}

impl core::error::Error for SelfTestError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            SelfTestError::Run(e) => Some(e),
            SelfTestError::Blob(e) => Some(e),
            _ => None,
        }
    }
}

/// Xorshift32 (Marsaglia 2003); never zero.
struct Xorshift(u32);

impl Xorshift {
    fn new(seed: u32) -> Self {
        let s = seed ^ 0x9E37_79B9;
        Xorshift(if s == 0 { 1 } else { s })
    }

    fn next(&mut self) -> u32 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.0 = x;
        x
    }
}

/// The self-test input of `seed`: every element of `depth` (quantized depth, any length) and
/// of the observation map.
pub fn input(seed: u32, depth: &mut [i8], obs: &mut [[f32; OBS_CHANNELS]; N_ANCHORS]) {
    let mut rng = Xorshift::new(seed);
    for d in depth.iter_mut() {
        *d = (rng.next() >> 24) as u8 as i8;
    }
    for v in obs.iter_mut().flatten() {
        // 23 random bits, times 2^-23, minus 1: exact in f32.
        *v = (rng.next() >> 9) as f32 * (1.0 / 8_388_608.0) - 1.0;
    }
}

/// Compares a computed head output with the known answer.
pub fn compare(expected: &[u8], found: &[u8]) -> Result<(), SelfTestError> {
    let mut first = None;
    let mut differing = 0usize;
    for (i, (&e, &f)) in expected.iter().zip(found).enumerate() {
        if e != f {
            differing += 1;
            first.get_or_insert((i, e, f));
        }
    }
    // A length difference counts as differing bytes past the shorter one.
    let extra = expected.len().abs_diff(found.len());
    if extra > 0 {
        let i = expected.len().min(found.len());
        first.get_or_insert((
            i,
            expected.get(i).copied().unwrap_or(0),
            found.get(i).copied().unwrap_or(0),
        ));
        differing += extra;
    }
    match first {
        None => Ok(()),
        Some((index, e, f)) => Err(SelfTestError::Mismatch {
            index,
            expected: e as i8,
            found: f as i8,
            differing,
        }),
    }
}

/// Runs the input of `seed` with `kernels`, leaving the head output in `arena`.
fn run_input(
    model: &Model<'_>,
    kernels: Kernels,
    seed: u32,
    arena: &mut [u8],
    depth: &mut [i8],
) -> Result<(), SelfTestError> {
    let mut obs = [[0f32; OBS_CHANNELS]; N_ANCHORS];
    input(seed, depth, &mut obs);
    let mut head = [0f32; HEAD_BYTES];
    model
        .run_with(kernels, arena, depth, &obs, &mut head)
        .map_err(SelfTestError::Run)
}

impl Model<'_> {
    /// Runs the boot self-test with `kernels` (those that will fly): the known answer's input
    /// through the network, the int8 head output compared with the known answer byte for byte.
    /// `arena`: at least [`Model::arena_bytes`]; `depth`: scratch of the depth input's length
    /// (`96 * 160`), overwritten. Costs one inference.
    pub fn self_test(
        &self,
        kernels: Kernels,
        arena: &mut [u8],
        depth: &mut [i8],
    ) -> Result<(), SelfTestError> {
        let answer = *self.known_answer().ok_or(SelfTestError::NoKnownAnswer)?;
        run_input(self, kernels, answer.seed, arena, depth)?;
        let head = self
            .head_output(arena)
            .ok_or(SelfTestError::Run(RunError::ArenaTooSmall {
                need: self.arena_bytes(),
                have: arena.len(),
            }))?;
        compare(answer.head, head)
    }
}

/// Bytes of a known answer in a blob: seed, length, the head bytes padded to 4 (the head's
/// length is fixed by the contract, so every blob's answer has this size).
pub const KNOWN_ANSWER_BYTES: usize = KNOWN_ANSWER_PREFIX + HEAD_BYTES.next_multiple_of(4);

/// Bytes of the blob before its known answer (prefix, header, padding, weights).
fn unsealed_len(model: &Model<'_>, blob_len: usize) -> Option<usize> {
    let answer = if model.known_answer().is_some() {
        KNOWN_ANSWER_BYTES
    } else {
        0
    };
    blob_len.checked_sub(answer)
}

/// Length of `model`'s blob with a known answer: what [`seal`] needs of its buffer.
pub fn sealed_len(model: &Model<'_>) -> Result<usize, SelfTestError> {
    encoded_len(model.graph(), model.weights().len())
        .map_err(SelfTestError::Blob)?
        .checked_add(KNOWN_ANSWER_BYTES)
        .ok_or(SelfTestError::Blob(BlobError::BadArgument))
}

/// Writes the known answer of `seed` into the blob held in `buf[..len]` (replacing one it
/// already has), sets [`FLAG_KNOWN_ANSWER`] and the CRC; returns the new length. The answer
/// is computed with the reference kernels and checked against the fast ones before returning.
/// `arena` and `depth` as for [`Model::self_test`]; `buf` must hold [`sealed_len`] bytes.
pub fn seal(
    buf: &mut [u8],
    len: usize,
    seed: u32,
    arena: &mut [u8],
    depth: &mut [i8],
) -> Result<usize, SelfTestError> {
    let have = buf.len();
    let blob = buf
        .get(..len)
        .ok_or(SelfTestError::Blob(BlobError::BufferTooSmall {
            need: len,
            have,
        }))?;
    let model = Model::from_bytes(blob).map_err(SelfTestError::Blob)?;
    let bad = SelfTestError::Blob(BlobError::BadArgument);
    let base = unsealed_len(&model, len).ok_or(bad)?;
    run_input(&model, Kernels::Reference, seed, arena, depth)?;
    let mut head = [0u8; HEAD_BYTES];
    let computed = model.head_output(arena).ok_or(bad)?;
    head.get_mut(..computed.len())
        .filter(|_| computed.len() == HEAD_BYTES)
        .ok_or(bad)?
        .copy_from_slice(computed);
    let total = base.checked_add(KNOWN_ANSWER_BYTES).ok_or(bad)?;
    let out = buf
        .get_mut(..total)
        .ok_or(SelfTestError::Blob(BlobError::BufferTooSmall {
            need: total,
            have,
        }))?;
    let answer = out.get_mut(base..).ok_or(bad)?;
    answer.fill(0);
    let fields: [&[u8]; 3] = [
        &seed.to_le_bytes(),
        &(HEAD_BYTES as u32).to_le_bytes(),
        &head,
    ];
    let mut at = 0;
    for f in fields {
        answer
            .get_mut(at..at + f.len())
            .ok_or(bad)?
            .copy_from_slice(f);
        at += f.len();
    }
    let flags: [u8; 2] = out.get(6..8).and_then(|b| b.try_into().ok()).ok_or(bad)?;
    let flags = u16::from_le_bytes(flags) | FLAG_KNOWN_ANSWER;
    out.get_mut(6..8)
        .ok_or(bad)?
        .copy_from_slice(&flags.to_le_bytes());
    let crc = checksum(out).ok_or(bad)?;
    out.get_mut(16..20)
        .ok_or(bad)?
        .copy_from_slice(&crc.to_le_bytes());
    let sealed = Model::from_bytes(out).map_err(SelfTestError::Blob)?;
    sealed.self_test(Kernels::Fast, arena, depth)?;
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blob::KnownAnswer;
    use crate::nn::synth::{tiny_model, TINY_WEIGHTS_BYTES};
    use crate::preprocess::INPUT_PIXELS;
    use std::vec;
    use std::vec::Vec;

    extern crate std;

    fn plain(seed: u64) -> Vec<u8> {
        let mut w = vec![0u8; TINY_WEIGHTS_BYTES];
        let mut b = vec![0u8; TINY_WEIGHTS_BYTES + 16 * 1024];
        let n = tiny_model(seed, 1, &mut w, &mut b).unwrap();
        b.truncate(n);
        b
    }

    fn sealed(seed: u64) -> (Vec<u8>, usize) {
        let mut blob = plain(seed);
        let model = Model::from_bytes(&blob).unwrap();
        let (n, need, arena_bytes) = (blob.len(), sealed_len(&model).unwrap(), model.arena_bytes());
        blob.resize(need, 0);
        let mut arena = vec![0u8; arena_bytes];
        let mut depth = vec![0i8; INPUT_PIXELS];
        let total = seal(&mut blob, n, DEFAULT_SEED, &mut arena, &mut depth).unwrap();
        assert_eq!(total, need);
        (blob, arena_bytes)
    }

    fn test(blob: &[u8], arena_bytes: usize) -> Result<(), SelfTestError> {
        let model = Model::from_bytes(blob).map_err(SelfTestError::Blob)?;
        let mut arena = vec![0u8; arena_bytes];
        let mut depth = vec![0i8; INPUT_PIXELS];
        model.self_test(Kernels::Fast, &mut arena, &mut depth)?;
        model.self_test(Kernels::Reference, &mut arena, &mut depth)
    }

    fn recrc(blob: &mut [u8]) {
        let crc = checksum(blob).unwrap();
        blob[16..20].copy_from_slice(&crc.to_le_bytes());
    }

    #[test]
    fn a_sealed_blob_passes_with_both_kernel_sets_and_keeps_its_model() {
        let unsealed = plain(3);
        let plain = Model::from_bytes(&unsealed).unwrap();
        let (blob, arena) = sealed(3);
        let model = Model::from_bytes(&blob).unwrap();
        assert_eq!(model.graph(), plain.graph());
        assert_eq!(model.weights(), plain.weights());
        let answer: KnownAnswer<'_> = *model.known_answer().unwrap();
        assert_eq!(answer.seed, DEFAULT_SEED);
        assert_eq!(answer.head.len(), HEAD_BYTES);
        // The answer is a real output, not a constant.
        assert!(answer.head.iter().any(|&b| b != answer.head[0]));
        test(&blob, arena).unwrap();
    }

    #[test]
    fn sealing_again_replaces_the_answer_and_a_plain_blob_has_none() {
        let (mut blob, arena_bytes) = sealed(4);
        let len = blob.len();
        let mut arena = vec![0u8; arena_bytes];
        let mut depth = vec![0i8; INPUT_PIXELS];
        let first = blob.clone();
        assert_eq!(
            seal(&mut blob, len, DEFAULT_SEED, &mut arena, &mut depth),
            Ok(len)
        );
        assert_eq!(blob, first);
        let n = seal(&mut blob, len, 99, &mut arena, &mut depth).unwrap();
        assert_eq!(n, len);
        assert_ne!(blob, first);
        test(&blob, arena_bytes).unwrap();

        let unsealed = plain(4);
        let plain = Model::from_bytes(&unsealed).unwrap();
        assert_eq!(
            plain.self_test(Kernels::Fast, &mut arena, &mut depth),
            Err(SelfTestError::NoKnownAnswer)
        );
    }

    #[test]
    fn rewritten_weights_with_a_valid_crc_fail_the_self_test() {
        let (blob, arena) = sealed(5);
        let model = Model::from_bytes(&blob).unwrap();
        let w_start = model.weights().as_ptr() as usize - blob.as_ptr() as usize;
        let w_len = model.weights().len();
        // Flip one bit of weights spread over the whole section (stem to head): the CRC alone
        // refuses each, and with the CRC recomputed the self-test does.
        let mut caught = 0;
        let mut tried = 0;
        for i in (0..w_len).step_by(w_len / 37 + 1) {
            let mut b = blob.clone();
            b[w_start + i] ^= 0x40;
            assert!(matches!(
                Model::from_bytes(&b),
                Err(BlobError::CrcMismatch { .. })
            ));
            recrc(&mut b);
            match test(&b, arena) {
                Err(SelfTestError::Mismatch { differing, .. }) => {
                    assert!(differing > 0);
                    caught += 1;
                }
                // A flipped bit can make a weight -128 or a table entry invalid: the loader
                // refuses it before the self-test runs.
                Err(SelfTestError::Blob(_)) => continue,
                // Some flips change nothing the output depends on (table padding, a bias bit
                // below the rounding, a weight whose products the ReLU then clips): at least
                // two in three must be caught (27 of 36 here).
                Ok(()) => {}
                other => panic!("weight byte {i}: {other:?}"),
            }
            tried += 1;
        }
        assert!(tried >= 30);
        assert!(caught * 3 >= tried * 2, "caught {caught} of {tried}");
        std::println!("one flipped bit with a valid CRC: {caught} of {tried} caught");
    }

    #[test]
    fn a_changed_answer_or_seed_is_a_mismatch_and_bad_trailers_are_refused() {
        let (blob, arena) = sealed(6);
        let base = blob.len() - KNOWN_ANSWER_BYTES;
        let mut b = blob.clone();
        b[base + KNOWN_ANSWER_PREFIX + 100] ^= 0x10;
        recrc(&mut b);
        assert!(matches!(
            test(&b, arena),
            Err(SelfTestError::Mismatch {
                index: 100,
                differing: 1,
                ..
            })
        ));
        let mut b = blob.clone();
        b[base] ^= 1;
        recrc(&mut b);
        assert!(matches!(
            test(&b, arena),
            Err(SelfTestError::Mismatch { .. })
        ));
        // A length that is not the head's.
        let mut b = blob.clone();
        b[base + 4] = 4;
        b[base + 5] = 0;
        b.truncate(base + KNOWN_ANSWER_PREFIX + 4);
        recrc(&mut b);
        assert_eq!(
            Model::from_bytes(&b).unwrap_err(),
            BlobError::KnownAnswerLength {
                expected: HEAD_BYTES,
                found: 4
            }
        );
        // Non-zero padding after the answer.
        let mut b = blob.clone();
        let last = b.len() - 1;
        b[last] = 1;
        recrc(&mut b);
        assert_eq!(
            Model::from_bytes(&b).unwrap_err(),
            BlobError::NonZeroPadding
        );
        // A flagged blob cut before its answer, or with a huge stated length.
        let mut b = blob.clone();
        b.truncate(base + 2);
        recrc(&mut b);
        assert!(matches!(
            Model::from_bytes(&b),
            Err(BlobError::LengthMismatch { .. })
        ));
        let mut b = blob.clone();
        b[base + 4..base + 8].copy_from_slice(&u32::MAX.to_le_bytes());
        recrc(&mut b);
        assert!(matches!(
            Model::from_bytes(&b),
            Err(BlobError::LengthMismatch { .. })
        ));
        // Clearing the flag leaves trailing bytes: a length mismatch.
        let mut b = blob.clone();
        b[6] = 0;
        recrc(&mut b);
        assert!(matches!(
            Model::from_bytes(&b),
            Err(BlobError::LengthMismatch { .. })
        ));
    }

    #[test]
    fn short_scratch_and_arena_are_errors_and_the_input_is_fixed() {
        let (blob, arena_bytes) = sealed(8);
        let model = Model::from_bytes(&blob).unwrap();
        let mut arena = vec![0u8; arena_bytes - 1];
        let mut depth = vec![0i8; INPUT_PIXELS];
        assert!(matches!(
            model.self_test(Kernels::Fast, &mut arena, &mut depth),
            Err(SelfTestError::Run(RunError::ArenaTooSmall { .. }))
        ));
        let mut arena = vec![0u8; arena_bytes];
        let mut short = vec![0i8; INPUT_PIXELS - 1];
        assert!(matches!(
            model.self_test(Kernels::Fast, &mut arena, &mut short),
            Err(SelfTestError::Run(RunError::DepthLength { .. }))
        ));
        // The input stream is part of the format: pin its first values.
        let mut d = [0i8; 4];
        let mut obs = [[0f32; OBS_CHANNELS]; N_ANCHORS];
        input(DEFAULT_SEED, &mut d, &mut obs);
        let mut again = [0i8; 4];
        let mut obs2 = obs;
        input(DEFAULT_SEED, &mut again, &mut obs2);
        assert_eq!(d, again);
        assert!(obs.iter().flatten().all(|v| (-1.0..1.0).contains(v)));
        // xorshift32 from 0x5E1F_7E57 ^ 0x9E37_79B9 = 0xC028_07EE: first value 0xDA61_5704.
        assert_eq!(d[0], 0xDAu8 as i8);
        assert_eq!(compare(&[1, 2, 3], &[1, 2, 3]), Ok(()));
        assert_eq!(
            compare(&[1, 2, 3], &[1, 2]),
            Err(SelfTestError::Mismatch {
                index: 2,
                expected: 3,
                found: 0,
                differing: 1
            })
        );
    }
}
