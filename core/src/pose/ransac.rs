//! RANSAC over EPnP (Fischler and Bolles 1981), then a refit and Levenberg-Marquardt
//! refinement on the inliers (paper section 3.5 uses EPnP + RANSAC; the refinement is ours and
//! is the usual mend for EPnP's weak spots, see `../shared/paper/NOTES.md`).
//!
//! Each iteration draws a minimal sample (default 5 points, as OpenCV's EPnP RANSAC) with a
//! seeded [`Sampler`] (by default PROSAC, which draws first from the best-ranked
//! correspondences: the caller's order, by match score in the pipeline), solves it with
//! [`epnp::solve_minimal`] (five points: the null space of `M` by elimination, then LM on the
//! sample; other sizes: [`epnp::solve`]) or, in the guided pipeline, by LM on the sample from
//! the prior pose the correspondences were matched around ([`HypothesisSource::FromGuide`],
//! [`estimate_near`]), and counts the correspondences whose squared
//! reprojection error is below `threshold_px^2`. The iteration count adapts to the best inlier
//! ratio `w` found so far: `N = log(1 - confidence) / log(1 - w^s (1 - 1/A))` (Hartley and
//! Zisserman Eq. 4.18, with the SPRT's loss of good models, `1/A`), under the cap
//! `max_iterations`. Scoring stops as soon as a hypothesis can no longer beat the best count, or
//! as soon as Wald's sequential probability ratio test rejects it ([`Sprt`]; Matas and Chum 2005),
//! scoring in a rotated order from a seeded random offset so that PROSAC's ranking does not bias
//! the test. In the firmware's worst case (2000 hypotheses without consensus on 3000
//! correspondences) that is about 400 correspondences scored per hypothesis instead of 3000. Every new best hypothesis is locally optimised (LO-RANSAC): refitted by
//! EPnP on its inliers while that gains inliers, which is what makes low inlier ratios tractable:
//! a sample with one outlier among five lands near the truth and the refit pulls it in.
//!
//! After the loop: an EPnP refit on all inliers, LM refinement on them, re-selection of the
//! inliers under the refined pose, and (if the set changed) another refinement, up to three rounds.
//! The caller owns the inlier mask and the scoring's columns ([`columns_len`]: the
//! correspondences' coordinates laid out column by column once per call); nothing else is
//! stored, so memory is O(1) beyond the input and those two.

use core::ops::Range;

use crate::geometry::{Correspondence, Intrinsics, Pose, Subset, MIN_DEPTH_M};
use crate::pose::epnp;
use crate::pose::refine::{self, LmConfig};
use crate::pose::sampler::{Sampler, Sampling};
use crate::pose::PoseError;
use crate::rng::SplitMix64;

/// Largest minimal sample the estimator accepts.
pub const MAX_SAMPLE: usize = refine::MAX_SAMPLE_POINTS;

/// How a minimal sample becomes a hypothesis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum HypothesisSource {
    /// EPnP on the sample ([`epnp::solve_minimal`]), as the paper: no start needed.
    Epnp,
    /// LM on the sample from the guide pose that [`estimate_near`] is given
    /// ([`refine::fit_sample_steps`]); EPnP when it is given none. The guided pipeline's
    /// correspondences were matched in corridors around that pose, so their truth lies within
    /// its uncertainty (about a degree and 0.3 m on KITTI), where an LM step on the sample and
    /// one on its four best points reach the sample's fit: about 5 900 instructions a
    /// hypothesis instead of EPnP's 28 000 (the firmware's count; 12 700 with two steps each).
    /// Unlike EPnP it never declares a sample degenerate: a collinear or repeated sample
    /// yields a hypothesis (at worst the guide itself) that scoring then judges.
    FromGuide,
}

/// RANSAC settings. `Default` gives the paper's threshold with a cap well above OpenCV's 100.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RansacConfig {
    /// Inlier threshold on the reprojection error, pixels (paper: 6).
    pub threshold_px: f64,
    /// Probability of drawing at least one all-inlier sample, in (0, 1).
    pub confidence: f64,
    /// Iteration cap.
    pub max_iterations: u32,
    /// Points per minimal sample, 4 to [`MAX_SAMPLE`] (default 5).
    pub sample_size: usize,
    /// Fewest inliers accepted as a consensus (at least `sample_size + 1`).
    pub min_inliers: usize,
    /// PRNG seed; the same seed and input give the same result.
    pub seed: u64,
    /// How minimal samples are drawn. PROSAC expects the correspondences sorted best first, as
    /// the pipeline hands them over (by match score). Keep its `growth_samples` (`T_N`) at or
    /// below `max_iterations` when changing the cap, or the low-ranked correspondences are
    /// never drawn ([`crate::pose::sampler`]).
    pub sampling: Sampling,
    /// Refit and refine on the inliers (true by default).
    pub refine: bool,
    /// Levenberg-Marquardt settings for the refinement.
    pub lm: LmConfig,
    /// Early rejection of hypotheses by Wald's sequential probability ratio test ([`Sprt`]);
    /// `None` scores every hypothesis on every correspondence (until it cannot beat the best).
    pub sprt: Option<Sprt>,
    /// How each sample becomes a hypothesis.
    pub hypotheses: HypothesisSource,
}

/// Settings of the sequential probability ratio test (Matas and Chum 2005, "Randomized RANSAC
/// with Sequential Probability Ratio Test"): a hypothesis is scored on the correspondences in a
/// rotated order from a random offset, and rejected as soon as the likelihood ratio of "bad
/// model" (a correspondence agrees with probability `delta`) to "good model" (with probability
/// `epsilon`) passes the decision threshold `A`. `epsilon` is the best inlier share so far, but
/// never below `min_inliers / N` (a model with fewer inliers is no consensus anyway); `delta` is
/// the share of agreeing correspondences among those tested on rejected models. `A` follows the
/// paper's optimality condition `A = t_M C / m_S + 1 + ln A` with
/// `C = (1 - delta) ln((1 - delta) / (1 - epsilon)) + delta ln(delta / epsilon)`; a good model is
/// rejected with probability about `1 / A`, which the stopping rule accounts for.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Sprt {
    /// `t_M`: the cost of drawing and solving one sample, in units of scoring one
    /// correspondence (models per sample `m_S` is 1 for EPnP).
    pub model_cost: f64,
    /// The first estimate of `delta`, before any hypothesis was rejected, as a multiple of the
    /// chance that a uniformly random pixel of the image (`2 c_x` by `2 c_y`) falls within the
    /// threshold of a projection.
    pub initial_delta_factor: f64,
}

impl Sprt {
    /// `t_M = 300` (the five-point solver costs about as much as scoring 300 correspondences),
    /// initial `delta` twice the uniform-pixel chance.
    pub const DEFAULT: Self = Self {
        model_cost: 300.0,
        initial_delta_factor: 2.0,
    };
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self::PAPER
    }
}

/// The iteration cap of [`RansacConfig::PAPER`], which is also its PROSAC `T_N`.
const PAPER_MAX_ITERATIONS: u32 = 2000;
/// The iteration cap of [`RansacConfig::GUIDED`], which is also its PROSAC `T_N`.
const GUIDED_MAX_ITERATIONS: u32 = 500;

