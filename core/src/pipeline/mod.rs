//! The whole-frame pipeline in one preallocated [`Workspace`] (paper sections 3.1 to 3.5).
//!
//! - [`config`]: the [`Config`] that decides every size, and the `const fn`s that give them.
//! - [`buffers`]: the one table of the workspace's buffers (name, element type, length) and the
//!   lists generated from it ([`WorkspaceBuffers`], [`WorkspaceParts`], the C API's arena).
//! - [`workspace`]: the buffers, borrowed from the caller ([`Workspace`], [`WorkspaceParts`]) or
//!   owned with capacities in the type ([`WorkspaceStorage`], for `static`s).
//! - [`frame`]: one frame's inputs ([`Frame`]: sweep, camera image) and what the CNN hands over.
//! - [`outcome`]: what the stages report ([`Registration`], [`FrontEnd`], [`PriorOutcome`]).
//! - [`correspondences`]: 2D-2D matches to 3D-2D correspondences through the index map.
//! - [`registrar`]: the [`Registrar`] that runs a frame and owns the order of its stages
//!   ([`Registrar::register`]: front end, features, window, matching, correspondences, pose),
//!   with a `*_with` variant that calls a [`StageProbe`] around each.
//! - [`network`]: the [`FeatureNetwork`] trait through which the CNN reaches the sequence.
//! - [`stage`]: the [`Stage`]s of a frame (the one stage vocabulary) and the [`StageProbe`]
//!   hooks around them.
//! - [`error`]: [`RegisterError`], by stage.
//!
//! Memory is O(N_r + N_c) beyond the maps: the matching layer never stores the score matrix.

pub mod buffers;
pub mod config;
pub mod correspondences;
pub mod error;
pub mod frame;
pub mod network;
pub mod outcome;
pub mod registrar;
pub mod stage;
pub mod workspace;

pub use buffers::{WorkspaceBuffers, WorkspaceLengths, WorkspaceParts, BUFFERS};
pub use config::Config;
pub use correspondences::{build_correspondences, MatchSources};
pub use error::{ConfigField, RegisterError};
pub use frame::{CameraFrame, DenseFeatures, Frame, Sweep, WindowSource};
pub use network::{FeatureNetwork, KnownFeatures, NetworkInputs, NetworkOutput};
pub use outcome::{
    Chosen, FrontEnd, Hypotheses, Hypothesis, PoseSource, PriorOutcome, Registration, WindowOutcome,
};
pub use registrar::Registrar;
pub use stage::{NoProbe, Stage, StageProbe};
pub use workspace::{Workspace, WorkspaceStorage};
