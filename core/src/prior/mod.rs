//! The rig prior (beyond the paper): where the camera looks, and the pose that follows from
//! the rig convention alone.
//!
//! Under the paper's protocol the reflectance map is the sensor-centred sweep rotated by an
//! unknown yaw, and the translation only moves the 3D points behind the map pixels. In image
//! space, map and camera then differ by the camera's azimuth `psi` and the rig's mounting.
//! Nearly every vehicle camera is close to level with its LiDAR (its y axis is the LiDAR's
//! `-z` within a few degrees), so the prior "a camera at the sensor origin, looking along
//! `psi`, tilted by at most the tolerance" predicts where every LiDAR edge pixel lands:
//!
//! ```text
//! R(psi, pitch, roll) = Rx(pitch) Rz(roll) R_level Rz(-psi)      (LiDAR -> camera)
//! R_level: x_cam = -y_L, y_cam = -z_L, z_cam = x_L
//! u_i = K R x_i           x_i: the point behind edge pixel i, as the map shows it (sensor-centred)
//! ```
//!
//! - [`field`]: the camera edge field, a truncated distance transform of `O_c` over the crop,
//!   scored `max(0, 1 - d / radius)`.
//! - [`search`]: the azimuth (and tilt) that best lays the LiDAR edge pixels on camera edges:
//!   `S(R) = sum_i f(u_i) / sqrt(n_in_view)` (mean field value times the square root of the
//!   number in view), coarse over the view head's window (or 360 deg) then fine, then pitch and
//!   roll inside the tolerance.
//! - [`PriorConfig`]: whether the prior runs, its tolerance and search steps.
//!
//! The prior pose `T0` comes from EPnP + LM on the predicted pairs (the point as the pose sees
//! it, the pixel the prior predicts), so it holds under the protocol (where the pose sees the
//! translated sweep) and on a real sweep alike.

pub mod edge_points;
pub mod field;
pub mod level_points;
pub mod search;

use crate::Pose;

pub use field::EdgeField;
pub use level_points::LevelPoints;
pub use search::{
    level_rotation, search_azimuth, AzimuthCandidate, AzimuthEstimate, EdgePoints, SearchRange,
};