impl RansacConfig {
    /// The paper's 6 px threshold, confidence 0.99, a 2000-iteration cap, 5-point samples drawn
    /// by PROSAC with `T_N` equal to the cap (so the last draws are uniform over every
    /// correspondence), at least 8 inliers, LM refinement on.
    pub const PAPER: Self = Self {
        threshold_px: 6.0,
        confidence: 0.99,
        max_iterations: PAPER_MAX_ITERATIONS,
        sample_size: 5,
        min_inliers: 8,
        seed: 0x00EE_F0E7,
        sampling: Sampling::Prosac {
            growth_samples: PAPER_MAX_ITERATIONS,
        },
        refine: true,
        lm: LmConfig::DEFAULT,
        sprt: Some(Sprt::DEFAULT),
        hypotheses: HypothesisSource::Epnp,
    };

    /// [`RansacConfig::PAPER`] with a 500-iteration cap (and PROSAC `T_N` 500) and hypotheses
    /// from the guide ([`HypothesisSource::FromGuide`]: LM on each sample from the prior pose;
    /// docs/prior.md, "RANSAC from the guide"): the geometry-first pipeline's
    /// ([`crate::pipeline::Config::KITTI_GEOMETRY`]). Measured on the
    /// training drive (`train/kitti_raw`, K = 4, seed 100; 2-core AMD EPYC): against the
    /// 2000 cap, Acc unchanged with the shipped model (69.27 % both) and with oracle features
    /// (72.40 % -> 72.92 %), the pose stage's median 13.2 -> 4.3 ms with the model. With 5 %
    /// true correspondences (the shipped model's share in corridors) no cap finds an all-true
    /// 5-point sample by chance (PROSAC's order is what finds one), and at oracle-like 50 %,
    /// 145 draws reach 99 % confidence. The firmware's worst case runs RANSAC three times at this
    /// cap (one run for each azimuth hypothesis).
    pub const GUIDED: Self = Self {
        max_iterations: GUIDED_MAX_ITERATIONS,
        sampling: Sampling::Prosac {
            growth_samples: GUIDED_MAX_ITERATIONS,
        },
        hypotheses: HypothesisSource::FromGuide,
        ..Self::PAPER
    };

    /// Checks every setting ([`RansacConfig::first_invalid`]). [`estimate`] runs it first; the
    /// pipeline's [`Config::validate`](crate::pipeline::Config::validate) runs it before any
    /// stage.
    pub fn validate(&self) -> Result<(), PoseError> {
        match self.first_invalid() {
            None => Ok(()),
            Some(_) => Err(PoseError::InvalidConfig),
        }
    }

    /// The first setting out of range, if any: a finite positive threshold, `0 < confidence <
    /// 1`, a non-zero iteration cap, a sample of [`epnp::MIN_POINTS`] to [`MAX_SAMPLE`] points,
    /// PROSAC's `T_N` at least 1, and finite positive SPRT parameters. The one copy of the
    /// pose stage's rules.
    pub fn first_invalid(&self) -> Option<RansacSetting> {
        use RansacSetting as S;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let checks = [
            (pos(self.threshold_px), S::Threshold),
            (
                self.confidence > 0.0 && self.confidence < 1.0,
                S::Confidence,
            ),
            (self.max_iterations > 0, S::MaxIterations),
            (
                (epnp::MIN_POINTS..=MAX_SAMPLE).contains(&self.sample_size),
                S::SampleSize,
            ),
            (
                !matches!(self.sampling, Sampling::Prosac { growth_samples: 0 }),
                S::Sampling,
            ),
            (
                self.sprt
                    .is_none_or(|t| pos(t.model_cost) && pos(t.initial_delta_factor)),
                S::Sprt,
            ),
        ];
        checks.iter().find(|(ok, _)| !ok).map(|&(_, s)| s)
    }
}

/// A setting of [`RansacConfig`], named by [`RansacConfig::first_invalid`] when out of range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum RansacSetting {
    /// [`RansacConfig::threshold_px`].
    Threshold,
    /// [`RansacConfig::confidence`].
    Confidence,
    /// [`RansacConfig::max_iterations`].
    MaxIterations,
    /// [`RansacConfig::sample_size`].
    SampleSize,
    /// [`RansacConfig::sampling`]: PROSAC's `growth_samples`.
    Sampling,
    /// [`RansacConfig::sprt`].
    Sprt,
}

impl RansacSetting {
    /// Every setting, in the order [`RansacConfig::first_invalid`] checks them.
    pub const ALL: [Self; 6] = [
        Self::Threshold,
        Self::Confidence,
        Self::MaxIterations,
        Self::SampleSize,
        Self::Sampling,
        Self::Sprt,
    ];

    /// The field's name in [`RansacConfig`].
    pub const fn field(self) -> &'static str {
        match self {
            Self::Threshold => "threshold_px",
            Self::Confidence => "confidence",
            Self::MaxIterations => "max_iterations",
            Self::SampleSize => "sample_size",
            Self::Sampling => "sampling.growth_samples",
            Self::Sprt => "sprt",
        }
    }

    /// The range it must lie in, in words.
    pub const fn rule(self) -> &'static str {
        match self {
            Self::Threshold => "a positive number of pixels",
            Self::Confidence => "above 0 and below 1",
            Self::MaxIterations => "at least 1",
            Self::SampleSize => "4 to 8 points",
            Self::Sampling => "at least 1",
            Self::Sprt => "positive and finite (model_cost, initial_delta_factor)",
        }
    }
}

/// What RANSAC found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacOutcome {
    /// The LiDAR-to-camera pose.
    pub pose: Pose,
    /// Correspondences within the threshold under `pose`.
    pub inliers: usize,
    /// Root mean square reprojection error over those inliers, pixels.
    pub rms_px: f64,
    /// Hypotheses drawn.
    pub iterations: u32,
}

/// Iterations needed to draw an all-inlier sample of size `s` with probability `confidence`
/// when a share `w` of the points are inliers, capped at `cap`.
pub fn required_iterations(w: f64, s: usize, confidence: f64, cap: u32) -> u32 {
    required_iterations_accepting(w, s, 1.0, confidence, cap)
}

/// [`required_iterations`] when a good sample's model passes verification only with
/// probability `accept` (the SPRT's `1 - 1/A`, Matas and Chum 2005 Eq. 8).
fn required_iterations_accepting(w: f64, s: usize, accept: f64, confidence: f64, cap: u32) -> u32 {
    if w >= 1.0 && accept >= 1.0 {
        return 1;
    }
    let p_good = libm::pow(w.clamp(0.0, 1.0), s as f64) * accept.clamp(0.0, 1.0);
    if p_good <= 0.0 {
        return cap;
    }
    let denom = libm::log1p(-p_good);
    if denom >= 0.0 {
        return cap;
    }
    let n = libm::ceil(libm::log1p(-confidence) / denom);
    if n.is_finite() && n < cap as f64 {
        (n as u32).max(1)
    } else {
        cap
    }
}

