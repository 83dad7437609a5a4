//! The paper's evaluation (section 4, Table 1): every frame of a dataset under `K` seeded
//! perturbations, with the figures of ARCHITECTURE.md "Conventions".
//!
//! - Case `k` of frame `f` (0-based, in [`eepnet_io::dataset::Dataset::frame_ids`] order) uses the
//!   perturbation seed `S + K f + k`, so `eepnet register --frame ID --perturb-seed SEED`
//!   repeats any one case exactly.
//! - Acc = share of cases with RRE < 5 deg and RTE < 2 m; bad rate = share with RRE > 10 deg or
//!   RTE > 5 m; a case with no pose counts as inaccurate and bad, and its share is reported too.
//! - RTE and RRE mean +- std (population std) over *all* cases: a case with no pose is scored
//!   with the error of the extrinsic the user had before registering (the recorded calibration,
//!   which the perturbation has moved away from the truth: a fair stand-in for "no answer"), so
//!   a failure can only raise the means. The means over the registered cases alone are reported
//!   beside them.
//! - Latency: median and 99th percentile (nearest rank) of each stage over all cases.

use anyhow::{Context, Result};
use eepnet_core::matching::CorridorStats;
use eepnet_core::pipeline::{Config, PoseSource};
use eepnet_core::protocol::metrics::RegistrationError;
use rayon::prelude::*;

use crate::run::register::{
    rotation_error_camera_deg, run_sample, source_name, ChosenReport, FeatureSource, PriorReport,
    RunOptions, WindowMode, WindowReport,
};
use crate::run::timing::{StageTimes, StageTimings};
use crate::run::workspace::HostWorkspace;
use eepnet_io::dataset::Dataset;

/// One frame under one perturbation.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CaseResult {
    /// Frame id.
    pub frame: String,
    /// Perturbation seed.
    pub seed: u64,
    /// Whether a pose came out.
    pub ok: bool,
    /// Why not, when no pose came out.
    pub failure: Option<String>,
    /// Errors of the estimate; of the input extrinsic when no pose came out (module doc).
    pub rre_deg: f64,
    /// See `rre_deg`, metres.
    pub rte_m: f64,
    /// Geodesic rotation error, degrees (same rule).
    pub geodesic_deg: f64,
    /// The estimate's rotation error in the camera's axes (pitch, azimuth, roll), degrees,
    /// when a pose came out (`run::register::rotation_error_camera_deg`).
    pub rotation_error_camera_deg: Option<[f64; 3]>,
    /// RANSAC inliers (0 without a pose).
    pub inliers: usize,
    /// Matches of the matching layer.
    pub matches: usize,
    /// Correspondences handed to RANSAC.
    pub correspondences: usize,
    /// Of those, the ones within the RANSAC threshold of the ground truth (a diagnostic of the
    /// features: the inliers a perfect RANSAC would find).
    pub true_correspondences: usize,
    /// The window stage, when it ran.
    pub window: Option<WindowReport>,
    /// LiDAR edge pixels handed to the matcher that the camera sees.
    pub edges_in_view: usize,
    /// LiDAR edge pixels handed to the matcher.
    pub edges_matched: usize,
    /// Per-stage milliseconds.
    pub timings_ms: StageTimings,
    /// Which stage produced the pose (`prior` or `matching`), when one came out.
    #[serde(serialize_with = "source_json")]
    pub source: Option<PoseSource>,
    /// The rig prior's pose and azimuth, when it ran and found a direction.
    pub prior: Option<PriorReport>,
    /// Guided matching: reflectance edge pixels with candidates, candidate pairs scored, rows
    /// capped at `MAX_CANDIDATES`, when it ran.
    #[serde(serialize_with = "corridors_json")]
    pub corridors: Option<CorridorStats>,
    /// The error scored when no pose comes out (the input extrinsic's; module doc).
    #[serde(skip)]
    pub fallback: RegistrationError,
}

