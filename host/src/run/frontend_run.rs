//! The whole core front end on one frame, with host-owned buffers and per-stage timings.
//!
//! The core never reads a clock; this runner owns the `Vec`s the core's views borrow, calls the
//! stages in order (laser ids, projection, wavelet, reflectance edges, camera preprocessing,
//! camera edges) and times each with `Instant`. `eepnet inspect`, the real-frame tests and
//! `bench/frontend_vs_opencv.py` all go through it, so they measure the same thing.

use crate::io::kitti::RgbImage;
use anyhow::{anyhow, Result};
use eepnet_core::frontend::{
    edge_pixels, preprocess_camera, project, recover_laser_ids, wavelet_denoise, CameraCrop,
    CameraImage, CropConfig, EdgeConfig, EdgePixel, EdgeStats, IndexMap, LaserIdConfig, LaserIds,
    ProjectionConfig, ProjectionStats, ReflectanceMap, WaveletConfig, WaveletStats,
};
use eepnet_core::protocol::{perturb_and_project, Perturbation, PerturbedFrame};
use eepnet_core::Pose;
use serde::Serialize;
use std::time::Instant;

/// Every setting of the front end.
#[derive(Debug, Clone, Copy)]
pub struct FrontendOptions {
    /// Laser-id recovery.
    pub laser: LaserIdConfig,
    /// Map size and mode.
    pub projection: ProjectionConfig,
    /// Wavelet filter.
    pub wavelet: WaveletConfig,
    /// Reflectance-map edges (`T = 50`).
    pub edges_reflectance: EdgeConfig,
    /// Camera edges (`T = 80`).
    pub edges_camera: EdgeConfig,
    /// Crop size (width, height) after the x0.5 resize.
    pub crop: (usize, usize),
}

impl Default for FrontendOptions {
    fn default() -> Self {
        Self {
            laser: LaserIdConfig::HDL64,
            projection: ProjectionConfig::KITTI,
            wavelet: WaveletConfig::PAPER,
            edges_reflectance: EdgeConfig::REFLECTANCE,
            edges_camera: EdgeConfig::CAMERA,
            crop: (CropConfig::PAPER.width, CropConfig::PAPER.height),
        }
    }
}

/// Microseconds per stage.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StageMicros {
    /// Laser-id recovery.
    pub laser_ids: f64,
    /// Projection (map + index map), perturbation included when asked.
    pub projection: f64,
    /// Wavelet filter.
    pub wavelet: f64,
    /// Reflectance-map Sobel + selection.
    pub edges_reflectance: f64,
    /// Camera red channel, resize, crop.
    pub camera: f64,
    /// Camera Sobel + selection.
    pub edges_camera: f64,
    /// Sum of the stages.
    pub total: f64,
}

/// Host-owned storage for every buffer the core stages borrow; reused across frames.
#[derive(Debug, Default)]
pub struct FrontendBuffers {
    /// Laser id per point.
    pub laser_ids: Vec<u16>,
    /// The map after the wavelet filter (0..255).
    pub map: Vec<f32>,
    /// The map before the filter (a copy, made outside the timed stages).
    pub map_raw: Vec<f32>,
    /// Point index per map pixel.
    pub index: Vec<u32>,
    /// Scratch for the wavelet and the edge responses (largest image).
    pub scratch: Vec<f32>,
    /// Selected reflectance-map edge pixels (`N_r` valid).
    pub edges_reflectance: Vec<EdgePixel>,
    /// The preprocessed camera image (crop).
    pub camera: Vec<f32>,
    /// Selected camera edge pixels (`N_c` valid).
    pub edges_camera: Vec<EdgePixel>,
}

/// What one run of the front end produced, besides the buffers.
#[derive(Debug, Clone, Copy)]
pub struct FrontendReport {
    /// Laser ids found.
    pub laser_ids: LaserIds,
    /// Projection counts.
    pub projection: ProjectionStats,
    /// The perturbation and ground truth, when one was applied.
    pub perturbed: Option<PerturbedFrame>,
    /// Wavelet counts.
    pub wavelet: WaveletStats,
    /// Reflectance edges.
    pub edges_reflectance: EdgeStats,
    /// The camera crop.
    pub crop: CameraCrop,
    /// Camera edges.
    pub edges_camera: EdgeStats,
    /// Stage timings.
    pub micros: StageMicros,
}

