//! Target `blob`: weights blob parsing and validation, and running what validates.
//!
//! The input is a blob. It is checked twice: as given, and with its CRC-32 recomputed over the
//! mutated bytes (a random mutation almost never keeps the checksum right, and without this
//! the fuzzer would never get past it into the header and graph validation).
//!
//! Invariants for a blob that validates:
//! - it re-encodes ([`write_into`]) to a blob that validates to the same graph and weights;
//! - its stated arena is at most [`MAX_ARENA_BYTES`]; a model small enough to run here
//!   (arena <= 4 MiB, <= 20 M MACs) runs with exactly that arena under the reference and the
//!   fast kernels, which agree bit for bit, and every head output is finite;
//! - a blob with a known answer gets the same self-test verdict from both kernel sets;
//! - one byte less of arena is [`RunError::ArenaTooSmall`], never an out-of-bounds access.
use yopo_core::blob::{encoded_len, write_into, Model, PREFIX_BYTES};
use yopo_core::config::{HEAD_CHANNELS, N_ANCHORS, OBS_CHANNELS};
use yopo_core::nn::arena::MAX_ARENA_BYTES;
use yopo_core::nn::exec::{Kernels, RunError};
use yopo_core::preprocess::INPUT_PIXELS;

/// The blob checksum: CRC-32 (IEEE) of everything after the 20-byte prefix, stored at 16..20.
const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// `bytes` with its stored CRC made to match its body.
pub fn with_fixed_crc(bytes: &[u8]) -> Option<Vec<u8>> {
    let body = bytes.get(PREFIX_BYTES..)?;
    let crc = CRC32.checksum(body);
    let mut v = bytes.to_vec();
    v[16..20].copy_from_slice(&crc.to_le_bytes());
    Some(v)
}

/// Runs the target on `data`.
pub fn check(data: &[u8]) {
    check_blob(data);
    // Only when the checksum was wrong: otherwise the same blob would be checked twice.
    if let Some(fixed) = with_fixed_crc(data).filter(|f| f[..] != *data) {
        check_blob(&fixed);
    }
}

/// A deterministic depth image and observation map from the blob bytes.
fn inputs(seed: &[u8]) -> (Vec<i8>, [[f32; OBS_CHANNELS]; N_ANCHORS]) {
    let mut h = 0x811c_9dc5u32;
    for &b in seed.iter().take(64) {
        h = (h ^ u32::from(b)).wrapping_mul(0x0100_0193);
    }
    let depth = (0..INPUT_PIXELS)
        .map(|i| (h.wrapping_add(i as u32).wrapping_mul(2_654_435_761) >> 24) as u8 as i8)
        .collect();
    let extremes = [0.0, 1.0, -1.0, 1e6, -1e6, 1e-40, 3.5, -7.25, 0.5];
    let mut obs = [[0.0f32; OBS_CHANNELS]; N_ANCHORS];
    for (k, cell) in obs.iter_mut().enumerate() {
        for (ch, v) in cell.iter_mut().enumerate() {
            *v = extremes[(k + ch + h as usize) % extremes.len()];
        }
    }
    (depth, obs)
}

fn check_blob(bytes: &[u8]) {
    let Ok(model) = Model::from_bytes(bytes) else {
        return;
    };
    // Re-encoding gives a blob that validates to the same model.
    let graph = model.graph();
    let n = encoded_len(graph, model.weights().len()).expect("a validated graph has a length");
    let mut again = vec![0u8; n];
    let m = write_into(&mut again, graph, model.weights()).expect("a validated model re-encodes");
    let back = Model::from_bytes(&again[..m]).expect("a re-encoded blob validates");
    assert_eq!(back.graph(), graph);
    assert_eq!(back.weights(), model.weights());
    assert_eq!(back.arena_bytes(), model.arena_bytes());

    let need = model.arena_bytes();
    assert!(need <= MAX_ARENA_BYTES, "arena {need}");
    if need > 4 << 20 || model.macs() > 20_000_000 {
        return;
    }
    let (depth, obs) = inputs(bytes);
    let mut arena = vec![0u8; need];
    let mut heads = [[0f32; N_ANCHORS * HEAD_CHANNELS]; 2];
    for (kernels, head) in [Kernels::Reference, Kernels::Fast]
        .into_iter()
        .zip(&mut heads)
    {
        model
            .run_with(kernels, &mut arena, &depth, &obs, head)
            .unwrap_or_else(|e| panic!("a validated model failed with its own arena: {e:?}"));
        assert!(head.iter().all(|v| v.is_finite()), "non-finite head output");
    }
    let bits = |h: &[f32]| h.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(
        bits(&heads[0]),
        bits(&heads[1]),
        "fast kernels differ from reference"
    );
    // A known answer, right or wrong, gets the same verdict from both kernel sets.
    if model.known_answer().is_some() {
        let mut scratch = vec![0i8; INPUT_PIXELS];
        let verdicts = [Kernels::Reference, Kernels::Fast]
            .map(|k| model.self_test(k, &mut arena, &mut scratch));
        assert_eq!(
            verdicts[0], verdicts[1],
            "self-test differs between kernel sets"
        );
    }
    if need > 0 {
        let mut out = [0f32; N_ANCHORS * HEAD_CHANNELS];
        let r = model.run(&mut arena[..need - 1], &depth, &obs, &mut out);
        assert!(matches!(r, Err(RunError::ArenaTooSmall { .. })), "{r:?}");
    }
}
