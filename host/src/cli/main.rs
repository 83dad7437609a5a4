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
    /// Read sweeps that have no intensity field (PCD, PointCloud2) with intensity 0 instead of
    /// refusing them: the reflectance map is then flat and the registration far less reliable.
    #[arg(long, global = true)]
    no_intensity: bool,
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

/// Exit status: registered (or the command's work done).
const EXIT_OK: u8 = 0;
/// Exit status: bad input, or an input or output that cannot be read or written.
const EXIT_INPUT: u8 = 1;
/// Exit status: a usage error (clap's own, or a flag's value out of its stated range).
const EXIT_USAGE: u8 = 2;
/// Exit status: the pipeline ran and found no pose, or a calibration's verdict is `failed`.
const EXIT_NO_POSE: u8 = 3;

/// Runs the command. Output goes through [`eepnet_io::outln`]: a closed stdout (`| head`)
/// drops the rest of the output without a panic and the work goes on; a stdout that cannot be
/// written otherwise (a full disk) is an error, exit status 1. Exit statuses: [`EXIT_OK`],
/// [`EXIT_INPUT`], [`EXIT_USAGE`], [`EXIT_NO_POSE`] (README, "Exit status"); SIGINT and
/// SIGTERM exit with 130 and 143 after removing the run's temporary files.
fn main() -> std::process::ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return std::process::ExitCode::from(if e.use_stderr() {
                EXIT_USAGE
            } else {
                EXIT_OK // --help, --version
            });
        }
    };
    eepnet_io::checks::set_no_intensity(cli.no_intensity);
    if let Err(e) = eepnet_io::output::install_signal_cleanup() {
        eepnet_io::errln!("warning: {e:#}; an interrupted run may leave temporary files");
    }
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
        Ok(()) => std::process::ExitCode::from(EXIT_OK),
        Err(e) if e.downcast_ref::<common::NoPose>().is_some() => {
            eepnet_io::errln!("{e}");
            std::process::ExitCode::from(EXIT_NO_POSE)
        }
        Err(e) if e.downcast_ref::<common::Usage>().is_some() => {
            eepnet_io::errln!("error: {e:#}");
            std::process::ExitCode::from(EXIT_USAGE)
        }
        Err(e) => {
            eepnet_io::errln!("error: {e:#}");
            std::process::ExitCode::from(EXIT_INPUT)
        }
    }
}
