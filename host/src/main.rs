//! `hestia`: the host command line.

use clap::{Parser, Subcommand};
use hestia_host::{flash, reconstruct, replay};

mod bench;
mod planner_arg;
mod scan;
mod sitl;
mod train;

#[derive(Debug, Parser)]
#[command(
    name = "hestia",
    version,
    about = "Hestia next-best-view planner: host tools"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// One scan episode in-process, printing each view (built-in default scene if none given).
    Scan(scan::ScanArgs),
    /// Benchmark planners over a mesh set with the paper's evaluation protocol.
    Bench(bench::BenchArgs),
    /// Software-in-the-loop mission: hestia-vehicle and hestia-firmware on loopback
    /// (`--serve`: the pair waits for a ground station).
    Sitl(sitl::SitlArgs),
    /// Upload a model to the companion over MAVLink FTP and activate it (or --status,
    /// --rollback).
    Flash(flash::FlashArgs),
    /// Re-run a recorded mission (MCAP) and check every plan is bit-identical (or, with
    /// --planner, show what another planner would have chosen); --png draws each view.
    Replay(replay::ReplayArgs),
    /// Reconstruct the scanned object from flight recordings (a file, or a folder merged):
    /// point cloud, TSDF mesh, COLMAP and nerfstudio datasets.
    Reconstruct(reconstruct::ReconstructArgs),
    /// Train the hierarchical policy in the simulator (the candidate ranker, or PPO).
    Train(train::TrainArgs),
    /// Export a training run (or a random network) as an ONNX policy.
    Export(train::ExportArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Scan(a) => scan::run(&a),
        Command::Bench(a) => {
            let command = std::env::args().collect::<Vec<_>>().join(" ");
            let r = bench::run(&a, command)?;
            println!("{}", std::fs::read_to_string(a.out.join("summary.md"))?);
            println!(
                "wrote {} episodes to {} in {:.0} s",
                r.episodes.len(),
                a.out.display(),
                r.wall_s
            );
            Ok(())
        }
        Command::Sitl(a) => {
            if !sitl::run(&a)? {
                std::process::exit(1);
            }
            Ok(())
        }
        Command::Flash(a) => flash::run(&a),
        Command::Replay(a) => {
            if !replay::run(&a)? {
                std::process::exit(1);
            }
            Ok(())
        }
        Command::Reconstruct(a) => reconstruct::run(&a).map(|_| ()),
        Command::Train(a) => train::train(a),
        Command::Export(a) => train::export(a),
    }
}
