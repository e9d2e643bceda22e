//! Benchmark of the decoding half of the core for one frame: decode all 15 cells, solve the
//! MINCO trajectory of every candidate, select one; plus `plan_from_head` (which solves only
//! the chosen candidate, as upstream does at run time).
//!
//! `cargo bench -p yopo-tests --bench decode` (host). Numbers are in `docs/DECODE.md`.
#![allow(missing_docs)] // criterion_group! generates an undocumented function
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use yopo_core::config::PlannerConfig;
use yopo_core::decode::{decode_all, RAW_LEN};
use yopo_core::minco::Pva;
use yopo_core::observe::{observation_map, State};
use yopo_core::plan::{candidate_trajectory, plan_from_head, PlanFlags};
use yopo_core::select::select;

/// A deterministic, varied head output (LCG), so the benchmark needs no RNG crate.
fn raw() -> [f32; RAW_LEN] {
    let mut seed = 0x1234_5678u32;
    let mut out = [0.0f32; RAW_LEN];
    for v in out.iter_mut() {
        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        *v = (seed >> 8) as f32 / (1u32 << 24) as f32 * 4.0 - 2.0;
    }
    out
}

fn bench(c: &mut Criterion) {
    let config = PlannerConfig::UPSTREAM;
    let raw = raw();
    let state = State {
        vel: [4.0, 0.3, -0.2],
        acc: [0.5, 0.0, 0.1],
        goal: [20.0, 2.0, 1.0],
    };
    let head = Pva {
        p: [0.0; 3],
        v: state.vel,
        a: state.acc,
    };

    c.bench_function("decode_all (15 cells)", |b| {
        b.iter(|| decode_all(black_box(&config), black_box(&raw)))
    });
    let candidates = decode_all(&config, &raw);
    c.bench_function("minco solve x15", |b| {
        b.iter(|| {
            let mut n = 0.0f32;
            for cand in black_box(&candidates) {
                if let Ok(t) = candidate_trajectory(&head, cand) {
                    n += t.durations[0];
                }
            }
            n
        })
    });
    c.bench_function("select", |b| {
        b.iter(|| select(black_box(&config), black_box(&candidates), None))
    });
    c.bench_function("decode + minco x15 + select", |b| {
        b.iter(|| {
            let cands = decode_all(black_box(&config), black_box(&raw));
            let mut trajectories = [None; 15];
            for (t, cand) in trajectories.iter_mut().zip(cands.iter()) {
                *t = candidate_trajectory(&head, cand).ok();
            }
            (select(&config, &cands, None), trajectories)
        })
    });
    c.bench_function("plan_from_head (decode + select + 1 minco)", |b| {
        b.iter(|| {
            plan_from_head(
                black_box(&config),
                black_box(&state),
                black_box(&raw),
                None,
                PlanFlags::default(),
            )
        })
    });
    c.bench_function("observation_map", |b| {
        b.iter(|| observation_map(black_box(&config), black_box(&state)))
    });
    let plan = plan_from_head(&config, &state, &raw, None, PlanFlags::default());
    c.bench_function("trajectory sample (p, v, a, jerk)", |b| {
        b.iter(|| plan.sample(black_box(0.37)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
