//! The DSP kernel (with the instruction models on the host) against the reference kernel,
//! byte for byte, on randomized shapes; the same shapes run in QEMU with the real
//! instructions (`tests/firmware/src/bin/kernels.rs`).

extern crate std;
use std::vec;
use std::vec::Vec;

use super::{dsp, stem};
use crate::nn::graph::{ChannelParams, I32Table, ParamTable};
use crate::nn::reference::{self, ConvGeometry, ConvQuant, KernelError, SideOperand};

fn bytes(rng: &mut fastrand::Rng, n: usize, lo: i8) -> Vec<i8> {
    (0..n).map(|_| rng.i8(lo..=127)).collect()
}

fn zp(rng: &mut fastrand::Rng) -> i32 {
    match rng.u8(0..4) {
        0 => -128,
        1 => 127,
        _ => rng.i32(-128..=127),
    }
}

fn params(rng: &mut fastrand::Rng, out_c: usize) -> Vec<u8> {
    let mut params = Vec::new();
    for _ in 0..out_c {
        let p = ChannelParams {
            bias: rng.i32(-(1 << 20)..(1 << 20)),
            multiplier: rng.i32((1 << 30)..=i32::MAX),
            shift: match rng.u8(0..10) {
                0 => crate::nn::requantize::SHIFT_MIN,
                1 => crate::nn::requantize::SHIFT_MAX,
                2 => rng.i32(0..=3),
                _ => rng.i32(-14..=-1),
            },
        };
        params.extend_from_slice(&p.to_le_bytes());
    }
    params
}

/// Side operand: input, channels, zero point, weights, multipliers.
type Side = (Vec<i8>, usize, i32, Vec<i8>, Vec<u8>);

type ConvFn = fn(
    &ConvGeometry,
    &ConvQuant,
    &[i8],
    &[i8],
    ParamTable<'_>,
    Option<&SideOperand<'_>>,
    &mut [i8],
) -> Result<(), KernelError>;

struct Case {
    g: ConvGeometry,
    q: ConvQuant,
    input: Vec<i8>,
    weights: Vec<i8>,
    params: Vec<u8>,
    side: Option<Side>,
}

fn random_case(rng: &mut fastrand::Rng, deep: bool) -> Case {
    let k = if deep {
        [1usize, 3][rng.usize(0..2)]
    } else {
        [1usize, 1, 3, 3, 5, 2][rng.usize(0..6)]
    };
    let kw = if !deep && rng.u8(0..6) == 0 {
        rng.usize(1..=4)
    } else {
        k
    };
    let stride = rng.usize(1..=2);
    let in_h = rng.usize(k..k + 9);
    let in_w = rng.usize(kw..kw + 9);
    let in_c = if deep {
        [132usize, 260, 300, 512][rng.usize(0..4)]
    } else {
        [1usize, 3, 4, 5, 8, 9, 16, 20, 48][rng.usize(0..9)]
    };
    let out_c = [1usize, 2, 3, 4, 5, 7, 8, 13][rng.usize(0..8)];
    let (pt, pb) = (rng.usize(0..k), rng.usize(0..k));
    let (pl, pr) = (rng.usize(0..kw), rng.usize(0..kw));
    let out_h = (in_h + pt + pb - k) / stride + 1;
    let out_w = (in_w + pl + pr - kw) / stride + 1;
    let g = ConvGeometry {
        in_h,
        in_w,
        in_c,
        out_h,
        out_w,
        out_c,
        kernel_h: k,
        kernel_w: kw,
        stride,
        pad_top: pt,
        pad_left: pl,
    };
    let out_zp = zp(rng);
    let relu = rng.bool();
    let q = ConvQuant {
        in_zp: zp(rng),
        out_zp,
        act_min: if relu { out_zp } else { -128 },
        act_max: 127,
    };
    let params = params(rng, out_c);
    let side = if rng.u8(0..4) == 0 {
        let sc = [1usize, 2, 4, 9][rng.usize(0..4)];
        Some((
            bytes(rng, in_h * in_w * sc, -128),
            sc,
            zp(rng),
            bytes(rng, out_c * k * kw * sc, -127),
            (0..out_c)
                .flat_map(|_| rng.i32(0..=i32::MAX).to_le_bytes())
                .collect(),
        ))
    } else {
        None
    };
    Case {
        input: bytes(rng, in_h * in_w * in_c, -128),
        weights: bytes(rng, out_c * k * kw * in_c, -127),
        g,
        q,
        params,
        side,
    }
}

