//! Measures `train::loss::batch_loss` for one training batch (16 images x 15 candidates),
//! forward only and forward + backward, on burn's flex CPU backend.
//!
//! ```sh
//! cargo run --release -p yopo-host --example bench_loss            # 16 images, 20 runs
//! cargo run --release -p yopo-host --example bench_loss -- 16 50
//! ```
//!
//! The field is analytic (a row of spheres above a ground plane), so the number is the cost of
//! decode + MINCO + costs + losses themselves, not of a dataset's field lookups.
use std::time::Instant;

use burn::tensor::{Device, Tensor, TensorData};
use glam::{Quat, Vec3};
use yopo_core::config::{GRID_COLS, GRID_ROWS, HEAD_CHANNELS, N_ANCHORS};
use yopo_host::train::env::{CostField, Sample};
use yopo_host::train::loss::{batch_loss, LossConfig};

struct Spheres;

impl CostField for Spheres {
    fn sdf(&self, _world: u32, p: [f32; 3]) -> (f32, [f32; 3]) {
        let p = Vec3::from(p);
        let mut best = (p.z, Vec3::Z);
        for i in 0..8 {
            let c = Vec3::new(
                4.0 + 2.0 * i as f32,
                if i % 2 == 0 { 1.0 } else { -1.5 },
                1.5,
            );
            let d = p - c;
            let s = d.length() - 0.8;
            if s < best.0 {
                best = (s, d.try_normalize().unwrap_or(Vec3::X));
            }
        }
        (best.0, best.1.to_array())
    }

    fn goal_cost(&self, _sample: usize, _p: [f32; 3]) -> Option<(f32, [f32; 3])> {
        None
    }
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let n = args.first().copied().unwrap_or(16);
    let runs = args.get(1).copied().unwrap_or(20);
    let samples: Vec<Sample> = (0..n)
        .map(|i| {
            let q = Quat::from_rotation_z(0.05 * i as f32);
            Sample {
                depth: vec![],
                vel: [3.0 + 0.1 * i as f32, 0.2, 0.0],
                acc: [0.5, -0.3, 0.1],
                goal: [10.0, 1.0 - 0.1 * i as f32, 0.3],
                position: [0.0, 0.0, 1.5],
                attitude: [q.x, q.y, q.z, q.w],
                world: 0,
            }
        })
        .collect();
    let batch: Vec<&Sample> = samples.iter().collect();
    let indices: Vec<usize> = (0..n).collect();
    let mut s = 1u32;
    let raw: Vec<f32> = (0..n * HEAD_CHANNELS * N_ANCHORS)
        .map(|_| {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            ((s >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 2.0
        })
        .collect();
    let shape = [n, HEAD_CHANNELS, GRID_ROWS, GRID_COLS];
    let cfg = LossConfig::default();
    for (name, device, backward) in [
        ("forward", Device::flex(), false),
        ("forward+backward", Device::flex().autodiff(), true),
    ] {
        let mut times = Vec::with_capacity(runs);
        let mut last = None;
        for _ in 0..runs + 2 {
            let head: Tensor<4> = Tensor::from_data(TensorData::new(raw.clone(), shape), &device);
            let head = if backward { head.require_grad() } else { head };
            let t = Instant::now();
            let (loss, parts) = batch_loss(head.clone(), &batch, &indices, &Spheres, &cfg);
            if backward {
                let grads = loss.backward();
                let _ = head.grad(&grads).map(|g| g.into_data());
            } else {
                let _ = loss.into_data();
            }
            times.push(t.elapsed().as_secs_f64() * 1e3);
            last = Some(parts);
        }
        let mut steady = times[2..].to_vec();
        steady.sort_by(|a, b| a.total_cmp(b));
        let median = steady[steady.len() / 2];
        println!(
            "batch_loss {name}: {n} images ({} candidates), median {median:.2} ms, min {:.2} ms over {runs} runs",
            n * N_ANCHORS,
            steady[0]
        );
        if let Some(p) = last {
            println!("  parts: {p:?}");
        }
    }
}
