//! Why a frame could not be registered.

use core::fmt;

use crate::frontend::FrontendError;
use crate::matching::MatchError;
use crate::pose::ransac::RansacSetting;
use crate::prior::PriorSetting;
use crate::PoseError;

/// Why registration of a frame failed, by stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum RegisterError {
    /// A workspace buffer (or the sweep) is larger than the configuration allows for.
    WorkspaceTooSmall {
        /// Elements needed.
        needed: usize,
        /// Elements available.
        got: usize,
    },
    /// A setting of the [`super::Config`] is out of range ([`super::Config::validate`] names
    /// which).
    InvalidConfig(ConfigField),
    /// The workspace was made for another [`super::Config`] than the registrar's.
    WorkspaceMismatch,
    /// A front-end stage rejected the data.
    Frontend(FrontendError),
    /// The matching layer rejected its input.
    Matching(MatchError),
    /// Pose estimation failed.
    Pose(PoseError),
    /// The reflectance map has no edge pixels (empty or featureless sweep).
    NoReflectanceEdges,
    /// The camera crop has no edge pixels (black, saturated or featureless image).
    NoCameraEdges,
    /// The dense features do not fit the configuration (channels or map size).
    FeatureShape,
    /// The network (the caller's [`super::FeatureNetwork`]) could not run on the frame.
    Network,
    /// The posed sweep of a [`super::Frame`] does not have one point per point of the sweep.
    PosedSweepLength {
        /// Points of the sweep the front end projects.
        points: usize,
        /// Points of the posed copy.
        posed: usize,
    },
    /// The rig prior found no pose (too few LiDAR edge points at reach of the azimuth search,
    /// or too few pairs for the prior pose), and dense matching without one is off
    /// (`PriorConfig::dense_when_weak`): the frame's data gave no pose.
    NoPrior,
}

impl RegisterError {
    /// Whether the frame's data, not the caller, gave no pose: too few, degenerate or
    /// inconsistent correspondences. Only these let the geometry-first pipeline keep its prior
    /// pose; a bad input (features of the wrong shape, weights one short, a workspace or
    /// configuration that does not fit) is the caller's error and is reported, never covered.
    pub fn is_no_pose_outcome(&self) -> bool {
        matches!(
            self,
            RegisterError::Pose(
                PoseError::TooFewPoints { .. } | PoseError::Degenerate | PoseError::NoConsensus
            ) | RegisterError::NoPrior
        )
    }
}

impl fmt::Display for RegisterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RegisterError::WorkspaceTooSmall { needed, got } => {
                write!(f, "workspace too small: need {needed}, got {got}")
            }
            RegisterError::InvalidConfig(field) => {
                write!(f, "invalid pipeline configuration: {field}")
            }
            RegisterError::WorkspaceMismatch => {
                f.write_str("the workspace was made for another configuration than the registrar's")
            }
            RegisterError::Frontend(e) => write!(f, "front end: {e}"),
            RegisterError::Matching(e) => write!(f, "matching: {e}"),
            RegisterError::Pose(e) => write!(f, "pose estimation: {e}"),
            RegisterError::NoReflectanceEdges => {
                f.write_str("no edge pixels in the reflectance map")
            }
            RegisterError::NoCameraEdges => f.write_str("no edge pixels in the camera image"),
            RegisterError::FeatureShape => {
                f.write_str("dense features do not match the configured descriptor width")
            }
            RegisterError::Network => f.write_str("the network could not run on the frame"),
            RegisterError::PosedSweepLength { points, posed } => write!(
                f,
                "the posed sweep has {posed} points, the sweep {points}: they must be the same points"
            ),
            RegisterError::NoPrior => f.write_str(
                "no rig prior: too few LiDAR edge points at reach of the azimuth search (3 m and \
                 beyond) or too few pairs for the prior pose, and dense matching without a \
                 prior is off",
            ),
        }
    }
}

impl core::error::Error for RegisterError {}

