//! Kernel self-test and instruction counts on the Cortex-M7 (QEMU mps2-an500, `-icount shift=0`).
//!
//! 1. **Instructions**: the `asm!` DSP instructions of `yopo_core::arch::insn` against their
//!    Rust models on random operands.
//! 2. **Exactness**: hundreds of random convolution shapes (odd channel counts, strides 1 and
//!    2, kernels 1/2/3/5 and non-square, asymmetric padding, extreme zero points and shifts,
//!    side inputs, deep windows; one in eight a single-input-channel kernel up to 8 x 8)
//!    through the kernel the engine dispatches to (`fast::conv2d`: the stem kernel for one
//!    input channel, else the DSP im2col kernel), the DSP im2col kernel itself, the portable
//!    kernel and the scalar reference; every output byte must agree.
//! 3. **Instructions per MAC**: every convolution of the embedded model (`YOPO_KERNELS_BLOB`:
//!    the compact architecture by default, `rt-wide` in `run-qemu.sh`'s second build) with
//!    random activations, DSP vs portable (both checked against the
//!    reference), then one whole inference with the default (DSP) kernels.
//!
//! Exit code 0 only if everything matched. Run it with `run-qemu.sh` (or any QEMU command
//! line with `-icount shift=0`; without it the instruction counts follow host time).
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use yopo_core::arch::{dsp, insn, stem, DSP_ENABLED};
use yopo_core::blob::Model;
use yopo_core::nn::exec::Kernels;
use yopo_core::nn::graph::{ChannelParams, I32Table, Op, ParamTable};
use yopo_core::nn::reference::{AddQuant, ConvGeometry, ConvQuant, KernelError, SideOperand};
use yopo_core::nn::requantize::{SHIFT_MAX, SHIFT_MIN};
use yopo_core::nn::{fast, reference};
use yopo_fw::board::{self, Counter};

/// The model whose layers are measured (`YOPO_KERNELS_BLOB` at build time, default
/// `weights/compact-random.blob`; see `build.rs`).
static BLOB: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/kernels.blob"));

/// Random convolution cases of part 2.
const RANDOM_CASES: usize = 600;
/// Random operand triples of part 1.
const INSN_CASES: usize = 20_000;
/// Random residual adds checked against the reference.
const ADD_CASES: usize = 300;

const ACT: usize = 64 * 1024;
const WTS: usize = 64 * 1024;
const SIDE_ACT: usize = 8 * 1024;
const SIDE_WTS: usize = 16 * 1024;
const MAX_OUT_C: usize = 256;

/// Operands of one convolution (in `.bss`; no heap).
struct Operands {
    input: [i8; ACT],
    weights: [i8; WTS],
    side_in: [i8; SIDE_ACT],
    side_w: [i8; SIDE_WTS],
    params: [u8; 12 * MAX_OUT_C],
    side_m: [u8; 4 * MAX_OUT_C],
}

/// Outputs of the three kernels.
struct Outputs {
    reference: [i8; ACT],
    dsp: [i8; ACT],
    portable: [i8; ACT],
}

static mut OPERANDS: Operands = Operands {
    input: [0; ACT],
    weights: [0; WTS],
    side_in: [0; SIDE_ACT],
    side_w: [0; SIDE_WTS],
    params: [0; 12 * MAX_OUT_C],
    side_m: [0; 4 * MAX_OUT_C],
};

static mut OUTPUTS: Outputs = Outputs {
    reference: [0; ACT],
    dsp: [0; ACT],
    portable: [0; ACT],
};

/// Model arena for the whole-inference measurement.
const ARENA_BYTES: usize = 100 * 1024;
static mut ARENA: [u8; ARENA_BYTES] = [0; ARENA_BYTES];

