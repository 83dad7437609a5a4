//! The training-set builder behind `eepnet dataset`: frames (synthetic or real, KITTI object
//! layout) under the paper's seeded perturbation, through the core front end, into `.npz`
//! shards that PyTorch reads with `numpy.load`.
//!
//! The core front end ([`Registrar::front_end`]) is the only preprocessing implementation: the
//! camera crop, the reflectance map and both edge-pixel sets stored here are exactly what the
//! pipeline hands the CNN at inference, so training and deployment cannot disagree about a
//! pixel.
//!
//! # One sample
//! Frame `f` (index in sorted order), perturbation `k` in `0..K`: the perturbation seed is
//! [`sample_seed`]`(S, f, k)`, drawn as `eepnet register --perturb-seed` draws it (so
//! `eepnet register --data DIR --frame ID --perturb-seed SEED` repeats any sample). The sweep is
//! rotated about z, projected, then translated (NOTES.md); the ground truth is the calibration
//! composed with the inverse perturbation.
//!
//! # Labels (NOTES.md)
//! A LiDAR edge point `i` is paired with camera edge pixel `j` when its true projection into the
//! crop (`K (R x + t)`, full resolution, then [`CameraCrop::from_full`]) lies within
//! [`LABEL_RADIUS_PX`] crop pixels of `j`, `j` being the nearest such pixel; `-1` otherwise.
//!
//! # Shard layout (`shard_NNNNN.npz`, `S` samples, `N` = the config's edge capacity)
//! | array | dtype | shape | meaning |
//! |---|---|---|---|
//! | `camera` | f32 | S, 160, 512 | preprocessed crop (red, x0.5, centre crop), 0..255 |
//! | `reflectance` | f32 | S, 64, 1024 | wavelet-filtered reflectance map, 0..255 |
//! | `edges_r`, `edges_c` | u16 | S, N, 2 | edge pixels `(u, v)`: map / crop pixels, zero-padded |
//! | `n_r`, `n_c` | i32 | S | valid edge pixels per side |
//! | `points_r` | f32 | S, N, 3 | the perturbed 3D point (metres) behind each LiDAR edge pixel |
//! | `proj_r` | f32 | S, N, 2 | its true projection in crop pixels (NaN when behind the camera) |
//! | `labels` | i32 | S, N | paired camera edge index or -1 |
//! | `intrinsics` | f64 | S, 4 | full-resolution `fx, fy, cx, cy` |
//! | `crop_origin` | i32 | S, 2 | `x0, y0` of the crop in the half-resolution image |
//! | `gt` | f64 | S, 4, 4 | ground-truth LiDAR (perturbed) -> camera, row-major |
//! | `seed` | u64 | S | perturbation seed |
//!
//! `manifest.json` lists the shards, every sample's frame id and seed, and the shapes.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use eepnet_core::frontend::{CameraCrop, EdgePixel, IndexMap};
use eepnet_core::geometry::MIN_DEPTH_M;
use eepnet_core::pipeline::{CameraFrame, Config, Registrar, Sweep};
use eepnet_core::rng::SplitMix64;
use eepnet_core::{Intrinsics, Pose};
use nalgebra::Vector3;
use serde::Serialize;

use crate::run::register::PerturbedSweep;
use crate::run::workspace::HostWorkspace;
use crate::training::npz::{write_npz, NpyArray};
use eepnet_io::dataset::Sample as Frame;

/// Pairing radius of the ground-truth labels, crop pixels (NOTES.md: 2 px).
pub const LABEL_RADIUS_PX: f64 = 2.0;

/// The perturbation seed of frame `frame` (index), perturbation `k`, under dataset seed `seed`.
pub fn sample_seed(seed: u64, frame: usize, k: usize) -> u64 {
    let mut r = SplitMix64::new(seed ^ ((frame as u64) << 24) ^ (k as u64));
    r.next_u64()
}

