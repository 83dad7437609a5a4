//! The CNN's seat in the frame: the [`FeatureNetwork`] trait through which
//! [`Registrar::register`](super::Registrar::register) asks for the dense descriptors.
//!
//! The core runs every per-frame stage but the CNN (paper section 3.2): the network runs where
//! the deployment has it (tract on the host, an accelerator on an ECU, a callback behind the C
//! ABI), so it reaches the core through this trait, and the core calls it at the one place of
//! its sequence where the network's inputs exist: right after [`Stage::FrontEnd`], as
//! [`Stage::Features`](super::Stage::Features). What the network hands back borrows the
//! network's own storage (`'s`), not the workspace, so the stages after it may write the
//! workspace while they read the features.
//!
//! An implementation returns the two dense descriptor maps, the matching layer's weights
//! (`matching::weights_len(C)` floats: the layer is learned with the network), and optionally
//! where the window stage's window comes from: the view head over the reflectance branch
//! ([`WindowSource::Head`]) or a window the caller knows ([`WindowSource::Known`]); `None`
//! skips the window stage.

use crate::frontend::EdgePixel;

use super::config::Config;
use super::error::RegisterError;
use super::frame::{DenseFeatures, WindowSource};
use super::outcome::FrontEnd;

/// What the network sees: the front end's outputs, borrowed from the workspace for the call.
#[derive(Debug, Clone, Copy)]
pub struct NetworkInputs<'a> {
    /// The configuration the frame runs with (map and crop sizes, descriptor width `C`).
    pub config: &'a Config,
    /// The filtered reflectance map (`H x W`, row-major, 0..255): the LiDAR branch's input.
    pub reflectance_map: &'a [f32],
    /// The index map (`H x W`): point index per pixel, `u32::MAX` where empty.
    pub index_map: &'a [u32],
    /// The camera crop (`Config::crop`, row-major, red channel 0..255): the camera branch's
    /// input.
    pub camera_crop: &'a [f32],
    /// The reflectance edge pixels `O_r` the front end selected (map coordinates).
    pub reflectance_edges: &'a [EdgePixel],
    /// The camera edge pixels `O_c` (crop coordinates).
    pub camera_edges: &'a [EdgePixel],
    /// What the front end did (the crop's place in the image, the intrinsics).
    pub front: &'a FrontEnd,
}

/// What the network gives a frame, borrowed from the network's storage.
#[derive(Debug, Clone, Copy)]
pub struct NetworkOutput<'s> {
    /// The dense descriptor maps `D_r` (over the `H x W` map) and `D_c` (over the crop).
    pub features: DenseFeatures<'s>,
    /// The matching layer's learned weights (`matching::weights_len(C)` floats).
    pub weights: &'s [f32],
    /// Where the window stage's window comes from; `None`: no window stage, the LiDAR edge
    /// pixels of the whole map go to matching.
    pub window: Option<WindowSource<'s>>,
}

/// A source of dense descriptors for one frame: the CNN or a stand-in for it (recorded features
/// in the firmware image, ground-truth position codes on the host, a C callback).
pub trait FeatureNetwork {
    /// Runs on one frame's `inputs`. A network that cannot run returns
    /// [`RegisterError::Network`] (or [`RegisterError::FeatureShape`] for outputs of the wrong
    /// size); the frame then fails at [`Stage::Features`](super::Stage::Features).
    fn run<'s>(
        &'s mut self,
        inputs: &NetworkInputs<'_>,
    ) -> Result<NetworkOutput<'s>, RegisterError>;
}

/// Features computed before the frame (for example by an accelerator from the previous call's
/// CNN inputs, or recorded): handed back as they are, on every call.
#[derive(Debug, Clone, Copy)]
pub struct KnownFeatures<'a>(pub NetworkOutput<'a>);

impl FeatureNetwork for KnownFeatures<'_> {
    fn run<'s>(
        &'s mut self,
        _inputs: &NetworkInputs<'_>,
    ) -> Result<NetworkOutput<'s>, RegisterError> {
        Ok(self.0)
    }
}