/// SplitMix64: a seeded generator in a few lines, enough for test data.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn u32(&mut self) -> u32 {
        (self.next() >> 32) as u32
    }
    /// Uniform in `lo..=hi`.
    fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % ((hi - lo + 1) as u64)) as i64
    }
    fn usize(&mut self, lo: usize, hi: usize) -> usize {
        self.range(lo as i64, hi as i64) as usize
    }
    fn pick(&mut self, xs: &[usize]) -> usize {
        let i = self.usize(0, xs.len() - 1);
        xs.get(i).copied().unwrap_or(1)
    }
    fn fill(&mut self, xs: &mut [i8], lo: i8) {
        for x in xs {
            *x = self.range(lo as i64, 127) as i8;
        }
    }
    fn zp(&mut self) -> i32 {
        match self.usize(0, 3) {
            0 => -128,
            1 => 127,
            _ => self.range(-128, 127) as i32,
        }
    }
}

fn fill_params(rng: &mut Rng, params: &mut [u8], out_c: usize, extreme: bool) {
    for chunk in params.chunks_exact_mut(12).take(out_c) {
        let shift = if extreme {
            if rng.usize(0, 1) == 0 {
                SHIFT_MIN
            } else {
                SHIFT_MAX
            }
        } else {
            rng.range(-14, 3) as i32
        };
        let p = ChannelParams {
            bias: rng.range(-(1 << 20), 1 << 20) as i32,
            multiplier: rng.range(1 << 30, i32::MAX as i64) as i32,
            shift,
        };
        chunk.copy_from_slice(&p.to_le_bytes());
    }
}

/// Part 1: `asm!` instructions == models. Returns the number of disagreements.
fn check_instructions(rng: &mut Rng) -> usize {
    use insn::emulated as m;
    let mut bad = 0;
    for _ in 0..INSN_CASES {
        let (a, b, c) = (rng.u32(), rng.u32(), rng.u32() as i32);
        bad += usize::from(insn::smlad(a, b, c) != m::smlad(a, b, c));
        bad += usize::from(insn::sxtb16(a) != m::sxtb16(a));
        bad += usize::from(insn::sxtb16_ror8(a) != m::sxtb16_ror8(a));
        bad += usize::from(insn::sxtab16(b, a) != m::sxtab16(b, a));
        bad += usize::from(insn::sxtab16_ror8(b, a) != m::sxtab16_ror8(b, a));
    }
    bad
}

/// What one convolution gave.
struct Outcome {
    dsp_ok: bool,
    portable_ok: bool,
    dsp_insns: u64,
    portable_insns: u64,
}

/// One convolution through the reference, the DSP and the portable kernel.
#[allow(clippy::too_many_arguments)]
fn compare(
    counter: &Counter,
    out: &mut Outputs,
    g: &ConvGeometry,
    q: &ConvQuant,
    input: &[i8],
    weights: &[i8],
    params: ParamTable<'_>,
    side: Option<&SideOperand<'_>>,
) -> Result<Outcome, KernelError> {
    let n_out = g.out_h * g.out_w * g.out_c;
    let out_ref = out.reference.get_mut(..n_out).ok_or(KernelError::Shape)?;
    let out_dsp = out.dsp.get_mut(..n_out).ok_or(KernelError::Shape)?;
    let out_port = out.portable.get_mut(..n_out).ok_or(KernelError::Shape)?;
    out_dsp.fill(0x55);
    out_port.fill(0x55);
    reference::conv2d(g, q, input, weights, params, side, out_ref)?;
    let t0 = counter.instructions();
    fast::conv2d(g, q, input, weights, params, side, out_dsp)?;
    let t1 = counter.instructions();
    fast::conv2d_portable(g, q, input, weights, params, side, out_port)?;
    let t2 = counter.instructions();
    let portable_ok = out_port == out_ref;
    // Where the stem kernel took the shape, the im2col kernel must agree too.
    let general_ok = if stem::supports(g, side) {
        out_port.fill(0x55);
        dsp::conv2d(g, q, input, weights, params, side, out_port)?;
        out_port == out_ref
    } else {
        true
    };
    Ok(Outcome {
        dsp_ok: out_dsp == out_ref && general_ok,
        portable_ok,
        dsp_insns: t1 - t0,
        portable_insns: t2 - t1,
    })
}

