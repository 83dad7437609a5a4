//! # eepnet-firmware-sim
//!
//! The EEPNet-rs core run the way an ECU image runs it, so that three questions have measured
//! answers: how much memory, how long in the worst case, and can it fail at run time.
//!
//! This library is the image's per-frame part and is `#![no_std]` with no allocator:
//!
//! - [`CONFIG`], [`Storage`] and [`InputStorage`]: every buffer is a fixed-size type whose size is
//!   a `const fn` of the production [`Config`] (the host's default geometry-first pipeline on
//!   the paper's KITTI sizes), so the image declares them as `static`s. A compile-time assertion holds the workspace to
//!   [`WORKSPACE_BUDGET_BYTES`] (4 MiB).
//! - [`frame`]: one frame ([`frame::process_frame`]) through the core's stage sequence, which
//!   calls a [`eepnet_core::pipeline::StageProbe`] around each stage (the harness measures each
//!   stage's stack with one); each stage's body is an `#[inline(never)]` core method with a
//!   stable name, so that an instruction counter (`valgrind --tool=callgrind`) can attribute
//!   cost to it ([`frame::stage_function`]).
//! - [`hal`]: the frame loop, written against embedded-hal 1.0 (`InputPin` as the frame
//!   trigger, `DelayNs` between polls), and simulated implementations of both, so the same loop
//!   would run on a board with the board's HAL.
//!
//! The CNN is not part of the image's CPU work: its dense features arrive as inputs, as they
//! would from the ECU's accelerator. The harness (`src/main.rs`, std) fills the input buffers from
//! recordings written by `eepnet record` ([`harness`], behind the default `harness` feature;
//! a board build turns default features off), counts heap allocations with a recording global
//! allocator, paints the stack, and drives the worst-case scenarios under callgrind.

#![no_std]
// Unsafe only in the std harness (the allocator and the stack painter), each module opting in.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod frame;
pub mod hal;
#[cfg(feature = "harness")]
pub mod harness;

#[cfg(feature = "harness")]
extern crate std;

use eepnet_core::matching::weights_len;
use eepnet_core::pipeline::Config;

/// The production configuration: the host's default pipeline (`eepnet register` and `eval`,
/// `--pipeline geometry` with its default flags), the paper's KITTI sizes (64 x 1024 map,
/// 160 x 512 crop, `N_r = N_c = 3000`, `C = 64`, RANSAC capped at 500 iterations) with the
/// level rig prior on ([`eepnet_core::prior::PriorConfig::LEVEL`]): the azimuth search, the
/// prior pose, guided matching in corridors of 12 crop pixels (one round, at most
/// [`eepnet_core::matching::MAX_CANDIDATES`] candidates a row), the search's two runners-up
/// with their own prior and guided matching when it has no clear winner (no dense matching
/// beside them), and the selection between the prior and the matching pose: [`Config::KITTI_GEOMETRY`], which `eepnet record` records with too.
pub const CONFIG: Config = Config::KITTI_GEOMETRY;

/// The firmware's budget for the per-frame working memory (the [`Storage`]): 4 MiB.
pub const WORKSPACE_BUDGET_BYTES: usize = 4 * 1024 * 1024;

/// The workspace storage type for [`CONFIG`], capacities in the type.
pub type Storage = eepnet_core::workspace_storage!(CONFIG);

// The budget, held at compile time: by the const fn and by the type the image really declares.
const _: () = assert!(CONFIG.workspace_bytes() <= WORKSPACE_BUDGET_BYTES);
const _: () = assert!(core::mem::size_of::<Storage>() <= WORKSPACE_BUDGET_BYTES);

/// Widest camera image the input buffer holds, pixels (KITTI's are 1224 to 1242).
pub const MAX_IMAGE_WIDTH: usize = 1280;
/// Tallest camera image the input buffer holds, pixels (KITTI's are 370 to 376).
pub const MAX_IMAGE_HEIGHT: usize = 400;
/// Bytes of the RGB8 input buffer.
pub const IMAGE_BYTES: usize = MAX_IMAGE_WIDTH * MAX_IMAGE_HEIGHT * 3;
/// Most points of a sweep.
pub const MAX_POINTS: usize = CONFIG.max_points;
/// `f32` of the reflectance-branch feature map at stride 1 (`C` values for each of `H x W`
/// cells, pixel-major: [`feature_index`]).
pub const FEAT_R_LEN: usize = CONFIG.descriptor_dim * CONFIG.map_len();
/// `f32` of the camera-branch feature map at stride 1 (`C` values for each of `160 x 512`
/// cells, pixel-major: [`feature_index`]).
pub const FEAT_C_LEN: usize = CONFIG.descriptor_dim * CONFIG.crop.pixels();
/// `f32` of the matching layer's weights.
pub const WEIGHTS_LEN: usize = weights_len(CONFIG.descriptor_dim);

/// Where channel `k` of map cell `cell` (`y * width + x`) lies in [`InputStorage::feat_r`] and
/// [`InputStorage::feat_c`]: pixel-major, `cell * C + k`, the layout of the host's CNN maps
/// (`DescriptorLayout::PixelMajor`), so that the image's descriptor sampling reads a cell's
/// channels side by side (a recording's channel-major maps are laid out so on loading).
pub const fn feature_index(k: usize, cell: usize) -> usize {
    cell * CONFIG.descriptor_dim + k
}

/// The frame's input buffers, as the ECU's drivers would fill them (DMA targets): the sweep as
/// the front end sees it, the sweep as the pose sees it (the same points, after the evaluation
/// protocol's translation; a car without the protocol points both at one buffer), the camera
/// image, the accelerator's two dense feature maps and the matching weights.
///
/// The feature maps are sized for stride 1, what the oracle features of the recordings need
/// (37.7 MB); the CNN's stride-4 maps would need 1/16 of that (2.4 MB).
#[derive(Debug)]
pub struct InputStorage {
    /// `[x, y, z, reflectance]` per point, for the front end.
    pub sweep: [[f32; 4]; MAX_POINTS],
    /// `[x, y, z, reflectance]` per point, for the back end.
    pub posed: [[f32; 4]; MAX_POINTS],
    /// Interleaved RGB8.
    pub rgb: [u8; IMAGE_BYTES],
    /// Reflectance-branch features, pixel-major ([`feature_index`]).
    pub feat_r: [f32; FEAT_R_LEN],
    /// Camera-branch features, pixel-major ([`feature_index`]).
    pub feat_c: [f32; FEAT_C_LEN],
    /// Matching weights.
    pub weights: [f32; WEIGHTS_LEN],
}

impl InputStorage {
    /// Zeroed; `const`, so it can initialise a `static` (in `.bss`).
    pub const fn new() -> Self {
        Self {
            sweep: [[0.0; 4]; MAX_POINTS],
            posed: [[0.0; 4]; MAX_POINTS],
            rgb: [0; IMAGE_BYTES],
            feat_r: [0.0; FEAT_R_LEN],
            feat_c: [0.0; FEAT_C_LEN],
            weights: [0.0; WEIGHTS_LEN],
        }
    }
}

impl Default for InputStorage {
    fn default() -> Self {
        Self::new()
    }
}
