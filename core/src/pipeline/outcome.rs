//! What a frame's stages report: the [`FrontEnd`]'s statistics, the window stage's
//! [`WindowOutcome`], the rig prior's [`PriorOutcome`], and the [`Registration`] with the
//! [`PoseSource`] that produced its pose.

use crate::frontend::{
    AzimuthWindow, CameraCrop, EdgeStats, LaserIds, ProjectionStats, WaveletStats,
};
use crate::matching::CorridorStats;
use crate::pose::ransac::RansacOutcome;
use crate::prior::search::CANDIDATES;
use crate::prior::AzimuthEstimate;
use crate::{Intrinsics, Pose};

/// What the front end did.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FrontEnd {
    /// Laser-id recovery.
    pub laser_ids: LaserIds,
    /// Projection.
    pub projection: ProjectionStats,
    /// Wavelet filter.
    pub wavelet: WaveletStats,
    /// Reflectance edge pixels.
    pub edges_r: EdgeStats,
    /// Camera edge pixels.
    pub edges_c: EdgeStats,
    /// Where the camera crop sits.
    pub crop: CameraCrop,
    /// Intrinsics of the full-resolution image.
    pub intrinsics: Intrinsics,
}

/// Which stage produced a frame's pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PoseSource {
    /// The rig prior `T0` (the matching pose failed or did not score better).
    Prior,
    /// Matching, then LO-RANSAC + LM (EPnP or guide hypotheses).
    Matching,
}

/// What the rig prior gave a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PriorOutcome {
    /// The azimuth search.
    pub azimuth: AzimuthEstimate,
    /// The prior pose `T0` (LiDAR as posed -> camera).
    pub pose: Pose,
    /// Pairs the azimuth predicted in the crop; `T0` was estimated on at most
    /// [`PRIOR_POSE_PAIRS`](super::registrar::PRIOR_POSE_PAIRS) of them, evenly spaced.
    pub pairs: usize,
    /// Edge score of `T0` over the posed points.
    pub score: f64,
    /// Edge score of the matching pose, when there is one.
    pub matching_score: Option<f64>,
    /// The azimuth hypotheses tested ([`crate::prior::PriorConfig::hypotheses`]; the
    /// estimate's first), and which of them this prior is.
    pub hypotheses: Hypotheses,
}

/// The hypotheses a frame tested when its azimuth had no clear winner (none recorded
/// otherwise: the estimate alone went on).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Hypotheses {
    /// The azimuths' guided runs, in the order tested (the estimate first, then
    /// [`crate::prior::AzimuthEstimate::alternatives`]).
    pub tested: [Option<Hypothesis>; CANDIDATES],
    /// The dense run, when it ran (`PriorConfig::dense_when_weak`).
    pub dense: Option<Hypothesis>,
    /// The one that went on.
    pub chosen: Chosen,
}

/// Which tested hypothesis went on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Chosen {
    /// The guided run of [`Hypotheses::tested`]`[i]` (0: the estimate).
    Azimuth(u8),
    /// The dense run.
    Dense,
}

impl Default for Chosen {
    /// The estimate.
    fn default() -> Self {
        Self::Azimuth(0)
    }
}

/// What one azimuth hypothesis gave.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Hypothesis {
    /// Its azimuth, radians (the dense run's: the azimuth its pose looks along; `None` when it
    /// found no pose).
    pub psi: Option<f64>,
    /// Edge score of its prior pose.
    pub prior_score: f64,
    /// RANSAC inliers of its matching (0: no pose).
    pub inliers: usize,
    /// The sum of those inliers' match probabilities (0: no pose).
    pub inlier_mass: f64,
    /// Edge score of its matching pose (`None`: no pose).
    pub matching_score: Option<f64>,
}

impl Hypothesis {
    /// What hypotheses are compared by: `inlier_mass` times the fourth power of the matching
    /// pose's edge score (0 without a pose), the learned evidence times the geometric, the
    /// geometric weighted up. Chosen on the training drive (`train/kitti_raw`, K = 10, seed 100;
    /// docs/prior.md, "The merit reweighted"): of its 438 cases with more than one hypothesis, the
    /// one it picks is within 1 deg of the true azimuth in 291 and within 4 deg in 359, against
    /// 262 and 346 for the edge score to the first power (the rule before, session 5), 263 and
    /// 321 for the estimate alone, and 349 and 401 for the best of the tested.
    pub fn merit(&self) -> f64 {
        let s = self.matching_score.map_or(0.0, |s| s.max(0.0));
        self.inlier_mass * (s * s) * (s * s)
    }
}

/// The result of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// LiDAR -> camera extrinsic.
    pub pose: Pose,
    /// Which stage produced `pose`.
    pub source: PoseSource,
    /// What the front end did.
    pub front: FrontEnd,
    /// What the window stage did, when it ran.
    pub window: Option<WindowOutcome>,
    /// The rig prior, when `Config::prior` is on and a direction saw enough edges.
    pub prior: Option<PriorOutcome>,
    /// Matches from the matching layer.
    pub matches: usize,
    /// What the guided matching did, when it ran (a prior and `Config::prior.corridor_px > 0`);
    /// `None`: the dense matching layer ran.
    pub corridors: Option<CorridorStats>,
    /// Correspondences handed to RANSAC.
    pub correspondences: usize,
    /// RANSAC's outcome (inliers, RMS, iterations), when it found a pose.
    pub ransac: Option<RansacOutcome>,
}

/// What the window stage did.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WindowOutcome {
    /// The window, columns of the map.
    pub window: AzimuthWindow,
    /// Its confidence, 0..1 (1 for a [`WindowSource::Known`] one).
    pub confidence: f32,
    /// Whether the confidence reached `Config::window.min_confidence`, so that the LiDAR edge
    /// pixels were selected again inside the window; otherwise the front end's selection over
    /// the whole map stays.
    pub used: bool,
    /// The selection inside the window, when used.
    pub edges: Option<EdgeStats>,
}