/// Part 2: random shapes. Returns `(cases, failures)`.
/// Random residual adds: `fast::add` (on the M7 the DSP loop where it applies: ReLU and linear
/// clamps, `total_shift >= 32`, including its `SMMLAR` case `total_shift = 32`) against
/// `reference::add`, byte for byte. Zero points at the ends and inside, the multipliers and
/// shifts of TFLite adds and beyond, other clamps (the portable loop), lengths 1 to 4096.
/// Returns the mismatching cases.
fn random_adds(ops: &mut Operands, out: &mut Outputs, rng: &mut Rng) -> usize {
    let mut bad = 0;
    for case in 0..ADD_CASES {
        let n = rng.usize(1, 4096);
        let (Some(a), Some(b)) = (ops.input.get_mut(..n), ops.weights.get_mut(..n)) else {
            return ADD_CASES;
        };
        rng.fill(a, -128);
        rng.fill(b, -128);
        let out_zp = rng.zp();
        let (act_min, act_max) = match case % 3 {
            0 => (out_zp, 127),
            1 => (-128, 127),
            _ => {
                let lo = rng.range(-128, 100) as i32;
                (lo, rng.range(lo as i64, 127) as i32)
            }
        };
        let mult = |rng: &mut Rng| rng.range(1 << 30, i32::MAX as i64) as i32;
        let out_shift = match case % 5 {
            0 => -1, // total_shift 32
            1 => 0,  // total_shift 31: the portable loop
            _ => rng.range(-30, -2) as i32,
        };
        let q = AddQuant {
            a_zp: rng.zp(),
            b_zp: rng.zp(),
            out_zp,
            a: (mult(rng), rng.range(-12, 0) as i32),
            b: (mult(rng), rng.range(-12, 0) as i32),
            out: (mult(rng), out_shift),
            act_min,
            act_max,
        };
        let (Some(r), Some(d)) = (out.reference.get_mut(..n), out.dsp.get_mut(..n)) else {
            return ADD_CASES;
        };
        let (a, b): (&[i8], &[i8]) = (a, b);
        let same = reference::add(&q, a, b, r).is_ok() && fast::add(&q, a, b, d).is_ok() && r == d;
        if !same {
            bad += 1;
            if bad <= 3 {
                hprintln!("MISMATCH add case {}: {:?}, {} elements", case, q, n);
            }
        }
    }
    bad
}

