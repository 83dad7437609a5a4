//! One frame's inputs: the [`Sweep`], the [`CameraFrame`], both as a [`Frame`], and what the
//! CNN hands the pipeline ([`DenseFeatures`], [`WindowSource`]).

use crate::frontend::{AzimuthWindow, DenseDescriptors, ViewHead};
use crate::Intrinsics;

/// A LiDAR sweep: `[x, y, z, reflectance]` per point (metres, reflectance 0..1), and the
/// driver's ring per point when the format has one.
#[derive(Debug, Clone, Copy)]
pub struct Sweep<'a> {
    /// The points.
    pub points: &'a [[f32; 4]],
    /// Ring (laser id) per point, if known.
    pub rings: Option<&'a [u16]>,
}

/// A camera image: interleaved RGB8, row-major, with its pinhole intrinsics (pixels).
#[derive(Debug, Clone, Copy)]
pub struct CameraFrame<'a> {
    /// `width x height x 3` bytes.
    pub rgb: &'a [u8],
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Intrinsics of the full-resolution image.
    pub intrinsics: Intrinsics,
}

/// The CNN's two dense descriptor maps (channel-major, stride 4 for the network; any stride
/// works, the oracle uses 1).
#[derive(Debug, Clone, Copy)]
pub struct DenseFeatures<'a> {
    /// Reflectance-branch map over the `H x W` reflectance map.
    pub reflectance: DenseDescriptors<'a>,
    /// Camera-branch map over the 160 x 512 crop.
    pub camera: DenseDescriptors<'a>,
}

/// Where the window stage's window comes from.
#[derive(Debug, Clone, Copy)]
pub enum WindowSource<'a> {
    /// The view head's estimate ([`crate::frontend::window`]) over the reflectance branch's
    /// dense map, at the LiDAR edge pixels the front end selected (the whole map); its confidence
    /// is the head's.
    Head {
        /// The reflectance branch's dense map (`C` channels).
        reflectance: DenseDescriptors<'a>,
        /// The view head (`C` weights and a bias).
        head: ViewHead<'a>,
    },
    /// A window the caller knows (for example the true one, from the ground truth: a ceiling
    /// for the learned one), with confidence 1.
    Known(AzimuthWindow),
}

/// One frame's inputs.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// The sweep the front end projects (the reflectance map shows it).
    pub sweep: Sweep<'a>,
    /// The same points, in the same order, as the pose should see them: the sweep itself for a
    /// frame as recorded; under the paper's protocol the rotated *and translated* copy (the
    /// index map carries the translation to the pose). `sweep.points.len()` of them.
    pub posed: &'a [[f32; 4]],
    /// The camera image.
    pub camera: CameraFrame<'a>,
}

impl<'a> Frame<'a> {
    /// A frame as recorded: the pose sees the sweep the front end projects.
    pub fn recorded(sweep: Sweep<'a>, camera: CameraFrame<'a>) -> Self {
        Self {
            sweep,
            posed: sweep.points,
            camera,
        }
    }
}