/// One training sample, as the shard stores it (see the module doc).
#[derive(Debug, Clone)]
pub struct Sample {
    /// Frame id.
    pub frame: String,
    /// Perturbation seed.
    pub seed: u64,
    /// Camera crop, `160 x 512`.
    pub camera: Vec<f32>,
    /// Reflectance map, `64 x 1024`.
    pub reflectance: Vec<f32>,
    /// LiDAR edge pixels.
    pub edges_r: Vec<EdgePixel>,
    /// Camera edge pixels.
    pub edges_c: Vec<EdgePixel>,
    /// 3D point per LiDAR edge pixel, metres (perturbed frame).
    pub points_r: Vec<[f32; 3]>,
    /// True projection per LiDAR edge pixel, crop pixels (NaN behind the camera).
    pub proj_r: Vec<[f32; 2]>,
    /// Paired camera edge per LiDAR edge, or -1.
    pub labels: Vec<i32>,
    /// Full-resolution intrinsics.
    pub intrinsics: Intrinsics,
    /// The crop.
    pub crop: CameraCrop,
    /// Ground truth, perturbed LiDAR -> camera.
    pub gt: Pose,
}

impl Sample {
    /// Number of LiDAR edge points with a ground-truth pair.
    pub fn positives(&self) -> usize {
        self.labels.iter().filter(|&&l| l >= 0).count()
    }
}

/// Runs the front end on `frame` (any layout `dataset::Dataset` reads, its camera chosen there)
/// under perturbation `seed` and labels the edges. The frame must carry its LiDAR-camera
/// calibration: the labels come from it.
pub fn build_sample(
    frame: &Frame,
    seed: u64,
    registrar: &Registrar,
    ws: &mut HostWorkspace,
) -> Result<Sample> {
    let k = frame.intrinsics;
    let calib = frame.calib.with_context(|| {
        format!(
            "frame {}: no LiDAR-camera calibration, so no ground truth to label a training sample",
            frame.id
        )
    })?;
    let sweep = PerturbedSweep::new(&frame.points, Some(seed));
    let (projected, posed) = (&sweep.projected, &sweep.posed);
    let gt = sweep.ground_truth(&calib);
    let mut view = ws.view()?;
    let front = registrar
        .front_end(
            &mut view,
            &Sweep {
                points: projected,
                rings: frame.rings.as_deref(),
            },
            &CameraFrame {
                rgb: &frame.image.data,
                width: frame.image.width,
                height: frame.image.height,
                intrinsics: k,
            },
        )
        .with_context(|| format!("front end on frame {}", frame.id))?;
    let width = registrar.config().projection.width;
    let edges_r = view.reflectance_edges().to_vec();
    let edges_c = view.camera_edges().to_vec();
    let index = view.index_map();
    let mut points_r = Vec::with_capacity(edges_r.len());
    for e in &edges_r {
        let i = index[e.v as usize * width + e.u as usize];
        if i == IndexMap::EMPTY {
            bail!("reflectance edge ({}, {}) has no point", e.u, e.v);
        }
        let q = posed[i as usize];
        points_r.push([q[0], q[1], q[2]]);
    }
    let proj_r: Vec<[f32; 2]> = points_r
        .iter()
        .map(|q| project_to_crop(q, &gt, &k, &front.crop))
        .collect();
    let labels = pair_labels(&proj_r, &edges_c, &front.crop);
    Ok(Sample {
        frame: frame.id.clone(),
        seed,
        camera: view.camera_crop().to_vec(),
        reflectance: view.reflectance_map().to_vec(),
        edges_r,
        edges_c,
        points_r,
        proj_r,
        labels,
        intrinsics: k,
        crop: front.crop,
        gt,
    })
}

fn project_to_crop(q: &[f32; 3], gt: &Pose, k: &Intrinsics, crop: &CameraCrop) -> [f32; 2] {
    let c = gt.transform(&Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64));
    if c.z <= MIN_DEPTH_M {
        return [f32::NAN; 2];
    }
    match k.project(&c) {
        Some(full) => {
            let [u, v] = crop.from_full(full);
            [u as f32, v as f32]
        }
        None => [f32::NAN; 2],
    }
}