fn random_shapes(
    counter: &Counter,
    ops: &mut Operands,
    out: &mut Outputs,
    rng: &mut Rng,
) -> (usize, usize) {
    let mut bad = 0;
    let mut deep_cases = 0;
    for case in 0..RANDOM_CASES {
        let deep = case % 25 == 24;
        let single = !deep && case % 8 == 3;
        let k = if deep {
            rng.pick(&[1, 3])
        } else if single {
            rng.usize(1, 8)
        } else {
            rng.pick(&[1, 1, 2, 3, 3, 5])
        };
        let kw = if single {
            rng.usize(1, 8)
        } else if !deep && rng.usize(0, 5) == 0 {
            rng.usize(1, 4)
        } else {
            k
        };
        let stride = rng.usize(1, 2);
        let grow = if deep { 4 } else { 8 };
        let in_h = rng.usize(k, k + grow);
        let in_w = rng.usize(kw, kw + grow);
        let in_c = if deep {
            rng.pick(&[132, 260, 300, 512])
        } else if single {
            1
        } else {
            rng.pick(&[1, 3, 4, 5, 7, 8, 9, 16, 17, 20, 48, 64])
        };
        let out_c = if deep {
            rng.pick(&[1, 2, 3, 5])
        } else {
            rng.pick(&[1, 2, 3, 4, 5, 7, 8, 13, 16])
        };
        let (pt, pb) = (rng.usize(0, k - 1), rng.usize(0, k - 1));
        let (pl, pr) = (rng.usize(0, kw - 1), rng.usize(0, kw - 1));
        let g = ConvGeometry {
            in_h,
            in_w,
            in_c,
            out_h: (in_h + pt + pb - k) / stride + 1,
            out_w: (in_w + pl + pr - kw) / stride + 1,
            out_c,
            kernel_h: k,
            kernel_w: kw,
            stride,
            pad_top: pt,
            pad_left: pl,
        };
        let out_zp = rng.zp();
        let relu = rng.usize(0, 1) == 0;
        let q = ConvQuant {
            in_zp: rng.zp(),
            out_zp,
            act_min: if relu { out_zp } else { -128 },
            act_max: 127,
        };
        let n_in = in_h * in_w * in_c;
        let n_w = out_c * k * kw * in_c;
        let side_c = rng.pick(&[1, 2, 4, 9]);
        let n_sin = in_h * in_w * side_c;
        let n_sw = out_c * k * kw * side_c;
        let with_side = case % 4 == 0 && !deep && !single;
        let (Some(input), Some(weights), Some(side_in), Some(side_w)) = (
            ops.input.get_mut(..n_in),
            ops.weights.get_mut(..n_w),
            ops.side_in.get_mut(..n_sin),
            ops.side_w.get_mut(..n_sw),
        ) else {
            hprintln!("case {} does not fit the buffers", case);
            bad += 1;
            continue;
        };
        rng.fill(input, -128);
        rng.fill(weights, -127);
        rng.fill(side_in, -128);
        rng.fill(side_w, -127);
        fill_params(rng, &mut ops.params, out_c, case % 10 == 0);
        for m in ops.side_m.chunks_exact_mut(4).take(out_c) {
            m.copy_from_slice(&(rng.range(0, i32::MAX as i64) as i32).to_le_bytes());
        }
        let side = SideOperand {
            input: side_in,
            in_c: side_c,
            in_zp: rng.zp(),
            weights: side_w,
            multipliers: I32Table(&ops.side_m),
        };
        let side = if with_side { Some(&side) } else { None };
        deep_cases += usize::from(deep);
        let params = ParamTable(&ops.params);
        match compare(counter, out, &g, &q, input, weights, params, side) {
            Ok(o) if o.dsp_ok && o.portable_ok => {}
            Ok(o) => {
                bad += 1;
                hprintln!(
                    "MISMATCH case {}: dsp ok {} portable ok {}; {:?} {:?} side {}",
                    case,
                    o.dsp_ok,
                    o.portable_ok,
                    g,
                    q,
                    with_side
                );
            }
            Err(e) => {
                bad += 1;
                hprintln!("ERROR case {}: {:?}; {:?} {:?}", case, e, g, q);
            }
        }
    }
    hprintln!(
        "random shapes: {} cases ({} deep), {} failures",
        RANDOM_CASES,
        deep_cases,
        bad
    );
    (RANDOM_CASES, bad)
}

