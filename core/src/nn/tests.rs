//! Exact-equality tests of the fast kernels against the reference on randomized shapes, the
//! executor on a synthetic model, and hostile blobs.

extern crate std;
use std::vec;
use std::vec::Vec;

use crate::blob::{write_into, BlobError, Model, PREFIX_BYTES};
use crate::nn::exec::{Kernels, RunError};
use crate::nn::graph::{ChannelParams, I32Table, ParamTable, CHANNEL_PARAMS_BYTES};
use crate::nn::reference::{AddQuant, ConvGeometry, ConvQuant, KernelError, SideOperand};
use crate::nn::requantize::{SHIFT_MAX, SHIFT_MIN};
use crate::nn::synth::{tiny_model, TINY_WEIGHTS_BYTES};
use crate::nn::{fast, reference};

fn rand_i8s(rng: &mut fastrand::Rng, n: usize, lo: i8) -> Vec<i8> {
    (0..n).map(|_| rng.i8(lo..=127)).collect()
}

fn extreme_zp(rng: &mut fastrand::Rng) -> i32 {
    match rng.u8(0..4) {
        0 => -128,
        1 => 127,
        _ => rng.i32(-128..=127),
    }
}

fn params_bytes(rng: &mut fastrand::Rng, n: usize, extreme: bool) -> Vec<u8> {
    let mut out = Vec::new();
    for _ in 0..n {
        let p = ChannelParams {
            bias: rng.i32(-(1 << 20)..(1 << 20)),
            multiplier: rng.i32((1 << 30)..=i32::MAX),
            shift: if extreme {
                if rng.bool() {
                    SHIFT_MIN
                } else {
                    SHIFT_MAX
                }
            } else {
                rng.i32(-14..=2)
            },
        };
        out.extend_from_slice(&p.to_le_bytes());
    }
    out
}

#[test]
fn conv_fast_equals_reference_on_random_shapes() {
    let mut rng = fastrand::Rng::with_seed(0xC0DE);
    let mut nonzero_outputs = 0usize;
    let mut saturated = 0usize;
    for case in 0..400 {
        let k = [1usize, 1, 2, 3, 3, 5, 7][rng.usize(0..7)];
        let kw = if rng.u8(0..5) == 0 {
            rng.usize(1..=4)
        } else {
            k
        };
        let stride = rng.usize(1..=2);
        let in_h = rng.usize(k.max(1)..k + 12);
        let in_w = rng.usize(kw.max(1)..kw + 12);
        let in_c = [1usize, 3, 5, 7, 9, 16, 17][rng.usize(0..7)];
        let out_c = [1usize, 2, 3, 4, 5, 7, 8, 13][rng.usize(0..8)];
        let pad_top = rng.usize(0..k);
        let pad_bottom = rng.usize(0..k);
        let pad_left = rng.usize(0..kw);
        let pad_right = rng.usize(0..kw);
        let out_h = (in_h + pad_top + pad_bottom - k) / stride + 1;
        let out_w = (in_w + pad_left + pad_right - kw) / stride + 1;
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
            pad_top,
            pad_left,
        };
        let relu = rng.bool();
        let out_zp = extreme_zp(&mut rng);
        let q = ConvQuant {
            in_zp: extreme_zp(&mut rng),
            out_zp,
            act_min: if relu { out_zp } else { -128 },
            act_max: 127,
        };
        let input = rand_i8s(&mut rng, in_h * in_w * in_c, -128);
        let weights = rand_i8s(&mut rng, out_c * k * kw * in_c, -127);
        let extreme = case % 10 == 0;
        let params = params_bytes(&mut rng, out_c, extreme);
        let side_c = [1usize, 2, 9][rng.usize(0..3)];
        let side_in = rand_i8s(&mut rng, in_h * in_w * side_c, -128);
        let side_w = rand_i8s(&mut rng, out_c * k * kw * side_c, -127);
        let side_m: Vec<u8> = (0..out_c)
            .flat_map(|_| rng.i32(0..=i32::MAX).to_le_bytes())
            .collect();
        let side = SideOperand {
            input: &side_in,
            in_c: side_c,
            in_zp: extreme_zp(&mut rng),
            weights: &side_w,
            multipliers: I32Table(&side_m),
        };
        let with_side = case % 3 == 0;
        let side_arg = if with_side { Some(&side) } else { None };
        let n = out_h * out_w * out_c;
        let mut a = vec![0i8; n];
        let mut b = vec![1i8; n];
        reference::conv2d(
            &g,
            &q,
            &input,
            &weights,
            ParamTable(&params),
            side_arg,
            &mut a,
        )
        .unwrap();
        fast::conv2d(
            &g,
            &q,
            &input,
            &weights,
            ParamTable(&params),
            side_arg,
            &mut b,
        )
        .unwrap();
        assert_eq!(a, b, "case {case}: {g:?} {q:?} side {with_side}");
        nonzero_outputs += a.iter().filter(|&&v| v as i32 != q.out_zp).count();
        saturated += a.iter().filter(|&&v| v == 127 || v == -128).count();
    }
    // The random cases exercise both ordinary values and saturation.
    assert!(nonzero_outputs > 10_000, "{nonzero_outputs}");
    assert!(saturated > 1_000, "{saturated}");
}

