//! [`EepnetStatus`]: every way a C call can end, one code per leaf of the core's error enums
//! ([`RegisterError`], [`FrontendError`], [`MatchError`], [`PoseError`]) plus the codes of the
//! boundary itself (null and misaligned pointers, an uninitialised workspace, a caught panic).
//!
//! The mapping is an exhaustive `match` without a wildcard arm, so a variant added to a core
//! enum does not compile here until it has its own code. Payloads of the core errors (`needed`,
//! `got`, an index, a side) travel in [`crate::EepnetResult::detail`].

use core::ffi::{c_char, CStr};

use eepnet_core::frontend::FrontendError;
use eepnet_core::matching::{MatchError, Side};
use eepnet_core::pipeline::RegisterError;
use eepnet_core::PoseError;

/// The result of every `eepnet_*` call that can fail. `EEPNET_STATUS_OK` is 0; the boundary's
/// own codes are 1 to 19; `RegisterError` 20 to 39; `FrontendError` 40 to 59; `MatchError` 60
/// to 79; `PoseError` 80 to 99. `detail[0..3]` of the result holds the error's numbers where it
/// has any (named per code below).
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EepnetStatus {
    /// Success.
    Ok = 0,
    /// A required pointer argument is NULL.
    NullPointer = 1,
    /// A pointer is not aligned for its type (the workspace needs `eepnet_workspace_align()`);
    /// detail: address, alignment needed.
    Misaligned = 2,
    /// The workspace memory is shorter than `eepnet_workspace_size()`; detail: bytes needed,
    /// bytes given.
    WorkspaceMemoryTooSmall = 3,
    /// The workspace pointer does not point at memory set up by `eepnet_workspace_init`.
    NotAWorkspace = 4,
    /// Another call is using this workspace right now (one workspace per thread).
    WorkspaceBusy = 5,
    /// A length times its element size overflows the address space; detail: the length.
    LengthOverflow = 6,
    /// The image row stride is not `3 * width` bytes (padded rows are not supported yet);
    /// detail: stride given, stride needed.
    ImageStride = 7,
    /// The library panicked (a bug); the call was abandoned and the workspace may be reused.
    Panic = 8,
    /// The features' azimuth window does not fit the map: its first column is not a column of
    /// the map, or it is wider than the map; detail: start, width, map width.
    WindowOutOfMap = 9,
    /// `RegisterError::WorkspaceTooSmall`: more points than the configuration holds; detail:
    /// needed, available.
    WorkspaceTooSmall = 20,
    /// `RegisterError::InvalidConfig`: a setting of the pipeline configuration is out of range;
    /// detail: the `ConfigField` code (`ConfigField::code` in `eepnet-core`: 1 max_points .. 12
    /// match_threshold, 13 .. 29 and 36 a prior setting, 30 .. 35 a RANSAC setting).
    InvalidConfig = 21,
    /// `RegisterError::NoReflectanceEdges`: the reflectance map has no edge pixels.
    NoReflectanceEdges = 22,
    /// `RegisterError::NoCameraEdges`: the camera crop has no edge pixels.
    NoCameraEdges = 23,
    /// `RegisterError::FeatureShape`: a feature map's channel count is not the descriptor width.
    FeatureShape = 24,
    /// `RegisterError::Network`: the network callback returned non-zero, or is NULL.
    NetworkFailed = 25,
    /// `RegisterError::PosedSweepLength`: the posed sweep's point count is not the sweep's;
    /// detail: points, posed points.
    PosedSweepLength = 26,
    /// `RegisterError::WorkspaceMismatch`: the workspace was made for another configuration.
    WorkspaceMismatch = 27,
    /// `RegisterError::NoPrior`: the rig prior found no pose (too few LiDAR edge points at
    /// reach of the azimuth search) and the image runs no dense matching without one: the
    /// frame's data gave no pose.
    NoPrior = 28,
    /// `FrontendError::EmptyInput`: no points, or no pixels.
    FrontendEmptyInput = 40,
    /// `FrontendError::BufferTooSmall`: an input (image, feature map) is shorter than its dims
    /// imply; detail: elements needed, given.
    FrontendBufferTooSmall = 41,
    /// `FrontendError::NonFinite`: a point is NaN or infinite; detail: point index.
    FrontendNonFinite = 42,
    /// `FrontendError::TooManyRings`: the sweep is not stored ring by ring; detail: rings
    /// found, sensor rings.
    FrontendTooManyRings = 43,
    /// `FrontendError::TooFewRings`: point order gives under half the rings; detail: found, max.
    FrontendTooFewRings = 44,
    /// `FrontendError::RingOrder`: row elevations are not monotone; detail: row.
    FrontendRingOrder = 45,
    /// `FrontendError::RingOutOfRange`: a laser id is not below the ring count; detail: point
    /// index, ring.
    FrontendRingOutOfRange = 46,
    /// `FrontendError::InvalidConfig`: a size is out of range (zero feature dims or stride, ...).
    FrontendInvalidConfig = 47,
    /// `FrontendError::ShapeMismatch`: two views that must have one shape do not.
    FrontendShapeMismatch = 48,
    /// `FrontendError::ImageTooSmall`: the image is smaller than the crop after x0.5; detail:
    /// width, height.
    FrontendImageTooSmall = 49,
    /// `FrontendError::PixelOutOfBounds`: a pixel lies outside its image; detail: index.
    FrontendPixelOutOfBounds = 50,
    /// `FrontendError::NothingInView`: no point lies in the camera view.
    FrontendNothingInView = 51,
    /// `MatchError::ZeroDim`: descriptor width zero.
    MatchZeroDim = 60,
    /// `MatchError::WeightsLength`: the weights are not `eepnet_config().weights_len` floats; detail:
    /// expected, given.
    MatchWeightsLength = 61,
    /// `MatchError::NonFiniteWeight`: a weight is NaN or infinite; detail: offset.
    MatchNonFiniteWeight = 62,
    /// `MatchError::InvalidThreshold`: the match threshold is not finite.
    MatchInvalidThreshold = 63,
    /// `MatchError::DescriptorLength`: descriptors not a multiple of C; detail: side (0
    /// reflectance, 1 camera), length, C.
    MatchDescriptorLength = 64,
    /// `MatchError::TooManyDescriptors`: more than `UINT32_MAX` on a side; detail: side.
    MatchTooManyDescriptors = 65,
    /// `MatchError::NonFiniteDescriptor`: a sampled descriptor is NaN or infinite (a feature
    /// map holds NaN or infinity); detail: side, descriptor index.
    MatchNonFiniteDescriptor = 66,
    /// `MatchError::ScratchTooSmall`: matching scratch too short; detail: needed, given.
    MatchScratchTooSmall = 67,
    /// `MatchError::IndexScratchTooSmall`: matching index scratch too short; detail: needed,
    /// given.
    MatchIndexScratchTooSmall = 68,
    /// `MatchError::OutputTooSmall`: match buffer too short; detail: needed, given.
    MatchOutputTooSmall = 69,
    /// `MatchError::ScoreOverflow`: the matching scores overflow f32 (features far too large).
    MatchScoreOverflow = 70,
    /// `MatchError::PackedTooSmall`: a descriptor buffer is too short to pack the matcher's
    /// projections in place; detail: side, needed, given.
    MatchPackedTooSmall = 71,
    /// `MatchError::InvalidCorridor`: guided matching's corridor radius or distance weight is
    /// out of range.
    MatchInvalidCorridor = 72,
    /// `PoseError::TooFewPoints`: fewer correspondences than the estimator needs; detail:
    /// needed, given.
    PoseTooFewPoints = 80,
    /// `PoseError::Degenerate`: the correspondences do not determine a pose.
    PoseDegenerate = 81,
    /// `PoseError::NoConsensus`: RANSAC found no hypothesis with enough inliers.
    PoseNoConsensus = 82,
    /// `PoseError::BufferTooSmall`: the inlier mask is too short; detail: needed, given.
    PoseBufferTooSmall = 83,
    /// `PoseError::NonFinite`: an intrinsic or a correspondence is NaN or infinite.
    PoseNonFinite = 84,
    /// `PoseError::InvalidConfig`: a RANSAC parameter is out of range.
    PoseInvalidConfig = 85,
}

