//! `eepnet register`: one frame through the whole pipeline.
//!
//! Exit status: 0 with a pose, 3 when the pipeline ran and found none (the reason is printed, and
//! the JSON line says `"ok": false`), 1 for input it cannot run on (the message names the
//! file), 2 for a usage error.

use eepnet_io::{errln, outln};
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;
use eepnet_core::pipeline::Config;
use eepnet_core::Pose;
use eepnet_host::report::figure::{outcome_panels, registration_figure};
use eepnet_host::report::{picture, text};
use eepnet_host::run::register::{posed_points, run_sample, FrameOutcome, RunOptions};
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::dataset::{Dataset, Sample};
use serde_json::json;

use crate::common::{
    run_setup, ConfigBuilder, FeatureArgs, NoPose, PipelineArg, PoseArgs, Usage, WindowArgs,
};

/// Arguments of `eepnet register`.
#[derive(Args, Debug)]
pub struct RegisterArgs {
    /// A dataset directory: KITTI object, odometry or raw layout, or PCD files with a camera
    /// intrinsics JSON (detected).
    #[arg(long)]
    pub data: PathBuf,
    /// Frame id, e.g. 000000 (`eepnet eval` lists the ids it runs).
    #[arg(long)]
    pub frame: String,
    /// Seed of the paper's perturbation (yaw in [0, 2pi), x, y in [-10, 10] m); without it the
    /// frame is registered as recorded.
    #[arg(long)]
    pub perturb_seed: Option<u64>,
    #[command(flatten)]
    pub net: FeatureArgs,
    /// Colour camera: 2 (left, P2 / image_2) or 3 (right, P3 / image_3); PCD data has one camera.
    #[arg(long, default_value_t = 2)]
    pub camera: usize,
    /// Replace this share of the correspondences by random pixels before RANSAC (robustness check).
    #[arg(long)]
    pub corrupt_matches: Option<f64>,
    #[command(flatten)]
    pub pose: PoseArgs,
    #[command(flatten)]
    pub window: WindowArgs,
    /// Write the registration figure (input, estimate, ground truth on the image) to this PNG.
    #[arg(long)]
    pub picture: Option<PathBuf>,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
    /// Write the frame's matching-layer inputs (the weights and the descriptors sampled at the
    /// edge pixels) to this file, for `eepnet match-bench --input` and
    /// `bench/matching_vs_numpy.py --input`.
    #[arg(long)]
    pub dump_matching: Option<PathBuf>,
    /// A nominal extrinsic to start from instead of the level prior's azimuth search: a
    /// `calibration.json` (its `T_lidar_to_camera`), a KITTI calibration file, or 12 / 16
    /// numbers (LiDAR -> camera, row-major). Guided matching runs around its predictions and
    /// replaces it only when its edge score is better. For a frame as recorded (not with
    /// `--perturb-seed`: the perturbation turns the sweep by an unknown yaw); the whole map is
    /// used unless `--window` says.
    #[arg(long, value_name = "FILE")]
    pub prior: Option<PathBuf>,
    /// How far off in azimuth `--prior` may be, degrees (0 to 30): the prior is turned about
    /// the LiDAR's z axis within this to lay the LiDAR edges on the camera's best (0: taken as
    /// it is).
    #[arg(long, default_value_t = 2.0, value_name = "DEG")]
    pub prior_deg: f32,
}

fn print_human(a: &RegisterArgs, config: &Config, s: &Sample, o: &FrameOutcome) -> Result<()> {
    outln!(
        "frame {} of {}, camera {}",
        a.frame,
        a.data.display(),
        a.camera
    )?;
    outln!(
        "{} points{}, image {} x {}",
        s.points.len(),
        if s.rings.is_some() {
            " with a ring field"
        } else {
            ""
        },
        s.image.width,
        s.image.height
    )?;
    text::print_outcome(o, config, a.perturb_seed)
}