/// The nearest camera edge within [`LABEL_RADIUS_PX`] of each projection, via a pixel grid.
fn pair_labels(proj: &[[f32; 2]], edges_c: &[EdgePixel], crop: &CameraCrop) -> Vec<i32> {
    let (w, h) = (crop.width as i64, crop.height as i64);
    let mut grid = vec![-1i32; (w * h) as usize];
    for (j, e) in edges_c.iter().enumerate() {
        grid[e.v as usize * w as usize + e.u as usize] = j as i32;
    }
    let r = LABEL_RADIUS_PX.ceil() as i64;
    let r2 = LABEL_RADIUS_PX * LABEL_RADIUS_PX;
    proj.iter()
        .map(|&[u, v]| {
            if !(u.is_finite() && v.is_finite()) {
                return -1;
            }
            let (u, v) = (u as f64, v as f64);
            let (cu, cv) = (u.round() as i64, v.round() as i64);
            let mut best = (-1i32, f64::INFINITY);
            for y in (cv - r).max(0)..=(cv + r).min(h - 1) {
                for x in (cu - r).max(0)..=(cu + r).min(w - 1) {
                    let j = grid[(y * w + x) as usize];
                    let d2 = (x as f64 - u).powi(2) + (y as f64 - v).powi(2);
                    if j >= 0 && d2 <= r2 && d2 < best.1 {
                        best = (j, d2);
                    }
                }
            }
            best.0
        })
        .collect()
}

/// Samples as one shard's arrays, padded to `n` edges a side.
pub fn shard_arrays(samples: &[Sample], config: &Config) -> Vec<(&'static str, NpyArray)> {
    let s = samples.len();
    let n = config
        .max_reflectance_edges()
        .max(config.max_camera_edges());
    let (mh, mw) = (config.projection.height, config.projection.width);
    let crop = config.crop_len();
    let pad_px = |e: &[EdgePixel]| {
        let mut v: Vec<u16> = e.iter().flat_map(|p| [p.u, p.v]).collect();
        v.resize(2 * n, 0);
        v
    };
    let flat = |f: &dyn Fn(&Sample) -> Vec<f32>| samples.iter().flat_map(f).collect::<Vec<_>>();
    let pts = flat(&|x| {
        let mut v: Vec<f32> = x.points_r.iter().flatten().copied().collect();
        v.resize(3 * n, 0.0);
        v
    });
    let proj = flat(&|x| {
        let mut v: Vec<f32> = x.proj_r.iter().flatten().copied().collect();
        v.resize(2 * n, f32::NAN);
        v
    });
    let labels: Vec<i32> = samples
        .iter()
        .flat_map(|x| {
            let mut v = x.labels.clone();
            v.resize(n, -1);
            v
        })
        .collect();
    let k: Vec<f64> = samples
        .iter()
        .flat_map(|x| {
            let k = x.intrinsics;
            [k.fx, k.fy, k.cx, k.cy]
        })
        .collect();
    vec![
        (
            "camera",
            NpyArray::new(&[s, crop / 512, 512], flat(&|x| x.camera.clone())),
        ),
        (
            "reflectance",
            NpyArray::new(&[s, mh, mw], flat(&|x| x.reflectance.clone())),
        ),
        (
            "edges_r",
            NpyArray::new(&[s, n, 2], samples.iter().flat_map(|x| pad_px(&x.edges_r))),
        ),
        (
            "edges_c",
            NpyArray::new(&[s, n, 2], samples.iter().flat_map(|x| pad_px(&x.edges_c))),
        ),
        (
            "n_r",
            NpyArray::new(&[s], samples.iter().map(|x| x.edges_r.len() as i32)),
        ),
        (
            "n_c",
            NpyArray::new(&[s], samples.iter().map(|x| x.edges_c.len() as i32)),
        ),
        ("points_r", NpyArray::new(&[s, n, 3], pts)),
        ("proj_r", NpyArray::new(&[s, n, 2], proj)),
        ("labels", NpyArray::new(&[s, n], labels)),
        ("intrinsics", NpyArray::new(&[s, 4], k)),
        (
            "crop_origin",
            NpyArray::new(
                &[s, 2],
                samples
                    .iter()
                    .flat_map(|x| [x.crop.x0 as i32, x.crop.y0 as i32]),
            ),
        ),
        (
            "gt",
            NpyArray::new(
                &[s, 4, 4],
                samples.iter().flat_map(|x| x.gt.to_row_major_4x4()),
            ),
        ),
        ("seed", NpyArray::new(&[s], samples.iter().map(|x| x.seed))),
    ]
}

