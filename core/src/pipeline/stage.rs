//! The stages of a frame, one vocabulary for every caller, and the [`StageProbe`] that a caller
//! hangs its measurements on (the core reads no clock and counts nothing itself).
//!
//! The [`Registrar`](super::Registrar) owns the order: its `*_with` methods call
//! [`StageProbe::enter`] and [`StageProbe::exit`] around each stage they run, and
//! [`StageProbe::on_correspondences`] once between [`Stage::Correspondences`] and
//! [`Stage::Pose`]. A caller never brackets a stage itself.

use crate::Correspondence;

/// The per-frame stages, in the order [`Registrar::register_with`](super::Registrar::register_with)
/// runs them (the CNN runs outside the core; the core calls it as [`Stage::Features`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Stage {
    /// Laser ids, projection, wavelet, both edge sets and the camera crop (paper section 3.1;
    /// [`Registrar::front_end`](super::Registrar::front_end)).
    FrontEnd,
    /// The CNN's dense descriptors through the caller's
    /// [`FeatureNetwork`](super::FeatureNetwork) (section 3.2; the network runs outside the
    /// core, the core calls it here).
    Features,
    /// Beyond the paper, optional: the azimuth window of the map the camera sees
    /// ([`crate::frontend::window`]: the view head's estimate from the reflectance branch's
    /// dense map, or a window the caller knows), then the LiDAR edge pixels selected again inside
    /// it (when the network names a window source).
    Window,
    /// Beyond the paper, when `Config::prior` is on: the camera edge field and the search for
    /// the level camera's azimuth, pitch and roll ([`crate::prior::search`]).
    Azimuth,
    /// Beyond the paper, when `Config::prior` is on: the prior pose `T0`, EPnP + LM on the
    /// pairs the azimuth predicts.
    Prior,
    /// Descriptor sampling at the edge pixels and the matching layer (sections 3.3 and 3.4;
    /// the network's weights).
    Matching,
    /// Matches to 3D-2D correspondences through the index map (section 3.5).
    Correspondences,
    /// LO-RANSAC + LM (section 3.5): hypotheses by EPnP, or in the guided pipeline by LM from
    /// the prior pose (`RansacConfig::hypotheses`).
    Pose,
    /// Beyond the paper, when `Config::prior` is on: the matching pose replaces `T0` only
    /// when the edge score says it is better.
    Select,
}

impl Stage {
    /// Every stage, in order.
    pub const ALL: [Stage; 9] = [
        Stage::FrontEnd,
        Stage::Features,
        Stage::Window,
        Stage::Azimuth,
        Stage::Prior,
        Stage::Matching,
        Stage::Correspondences,
        Stage::Pose,
        Stage::Select,
    ];

    /// Number of stages (`Stage::ALL.len()`), for arrays indexed by [`Stage::index`].
    pub const COUNT: usize = Self::ALL.len();

    /// A short name for tables.
    pub const fn name(self) -> &'static str {
        match self {
            Stage::FrontEnd => "front end",
            Stage::Features => "features",
            Stage::Window => "window",
            Stage::Azimuth => "azimuth",
            Stage::Prior => "prior",
            Stage::Matching => "matching",
            Stage::Correspondences => "correspondences",
            Stage::Pose => "pose",
            Stage::Select => "select",
        }
    }

    /// Its key in JSON reports and budgets (`snake_case`).
    pub const fn key(self) -> &'static str {
        match self {
            Stage::FrontEnd => "front_end",
            Stage::Features => "features",
            Stage::Window => "window",
            Stage::Azimuth => "azimuth",
            Stage::Prior => "prior",
            Stage::Matching => "matching",
            Stage::Correspondences => "correspondences",
            Stage::Pose => "pose",
            Stage::Select => "select",
        }
    }

    /// Position in [`Stage::ALL`].
    pub const fn index(self) -> usize {
        match self {
            Stage::FrontEnd => 0,
            Stage::Features => 1,
            Stage::Window => 2,
            Stage::Azimuth => 3,
            Stage::Prior => 4,
            Stage::Matching => 5,
            Stage::Correspondences => 6,
            Stage::Pose => 7,
            Stage::Select => 8,
        }
    }
}

/// Hooks around each stage, for what the caller measures there (the firmware simulator paints
/// and reads the stack and counts allocations; firmware could toggle a GPIO for a logic
/// analyser; a host reads a clock). Every hook defaults to nothing, and a probe that only
/// measures implements `enter` and `exit`.
pub trait StageProbe {
    /// Called just before `stage` runs.
    fn enter(&mut self, _stage: Stage) {}
    /// Called just after `stage` returned, whether it succeeded or not.
    fn exit(&mut self, _stage: Stage) {}
    /// Called once a frame after [`Stage::Correspondences`] succeeded and before [`Stage::Pose`]
    /// runs, with the 3D-2D correspondences (LiDAR metres, full-resolution pixels) in the order
    /// the pose stage draws from them (best match score first).
    ///
    /// This is the only place where data may be altered between stages: a robustness check
    /// replaces some pixels (the host's `--corrupt`), a diagnostic counts the true ones. The
    /// pose stage then runs on what the hook left; their number cannot change.
    fn on_correspondences(&mut self, _correspondences: &mut [Correspondence]) {}
}

impl<P: StageProbe + ?Sized> StageProbe for &mut P {
    fn enter(&mut self, stage: Stage) {
        (**self).enter(stage);
    }
    fn exit(&mut self, stage: Stage) {
        (**self).exit(stage);
    }
    fn on_correspondences(&mut self, correspondences: &mut [Correspondence]) {
        (**self).on_correspondences(correspondences);
    }
}

/// A probe that does nothing.
#[derive(Debug, Clone, Copy, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct NoProbe;

impl StageProbe for NoProbe {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_is_the_position_in_all_and_keys_are_unique() {
        for (i, s) in Stage::ALL.iter().enumerate() {
            assert_eq!(s.index(), i);
            for t in &Stage::ALL[i + 1..] {
                assert_ne!(s.key(), t.key());
                assert_ne!(s.name(), t.name());
            }
        }
    }
}