fn run(c: &Case, kernel: ConvFn) -> Result<Vec<i8>, KernelError> {
    let side = c
        .side
        .as_ref()
        .map(|(input, in_c, in_zp, weights, m)| SideOperand {
            input,
            in_c: *in_c,
            in_zp: *in_zp,
            weights,
            multipliers: I32Table(m),
        });
    let mut out = vec![0x55i8; c.g.out_h * c.g.out_w * c.g.out_c];
    kernel(
        &c.g,
        &c.q,
        &c.input,
        &c.weights,
        ParamTable(&c.params),
        side.as_ref(),
        &mut out,
    )?;
    Ok(out)
}

/// One output row of `out_w` pixels, `in_c` channels, a `k x k` kernel, 3 output channels, no
/// padding or side input: every run length and depth tail of a kernel.
fn row_case(rng: &mut fastrand::Rng, in_c: usize, k: usize, out_w: usize) -> Case {
    let mut c = random_case(rng, false);
    c.g = ConvGeometry {
        in_h: k,
        in_w: out_w + k - 1,
        in_c,
        out_h: 1,
        out_w,
        out_c: 3,
        kernel_h: k,
        kernel_w: k,
        stride: 1,
        pad_top: 0,
        pad_left: 0,
    };
    c.input = bytes(rng, k * (out_w + k - 1) * in_c, -128);
    c.weights = bytes(rng, 3 * k * k * in_c, -127);
    c.side = None;
    c.params = params(rng, 3);
    c
}

#[test]
fn dsp_equals_reference_on_random_shapes() {
    let mut rng = fastrand::Rng::with_seed(0xD5B);
    let mut outputs = 0usize;
    let mut distinct = std::collections::BTreeSet::new();
    let mut skipped = 0;
    for case in 0..400 {
        let c = random_case(&mut rng, case % 20 == 19);
        let want = run(&c, reference::conv2d).unwrap();
        let side = c.side.as_ref().map(|(i, sc, z, w, m)| SideOperand {
            input: i,
            in_c: *sc,
            in_zp: *z,
            weights: w,
            multipliers: I32Table(m),
        });
        if !dsp::supports(&c.g, side.as_ref()) {
            // Only a deep 3x3 with a side input; the dispatcher takes the portable path.
            assert_eq!(run(&c, dsp::conv2d), Err(KernelError::Shape));
            assert_eq!(run(&c, crate::nn::fast::conv2d).unwrap(), want);
            skipped += 1;
            continue;
        }
        let got = run(&c, dsp::conv2d).unwrap();
        assert_eq!(
            got,
            want,
            "case {case}: {:?} {:?} side {}",
            c.g,
            c.q,
            c.side.is_some()
        );
        outputs += want.len();
        distinct.extend(want.iter().copied());
    }
    assert!(skipped < 10, "{skipped}");
    assert!(outputs > 20_000, "{outputs}");
    assert!(distinct.len() > 200, "{}", distinct.len());
}

#[test]
fn every_run_length_and_depth_tail() {
    // 1-3 leftover pixels, depth % 8 in 0..8, 4 / 2 / 1 pixels per buffer.
    let mut rng = fastrand::Rng::with_seed(7);
    let shapes = [
        (1, 3),
        (2, 3),
        (3, 1),
        (4, 1),
        (8, 1),
        (12, 3),
        (130, 3),
        (260, 3),
        (511, 3),
    ];
    check_row_cases(&mut rng, dsp::conv2d, &shapes, 6);
}

/// `kernel` equals the reference on one output row of every width `1..=max_w` for each
/// `(in_c, k)`: every run length and leftover pixel count against every depth tail.
fn check_row_cases(
    rng: &mut fastrand::Rng,
    kernel: ConvFn,
    shapes: &[(usize, usize)],
    max_w: usize,
) {
    for &(in_c, k) in shapes {
        for out_w in 1..=max_w {
            let c = row_case(rng, in_c, k, out_w);
            let want = run(&c, reference::conv2d).unwrap();
            assert_eq!(
                run(&c, kernel).unwrap(),
                want,
                "in_c {in_c} k {k} out_w {out_w}"
            );
        }
    }
}

