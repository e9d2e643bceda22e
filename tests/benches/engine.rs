#![allow(
    missing_docs,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing
)]
//! Throughput of the int8 engine: reference vs fast kernels on representative layer shapes,
//! and a full synthetic random-weight model (`nn::synth::tiny_model`), reported as MAC/s
//! (criterion's element throughput: one element = one multiply-accumulate).
//!
//! Run: `cargo bench -p yopo-tests --bench engine`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use yopo_core::blob::Model;
use yopo_core::nn::exec::Kernels;
use yopo_core::nn::graph::{ChannelParams, ParamTable};
use yopo_core::nn::reference::{ConvGeometry, ConvQuant};
use yopo_core::nn::synth::{tiny_model, SplitMix64, TINY_WEIGHTS_BYTES};
use yopo_core::nn::{fast, reference};

struct Layer {
    name: &'static str,
    g: ConvGeometry,
}

fn layer(name: &'static str, hw: (usize, usize), c: (usize, usize), k: usize, s: usize) -> Layer {
    let pad = k / 2;
    let out = |n: usize| (n + 2 * pad - k) / s + 1;
    Layer {
        name,
        g: ConvGeometry {
            in_h: hw.0,
            in_w: hw.1,
            in_c: c.0,
            out_h: out(hw.0),
            out_w: out(hw.1),
            out_c: c.1,
            kernel_h: k,
            kernel_w: k,
            stride: s,
            pad_top: pad,
            pad_left: pad,
        },
    }
}

fn kernels(c: &mut Criterion) {
    let layers = [
        layer("stem7x7s2_1to16_96x160", (96, 160), (1, 16), 7, 2),
        layer("conv3x3s1_32to32_24x40", (24, 40), (32, 32), 3, 1),
        layer("conv3x3s2_64to128_12x20", (12, 20), (64, 128), 3, 2),
        layer("pointwise_128to128_6x10", (6, 10), (128, 128), 1, 1),
    ];
    let mut group = c.benchmark_group("conv2d");
    group.sample_size(10);
    let mut rng = SplitMix64(1);
    for l in &layers {
        let g = l.g;
        let input: Vec<i8> = (0..g.in_h * g.in_w * g.in_c)
            .map(|_| rng.range_i32(-128, 127) as i8)
            .collect();
        let weights: Vec<i8> = (0..g.out_c * g.kernel_h * g.kernel_w * g.in_c)
            .map(|_| rng.range_i32(-127, 127) as i8)
            .collect();
        let params: Vec<u8> = (0..g.out_c)
            .flat_map(|_| {
                ChannelParams {
                    bias: rng.range_i32(-1000, 1000),
                    multiplier: 1 << 30,
                    shift: -8,
                }
                .to_le_bytes()
            })
            .collect();
        let q = ConvQuant {
            in_zp: -5,
            out_zp: -128,
            act_min: -128,
            act_max: 127,
        };
        let macs = (g.out_h * g.out_w * g.out_c * g.kernel_h * g.kernel_w * g.in_c) as u64;
        group.throughput(Throughput::Elements(macs));
        let mut out = vec![0i8; g.out_h * g.out_w * g.out_c];
        group.bench_with_input(BenchmarkId::new("reference", l.name), &g, |b, g| {
            b.iter(|| {
                reference::conv2d(g, &q, &input, &weights, ParamTable(&params), None, &mut out)
                    .unwrap();
                black_box(&out);
            })
        });
        group.bench_with_input(BenchmarkId::new("fast", l.name), &g, |b, g| {
            b.iter(|| {
                fast::conv2d(g, &q, &input, &weights, ParamTable(&params), None, &mut out).unwrap();
                black_box(&out);
            })
        });
    }
    group.finish();
}