/// Every status, in code order (for `eepnet_status_str` and the tests).
pub const ALL: [EepnetStatus; 50] = {
    use EepnetStatus::*;
    [
        Ok,
        NullPointer,
        Misaligned,
        WorkspaceMemoryTooSmall,
        NotAWorkspace,
        WorkspaceBusy,
        LengthOverflow,
        ImageStride,
        Panic,
        WindowOutOfMap,
        WorkspaceTooSmall,
        InvalidConfig,
        NoReflectanceEdges,
        NoCameraEdges,
        FeatureShape,
        NetworkFailed,
        PosedSweepLength,
        WorkspaceMismatch,
        NoPrior,
        FrontendEmptyInput,
        FrontendBufferTooSmall,
        FrontendNonFinite,
        FrontendTooManyRings,
        FrontendTooFewRings,
        FrontendRingOrder,
        FrontendRingOutOfRange,
        FrontendInvalidConfig,
        FrontendShapeMismatch,
        FrontendImageTooSmall,
        FrontendPixelOutOfBounds,
        FrontendNothingInView,
        MatchZeroDim,
        MatchWeightsLength,
        MatchNonFiniteWeight,
        MatchInvalidThreshold,
        MatchDescriptorLength,
        MatchTooManyDescriptors,
        MatchNonFiniteDescriptor,
        MatchScratchTooSmall,
        MatchIndexScratchTooSmall,
        MatchOutputTooSmall,
        MatchScoreOverflow,
        MatchPackedTooSmall,
        MatchInvalidCorridor,
        PoseTooFewPoints,
        PoseDegenerate,
        PoseNoConsensus,
        PoseBufferTooSmall,
        PoseNonFinite,
        PoseInvalidConfig,
    ]
};