/// Part 3: every convolution of the model, DSP vs portable. Returns the failures.
fn model_layers(counter: &Counter, ops: &mut Operands, out: &mut Outputs, rng: &mut Rng) -> usize {
    let model = match Model::from_bytes(BLOB) {
        Ok(m) => m,
        Err(e) => {
            hprintln!("model rejected: {:?}", e);
            return 1;
        }
    };
    let graph = model.graph();
    let section = model.weights();
    let mut bad = 0;
    let (mut macs_all, mut dsp_all, mut port_all) = (0u64, 0u64, 0u64);
    hprintln!("layer  shape (in -> out, k/s)           MACs   DSP instr  /MAC  portable  /MAC");
    for (i, op) in graph.ops.iter().enumerate() {
        let Op::Conv2d(c) = op else { continue };
        let (Some(t_in), Some(t_out)) = (graph.tensor(c.input), graph.tensor(i as u16 + 2)) else {
            bad += 1;
            continue;
        };
        let g = ConvGeometry {
            in_h: t_in.height as usize,
            in_w: t_in.width as usize,
            in_c: t_in.channels as usize,
            out_h: t_out.height as usize,
            out_w: t_out.width as usize,
            out_c: t_out.channels as usize,
            kernel_h: c.kernel_h as usize,
            kernel_w: c.kernel_w as usize,
            stride: c.stride as usize,
            pad_top: c.pad_top as usize,
            pad_left: c.pad_left as usize,
        };
        let q = ConvQuant {
            in_zp: t_in.quant.zero_point as i32,
            out_zp: t_out.quant.zero_point as i32,
            act_min: c.act_min as i32,
            act_max: c.act_max as i32,
        };
        let weights: Option<&[i8]> = c.weights.get(section).map(bytemuck_cast);
        let params = c.params.get(section).map(ParamTable);
        let n_in = g.in_h * g.in_w * g.in_c;
        let (Some(weights), Some(params), Some(input)) =
            (weights, params, ops.input.get_mut(..n_in))
        else {
            bad += 1;
            continue;
        };
        rng.fill(input, -128);
        let side_storage;
        let side = match &c.side {
            None => None,
            Some(sd) => {
                let (Some(st), Some(sw), Some(sm)) = (
                    graph.tensor(sd.input),
                    sd.weights.get(section).map(bytemuck_cast),
                    sd.multipliers.get(section),
                ) else {
                    bad += 1;
                    continue;
                };
                let n_sin = g.in_h * g.in_w * st.channels as usize;
                let Some(sin) = ops.side_in.get_mut(..n_sin) else {
                    bad += 1;
                    continue;
                };
                rng.fill(sin, -128);
                side_storage = SideOperand {
                    input: sin,
                    in_c: st.channels as usize,
                    in_zp: st.quant.zero_point as i32,
                    weights: sw,
                    multipliers: I32Table(sm),
                };
                Some(&side_storage)
            }
        };
        let side_c = side.map_or(0, |s| s.in_c);
        let macs =
            (g.out_h * g.out_w * g.out_c * g.kernel_h * g.kernel_w * (g.in_c + side_c)) as u64;
        match compare(counter, out, &g, &q, input, weights, params, side) {
            Ok(o) => {
                if !(o.dsp_ok && o.portable_ok) {
                    bad += 1;
                    hprintln!(
                        "MISMATCH op {}: dsp ok {} portable ok {}",
                        i,
                        o.dsp_ok,
                        o.portable_ok
                    );
                }
                macs_all += macs;
                dsp_all += o.dsp_insns;
                port_all += o.portable_insns;
                hprintln!(
                    "op {:2}  {:3}x{:3}x{:3} -> {:2}x{:2}x{:3} {}/{} {:9} {:10} {} {:10} {}",
                    i,
                    g.in_h,
                    g.in_w,
                    g.in_c + side_c,
                    g.out_h,
                    g.out_w,
                    g.out_c,
                    g.kernel_h,
                    g.stride,
                    macs,
                    o.dsp_insns,
                    Ratio(o.dsp_insns, macs),
                    o.portable_insns,
                    Ratio(o.portable_insns, macs)
                );
            }
            Err(e) => {
                bad += 1;
                hprintln!("ERROR op {}: {:?}", i, e);
            }
        }
    }
    hprintln!(
        "all convolutions: {} MACs, DSP {} instructions ({} /MAC), portable {} ({} /MAC)",
        macs_all,
        dsp_all,
        Ratio(dsp_all, macs_all),
        port_all,
        Ratio(port_all, macs_all)
    );
    hprintln!("FW kernels_conv_macs {}", macs_all);
    hprintln!(
        "FW kernels_conv_dsp_instr_per_mac {}",
        Ratio(dsp_all, macs_all)
    );
    hprintln!(
        "FW kernels_conv_portable_instr_per_mac {}",
        Ratio(port_all, macs_all)
    );

    // One whole inference with the default kernels (DSP convolutions, adds, observation).
    // SAFETY: the only reference to ARENA, taken once.
    let arena: &mut [u8] = unsafe { &mut *core::ptr::addr_of_mut!(ARENA) };
    let depth = match ops.input.get_mut(..96 * 160) {
        Some(d) => d,
        None => return bad + 1,
    };
    rng.fill(depth, -128);
    let obs = [[0.25f32; 9]; 15];
    let mut head = [0f32; 15 * 35];
    let mut head_ref = [0f32; 15 * 35];
    let t0 = counter.instructions();
    let r = model.run_with(Kernels::Fast, arena, depth, &obs, &mut head);
    let t1 = counter.instructions();
    let r_ref = model.run_with(Kernels::Reference, arena, depth, &obs, &mut head_ref);
    let t2 = counter.instructions();
    let same = r.is_ok()
        && r_ref.is_ok()
        && head
            .iter()
            .zip(&head_ref)
            .all(|(a, b)| a.to_bits() == b.to_bits());
    if !same {
        bad += 1;
        hprintln!(
            "MISMATCH whole inference: fast {:?} reference {:?}",
            r,
            r_ref
        );
    }
    hprintln!(
        "FW kernels_inference_dsp_instr_per_mac {}",
        Ratio(t1 - t0, model.macs())
    );
    hprintln!("FW kernels_inference_instructions {}", t1 - t0);
    hprintln!("FW kernels_inference_macs {}", model.macs());
    hprintln!("FW kernels_model_bytes {}", BLOB.len());
    hprintln!("FW kernels_model_arena_bytes {}", model.arena_bytes());
    hprintln!(
        "whole inference ({} MACs): fast kernels {} instructions ({} /MAC), reference {} ({} /MAC), heads equal {}",
        model.macs(),
        t1 - t0,
        Ratio(t1 - t0, model.macs()),
        t2 - t1,
        Ratio(t2 - t1, model.macs()),
        same
    );
    bad
}

