//! `dyad comms ...` as a stand-alone program, for release-build studies before the `dyad`
//! CLI wires the subcommand: `cargo run --release -p dyad-comms-trainer --example comms --
//! train --env tmaze --regime situated --visibility partial --seed 1`.

use clap::Parser;

#[derive(Debug, Parser)]
struct Cli {
    #[command(subcommand)]
    command: dyad_comms_trainer::cli::Command,
}

fn main() -> anyhow::Result<()> {
    dyad_comms_trainer::cli::run(&Cli::parse().command)
}