impl CaseResult {
    /// The same case scored on the prior pose alone: no pose (the input's error) when the
    /// prior found no direction.
    fn prior_only(&self, fallback: RegistrationError) -> Self {
        let e = self.prior.and_then(|p| p.error);
        let e2 = e.unwrap_or(fallback);
        Self {
            ok: e.is_some(),
            failure: e.is_none().then(|| "no prior".to_string()),
            rre_deg: e2.rre_deg,
            rte_m: e2.rte_m,
            geodesic_deg: e2.geodesic_deg,
            rotation_error_camera_deg: self.prior.and_then(|p| p.rotation_error_camera_deg),
            source: e.map(|_| PoseSource::Prior),
            prior: None,
            ..self.clone()
        }
    }

    /// Acc predicate (false without a pose).
    pub fn accurate(&self) -> bool {
        self.ok && self.error().is_accurate()
    }

    /// Bad predicate (true without a pose).
    pub fn bad(&self) -> bool {
        !self.ok || self.error().is_bad()
    }

    fn error(&self) -> RegistrationError {
        RegistrationError {
            rte_m: self.rte_m,
            rre_deg: self.rre_deg,
            geodesic_deg: self.geodesic_deg,
        }
    }
}

/// Mean, population standard deviation, median and 90th percentile (nearest rank).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population).
    pub std: f64,
    /// Median.
    pub median: f64,
    /// 90th percentile (nearest rank).
    pub p90: f64,
}

impl MeanStd {
    /// Of `v` (zeros when empty).
    pub fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Self::default();
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
        Self {
            mean,
            std: var.sqrt(),
            median: quantile(v, 0.5),
            p90: quantile(v, 0.9),
        }
    }
}

/// The `q` quantile of `v` (nearest rank; 0 when empty).
pub fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return 0.0;
    }
    let rank = (q * s.len() as f64).ceil() as usize;
    s[rank.clamp(1, s.len()) - 1]
}

/// Median and 99th percentile, milliseconds.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Latency {
    /// Median.
    pub median: f64,
    /// 99th percentile (nearest rank).
    pub p99: f64,
}

impl Latency {
    /// Of `v`.
    pub fn of(v: &[f64]) -> Self {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if s.is_empty() {
                0.0
            } else {
                let rank = (q * s.len() as f64).ceil() as usize;
                s[rank.clamp(1, s.len()) - 1]
            }
        };
        Self {
            median: at(0.5),
            p99: at(0.99),
        }
    }
}

/// Latency of each stage (the core's, the features and the whole frame), serialised with the
/// keys of [`StageTimings`].
pub type StageLatency = StageTimes<Latency>;

/// The evaluation's figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// Cases run (frames x K).
    pub cases: usize,
    /// Frames.
    pub frames: usize,
    /// Perturbations per frame.
    pub perturbations: usize,
    /// Base seed `S`.
    pub seed: u64,
    /// Acc, share 0..1.
    pub acc: f64,
    /// 95 % Wilson score interval of Acc, shares 0..1: how far the true rate may lie from `acc`
    /// given only `cases` draws (at 60 cases an Acc of 10 % spans about 5 to 20 %).
    pub acc_ci95: (f64, f64),
    /// Bad rate, share 0..1.
    pub bad_rate: f64,
    /// Share of cases with no pose.
    pub failed_rate: f64,
    /// RTE over all cases (failures scored as in the module doc), metres.
    pub rte: MeanStd,
    /// RRE over all cases, degrees.
    pub rre: MeanStd,
    /// Geodesic rotation error over all cases, degrees.
    pub geodesic: MeanStd,
    /// RTE over the registered cases only.
    pub rte_registered: MeanStd,
    /// RRE over the registered cases only.
    pub rre_registered: MeanStd,
    /// Correspondences per case, mean.
    pub correspondences_mean: f64,
    /// True correspondences (within the RANSAC threshold of the ground truth) per case, mean.
    pub true_correspondences_mean: f64,
    /// Share of all correspondences that are true.
    pub true_share: f64,
    /// Share of the LiDAR edge pixels handed to the matcher that the camera sees.
    pub edges_in_view_share: f64,
    /// The window stage over the cases, when it ran.
    pub window: Option<WindowSummary>,
    /// Per-stage latency.
    pub latency_ms: StageLatency,
    /// Share of cases whose pose came from matching rather than the prior.
    pub from_matching: f64,
    /// Share of the cases with a prior where the final pose is nearer the truth than the prior
    /// (geodesic and translation error both lower): what the stages after the prior add.
    pub improved_on_prior: Option<f64>,
    /// The azimuth search's error against the truth, over the cases with a prior.
    pub psi: Option<PsiSummary>,
    /// How often the level prior said it was doubtful, and Acc on each side of that flag.
    pub level_doubtful: Option<DoubtSummary>,
    /// How often the azimuth hypotheses were tested, which went on, and Acc after each.
    pub hypotheses: Option<HypothesisSummary>,
    /// The same figures for the prior pose alone (`None` without a prior).
    pub prior: Option<Box<Summary>>,
    /// Guided matching over the cases where it ran (`None`: it never did).
    pub corridors: Option<CorridorSummary>,
    /// Median absolute rotation error per camera axis over the cases with a pose (`None`:
    /// none), degrees: which axis the error lies in.
    pub rotation_axes: Option<AxisErrors>,
}