/// Estimates the pose from `corr` with RANSAC, writing the final inlier mask into `inliers`
/// (`inliers.len() >= corr.len()`); `columns` is scratch of at least [`columns_len`]`(N)`
/// values (the correspondences' coordinates column by column, for the scoring).
///
/// Errors: [`PoseError::InvalidConfig`], [`PoseError::BufferTooSmall`] (the mask or the
/// columns),
/// [`PoseError::NonFinite`] (any non-finite correspondence or intrinsic),
/// [`PoseError::TooFewPoints`] (fewer than `min_inliers`), [`PoseError::NoConsensus`].
pub fn estimate(
    corr: &[Correspondence],
    k: &Intrinsics,
    cfg: &RansacConfig,
    inliers: &mut [bool],
    columns: &mut [f64],
) -> Result<RansacOutcome, PoseError> {
    estimate_near(corr, k, cfg, None, inliers, columns)
}

/// `f64` of the scratch [`estimate`] and [`estimate_near`] need for `n` correspondences: their
/// five coordinates (`X`, `Y`, `Z`, `u`, `v`) column by column, so that the scoring reads them
/// four to a vector where it copied each block into columns before (2.7 M instructions of the
/// firmware's worst frame).
pub const fn columns_len(n: usize) -> usize {
    5 * n
}

/// [`estimate`] with the pose the correspondences were found around (the guided pipeline's
/// prior): with [`HypothesisSource::FromGuide`] every hypothesis starts from it. A guide that
/// is not finite is no guide (EPnP hypotheses), so a bad guide never costs the frame its pose.
/// Errors as [`estimate`].
pub fn estimate_near(
    corr: &[Correspondence],
    k: &Intrinsics,
    cfg: &RansacConfig,
    guide: Option<&Pose>,
    inliers: &mut [bool],
    columns: &mut [f64],
) -> Result<RansacOutcome, PoseError> {
    cfg.validate()?;
    let start = guide.filter(|g| cfg.hypotheses == HypothesisSource::FromGuide && g.is_finite());
    for (needed, got) in [
        (corr.len(), inliers.len()),
        (columns_len(corr.len()), columns.len()),
    ] {
        if got < needed {
            return Err(PoseError::BufferTooSmall { needed, got });
        }
    }
    if !k.is_valid() || corr.iter().any(|c| !c.is_finite()) {
        return Err(PoseError::NonFinite);
    }
    let min_inliers = cfg.min_inliers.max(cfg.sample_size + 1);
    if corr.len() < min_inliers {
        return Err(PoseError::TooFewPoints {
            needed: min_inliers,
            got: corr.len(),
        });
    }
    let mask = &mut inliers[..corr.len()];
    let cols = Columns::fill(corr, columns);
    let set = (corr, &cols);
    let thr2 = cfg.threshold_px * cfg.threshold_px;
    let (best, iterations) =
        search(set, k, cfg, start, thr2, mask).ok_or(PoseError::NoConsensus)?;
    let mut count = mark_inliers(&cols, k, &best, thr2, mask);
    if count < min_inliers {
        return Err(PoseError::NoConsensus);
    }
    let mut pose = best;
    if cfg.refine {
        (pose, count) = polish(set, k, cfg, thr2, pose, count, mask);
        if count < min_inliers {
            return Err(PoseError::NoConsensus);
        }
    }
    Ok(RansacOutcome {
        pose,
        inliers: count,
        rms_px: rms(corr, k, &pose, mask),
        iterations,
    })
}

/// The hypothesis loop with local optimisation: the best pose by inlier count and the
/// iterations drawn. `mask` is scratch here (its contents on return are unspecified).
fn search(
    (corr, cols): Set<'_>,
    k: &Intrinsics,
    cfg: &RansacConfig,
    start: Option<&Pose>,
    thr2: f64,
    mask: &mut [bool],
) -> Option<(Pose, u32)> {
    let n = corr.len();
    let mut sampler = Sampler::new(cfg.sampling, n, cfg.sample_size, cfg.seed);
    // Its own stream, so the samples are the same with and without the test.
    let mut offsets = SplitMix64::new(cfg.seed ^ 0x5350_5254_5350_5254);
    let min_share = cfg.min_inliers.max(cfg.sample_size + 1) as f64 / n as f64;
    let mut sprt = cfg
        .sprt
        .map(|t| SprtState::new(t, min_share, initial_delta(&t, k, cfg.threshold_px)));
    let mut sample_buf = [0usize; MAX_SAMPLE];
    let sample = &mut sample_buf[..cfg.sample_size];
    let mut best: Option<(Pose, usize)> = None;
    let mut needed = cfg.max_iterations;
    let mut it = 0;
    // New best hypotheses so far: each is refitted by local optimisation (with a guide, the
    // first MAX_REFITS_FROM_GUIDE of them only).
    let mut new_bests = 0usize;
    while it < needed {
        it += 1;
        if !sampler.draw(sample) {
            return None;
        }
        let Ok(pose) = hypothesis(corr, sample, k, start) else {
            continue;
        };
        let floor = best.map_or(cfg.sample_size, |b| b.1);
        let offset = if sprt.is_some() { offsets.below(n) } else { 0 };
        let scorer = Scorer::new(&pose, k, thr2);
        let count = match score(cols, &scorer, floor, offset, sprt.as_ref()) {
            Score::Count(c) => c,
            Score::Beaten => continue,
            Score::Rejected { tested, agreeing } => {
                if let Some(t) = sprt.as_mut() {
                    t.rejected(tested, agreeing);
                }
                continue;
            }
        };
        let rounds = lo_rounds(start.is_some(), new_bests);
        new_bests += 1;
        let improved = local_optimisation((corr, cols), k, thr2, (pose, count), rounds, mask);
        best = Some(improved);
        let w = improved.1 as f64 / n as f64;
        let accept = match sprt.as_mut() {
            Some(t) => {
                t.set_epsilon(w);
                t.accept_probability()
            }
            None => 1.0,
        };
        needed = required_iterations_accepting(
            w,
            cfg.sample_size,
            accept,
            cfg.confidence,
            cfg.max_iterations,
        );
    }
    best.map(|b| (b.0, it))
}

/// LM steps in each of the two fits of a sample from the guide ([`refine::fit_sample_steps`]):
/// one. EPnP's minimal solver takes two from its kernel pose; the guide is nearer the sample's
/// fit, and one step each (5.9 k instructions a hypothesis against 10.7 k in the firmware's
/// `worst-prior`) registered 169 of 192 training cases at K = 4 (166 with two) and 407 of 480
/// at K = 10 (406); the validation drive 134 of 140 either way, median RRE 1.042 deg
/// against 1.056 (docs/prior.md, "RANSAC from the guide").
const GUIDE_SAMPLE_STEPS: u32 = 1;