/// The setting of a [`super::Config`] that [`super::Config::validate`] refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ConfigField {
    /// `max_points`: 1 to [`super::Config::MAX_POINTS`].
    MaxPoints,
    /// `projection.height`: 1 to [`super::Config::MAX_SIDE`].
    MapHeight,
    /// `projection.width`: 1 to [`super::Config::MAX_SIDE`].
    MapWidth,
    /// `crop.height`: 1 to [`super::Config::MAX_SIDE`].
    CropHeight,
    /// `crop.width`: 1 to [`super::Config::MAX_SIDE`].
    CropWidth,
    /// `reflectance_edges.max_pixels` (`N_r`): 1 to [`super::Config::MAX_EDGES`].
    ReflectanceEdges,
    /// `camera_edges.max_pixels` (`N_c`): 1 to [`super::Config::MAX_EDGES`].
    CameraEdges,
    /// `descriptor_dim` (`C`): 1 to [`super::Config::MAX_DESCRIPTOR_DIM`].
    DescriptorDim,
    /// `window.width`: 1 to the map's width.
    WindowWidth,
    /// `window.max_edges`: 1 to `N_r`.
    WindowEdges,
    /// `window.min_confidence`: 0 to 1.
    WindowMinConfidence,
    /// `match_threshold`: finite.
    MatchThreshold,
    /// A setting of `prior` ([`crate::prior::PriorConfig::first_invalid`]).
    Prior(PriorSetting),
    /// A setting of `ransac` ([`crate::pose::ransac::RansacConfig::first_invalid`]).
    Ransac(RansacSetting),
}

impl ConfigField {
    /// The field's number (the C API's detail): 1 `max_points` to 12 `match_threshold`, 13 to
    /// 29 the first 17 of the prior's settings in [`PriorSetting::ALL`]'s order, 30 to 35
    /// RANSAC's in [`RansacSetting::ALL`]'s order, 36 on the prior's later ones (36
    /// `alternative_pairs`).
    pub const fn code(self) -> u32 {
        match self {
            Self::MaxPoints => 1,
            Self::MapHeight => 2,
            Self::MapWidth => 3,
            Self::CropHeight => 4,
            Self::CropWidth => 5,
            Self::ReflectanceEdges => 6,
            Self::CameraEdges => 7,
            Self::DescriptorDim => 8,
            Self::WindowWidth => 9,
            Self::WindowEdges => 10,
            Self::WindowMinConfidence => 11,
            Self::MatchThreshold => 12,
            Self::Prior(s) => match s as u32 {
                k @ 0..=16 => 13 + k,
                k => 36 + (k - 17),
            },
            Self::Ransac(s) => 30 + s as u32,
        }
    }

    /// The field's path in [`super::Config`]: the group (`""`, `"prior."` or `"ransac."`) and
    /// the field within it.
    pub const fn path(self) -> (&'static str, &'static str) {
        match self {
            Self::MaxPoints => ("", "max_points"),
            Self::MapHeight => ("", "projection.height"),
            Self::MapWidth => ("", "projection.width"),
            Self::CropHeight => ("", "crop.height"),
            Self::CropWidth => ("", "crop.width"),
            Self::ReflectanceEdges => ("", "reflectance_edges.max_pixels"),
            Self::CameraEdges => ("", "camera_edges.max_pixels"),
            Self::DescriptorDim => ("", "descriptor_dim"),
            Self::WindowWidth => ("", "window.width"),
            Self::WindowEdges => ("", "window.max_edges"),
            Self::WindowMinConfidence => ("", "window.min_confidence"),
            Self::MatchThreshold => ("", "match_threshold"),
            Self::Prior(s) => ("prior.", s.field()),
            Self::Ransac(s) => ("ransac.", s.field()),
        }
    }

    /// The range the field must lie in, in words.
    pub const fn rule(self) -> &'static str {
        match self {
            Self::MaxPoints => "1 to 4194304",
            Self::MapHeight | Self::MapWidth | Self::CropHeight | Self::CropWidth => "1 to 4096",
            Self::ReflectanceEdges | Self::CameraEdges => "1 to 65536",
            Self::DescriptorDim => "1 to 256",
            Self::WindowWidth => "1 to the map's width",
            Self::WindowEdges => "1 to reflectance_edges.max_pixels",
            Self::WindowMinConfidence => "0 to 1",
            Self::MatchThreshold => "finite",
            Self::Prior(s) => s.rule(),
            Self::Ransac(s) => s.rule(),
        }
    }
}

impl fmt::Display for ConfigField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (group, field) = self.path();
        write!(f, "{group}{field} must be {}", self.rule())
    }
}

impl From<FrontendError> for RegisterError {
    fn from(e: FrontendError) -> Self {
        RegisterError::Frontend(e)
    }
}

impl From<MatchError> for RegisterError {
    fn from(e: MatchError) -> Self {
        RegisterError::Matching(e)
    }
}

impl From<PoseError> for RegisterError {
    fn from(e: PoseError) -> Self {
        RegisterError::Pose(e)
    }
}
