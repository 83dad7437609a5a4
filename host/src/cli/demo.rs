//! `eepnet demo`: the main job on the embedded default. Renders a synthetic street (or loads a
//! real frame with `--data`), perturbs it by the paper's protocol, registers it with the
//! shipped model, prints what it did and writes the registration figure.

use eepnet_io::{errln, outln};
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use eepnet_core::pipeline::Config;
use eepnet_host::report::figure::{outcome_panels, registration_figure};
use eepnet_host::report::picture;
use eepnet_host::report::text;
use eepnet_host::run::register::{posed_points, run_sample, FrameOutcome, RunOptions};
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::dataset::{Dataset, Sample};
use eepnet_synth::{render_frame, SynthOptions};
use serde_json::json;

use crate::common::{run_setup, ConfigBuilder, FeatureArgs, NoPose, WindowArgs};

/// Arguments of `eepnet demo`.
#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  eepnet demo\n  eepnet demo --scene-seed 7 --perturb-seed 3 --out /tmp\n  eepnet demo --data ../shared/data/kitti --frame 000003"
)]
pub struct DemoArgs {
    /// Seed of the synthetic street (ignored with --data).
    #[arg(long, default_value_t = 2027)]
    pub scene_seed: u64,
    /// Seed of the paper's perturbation (yaw in [0, 2pi), x, y in [-10, 10] m).
    #[arg(long, default_value_t = 1)]
    pub perturb_seed: u64,
    /// A real dataset directory (any layout `eepnet register` reads) instead of a synthetic street.
    #[arg(long, requires = "frame")]
    pub data: Option<PathBuf>,
    /// Frame id within --data.
    #[arg(long, requires = "data")]
    pub frame: Option<String>,
    #[command(flatten)]
    pub net: FeatureArgs,
    #[command(flatten)]
    pub window: WindowArgs,
    /// Directory for the picture.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

fn load(a: &DemoArgs) -> Result<(String, Sample)> {
    match (&a.data, &a.frame) {
        (Some(d), Some(f)) => {
            let s = Dataset::open(d, 2)?.load(f)?;
            Ok((format!("frame {f} of {}", d.display()), s))
        }
        _ => {
            let frame = render_frame(a.scene_seed, 0, &SynthOptions::default())?;
            let what = format!(
                "synthetic street (seed {}, {:?})",
                a.scene_seed, frame.layout
            );
            let s = Sample::from_kitti(&frame.to_kitti("synthetic"), 2)?;
            Ok((what, s))
        }
    }
}

fn print(what: &str, a: &DemoArgs, config: &Config, s: &Sample, o: &FrameOutcome) -> Result<()> {
    outln!(
        "{what}: {} points, image {} x {}",
        s.points.len(),
        s.image.width,
        s.image.height
    )?;
    text::print_outcome(o, config, Some(a.perturb_seed))
}

/// `eepnet demo`.
pub fn demo(a: &DemoArgs) -> Result<()> {
    eepnet_io::files::check_output_dir(&a.out, "--out")?;
    // The geometry-first pipeline, as `register` and `eval` run it by default.
    let (config, features, window) = run_setup(ConfigBuilder::new(), &a.net, &a.window)?;
    let (what, sample) = load(a)?;
    for w in &sample.warnings {
        errln!("warning: {w}");
    }
    let mut ws = HostWorkspace::new(&config);
    let opts = RunOptions {
        window,
        keep_matching_input: false,
        ..RunOptions::perturbed(features, a.perturb_seed)
    };
    let o = run_sample(&sample, &config, &mut ws, &opts)?;
    print(&what, a, &config, &sample, &o)?;
    let path = a.out.join("eepnet-demo.png");
    let posed = posed_points(&sample.points, o.perturbation.as_ref());
    let fig = registration_figure(
        &sample.image,
        &sample.intrinsics,
        &posed,
        &outcome_panels(&o),
    );
    picture::save(&fig, &path)?;
    outln!("picture: {}", path.display())?;
    if a.json {
        let mut j = text::outcome_json(&o);
        j.insert("scene".into(), json!(what));
        j.insert("perturb_seed".into(), json!(a.perturb_seed));
        j.insert("features".into(), json!(a.net.features().name()));
        j.insert("picture".into(), json!(path.display().to_string()));
        outln!("{}", serde_json::Value::Object(j))?;
    }
    if let Err(e) = &o.result {
        return Err(NoPose(e.to_string()).into());
    }
    Ok(())
}
