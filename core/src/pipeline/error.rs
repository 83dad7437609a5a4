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
    /// The configuration is inconsistent (zero sizes, descriptor width mismatch).
    InvalidConfig,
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
            RegisterError::InvalidConfig => f.write_str("invalid pipeline configuration"),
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
