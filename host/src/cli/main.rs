//! `eepnet`: the EEPNet-rs command line, one module a command (`eepnet X` is in `X.rs`; the
//! arguments shared by the registering commands in `common.rs`) over the `eepnet_host` library.

use clap::{Parser, Subcommand};

mod calibrate;
mod common;
mod dataset;
mod demo;
mod eval;
mod inspect;
mod match_bench;
mod network;
mod pose;
mod record;
mod register;
mod synth;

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
    Demo(demo::DemoArgs),
    /// Run the pose-estimation stage alone (EPnP + RANSAC + LM) on a generated correspondence set.
    PoseDemo(pose::DemoArgs),
    /// Register one frame (KITTI object/odometry/raw, or PCD) through the whole pipeline.
    Register(register::RegisterArgs),
    /// Solve correspondence sets from a file and time the solver (used by bench/pnp_vs_opencv.py).
    PnpBench(pose::PnpBenchArgs),
    /// The paper's evaluation over every frame of a dataset, K seeded perturbations each.
    Eval(eval::EvalArgs),
    /// Run the front end on one KITTI frame: pictures of every stage and a JSON summary.
    Inspect(inspect::InspectArgs),
    /// Turn frames (synthetic or real) into perturbed, preprocessed, labelled training shards (.npz).
    Dataset(dataset::DatasetArgs),
    /// Run the CNN (tract) on raw inputs: writes the dense descriptors and prints timings as JSON.
    Features(network::FeaturesArgs),
    /// Time the matching layer on one input set and print JSON (used by bench/matching_vs_numpy.py).
    MatchBench(match_bench::MatchBenchArgs),
    /// Record one frame's inputs (sweep, image, oracle features, weights) for the firmware simulator.
    Record(record::RecordArgs),
    /// A whole recording (ROS 2 MCAP bag, or any dataset layout) in, one LiDAR -> camera extrinsic out.
    Calibrate(calibrate::CalibrateArgs),
    /// Write synthetic street frames (simulated HDL-64E + camera) in the KITTI object layout.
    Synth(synth::SynthArgs),
}

/// Runs the command. Output goes through [`eepnet_host::outln`]: a closed stdout (`| head`)
/// drops the rest of the output without a panic and the work goes on; a stdout that cannot be
/// written otherwise (a full disk) is an error, exit status 1.
fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => demo::demo(&a),
        Command::PoseDemo(a) => pose::demo(&a),
        Command::PnpBench(a) => pose::pnp_bench(&a),
        Command::Register(a) => register::register(&a),
        Command::Eval(a) => eval::eval(&a),
        Command::Inspect(a) => inspect::inspect(&a),
        Command::MatchBench(a) => match_bench::match_bench(&a),
        Command::Dataset(a) => dataset::dataset(&a),
        Command::Features(a) => network::features(&a),
        Command::Record(a) => record::record(&a),
        Command::Synth(a) => synth::synth(&a),
        Command::Calibrate(a) => calibrate::calibrate(&a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<common::NoPose>().is_some() => {
            eepnet_host::errln!("{e}");
            std::process::ExitCode::from(2)
        }
        Err(e) => {
            eepnet_host::errln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
