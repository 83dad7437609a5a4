//! `eepnet eval`: the paper's evaluation over every frame of a dataset (see
//! [`eepnet_host::report::eval`] for the seeds and the rules), printed like the paper's Table 1, with
//! an optional JSON file of the figures and every case.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use eepnet_core::pipeline::Config;
use eepnet_core::pose::ransac::{HypothesisSource, RansacConfig};
use eepnet_core::pose::sampler::Sampling;
use eepnet_host::report::eval::{evaluate, AxisErrors, CaseResult, EvalOptions, Latency, Summary};
use eepnet_host::run::register::WindowMode;
use eepnet_host::run::timing::Span;
use eepnet_io::dataset::Dataset;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};

use eepnet_io::outln;

use crate::common::{
    check_cases, check_threads, run_setup, ConfigBuilder, FeatureArgs, PoseArgs, WindowArgs,
};

/// Arguments of `eepnet eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A dataset directory (KITTI object, odometry or raw layout, or PCD; detected).
    #[arg(long)]
    pub data: PathBuf,
    /// Seeded perturbations per frame (K).
    #[arg(long, default_value_t = 10)]
    pub perturbations: usize,
    /// Base seed S: case k of frame f uses perturbation seed S + K f + k.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub net: FeatureArgs,
    /// Colour camera: 2 (left, P2) or 3 (right, P3).
    #[arg(long, default_value_t = 2)]
    pub camera: usize,
    #[command(flatten)]
    pub window: WindowArgs,
    /// Only the first N frames (in id order; at least 1).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Worker threads (default: one per core; at most 4 per core).
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub pose: PoseArgs,
    /// Write the figures and every case to this JSON file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn lat(name: &str, l: &Latency) -> String {
    format!("{name:<16} {:>9.2} {:>9.2}", l.median, l.p99)
}

/// The table, in the paper's Table 1 columns plus bad rate and failures.
pub fn table(s: &Summary, label: &str) -> String {
    let mut t = String::new();
    t += &format!(
        "| {:<22} | {:<15} | {:<15} | {:>7} | {:>8} | {:>8} | {:>14} |\n",
        "method", "RTE (m)", "RRE (deg)", "Acc (%)", "bad (%)", "fail (%)", "time (ms, med)"
    );
    t += &format!(
        "|{}|{}|{}|{}|{}|{}|{}|\n",
        "-".repeat(24),
        "-".repeat(17),
        "-".repeat(17),
        "-".repeat(9),
        "-".repeat(10),
        "-".repeat(10),
        "-".repeat(16)
    );
    t += &format!(
        "| {:<22} | {:<15} | {:<15} | {:>7.2} | {:>8.2} | {:>8.2} | {:>14.1} |\n",
        label,
        format!("{:.3} +- {:.3}", s.rte.mean, s.rte.std),
        format!("{:.3} +- {:.3}", s.rre.mean, s.rre.std),
        100.0 * s.acc,
        100.0 * s.bad_rate,
        100.0 * s.failed_rate,
        s.latency_ms.total.median
    );
    t
}