/// The hypothesis of the sample at indices `sample`: LM from `start` when there is one
/// ([`HypothesisSource::FromGuide`]), else EPnP.
fn hypothesis(
    corr: &[Correspondence],
    sample: &[usize],
    k: &Intrinsics,
    start: Option<&Pose>,
) -> Result<Pose, PoseError> {
    let Some(start) = start else {
        return epnp::solve_minimal(corr, Subset::Indices(sample), k).map(|s| s.pose);
    };
    let mut pts = [Correspondence::default(); MAX_SAMPLE];
    for (p, &i) in pts.iter_mut().zip(sample) {
        *p = *corr.get(i).ok_or(PoseError::Degenerate)?;
    }
    Ok(refine::fit_sample_steps(
        &pts[..sample.len()],
        k,
        start,
        GUIDE_SAMPLE_STEPS,
    ))
}

/// The first `delta`: `initial_delta_factor` times the chance `pi thr^2 / (2 c_x 2 c_y)` that a
/// uniformly random pixel of the image lies within the threshold of a given projection.
fn initial_delta(t: &Sprt, k: &Intrinsics, threshold_px: f64) -> f64 {
    let area = (4.0 * k.cx * k.cy).abs().max(1.0);
    (t.initial_delta_factor * core::f64::consts::PI * threshold_px * threshold_px / area)
        .clamp(1e-9, 0.5)
}

/// The SPRT as currently designed: `ln A` and the per-correspondence log-likelihood steps.
#[derive(Debug, Clone, Copy)]
struct SprtState {
    cfg: Sprt,
    /// The floor of `epsilon`, `min_inliers / N`.
    min_share: f64,
    epsilon: f64,
    delta: f64,
    /// The first `delta`.
    delta0: f64,
    /// `ln A`; the test rejects once the log-likelihood ratio exceeds it.
    log_a: f64,
    /// `A`.
    a: f64,
    /// `ln(delta / epsilon)`, added per agreeing correspondence.
    step_agree: f64,
    /// `ln((1 - delta) / (1 - epsilon))`, added per other correspondence.
    step_other: f64,
    /// Whether the test can reject at all (`epsilon > delta`).
    active: bool,
    /// Correspondences tested and found agreeing on the rejected models, for `delta`.
    tested: u64,
    agreeing: u64,
}

impl SprtState {
    fn new(cfg: Sprt, min_share: f64, delta: f64) -> Self {
        let mut s = Self {
            cfg,
            min_share,
            epsilon: min_share,
            delta,
            delta0: delta,
            log_a: 0.0,
            a: 1.0,
            step_agree: 0.0,
            step_other: 0.0,
            active: false,
            tested: 0,
            agreeing: 0,
        };
        s.design();
        s
    }

    /// Recomputes `A` and the steps for the current `epsilon` and `delta` (paper Eq. 2 and 6;
    /// the fixed point converges in a few steps).
    fn design(&mut self) {
        let (e, d) = (self.epsilon.clamp(0.0, 0.999), self.delta);
        self.active = e > d && d > 0.0;
        if !self.active {
            return;
        }
        self.step_agree = libm::log(d / e);
        self.step_other = libm::log((1.0 - d) / (1.0 - e));
        let c = (1.0 - d) * self.step_other + d * self.step_agree;
        let a0 = self.cfg.model_cost * c + 1.0;
        let mut a = a0;
        for _ in 0..20 {
            let next = a0 + libm::log(a);
            let done = (next - a).abs() < 1e-6 * a;
            a = next;
            if done {
                break;
            }
        }
        self.a = a.max(1.0);
        self.log_a = libm::log(self.a);
    }

    /// The new best inlier share (never below `min_inliers / N`).
    fn set_epsilon(&mut self, w: f64) {
        let e = w.max(self.min_share);
        if e != self.epsilon {
            self.epsilon = e;
            self.design();
        }
    }

    /// A model was rejected after `tested` correspondences, `agreeing` of them within the
    /// threshold: update `delta`, and redesign the test when it moved by more than 10 %.
    fn rejected(&mut self, tested: usize, agreeing: usize) {
        self.tested += tested as u64;
        self.agreeing += agreeing as u64;
        // The initial guess counts as one agreeing correspondence in `1 / delta_0` tested, so
        // rejections with no agreeing correspondence do not drive delta to zero.
        let d = (self.agreeing as f64 + 1.0) / (self.tested as f64 + 1.0 / self.delta0);
        if (d - self.delta).abs() > 0.1 * self.delta {
            self.delta = d;
            self.design();
        }
    }

    /// The probability that a good model passes, `1 - 1/A` (1 when the test is off).
    fn accept_probability(&self) -> f64 {
        if self.active {
            1.0 - 1.0 / self.a
        } else {
            1.0
        }
    }
}

/// How scoring a hypothesis ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Score {
    /// Scored on every correspondence: this many inliers, more than the floor.
    Count(usize),
    /// It can no longer beat the floor.
    Beaten,
    /// The SPRT rejected it after `tested` correspondences, `agreeing` of them inliers.
    Rejected { tested: usize, agreeing: usize },
}

/// Correspondences scored between two checks of the bound and the SPRT (the test is evaluated
/// at block ends, which rejects no more often than testing after every correspondence would).
const SCORE_BLOCK: usize = 32;

/// Scores `scorer` on `cols` in the order `offset, offset + 1, .., N - 1, 0, .., offset - 1`:
/// the inlier count if it beats `floor`, stopping once it cannot, or once the SPRT rejects.
fn score(
    cols: &Columns<'_>,
    scorer: &Scorer,
    floor: usize,
    offset: usize,
    sprt: Option<&SprtState>,
) -> Score {
    let n = cols.len();
    let offset = offset.min(n);
    let test = sprt.filter(|t| t.active);
    let mut count = 0usize;
    let mut seen = 0usize;
    for block in blocks(offset..n, SCORE_BLOCK).chain(blocks(0..offset, SCORE_BLOCK)) {
        seen += block.len();
        count += scorer.count(cols, block);
        if count + (n - seen) <= floor {
            return Score::Beaten;
        }
        if let Some(t) = test {
            let llr = count as f64 * t.step_agree + (seen - count) as f64 * t.step_other;
            if llr > t.log_a {
                return Score::Rejected {
                    tested: seen,
                    agreeing: count,
                };
            }
        }
    }
    if count > floor {
        Score::Count(count)
    } else {
        Score::Beaten
    }
}

/// Rounds of [`local_optimisation`] when the hypotheses come from a guide
/// ([`HypothesisSource::FromGuide`] with a guide): two. Four before; two registered 168 of 192
/// training cases at K = 4 (169), 407 of 480 at K = 10 (407), the validation drive 133 of 140
/// (134) with median RRE 1.040 deg (1.042) and RTE 0.273 m (0.276), and took the firmware's
/// `worst-prior` 86.1 -> 83.4 M (three rounds: 167 and 409, 84.9 M).
const LO_ROUNDS_FROM_GUIDE: usize = 2;

/// New best hypotheses that [`local_optimisation`] refits in one run from a guide: twelve; a
/// later new best is kept as drawn. Each refit is up to [`LO_ROUNDS_FROM_GUIDE`] EPnP solves on
/// the inliers (linear in the correspondences: about 243 k x86-64 instructions at 500), so this
/// and the iteration cap bound the pose stage on any frame, where only the cap did before (a run
/// could refit at every draw). Never reached on KITTI: at most 11 refits in any of the training
/// drive's 1311 guided runs at K = 10 and 9 in the validation drive's (mostly 3-5; session 15,
/// 2026-12-22), so no result changed; the firmware's scenarios refit 3-4 times a run.
const MAX_REFITS_FROM_GUIDE: usize = 12;