/// Settings of the rig prior.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PriorConfig {
    /// Whether the azimuth search, the prior pose and the final selection run (`false`: the
    /// paper's pipeline, the pose from matching alone).
    pub enabled: bool,
    /// Most camera pitch off level searched, degrees (roll: half of it). At least 0.
    pub tilt_tolerance_deg: f32,
    /// Truncation radius of the camera edge field, crop pixels (> 0).
    pub field_radius_px: f32,
    /// Step of the coarse azimuth search, degrees (> 0).
    pub coarse_step_deg: f32,
    /// Step of the fine searches (azimuth, pitch, roll), degrees (> 0, at most the coarse one).
    pub fine_step_deg: f32,
    /// Step of the coarse scan when it spans the whole circle (no view-head window, or one
    /// too unsure to use), degrees, above 0 and at most 10 (a step below `coarse_step_deg`
    /// scans at that): each local maximum of that scan is searched again at
    /// `coarse_step_deg` between its neighbours before the fine search. 1 deg (0.5 before 2026-12-21, the coarse step): on the training
    /// drive with no window (`eval --window off`, every case a full-circle search; K = 4,
    /// seed 100) 23 of 192 registered against 22 at 0.5 deg and 17 at 2 deg, the azimuth
    /// stage's median 5.3 -> 3.5 ms; 360 + 3 x (2 + 20) level probes against 720 + 3 x 20.
    /// KITTI's validation cases all have a window, so none of them changes. `calibrate`
    /// keeps 0.5: at 1 deg its synthetic side43 at 20 frames went from `good` (0.049 deg) to
    /// `doubtful` (13.3 deg) and rig42 at 50 from `good` to `doubtful` (6.7 deg).
    pub full_circle_step_deg: f32,
    /// Half-width of the azimuth range searched around the view head's window centre, degrees
    /// (>= 0); with a nominal extrinsic (`nominal`), how far it is turned. The default, 8 deg,
    /// is the 95th percentile of that centre's error on the 760
    /// training cases (`train/kitti_raw` and `kitti`, K = 10, shipped model): searching the
    /// whole 90-degree window (the setting before) let facades and repeated structure 10-35 deg
    /// off win, on unseen `kitti_raw` Acc 76.4 % against 85.7 % with this range.
    pub window_margin_deg: f32,
    /// Least LiDAR edge pixels in view for a prior (>= 6: EPnP and LM need them).
    pub min_points: usize,
    /// The matching pose replaces the prior only when its edge score exceeds the prior's by
    /// this factor (>= 1). 1 since session 14 (1.02 before): with descriptors trained for the
    /// corridors the matching pose is the better one more often, and on the training drive
    /// (`train/kitti_raw`, seed 100) the median RRE fell 0.996 -> 0.916 deg at K = 4 and 0.891 ->
    /// 0.861 at K = 10 with the same cases registered (167 of 192, 433 of 480); 1.05 gave 1.008
    /// and 0.925.
    pub replace_factor: f32,
    /// Below this azimuth confidence (0..1) the prior yields to any pose matching found: a
    /// full-circle search with no clear winner is no evidence against a RANSAC consensus.
    pub min_confidence: f32,
    /// Radius of the guided matching's corridors around each LiDAR edge pixel's predicted
    /// pixel under the prior pose, crop pixels (0: dense matching, the paper's, even with a
    /// prior; at most 64). See [`crate::matching::Corridors`].
    pub corridor_px: f32,
    /// Weight of the distance to the predicted pixel in the guided matching's scores
    /// ([`crate::matching::Corridors::distance_weight`]), >= 0.
    pub corridor_distance_weight: f32,
    /// Rounds of guided matching (1 to 4): each round matches in corridors around the pose of
    /// the round before, at half its radius ([`PriorConfig::corridor_radius`]), and keeps its
    /// pose when its RANSAC succeeds.
    pub corridor_rounds: u8,
    /// Most candidate pairs one guided-matching run scores, over all its rows
    /// ([`crate::matching::Corridors::max_pairs`]), 1024 to 1 048 576: with the rows (each
    /// takes at least one), `max(corridor_pairs, N_r)` pairs a run bound the matching stage's
    /// work on any frame. 32 768 is 3.4 times the most a training case of
    /// the KITTI drive took (9 573 pairs of at most 574 rows), so the per-row share (at least
    /// 57) never binds there, while a frame whose 3000 LiDAR edge pixels all fall in crowded
    /// corridors matches every fifth of them ([`PriorConfig::corridor_rows`]) with 54
    /// candidates each (27 in a runner-up's run).
    pub corridor_pairs: u32,
    /// Most LiDAR edge pixels one guided-matching run matches, 64 to 65 536: when more rows
    /// can have candidates (predicted within reach of the camera edge pixels,
    /// [`crate::matching::Corridors::plan`]), every `k`-th of them is matched, `k` the
    /// least that leaves at most this many. With the pair budget it bounds the matching
    /// stage's per-row work (the corridor scans, the folds, the `lse`s) and RANSAC's
    /// correspondences, whatever the frame. 640 is above the most a case of the KITTI drives
    /// had (574 training, 580 validation), so it binds on none of KITTI's frames (the
    /// training drive's 480 cases at K = 10 and 192 at K = 4 give the same results at 640 and
    /// at 1024, field for field; the validation drive's the same poses, one runner-up's
    /// figures moved), while a frame whose 3000 LiDAR edge pixels all lie in the camera's view
    /// is matched on every fifth (session 12: 1024 before, every third; the firmware's
    /// `worst-prior` 115.1 -> 100.1 M).
    pub corridor_rows: u32,
    /// Whether dense matching runs beside the guided one when the azimuth search had no clear
    /// winner (confidence below `min_confidence`), as one more hypothesis compared by
    /// [`crate::pipeline::Hypothesis::merit`]: it finds partners a prior looking the wrong way
    /// cannot, at the dense layer's cost (`N_r N_c C`); off, a frame's matching cost is bounded
    /// by the corridors. Matches confined to the corridors of a prior that looks the wrong way
    /// agree with that prior (KITTI frame 000000 with oracle features: 175 inliers, none true,
    /// 61 deg off), and with descriptors that single out the partner in the whole image (the
    /// oracle's) only dense matching rescues the frame (228 inliers, 0.25 deg). Off in
    /// [`PriorConfig::LEVEL`]: with the shipped model the dense run won none of the 179
    /// training cases with more than one hypothesis (`train/kitti_raw`, K = 4, seed 100) and
    /// none of the 112 such validation cases, at about 10x the matching time
    /// (docs/matching.md); `eepnet --features oracle` turns it on, `--dense-fallback` always.
    /// It also decides a frame the azimuth search found no prior for (too few LiDAR edge
    /// points in reach): on, dense matching alone (the paper's pipeline); off, the frame ends
    /// with [`crate::pipeline::RegisterError::NoPrior`], so that no frame runs the dense layer
    /// and the matching stage's work is bounded by the corridors on every frame.
    pub dense_when_weak: bool,
    /// Azimuth hypotheses tested when the search had no clear winner (confidence below
    /// `min_confidence`), 1 to [`search::CANDIDATES`]: the estimate and then its
    /// [`AzimuthEstimate::alternatives`], each with its own prior pose and guided matching;
    /// the one of the highest [`crate::pipeline::Hypothesis::merit`] goes on to the select
    /// stage (1: the estimate alone).
    pub hypotheses: u8,
    /// RANSAC's iteration cap in the guided runs of the azimuth's runners-up (the second and
    /// third hypotheses), 1 to 100 000, at most `RansacConfig::max_iterations` in effect (the
    /// estimate's run keeps that cap). A runner-up that looks the wrong way finds no consensus
    /// and runs to its cap, so this bounds what a weak azimuth adds to the pose stage: with
    /// three hypotheses, `max_iterations + 2 x` this a frame. PROSAC's growth stays the
    /// configuration's (`Sampling::Prosac::growth_samples`, 500), so a runner-up draws its
    /// samples from the best-ranked correspondences only: the setting as measured. 150 (against 500, the
    /// estimate's cap, before 2026-12-21): on the training drive 164 of 192 registered at
    /// K = 4 (165 at 500, 164 at 250, 156 at 80) and 407 of 480 at K = 10 (401 at 500, 405 at
    /// 250), the pose stage's median 5.2 -> 3.3 ms; chosen there, then on the validation drive
    /// 134 of 140 as at 500, the same RRE median (1.06 deg).
    pub alternative_iterations: u32,
    /// Guided matching's pair budget in the runs of the azimuth's runners-up, 1024 to
    /// 1 048 576, at most `corridor_pairs` in effect (the estimate's run keeps that).
    /// 16 384, half the estimate's (2026-12-21): on the training drive 166 of 192 registered
    /// at K = 4 (164 at 32 768, 159 at 8192) and 406 of 480 at K = 10 (407 at 32 768, 377 at
    /// 8192); chosen there, then on the validation drive 134 of 140 as at 32 768, the same
    /// RRE median, the azimuth within 1 deg in 130 cases against 131.
    pub alternative_pairs: u32,
    /// A nominal extrinsic (LiDAR as the pose sees it -> camera: from CAD, the last
    /// calibration, a `/tf_static`), finite: the azimuth is not searched, the prior pose is
    /// this one (its azimuth, pitch and roll reported as the estimate's, confidence 1), and
    /// guided matching runs in corridors around its predictions. Only for a sweep as recorded:
    /// the paper's perturbation turns the sweep by an unknown yaw, so no nominal holds there.
    /// `None` (the default): the level prior's search.
    pub nominal: Option<Pose>,
}

