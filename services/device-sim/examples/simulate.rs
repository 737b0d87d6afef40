//! `dyad simulate` without the rest of the platform (the same arguments; the `dyad` binary
//! forwards to the same function): e.g. a release build of the population fit,
//! `cargo run --release -p dyad-device-sim --example simulate -- fit --data DIR --output P.toml`.

use clap::Parser;

#[derive(Debug, Parser)]
#[command(name = "simulate")]
struct Cli {
    #[command(flatten)]
    args: dyad_device_sim::cli::SimulateArgs,
}

fn main() -> anyhow::Result<()> {
    dyad_kit::telemetry::init();
    dyad_device_sim::cli::simulate(&Cli::parse().args)
}
