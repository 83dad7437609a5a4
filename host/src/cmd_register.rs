//! `eepnet register`: one frame through the whole pipeline.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use eepnet_core::pipeline::Config;
use eepnet_host::kitti;
use eepnet_host::register::{run_frame, FeatureSource, FrameOutcome, RunOptions};
use eepnet_host::report;
use eepnet_host::workspace::HostWorkspace;
use serde_json::json;

/// Where descriptors come from.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Features {
    /// Ground-truth position codes: checks the pipeline and the calibration, not a network.
    Oracle,
}

/// Arguments of `eepnet register`.
#[derive(Args, Debug)]
pub struct RegisterArgs {
    /// A KITTI object-layout directory (velodyne/, image_2/, calib/).
    #[arg(long)]
    pub data: PathBuf,
    /// Frame id, e.g. 000000.
    #[arg(long)]
    pub frame: String,
    /// Seed of the paper's perturbation (yaw in [0, 2pi), x, y in [-10, 10] m); without it the
    /// frame is registered as recorded.
    #[arg(long)]
    pub perturb_seed: Option<u64>,
    /// Descriptor source.
    #[arg(long, value_enum, default_value_t = Features::Oracle)]
    pub features: Features,
    /// Colour camera: 2 (left, P2) or 3 (right, P3).
    #[arg(long, default_value_t = 2)]
    pub camera: usize,
    /// Replace this share of the correspondences by random pixels before RANSAC (robustness check).
    #[arg(long)]
    pub corrupt_matches: Option<f64>,
    /// RANSAC inlier threshold, full-resolution pixels.
    #[arg(long, default_value_t = Config::KITTI.ransac.threshold_px)]
    pub threshold_px: f64,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

fn print_human(a: &RegisterArgs, o: &FrameOutcome) {
    println!(
        "frame {} of {}, camera P{}",
        a.frame,
        a.data.display(),
        a.camera
    );
    match (&o.perturbation, a.perturb_seed) {
        (Some(p), Some(s)) => println!(
            "perturbation (seed {s}): yaw {:.2} deg, x {:.3} m, y {:.3} m",
            p.yaw_rad.to_degrees(),
            p.tx_m,
            p.ty_m
        ),
        _ => println!("no perturbation: registering the frame as recorded"),
    }
    if let Some(f) = &o.front {
        println!(
            "front end: {} rings, fill {:.1} %, {} reflectance and {} camera edge pixels",
            f.laser_ids.rings,
            100.0 * f.projection.fill_rate(&Config::KITTI.projection),
            f.edges_r.selected,
            f.edges_c.selected
        );
    }
    println!(
        "{} matches, {} correspondences",
        o.matches, o.correspondences
    );
    println!(
        "ground truth (LiDAR -> camera):\n{}",
        report::fmt_pose(&o.gt)
    );
    if let (Ok(r), Some(e)) = (&o.result, &o.error) {
        println!("estimate:\n{}", report::fmt_pose(&r.pose));
        println!(
            "RRE {:.4} deg (geodesic {:.4}), RTE {:.4} m, {} inliers, RMS {:.2} px, {} iterations",
            e.rre_deg, e.geodesic_deg, e.rte_m, r.inliers, r.rms_px, r.iterations
        );
    }
    let t = &o.timings_ms;
    println!(
        "ms: front end {:.1}, features {:.1}, matching {:.1}, correspondences {:.2}, pose {:.1}, total {:.1}",
        t.front_end, t.features, t.matching, t.correspondences, t.pose, t.total
    );
}

/// `eepnet register`.
pub fn register(a: &RegisterArgs) -> Result<()> {
    if a.camera != 2 && a.camera != 3 {
        bail!("--camera must be 2 or 3, got {}", a.camera);
    }
    if let Some(c) = a.corrupt_matches {
        if !(0.0..=1.0).contains(&c) {
            bail!("--corrupt-matches must be in [0, 1], got {c}");
        }
    }
    let frame = kitti::load_frame(&a.data, &a.frame)
        .with_context(|| format!("loading frame {} from {}", a.frame, a.data.display()))?;
    let mut config = Config::KITTI;
    config.ransac.threshold_px = a.threshold_px;
    let mut ws = HostWorkspace::new(&config);
    let opts = RunOptions {
        camera: a.camera,
        perturb_seed: a.perturb_seed,
        corrupt: a
            .corrupt_matches
            .map(|c| (c, a.perturb_seed.unwrap_or(0) ^ 0xC0)),
        features: match a.features {
            Features::Oracle => FeatureSource::Oracle,
        },
    };
    let o = run_frame(&frame, &config, &mut ws, &opts)?;
    print_human(a, &o);
    let ok = o.result.is_ok();
    if a.json {
        let mut j = json!({
            "frame": a.frame, "camera": a.camera, "perturb_seed": a.perturb_seed,
            "features": format!("{:?}", a.features).to_lowercase(),
            "matches": o.matches, "correspondences": o.correspondences,
            "gt_pose": o.gt.to_row_major_4x4(), "timings_ms": o.timings_ms,
            "ok": ok,
        });
        match (&o.result, &o.error) {
            (Ok(r), Some(e)) => {
                j["rre_deg"] = json!(e.rre_deg);
                j["rte_m"] = json!(e.rte_m);
                j["geodesic_deg"] = json!(e.geodesic_deg);
                j["inliers"] = json!(r.inliers);
                j["rms_px"] = json!(r.rms_px);
                j["pose"] = json!(r.pose.to_row_major_4x4());
            }
            (Err(e), _) => {
                j["error"] = json!(e.to_string());
                j["inliers"] = json!(0);
                j["pose"] = serde_json::Value::Null;
            }
            _ => {}
        }
        if let Some(f) = &o.front {
            j["edges_reflectance"] = json!(f.edges_r.selected);
            j["edges_camera"] = json!(f.edges_c.selected);
            j["rings"] = json!(f.laser_ids.rings);
        }
        println!("{j}");
    }
    if let Err(e) = &o.result {
        bail!("registration failed: {e}");
    }
    Ok(())
}