#[test]
fn conv_rejects_inconsistent_slices() {
    let g = ConvGeometry {
        in_h: 4,
        in_w: 4,
        in_c: 2,
        out_h: 4,
        out_w: 4,
        out_c: 3,
        kernel_h: 3,
        kernel_w: 3,
        stride: 1,
        pad_top: 1,
        pad_left: 1,
    };
    let q = ConvQuant {
        in_zp: 0,
        out_zp: 0,
        act_min: -128,
        act_max: 127,
    };
    let params = [0u8; 3 * CHANNEL_PARAMS_BYTES];
    let mut out = [0i8; 48];
    let input = [0i8; 32];
    let w = [0i8; 54];
    for kernel in [reference::conv2d, fast::conv2d] {
        assert!(kernel(
            &g,
            &q,
            &input[..31],
            &w,
            ParamTable(&params),
            None,
            &mut out
        )
        .is_err());
        assert!(kernel(
            &g,
            &q,
            &input,
            &w[..53],
            ParamTable(&params),
            None,
            &mut out
        )
        .is_err());
        assert!(kernel(
            &g,
            &q,
            &input,
            &w,
            ParamTable(&params[..30]),
            None,
            &mut out
        )
        .is_err());
        assert!(kernel(
            &g,
            &q,
            &input,
            &w,
            ParamTable(&params),
            None,
            &mut out[..47]
        )
        .is_err());
        let bad_q = ConvQuant { in_zp: 300, ..q };
        assert!(kernel(&g, &bad_q, &input, &w, ParamTable(&params), None, &mut out).is_err());
        let bad_g = ConvGeometry { stride: 0, ..g };
        assert!(kernel(&bad_g, &q, &input, &w, ParamTable(&params), None, &mut out).is_err());
        kernel(&g, &q, &input, &w, ParamTable(&params), None, &mut out).unwrap();
    }
}

