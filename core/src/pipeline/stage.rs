//! The stages of a frame, one vocabulary for every caller, and the [`StageProbe`] that a caller
//! hangs its measurements on (the core reads no clock and counts nothing itself).

/// The per-frame stages that run on the CPU, in order (the CNN, between the front end and
/// matching, runs outside the core).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Stage {
    /// Laser ids, projection, wavelet, both edge sets and the camera crop
    /// ([`Registrar::front_end`](super::Registrar::front_end)).
    FrontEnd,
    /// Descriptor sampling at the edge pixels and the matching layer
    /// ([`Registrar::match_features`](super::Registrar::match_features)).
    Matching,
    /// Matches to 3D-2D correspondences through the index map
    /// ([`Registrar::correspondences`](super::Registrar::correspondences)).
    Correspondences,
    /// EPnP + LO-RANSAC + LM ([`Registrar::estimate_pose`](super::Registrar::estimate_pose)).
    Pose,
}

impl Stage {
    /// Every stage, in order.
    pub const ALL: [Stage; 4] = [
        Stage::FrontEnd,
        Stage::Matching,
        Stage::Correspondences,
        Stage::Pose,
    ];

    /// A short name for tables.
    pub const fn name(self) -> &'static str {
        match self {
            Stage::FrontEnd => "front end",
            Stage::Matching => "matching",
            Stage::Correspondences => "correspondences",
            Stage::Pose => "pose",
        }
    }

    /// Its key in JSON reports and budgets (`snake_case`).
    pub const fn key(self) -> &'static str {
        match self {
            Stage::FrontEnd => "front_end",
            Stage::Matching => "matching",
            Stage::Correspondences => "correspondences",
            Stage::Pose => "pose",
        }
    }

    /// Position in [`Stage::ALL`].
    pub const fn index(self) -> usize {
        match self {
            Stage::FrontEnd => 0,
            Stage::Matching => 1,
            Stage::Correspondences => 2,
            Stage::Pose => 3,
        }
    }
}

/// Hooks around each stage, for what the caller measures there (the firmware simulator paints
/// and reads the stack and counts allocations; firmware could toggle a GPIO for a logic
/// analyser; a host could read a clock). Both default to nothing.
pub trait StageProbe {
    /// Called just before `stage` runs.
    fn enter(&mut self, _stage: Stage) {}
    /// Called just after `stage` returned.
    fn exit(&mut self, _stage: Stage) {}
}

/// A probe that does nothing.
#[derive(Debug, Clone, Copy, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct NoProbe;

impl StageProbe for NoProbe {}