#[test]
fn depth_limit_is_reported_not_exceeded() {
    let mut rng = fastrand::Rng::with_seed(9);
    let mut c = random_case(&mut rng, false);
    let in_c = dsp::MAX_DEPTH + 1;
    c.g = ConvGeometry {
        in_h: 1,
        in_w: 1,
        in_c,
        out_h: 1,
        out_w: 1,
        out_c: 1,
        kernel_h: 1,
        kernel_w: 1,
        stride: 1,
        pad_top: 0,
        pad_left: 0,
    };
    c.input = bytes(&mut rng, in_c, -128);
    c.weights = bytes(&mut rng, in_c, -127);
    c.params = params(&mut rng, 1);
    c.side = None;
    assert!(!dsp::supports(&c.g, None));
    assert_eq!(run(&c, dsp::conv2d), Err(KernelError::Shape));
    // The dispatching kernel still answers (portable path).
    assert_eq!(
        run(&c, crate::nn::fast::conv2d).unwrap(),
        run(&c, reference::conv2d).unwrap()
    );
    c.g.in_c = dsp::MAX_DEPTH;
    c.input.truncate(dsp::MAX_DEPTH);
    c.weights.truncate(dsp::MAX_DEPTH);
    assert!(dsp::supports(&c.g, None));
    assert_eq!(
        run(&c, dsp::conv2d).unwrap(),
        run(&c, reference::conv2d).unwrap()
    );
}

#[cfg(target_arch = "x86_64")]
#[test]
fn avx2_equals_reference_on_random_shapes() {
    use super::x86;
    if !x86::available() {
        std::eprintln!("no AVX2 on this CPU: the dispatcher runs the portable kernel");
        return;
    }
    let mut rng = fastrand::Rng::with_seed(0xA7C2);
    let mut outputs = 0usize;
    let mut distinct = std::collections::BTreeSet::new();
    for case in 0..400 {
        let c = random_case(&mut rng, case % 20 == 19);
        let want = run(&c, reference::conv2d).unwrap();
        let got = run(&c, x86::conv2d).unwrap();
        assert_eq!(
            got,
            want,
            "case {case}: {:?} {:?} side {}",
            c.g,
            c.q,
            c.side.is_some()
        );
        assert_eq!(run(&c, crate::nn::fast::conv2d).unwrap(), want);
        outputs += want.len();
        distinct.extend(want.iter().copied());
    }
    assert!(outputs > 20_000, "{outputs}");
    assert!(distinct.len() > 200, "{}", distinct.len());
    // Every depth tail (depth % 16) and every run length (1-4 pixels, and leftovers).
    let shapes = [
        (1, 3),
        (1, 5),
        (3, 1),
        (7, 1),
        (9, 3),
        (16, 1),
        (17, 1),
        (33, 3),
    ];
    check_row_cases(&mut rng, x86::conv2d, &shapes, 9);
    // Too deep: refused here, answered by the dispatcher's portable path.
    let mut c = random_case(&mut rng, false);
    c.g = ConvGeometry {
        in_h: 1,
        in_w: 1,
        in_c: x86::MAX_DEPTH + 1,
        out_h: 1,
        out_w: 1,
        out_c: 1,
        kernel_h: 1,
        kernel_w: 1,
        stride: 1,
        pad_top: 0,
        pad_left: 0,
    };
    c.input = bytes(&mut rng, x86::MAX_DEPTH + 1, -128);
    c.weights = bytes(&mut rng, x86::MAX_DEPTH + 1, -127);
    c.params = params(&mut rng, 1);
    c.side = None;
    assert!(!x86::supports(&c.g, None));
    assert_eq!(run(&c, x86::conv2d), Err(KernelError::Shape));
    assert_eq!(
        run(&c, crate::nn::fast::conv2d).unwrap(),
        run(&c, reference::conv2d).unwrap()
    );
    let mut short = random_case(&mut rng, false);
    short.input.pop();
    assert_eq!(run(&short, x86::conv2d), Err(KernelError::Shape));
}

#[test]
fn inconsistent_slices_are_typed_errors() {
    let mut rng = fastrand::Rng::with_seed(11);
    let mut c = random_case(&mut rng, false);
    c.input.pop();
    assert_eq!(run(&c, dsp::conv2d), Err(KernelError::Shape));
}