#[test]
fn conv_geometry_never_panics() {
    let q = ConvQuant {
        in_zp: 0,
        out_zp: 0,
        act_min: -128,
        act_max: 127,
    };
    let params = [0u8; 4 * CHANNEL_PARAMS_BYTES];
    // Before: `in_h + 2 * pad_top + kernel_h` overflowed (debug panic) for an empty input.
    let g = ConvGeometry {
        in_h: usize::MAX,
        in_w: 0,
        in_c: 1,
        out_h: 1,
        out_w: 1,
        out_c: 1,
        kernel_h: 3,
        kernel_w: 3,
        stride: 1,
        pad_top: 2,
        pad_left: 1,
    };
    let mut out = [0i8; 1];
    for kernel in [reference::conv2d, fast::conv2d] {
        let r = kernel(&g, &q, &[], &[0; 9], ParamTable(&params), None, &mut out);
        assert_eq!(r, Err(KernelError::Shape));
    }
    // Any geometry, including extreme and zero extents: a typed error or success.
    let pick = [
        0,
        1,
        2,
        3,
        4,
        255,
        256,
        usize::MAX / 2,
        usize::MAX - 1,
        usize::MAX,
    ];
    let mut rng = fastrand::Rng::with_seed(0x6E0);
    let input = [1i8; 64];
    let w = [1i8; 64];
    let mut out = [0i8; 64];
    for _ in 0..5000 {
        let mut f = || pick[rng.usize(..pick.len())];
        let g = ConvGeometry {
            in_h: f(),
            in_w: f(),
            in_c: f(),
            out_h: f(),
            out_w: f(),
            out_c: f(),
            kernel_h: f(),
            kernel_w: f(),
            stride: f(),
            pad_top: f(),
            pad_left: f(),
        };
        let (ni, nw, no) = (rng.usize(..=64), rng.usize(..=64), rng.usize(..=64));
        for kernel in [reference::conv2d, fast::conv2d] {
            let _ = kernel(
                &g,
                &q,
                &input[..ni],
                &w[..nw],
                ParamTable(&params),
                None,
                &mut out[..no],
            );
        }
    }
}

#[test]
fn oversized_tensors_are_rejected() {
    let blob = tiny_blob(3, 1);
    let model = Model::from_bytes(&blob).unwrap();
    let mut graph = model.graph().clone();
    // 4096 x 4096 x 2 = 32 MiB: below the old 2 GiB limit, above MAX_TENSOR_BYTES.
    let t = &mut graph.tensors[2];
    (t.height, t.width, t.channels) = (4096, 4096, 2);
    assert_eq!(
        graph.validate(model.weights()),
        Err(crate::nn::graph::GraphError::BadShape { tensor: 2 })
    );
}

#[test]
fn builder_weight_count_and_macs_do_not_overflow() {
    assert_eq!(crate::blob::weight_count(3, 3, 3, 8), Ok(216));
    assert_eq!(
        crate::blob::weight_count(usize::MAX, 2, 1, 1),
        Err(BlobError::BadArgument)
    );
    // `macs` of an unvalidated graph: 65535^3 outputs x 255^2 taps x 65535 channels is
    // beyond u64 (a debug overflow panic before).
    let blob = tiny_blob(3, 1);
    let model = Model::from_bytes(&blob).unwrap();
    let mut graph = model.graph().clone();
    for t in graph.tensors.iter_mut() {
        (t.height, t.width, t.channels) = (u16::MAX, u16::MAX, u16::MAX);
    }
    for op in graph.ops.iter_mut() {
        if let crate::nn::graph::Op::Conv2d(c) = op {
            (c.kernel_h, c.kernel_w) = (255, 255);
        }
    }
    assert_eq!(graph.macs(), u64::MAX);
    assert!(graph.parameters() > 0);
}

#[test]
fn blob_writer_copies_exactly() {
    let mut dst = [0u8; 3];
    assert_eq!(
        crate::blob::copy_exact(&mut dst, &[1, 2]),
        Err(BlobError::BadArgument)
    );
    assert_eq!(
        crate::blob::copy_exact(&mut dst[..2], &[1, 2, 3]),
        Err(BlobError::BadArgument)
    );
    crate::blob::copy_exact(&mut dst, &[1, 2, 3]).unwrap();
    assert_eq!(dst, [1, 2, 3]);
    // The writer still round-trips, and a larger buffer is written only up to the blob.
    let blob = tiny_blob(3, 1);
    let model = Model::from_bytes(&blob).unwrap();
    let mut out = vec![0xAAu8; blob.len() + 7];
    let n = write_into(&mut out, model.graph(), model.weights()).unwrap();
    assert_eq!(&out[..n], &blob[..]);
}