fn model(c: &mut Criterion) {
    let mut group = c.benchmark_group("tiny_model");
    group.sample_size(10);
    for width in [1usize, 4] {
        let mut w = vec![0u8; TINY_WEIGHTS_BYTES];
        let mut blob = vec![0u8; TINY_WEIGHTS_BYTES + 16 * 1024];
        let n = tiny_model(7, width, &mut w, &mut blob).unwrap();
        let model = Model::from_bytes(&blob[..n]).unwrap();
        let mut arena = vec![0u8; model.arena_bytes()];
        let depth: Vec<i8> = (0..96 * 160).map(|i| (i % 251) as i8).collect();
        let obs = [[0.25f32; 9]; 15];
        let mut out = [0f32; 525];
        eprintln!(
            "tiny_model width {width}: {} MACs, {} parameters, arena {} bytes, blob {} bytes",
            model.macs(),
            model.graph().parameters(),
            model.arena_bytes(),
            n
        );
        group.throughput(Throughput::Elements(model.macs()));
        for (name, k) in [("reference", Kernels::Reference), ("fast", Kernels::Fast)] {
            group.bench_function(BenchmarkId::new(name, format!("width{width}")), |b| {
                b.iter(|| {
                    model
                        .run_with(k, &mut arena, &depth, &obs, &mut out)
                        .unwrap();
                    black_box(&out);
                })
            });
        }
    }
    group.finish();
}

fn depth(c: &mut Criterion) {
    use yopo_core::camera::{Reprojection, Resample};
    use yopo_core::nn::synth::DEPTH_QUANT;
    use yopo_core::preprocess::{
        preprocess, DepthEncoding, DepthFrame, PreprocessConfig, Preprocessor,
    };
    let mut group = c.benchmark_group("preprocess");
    group.sample_size(10);
    let mut rng = SplitMix64(3);
    // 480x270 16UC1 with 2 % dropouts; and the worst case: one valid pixel in a corner.
    let typical: Vec<u8> = (0..480 * 270)
        .flat_map(|i: usize| {
            let mm: u16 = if rng.next_u64().is_multiple_of(50) {
                0
            } else {
                3000 + (i % 480) as u16 * 10
            };
            mm.to_le_bytes()
        })
        .collect();
    let mut worst = vec![0u8; 480 * 270 * 2];
    worst[0..2].copy_from_slice(&5000u16.to_le_bytes());
    let mut out = vec![0i8; 96 * 160];
    for (name, data) in [
        ("480x270_2pct_holes", &typical),
        ("480x270_one_valid_pixel", &worst),
    ] {
        let frame = DepthFrame {
            width: 480,
            height: 270,
            encoding: DepthEncoding::Mono16Mm,
            step: 0,
            big_endian: false,
            data,
        };
        group.bench_function(name, |b| {
            b.iter(|| {
                black_box(
                    preprocess(&frame, &PreprocessConfig::UPSTREAM, DEPTH_QUANT, &mut out).unwrap(),
                );
            })
        });
    }
    // A D435-like 848x480 16UC1 frame through its intrinsics (the QEMU budget's profile), a
    // sloped floor with 25 % noise dropouts, nearest and minimum depth.
    let camera = yopo_host::world::camera::Intrinsics::D435.core_camera();
    let d435: Vec<u8> = (0..848 * 480)
        .flat_map(|i: usize| {
            let mm: u16 = if rng.next_u64().is_multiple_of(4) {
                0
            } else {
                1500 + (i / 848) as u16 * 20
            };
            mm.to_le_bytes()
        })
        .collect();
    let frame = DepthFrame {
        width: 848,
        height: 480,
        encoding: DepthEncoding::Mono16Mm,
        step: 0,
        big_endian: false,
        data: &d435,
    };
    let reprojection = Reprojection::new(&camera).unwrap();
    for resample in [Resample::Nearest, Resample::MinDepth] {
        let config = PreprocessConfig {
            resample,
            ..PreprocessConfig::UPSTREAM
        };
        let pre = Preprocessor::new(reprojection, config, DEPTH_QUANT).unwrap();
        group.bench_function(format!("848x480_d435_25pct_holes_{resample:?}"), |b| {
            b.iter(|| black_box(pre.run(&frame, &mut out).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, kernels, model, depth);
criterion_main!(benches);