impl PriorConfig {
    /// A level camera (pitch and roll not searched: the tilt search runs away on KITTI, see
    /// [`search`]); 8 px field; 0.5 deg then 0.05 deg; `psi` within 8 deg of the view head's
    /// window.
    pub const LEVEL: Self = Self {
        enabled: true,
        tilt_tolerance_deg: 0.0,
        field_radius_px: 8.0,
        coarse_step_deg: 0.5,
        fine_step_deg: 0.05,
        full_circle_step_deg: 1.0,
        window_margin_deg: 8.0,
        min_points: 30,
        replace_factor: 1.0,
        min_confidence: 0.1,
        corridor_px: 12.0,
        corridor_distance_weight: 4.0,
        corridor_rounds: 1,
        corridor_pairs: 32_768,
        corridor_rows: 640,
        dense_when_weak: false,
        hypotheses: 3,
        alternative_iterations: 150,
        alternative_pairs: 16_384,
        nominal: None,
    };

    /// No prior: the paper's pipeline.
    pub const OFF: Self = Self {
        enabled: false,
        ..Self::LEVEL
    };

    /// Whether every setting is in range (see each field).
    pub fn is_valid(&self) -> bool {
        self.first_invalid().is_none()
    }

    /// The first setting out of its range (see each field), if any: the one copy of the
    /// prior's rules ([`crate::pipeline::Config::validate`] reports it).
    pub fn first_invalid(&self) -> Option<PriorSetting> {
        use PriorSetting as S;
        let pos = |v: f32| v.is_finite() && v > 0.0;
        let within = |v: f32, lo: f32, hi: f32| v.is_finite() && (lo..=hi).contains(&v);
        let checks = [
            (within(self.tilt_tolerance_deg, 0.0, 45.0), S::TiltTolerance),
            (
                pos(self.field_radius_px) && self.field_radius_px <= 64.0,
                S::FieldRadius,
            ),
            (
                pos(self.coarse_step_deg) && self.coarse_step_deg <= 10.0,
                S::CoarseStep,
            ),
            (
                within(self.fine_step_deg, 0.001, self.coarse_step_deg),
                S::FineStep,
            ),
            (within(self.window_margin_deg, 0.0, 180.0), S::WindowMargin),
            (self.min_points >= 6, S::MinPoints),
            (
                self.replace_factor.is_finite() && self.replace_factor >= 1.0,
                S::ReplaceFactor,
            ),
            (within(self.min_confidence, 0.0, 1.0), S::MinConfidence),
            (within(self.corridor_px, 0.0, 64.0), S::CorridorRadius),
            (
                within(self.corridor_distance_weight, 0.0, 1000.0),
                S::CorridorWeight,
            ),
            ((1..=4).contains(&self.corridor_rounds), S::CorridorRounds),
            (
                (1..=search::CANDIDATES).contains(&usize::from(self.hypotheses)),
                S::Hypotheses,
            ),
            (self.nominal.is_none_or(|t| t.is_finite()), S::Nominal),
            (
                (1024..=1 << 20).contains(&self.corridor_pairs),
                S::CorridorPairs,
            ),
            (
                (64..=1 << 16).contains(&self.corridor_rows),
                S::CorridorRows,
            ),
            (
                (1..=100_000).contains(&self.alternative_iterations),
                S::AlternativeIterations,
            ),
            (
                pos(self.full_circle_step_deg) && self.full_circle_step_deg <= 10.0,
                S::FullCircleStep,
            ),
            (
                (1024..=1 << 20).contains(&self.alternative_pairs),
                S::AlternativePairs,
            ),
        ];
        checks.iter().find(|(ok, _)| !ok).map(|&(_, s)| s)
    }
}