/// What the guided matching's corridors held, over the cases where it ran: the figures the
/// matching cost and the firmware budget rest on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CorridorSummary {
    /// Cases where it ran.
    pub cases: usize,
    /// Reflectance edge pixels with at least one candidate, per case, mean.
    pub rows_mean: f64,
    /// Candidates per such row, mean over all rows of all cases.
    pub candidates_per_row: f64,
    /// Share of rows whose scan stopped at `MAX_CANDIDATES`.
    pub capped_share: f64,
    /// Mutual matches per case, mean.
    pub matches_mean: f64,
}

impl CorridorSummary {
    fn of(cases: &[CaseResult]) -> Option<Self> {
        let c: Vec<CorridorStats> = cases.iter().filter_map(|c| c.corridors).collect();
        if c.is_empty() {
            return None;
        }
        let n = c.len() as f64;
        let rows: usize = c.iter().map(|s| s.rows).sum();
        Some(Self {
            cases: c.len(),
            rows_mean: rows as f64 / n,
            candidates_per_row: c.iter().map(|s| s.candidates).sum::<usize>() as f64
                / rows.max(1) as f64,
            capped_share: c.iter().map(|s| s.capped).sum::<usize>() as f64 / rows.max(1) as f64,
            matches_mean: c.iter().map(|s| s.matches).sum::<usize>() as f64 / n,
        })
    }
}

/// The azimuth search's error distribution (degrees, absolute).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PsiSummary {
    /// Cases with a prior.
    pub cases: usize,
    /// Median absolute error, degrees.
    pub median_deg: f64,
    /// 90th percentile, degrees.
    pub p90_deg: f64,
    /// Share within 1 degree (of all cases, a case without a prior counting as outside).
    pub within_1deg: f64,
    /// Share within 2 degrees (same rule).
    pub within_2deg: f64,
}

impl PsiSummary {
    fn of(cases: &[CaseResult]) -> Option<Self> {
        let e: Vec<f64> = cases
            .iter()
            .filter_map(|c| c.prior.and_then(|p| p.psi_error_deg))
            .map(f64::abs)
            .collect();
        if e.is_empty() {
            return None;
        }
        let n = cases.len().max(1) as f64;
        let within = |d: f64| e.iter().filter(|x| **x <= d).count() as f64 / n;
        Some(Self {
            cases: e.len(),
            median_deg: quantile(&e, 0.5),
            p90_deg: quantile(&e, 0.9),
            within_1deg: within(1.0),
            within_2deg: within(2.0),
        })
    }
}

/// The share of `true` among `flags` (`None` when there are none): Acc over one side of a split.
fn share_true(flags: impl Iterator<Item = bool>) -> Option<f64> {
    let (n, yes) = flags.fold((0usize, 0usize), |(n, y), f| (n + 1, y + usize::from(f)));
    (n > 0).then(|| yes as f64 / n as f64)
}

