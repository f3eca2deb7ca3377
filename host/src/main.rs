//! `hestia`: the host command line.

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "hestia", version, about = "Hestia next-best-view planner: host tools")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {}
}
