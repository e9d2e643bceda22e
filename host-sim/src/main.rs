//! `yopo`: the host command line of the yopo planner.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "yopo", version, about = "YOPO-MINCO planner: host tools")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the planner configuration (upstream defaults, deploy-speed scaling).
    Config {
        /// Deploy speed (m/s).
        #[arg(long, default_value_t = 6.0)]
        speed: f32,
    },
    /// Write simulator or TIFF depth frames, odometry and camera info to a ROS 2 MCAP.
    Record(yopo_host::recording::record::RecordArgs),
    /// Run the planner over the depth frames of a recording (MCAP, ROS 1 bag, TIFFs).
    Replay(yopo_host::recording::replay::ReplayArgs),
    /// Fly the closed-loop benchmark (no arguments: the short default suite).
    Sim(yopo_host::sim_cmd::SimArgs),
    /// Architecture cost: per-layer MACs, parameters, activation arena; compact budgets.
    Arch(yopo_host::arch_cmd::ArchArgs),
    /// Write deterministic random float weights (safetensors) for an architecture.
    RandomWeights(yopo_host::arch_cmd::RandomWeightsArgs),
    /// Post-training quantization: calibrate, write the int8 blob, report SQNR and agreement.
    Quantize(yopo_host::quantize::QuantizeArgs),
    /// Benchmark float reference and int8 engine: frames/s and MAC/s per architecture.
    BenchNn(yopo_host::bench_nn::BenchArgs),
    /// Draw a generated world from above and the depth frame seen from the start (PNG).
    World(yopo_host::world::cli::WorldArgs),
    /// Measure depth rendering frames per second in the generated worlds.
    BenchRender(yopo_host::world::cli::BenchRenderArgs),
    /// Decode a raw head output (file or generated) and print the candidates and the plan.
    Decode(yopo_host::decode_cmd::DecodeArgs),
    /// Either end of the flight-controller link over loopback TCP (planner or fake FC).
    LinkPeer(yopo_host::link_peer::LinkPeerArgs),
    /// Generate (or load from the cache) the training dataset and print its generation speed.
    Dataset(yopo_host::train::data::DatasetArgs),
    /// Train the planner network with the report's differentiable costs (checkpoints, resume).
    Train(yopo_host::train::cli::TrainArgs),
    /// Export a training checkpoint: float safetensors, the architecture file, optionally the blob.
    Export(yopo_host::train::cli::ExportArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Sim(args) => yopo_host::sim_cmd::run(args)?,
        Command::Config { speed } => {
            let c = yopo_core::config::PlannerConfig::at_speed(speed);
            c.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
            println!("{c:#?}");
            println!(
                "vel_max {:.3} m/s, acc_max {:.3} m/s^2, piece duration {:.3} s",
                c.vel_max(),
                c.acc_max(),
                c.piece_duration_init()
            );
        }
        Command::Record(args) => yopo_host::recording::record::run(args)?,
        Command::Replay(args) => yopo_host::recording::replay::run(args)?,
        Command::Arch(args) => yopo_host::arch_cmd::run(args)?,
        Command::RandomWeights(args) => yopo_host::arch_cmd::run_random_weights(args)?,
        Command::Quantize(args) => yopo_host::quantize::run(args)?,
        Command::BenchNn(args) => yopo_host::bench_nn::run(args)?,
        Command::World(args) => yopo_host::world::cli::run_world(&args)?,
        Command::BenchRender(args) => yopo_host::world::cli::run_bench_render(&args)?,
        Command::Decode(args) => yopo_host::decode_cmd::run(args)?,
        Command::LinkPeer(args) => yopo_host::link_peer::run(args)?,
        Command::Dataset(args) => yopo_host::train::data::run(args)?,
        Command::Train(args) => yopo_host::train::cli::run_train(args)?,
        Command::Export(args) => yopo_host::train::cli::run_export(args)?,
    }
    Ok(())
}