/// The level prior's doubt flag (`PriorReport::level_doubtful`) against the outcome: a flag
/// that is worth reading flags the wrong cases and spares the right ones.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct DoubtSummary {
    /// Cases with a prior.
    pub cases: usize,
    /// Share of them flagged doubtful.
    pub share: f64,
    /// Acc (final pose) among the flagged cases (`None`: none flagged).
    pub acc_flagged: Option<f64>,
    /// Acc among the others (`None`: all flagged).
    pub acc_unflagged: Option<f64>,
}

impl DoubtSummary {
    fn of(cases: &[CaseResult]) -> Option<Self> {
        let with: Vec<(bool, bool)> = cases
            .iter()
            .filter_map(|c| c.prior.map(|p| (p.level_doubtful, c.accurate())))
            .collect();
        if with.is_empty() {
            return None;
        }
        let acc = |flag: bool| share_true(with.iter().filter(|w| w.0 == flag).map(|w| w.1));
        Some(Self {
            cases: with.len(),
            share: with.iter().filter(|w| w.0).count() as f64 / with.len() as f64,
            acc_flagged: acc(true),
            acc_unflagged: acc(false),
        })
    }
}

/// The azimuth hypotheses over the cases with a prior (`PriorReport::chosen_hypothesis`): how
/// often the azimuth had no clear winner, so that its runners-up (and dense matching, when on)
/// were tested too, which one went on, and Acc after each choice.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct HypothesisSummary {
    /// Cases with a prior.
    pub cases: usize,
    /// Share of them where more than the estimate was tested.
    pub tested: f64,
    /// Of those, the share where a runner-up went on, and where the dense run did.
    pub runner_up: f64,
    /// See `runner_up`.
    pub dense: f64,
    /// Acc among the tested cases where the estimate went on, a runner-up did, the dense run did
    /// (`None`: no such case).
    pub acc_estimate: Option<f64>,
    /// See `acc_estimate`.
    pub acc_runner_up: Option<f64>,
    /// See `acc_estimate`.
    pub acc_dense: Option<f64>,
}

impl HypothesisSummary {
    fn of(cases: &[CaseResult]) -> Option<Self> {
        let with: Vec<&CaseResult> = cases.iter().filter(|c| c.prior.is_some()).collect();
        if with.is_empty() {
            return None;
        }
        // 0: the estimate, 1: a runner-up, 2: dense; per tested case, with its accuracy.
        let tested: Vec<(u8, bool)> = with
            .iter()
            .filter_map(|c| {
                let which = match c.prior?.chosen_hypothesis? {
                    ChosenReport::Azimuth(0) => 0,
                    ChosenReport::Azimuth(_) => 1,
                    ChosenReport::Dense(_) => 2,
                };
                Some((which, c.accurate()))
            })
            .collect();
        let n = tested.len().max(1) as f64;
        let share = |w: u8| tested.iter().filter(|t| t.0 == w).count() as f64 / n;
        let acc = |w: u8| share_true(tested.iter().filter(|t| t.0 == w).map(|t| t.1));
        Some(Self {
            cases: with.len(),
            tested: tested.len() as f64 / with.len() as f64,
            runner_up: share(1),
            dense: share(2),
            acc_estimate: acc(0),
            acc_runner_up: acc(1),
            acc_dense: acc(2),
        })
    }
}

/// How the window stage did over the cases where it ran.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct WindowSummary {
    /// Cases where it ran.
    pub cases: usize,
    /// Share of them where its confidence let it select the edges inside the window.
    pub used: f64,
    /// Median columns between its centre and the true window's.
    pub error_columns_median: f64,
    /// Share of cases (ground truth known) within 32 columns (11 deg) of the true centre.
    pub within_32: f64,
    /// Share of the used ones within 32 columns.
    pub used_within_32: f64,
}