#[test]
fn add_rejects_bad_quantization() {
    let good = AddQuant {
        a_zp: 0,
        b_zp: 0,
        out_zp: 0,
        a: (1 << 30, 0),
        b: (1 << 30, 0),
        out: (1 << 30, 0),
        act_min: -128,
        act_max: 127,
    };
    let bad = [
        AddQuant { a_zp: 200, ..good },
        AddQuant { b_zp: -129, ..good },
        AddQuant {
            out_zp: 128,
            ..good
        },
        AddQuant {
            act_min: 5,
            act_max: 4,
            ..good
        },
    ];
    let (a, b) = ([1i8; 8], [2i8; 8]);
    let mut out = [0i8; 8];
    for kernel in [reference::add, fast::add] {
        kernel(&good, &a, &b, &mut out).unwrap();
        for q in &bad {
            assert_eq!(kernel(q, &a, &b, &mut out), Err(KernelError::Quant));
        }
    }
    // The element helper is total even for parameters `check` rejects (no `clamp` panic).
    let _ = reference::add_element(1, 2, &bad[3]);
}

/// The tabulated add equals the reference on every pair of input values, for random scales
/// and zero points and for the extreme shifts.
#[test]
fn add_fast_equals_reference_on_every_input_pair() {
    let mut rng = fastrand::Rng::with_seed(0xADD2);
    let all: Vec<i8> = (0..=255u8).map(|v| v as i8).collect();
    let a: Vec<i8> = all
        .iter()
        .flat_map(|&x| std::iter::repeat_n(x, 256))
        .collect();
    let b: Vec<i8> = (0..256).flat_map(|_| all.iter().copied()).collect();
    for case in 0..12 {
        let (sa, sb, so) = match case {
            0 => (1e-6, 1e-6, 1e3), // tiny factors: shifts near SHIFT_MIN
            1 => (1.0, 1e-5, 1e-4), // one input almost vanishes
            2 => (1.0, 1.0, 1e-6),  // output multiplier above 0.5: the 64-bit shift path
            3 => (1.0, 1.0, 1e-9),  // ... and large enough to saturate the i32 result
            _ => (
                0.001 + rng.f32(),
                0.001 + rng.f32(),
                0.001 + 2.0 * rng.f32(),
            ),
        };
        let Some([ma, mb, mo]) = crate::blob::add_multipliers(sa, sb, so) else {
            continue;
        };
        // The fixed cases keep the whole output range; the random ones also clamp (ReLU, a
        // narrower range) with extreme zero points.
        let out_zp = if case < 4 { 0 } else { extreme_zp(&mut rng) };
        let act_min = if case >= 4 && rng.bool() && out_zp < 67 {
            out_zp
        } else {
            -128
        };
        let act_max = if case >= 4 && rng.bool() && act_min < 67 {
            act_min + 60
        } else {
            127
        };
        let q = AddQuant {
            a_zp: extreme_zp(&mut rng),
            b_zp: extreme_zp(&mut rng),
            out_zp,
            a: ma,
            b: mb,
            out: mo,
            act_min,
            act_max,
        };
        let mut x = vec![0i8; a.len()];
        let mut y = vec![0i8; a.len()];
        reference::add(&q, &a, &b, &mut x).unwrap();
        fast::add(&q, &a, &b, &mut y).unwrap();
        assert_eq!(x, y, "case {case}: {q:?}");
        // The fixed cases 1-3 are not constant (case 0's output factor rounds to 0: it is).
        if (1..4).contains(&case) {
            assert!(x.iter().min() < x.iter().max(), "case {case}");
        }
    }
}

