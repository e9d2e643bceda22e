//! End to end with the core API only: build a seeded random-weight model with the no-alloc
//! blob writer, load it, preprocess a synthetic 16UC1 frame and plan.
//!
//! `cargo run -p yopo-core --example plan_synthetic`
//!
//! The weights are random, so the chosen trajectory means nothing; the example shows the
//! calls, the memory they need and what comes back.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use yopo_core::blob::Model;
use yopo_core::config::PlannerConfig;
use yopo_core::nn::synth::{tiny_model, TINY_WEIGHTS_BYTES};
use yopo_core::observe::State;
use yopo_core::planner::Planner;
use yopo_core::preprocess::{DepthEncoding, DepthFrame};

fn main() {
    // 1. A blob, as `include_bytes!("model.yopb")` would give it on the target.
    let mut weights = vec![0u8; TINY_WEIGHTS_BYTES];
    let mut blob = vec![0u8; TINY_WEIGHTS_BYTES + 16 * 1024];
    let n = tiny_model(42, 1, &mut weights, &mut blob).expect("synthetic model");
    let model = Model::from_bytes(&blob[..n]).expect("blob validates");
    println!(
        "model: {} bytes, {} MACs, {} parameters, activation arena {} bytes",
        n,
        model.macs(),
        model.graph().parameters(),
        model.arena_bytes()
    );

    // 2. A 160x90 depth frame (mm): a wall at 6 m, a pole at 2 m on the left, some holes.
    let mut data = Vec::with_capacity(160 * 90 * 2);
    for y in 0..90u32 {
        for x in 0..160u32 {
            let mm: u16 = if (x * 7 + y * 13) % 97 == 0 {
                0
            } else if (40..55).contains(&x) {
                2000
            } else {
                6000
            };
            data.extend_from_slice(&mm.to_le_bytes());
        }
    }
    let frame = DepthFrame {
        width: 160,
        height: 90,
        encoding: DepthEncoding::Mono16Mm,
        step: 0,
        big_endian: false,
        data: &data,
    };

    // 3. Plan in one caller-owned arena.
    let mut planner = Planner::new(PlannerConfig::UPSTREAM, model).expect("config validates");
    let mut arena = vec![0u8; planner.arena_bytes()];
    println!("planner arena: {} bytes", arena.len());
    let state = State {
        vel: [2.0, 0.0, 0.0],
        acc: [0.0; 3],
        goal: [20.0, 0.0, 0.0],
    };
    let report = planner.plan(&mut arena, &frame, &state).expect("plan");
    let depth = report.depth.expect("stats");
    println!(
        "depth: {:.1} % invalid, degraded {}, {} fill passes",
        100.0 * depth.invalid_fraction,
        depth.degraded,
        depth.fill_passes
    );
    let p = &report.plan;
    let (end, _) = p.sample(p.duration());
    println!(
        "plan: anchor {}, score {:.3}, duration {:.2} s, end at ({:.2}, {:.2}, {:.2}) m, flags {:?}",
        p.anchor,
        p.score,
        p.duration(),
        end.p[0],
        end.p[1],
        end.p[2],
        p.flags
    );
}
