//! Why a frame could not be registered.

use core::fmt;

use crate::frontend::FrontendError;
use crate::matching::MatchError;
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
        }
    }
}

impl core::error::Error for RegisterError {}

/// The setting of a [`super::Config`] that [`super::Config::validate`] refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum ConfigField {
    /// `max_points`: 1 to [`super::Config::MAX_POINTS`].
    MaxPoints = 1,
    /// `projection.height`: 1 to [`super::Config::MAX_SIDE`].
    MapHeight = 2,
    /// `projection.width`: 1 to [`super::Config::MAX_SIDE`].
    MapWidth = 3,
    /// `crop.height`: 1 to [`super::Config::MAX_SIDE`].
    CropHeight = 4,
    /// `crop.width`: 1 to [`super::Config::MAX_SIDE`].
    CropWidth = 5,
    /// `reflectance_edges.max_pixels` (`N_r`): 1 to [`super::Config::MAX_EDGES`].
    ReflectanceEdges = 6,
    /// `camera_edges.max_pixels` (`N_c`): 1 to [`super::Config::MAX_EDGES`].
    CameraEdges = 7,
    /// `descriptor_dim` (`C`): 1 to [`super::Config::MAX_DESCRIPTOR_DIM`].
    DescriptorDim = 8,
    /// `window.width`: 1 to the map's width.
    WindowWidth = 9,
    /// `window.max_edges`: 1 to `N_r`.
    WindowEdges = 10,
    /// `window.min_confidence`: 0 to 1.
    WindowMinConfidence = 11,
    /// `match_threshold`: finite.
    MatchThreshold = 12,
    /// `prior`: a setting outside its range ([`crate::prior::PriorConfig::is_valid`]).
    Prior = 13,
}

impl ConfigField {
    /// The field's path in [`super::Config`].
    pub const fn path(self) -> &'static str {
        match self {
            Self::MaxPoints => "max_points",
            Self::MapHeight => "projection.height",
            Self::MapWidth => "projection.width",
            Self::CropHeight => "crop.height",
            Self::CropWidth => "crop.width",
            Self::ReflectanceEdges => "reflectance_edges.max_pixels",
            Self::CameraEdges => "camera_edges.max_pixels",
            Self::DescriptorDim => "descriptor_dim",
            Self::WindowWidth => "window.width",
            Self::WindowEdges => "window.max_edges",
            Self::WindowMinConfidence => "window.min_confidence",
            Self::MatchThreshold => "match_threshold",
            Self::Prior => "prior",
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
            Self::Prior => "each setting in the range its doc gives",
        }
    }
}

impl fmt::Display for ConfigField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} must be {}", self.path(), self.rule())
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
