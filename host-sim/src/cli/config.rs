//! `yopo config`: the planner configuration at a deploy speed.

use clap::Args;

/// `yopo config` options.
#[derive(Debug, Args)]
pub struct ConfigArgs {
    /// Deploy speed, m/s.
    #[arg(long, default_value_t = 6.0)]
    pub speed: f32,
}

/// Prints the configuration and the limits it derives.
pub fn run(args: ConfigArgs) -> anyhow::Result<()> {
    let c = yopo_core::config::PlannerConfig::at_speed(args.speed);
    c.validate()
        .map_err(|e| anyhow::anyhow!("--speed {}: {e}", args.speed))?;
    println!("{c:#?}");
    println!(
        "vel_max {:.3} m/s, acc_max {:.3} m/s^2, piece duration {:.3} s",
        c.vel_max(),
        c.acc_max(),
        c.piece_duration_init()
    );
    Ok(())
}
