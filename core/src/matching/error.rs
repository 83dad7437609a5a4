//! Why the matching layer could not be built or run, by [`Side`].

use core::fmt;

/// One side of the matcher, named in errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Side {
    /// The reflectance-map (LiDAR) side, `d_r`.
    Reflectance,
    /// The camera-image side, `d_c`.
    Camera,
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::Reflectance => "reflectance",
            Side::Camera => "camera",
        })
    }
}

/// Why the matching layer could not be built or run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MatchError {
    /// The descriptor width `C` is zero.
    ZeroDim,
    /// The weight slice is not [`weights_len`](super::weights_len)`(C)` long (`expected` is
    /// `usize::MAX` when `C` is too large for the layout's length to fit a `usize`).
    WeightsLength {
        /// Length the layout needs.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A weight is NaN or infinite; `index` is its offset in the flat layout.
    NonFiniteWeight {
        /// Offset of the first bad weight.
        index: usize,
    },
    /// The threshold is NaN or infinite.
    InvalidThreshold,
    /// A descriptor slice's length is not a multiple of `C`.
    DescriptorLength {
        /// Which side.
        side: Side,
        /// Length given, in `f32`.
        len: usize,
        /// Descriptor width `C`.
        dim: usize,
    },
    /// More descriptors on one side than a `u32` index can name.
    TooManyDescriptors {
        /// Which side.
        side: Side,
    },
    /// A descriptor value is NaN or infinite.
    NonFiniteDescriptor {
        /// Which side.
        side: Side,
        /// Index of the first bad descriptor (row).
        index: usize,
    },
    /// A descriptor buffer of [`MatchingLayer::match_in_place`](super::MatchingLayer::match_in_place) is shorter than its packed
    /// length ([`packed_rows_len`](super::packed_rows_len) or [`packed_cols_len`](super::packed_cols_len)).
    PackedTooSmall {
        /// Which side.
        side: Side,
        /// Length needed, in `f32`.
        needed: usize,
        /// Length given.
        got: usize,
    },
    /// Guided matching's corridors cannot be used: the radius is not positive and finite, the
    /// distance weight not finite and `>= 0`, the pair budget 0, or `C` is above the corridor
    /// matcher's
    /// [`MAX_DIM`](super::corridor::MAX_DIM).
    InvalidCorridor,
    /// The `f32` scratch is shorter than [`scratch_f32_len`](super::scratch_f32_len).
    ScratchTooSmall {
        /// Length needed.
        needed: usize,
        /// Length given.
        got: usize,
    },
    /// The `u32` scratch is shorter than [`scratch_u32_len`](super::scratch_u32_len).
    IndexScratchTooSmall {
        /// Length needed.
        needed: usize,
        /// Length given.
        got: usize,
    },
    /// The output buffer is shorter than `min(N_r, N_c)`, the most matches there can be.
    OutputTooSmall {
        /// Length needed.
        needed: usize,
        /// Length given.
        got: usize,
    },
    /// The scores overflowed f32 (projected descriptors so large that `S` or its log-sum-exp
    /// is not finite).
    ScoreOverflow,
}

impl fmt::Display for MatchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            MatchError::ZeroDim => f.write_str("descriptor width is zero"),
            MatchError::WeightsLength { expected, got } => {
                write!(f, "matching weights: expected {expected} f32, got {got}")
            }
            MatchError::NonFiniteWeight { index } => {
                write!(f, "matching weight {index} is not finite")
            }
            MatchError::InvalidThreshold => f.write_str("match threshold is not finite"),
            MatchError::DescriptorLength { side, len, dim } => {
                write!(
                    f,
                    "{side} descriptors: length {len} is not a multiple of {dim}"
                )
            }
            MatchError::TooManyDescriptors { side } => {
                write!(f, "{side} descriptors: more than u32::MAX")
            }
            MatchError::NonFiniteDescriptor { side, index } => {
                write!(f, "{side} descriptor {index} is not finite")
            }
            MatchError::PackedTooSmall { side, needed, got } => {
                write!(
                    f,
                    "{side} descriptor buffer too small to pack: need {needed} f32, got {got}"
                )
            }
            MatchError::InvalidCorridor => f.write_str(
                "corridors: radius not positive and finite, distance weight negative or not \
                 finite, pair budget 0, or descriptor width above 256",
            ),
            MatchError::ScratchTooSmall { needed, got } => {
                write!(
                    f,
                    "matching scratch too small: need {needed} f32, got {got}"
                )
            }
            MatchError::IndexScratchTooSmall { needed, got } => {
                write!(
                    f,
                    "matching index scratch too small: need {needed} u32, got {got}"
                )
            }
            MatchError::OutputTooSmall { needed, got } => {
                write!(f, "match buffer too small: need {needed}, got {got}")
            }
            MatchError::ScoreOverflow => f.write_str("matching scores overflow f32"),
        }
    }
}

impl core::error::Error for MatchError {}