#[test]
fn add_fast_equals_reference() {
    let mut rng = fastrand::Rng::with_seed(0xADD);
    for _ in 0..300 {
        let n = rng.usize(1..300);
        let a = rand_i8s(&mut rng, n, -128);
        let b = rand_i8s(&mut rng, n, -128);
        let sa = 0.001 + rng.f32();
        let sb = 0.001 + rng.f32();
        let so = 0.001 + 2.0 * rng.f32();
        let [ma, mb, mo] = crate::blob::add_multipliers(sa, sb, so).unwrap();
        let out_zp = extreme_zp(&mut rng);
        let q = AddQuant {
            a_zp: extreme_zp(&mut rng),
            b_zp: extreme_zp(&mut rng),
            out_zp,
            a: ma,
            b: mb,
            out: mo,
            act_min: if rng.bool() { out_zp } else { -128 },
            act_max: 127,
        };
        let mut x = vec![0i8; n];
        let mut y = vec![0i8; n];
        reference::add(&q, &a, &b, &mut x).unwrap();
        fast::add(&q, &a, &b, &mut y).unwrap();
        assert_eq!(x, y);
        // Within one step of the real-valued add.
        for i in 0..n {
            let real = (a[i] as f32 - q.a_zp as f32) * sa + (b[i] as f32 - q.b_zp as f32) * sb;
            let want = (real / so).round() + out_zp as f32;
            let want = want.clamp(q.act_min as f32, 127.0);
            assert!((x[i] as f32 - want).abs() <= 1.0, "{} vs {want}", x[i]);
        }
    }
}

fn tiny_blob(seed: u64, width: usize) -> Vec<u8> {
    let mut w = vec![0u8; TINY_WEIGHTS_BYTES];
    let mut blob = vec![0u8; TINY_WEIGHTS_BYTES + 16 * 1024];
    let n = tiny_model(seed, width, &mut w, &mut blob).unwrap();
    blob.truncate(n);
    blob
}

fn depth_and_obs(seed: u64) -> (Vec<i8>, [[f32; 9]; 15]) {
    let mut rng = fastrand::Rng::with_seed(seed);
    let depth: Vec<i8> = (0..96 * 160usize)
        .map(|i| {
            ((((i % 160) as i32 * 3 + (i / 160) as i32) % 256) - 128 + rng.i32(-5..=5))
                .clamp(-128, 127) as i8
        })
        .collect();
    let obs = core::array::from_fn(|_| core::array::from_fn(|_| rng.f32() * 2.0 - 1.0));
    (depth, obs)
}