impl EepnetStatus {
    /// The status with code `code`, if there is one.
    pub fn from_code(code: i32) -> Option<Self> {
        ALL.iter().copied().find(|s| *s as i32 == code)
    }

    /// The header's name of the status (`EEPNET_STATUS_...`), and a one-line meaning.
    pub fn message(self) -> &'static CStr {
        use EepnetStatus::*;
        match self {
            Ok => c"EEPNET_STATUS_OK: success",
            NullPointer => c"EEPNET_STATUS_NULL_POINTER: a required pointer is NULL",
            Misaligned => c"EEPNET_STATUS_MISALIGNED: a pointer is not aligned for its type",
            WorkspaceMemoryTooSmall => {
                c"EEPNET_STATUS_WORKSPACE_MEMORY_TOO_SMALL: workspace memory shorter than eepnet_workspace_size()"
            }
            NotAWorkspace => {
                c"EEPNET_STATUS_NOT_A_WORKSPACE: memory not set up by eepnet_workspace_init"
            }
            WorkspaceBusy => {
                c"EEPNET_STATUS_WORKSPACE_BUSY: another call is using this workspace"
            }
            LengthOverflow => {
                c"EEPNET_STATUS_LENGTH_OVERFLOW: a length overflows the address space"
            }
            ImageStride => c"EEPNET_STATUS_IMAGE_STRIDE: image stride is not 3 * width bytes",
            Panic => c"EEPNET_STATUS_PANIC: internal panic caught at the C boundary (a bug)",
            WindowOutOfMap => {
                c"EEPNET_STATUS_WINDOW_OUT_OF_MAP: the azimuth window does not fit the map"
            }
            WorkspaceTooSmall => {
                c"EEPNET_STATUS_WORKSPACE_TOO_SMALL: more points than the configuration holds"
            }
            InvalidConfig => c"EEPNET_STATUS_INVALID_CONFIG: invalid pipeline configuration",
            NoReflectanceEdges => {
                c"EEPNET_STATUS_NO_REFLECTANCE_EDGES: no edge pixels in the reflectance map"
            }
            NoCameraEdges => c"EEPNET_STATUS_NO_CAMERA_EDGES: no edge pixels in the camera image",
            FeatureShape => {
                c"EEPNET_STATUS_FEATURE_SHAPE: feature channels do not match the descriptor width"
            }
            NetworkFailed => {
                c"EEPNET_STATUS_NETWORK_FAILED: the network callback failed or is NULL"
            }
            PosedSweepLength => {
                c"EEPNET_STATUS_POSED_SWEEP_LENGTH: the posed sweep has another point count"
            }
            WorkspaceMismatch => {
                c"EEPNET_STATUS_WORKSPACE_MISMATCH: the workspace was made for another configuration"
            }
            NoPrior => {
                c"EEPNET_STATUS_NO_PRIOR: the rig prior found no pose (too few LiDAR edges in reach, or pairs)"
            }
            FrontendEmptyInput => c"EEPNET_STATUS_FRONTEND_EMPTY_INPUT: empty input",
            FrontendBufferTooSmall => {
                c"EEPNET_STATUS_FRONTEND_BUFFER_TOO_SMALL: an input is shorter than its dims imply"
            }
            FrontendNonFinite => c"EEPNET_STATUS_FRONTEND_NON_FINITE: a point is not finite",
            FrontendTooManyRings => {
                c"EEPNET_STATUS_FRONTEND_TOO_MANY_RINGS: sweep not ring-ordered (too many rings)"
            }
            FrontendTooFewRings => {
                c"EEPNET_STATUS_FRONTEND_TOO_FEW_RINGS: sweep not ring-ordered (too few rings)"
            }
            FrontendRingOrder => {
                c"EEPNET_STATUS_FRONTEND_RING_ORDER: row elevations are not monotone"
            }
            FrontendRingOutOfRange => {
                c"EEPNET_STATUS_FRONTEND_RING_OUT_OF_RANGE: a laser id is not below the ring count"
            }
            FrontendInvalidConfig => {
                c"EEPNET_STATUS_FRONTEND_INVALID_CONFIG: a front-end size is out of range"
            }
            FrontendShapeMismatch => {
                c"EEPNET_STATUS_FRONTEND_SHAPE_MISMATCH: image shapes do not match"
            }
            FrontendImageTooSmall => {
                c"EEPNET_STATUS_FRONTEND_IMAGE_TOO_SMALL: camera image smaller than the crop"
            }
            FrontendPixelOutOfBounds => {
                c"EEPNET_STATUS_FRONTEND_PIXEL_OUT_OF_BOUNDS: a pixel lies outside its image"
            }
            FrontendNothingInView => {
                c"EEPNET_STATUS_FRONTEND_NOTHING_IN_VIEW: no point lies in the camera view"
            }
            MatchZeroDim => c"EEPNET_STATUS_MATCH_ZERO_DIM: descriptor width is zero",
            MatchWeightsLength => {
                c"EEPNET_STATUS_MATCH_WEIGHTS_LENGTH: weights are not eepnet_config().weights_len floats"
            }
            MatchNonFiniteWeight => {
                c"EEPNET_STATUS_MATCH_NON_FINITE_WEIGHT: a matching weight is not finite"
            }
            MatchInvalidThreshold => {
                c"EEPNET_STATUS_MATCH_INVALID_THRESHOLD: match threshold is not finite"
            }
            MatchDescriptorLength => {
                c"EEPNET_STATUS_MATCH_DESCRIPTOR_LENGTH: descriptors are not a multiple of C"
            }
            MatchTooManyDescriptors => {
                c"EEPNET_STATUS_MATCH_TOO_MANY_DESCRIPTORS: more descriptors than UINT32_MAX"
            }
            MatchNonFiniteDescriptor => {
                c"EEPNET_STATUS_MATCH_NON_FINITE_DESCRIPTOR: a descriptor is not finite"
            }
            MatchScratchTooSmall => {
                c"EEPNET_STATUS_MATCH_SCRATCH_TOO_SMALL: matching scratch too small"
            }
            MatchIndexScratchTooSmall => {
                c"EEPNET_STATUS_MATCH_INDEX_SCRATCH_TOO_SMALL: matching index scratch too small"
            }
            MatchOutputTooSmall => {
                c"EEPNET_STATUS_MATCH_OUTPUT_TOO_SMALL: match buffer too small"
            }
            MatchScoreOverflow => {
                c"EEPNET_STATUS_MATCH_SCORE_OVERFLOW: matching scores overflow f32"
            }
            MatchPackedTooSmall => {
                c"EEPNET_STATUS_MATCH_PACKED_TOO_SMALL: descriptor buffer too small to pack"
            }
            MatchInvalidCorridor => {
                c"EEPNET_STATUS_MATCH_INVALID_CORRIDOR: corridor radius or weight out of range"
            }
            PoseTooFewPoints => {
                c"EEPNET_STATUS_POSE_TOO_FEW_POINTS: too few correspondences for a pose"
            }
            PoseDegenerate => c"EEPNET_STATUS_POSE_DEGENERATE: degenerate point configuration",
            PoseNoConsensus => c"EEPNET_STATUS_POSE_NO_CONSENSUS: RANSAC found no consensus",
            PoseBufferTooSmall => {
                c"EEPNET_STATUS_POSE_BUFFER_TOO_SMALL: inlier buffer too small"
            }
            PoseNonFinite => {
                c"EEPNET_STATUS_POSE_NON_FINITE: non-finite intrinsics or correspondences"
            }
            PoseInvalidConfig => {
                c"EEPNET_STATUS_POSE_INVALID_CONFIG: RANSAC parameter out of range"
            }
        }
    }

    /// The static, NUL-terminated message as a C pointer.
    pub fn as_c_str(self) -> *const c_char {
        self.message().as_ptr()
    }
}