/// A setting of [`PriorConfig`], named by [`PriorConfig::first_invalid`] when out of range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PriorSetting {
    /// [`PriorConfig::tilt_tolerance_deg`].
    TiltTolerance,
    /// [`PriorConfig::field_radius_px`].
    FieldRadius,
    /// [`PriorConfig::coarse_step_deg`].
    CoarseStep,
    /// [`PriorConfig::fine_step_deg`].
    FineStep,
    /// [`PriorConfig::window_margin_deg`].
    WindowMargin,
    /// [`PriorConfig::min_points`].
    MinPoints,
    /// [`PriorConfig::replace_factor`].
    ReplaceFactor,
    /// [`PriorConfig::min_confidence`].
    MinConfidence,
    /// [`PriorConfig::corridor_px`].
    CorridorRadius,
    /// [`PriorConfig::corridor_distance_weight`].
    CorridorWeight,
    /// [`PriorConfig::corridor_rounds`].
    CorridorRounds,
    /// [`PriorConfig::hypotheses`].
    Hypotheses,
    /// [`PriorConfig::nominal`].
    Nominal,
    /// [`PriorConfig::corridor_pairs`].
    CorridorPairs,
    /// [`PriorConfig::corridor_rows`].
    CorridorRows,
    /// [`PriorConfig::alternative_iterations`].
    AlternativeIterations,
    /// [`PriorConfig::full_circle_step_deg`].
    FullCircleStep,
    /// [`PriorConfig::alternative_pairs`].
    AlternativePairs,
}

