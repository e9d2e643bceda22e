//! `yopo bench-nn`: frames/s and MAC/s of the float reference and of the int8 engine (fast
//! and reference kernels) for architecture files, on this machine, one thread.
//!
//! Build with `--release`; the numbers of a debug build say nothing.
//!
//! `--compare-onnxruntime` measures onnxruntime beside it on the same model (exported with
//! [`crate::model::onnx`]; for int8, quantized by onnxruntime's own static quantizer on the
//! same frames) and the same frames, one thread each, in interleaved rounds, through
//! `tests/onnx/onnxruntime_peer.py serve` (needs Python 3 with `onnx` and `onnxruntime`).

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use yopo_core::blob::Model;
use yopo_core::config::{HEAD_CHANNELS, N_ANCHORS};
use yopo_core::nn::exec::Kernels;

use crate::model::arch::Arch;
use crate::model::calib::{synthetic_samples, Method, HELD_OUT};
use crate::model::float_ref::FloatModel;
use crate::model::init::random_params;
use crate::model::onnx::{export, frames_file, ExportOptions};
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
    /// Also time onnxruntime on the same model and frames, interleaved with this engine.
    #[arg(long)]
    pub compare_onnxruntime: bool,
    /// Interleaved rounds of `--compare-onnxruntime` (each about 0.3 s per side).
    #[arg(long, default_value_t = 9)]
    pub rounds: usize,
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
        if args.compare_onnxruntime {
            let dir = std::env::temp_dir().join(format!("yopo-bench-{}", std::process::id()));
            std::fs::create_dir_all(&dir)?;
            let onnx = dir.join(format!("{}.onnx", arch.name));
            std::fs::write(&onnx, export(&arch, &params, &ExportOptions::default())?)?;
            let frames: Vec<_> = samples
                .iter()
                .map(|s| (s.depth.as_slice(), &s.obs))
                .collect();
            let frames_path = dir.join("frames.f32");
            std::fs::write(&frames_path, frames_file(&frames))?;
            let float_cmp = compare(&onnx, &frames_path, false, args.rounds, |i| {
                let s = &samples[i % samples.len()];
                float.forward(&s.depth, &s.obs).map(|_| ())
            })?;
            let int8_cmp = compare(&onnx, &frames_path, true, args.rounds, |i| {
                let j = i % samples.len();
                model
                    .run_with(
                        Kernels::Fast,
                        &mut arena,
                        &depth_q[j],
                        &samples[j].obs,
                        &mut out,
                    )
                    .map_err(|e| anyhow::anyhow!("{e}"))
            })?;
            std::fs::remove_dir_all(&dir).ok();
            println!(
                "\n{} beside onnxruntime {} (one thread each, {} interleaved rounds, median ms/frame):",
                arch.name, float_cmp.version, args.rounds
            );
            println!(
                "{:<22} {:>10} {:>14} {:>22}",
                "engine", "yopo", "onnxruntime", "speed yopo/onnxruntime"
            );
            for (name, c) in [("float f32", &float_cmp), ("int8 fast", &int8_cmp)] {
                println!(
                    "{:<22} {:>10.3} {:>14.3} {:>22.2}",
                    name,
                    c.ours_s * 1e3,
                    c.theirs_s * 1e3,
                    c.theirs_s / c.ours_s
                );
            }
            println!("(onnxruntime int8: its static quantizer, QDQ, uint8 activations, per-channel int8 weights: its fastest format on x86)");
        }
    }
    Ok(())
}

/// onnxruntime serving one model (`tests/onnx/onnxruntime_peer.py serve`).
struct Peer {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    version: String,
}

impl Peer {
    fn start(model: &Path, frames: &Path, int8: bool) -> Result<Peer> {
        let script = crate::model::arch::repo_path("tests/onnx/onnxruntime_peer.py");
        let mut cmd = Command::new("python3");
        cmd.arg(script).arg("serve").arg("--model").arg(model);
        cmd.arg("--frames").arg(frames);
        if int8 {
            cmd.arg("--int8");
        }
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .context("starting python3 (onnxruntime peer)")?;
        let stdin = child.stdin.take().context("peer stdin")?;
        let mut stdout = BufReader::new(child.stdout.take().context("peer stdout")?);
        let mut line = String::new();
        stdout.read_line(&mut line)?;
        let Some(version) = line.trim().strip_prefix("ready onnxruntime ") else {
            let _ = child.wait();
            bail!("the onnxruntime peer did not start (pip install onnx onnxruntime)");
        };
        Ok(Peer {
            version: version.to_string(),
            child,
            stdin,
            stdout,
        })
    }

    /// Wall time of `n` inferences in the peer (s).
    fn time(&mut self, n: usize) -> Result<f64> {
        writeln!(self.stdin, "{n}")?;
        self.stdin.flush()?;
        let mut line = String::new();
        self.stdout.read_line(&mut line)?;
        line.trim()
            .parse()
            .with_context(|| format!("peer answered `{}`", line.trim()))
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One side-by-side measurement: median seconds per frame.
struct Comparison {
    ours_s: f64,
    theirs_s: f64,
    version: String,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Rounds of `n` frames here, then `n` frames in onnxruntime, `n` sized to about 0.3 s here.
fn compare(
    model: &Path,
    frames: &Path,
    int8: bool,
    rounds: usize,
    mut ours: impl FnMut(usize) -> Result<()>,
) -> Result<Comparison> {
    let mut peer = Peer::start(model, frames, int8)?;
    let t0 = Instant::now();
    ours(0)?;
    let one = t0.elapsed().as_secs_f64().max(1e-6);
    let n = ((0.3 / one) as usize).clamp(3, 10_000);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    let mut i = 0;
    for _ in 0..rounds.max(1) {
        let t = Instant::now();
        for _ in 0..n {
            ours(i)?;
            i += 1;
        }
        a.push(t.elapsed().as_secs_f64() / n as f64);
        b.push(peer.time(n)? / n as f64);
    }
    Ok(Comparison {
        ours_s: median(a),
        theirs_s: median(b),
        version: peer.version.clone(),
    })
}