impl WindowSummary {
    fn of(cases: &[CaseResult]) -> Option<Self> {
        let w: Vec<&WindowReport> = cases.iter().filter_map(|c| c.window.as_ref()).collect();
        if w.is_empty() {
            return None;
        }
        let errs: Vec<f64> = w
            .iter()
            .filter_map(|r| r.error_columns)
            .map(f64::from)
            .collect();
        let near = |r: &&&WindowReport| r.error_columns.is_some_and(|e| e <= 32.0);
        let used: Vec<&&WindowReport> = w.iter().filter(|r| r.used).collect();
        let frac = |k: usize, n: usize| k as f64 / n.max(1) as f64;
        Some(Self {
            cases: w.len(),
            used: frac(used.len(), w.len()),
            error_columns_median: Latency::of(&errs).median,
            within_32: frac(w.iter().filter(near).count(), errs.len()),
            used_within_32: frac(used.iter().copied().filter(near).count(), used.len()),
        })
    }
}

impl Summary {
    /// Figures of `cases`.
    pub fn of(cases: &[CaseResult], frames: usize, perturbations: usize, seed: u64) -> Self {
        let n = cases.len().max(1) as f64;
        let share =
            |f: &dyn Fn(&CaseResult) -> bool| cases.iter().filter(|c| f(c)).count() as f64 / n;
        let col = |f: &dyn Fn(&CaseResult) -> f64, only_ok: bool| -> Vec<f64> {
            cases.iter().filter(|c| c.ok || !only_ok).map(f).collect()
        };
        let lat = |f: &dyn Fn(&StageTimings) -> f64| {
            Latency::of(&cases.iter().map(|c| f(&c.timings_ms)).collect::<Vec<_>>())
        };
        let accurate = cases.iter().filter(|c| c.accurate()).count();
        let corr: usize = cases.iter().map(|c| c.correspondences).sum();
        let good: usize = cases.iter().map(|c| c.true_correspondences).sum();
        Self {
            cases: cases.len(),
            frames,
            perturbations,
            seed,
            acc: accurate as f64 / n,
            acc_ci95: wilson_interval(accurate, cases.len(), 1.959_964),
            bad_rate: share(&CaseResult::bad),
            failed_rate: share(&|c| !c.ok),
            rte: MeanStd::of(&col(&|c| c.rte_m, false)),
            rre: MeanStd::of(&col(&|c| c.rre_deg, false)),
            geodesic: MeanStd::of(&col(&|c| c.geodesic_deg, false)),
            rte_registered: MeanStd::of(&col(&|c| c.rte_m, true)),
            rre_registered: MeanStd::of(&col(&|c| c.rre_deg, true)),
            correspondences_mean: corr as f64 / n,
            true_correspondences_mean: good as f64 / n,
            true_share: good as f64 / corr.max(1) as f64,
            edges_in_view_share: cases.iter().map(|c| c.edges_in_view).sum::<usize>() as f64
                / cases.iter().map(|c| c.edges_matched).sum::<usize>().max(1) as f64,
            window: WindowSummary::of(cases),
            latency_ms: StageLatency::from_fn(|span| lat(&|t| *t.get(span))),
            from_matching: share(&|c| c.source == Some(PoseSource::Matching)),
            improved_on_prior: improved_on_prior(cases),
            psi: PsiSummary::of(cases),
            level_doubtful: DoubtSummary::of(cases),
            hypotheses: HypothesisSummary::of(cases),
            prior: cases.iter().any(|c| c.prior.is_some()).then(|| {
                let p: Vec<CaseResult> = cases.iter().map(|c| c.prior_only(c.fallback)).collect();
                Box::new(Self::of(&p, frames, perturbations, seed))
            }),
            corridors: CorridorSummary::of(cases),
            rotation_axes: AxisErrors::of(cases),
        }
    }
}

/// Median absolute rotation error about each camera axis ([`CaseResult::rotation_error_camera_deg`]),
/// degrees.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct AxisErrors {
    /// About the camera's x axis: the optical axis up or down.
    pub pitch_median_deg: f64,
    /// About the camera's y axis: the azimuth.
    pub azimuth_median_deg: f64,
    /// About the optical axis.
    pub roll_median_deg: f64,
}

