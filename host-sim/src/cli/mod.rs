//! The `yopo` command line: one module per subcommand, each with its clap arguments and its
//! `run`. This is the only place that knows clap; the libraries under `model/`, `world/`,
//! `sim/`, `recording/` and `train/` take plain option structs.
//!
//! Where is command X? In `cli/X.rs` (dashes become underscores: `yopo bench-nn` is
//! [`bench_nn`]).

use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Parser, Subcommand};

pub mod arch;
pub mod bench_nn;
pub mod bench_render;
pub mod config;
pub mod dataset;
pub mod decode;
pub mod export;
pub mod export_onnx;
pub mod import;
pub mod link_peer;
pub mod quantize;
pub mod random_weights;
pub mod record;
pub mod replay;
pub mod self_test;
pub mod sim;
pub mod soak;
pub mod train;
pub mod world;

/// `yopo`: the host tools of the YOPO-MINCO planner.
#[derive(Parser)]
#[command(name = "yopo", version, about = "YOPO-MINCO planner: host tools")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
// Parsed once per process: the size of the largest variant's options does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
pub enum Command {
    /// Print the planner configuration (upstream defaults, deploy-speed scaling).
    Config(config::ConfigArgs),
    /// Write simulator or TIFF depth frames, odometry and camera info to a ROS 2 MCAP.
    Record(record::RecordArgs),
    /// Run the planner over the depth frames of a recording (MCAP, ROS 1 bag, TIFFs).
    Replay(replay::ReplayArgs),
    /// Fly the closed-loop benchmark (no arguments: the short default suite).
    Sim(sim::SimArgs),
    /// Architecture cost: per-layer MACs, parameters, activation arena; compact budgets.
    Arch(arch::ArchArgs),
    /// Write deterministic random float weights (safetensors) for an architecture.
    RandomWeights(random_weights::RandomWeightsArgs),
    /// Post-training quantization: calibrate, write the int8 blob, report SQNR and agreement.
    Quantize(quantize::QuantizeArgs),
    /// Check a blob's boot self-test (known answer) with both kernel sets; --seal writes it.
    SelfTest(self_test::SelfTestArgs),
    /// Benchmark float reference and int8 engine: frames/s and MAC/s per architecture.
    BenchNn(bench_nn::BenchArgs),
    /// Draw a generated world from above and the depth frame seen from the start (PNG).
    World(world::WorldArgs),
    /// Measure depth rendering frames per second in the generated worlds.
    BenchRender(bench_render::BenchRenderArgs),
    /// Decode a raw head output (file or generated) and print the candidates and the plan.
    Decode(decode::DecodeArgs),
    /// Fly the loop through the link over faulty serial lines; check what is acted on.
    Soak(soak::SoakArgs),
    /// Either end of the flight-controller link over loopback TCP (planner or fake FC).
    LinkPeer(link_peer::LinkPeerArgs),
    /// Generate (or load from the cache) the training dataset and print its generation speed.
    Dataset(dataset::DatasetArgs),
    /// Train the planner network with the report's differentiable costs (checkpoints, resume).
    Train(train::TrainArgs),
    /// Export a training checkpoint: float safetensors, the architecture file, optionally the blob.
    Export(export::ExportArgs),
    /// Write the float network as an ONNX model (opset 17) for Netron, onnxruntime or TensorRT.
    ExportOnnx(export_onnx::ExportOnnxArgs),
    /// Import an upstream YOPO-MINCO checkpoint (.pth or safetensors) as float weights.
    Import(import::ImportArgs),
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Config(a) => config::run(a),
        Command::Record(a) => record::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Sim(a) => sim::run(a),
        Command::Arch(a) => arch::run(a),
        Command::RandomWeights(a) => random_weights::run(a),
        Command::Quantize(a) => quantize::run(a),
        Command::SelfTest(a) => self_test::run(a),
        Command::Soak(a) => soak::run(a),
        Command::BenchNn(a) => bench_nn::run(a),
        Command::World(a) => world::run(a),
        Command::BenchRender(a) => bench_render::run(a),
        Command::Decode(a) => decode::run(a),
        Command::LinkPeer(a) => link_peer::run(a),
        Command::Dataset(a) => dataset::run(a),
        Command::Train(a) => train::run(a),
        Command::Export(a) => export::run(a),
        Command::ExportOnnx(a) => export_onnx::run(a),
        Command::Import(a) => import::run(a),
    }
}

/// A value parser for a library enum: the listed `names` (shown in `--help` and in errors),
/// parsed by the enum's own `FromStr`.
pub fn choice<T>(names: &'static [&'static str]) -> impl TypedValueParser<Value = T>
where
    T: std::str::FromStr + Clone + Send + Sync + 'static,
    T::Err: Into<Box<dyn std::error::Error + Send + Sync + 'static>>,
{
    PossibleValuesParser::new(names).try_map(|s| s.parse::<T>())
}

/// Parses `N` comma-separated finite numbers; `names` says which, for the error.
fn parse_finite<const N: usize>(s: &str, names: &str) -> Result<[f32; N], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{s:?}: {e}"))?;
    match <[f32; N]>::try_from(v.as_slice()) {
        Ok(a) if a.iter().all(|c| c.is_finite()) => Ok(a),
        _ => Err(format!("{s:?}: expected {N} finite numbers {names}")),
    }
}

/// Parses `x,y,z` (metres) for the goal and vector options.
pub fn parse_vec3(s: &str) -> Result<[f32; 3], String> {
    parse_finite(s, "x,y,z")
}

/// Parses `fx,fy,cx,cy` (pixels) for `--intrinsics`.
pub fn parse_intrinsics(s: &str) -> Result<[f32; 4], String> {
    parse_finite(s, "fx,fy,cx,cy (pixels)")
}

/// Parses a `--camera` name: `upstream` (the simulator's 160 x 90, 90 deg), `d435` (a
/// RealSense D435-like 848 x 480, 87 deg) or `d435-424x240` (the same at half resolution).
pub fn parse_camera(s: &str) -> Result<crate::world::camera::Intrinsics, String> {
    use crate::world::camera::Intrinsics;
    match s {
        "upstream" => Ok(Intrinsics::UPSTREAM),
        "d435" => Ok(Intrinsics::D435),
        "d435-424x240" => Ok(Intrinsics::D435.scaled(1, 2)),
        _ => Err(format!("{s:?}: expected upstream, d435 or d435-424x240")),
    }
}

/// Parses `nearest` or `min-depth` for `--resample`.
pub fn parse_resample(s: &str) -> Result<yopo_core::preprocess::Resample, String> {
    use yopo_core::preprocess::Resample;
    match s {
        "nearest" => Ok(Resample::Nearest),
        "min-depth" => Ok(Resample::MinDepth),
        _ => Err(format!("{s:?}: expected nearest or min-depth")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn vectors_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_vec3("1, 2,3.5"), Ok([1.0, 2.0, 3.5]));
        assert!(parse_vec3("1,2").is_err());
        assert!(parse_vec3("1,2,nan").is_err());
        assert!(parse_vec3("a,b,c").is_err());
    }
}