/// Rounds of [`local_optimisation`] for the new best hypothesis after `earlier` ones:
/// [`LO_ROUNDS_FROM_GUIDE`] from a guide until [`MAX_REFITS_FROM_GUIDE`], then none;
/// [`LO_ROUNDS`] without one.
fn lo_rounds(from_guide: bool, earlier: usize) -> usize {
    if !from_guide {
        LO_ROUNDS
    } else if earlier < MAX_REFITS_FROM_GUIDE {
        LO_ROUNDS_FROM_GUIDE
    } else {
        0
    }
}

/// Rounds of [`local_optimisation`] with EPnP's hypotheses: four. `calibrate` (its frames' runs
/// and its pooled RANSAC over thousands of correspondences at a few percent inliers) and the
/// paper's pipeline draw these; at two rounds `tools/calibrate_vs_frames.sh` lost rig42 and
/// side43 at 20 frames (`doubtful`, 14.9 and 29.9 deg off, against `good` at 0.055 and 0.049).
const LO_ROUNDS: usize = 4;

/// Local optimisation (LO-RANSAC, Chum, Matas and Kittler 2003): a new best hypothesis is
/// refitted by EPnP on its own inliers while that gains inliers (at most `rounds` rounds:
/// [`LO_ROUNDS_FROM_GUIDE`] or [`LO_ROUNDS`]). A sample with one outlier among five still lands
/// near the truth, and the refit pulls it in, so far fewer samples are needed at low inlier
/// ratios.
fn local_optimisation(
    (corr, cols): Set<'_>,
    k: &Intrinsics,
    thr2: f64,
    (mut pose, mut count): (Pose, usize),
    rounds: usize,
    mask: &mut [bool],
) -> (Pose, usize) {
    for _ in 0..rounds {
        mark_inliers(cols, k, &pose, thr2, mask);
        let Ok(sol) = epnp::solve(corr, Subset::Mask(mask), k) else {
            break;
        };
        match count_inliers(cols, k, &sol.pose, thr2, count) {
            Some(c) => {
                pose = sol.pose;
                count = c;
            }
            None => break,
        }
    }
    (pose, count)
}

/// The correspondences and their [`Columns`].
type Set<'a> = (&'a [Correspondence], &'a Columns<'a>);

/// The correspondences' coordinates column by column, in the caller's scratch
/// ([`columns_len`]): what the scoring reads.
struct Columns<'a> {
    x: &'a [f64],
    y: &'a [f64],
    z: &'a [f64],
    u: &'a [f64],
    v: &'a [f64],
}

impl<'a> Columns<'a> {
    /// Lays `corr` out in `buf` (at least [`columns_len`]`(corr.len())` values; checked by the
    /// caller, a shorter one gives shorter columns).
    fn fill(corr: &[Correspondence], buf: &'a mut [f64]) -> Self {
        let n = corr.len().min(buf.len() / 5);
        let (x, rest) = buf.split_at_mut(n);
        let (y, rest) = rest.split_at_mut(n);
        let (z, rest) = rest.split_at_mut(n);
        let (u, rest) = rest.split_at_mut(n);
        let v = &mut rest[..n];
        for (i, c) in corr[..n].iter().enumerate() {
            x[i] = c.point[0];
            y[i] = c.point[1];
            z[i] = c.point[2];
            u[i] = c.pixel[0];
            v[i] = c.pixel[1];
        }
        Self { x, y, z, u, v }
    }

    fn len(&self) -> usize {
        self.x.len()
    }
}

/// `c[range]` as [`LANES`] values, when it is that long.
#[inline(always)]
fn lane_ref(c: &[f64], range: Range<usize>) -> Option<&[f64; LANES]> {
    c.get(range)?.try_into().ok()
}

/// `range` in consecutive blocks of `size` (the last one shorter), as `chunks` would cut it.
fn blocks(range: Range<usize>, size: usize) -> impl Iterator<Item = Range<usize>> {
    let end = range.end;
    range.step_by(size).map(move |s| s..(s + size).min(end))
}

/// Correspondences a [`Scorer`] tests at once ([`Scorer::mark`]).
const LANES: usize = 32;

/// A pose flattened for the scoring loop, with the inlier test written without a division:
/// `|K (R X + t) - z x|^2 < thr^2 z^2` for `z > 0`.
struct Scorer {
    r: [f64; 9],
    t: [f64; 3],
    k: Intrinsics,
    thr2: f64,
}

impl Scorer {
    fn new(pose: &Pose, k: &Intrinsics, thr2: f64) -> Self {
        let m = pose.rotation.matrix();
        Self {
            r: [
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(1, 0)],
                m[(1, 1)],
                m[(1, 2)],
                m[(2, 0)],
                m[(2, 1)],
                m[(2, 2)],
            ],
            t: [pose.translation.x, pose.translation.y, pose.translation.z],
            k: *k,
            thr2,
        }
    }

    /// `out[i] = is_inlier(&corr[range.start + i])` for the first `range.len()` (at most
    /// [`LANES`]) entries, and their count. The test runs lane by lane on the columns (four to
    /// a 256-bit vector) with [`Scorer::is_inlier`]'s arithmetic in its order: the same
    /// decisions bit for bit (test `the_lane_wise_test_is_the_inlier_test`). A short block (the
    /// columns' tail) is copied into zero-padded lanes first.
    #[inline(always)]
    fn mark(&self, cols: &Columns<'_>, range: Range<usize>, out: &mut [bool; LANES]) -> usize {
        let n = range.len().min(LANES);
        let full = |c| lane_ref(c, range.clone());
        match (
            full(cols.x),
            full(cols.y),
            full(cols.z),
            full(cols.u),
            full(cols.v),
        ) {
            (Some(x), Some(y), Some(z), Some(u), Some(v)) => self.lanes([x, y, z, u, v], out),
            _ => {
                let mut pad = [[0.0f64; LANES]; 5];
                for (p, c) in pad.iter_mut().zip([cols.x, cols.y, cols.z, cols.u, cols.v]) {
                    let src = c.get(range.start..range.start + n).unwrap_or(&[]);
                    p[..src.len()].copy_from_slice(src);
                }
                let [x, y, z, u, v] = &pad;
                self.lanes([x, y, z, u, v], out);
            }
        }
        out[..n].iter().filter(|&&m| m).count()
    }

    /// The inlier test on [`LANES`] correspondences given column by column.
    #[inline(always)]
    fn lanes(&self, [x, y, z, u, v]: [&[f64; LANES]; 5], out: &mut [bool; LANES]) {
        let (r, t, k) = (&self.r, &self.t, &self.k);
        for i in 0..LANES {
            let px = r[0] * x[i] + r[1] * y[i] + r[2] * z[i] + t[0];
            let py = r[3] * x[i] + r[4] * y[i] + r[5] * z[i] + t[1];
            let pz = r[6] * x[i] + r[7] * y[i] + r[8] * z[i] + t[2];
            let du = k.fx * px + (k.cx - u[i]) * pz;
            let dv = k.fy * py + (k.cy - v[i]) * pz;
            out[i] = (pz > MIN_DEPTH_M) & (du * du + dv * dv < self.thr2 * pz * pz);
        }
    }

    /// Inliers among the correspondences in `range`, [`LANES`] at a time ([`Scorer::mark`]).
    #[inline(always)]
    fn count(&self, cols: &Columns<'_>, range: Range<usize>) -> usize {
        let mut out = [false; LANES];
        blocks(range, LANES)
            .map(|b| self.mark(cols, b, &mut out))
            .sum()
    }

    /// The reference inlier test, one correspondence at a time: `|K (R X + t) - z x|^2 < thr^2
    /// z^2` with `z > MIN_DEPTH_M`. [`Scorer::mark`] is its lane-wise form, tested against it.
    #[cfg(test)]
    fn is_inlier(&self, c: &Correspondence) -> bool {
        let [x, y, z] = c.point;
        let r = &self.r;
        let px = r[0] * x + r[1] * y + r[2] * z + self.t[0];
        let py = r[3] * x + r[4] * y + r[5] * z + self.t[1];
        let pz = r[6] * x + r[7] * y + r[8] * z + self.t[2];
        let du = self.k.fx * px + (self.k.cx - c.pixel[0]) * pz;
        let dv = self.k.fy * py + (self.k.cy - c.pixel[1]) * pz;
        pz > MIN_DEPTH_M && du * du + dv * dv < self.thr2 * pz * pz
    }
}