/// One sample's line in the manifest.
#[derive(Debug, Clone, Serialize)]
pub struct ManifestSample {
    /// Shard file name.
    pub shard: String,
    /// Row in the shard.
    pub row: usize,
    /// Frame id.
    pub frame: String,
    /// Perturbation seed (`eepnet register --perturb-seed`).
    pub seed: u64,
    /// LiDAR edges, camera edges, positive pairs.
    pub n_r: usize,
    /// Camera edges.
    pub n_c: usize,
    /// LiDAR edges with a true pair.
    pub positives: usize,
}

/// `manifest.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Manifest {
    /// Format version of the shards.
    pub format: &'static str,
    /// The frames' directory as given.
    pub source: String,
    /// Camera index (2 = P2, 3 = P3).
    pub camera: usize,
    /// Dataset seed.
    pub seed: u64,
    /// Perturbations per frame.
    pub perturbations: usize,
    /// Edge capacity per side (`N`).
    pub max_edges: usize,
    /// Reflectance map (height, width).
    pub map: [usize; 2],
    /// Camera crop (height, width).
    pub crop: [usize; 2],
    /// Label radius, crop pixels.
    pub label_radius_px: f64,
    /// Shard files in order.
    pub shards: Vec<String>,
    /// Every sample.
    pub samples: Vec<ManifestSample>,
}

/// Writes one shard; returns its manifest lines.
pub fn write_shard(
    out: &Path,
    index: usize,
    samples: &[Sample],
    config: &Config,
) -> Result<(String, Vec<ManifestSample>)> {
    let name = format!("shard_{index:05}.npz");
    let path: PathBuf = out.join(&name);
    write_npz(&path, &shard_arrays(samples, config))?;
    let lines = samples
        .iter()
        .enumerate()
        .map(|(row, x)| ManifestSample {
            shard: name.clone(),
            row,
            frame: x.frame.clone(),
            seed: x.seed,
            n_r: x.edges_r.len(),
            n_c: x.edges_c.len(),
            positives: x.positives(),
        })
        .collect();
    Ok((name, lines))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn px(u: u16, v: u16) -> EdgePixel {
        EdgePixel {
            u,
            v,
            ..EdgePixel::default()
        }
    }

    #[test]
    fn labels_pick_the_nearest_edge_within_the_radius() {
        let crop = CameraCrop {
            x0: 0,
            y0: 0,
            width: 20,
            height: 10,
        };
        let edges = [px(5, 5), px(7, 5), px(15, 2)];
        let proj = [
            [5.4, 5.0],      // nearest is 0
            [6.6, 5.1],      // nearest is 1
            [10.0, 5.0],     // 3 px from both: none
            [15.0, 0.1],     // 1.9 px from 2
            [f32::NAN, 1.0], // behind the camera
            [-3.0, 5.0],     // outside
        ];
        assert_eq!(pair_labels(&proj, &edges, &crop), [0, 1, -1, 2, -1, -1]);
    }

    #[test]
    fn sample_seeds_differ_across_frames_and_perturbations() {
        let a = sample_seed(7, 0, 0);
        assert_ne!(a, sample_seed(7, 0, 1));
        assert_ne!(a, sample_seed(7, 1, 0));
        assert_ne!(a, sample_seed(8, 0, 0));
        assert_eq!(a, sample_seed(7, 0, 0));
    }
}
