//! `yopo`: the host command line of the yopo planner (see [`yopo_host::cli`]).

use clap::Parser;

fn main() -> anyhow::Result<()> {
    yopo_host::cli::run(yopo_host::cli::Cli::parse())
}
