//! The boot self-test on the Cortex-M7 (QEMU mps2-an500, `-icount shift=0`): it passes on the
//! shipped blob, and a blob with one weight bit flipped is refused.
//!
//! 1. The embedded blob (`weights/compact-random.blob`, as the golden image) loads and passes
//!    [`Model::self_test`] with the DSP kernels and with the portable ones.
//! 2. For weights of the stem, of a middle convolution and of the head's last convolution, a
//!    copy of the blob in RAM gets bit 6 of one weight flipped. As it is, the loader refuses it
//!    ([`BlobError::CrcMismatch`]); with its CRC recomputed (corruption the checksum cannot see,
//!    or weights from another build) it loads, and the self-test reports
//!    [`SelfTestError::Mismatch`].
//!
//! Exit code 0 only if all of that holds. Run it with `run-qemu.sh`.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use yopo_core::blob::{checksum, BlobError, Model};
use yopo_core::nn::exec::Kernels;
use yopo_core::nn::graph::Op;
use yopo_core::preprocess::INPUT_PIXELS;
use yopo_core::self_test::{SelfTestError, KNOWN_ANSWER_BYTES};
use yopo_fw::board::{self, Counter};

/// The model under test: the golden image's.
static BLOB: &[u8] = include_bytes!("../../../../weights/compact-random.blob");

/// The corrupted copy, in the board's PSRAM (outside the RAM budget, like a large frame).
#[link_section = ".frame"]
static mut COPY: [u8; BLOB.len()] = [0; BLOB.len()];

/// Activation arena (the compact architecture needs 99 976 bytes).
const ARENA_BYTES: usize = 100 * 1024;
static mut ARENA: [u8; ARENA_BYTES] = [0; ARENA_BYTES];
static mut DEPTH: [i8; INPUT_PIXELS] = [0; INPUT_PIXELS];

#[entry]
fn main() -> ! {
    let Some(cp) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = Counter::start(cp.SYST);
    // SAFETY: the only references to these statics, taken once, in `main`, which never returns.
    let (copy, arena, depth) = unsafe {
        (
            &mut *core::ptr::addr_of_mut!(COPY),
            &mut *core::ptr::addr_of_mut!(ARENA),
            &mut *core::ptr::addr_of_mut!(DEPTH),
        )
    };
    let ok = run(&counter, copy, arena, depth);
    hprintln!("FW verdict {}", if ok { "PASS" } else { "FAIL" });
    board::exit(ok)
}

fn run(counter: &Counter, copy: &mut [u8], arena: &mut [u8], depth: &mut [i8]) -> bool {
    let model = match Model::from_bytes(BLOB) {
        Ok(m) => m,
        Err(e) => {
            hprintln!("shipped blob refused: {}", e);
            return false;
        }
    };
    let mut ok = true;
    for (name, kernels) in [("dsp", Kernels::Fast), ("portable", Kernels::Reference)] {
        let t = counter.instructions();
        let r = model.self_test(kernels, arena, depth);
        hprintln!(
            "shipped blob, {} kernels: {:?} ({} instructions)",
            name,
            r,
            counter.instructions() - t
        );
        ok &= r.is_ok();
    }

    // Offsets (in the blob) of the first weight of three convolutions.
    let answer = if model.known_answer().is_some() {
        KNOWN_ANSWER_BYTES
    } else {
        0
    };
    let weights_start = BLOB.len() - model.weights().len() - answer;
    let convs: [usize; 3] = {
        let ops = &model.graph().ops;
        let conv_at = |i: usize| match ops.get(i) {
            Some(Op::Conv2d(c)) => Some(c.weights.offset as usize),
            _ => None,
        };
        let last_conv = (0..ops.len()).rev().find_map(conv_at);
        let middle = (ops.len() / 2..ops.len()).find_map(conv_at);
        match (conv_at(0), middle, last_conv) {
            (Some(a), Some(b), Some(c)) => [a, b, c],
            _ => {
                hprintln!("the model has no convolutions to corrupt");
                return false;
            }
        }
    };
    for (layer, offset) in ["stem", "middle", "head"].into_iter().zip(convs) {
        copy.copy_from_slice(BLOB);
        // The first weight of the layer whose bit 6 can flip without making it -128 (a value
        // the loader refuses on its own).
        let Some(at) = (weights_start + offset..copy.len()).find(|&i| copy[i] ^ 0x40 != 0x80)
        else {
            return false;
        };
        copy[at] ^= 0x40;
        let crc_refused = matches!(Model::from_bytes(copy), Err(BlobError::CrcMismatch { .. }));
        let Some(crc) = checksum(copy) else {
            return false;
        };
        copy[16..20].copy_from_slice(&crc.to_le_bytes());
        let result = match Model::from_bytes(copy) {
            Ok(m) => m.self_test(Kernels::Fast, arena, depth),
            Err(e) => {
                hprintln!(
                    "{} weight flipped, CRC resealed: refused by the loader: {}",
                    layer,
                    e
                );
                return false;
            }
        };
        let crc = if crc_refused {
            "refused"
        } else {
            "NOT refused"
        };
        let caught = match result {
            Err(e @ SelfTestError::Mismatch { differing, .. }) => {
                hprintln!(
                    "{} weight (blob byte {}) bit 6 flipped: CRC {}; CRC resealed: {}",
                    layer,
                    at,
                    crc,
                    e
                );
                hprintln!("FW selftest_flip {} differing {}", layer, differing);
                true
            }
            other => {
                hprintln!(
                    "{} weight (blob byte {}) bit 6 flipped: CRC {}; CRC resealed: NOT caught ({:?})",
                    layer,
                    at,
                    crc,
                    other
                );
                false
            }
        };
        ok &= crc_refused && caught;
    }
    ok
}
