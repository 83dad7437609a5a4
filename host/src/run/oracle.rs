//! Oracle features: dense descriptor maps built from the ground-truth geometry instead of a
//! network, so the whole chain from sweep to pose can be checked before a model exists, and so a
//! user can check that calibration files and conventions agree with the data.
//!
//! Every descriptor is a position code of a point in the camera crop: for crop pixel `q = (u, v)`,
//! `e(q)_{2k} = cos(w_k . q)`, `e(q)_{2k+1} = sin(w_k . q)` over `C / 2` frequencies with
//! directions at golden-angle steps and wavelengths log-spaced from 3 to 800 crop pixels (the short ones make the peak
//! sharp: 3 instead of 8 px took the worst oracle RRE over the 280 real cases from 0.70 to 0.60 deg),
//! normalised to unit length. Then `e(q) . e(q') = (2 / C) sum_k cos(w_k . (q - q'))`, a kernel
//! that peaks at `q = q'`, so the matching layer pairs each LiDAR edge point with the camera
//! edge pixel nearest to where the point truly lands.
//!
//! - Camera side: the code of each crop pixel's own position.
//! - Reflectance side: the code of where the pixel's 3D point projects under the ground-truth
//!   pose; zero for empty pixels and for points outside the crop or behind the camera.
//!
//! Both maps are at stride 1 (full resolution of their inputs), so sampling adds no blur. The
//! matching weights that go with them ([`oracle_weights`]) are a scaled identity projection and
//! a matchability that always says yes.

use eepnet_core::frontend::{AzimuthWindow, CameraCrop, DenseDescriptors, IndexMap};
use eepnet_core::matching::weights_len;
use eepnet_core::pipeline::{
    DenseFeatures, FeatureNetwork, NetworkInputs, NetworkOutput, RegisterError, WindowSource,
};
use eepnet_core::{Intrinsics, Pose};
use nalgebra::Vector3;
use std::sync::{Arc, Mutex};

/// Shortest and longest wavelength of the position code, crop pixels.
const WAVELENGTHS_PX: (f64, f64) = (3.0, 800.0);
/// Gain of the identity projection: `S = GAIN^2 e . e' / sqrt(C)`, so `|S| <= 20` for C = 64.
const GAIN2: f32 = 160.0;

/// Dense oracle maps, channel-major (`C x H x W`), stride 1.
#[derive(Debug, Clone)]
pub struct OracleFeatures {
    /// Descriptor width `C`.
    pub dim: usize,
    /// `C x H_map x W_map` over the reflectance map.
    pub reflectance: Vec<f32>,
    /// `C x H x W` over the camera crop (shared: it depends only on `C` and the crop size).
    pub camera: Arc<Vec<f32>>,
}

/// The position code's frequencies `w_k` (radians per crop pixel).
fn frequencies(dim: usize) -> Vec<[f64; 2]> {
    let m = dim / 2;
    let (lo, hi) = WAVELENGTHS_PX;
    (0..m)
        .map(|k| {
            let t = if m > 1 {
                k as f64 / (m - 1) as f64
            } else {
                0.0
            };
            let wavelength = lo * (hi / lo).powf(t);
            let theta = k as f64 * 2.399_963_229_728_653;
            let w = std::f64::consts::TAU / wavelength;
            [w * theta.cos(), w * theta.sin()]
        })
        .collect()
}

/// Writes `e(q)` at pixel `pix` of every channel plane.
fn write_code(out: &mut [f32], plane: usize, pix: usize, freqs: &[[f64; 2]], q: [f64; 2]) {
    let norm = 1.0 / (freqs.len() as f64).sqrt();
    for (k, w) in freqs.iter().enumerate() {
        let (s, c) = (w[0] * q[0] + w[1] * q[1]).sin_cos();
        out[(2 * k) * plane + pix] = (c * norm) as f32;
        out[(2 * k + 1) * plane + pix] = (s * norm) as f32;
    }
}

/// What the oracle needs to know about a frame.
#[derive(Debug, Clone, Copy)]
pub struct OracleScene<'a> {
    /// The `map_height x map_width` index map into `points`.
    pub index: &'a [u32],
    /// Map rows.
    pub map_height: usize,
    /// Map columns.
    pub map_width: usize,
    /// The sweep as the pose sees it, `[x, y, z, reflectance]`, metres.
    pub points: &'a [[f32; 4]],
    /// The true LiDAR -> camera pose.
    pub gt: Pose,
    /// Full-resolution intrinsics.
    pub intrinsics: Intrinsics,
    /// Where the camera crop sits.
    pub crop: CameraCrop,
}

