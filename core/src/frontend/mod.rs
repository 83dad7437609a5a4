//! Front end: everything between the raw sensor data and the CNN (paper sections 3.1 and 3.2).
//!
//! A frame passes these stages in order; every one works on caller-owned buffers, allocates
//! nothing and reports bad data as a [`FrontendError`]:
//!
//! 1. [`laser_id`]: the laser id (row) of every point — from the driver's ring field, from the
//!    point order of a ring-by-ring sweep (KITTI), or by elevation binning.
//! 2. [`projection`]: the LaserID x azimuth [`ReflectanceMap`] (or depth map) and the
//!    [`IndexMap`] from pixel to point.
//! 3. [`wavelet`]: Haar wavelet denoising of the map, hard threshold 50.
//! 4. [`edges`]: directional Sobel edge pixels (Eq. 3), thresholds 50 / 80, spread-out selection
//!    of at most N = 3000.
//! 5. [`camera`]: red channel, x0.5 bilinear, centre crop 160 x 512, intrinsics and crop maps.
//! 6. [`sampling`]: bilinear, L2-normalised descriptors at the edge pixels, at the CNN's true
//!    stride 4.
//! 7. [`window`] (beyond the paper): the azimuth window of the map that the camera sees, from
//!    the network's view head, so that the LiDAR edge pixels can be spent inside it.
//!
//! Views over buffers ([`ReflectanceMap`], [`CameraImage`], [`IndexMap`], [`Grey`]) live in
//! [`image`]; the fast `atan2` that keeps the per-point stages cheap in [`angle`]. The evaluation
//! perturbation and the visibility test, which are the protocol's and not a stage's, are in
//! [`crate::protocol`].
//!
//! ```
//! use eepnet_core::frontend::*;
//! // A toy sweep: one ring of 8 points around the sensor.
//! let pts: [[f32; 4]; 8] = core::array::from_fn(|k| {
//!     let a = k as f32 * 0.785;
//!     [10.0 * libm::cosf(a), 10.0 * libm::sinf(a), -1.0, 0.5]
//! });
//! let cfg = ProjectionConfig { height: 2, width: 16, rings: 2, mode: MapMode::Reflectance };
//! let ids = [0u16; 8];
//! let (mut m, mut ix) = ([0.0f32; 32], [0u32; 32]);
//! let mut map = ReflectanceMap::new(&mut m, 2, 16)?;
//! let mut index = IndexMap::new(&mut ix, 2, 16)?;
//! let stats = project(&pts, &ids, &cfg, &mut map, &mut index)?;
//! assert_eq!(stats.filled, 8);
//! # Ok::<(), FrontendError>(())
//! ```

pub mod angle;
pub mod azimuth_window;
pub mod camera;
pub mod edges;
pub mod error;
pub mod image;
pub mod laser_id;
pub mod projection;
pub mod sampling;
pub mod wavelet;
pub mod window;

pub use azimuth_window::AzimuthWindow;
pub use camera::{preprocess_camera, CameraCrop, CropConfig};
pub use edges::{edge_pixels, edge_pixels_in_window, sobel_left, EdgeConfig, EdgePixel, EdgeStats};
pub use error::FrontendError;
pub use image::{CameraImage, Grey, IndexMap, ReflectanceMap};
pub(crate) use laser_id::recover_laser_ids_finite_later;
pub use laser_id::{recover_laser_ids, LaserIdConfig, LaserIdMethod, LaserIds, MAX_RINGS};
pub use projection::{column_of, project, rows_of, MapMode, ProjectionConfig, ProjectionStats};
pub use sampling::{sample_descriptors, DenseDescriptors, DescriptorLayout};
pub use wavelet::{wavelet_denoise, WaveletConfig, WaveletStats};
pub use window::{
    centred_on, circular_mean_column, estimate_window, ViewHead, WindowConfig, WindowEstimate,
};