#[cfg(target_arch = "x86_64")]
#[test]
fn avx2_add_equals_reference_where_it_applies() {
    use super::x86;
    use crate::nn::reference::{add_operand, AddQuant};
    use crate::nn::requantize::Requant;
    if !x86::available() {
        std::eprintln!("no AVX2 on this CPU: the residual add runs the portable kernel");
        return;
    }
    let mut rng = fastrand::Rng::with_seed(0xADD2);
    let (mut taken, mut refused) = (0, 0);
    for case in 0..300 {
        // Lengths around the 8-element step; output factors on both sides of 0.5.
        let n = rng.usize(0..70);
        let (a, b) = (bytes(&mut rng, n, -128), bytes(&mut rng, n, -128));
        let so = if case % 10 == 9 {
            1e-6
        } else {
            0.01 + 2.0 * rng.f32()
        };
        let Some([ma, mb, mo]) =
            crate::blob::add_multipliers(0.01 + rng.f32(), 0.01 + rng.f32(), so)
        else {
            continue;
        };
        let out_zp = zp(&mut rng);
        let act_min = if rng.bool() { out_zp.max(-128) } else { -128 };
        let q = AddQuant {
            a_zp: zp(&mut rng),
            b_zp: zp(&mut rng),
            out_zp,
            a: ma,
            b: mb,
            out: mo,
            act_min,
            act_max: 127,
        };
        let table = |zp: i32, m: (i32, i32)| -> [i32; 256] {
            core::array::from_fn(|v| add_operand(v as u8 as i8, zp, m))
        };
        let (ta, tb) = (table(q.a_zp, q.a), table(q.b_zp, q.b));
        let rq = Requant::new(0, q.out.0, q.out.1, q.out_zp, (q.act_min, q.act_max));
        let mut got = vec![0x55i8; n];
        if !x86::add(&ta, &tb, &rq, &a, &b, &mut got) {
            assert!(
                got.iter().all(|&v| v == 0x55),
                "case {case}: refused but wrote"
            );
            refused += 1;
            continue;
        }
        taken += 1;
        let mut want = vec![0i8; n];
        reference::add(&q, &a, &b, &mut want).unwrap();
        assert_eq!(got, want, "case {case}: {q:?}");
    }
    // Most cases take the vector path; the output factors above 0.5 do not.
    assert!(
        taken > 200 && refused > 10,
        "taken {taken}, refused {refused}"
    );
    // Unequal lengths are refused.
    let t = [0i32; 256];
    let rq = Requant::new(0, 1 << 30, -1, 0, (-128, 127));
    assert!(!x86::add(&t, &t, &rq, &[0; 9], &[0; 8], &mut [0; 9]));
}

/// A random single-input-channel case: kernels 1x1 to 8x8 (square and not), strides 1 and 2,
/// any padding, up to 32 output channels, widths 1 to 24 (every run length).
fn stem_case(rng: &mut fastrand::Rng) -> Case {
    let mut c = random_case(rng, false);
    let (kh, kw) = (rng.usize(1..=8), rng.usize(1..=8));
    let stride = rng.usize(1..=2);
    let (in_h, in_w) = (rng.usize(kh..kh + 12), rng.usize(kw..kw + 24));
    let (pt, pb) = (rng.usize(0..kh), rng.usize(0..kh));
    let (pl, pr) = (rng.usize(0..kw), rng.usize(0..kw));
    let out_c = [1usize, 2, 3, 4, 5, 8, 13, 16, 32][rng.usize(0..9)];
    c.g = ConvGeometry {
        in_h,
        in_w,
        in_c: 1,
        out_h: (in_h + pt + pb - kh) / stride + 1,
        out_w: (in_w + pl + pr - kw) / stride + 1,
        out_c,
        kernel_h: kh,
        kernel_w: kw,
        stride,
        pad_top: pt,
        pad_left: pl,
    };
    c.input = bytes(rng, in_h * in_w, -128);
    c.weights = bytes(rng, out_c * kh * kw, -127);
    c.params = params(rng, out_c);
    c.side = None;
    c
}

#[test]
fn stem_equals_reference_on_random_shapes() {
    let mut rng = fastrand::Rng::with_seed(0x57E3);
    let mut outputs = 0usize;
    for case in 0..600 {
        let c = stem_case(&mut rng);
        assert!(stem::supports(&c.g, None), "case {case}: {:?}", c.g);
        let want = run(&c, reference::conv2d).unwrap();
        assert_eq!(
            run(&c, stem::conv2d).unwrap(),
            want,
            "case {case}: {:?} {:?}",
            c.g,
            c.q
        );
        outputs += want.len();
    }
    assert!(outputs > 100_000, "{outputs}");
}

#[test]
fn stem_on_the_depth_stems() {
    // The shipped stems: 96x160 depth, 5x5 stride 2 pad 2, 8 and 16 channels (and stride 1).
    let mut rng = fastrand::Rng::with_seed(0x57E4);
    for (out_c, stride) in [(8, 2), (16, 2), (4, 1)] {
        let mut c = stem_case(&mut rng);
        let (out_h, out_w) = ((96 + 4 - 5) / stride + 1, (160 + 4 - 5) / stride + 1);
        c.g = ConvGeometry {
            in_h: 96,
            in_w: 160,
            in_c: 1,
            out_h,
            out_w,
            out_c,
            kernel_h: 5,
            kernel_w: 5,
            stride,
            pad_top: 2,
            pad_left: 2,
        };
        c.input = bytes(&mut rng, 96 * 160, -128);
        c.weights = bytes(&mut rng, out_c * 25, -127);
        c.params = params(&mut rng, out_c);
        assert!(stem::supports(&c.g, None));
        assert_eq!(
            run(&c, stem::conv2d).unwrap(),
            run(&c, reference::conv2d).unwrap(),
            "{out_c} channels, stride {stride}"
        );
    }
}