/// `eepnet eval`.
pub fn eval(a: &EvalArgs) -> Result<()> {
    check_cases(1, a.perturbations)?;
    anyhow::ensure!(a.frames != Some(0), "--frames must be at least 1");
    if let Some(n) = a.threads {
        anyhow::ensure!(
            n >= 1,
            "--threads must be at least 1 (omit it for one per core)"
        );
        check_threads("--threads", n)?;
    }
    if let Some(path) = &a.json {
        eepnet_io::files::check_output_file(path, "--json")?;
    }
    // Frames run in parallel, each CNN on `--cnn-threads` (default 1).
    let (config, features, window) =
        run_setup(ConfigBuilder::new().pose(&a.pose), &a.net, &a.window)?;
    let data = Dataset::open(&a.data, a.camera)?;
    let mut ids = data.frame_ids()?;
    anyhow::ensure!(!ids.is_empty(), "{}: no frames", a.data.display());
    if let Some(n) = a.frames {
        ids.truncate(n);
    }
    let opts = EvalOptions {
        perturbations: a.perturbations,
        seed: a.seed,
        features,
        window,
    };
    let total = check_cases(ids.len(), a.perturbations)? as u64;
    outln!(
        "eval: {} frames of {} ({:?}, camera {}), {} perturbations each, seed {}, {} features",
        ids.len(),
        a.data.display(),
        data.layout,
        a.camera,
        a.perturbations,
        a.seed,
        a.net.features().name()
    )?;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} cases, {elapsed} elapsed, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let pool = {
        let mut b = rayon::ThreadPoolBuilder::new();
        if let Some(n) = a.threads {
            b = b.num_threads(n);
        }
        b.build().context("starting the worker threads")?
    };
    let t0 = std::time::Instant::now();
    let cases = pool.install(|| evaluate(&data, &ids, &config, &opts, &|| bar.inc(1)));
    bar.finish_and_clear();
    let cases = cases?;
    let wall = t0.elapsed().as_secs_f64();
    let s = Summary::of(&cases, ids.len(), a.perturbations, a.seed);
    print_summary(a, window, &s, &cases)?;
    outln!(
        "wall {:.1} s on {} threads",
        wall,
        pool.current_num_threads()
    )?;
    if let Some(path) = &a.json {
        let j = summary_json(a, &config, window, &s, &cases, wall);
        let text = serde_json::to_string_pretty(&j)?;
        eepnet_io::files::write_atomic(path, text.as_bytes())?;
        outln!("json: {}", path.display())?;
        outln!(
            "cdf: {}",
            eepnet_host::report::cdf_plot::write_beside(path, &cases)?.display()
        )?;
    }
    Ok(())
}

/// The summary `eval` prints: the paper's table, Acc with its interval, correspondences, the
/// window, latency per stage.
fn print_summary(
    a: &EvalArgs,
    window: WindowMode,
    s: &Summary,
    cases: &[CaseResult],
) -> Result<()> {
    let label = format!("EEPNet-rs ({})", a.net.features().name());
    eepnet_io::out!("{}", table(s, &label))?;
    let registered = cases.iter().filter(|c| c.ok).count();
    outln!(
        "Acc {:.2} % of {} cases, 95 % interval {:.1} .. {:.1} % (Wilson)",
        100.0 * s.acc,
        s.cases,
        100.0 * s.acc_ci95.0,
        100.0 * s.acc_ci95.1
    )?;
    if registered == 0 {
        outln!("{} cases: none registered (no pose in any)", s.cases)?;
    } else {
        outln!(
            "{} cases: {registered} registered, {} with no pose; registered only: RTE {:.3} +- {:.3} m, RRE {:.3} +- {:.3} deg",
            s.cases,
            s.cases - registered,
            s.rte_registered.mean,
            s.rte_registered.std,
            s.rre_registered.mean,
            s.rre_registered.std
        )?;
    }
    outln!(
        "correspondences per case {:.1}, of them true (within {} px of the ground truth) {:.1}: {:.1} %",
        s.correspondences_mean,
        a.pose.ransac.threshold_px,
        s.true_correspondences_mean,
        100.0 * s.true_share
    )?;
    outln!(
        "LiDAR edge pixels matched that the camera sees: {:.1} %",
        100.0 * s.edges_in_view_share
    )?;
    if let Some(w) = &s.window {
        outln!(
            "window ({:?}) in {} cases: used in {:.1} %; median {:.0} columns from the true window, within 32 columns in {:.1} % ({:.1} % of the used)",
            window,
            w.cases,
            100.0 * w.used,
            w.error_columns_median,
            100.0 * w.within_32,
            100.0 * w.used_within_32
        )?;
    }
    if let Some(d) = &s.level_doubtful {
        let pct = |a: Option<f64>| a.map_or("-".to_string(), |a| format!("{:.1} %", 100.0 * a));
        outln!(
            "level prior doubtful in {:.1} % of {} cases: Acc {} among them, {} among the rest",
            100.0 * d.share,
            d.cases,
            pct(d.acc_flagged),
            pct(d.acc_unflagged)
        )?;
    }
    if let Some(h) = &s.hypotheses {
        let pct = |a: Option<f64>| a.map_or("-".to_string(), |a| format!("{:.1} %", 100.0 * a));
        outln!(
            "azimuth hypotheses tested in {:.1} % of {} cases: the estimate went on in {:.1} % of \
             them (Acc {}), a runner-up in {:.1} % (Acc {}), dense matching in {:.1} % (Acc {})",
            100.0 * h.tested,
            h.cases,
            100.0 * (1.0 - h.runner_up - h.dense),
            pct(h.acc_estimate),
            100.0 * h.runner_up,
            pct(h.acc_runner_up),
            100.0 * h.dense,
            pct(h.acc_dense)
        )?;
    }
    if let Some(r) = &s.rotation_axes {
        let prior = s.prior.as_ref().and_then(|p| p.rotation_axes);
        let axes = |r: &AxisErrors| {
            format!(
                "pitch {:.2}, azimuth {:.2}, roll {:.2}",
                r.pitch_median_deg, r.azimuth_median_deg, r.roll_median_deg
            )
        };
        outln!(
            "rotation error about the camera's axes, median |deg|: {}{}",
            axes(r),
            prior.map_or(String::new(), |p| format!("; the prior's: {}", axes(&p)))
        )?;
    }
    outln!("latency per stage (ms)   median       p99")?;
    for span in Span::ALL {
        outln!("  {}", lat(span.name(), s.latency_ms.get(span)))?;
    }
    Ok(())
}

