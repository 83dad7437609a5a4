//! `eepnet`: the EEPNet-rs command line.

use clap::{Parser, Subcommand};

mod cmd_inspect;
mod cmd_match;
mod cmd_pose;
mod cmd_register;
mod cmd_synth;

/// EEPNet-rs: LiDAR-to-camera registration with no initial guess.
#[derive(Parser)]
#[command(name = "eepnet", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the pose-estimation stage (EPnP + RANSAC + LM) on a generated scene and print what it did.
    Demo(cmd_pose::DemoArgs),
    /// Register one KITTI frame through the whole pipeline (oracle features until the model ships).
    Register(cmd_register::RegisterArgs),
    /// Solve correspondence sets from a file and time the solver (used by bench/pnp_vs_opencv.py).
    PnpBench(cmd_pose::PnpBenchArgs),
    /// Run the front end on one KITTI frame: pictures of every stage and a JSON summary.
    Inspect(cmd_inspect::InspectArgs),
    /// Time the matching layer on one input set and print JSON (used by bench/matching_vs_numpy.py).
    MatchBench(cmd_match::MatchBenchArgs),
    /// Write synthetic street frames (simulated HDL-64E + camera) in the KITTI object layout.
    Synth(cmd_synth::SynthArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cmd_pose::demo(&a),
        Command::PnpBench(a) => cmd_pose::pnp_bench(&a),
        Command::Register(a) => cmd_register::register(&a),
        Command::Inspect(a) => cmd_inspect::inspect(&a),
        Command::MatchBench(a) => cmd_match::match_bench(&a),
        Command::Synth(a) => cmd_synth::synth(&a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