#[test]
fn stem_refuses_what_it_does_not_take() {
    let mut rng = fastrand::Rng::with_seed(0x57E5);
    let mut c = stem_case(&mut rng);
    // Two input channels, a 9-wide kernel, stride 3: not this kernel's, a typed error.
    for edit in 0..3 {
        let mut d = stem_case(&mut rng);
        match edit {
            0 => {
                d.g.in_c = 2;
                d.input = bytes(&mut rng, d.g.in_h * d.g.in_w * 2, -128);
                d.weights = bytes(&mut rng, d.g.out_c * d.g.kernel_h * d.g.kernel_w * 2, -127);
            }
            1 => {
                d.g.kernel_w = 9;
                d.g.in_w = d.g.in_w.max(9);
                d.g.out_w = d.g.in_w - 9 + 1;
                d.g.pad_left = 0;
                d.input = bytes(&mut rng, d.g.in_h * d.g.in_w, -128);
                d.weights = bytes(&mut rng, d.g.out_c * d.g.kernel_h * 9, -127);
                d.g.out_h = (d.g.in_h - d.g.kernel_h) / d.g.stride + 1;
                d.g.pad_top = 0;
            }
            _ => {
                d.g.stride = 3;
                d.g.pad_top = 0;
                d.g.pad_left = 0;
                d.g.out_h = (d.g.in_h - d.g.kernel_h) / 3 + 1;
                d.g.out_w = (d.g.in_w - d.g.kernel_w) / 3 + 1;
            }
        }
        assert!(!stem::supports(&d.g, None), "edit {edit}");
        assert!(run(&d, reference::conv2d).is_ok(), "edit {edit}");
        assert_eq!(
            run(&d, stem::conv2d),
            Err(KernelError::Shape),
            "edit {edit}"
        );
    }
    // Inconsistent slices: the geometry check answers first.
    c.input.pop();
    assert_eq!(run(&c, stem::conv2d), Err(KernelError::Shape));
}

/// The split head convolution of a 3 x 5 grid (15 pixels: three runs of four, one of three),
/// as both shipped networks have it: with the full clamp the short run goes through the
/// four-pixel block with an empty lane, with a ReLU of another zero point through the Rust
/// path; both equal the reference byte for byte, for random weights and zero points.
#[test]
fn split_head_short_run_equals_reference() {
    let mut rng = fastrand::Rng::with_seed(0x5B17);
    for case in 0..24 {
        let (in_c, out_c, sc) = ([64usize, 96][case % 2], [35usize, 192, 5][case % 3], 9);
        let g = ConvGeometry {
            in_h: 3,
            in_w: 5,
            in_c,
            out_h: 3,
            out_w: 5,
            out_c,
            kernel_h: 1,
            kernel_w: 1,
            stride: 1,
            pad_top: 0,
            pad_left: 0,
        };
        let out_zp = if case % 4 == 3 { 7 } else { zp(&mut rng) };
        let relu = case % 4 != 0;
        let q = ConvQuant {
            in_zp: zp(&mut rng),
            out_zp,
            act_min: if relu && case % 4 == 3 { out_zp } else { -128 },
            act_max: 127,
        };
        let mut params = Vec::new();
        for _ in 0..out_c {
            let p = ChannelParams {
                bias: rng.i32(-(1 << 16)..(1 << 16)),
                multiplier: rng.i32((1 << 30)..=i32::MAX),
                shift: rng.i32(-12..=-1),
            };
            params.extend_from_slice(&p.to_le_bytes());
        }
        let c = Case {
            input: bytes(&mut rng, 15 * in_c, -128),
            weights: bytes(&mut rng, out_c * in_c, -127),
            g,
            q,
            params,
            side: Some((
                bytes(&mut rng, 15 * sc, -128),
                sc,
                zp(&mut rng),
                bytes(&mut rng, out_c * sc, -127),
                (0..out_c)
                    .flat_map(|_| rng.i32(1 << 20..1 << 28).to_le_bytes())
                    .collect(),
            )),
        };
        let want = run(&c, reference::conv2d).unwrap();
        assert_eq!(run(&c, dsp::conv2d).unwrap(), want, "case {case}");
        assert_eq!(
            run(&c, crate::nn::fast::conv2d).unwrap(),
            want,
            "case {case}"
        );
    }
}
