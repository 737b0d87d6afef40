//! The `dyad` command: see `dyad --help`.

fn main() -> anyhow::Result<()> {
    dyad_gateway::cli::main()
}