impl FrontendBuffers {
    fn size(&mut self, n_points: usize, o: &FrontendOptions) {
        let map = o.projection.height * o.projection.width;
        let cam = o.crop.0 * o.crop.1;
        self.laser_ids.resize(n_points, 0);
        self.map.resize(map, 0.0);
        self.map_raw.resize(map, 0.0);
        self.index.resize(map, 0);
        self.scratch.resize(map.max(cam), 0.0);
        self.edges_reflectance
            .resize(o.edges_reflectance.max_pixels, EdgePixel::default());
        self.camera.resize(cam, 0.0);
        self.edges_camera
            .resize(o.edges_camera.max_pixels, EdgePixel::default());
    }
}

fn us(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e6
}

/// Runs the front end on a sweep (modified in place when `perturb` is given: rotated, then
/// translated) and its camera image. `perturb` carries the draw and the true extrinsic.
pub fn run_frontend(
    points: &mut [[f32; 4]],
    image: &RgbImage,
    opts: &FrontendOptions,
    perturb: Option<(Perturbation, Pose)>,
    b: &mut FrontendBuffers,
) -> Result<FrontendReport> {
    b.size(points.len(), opts);
    let e = |e: eepnet_core::frontend::FrontendError| anyhow!("{e}");
    let (h, w) = (opts.projection.height, opts.projection.width);
    let mut m = StageMicros::default();

    let t = Instant::now();
    let laser_ids = recover_laser_ids(points, None, &opts.laser, &mut b.laser_ids).map_err(e)?;
    m.laser_ids = us(t);

    let proj = ProjectionConfig {
        rings: laser_ids.rings.max(opts.projection.rings),
        ..opts.projection
    };
    let t = Instant::now();
    let mut map = ReflectanceMap::new(&mut b.map, h, w).map_err(e)?;
    let mut index = IndexMap::new(&mut b.index, h, w).map_err(e)?;
    let (projection, perturbed) = match perturb {
        Some((p, calib)) => {
            let f =
                perturb_and_project(points, &b.laser_ids, &proj, &mut map, &mut index, p, &calib)
                    .map_err(e)?;
            (f.stats, Some(f))
        }
        None => (
            project(points, &b.laser_ids, &proj, &mut map, &mut index).map_err(e)?,
            None,
        ),
    };
    m.projection = us(t);
    b.map_raw.copy_from_slice(map.pixels());

    let t = Instant::now();
    let wavelet = wavelet_denoise(&mut map, &opts.wavelet, &mut b.scratch).map_err(e)?;
    m.wavelet = us(t);

    let t = Instant::now();
    let edges_reflectance = edge_pixels(
        map.grey(),
        Some(&index),
        &opts.edges_reflectance,
        &mut b.scratch,
        &mut b.edges_reflectance,
    )
    .map_err(e)?;
    m.edges_reflectance = us(t);

    let t = Instant::now();
    let mut cam = CameraImage::new(&mut b.camera, opts.crop.1, opts.crop.0).map_err(e)?;
    let crop = preprocess_camera(&image.data, image.width, image.height, &mut cam).map_err(e)?;
    m.camera = us(t);

    let t = Instant::now();
    let edges_camera = edge_pixels(
        cam.grey(),
        None,
        &opts.edges_camera,
        &mut b.scratch,
        &mut b.edges_camera,
    )
    .map_err(e)?;
    m.edges_camera = us(t);
    m.total =
        m.laser_ids + m.projection + m.wavelet + m.edges_reflectance + m.camera + m.edges_camera;

    Ok(FrontendReport {
        laser_ids,
        projection,
        perturbed,
        wavelet,
        edges_reflectance,
        crop,
        edges_camera,
        micros: m,
    })
}