#[test]
fn model_runs_fast_and_reference_identically() {
    let blob = tiny_blob(1, 1);
    let model = Model::from_bytes(&blob).unwrap();
    let need = model.arena_bytes();
    let sum: usize = model.graph().tensors.iter().skip(1).map(|t| t.len()).sum();
    assert!(need < sum / 2, "arena {need} vs sum of tensors {sum}");
    let mut arena = vec![0u8; need];
    let (depth, obs) = depth_and_obs(3);
    let mut fast_out = [0f32; 525];
    let mut ref_out = [0f32; 525];
    model
        .run_with(Kernels::Fast, &mut arena, &depth, &obs, &mut fast_out)
        .unwrap();
    let mut arena2 = vec![0xA5u8; need + 7];
    model
        .run_with(Kernels::Reference, &mut arena2, &depth, &obs, &mut ref_out)
        .unwrap();
    assert_eq!(fast_out.map(f32::to_bits), ref_out.map(f32::to_bits));
    // The head is neither constant nor saturated.
    let distinct = {
        let mut v: Vec<u32> = fast_out.iter().map(|x| x.to_bits()).collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    assert!(distinct > 20, "{distinct} distinct head values");
    let sq = model.output_quant();
    let sat = fast_out
        .iter()
        .filter(|&&x| (x / sq.scale).abs() >= 126.5)
        .count();
    assert!(sat < 50, "{sat} saturated head values");
    // The observation map matters (split head convolution).
    let mut obs2 = obs;
    obs2[7][6] = -obs2[7][6] + 0.5;
    let mut out2 = [0f32; 525];
    model.run(&mut arena, &depth, &obs2, &mut out2).unwrap();
    assert_ne!(out2[7 * 35..8 * 35], fast_out[7 * 35..8 * 35]);
    assert_eq!(out2[..7 * 35], fast_out[..7 * 35]);
}

#[test]
fn traced_run_reports_every_tensor() {
    let blob = tiny_blob(2, 1);
    let model = Model::from_bytes(&blob).unwrap();
    let mut arena = vec![0u8; model.arena_bytes()];
    let (depth, obs) = depth_and_obs(4);
    let mut out = [0f32; 525];
    let mut seen = Vec::new();
    model
        .run_traced(
            Kernels::Fast,
            &mut arena,
            &depth,
            &obs,
            &mut out,
            &mut |id, t, data| {
                assert_eq!(t.len(), data.len());
                seen.push(id);
            },
        )
        .unwrap();
    let expect: Vec<u16> = (1..model.graph().tensors.len() as u16).collect();
    assert_eq!(seen, expect);
}

#[test]
fn run_errors_are_typed() {
    let blob = tiny_blob(1, 1);
    let model = Model::from_bytes(&blob).unwrap();
    let need = model.arena_bytes();
    let (depth, mut obs) = depth_and_obs(3);
    let mut out = [0f32; 525];
    let mut small = vec![0u8; need - 1];
    assert_eq!(
        model.run(&mut small, &depth, &obs, &mut out),
        Err(RunError::ArenaTooSmall {
            need,
            have: need - 1
        })
    );
    let mut arena = vec![0u8; need];
    assert_eq!(
        model.run(&mut arena, &depth[1..], &obs, &mut out),
        Err(RunError::DepthLength {
            expected: 15360,
            found: 15359
        })
    );
    obs[3][2] = f32::NAN;
    assert_eq!(
        model.run(&mut arena, &depth, &obs, &mut out),
        Err(RunError::NonFiniteObservation {
            cell: 3,
            channel: 2
        })
    );
}

fn reseal(blob: &mut [u8]) {
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&blob[PREFIX_BYTES..]);
    blob[16..20].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn container_errors_are_typed() {
    let blob = tiny_blob(5, 1);
    for len in [0, 1, 19] {
        assert_eq!(
            Model::from_bytes(&blob[..len]).unwrap_err(),
            BlobError::TooShort { len }
        );
    }
    for len in [20, 100, blob.len() - 1] {
        assert!(matches!(
            Model::from_bytes(&blob[..len]),
            Err(BlobError::LengthMismatch { .. })
        ));
    }
    let mut b = blob.clone();
    b[0] = b'X';
    assert_eq!(Model::from_bytes(&b).unwrap_err(), BlobError::BadMagic);
    let mut b = blob.clone();
    b[4] = 9;
    assert_eq!(
        Model::from_bytes(&b).unwrap_err(),
        BlobError::UnsupportedVersion { found: 9 }
    );
    let mut b = blob.clone();
    b[6] = 2;
    assert_eq!(
        Model::from_bytes(&b).unwrap_err(),
        BlobError::BadFlags { found: 2 }
    );
    // The known-answer flag on a blob without one: its length field is missing.
    let mut b = blob.clone();
    b[6] = 1;
    assert!(matches!(
        Model::from_bytes(&b),
        Err(BlobError::LengthMismatch { .. })
    ));
    let mut b = blob.clone();
    let last = b.len() - 1;
    b[last] ^= 1;
    assert!(matches!(
        Model::from_bytes(&b),
        Err(BlobError::CrcMismatch { .. })
    ));
    // A graph error survives a resealed CRC: set a weight to -128.
    let model = Model::from_bytes(&blob).unwrap();
    let w_start = blob.len() - model.weights().len();
    let mut b = blob.clone();
    b[w_start] = 0x80;
    reseal(&mut b);
    assert!(matches!(
        Model::from_bytes(&b),
        Err(BlobError::Graph(
            crate::nn::graph::GraphError::WeightOutOfRange { op: 0 }
        ))
    ));
    // Writer refuses a short buffer with the size it needs.
    let mut tiny = [0u8; 64];
    assert!(matches!(
        write_into(&mut tiny, model.graph(), model.weights()),
        Err(BlobError::BufferTooSmall { .. })
    ));
}

#[test]
fn randomly_mutated_blobs_never_panic() {
    let blob = tiny_blob(6, 1);
    let model = Model::from_bytes(&blob).unwrap();
    let header_end = blob.len() - model.weights().len();
    let mut arena = vec![0u8; 256 * 1024];
    let (depth, obs) = depth_and_obs(1);
    let mut out = [0f32; 525];
    let mut rng = fastrand::Rng::with_seed(0xBAD);
    let (mut accepted, mut rejected) = (0, 0);
    for i in 0..1500 {
        let mut b = blob.clone();
        // Mostly header mutations (the interesting part), some in the weights, some truncations.
        let flips = rng.usize(1..4);
        for _ in 0..flips {
            let at = if rng.u8(0..4) == 0 {
                rng.usize(PREFIX_BYTES..b.len())
            } else {
                rng.usize(8..header_end)
            };
            b[at] = match rng.u8(0..3) {
                0 => rng.u8(..),
                1 => b[at] ^ (1 << rng.u8(0..8)),
                _ => [0, 0xFF, 0x7F, 0x80][rng.usize(0..4)],
            };
        }
        if i % 7 == 0 {
            b.truncate(rng.usize(0..b.len()));
        }
        if i % 2 == 0 && b.len() >= PREFIX_BYTES {
            reseal(&mut b);
        }
        match Model::from_bytes(&b) {
            Ok(m) => {
                accepted += 1;
                // A validated model runs (or reports a typed error), never panics.
                let _ = m.run(&mut arena, &depth, &obs, &mut out);
            }
            Err(_) => rejected += 1,
        }
    }
    std::eprintln!("mutated blobs: {rejected} rejected, {accepted} accepted and run");
    assert!(rejected > 1000, "{rejected} rejected, {accepted} accepted");
}

#[test]
fn synthetic_model_is_deterministic_and_wider_is_bigger() {
    assert_eq!(tiny_blob(9, 1), tiny_blob(9, 1));
    assert_ne!(tiny_blob(9, 1), tiny_blob(10, 1));
    let m1 = tiny_blob(9, 1);
    let m2 = tiny_blob(9, 2);
    let a = Model::from_bytes(&m1).unwrap();
    let b = Model::from_bytes(&m2).unwrap();
    assert!(b.macs() > 3 * a.macs());
    assert!(b.arena_bytes() > a.arena_bytes());
}

fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bytes {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Golden regression: the blob bytes and the head output of the seeded synthetic model on a
/// fixed input. The values were produced by this engine (x86_64) when the arithmetic was
/// fixed; any change to requantization, kernels, the graph encoding or the synthetic
/// generator changes them. Integer arithmetic plus libm makes them target-independent.
#[test]
fn golden_synthetic_model_output() {
    let blob = tiny_blob(1, 1);
    let model = Model::from_bytes(&blob).unwrap();
    let mut arena = vec![0u8; model.arena_bytes()];
    // Inputs from the crate's own SplitMix64 (independent of dev-dependency versions).
    let mut rng = crate::nn::synth::SplitMix64(2026);
    let depth: Vec<i8> = (0..96 * 160)
        .map(|_| rng.range_i32(-128, 127) as i8)
        .collect();
    let obs: [[f32; 9]; 15] = core::array::from_fn(|_| core::array::from_fn(|_| rng.signed_unit()));
    let mut out = [0f32; 525];
    model.run(&mut arena, &depth, &obs, &mut out).unwrap();
    let mut out_ref = [0f32; 525];
    model
        .run_with(Kernels::Reference, &mut arena, &depth, &obs, &mut out_ref)
        .unwrap();
    assert_eq!(out.map(f32::to_bits), out_ref.map(f32::to_bits));
    let blob_hash = fnv1a(blob.iter().copied());
    let head_hash = fnv1a(out.iter().flat_map(|v| v.to_bits().to_le_bytes()));
    std::eprintln!(
        "golden: blob {} bytes fnv {blob_hash:#018x}, head fnv {head_hash:#018x}",
        blob.len()
    );
    assert_eq!((blob.len(), blob_hash, head_hash), GOLDEN);
}

const GOLDEN: (usize, u64, u64) = (32_636, 0xc998_5329_7734_fc4f, 0xc2c9_2be1_98e2_c263);