/// A status and up to three numbers that explain it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Failure {
    /// The code.
    pub status: EepnetStatus,
    /// The error's payload (zeros where it has none).
    pub detail: [u64; 3],
}

impl Failure {
    /// A code without numbers.
    pub const fn new(status: EepnetStatus) -> Self {
        Self {
            status,
            detail: [0; 3],
        }
    }

    /// A code with numbers.
    pub fn with(status: EepnetStatus, detail: [usize; 3]) -> Self {
        Self {
            status,
            detail: detail.map(|d| d as u64),
        }
    }
}

fn side(s: Side) -> usize {
    match s {
        Side::Reflectance => 0,
        Side::Camera => 1,
    }
}

impl From<FrontendError> for Failure {
    fn from(e: FrontendError) -> Self {
        use EepnetStatus as S;
        match e {
            FrontendError::EmptyInput => Failure::new(S::FrontendEmptyInput),
            FrontendError::BufferTooSmall { needed, got } => {
                Failure::with(S::FrontendBufferTooSmall, [needed, got, 0])
            }
            FrontendError::NonFinite { index } => {
                Failure::with(S::FrontendNonFinite, [index, 0, 0])
            }
            FrontendError::TooManyRings { found, max } => {
                Failure::with(S::FrontendTooManyRings, [found, max, 0])
            }
            FrontendError::TooFewRings { found, max } => {
                Failure::with(S::FrontendTooFewRings, [found, max, 0])
            }
            FrontendError::RingOrder { row } => Failure::with(S::FrontendRingOrder, [row, 0, 0]),
            FrontendError::RingOutOfRange { index, ring } => {
                Failure::with(S::FrontendRingOutOfRange, [index, ring, 0])
            }
            FrontendError::InvalidConfig => Failure::new(S::FrontendInvalidConfig),
            FrontendError::ShapeMismatch => Failure::new(S::FrontendShapeMismatch),
            FrontendError::ImageTooSmall { width, height } => {
                Failure::with(S::FrontendImageTooSmall, [width, height, 0])
            }
            FrontendError::PixelOutOfBounds { index } => {
                Failure::with(S::FrontendPixelOutOfBounds, [index, 0, 0])
            }
            FrontendError::NothingInView => Failure::new(S::FrontendNothingInView),
        }
    }
}