/// Inlier count if it beats `floor`, stopping early once it cannot.
fn count_inliers(
    cols: &Columns<'_>,
    k: &Intrinsics,
    pose: &Pose,
    thr2: f64,
    floor: usize,
) -> Option<usize> {
    let scorer = Scorer::new(pose, k, thr2);
    let n = cols.len();
    let mut count = 0usize;
    // Blocks of 64 keep the loop branch-free inside and the early exit cheap.
    for block in blocks(0..n, 64) {
        let seen = block.end;
        count += scorer.count(cols, block);
        if count + (n - seen) <= floor {
            return None;
        }
    }
    (count > floor).then_some(count)
}

/// Writes the inlier mask of `pose` and returns its count.
fn mark_inliers(
    cols: &Columns<'_>,
    k: &Intrinsics,
    pose: &Pose,
    thr2: f64,
    mask: &mut [bool],
) -> usize {
    let scorer = Scorer::new(pose, k, thr2);
    let mut count = 0;
    let mut out = [false; LANES];
    for (m, b) in mask.chunks_mut(LANES).zip(blocks(0..cols.len(), LANES)) {
        let n = m.len().min(b.len());
        count += scorer.mark(cols, b, &mut out);
        m[..n].copy_from_slice(&out[..n]);
    }
    count
}

/// Refit on the inliers, refine, re-select; repeat while the inlier set grows (at most 3 rounds).
/// Keeps the previous pose whenever a step would lose inliers.
fn polish(
    (corr, cols): Set<'_>,
    k: &Intrinsics,
    cfg: &RansacConfig,
    thr2: f64,
    mut pose: Pose,
    mut count: usize,
    mask: &mut [bool],
) -> (Pose, usize) {
    if let Ok(sol) = epnp::solve(corr, Subset::Mask(mask), k) {
        let refit_count = count_inliers(cols, k, &sol.pose, thr2, 0).unwrap_or(0);
        if refit_count >= count {
            pose = sol.pose;
            count = mark_inliers(cols, k, &pose, thr2, mask);
        }
    }
    for _ in 0..3 {
        let Ok(r) = refine::refine_lm(corr, Subset::Mask(mask), k, &pose, &cfg.lm) else {
            break;
        };
        let new_count = count_inliers(cols, k, &r.pose, thr2, 0).unwrap_or(0);
        if new_count < count {
            break;
        }
        pose = r.pose;
        let grew = new_count > count;
        count = mark_inliers(cols, k, &pose, thr2, mask);
        if !grew {
            break;
        }
    }
    (pose, count)
}

