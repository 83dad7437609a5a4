//! RANSAC over EPnP (Fischler and Bolles 1981), then a refit and Levenberg-Marquardt
//! refinement on the inliers (paper section 3.5 uses EPnP + RANSAC; the refinement is ours and
//! is the usual mend for EPnP's weak spots, see `../shared/paper/NOTES.md`).
//!
//! Each iteration draws a minimal sample (default 5 points, as OpenCV's EPnP RANSAC) with a
//! seeded [`Sampler`] (by default PROSAC, which draws first from the best-ranked
//! correspondences: the caller's order, by match score in the pipeline), solves it with
//! [`epnp::solve`], and counts the correspondences whose squared reprojection error is below `threshold_px^2`. The iteration count adapts to the best
//! inlier ratio `w` found so far: `N = log(1 - confidence) / log(1 - w^s)` (Hartley and Zisserman
//! Eq. 4.18), under the cap `max_iterations`. Scoring stops as soon as a hypothesis can no longer
//! beat the best count. Every new best hypothesis is locally optimised (LO-RANSAC): refitted by
//! EPnP on its inliers while that gains inliers, which is what makes low inlier ratios tractable:
//! a sample with one outlier among five lands near the truth and the refit pulls it in.
//!
//! After the loop: an EPnP refit on all inliers, LM refinement on them, re-selection of the
//! inliers under the refined pose, and (if the set changed) another refinement, up to three rounds.
//! The caller owns the inlier mask; nothing else is stored, so memory is O(1) beyond the input.

use crate::epnp;
use crate::error::PoseError;
use crate::geometry::{Correspondence, Intrinsics, Pose, Subset, MIN_DEPTH_M};
use crate::refine::{self, LmConfig};
use crate::sampler::{Sampler, Sampling};

/// Largest minimal sample the estimator accepts.
pub const MAX_SAMPLE: usize = 8;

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
    /// never drawn ([`crate::sampler`]).
    pub sampling: Sampling,
    /// Refit and refine on the inliers (true by default).
    pub refine: bool,
    /// Levenberg-Marquardt settings for the refinement.
    pub lm: LmConfig,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self::PAPER
    }
}

impl RansacConfig {
    /// The paper's 6 px threshold, confidence 0.99, a 2000-iteration cap, 5-point samples drawn
    /// by PROSAC with `T_N` equal to the cap (so the last draws are uniform over every
    /// correspondence), at least 8 inliers, LM refinement on.
    pub const PAPER: Self = Self {
        threshold_px: 6.0,
        confidence: 0.99,
        max_iterations: 2000,
        sample_size: 5,
        min_inliers: 8,
        seed: 0x00EE_F0E7,
        sampling: Sampling::Prosac {
            growth_samples: 2000,
        },
        refine: true,
        lm: LmConfig::DEFAULT,
    };