impl From<MatchError> for Failure {
    fn from(e: MatchError) -> Self {
        use EepnetStatus as S;
        match e {
            MatchError::ZeroDim => Failure::new(S::MatchZeroDim),
            MatchError::WeightsLength { expected, got } => {
                Failure::with(S::MatchWeightsLength, [expected, got, 0])
            }
            MatchError::NonFiniteWeight { index } => {
                Failure::with(S::MatchNonFiniteWeight, [index, 0, 0])
            }
            MatchError::InvalidThreshold => Failure::new(S::MatchInvalidThreshold),
            MatchError::DescriptorLength { side: s, len, dim } => {
                Failure::with(S::MatchDescriptorLength, [side(s), len, dim])
            }
            MatchError::TooManyDescriptors { side: s } => {
                Failure::with(S::MatchTooManyDescriptors, [side(s), 0, 0])
            }
            MatchError::NonFiniteDescriptor { side: s, index } => {
                Failure::with(S::MatchNonFiniteDescriptor, [side(s), index, 0])
            }
            MatchError::ScratchTooSmall { needed, got } => {
                Failure::with(S::MatchScratchTooSmall, [needed, got, 0])
            }
            MatchError::IndexScratchTooSmall { needed, got } => {
                Failure::with(S::MatchIndexScratchTooSmall, [needed, got, 0])
            }
            MatchError::OutputTooSmall { needed, got } => {
                Failure::with(S::MatchOutputTooSmall, [needed, got, 0])
            }
            MatchError::ScoreOverflow => Failure::new(S::MatchScoreOverflow),
            MatchError::PackedTooSmall {
                side: s,
                needed,
                got,
            } => Failure::with(S::MatchPackedTooSmall, [side(s), needed, got]),
            MatchError::InvalidCorridor => Failure::new(S::MatchInvalidCorridor),
        }
    }
}