/// RMS reprojection error over the masked correspondences, pixels.
fn rms(corr: &[Correspondence], k: &Intrinsics, pose: &Pose, mask: &[bool]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for c in Subset::Mask(mask).iter(corr) {
        if let Some(e) = c.squared_error(pose, k) {
            sum += e;
            n += 1;
        }
    }
    if n == 0 {
        f64::INFINITY
    } else {
        libm::sqrt(sum / n as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_guided_run_refits_at_most_its_cap_of_new_bests() {
        let rounds: [usize; 14] = core::array::from_fn(|r| lo_rounds(true, r));
        assert!(rounds[..MAX_REFITS_FROM_GUIDE]
            .iter()
            .all(|&n| n == LO_ROUNDS_FROM_GUIDE));
        assert!(rounds[MAX_REFITS_FROM_GUIDE..].iter().all(|&n| n == 0));
        // EPnP's hypotheses (the paper's pipeline, `calibrate`) keep refitting every new best.
        assert_eq!(lo_rounds(false, 1000), LO_ROUNDS);
    }

    #[test]
    fn iteration_formula() {
        // 50 % inliers, 5-point samples, 99 %: log(0.01) / log(1 - 1/32) = 145.07 -> 146.
        assert_eq!(required_iterations(0.5, 5, 0.99, 10_000), 146);
        // 30 %: 1893 (NOTES.md: "about 1.9 k").
        assert_eq!(required_iterations(0.3, 5, 0.99, 10_000), 1893);
        assert_eq!(required_iterations(0.0, 5, 0.99, 777), 777);
        assert_eq!(required_iterations(1.0, 5, 0.99, 777), 1);
        assert_eq!(required_iterations(0.1, 5, 0.99, 100), 100);
    }

    extern crate std;
    use crate::rng::SplitMix64;
    use nalgebra::Vector3;
    use std::vec::Vec;

    /// Scratch for [`estimate`]'s columns.
    fn scratch(n: usize) -> Vec<f64> {
        std::vec![0.0; columns_len(n)]
    }

    fn kitti_k() -> Intrinsics {
        Intrinsics::new(721.5377, 721.5377, 609.5593, 172.854)
    }

    /// `n` correspondences under a fixed pose, a share `outliers` of them with a random pixel.
    fn scene(n: usize, outliers: f64, noise_px: f64, seed: u64) -> (Pose, Vec<Correspondence>) {
        let k = kitti_k();
        let mut rng = SplitMix64::new(seed);
        let gt = Pose::from_axis_angle(Vector3::new(0.1, 2.0, -0.05), Vector3::new(3.0, -0.5, 6.0));
        let inv = gt.inverse();
        let corr = (0..n)
            .map(|_| {
                let px = [rng.uniform(0.0, 1242.0), rng.uniform(0.0, 375.0)];
                let z = rng.uniform(4.0, 60.0);
                let [xn, yn] = k.normalise(px);
                let p = inv.transform(&Vector3::new(xn * z, yn * z, z));
                let seen = if rng.next_f64() < outliers {
                    [rng.uniform(0.0, 1242.0), rng.uniform(0.0, 375.0)]
                } else {
                    [
                        px[0] + rng.uniform(-noise_px, noise_px),
                        px[1] + rng.uniform(-noise_px, noise_px),
                    ]
                };
                Correspondence::new([p.x, p.y, p.z], seen)
            })
            .collect();
        (gt, corr)
    }

    fn test_for(n: usize, epsilon: f64) -> SprtState {
        let k = kitti_k();
        let min_share = 8.0 / n as f64;
        let mut t = SprtState::new(
            Sprt::DEFAULT,
            min_share,
            initial_delta(&Sprt::DEFAULT, &k, 6.0),
        );
        t.set_epsilon(epsilon);
        t
    }

    #[test]
    fn sprt_design_follows_the_paper() {
        let t = test_for(3000, 0.2);
        assert!(t.active);
        // A = t_M C + 1 + ln A at its fixed point.
        let c = (1.0 - t.delta) * t.step_other + t.delta * t.step_agree;
        assert!((t.a - (300.0 * c + 1.0 + libm::log(t.a))).abs() < 1e-4 * t.a);
        assert!(t.step_agree < 0.0 && t.step_other > 0.0);
        // epsilon never drops below min_inliers / N.
        let floor = test_for(3000, 0.0);
        assert_eq!(floor.epsilon, 8.0 / 3000.0);
        // No test when a bad model would agree as often as a good one.
        let mut off = test_for(3000, 0.2);
        off.delta = 0.3;
        off.design();
        assert!(!off.active);
        assert_eq!(off.accept_probability(), 1.0);
    }

    #[test]
    fn sprt_rejects_a_bad_hypothesis_early() {
        let (gt, corr) = scene(3000, 0.0, 0.0, 3);
        let mut buf = scratch(corr.len());
        let cols = Columns::fill(&corr, &mut buf);
        let k = kitti_k();
        // One metre off: no correspondence within 6 px.
        let bad = Pose::new(gt.rotation, gt.translation + Vector3::new(1.0, 0.0, 0.0));
        let scorer = Scorer::new(&bad, &k, 36.0);
        for (epsilon, most) in [(0.0, 1000), (0.2, 64), (0.5, 32)] {
            let t = test_for(3000, epsilon);
            match score(&cols, &scorer, 5, 1234, Some(&t)) {
                Score::Rejected { tested, agreeing } => {
                    assert_eq!(agreeing, 0);
                    assert!(tested <= most, "epsilon {epsilon}: {tested} tested");
                }
                other => panic!("epsilon {epsilon}: {other:?}"),
            }
        }
        // Without the test the same hypothesis is scored until it cannot beat the floor.
        assert_eq!(score(&cols, &scorer, 5, 0, None), Score::Beaten);
    }

    #[test]
    fn sprt_rejects_random_models_after_a_fraction_of_the_points() {
        // The firmware's worst case: random pairs, so every hypothesis is bad.
        let (_, corr) = scene(3000, 1.0, 0.0, 9);
        let mut buf = scratch(corr.len());
        let cols = Columns::fill(&corr, &mut buf);
        let k = kitti_k();
        let t = test_for(3000, 0.0);
        let mut rng = SplitMix64::new(5);
        let (mut tested, mut models) = (0usize, 0usize);
        let mut idx = [0usize; 5];
        for _ in 0..200 {
            rng.distinct_indices(corr.len(), &mut idx);
            let Ok(sol) = epnp::solve_minimal(&corr, Subset::Indices(&idx), &k) else {
                continue;
            };
            let scorer = Scorer::new(&sol.pose, &k, 36.0);
            models += 1;
            tested += match score(&cols, &scorer, 5, rng.below(corr.len()), Some(&t)) {
                Score::Rejected { tested, .. } => tested,
                _ => corr.len(),
            };
        }
        let mean = tested as f64 / models as f64;
        std::println!("{models} random models, {mean:.0} correspondences scored on average");
        assert!(models > 150 && mean < 1000.0, "{mean}");
    }

    #[test]
    fn sprt_never_rejects_the_true_model_on_noise_free_data() {
        let (gt, corr) = scene(3000, 0.0, 0.0, 4);
        let mut buf = scratch(corr.len());
        let cols = Columns::fill(&corr, &mut buf);
        let scorer = Scorer::new(&gt, &kitti_k(), 36.0);
        for epsilon in [0.0, 0.2, 0.5, 0.99] {
            let t = test_for(3000, epsilon);
            for offset in (0..3000).step_by(97) {
                assert_eq!(
                    score(&cols, &scorer, 5, offset, Some(&t)),
                    Score::Count(3000),
                    "epsilon {epsilon}, offset {offset}"
                );
            }
        }
    }

    #[test]
    fn rotated_scoring_counts_like_the_plain_one() {
        let (gt, corr) = scene(1000, 0.4, 1.0, 6);
        let mut buf = scratch(corr.len());
        let cols = Columns::fill(&corr, &mut buf);
        let k = kitti_k();
        let scorer = Scorer::new(&gt, &k, 36.0);
        let want = count_inliers(&cols, &k, &gt, 36.0, 0).unwrap();
        for offset in [0, 1, 31, 32, 500, 999, 1000] {
            assert_eq!(score(&cols, &scorer, 0, offset, None), Score::Count(want));
        }
        assert_eq!(score(&cols, &scorer, want, 17, None), Score::Beaten);
    }

    #[test]
    fn delta_follows_the_rejected_models() {
        let mut t = test_for(3000, 0.2);
        let d0 = t.delta;
        t.rejected(5000, 0);
        assert!(t.delta < d0 && t.delta > 0.0 && t.active);
        t.rejected(100, 20);
        assert!(t.delta > d0);
    }

    #[test]
    fn the_stopping_rule_pays_for_rejected_good_models() {
        let plain = required_iterations(0.4, 5, 0.99, 100_000);
        assert_eq!(
            required_iterations_accepting(0.4, 5, 1.0, 0.99, 100_000),
            plain
        );
        assert!(required_iterations_accepting(0.4, 5, 0.9, 0.99, 100_000) > plain);
        assert_eq!(required_iterations_accepting(0.4, 5, 0.0, 0.99, 777), 777);
    }

    #[test]
    fn estimate_is_deterministic_and_the_test_keeps_the_answer() {
        let (gt, corr) = scene(3000, 0.7, 1.0, 8);
        let k = kitti_k();
        let mut m1 = std::vec![false; corr.len()];
        let mut buf = scratch(corr.len());
        let mut m2 = m1.clone();
        let cfg = RansacConfig::default();
        let a = estimate(&corr, &k, &cfg, &mut m1, &mut buf).unwrap();
        let b = estimate(&corr, &k, &cfg, &mut m2, &mut buf).unwrap();
        assert_eq!(a, b);
        assert_eq!(m1, m2);
        let plain = RansacConfig { sprt: None, ..cfg };
        let c = estimate(&corr, &k, &plain, &mut m2, &mut buf).unwrap();
        for o in [a, c] {
            assert!(crate::protocol::metrics::geodesic_deg(&gt, &o.pose) < 0.5);
            assert!(crate::protocol::metrics::rte(&gt, &o.pose) < 0.05);
        }
        // Same inliers up to the odd borderline correspondence.
        assert!(
            a.inliers.abs_diff(c.inliers) <= 3,
            "{} vs {}",
            a.inliers,
            c.inliers
        );
    }

    /// `gt` turned by 1.5 deg and moved by 0.3 m: a prior's error on KITTI.
    fn guide_near(gt: &Pose) -> Pose {
        let turn = nalgebra::Rotation3::new(Vector3::new(0.015, -0.018, 0.01));
        Pose::new(
            turn * gt.rotation,
            gt.translation + Vector3::new(0.2, -0.1, 0.2),
        )
    }

    #[test]
    fn hypotheses_from_the_guide_find_the_pose() {
        let (gt, corr) = scene(3000, 0.7, 1.0, 8);
        let k = kitti_k();
        let mut mask = std::vec![false; corr.len()];
        let mut buf = scratch(corr.len());
        let mut own_buf = scratch(corr.len());
        let cols = Columns::fill(&corr, &mut own_buf);
        let cfg = RansacConfig::GUIDED;
        let guide = guide_near(&gt);
        // The guide alone is about 19 px off at the image centre: no consensus of its own.
        assert!(crate::protocol::metrics::geodesic_deg(&gt, &guide) > 1.4);
        let thr2 = cfg.threshold_px * cfg.threshold_px;
        let own = count_inliers(&cols, &k, &guide, thr2, 0).unwrap_or(0);
        assert!(own < 100, "the guide has {own} inliers of 900");
        let near = estimate_near(&corr, &k, &cfg, Some(&guide), &mut mask, &mut buf).unwrap();
        assert!(crate::protocol::metrics::geodesic_deg(&gt, &near.pose) < 0.5);
        assert!(crate::protocol::metrics::rte(&gt, &near.pose) < 0.05);
        // Without a guide the same settings draw EPnP hypotheses: the result of an EPnP
        // configuration.
        let epnp = RansacConfig {
            hypotheses: HypothesisSource::Epnp,
            ..cfg
        };
        let alone = estimate_near(&corr, &k, &cfg, None, &mut mask, &mut buf).unwrap();
        assert_eq!(
            alone,
            estimate(&corr, &k, &epnp, &mut mask, &mut buf).unwrap()
        );
        // EPnP hypotheses ignore a guide, and a guide that is not finite is none.
        assert_eq!(
            estimate_near(&corr, &k, &epnp, Some(&guide), &mut mask, &mut buf).unwrap(),
            alone
        );
        let mut bad = guide;
        bad.translation.y = f64::NAN;
        assert_eq!(
            estimate_near(&corr, &k, &cfg, Some(&bad), &mut mask, &mut buf).unwrap(),
            alone
        );
        // The hypotheses do come from the guide: from one that puts every point behind the
        // camera, LM has nothing to fit and no hypothesis has any inlier.
        let behind = Pose::new(
            nalgebra::Rotation3::new(Vector3::new(0.0, core::f64::consts::PI, 0.0)) * gt.rotation,
            gt.translation,
        );
        assert_eq!(
            estimate_near(&corr, &k, &cfg, Some(&behind), &mut mask, &mut buf),
            Err(PoseError::NoConsensus)
        );
    }

    #[test]
    fn the_lane_wise_test_is_the_inlier_test() {
        let (gt, mut corr) = scene(300, 0.5, 4.0, 21);
        let k = kitti_k();
        // Points behind the camera, on its plane, not finite, and at the threshold's edge.
        corr[3].point = [f64::NAN, 1.0, 2.0];
        corr[5].pixel[1] = f64::INFINITY;
        corr[7].point = [0.0, 0.0, 0.0];
        let behind = gt.inverse().transform(&Vector3::new(1.0, 0.5, -8.0));
        corr[9].point = [behind.x, behind.y, behind.z];
        let mut buf = scratch(corr.len());
        let cols = Columns::fill(&corr, &mut buf);
        for pose in [gt, Pose::identity()] {
            for thr in [1.0, 6.0, 40.0] {
                let scorer = Scorer::new(&pose, &k, thr * thr);
                for len in [0usize, 1, 7, 15, 16, 17, 31, 32, 33, 64, 300] {
                    // Full blocks read the columns in place, short ones through padding; a
                    // range that starts inside the columns reads the same values.
                    for start in [0usize, 3] {
                        let end = (start + len).min(corr.len());
                        let want = corr[start..end]
                            .iter()
                            .filter(|c| scorer.is_inlier(c))
                            .count();
                        assert_eq!(scorer.count(&cols, start..end), want, "{start}..{end}");
                    }
                    let block = &corr[..len];
                    let want: Vec<bool> = block.iter().map(|c| scorer.is_inlier(c)).collect();
                    let mut part_buf = scratch(len);
                    let part = Columns::fill(block, &mut part_buf);
                    let mut mask = std::vec![true; len];
                    let n = mark_inliers(&part, &k, &pose, thr * thr, &mut mask);
                    assert_eq!(mask, want, "len {len} thr {thr}");
                    assert_eq!(n, want.iter().filter(|&&b| b).count());
                }
            }
        }
    }

    #[test]
    fn config_is_validated() {
        let k = Intrinsics::new(700.0, 700.0, 600.0, 180.0);
        let corr = [Correspondence::default(); 20];
        let mut mask = [false; 20];
        let mut buf = scratch(20);
        let bad = [
            RansacConfig {
                threshold_px: 0.0,
                ..Default::default()
            },
            RansacConfig {
                confidence: 1.0,
                ..Default::default()
            },
            RansacConfig {
                sample_size: 3,
                ..Default::default()
            },
            RansacConfig {
                max_iterations: 0,
                ..Default::default()
            },
            RansacConfig {
                sprt: Some(Sprt {
                    model_cost: 0.0,
                    ..Sprt::DEFAULT
                }),
                ..Default::default()
            },
            RansacConfig {
                sprt: Some(Sprt {
                    initial_delta_factor: f64::NAN,
                    ..Sprt::DEFAULT
                }),
                ..Default::default()
            },
        ];
        for cfg in bad {
            assert_eq!(
                estimate(&corr, &k, &cfg, &mut mask, &mut buf),
                Err(PoseError::InvalidConfig)
            );
        }
        assert_eq!(
            estimate(
                &corr,
                &k,
                &RansacConfig::default(),
                &mut mask[..10],
                &mut buf
            ),
            Err(PoseError::BufferTooSmall {
                needed: 20,
                got: 10
            })
        );
        assert_eq!(
            estimate(
                &corr,
                &k,
                &RansacConfig::default(),
                &mut mask,
                &mut buf[..99]
            ),
            Err(PoseError::BufferTooSmall {
                needed: 100,
                got: 99
            })
        );
    }
}