    fn validate(&self) -> Result<(), PoseError> {
        let ok = self.threshold_px.is_finite()
            && self.threshold_px > 0.0
            && self.confidence > 0.0
            && self.confidence < 1.0
            && self.max_iterations > 0
            && (epnp::MIN_POINTS..=MAX_SAMPLE).contains(&self.sample_size);
        if ok {
            Ok(())
        } else {
            Err(PoseError::InvalidConfig)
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
    if w >= 1.0 {
        return 1;
    }
    let p_good = libm::pow(w.max(0.0), s as f64);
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
/// (`inliers.len() >= corr.len()`).
///
/// Errors: [`PoseError::InvalidConfig`], [`PoseError::BufferTooSmall`],
/// [`PoseError::NonFinite`] (any non-finite correspondence or intrinsic),
/// [`PoseError::TooFewPoints`] (fewer than `min_inliers`), [`PoseError::NoConsensus`].
pub fn estimate(
    corr: &[Correspondence],
    k: &Intrinsics,
    cfg: &RansacConfig,
    inliers: &mut [bool],
) -> Result<RansacOutcome, PoseError> {
    cfg.validate()?;
    if inliers.len() < corr.len() {
        return Err(PoseError::BufferTooSmall {
            needed: corr.len(),
            got: inliers.len(),
        });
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
    let thr2 = cfg.threshold_px * cfg.threshold_px;
    let (best, iterations) = search(corr, k, cfg, thr2, mask).ok_or(PoseError::NoConsensus)?;
    let mut count = mark_inliers(corr, k, &best, thr2, mask);
    if count < min_inliers {
        return Err(PoseError::NoConsensus);
    }
    let mut pose = best;
    if cfg.refine {
        (pose, count) = polish(corr, k, cfg, thr2, pose, count, mask);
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
    corr: &[Correspondence],
    k: &Intrinsics,
    cfg: &RansacConfig,
    thr2: f64,
    mask: &mut [bool],
) -> Option<(Pose, u32)> {
    let mut sampler = Sampler::new(cfg.sampling, corr.len(), cfg.sample_size, cfg.seed);
    let mut sample_buf = [0usize; MAX_SAMPLE];
    let sample = &mut sample_buf[..cfg.sample_size];
    let mut best: Option<(Pose, usize)> = None;
    let mut needed = cfg.max_iterations;
    let mut it = 0;
    while it < needed {
        it += 1;
        if !sampler.draw(sample) {
            return None;
        }
        let Ok(sol) = epnp::solve(corr, Subset::Indices(sample), k) else {
            continue;
        };
        let floor = best.map_or(cfg.sample_size, |b| b.1);
        let Some(count) = count_inliers(corr, k, &sol.pose, thr2, floor) else {
            continue;
        };
        let improved = local_optimisation(corr, k, thr2, sol.pose, count, mask);
        best = Some(improved);
        let w = improved.1 as f64 / corr.len() as f64;
        needed = required_iterations(w, cfg.sample_size, cfg.confidence, cfg.max_iterations);
    }
    best.map(|b| (b.0, it))
}

/// Local optimisation (LO-RANSAC, Chum, Matas and Kittler 2003): a new best hypothesis is
/// refitted by EPnP on its own inliers while that gains inliers (at most four rounds). A sample
/// with one outlier among five still lands near the truth, and the refit pulls it in, so far
/// fewer samples are needed at low inlier ratios.
fn local_optimisation(
    corr: &[Correspondence],
    k: &Intrinsics,
    thr2: f64,
    mut pose: Pose,
    mut count: usize,
    mask: &mut [bool],
) -> (Pose, usize) {
    for _ in 0..4 {
        mark_inliers(corr, k, &pose, thr2, mask);
        let Ok(sol) = epnp::solve(corr, Subset::Mask(mask), k) else {
            break;
        };
        match count_inliers(corr, k, &sol.pose, thr2, count) {
            Some(c) => {
                pose = sol.pose;
                count = c;
            }
            None => break,
        }
    }
    (pose, count)
}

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

    #[inline(always)]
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
    corr: &[Correspondence],
    k: &Intrinsics,
    pose: &Pose,
    thr2: f64,
    floor: usize,
) -> Option<usize> {
    let scorer = Scorer::new(pose, k, thr2);
    let n = corr.len();
    let mut count = 0usize;
    // Blocks of 64 keep the loop branch-free inside and the early exit cheap.
    for (b, block) in corr.chunks(64).enumerate() {
        count += block.iter().filter(|c| scorer.is_inlier(c)).count();
        let seen = (b * 64 + block.len()).min(n);
        if count + (n - seen) <= floor {
            return None;
        }
    }
    (count > floor).then_some(count)
}

/// Writes the inlier mask of `pose` and returns its count.
fn mark_inliers(
    corr: &[Correspondence],
    k: &Intrinsics,
    pose: &Pose,
    thr2: f64,
    mask: &mut [bool],
) -> usize {
    let scorer = Scorer::new(pose, k, thr2);
    let mut count = 0;
    for (m, c) in mask.iter_mut().zip(corr) {
        *m = scorer.is_inlier(c);
        count += usize::from(*m);
    }
    count
}

/// Refit on the inliers, refine, re-select; repeat while the inlier set grows (at most 3 rounds).
/// Keeps the previous pose whenever a step would lose inliers.
fn polish(
    corr: &[Correspondence],
    k: &Intrinsics,
    cfg: &RansacConfig,
    thr2: f64,
    mut pose: Pose,
    mut count: usize,
    mask: &mut [bool],
) -> (Pose, usize) {
    if let Ok(sol) = epnp::solve(corr, Subset::Mask(mask), k) {
        let refit_count = count_inliers(corr, k, &sol.pose, thr2, 0).unwrap_or(0);
        if refit_count >= count {
            pose = sol.pose;
            count = mark_inliers(corr, k, &pose, thr2, mask);
        }
    }
    for _ in 0..3 {
        let Ok(r) = refine::refine_lm(corr, Subset::Mask(mask), k, &pose, &cfg.lm) else {
            break;
        };
        let new_count = count_inliers(corr, k, &r.pose, thr2, 0).unwrap_or(0);
        if new_count < count {
            break;
        }
        pose = r.pose;
        let grew = new_count > count;
        count = mark_inliers(corr, k, &pose, thr2, mask);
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
    fn iteration_formula() {
        // 50 % inliers, 5-point samples, 99 %: log(0.01) / log(1 - 1/32) = 145.07 -> 146.
        assert_eq!(required_iterations(0.5, 5, 0.99, 10_000), 146);
        // 30 %: 1893 (NOTES.md: "about 1.9 k").
        assert_eq!(required_iterations(0.3, 5, 0.99, 10_000), 1893);
        assert_eq!(required_iterations(0.0, 5, 0.99, 777), 777);
        assert_eq!(required_iterations(1.0, 5, 0.99, 777), 1);
        assert_eq!(required_iterations(0.1, 5, 0.99, 100), 100);
    }

    #[test]
    fn config_is_validated() {
        let k = Intrinsics::new(700.0, 700.0, 600.0, 180.0);
        let corr = [Correspondence::default(); 20];
        let mut mask = [false; 20];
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
        ];
        for cfg in bad {
            assert_eq!(
                estimate(&corr, &k, &cfg, &mut mask),
                Err(PoseError::InvalidConfig)
            );
        }
        assert_eq!(
            estimate(&corr, &k, &RansacConfig::default(), &mut mask[..10]),
            Err(PoseError::BufferTooSmall {
                needed: 20,
                got: 10
            })
        );
    }
}
