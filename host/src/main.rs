//! `eepnet`: the EEPNet-rs command line.

use clap::{Parser, Subcommand};

mod cmd_calibrate;
mod cmd_common;
mod cmd_dataset;
mod cmd_demo;
mod cmd_eval;
mod cmd_inspect;
mod cmd_match;
mod cmd_network;
mod cmd_pose;
mod cmd_record;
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
    /// The main job: render a synthetic street, perturb it, register it with the shipped model, draw the result.
    Demo(cmd_demo::DemoArgs),
    /// Run the pose-estimation stage alone (EPnP + RANSAC + LM) on a generated correspondence set.
    PoseDemo(cmd_pose::DemoArgs),
    /// Register one frame (KITTI object/odometry/raw, or PCD) through the whole pipeline.
    Register(cmd_register::RegisterArgs),
    /// Solve correspondence sets from a file and time the solver (used by bench/pnp_vs_opencv.py).
    PnpBench(cmd_pose::PnpBenchArgs),
    /// The paper's evaluation over every frame of a dataset, K seeded perturbations each.
    Eval(cmd_eval::EvalArgs),
    /// Run the front end on one KITTI frame: pictures of every stage and a JSON summary.
    Inspect(cmd_inspect::InspectArgs),
    /// Turn frames (synthetic or real) into perturbed, preprocessed, labelled training shards (.npz).
    Dataset(cmd_dataset::DatasetArgs),
    /// Run the CNN (tract) on raw inputs: writes the dense descriptors and prints timings as JSON.
    Features(cmd_network::FeaturesArgs),
    /// Time the matching layer on one input set and print JSON (used by bench/matching_vs_numpy.py).
    MatchBench(cmd_match::MatchBenchArgs),
    /// Record one frame's inputs (sweep, image, oracle features, weights) for the firmware simulator.
    Record(cmd_record::RecordArgs),
    /// A whole recording (ROS 2 MCAP bag, or any dataset layout) in, one LiDAR -> camera extrinsic out.
    Calibrate(cmd_calibrate::CalibrateArgs),
    /// Write synthetic street frames (simulated HDL-64E + camera) in the KITTI object layout.
    Synth(cmd_synth::SynthArgs),
}

/// Runs the command. Output goes through [`eepnet_host::outln`]: a closed stdout (`| head`)
/// drops the rest of the output without a panic and the work goes on; a stdout that cannot be
/// written otherwise (a full disk) is an error, exit status 1.
fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cmd_demo::demo(&a),
        Command::PoseDemo(a) => cmd_pose::demo(&a),
        Command::PnpBench(a) => cmd_pose::pnp_bench(&a),
        Command::Register(a) => cmd_register::register(&a),
        Command::Eval(a) => cmd_eval::eval(&a),
        Command::Inspect(a) => cmd_inspect::inspect(&a),
        Command::MatchBench(a) => cmd_match::match_bench(&a),
        Command::Dataset(a) => cmd_dataset::dataset(&a),
        Command::Features(a) => cmd_network::features(&a),
        Command::Record(a) => cmd_record::record(&a),
        Command::Synth(a) => cmd_synth::synth(&a),
        Command::Calibrate(a) => cmd_calibrate::calibrate(&a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<cmd_common::NoPose>().is_some() => {
            eepnet_host::errln!("{e}");
            std::process::ExitCode::from(2)
        }
        Err(e) => {
            eepnet_host::errln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
