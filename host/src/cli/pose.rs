//! `eepnet demo` (for now: the pose stage on a generated scene) and `eepnet pnp-bench`.

use eepnet_io::outln;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use eepnet_core::pose::ransac::{self, RansacConfig};
use eepnet_core::protocol::metrics::RegistrationError;
use eepnet_host::report::text;
use eepnet_synth::pnp_scene::{self, PnpSet, SceneSpec};
use serde_json::json;

use crate::common::RansacArgs;

/// RANSAC settings of the pose subcommands: the shared RANSAC flags and the benchmark's own.
#[derive(Args, Debug, Clone)]
pub struct PnpRansacArgs {
    #[command(flatten)]
    pub ransac: RansacArgs,
    /// RANSAC confidence that one sample was all inliers.
    #[arg(long, default_value_t = RansacConfig::PAPER.confidence)]
    pub confidence: f64,
    /// Skip the refit and Levenberg-Marquardt refinement on the inliers.
    #[arg(long)]
    pub no_refine: bool,
    /// RANSAC seed.
    #[arg(long, default_value_t = RansacConfig::PAPER.seed)]
    pub ransac_seed: u64,
}

impl PnpRansacArgs {
    /// The RANSAC settings, checked by the core ([`RansacConfig::first_invalid`], the one copy
    /// of the rules): a usage error names the flag.
    fn config(&self) -> Result<RansacConfig> {
        let mut cfg = RansacConfig {
            confidence: self.confidence,
            refine: !self.no_refine,
            seed: self.ransac_seed,
            ..RansacConfig::PAPER
        };
        self.ransac.apply(&mut cfg);
        let Some(bad) = cfg.first_invalid() else {
            return Ok(cfg);
        };
        let Some((flag, value)) = crate::common::ransac_flag(&cfg, bad) else {
            anyhow::bail!(
                "RANSAC configuration: ransac.{} must be {}",
                bad.field(),
                bad.rule()
            )
        };
        Err(crate::common::Usage(format!("{flag} {value}: must be {}", bad.rule())).into())
    }
}

/// Arguments of `eepnet demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Seed of the generated scene.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Candidate matches in the scene, 6 to 100000.
    #[arg(long, default_value_t = 3000, value_parser = crate::common::count::<6, 100_000>)]
    pub matches: usize,
    /// Share of true matches among them.
    #[arg(long, default_value_t = 0.4)]
    pub inlier_ratio: f64,
    /// Pixel noise on true matches (standard deviation), pixels.
    #[arg(long, default_value_t = 1.0)]
    pub noise_px: f64,
    #[command(flatten)]
    pub ransac: PnpRansacArgs,
    /// Print a JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `eepnet pnp-bench`.
#[derive(Args, Debug)]
pub struct PnpBenchArgs {
    /// An EPNPSET1 file (written by bench/pnp_vs_opencv.py).
    #[arg(long)]
    pub sets: PathBuf,
    /// Timed repeats per set (the median is reported), 1 to 1000.
    #[arg(long, default_value_t = 5, value_parser = crate::common::count::<1, 1000>)]
    pub repeats: usize,
    #[command(flatten)]
    pub ransac: PnpRansacArgs,
}