/// `--prior`, read and checked against the other flags (usage errors: with `--perturb-seed`
/// or `--pipeline paper`, or `tf_static`, which only a recording has).
fn read_nominal(a: &RegisterArgs) -> Result<Option<Pose>> {
    let Some(path) = &a.prior else {
        return Ok(None);
    };
    let usage = |m: &str| anyhow::Error::new(Usage(format!("--prior {}: {m}", path.display())));
    if a.perturb_seed.is_some() {
        return Err(usage(
            "not with --perturb-seed: the paper's perturbation turns the sweep by an unknown yaw,              so no nominal extrinsic holds (register the frame as recorded)",
        ));
    }
    if a.pose.pipeline == PipelineArg::Paper {
        return Err(usage(
            "needs --pipeline geometry (the paper's pipeline has no prior)",
        ));
    }
    let spec = path.to_string_lossy();
    if spec == "tf_static" {
        return Err(usage(
            "tf_static is a recording's: use eepnet calibrate --bag",
        ));
    }
    crate::calibrate::read_prior(&spec, a.camera, None).map(Some)
}

/// `eepnet register`.
pub fn register(a: &RegisterArgs) -> Result<()> {
    if let Some(c) = a.corrupt_matches {
        if !(0.0..=1.0).contains(&c) {
            bail!("--corrupt-matches must be in [0, 1], got {c}");
        }
    }
    if let Some(path) = &a.picture {
        crate::common::check_picture_path(path, "--picture")?;
    }
    if let Some(path) = &a.dump_matching {
        eepnet_io::files::check_output_file(path, "--dump-matching")?;
    }
    let nominal = read_nominal(a)?;
    if !(0.0..=30.0).contains(&a.prior_deg) {
        return Err(Usage(format!("--prior-deg must be 0 to 30, got {}", a.prior_deg)).into());
    }
    let builder = ConfigBuilder::new()
        .pose(&a.pose)
        .nominal(nominal, a.prior_deg);
    let (config, features, window) = run_setup(builder, &a.net, &a.window)?;
    // A nominal extrinsic sees where it looks, not where the view head says.
    let window = match (nominal, a.window.window) {
        (Some(_), None) => eepnet_host::run::register::WindowMode::Off,
        _ => window,
    };
    let data = Dataset::open(&a.data, a.camera)?;
    let sample = data.load(&a.frame)?;
    for w in &sample.warnings {
        errln!("warning: {w}");
    }
    let mut ws = HostWorkspace::new(&config);
    let opts = RunOptions {
        camera: a.camera,
        perturb_seed: a.perturb_seed,
        corrupt: a
            .corrupt_matches
            .map(|c| (c, a.perturb_seed.unwrap_or(0) ^ 0xC0)),
        features,
        window,
        keep_matching_input: a.dump_matching.is_some(),
    };
    let o = run_sample(&sample, &config, &mut ws, &opts)?;
    print_human(a, &config, &sample, &o)?;
    if let Some(path) = &a.dump_matching {
        match &o.matching_input {
            Some(x) => {
                x.write(path)?;
                outln!(
                    "matching inputs: {} ({} x {} x {})",
                    path.display(),
                    x.n_r,
                    x.n_c,
                    x.dim
                )?;
            }
            None => errln!(
                "warning: the frame has no matching inputs (it did not reach the matching stage, or the stage refused its features); nothing written to {}",
                path.display()
            ),
        }
    }
    if let Some(path) = &a.picture {
        let posed = posed_points(&sample.points, o.perturbation.as_ref());
        let fig = registration_figure(
            &sample.image,
            &sample.intrinsics,
            &posed,
            &outcome_panels(&o),
        );
        picture::save(&fig, path)?;
        outln!("picture: {}", path.display())?;
    }
    if a.json {
        let mut j = text::outcome_json(&o);
        j.insert("frame".into(), json!(a.frame));
        j.insert("camera".into(), json!(a.camera));
        j.insert("perturb_seed".into(), json!(a.perturb_seed));
        j.insert("features".into(), json!(a.net.features().name()));
        j.insert("points".into(), json!(sample.points.len()));
        j.insert("ring_field".into(), json!(sample.rings.is_some()));
        outln!("{}", serde_json::Value::Object(j))?;
    }
    if let Err(e) = &o.result {
        return Err(NoPose(e.to_string()).into());
    }
    Ok(())
}