/// Builds both maps for a frame.
pub fn oracle_features(dim: usize, scene: &OracleScene<'_>) -> OracleFeatures {
    let (index, points, gt, k, crop) = (
        scene.index,
        scene.points,
        &scene.gt,
        &scene.intrinsics,
        &scene.crop,
    );
    let (map_h, map_w) = (scene.map_height, scene.map_width);
    let freqs = frequencies(dim);
    let plane_r = map_h * map_w;
    let mut reflectance = vec![0.0f32; dim * plane_r];
    for (pix, &i) in index.iter().enumerate().take(plane_r) {
        if i == IndexMap::EMPTY {
            continue;
        }
        let Some(p) = points.get(i as usize) else {
            continue;
        };
        let pc = gt.transform(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        let Some(full) = k.project(&pc) else {
            continue;
        };
        let q = crop.from_full(full);
        let inside = q[0] >= -0.5
            && q[1] >= -0.5
            && q[0] < crop.width as f64 - 0.5
            && q[1] < crop.height as f64 - 0.5;
        if inside {
            write_code(&mut reflectance, plane_r, pix, &freqs, q);
        }
    }
    OracleFeatures {
        dim,
        reflectance,
        camera: camera_codes(dim, crop.height, crop.width),
    }
}

/// The camera-side map depends only on `C` and the crop size: computed once per process for
/// each.
fn camera_codes(dim: usize, height: usize, width: usize) -> std::sync::Arc<Vec<f32>> {
    type Entry = ((usize, usize, usize), Arc<Vec<f32>>);
    static CACHE: Mutex<Vec<Entry>> = Mutex::new(Vec::new());
    let key = (dim, height, width);
    let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, m)) = cache.iter().find(|(k, _)| *k == key) {
        return Arc::clone(m);
    }
    let freqs = frequencies(dim);
    let plane_c = height * width;
    let mut camera = vec![0.0f32; dim * plane_c];
    for v in 0..height {
        for u in 0..width {
            write_code(
                &mut camera,
                plane_c,
                v * width + u,
                &freqs,
                [u as f64, v as f64],
            );
        }
    }
    let m = Arc::new(camera);
    cache.push((key, Arc::clone(&m)));
    m
}

/// Matching weights for the oracle (the layout of `eepnet_core::matching::weights_len`): per
/// side `W = sqrt(GAIN2) I`, `b = 0`, `w_z = 0`, `b_z = 10` (matchability ~ 1).
pub fn oracle_weights(dim: usize) -> Vec<f32> {
    let mut w = vec![0.0f32; weights_len(dim)];
    let side = dim * dim + 2 * dim + 1;
    let g = GAIN2.sqrt();
    for s in 0..2 {
        let base = s * side;
        for i in 0..dim {
            w[base + i * dim + i] = g;
        }
        w[base + dim * dim + 2 * dim] = 10.0;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn code_is_unit_and_peaks_at_its_own_position() {
        let freqs = frequencies(64);
        let mut a = vec![0.0f32; 64];
        let mut b = vec![0.0f32; 64];
        write_code(&mut a, 1, 0, &freqs, [100.0, 50.0]);
        let dot = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f32>();
        assert!((dot(&a, &a) - 1.0).abs() < 1e-5);
        let mut best = (f32::MIN, 0.0, 0.0);
        for du in -20..=20 {
            for dv in -20..=20 {
                write_code(&mut b, 1, 0, &freqs, [100.0 + du as f64, 50.0 + dv as f64]);
                let d = dot(&a, &b);
                if d > best.0 {
                    best = (d, du as f64, dv as f64);
                }
                if du * du + dv * dv >= 4 {
                    assert!(d < 0.95, "offset ({du}, {dv}) scores {d}");
                }
            }
        }
        assert_eq!((best.1, best.2), (0.0, 0.0));
    }

    #[test]
    fn weights_fit_the_layer() {
        let w = oracle_weights(64);
        assert!(eepnet_core::matching::MatchingLayer::new(64, &w).is_ok());
    }
}

/// The oracle as the core's [`FeatureNetwork`]: ground-truth position codes over the frame's
/// index map (into `posed`, the sweep as the pose sees it) under `gt`, the oracle's matching
/// weights, and optionally a known window for the window stage.
#[derive(Debug, Clone)]
pub struct OracleNetwork<'a> {
    /// The sweep as the pose sees it.
    pub posed: &'a [[f32; 4]],
    /// The true LiDAR (as posed) -> camera pose.
    pub gt: Pose,
    /// Full-resolution intrinsics.
    pub intrinsics: Intrinsics,
    /// A window for the window stage; `None`: no window stage.
    pub window: Option<AzimuthWindow>,
    feats: Option<OracleFeatures>,
    weights: Vec<f32>,
}

impl<'a> OracleNetwork<'a> {
    /// The oracle of a frame whose pose sees `posed` and whose truth is `gt`.
    pub fn new(posed: &'a [[f32; 4]], gt: Pose, intrinsics: Intrinsics) -> Self {
        Self {
            posed,
            gt,
            intrinsics,
            window: None,
            feats: None,
            weights: Vec::new(),
        }
    }
}

impl FeatureNetwork for OracleNetwork<'_> {
    fn run<'s>(
        &'s mut self,
        inputs: &NetworkInputs<'_>,
    ) -> Result<NetworkOutput<'s>, RegisterError> {
        let cfg = inputs.config;
        let (h, w, c) = (
            cfg.projection.height,
            cfg.projection.width,
            cfg.descriptor_dim,
        );
        let scene = OracleScene {
            index: inputs.index_map,
            map_height: h,
            map_width: w,
            points: self.posed,
            gt: self.gt,
            intrinsics: self.intrinsics,
            crop: inputs.front.crop,
        };
        let feats = self.feats.insert(oracle_features(c, &scene));
        self.weights = oracle_weights(c);
        Ok(NetworkOutput {
            features: DenseFeatures {
                reflectance: DenseDescriptors::new(&feats.reflectance, c, h, w, 1)?,
                camera: DenseDescriptors::new(
                    &feats.camera,
                    c,
                    cfg.crop.height,
                    cfg.crop.width,
                    1,
                )?,
            },
            weights: &self.weights,
            window: self.window.map(WindowSource::Known),
        })
    }
}