/// `eepnet demo`: generate, estimate, report.
pub fn demo(a: &DemoArgs) -> Result<()> {
    anyhow::ensure!(
        (0.0..=1.0).contains(&a.inlier_ratio),
        "--inlier-ratio must be in [0, 1], got {}",
        a.inlier_ratio
    );
    let set = pnp_scene::generate(&SceneSpec {
        n: a.matches,
        inlier_ratio: a.inlier_ratio,
        noise_px: a.noise_px,
        seed: a.seed,
    });
    let cfg = a.ransac.config()?;
    let mut mask = vec![false; set.corr.len()];
    let mut columns = vec![0.0; ransac::columns_len(set.corr.len())];
    let t0 = Instant::now();
    let out = ransac::estimate(&set.corr, &set.intrinsics, &cfg, &mut mask, &mut columns);
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    let true_inliers = set.is_inlier.iter().filter(|b| **b).count();
    outln!(
        "scene: {} candidate matches, {} true ({:.0} %), {:.1} px noise, seed {}",
        set.corr.len(),
        true_inliers,
        100.0 * a.inlier_ratio,
        a.noise_px,
        a.seed
    )?;
    outln!(
        "ground truth (LiDAR -> camera):\n{}",
        text::fmt_pose(&set.gt)
    )?;
    let out = out.context("pose estimation failed")?;
    let e = RegistrationError::between(&set.gt, &out.pose);
    outln!("estimate:\n{}", text::fmt_pose(&out.pose))?;
    outln!(
        "RRE {:.4} deg (geodesic {:.4} deg), RTE {:.4} m, {} inliers, {} RANSAC iterations, \
         reprojection RMS {:.3} px, {:.2} ms",
        e.rre_deg,
        e.geodesic_deg,
        e.rte_m,
        out.inliers,
        out.iterations,
        out.rms_px,
        ms
    )?;
    if a.json {
        let j = json!({
            "rre_deg": e.rre_deg, "rte_m": e.rte_m, "geodesic_deg": e.geodesic_deg,
            "inliers": out.inliers, "matches": set.corr.len(), "iterations": out.iterations,
            "rms_px": out.rms_px, "pose": out.pose.to_row_major_4x4(),
            "gt_pose": set.gt.to_row_major_4x4(), "seed": a.seed,
            "timings_ms": { "pose": ms },
        });
        outln!("{j}")?;
    }
    Ok(())
}

fn solve_timed(set: &PnpSet, cfg: &RansacConfig, repeats: usize) -> serde_json::Value {
    let mut mask = vec![false; set.corr.len()];
    let mut columns = vec![0.0; ransac::columns_len(set.corr.len())];
    let mut times = Vec::with_capacity(repeats.max(1));
    let mut solve = || {
        let t0 = Instant::now();
        let r = ransac::estimate(&set.corr, &set.intrinsics, cfg, &mut mask, &mut columns);
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        r
    };
    let mut result = solve();
    for _ in 1..repeats {
        result = solve();
    }
    times.sort_by(f64::total_cmp);
    let ms = times[times.len() / 2];
    match result {
        Ok(o) => {
            let e = RegistrationError::between(&set.gt, &o.pose);
            json!({"ms": ms, "ok": true, "rre_deg": e.rre_deg, "rte_m": e.rte_m,
                   "geodesic_deg": e.geodesic_deg, "inliers": o.inliers,
                   "iterations": o.iterations, "accurate": e.is_accurate()})
        }
        Err(err) => json!({"ms": ms, "ok": false, "error": err.to_string(), "accurate": false}),
    }
}

/// `eepnet pnp-bench`: solve every set of a file, timing each in-process; prints one JSON line.
pub fn pnp_bench(a: &PnpBenchArgs) -> Result<()> {
    if let Some(why) = eepnet_io::files::describe_path(&a.sets) {
        anyhow::bail!("cannot open {why}");
    }
    let file = std::fs::File::open(&a.sets)
        .with_context(|| format!("cannot open {}", a.sets.display()))?;
    eepnet_io::output::note_input(&a.sets);
    let sets = pnp_scene::read_sets(&mut std::io::BufReader::new(file))
        .with_context(|| format!("cannot read {}", a.sets.display()))?;
    let cfg = a.ransac.config()?;
    // Warm caches and the allocator once, untimed.
    if let Some(s) = sets.first() {
        let _ = solve_timed(s, &cfg, 1);
    }
    let results: Vec<_> = sets
        .iter()
        .map(|s| solve_timed(s, &cfg, a.repeats))
        .collect();
    outln!("{}", json!({ "results": results }))?;
    Ok(())
}