impl AxisErrors {
    fn of(cases: &[CaseResult]) -> Option<Self> {
        let v: Vec<[f64; 3]> = cases
            .iter()
            .filter_map(|c| c.rotation_error_camera_deg)
            .collect();
        if v.is_empty() {
            return None;
        }
        let axis = |i: usize| Latency::of(&v.iter().map(|e| e[i].abs()).collect::<Vec<_>>()).median;
        Some(Self {
            pitch_median_deg: axis(0),
            azimuth_median_deg: axis(1),
            roll_median_deg: axis(2),
        })
    }
}

/// Share of the cases with a prior where the final pose beats it ([`Summary::improved_on_prior`]).
fn improved_on_prior(cases: &[CaseResult]) -> Option<f64> {
    let with: Vec<(&CaseResult, RegistrationError)> = cases
        .iter()
        .filter_map(|c| Some((c, c.prior?.error?)))
        .filter(|(c, _)| c.ok)
        .collect();
    if with.is_empty() {
        return None;
    }
    let better = with
        .iter()
        .filter(|(c, p)| c.geodesic_deg < p.geodesic_deg && c.rte_m < p.rte_m)
        .count();
    Some(better as f64 / with.len() as f64)
}

/// Wilson score interval of a binomial share with `k` successes in `n` draws, `z` standard
/// normal quantiles wide (1.96 for 95 %); `(0, 1)` when `n = 0`. Unlike `p +- z sqrt(p(1-p)/n)` it
/// stays inside `[0, 1]` and is not empty at `k = 0` or `k = n`.
pub fn wilson_interval(k: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (k.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Perturbations per frame `K` (at least 1).
    pub perturbations: usize,
    /// Base seed `S`.
    pub seed: u64,
    /// Descriptor source.
    pub features: FeatureSource,
    /// The window stage.
    pub window: WindowMode,
}

/// Runs every frame in `ids` of `data` under `opts`, frames in parallel on rayon's pool (one
/// [`HostWorkspace`] per worker), calling `progress` after each case. Returns the cases in
/// `ids` order. A frame that does not load is an error naming the file; a case with no pose is
/// a result.
pub fn evaluate(
    data: &Dataset,
    ids: &[String],
    config: &Config,
    opts: &EvalOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<CaseResult>> {
    anyhow::ensure!(
        opts.perturbations >= 1,
        "--perturbations must be at least 1"
    );
    let k = opts.perturbations as u64;
    let per_frame: Vec<Vec<CaseResult>> = ids
        .par_iter()
        .enumerate()
        .map_init(
            || HostWorkspace::new(config),
            |ws, (f, id)| -> Result<Vec<CaseResult>> {
                let sample = data.load(id)?;
                anyhow::ensure!(
                    sample.calib.is_some(),
                    "{}: eval needs the recorded LiDAR -> camera extrinsic (the ground truth), and none is given",
                    sample.sweep_path.display()
                );
                (0..k)
                    .map(|j| {
                        let seed = opts.seed.wrapping_add(k * f as u64 + j);
                        let run = RunOptions {
                            camera: data.camera,
                            window: opts.window,
                            keep_matching_input: false,
                            ..RunOptions::perturbed(opts.features.clone(), seed)
                        };
                        let o = run_sample(&sample, config, ws, &run)
                            .with_context(|| format!("frame {id}, seed {seed}"))?;
                        // Both are known: the sample has a calibration (checked above).
                        let e = o.error.unwrap_or(fallback_error(&o));
                        progress();
                        Ok(CaseResult {
                            frame: id.clone(),
                            seed,
                            ok: o.result.is_ok(),
                            failure: o.result.as_ref().err().map(|e| e.to_string()),
                            rre_deg: e.rre_deg,
                            rte_m: e.rte_m,
                            geodesic_deg: e.geodesic_deg,
                            rotation_error_camera_deg: o
                                .gt
                                .as_ref()
                                .zip(o.result.as_ref().ok())
                                .map(|(g, r)| rotation_error_camera_deg(g, &r.pose)),
                            inliers: o.result.as_ref().map_or(0, |r| r.inliers),
                            matches: o.matches,
                            correspondences: o.correspondences,
                            true_correspondences: o.true_correspondences.unwrap_or(0),
                            window: o.window,
                            edges_in_view: o.edges_in_view.unwrap_or(0),
                            edges_matched: o.window.filter(|w| w.used).map_or(
                                o.front.map_or(0, |f| f.edges_r.selected),
                                |w| w.edges,
                            ),
                            timings_ms: o.timings_ms,
                            source: o.result.as_ref().ok().map(|r| r.source),
                            prior: o.prior,
                            corridors: o.result.as_ref().ok().and_then(|r| r.corridors),
                            fallback: fallback_error(&o),
                        })
                    })
                    .collect()
            },
        )
        .collect::<Result<_>>()?;
    Ok(per_frame.into_iter().flatten().collect())
}

fn corridors_json<S: serde::Serializer>(
    c: &Option<CorridorStats>,
    ser: S,
) -> Result<S::Ok, S::Error> {
    ser.serialize_some(&c.map(|c| {
        serde_json::json!({"rows": c.rows, "candidates": c.candidates, "capped": c.capped,
                           "matches": c.matches})
    }))
}

fn source_json<S: serde::Serializer>(s: &Option<PoseSource>, ser: S) -> Result<S::Ok, S::Error> {
    ser.serialize_some(&s.map(source_name))
}

/// The error scored for a case with no pose: the extrinsic the user had before registering
/// (module doc).
fn fallback_error(o: &crate::run::register::FrameOutcome) -> RegistrationError {
    match (&o.gt, &o.input) {
        (Some(gt), Some(input)) => RegistrationError::between(gt, input),
        _ => RegistrationError {
            rte_m: f64::INFINITY,
            rre_deg: f64::INFINITY,
            geodesic_deg: f64::INFINITY,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_published_values() {
        // Newcombe (1998), Table I: 81 of 263 -> 0.2553 .. 0.3662; 0 of 10 -> 0 .. 0.2775.
        let (lo, hi) = wilson_interval(81, 263, 1.959_964);
        assert!(
            (lo - 0.2553).abs() < 5e-4 && (hi - 0.3662).abs() < 5e-4,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson_interval(0, 10, 1.959_964);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 5e-4, "{hi}");
        let (lo, hi) = wilson_interval(10, 10, 1.959_964);
        assert!(
            (lo - 0.7225).abs() < 5e-4 && (hi - 1.0).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert_eq!(wilson_interval(0, 0, 1.96), (0.0, 1.0));
    }

    fn case(ok: bool, rre: f64, rte: f64) -> CaseResult {
        CaseResult {
            frame: "f".into(),
            seed: 0,
            ok,
            failure: None,
            rre_deg: rre,
            rte_m: rte,
            geodesic_deg: rre,
            rotation_error_camera_deg: None,
            inliers: 0,
            matches: 0,
            correspondences: 0,
            true_correspondences: 0,
            window: None,
            edges_in_view: 0,
            edges_matched: 0,
            timings_ms: StageTimings::default(),
            source: ok.then_some(PoseSource::Matching),
            prior: None,
            corridors: None,
            fallback: RegistrationError {
                rte_m: rte,
                rre_deg: rre,
                geodesic_deg: rre,
            },
        }
    }

    #[test]
    fn failures_count_against_every_figure() {
        let cases = [
            case(true, 1.0, 0.1),
            case(true, 6.0, 0.1),
            case(true, 11.0, 0.1),
            // No pose: its (fallback) error is small, yet it is inaccurate and bad.
            case(false, 0.5, 0.05),
        ];
        let s = Summary::of(&cases, 4, 1, 7);
        assert_eq!((s.acc, s.bad_rate, s.failed_rate), (0.25, 0.5, 0.25));
        assert!((s.rre.mean - 18.5 / 4.0).abs() < 1e-12);
        assert!((s.rre_registered.mean - 6.0).abs() < 1e-12);
        let l = Latency::of(&(1..=100).map(f64::from).collect::<Vec<_>>());
        assert_eq!((l.median, l.p99), (50.0, 99.0));
    }
}