impl From<PoseError> for Failure {
    fn from(e: PoseError) -> Self {
        use EepnetStatus as S;
        match e {
            PoseError::TooFewPoints { needed, got } => {
                Failure::with(S::PoseTooFewPoints, [needed, got, 0])
            }
            PoseError::Degenerate => Failure::new(S::PoseDegenerate),
            PoseError::NoConsensus => Failure::new(S::PoseNoConsensus),
            PoseError::BufferTooSmall { needed, got } => {
                Failure::with(S::PoseBufferTooSmall, [needed, got, 0])
            }
            PoseError::NonFinite => Failure::new(S::PoseNonFinite),
            PoseError::InvalidConfig => Failure::new(S::PoseInvalidConfig),
        }
    }
}

impl From<RegisterError> for Failure {
    fn from(e: RegisterError) -> Self {
        use EepnetStatus as S;
        match e {
            RegisterError::WorkspaceTooSmall { needed, got } => {
                Failure::with(S::WorkspaceTooSmall, [needed, got, 0])
            }
            RegisterError::InvalidConfig(field) => {
                Failure::with(S::InvalidConfig, [field.code() as usize, 0, 0])
            }
            RegisterError::WorkspaceMismatch => Failure::new(S::WorkspaceMismatch),
            RegisterError::Frontend(f) => f.into(),
            RegisterError::Matching(m) => m.into(),
            RegisterError::Pose(p) => p.into(),
            RegisterError::NoReflectanceEdges => Failure::new(S::NoReflectanceEdges),
            RegisterError::NoCameraEdges => Failure::new(S::NoCameraEdges),
            RegisterError::FeatureShape => Failure::new(S::FeatureShape),
            RegisterError::Network => Failure::new(S::NetworkFailed),
            RegisterError::PosedSweepLength { points, posed } => {
                Failure::with(S::PosedSweepLength, [points, posed, 0])
            }
            RegisterError::NoPrior => Failure::new(S::NoPrior),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One value of every leaf of the core's error enums.
    fn every_core_error() -> [RegisterError; 40] {
        use FrontendError as F;
        use MatchError as M;
        use PoseError as P;
        use RegisterError as R;
        let s = Side::Camera;
        [
            R::WorkspaceTooSmall { needed: 1, got: 2 },
            R::InvalidConfig(eepnet_core::pipeline::ConfigField::WindowWidth),
            R::WorkspaceMismatch,
            R::NoReflectanceEdges,
            R::NoCameraEdges,
            R::FeatureShape,
            R::Network,
            R::PosedSweepLength {
                points: 1,
                posed: 2,
            },
            R::NoPrior,
            R::Frontend(F::EmptyInput),
            R::Frontend(F::BufferTooSmall { needed: 1, got: 2 }),
            R::Frontend(F::NonFinite { index: 1 }),
            R::Frontend(F::TooManyRings { found: 1, max: 2 }),
            R::Frontend(F::TooFewRings { found: 1, max: 2 }),
            R::Frontend(F::RingOrder { row: 1 }),
            R::Frontend(F::RingOutOfRange { index: 1, ring: 2 }),
            R::Frontend(F::InvalidConfig),
            R::Frontend(F::ShapeMismatch),
            R::Frontend(F::ImageTooSmall {
                width: 1,
                height: 2,
            }),
            R::Frontend(F::PixelOutOfBounds { index: 1 }),
            R::Frontend(F::NothingInView),
            R::Matching(M::ZeroDim),
            R::Matching(M::WeightsLength {
                expected: 1,
                got: 2,
            }),
            R::Matching(M::NonFiniteWeight { index: 1 }),
            R::Matching(M::InvalidThreshold),
            R::Matching(M::DescriptorLength {
                side: s,
                len: 1,
                dim: 2,
            }),
            R::Matching(M::TooManyDescriptors { side: s }),
            R::Matching(M::NonFiniteDescriptor { side: s, index: 1 }),
            R::Matching(M::ScratchTooSmall { needed: 1, got: 2 }),
            R::Matching(M::IndexScratchTooSmall { needed: 1, got: 2 }),
            R::Matching(M::OutputTooSmall { needed: 1, got: 2 }),
            R::Matching(M::ScoreOverflow),
            R::Matching(M::PackedTooSmall {
                side: s,
                needed: 1,
                got: 2,
            }),
            R::Matching(M::InvalidCorridor),
            R::Pose(P::TooFewPoints { needed: 1, got: 2 }),
            R::Pose(P::Degenerate),
            R::Pose(P::NoConsensus),
            R::Pose(P::BufferTooSmall { needed: 1, got: 2 }),
            R::Pose(P::NonFinite),
            R::Pose(P::InvalidConfig),
        ]
    }

    #[test]
    fn core_errors_map_one_to_one() {
        extern crate std;
        use std::collections::BTreeSet;
        let errors = every_core_error();
        let codes: BTreeSet<i32> = errors
            .iter()
            .map(|e| Failure::from(*e).status as i32)
            .collect();
        assert_eq!(codes.len(), errors.len(), "two core errors share a code");
        // Every code of 20 and above is some core error; the rest are the boundary's own.
        let core_codes: BTreeSet<i32> =
            ALL.iter().map(|s| *s as i32).filter(|c| *c >= 20).collect();
        assert_eq!(codes, core_codes);
        // Payloads survive.
        let f = Failure::from(RegisterError::Matching(MatchError::DescriptorLength {
            side: Side::Camera,
            len: 7,
            dim: 64,
        }));
        assert_eq!(f.detail, [1, 7, 64]);
    }

    #[test]
    fn codes_are_distinct_and_named() {
        extern crate std;
        use std::collections::BTreeSet;
        let codes: BTreeSet<i32> = ALL.iter().map(|s| *s as i32).collect();
        assert_eq!(codes.len(), ALL.len());
        let msgs: BTreeSet<&str> = ALL.iter().map(|s| s.message().to_str().unwrap()).collect();
        assert_eq!(msgs.len(), ALL.len());
        for s in ALL {
            assert_eq!(EepnetStatus::from_code(s as i32), Some(s));
            assert!(s.message().to_str().unwrap().starts_with("EEPNET_STATUS_"));
        }
        assert_eq!(EepnetStatus::from_code(10), None);
        assert_eq!(EepnetStatus::from_code(-1), None);
    }
}