/// The RANSAC settings the run used (`hypotheses`: `guide` means LM from the prior pose where a
/// frame has one, EPnP elsewhere).
fn ransac_json(r: &RansacConfig) -> Value {
    json!({
        "threshold_px": r.threshold_px,
        "max_iterations": r.max_iterations,
        "sample_size": r.sample_size,
        "hypotheses": match r.hypotheses {
            HypothesisSource::FromGuide => "guide",
            HypothesisSource::Epnp => "epnp",
        },
        "sampling": match r.sampling {
            Sampling::Uniform => json!({"kind": "uniform"}),
            Sampling::Prosac { growth_samples } =>
                json!({"kind": "prosac", "growth_samples": growth_samples}),
        },
        "min_inliers": r.min_inliers,
    })
}

/// `--json`: the summary, the settings of the run, and every case.
fn summary_json(
    a: &EvalArgs,
    config: &Config,
    window: WindowMode,
    s: &Summary,
    cases: &[CaseResult],
    wall: f64,
) -> Value {
    let mut v = json!({
        "acc": s.acc, "acc_ci95": [s.acc_ci95.0, s.acc_ci95.1], "bad_rate": s.bad_rate, "failed_rate": s.failed_rate,
        "rte_mean": s.rte.mean, "rte_std": s.rte.std,
        "rre_mean": s.rre.mean, "rre_std": s.rre.std,
        "geodesic_mean": s.geodesic.mean, "geodesic_std": s.geodesic.std,
        "rte_registered": s.rte_registered, "rre_registered": s.rre_registered,
        "rte": s.rte, "rre": s.rre, "geodesic": s.geodesic,
        "pipeline": a.pose.pipeline, "from_matching": s.from_matching,
        "improved_on_prior": s.improved_on_prior, "psi": s.psi, "prior": s.prior,
        "level_doubtful": s.level_doubtful,
        "corridors": {"radius_px": config.prior.corridor_px,
                      "distance_weight": config.prior.corridor_distance_weight,
                      "rounds": config.prior.corridor_rounds, "summary": s.corridors},
        "correspondences_mean": s.correspondences_mean,
        "true_correspondences_mean": s.true_correspondences_mean,
        "true_share": s.true_share,
        "edges_in_view_share": s.edges_in_view_share,
        "window": {"mode": window, "width": config.window.width,
                   "max_edges": config.window.max_edges,
                   "min_confidence": config.window.min_confidence, "summary": s.window},
        "cases": s.cases, "frames": s.frames, "perturbations": s.perturbations,
        "seed": s.seed, "camera": a.camera, "features": a.net.features().name(),
        "ransac": ransac_json(&config.ransac),
        "data": a.data.display().to_string(),
        "latency_ms": s.latency_ms, "wall_s": wall,
        "per_case": cases,
    });
    // Beside the macro's (its recursion limit is reached with every key in one call).
    v["hypotheses"] = json!(s.hypotheses);
    v["rotation_axes"] = json!(s.rotation_axes);
    v
}
