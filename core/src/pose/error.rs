//! Typed errors. Each is small and `Copy`; one enum per operation family.

use core::fmt;

/// Why pose estimation (EPnP, RANSAC, refinement) produced no pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PoseError {
    /// Fewer correspondences than the estimator needs.
    TooFewPoints {
        /// Points the estimator needs.
        needed: usize,
        /// Points it was given.
        got: usize,
    },
    /// The 3D points are coincident or collinear (or the 2D points are), so the pose is not
    /// determined.
    Degenerate,
    /// RANSAC found no hypothesis with enough inliers.
    NoConsensus,
    /// A caller buffer (such as the inlier mask) is shorter than the correspondence set.
    BufferTooSmall {
        /// Length needed.
        needed: usize,
        /// Length given.
        got: usize,
    },
    /// An input coordinate, intrinsic or parameter is NaN or infinite.
    NonFinite,
    /// A configuration value is out of range (for example a threshold that is not positive).
    InvalidConfig,
}

impl fmt::Display for PoseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            PoseError::TooFewPoints { needed, got } => {
                write!(f, "too few correspondences: need {needed}, got {got}")
            }
            PoseError::Degenerate => f.write_str("degenerate point configuration"),
            PoseError::NoConsensus => f.write_str("RANSAC found no consensus"),
            PoseError::BufferTooSmall { needed, got } => {
                write!(f, "buffer too small: need {needed}, got {got}")
            }
            PoseError::NonFinite => f.write_str("non-finite input"),
            PoseError::InvalidConfig => f.write_str("invalid configuration"),
        }
    }
}

impl core::error::Error for PoseError {}
