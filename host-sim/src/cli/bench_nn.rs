//! `yopo bench-nn`: frames/s and MAC/s of the float reference and of the int8 engine (fast
//! and reference kernels) for architecture files, on this machine, one thread.
//!
//! Build with `--release`; the numbers of a debug build say nothing.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use yopo_core::blob::Model;
use yopo_core::config::{HEAD_CHANNELS, N_ANCHORS};
use yopo_core::nn::exec::Kernels;

use crate::model::arch::Arch;
use crate::model::calib::{synthetic_samples, Method, HELD_OUT};
use crate::model::float_ref::FloatModel;
use crate::model::init::random_params;
use crate::model::quantize::{calibrate, quantize, quantize_depth};

/// `yopo bench-nn`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Architecture files (default: compact and upstream R18).
    pub arch: Vec<PathBuf>,
    /// Minimum seconds of timing per measurement.
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Also time the scalar reference kernels.
    #[arg(long)]
    pub reference: bool,
}

/// One measurement.
#[derive(Clone, Copy, Debug)]
pub struct Rate {
    /// Frames per second.
    pub fps: f64,
    /// Multiply-accumulates per second.
    pub macs_per_s: f64,
}

fn time(macs: u64, min_s: f64, mut f: impl FnMut(usize) -> Result<()>) -> Result<Rate> {
    f(0)?; // warm-up
    let t0 = Instant::now();
    let mut n = 0usize;
    while n < 3 || t0.elapsed().as_secs_f64() < min_s {
        f(n)?;
        n += 1;
    }
    let s = t0.elapsed().as_secs_f64();
    Ok(Rate {
        fps: n as f64 / s,
        macs_per_s: n as f64 * macs as f64 / s,
    })
}

/// Runs `yopo bench-nn`.
pub fn run(args: BenchArgs) -> Result<()> {
    if cfg!(debug_assertions) {
        println!("warning: debug build; run `cargo run --release -p yopo-host -- bench-nn` for real numbers");
    }
    let files = if args.arch.is_empty() {
        vec![
            crate::model::arch::repo_path("weights/arch/compact.json"),
            crate::model::arch::repo_path("weights/arch/upstream-r18.json"),
        ]
    } else {
        args.arch
            .iter()
            .map(|p| crate::model::arch::resolve(p))
            .collect()
    };
    println!(
        "{:<14} {:<16} {:>10} {:>12} {:>14}",
        "arch", "engine", "MMAC", "frames/s", "GMAC/s"
    );
    for f in files {
        let arch = Arch::load(&f)?;
        let params = random_params(&arch, 1, &synthetic_samples(0, 4))?;
        let float = FloatModel::new(&arch, &params)?;
        let cal = calibrate(
            &float,
            &synthetic_samples(0, 4),
            Method::Minmax,
            0.01,
            false,
        )?;
        let q = quantize(&float, &cal)?;
        let model = Model::from_bytes(&q.blob).map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let macs = model.macs();
        let samples = synthetic_samples(HELD_OUT, 4);
        let depth_q: Vec<Vec<i8>> = samples
            .iter()
            .map(|s| quantize_depth(&s.depth, model.depth_quant()))
            .collect();
        let mut arena = vec![0u8; model.arena_bytes()];
        let mut out = [0.0f32; N_ANCHORS * HEAD_CHANNELS];
        let mut rows = vec![(
            "float f32",
            time(macs, args.seconds, |i| {
                let s = &samples[i % samples.len()];
                float.forward(&s.depth, &s.obs).map(|_| ())
            })?,
        )];
        let mut kernels = vec![("int8 fast", Kernels::Fast)];
        if args.reference {
            kernels.push(("int8 reference", Kernels::Reference));
        }
        for (name, k) in kernels {
            let r = time(macs, args.seconds, |i| {
                let j = i % samples.len();
                model
                    .run_with(k, &mut arena, &depth_q[j], &samples[j].obs, &mut out)
                    .map_err(|e| anyhow::anyhow!("{e}"))
            })?;
            rows.push((name, r));
        }
        for (name, r) in rows {
            println!(
                "{:<14} {:<16} {:>10.1} {:>12.2} {:>14.2}",
                arch.name,
                name,
                macs as f64 / 1e6,
                r.fps,
                r.macs_per_s / 1e9
            );
        }
    }
    Ok(())
}