fn bytemuck_cast(b: &[u8]) -> &[i8] {
    bytemuck::must_cast_slice(b)
}

/// `a / b` with two decimals, without floating-point formatting.
struct Ratio(u64, u64);

impl core::fmt::Display for Ratio {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let h = (self.0 * 100 + self.1 / 2).checked_div(self.1).unwrap_or(0);
        write!(f, "{}.{:02}", h / 100, h % 100)
    }
}

#[entry]
fn main() -> ! {
    let Some(cp) = cortex_m::Peripherals::take() else {
        board::exit(false)
    };
    let counter = Counter::start(cp.SYST);
    // SAFETY: the only references to OPERANDS and OUTPUTS, taken once in `main`, which never
    // returns.
    let (ops, out) = unsafe {
        (
            &mut *core::ptr::addr_of_mut!(OPERANDS),
            &mut *core::ptr::addr_of_mut!(OUTPUTS),
        )
    };
    let mut rng = Rng(0x006B_6572_6E65_6C73);
    hprintln!(
        "kernels: DSP instructions {}",
        if DSP_ENABLED { "on" } else { "off (models)" }
    );

    let insn_bad = check_instructions(&mut rng);
    hprintln!(
        "instructions: {} operand sets x 5 instructions, {} disagreements",
        INSN_CASES,
        insn_bad
    );
    let (_, shapes_bad) = random_shapes(&counter, ops, out, &mut rng);
    let adds_bad = random_adds(ops, out, &mut rng);
    hprintln!("random adds: {} cases, {} failures", ADD_CASES, adds_bad);
    let layers_bad = model_layers(&counter, ops, out, &mut rng);
    let ok = DSP_ENABLED && insn_bad == 0 && shapes_bad == 0 && adds_bad == 0 && layers_bad == 0;
    hprintln!(
        "FW kernels_random_shapes {} {}",
        RANDOM_CASES,
        if shapes_bad == 0 { "equal" } else { "MISMATCH" }
    );
    hprintln!(
        "FW kernels_random_adds {} {}",
        ADD_CASES,
        if adds_bad == 0 { "equal" } else { "MISMATCH" }
    );
    hprintln!("kernels: {}", if ok { "PASS" } else { "FAIL" });
    board::exit(ok)
}