impl PriorSetting {
    /// Every setting, in the order [`PriorConfig::first_invalid`] checks them.
    pub const ALL: [Self; 18] = [
        Self::TiltTolerance,
        Self::FieldRadius,
        Self::CoarseStep,
        Self::FineStep,
        Self::WindowMargin,
        Self::MinPoints,
        Self::ReplaceFactor,
        Self::MinConfidence,
        Self::CorridorRadius,
        Self::CorridorWeight,
        Self::CorridorRounds,
        Self::Hypotheses,
        Self::Nominal,
        Self::CorridorPairs,
        Self::CorridorRows,
        Self::AlternativeIterations,
        Self::FullCircleStep,
        Self::AlternativePairs,
    ];

    /// The field's name in [`PriorConfig`].
    pub const fn field(self) -> &'static str {
        match self {
            Self::TiltTolerance => "tilt_tolerance_deg",
            Self::FieldRadius => "field_radius_px",
            Self::CoarseStep => "coarse_step_deg",
            Self::FineStep => "fine_step_deg",
            Self::WindowMargin => "window_margin_deg",
            Self::MinPoints => "min_points",
            Self::ReplaceFactor => "replace_factor",
            Self::MinConfidence => "min_confidence",
            Self::CorridorRadius => "corridor_px",
            Self::CorridorWeight => "corridor_distance_weight",
            Self::CorridorRounds => "corridor_rounds",
            Self::CorridorPairs => "corridor_pairs",
            Self::CorridorRows => "corridor_rows",
            Self::AlternativeIterations => "alternative_iterations",
            Self::AlternativePairs => "alternative_pairs",
            Self::FullCircleStep => "full_circle_step_deg",
            Self::Hypotheses => "hypotheses",
            Self::Nominal => "nominal",
        }
    }

    /// The range it must lie in, in words.
    pub const fn rule(self) -> &'static str {
        match self {
            Self::TiltTolerance => "0 to 45 degrees",
            Self::FieldRadius => "above 0 and at most 64 crop pixels",
            Self::CoarseStep => "above 0 and at most 10 degrees",
            Self::FineStep => "0.001 degrees to prior.coarse_step_deg",
            Self::WindowMargin => "0 to 180 degrees",
            Self::MinPoints => "at least 6",
            Self::ReplaceFactor => "at least 1",
            Self::MinConfidence => "0 to 1",
            Self::CorridorRadius => "0 to 64 crop pixels",
            Self::CorridorWeight => "0 to 1000",
            Self::CorridorRounds => "1 to 4",
            Self::CorridorPairs => "1024 to 1048576",
            Self::CorridorRows => "64 to 65536",
            Self::AlternativeIterations => "1 to 100000",
            Self::AlternativePairs => "1024 to 1048576",
            Self::FullCircleStep => "above 0 and at most 10 degrees",
            Self::Hypotheses => "1 to 3",
            Self::Nominal => "a finite rigid transform",
        }
    }
}

impl PriorConfig {
    /// Corridor radius of guided-matching round `round` (0 first), crop pixels:
    /// `corridor_px / 2^round`, at least 2.
    pub fn corridor_radius(&self, round: u8) -> f32 {
        let r = self.corridor_px / f32::from(1u16 << round.min(15));
        if r > 2.0 {
            r
        } else {
            self.corridor_px.min(2.0)
        }
    }
}

impl Default for PriorConfig {
    fn default() -> Self {
        Self::LEVEL
    }
}
