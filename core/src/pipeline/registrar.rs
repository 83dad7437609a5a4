//! [`Registrar`]: one frame from sweep and image to pose, in two halves around the CNN.
//!
//! ```text
//! front_end:  sweep -> laser ids -> reflectance + index map -> wavelet -> O_r (edge pixels)
//!             image -> red, x0.5, crop 160 x 512            -> O_c
//!             (the CNN now reads Workspace::reflectance_map and Workspace::camera_crop)
//! back_end:   dense features -> d_r, d_c -> matching layer -> matches
//!             -> 3D-2D correspondences -> EPnP + LO-RANSAC + LM -> pose
//! ```
//!
//! The halves are split because the CNN runs elsewhere (tract on the host, the accelerator on
//! an ECU) on the front end's outputs. `back_end` takes the sweep again because the index map
//! holds point indices: for the paper's evaluation protocol the caller projects the rotated sweep
//! and hands `back_end` the rotated *and translated* one. The steps of `back_end` are public too,
//! so a caller can time each, or alter correspondences between steps. Nothing here reads a clock.

use crate::frontend::{
    edge_pixels, edge_pixels_in_window, estimate_window, preprocess_camera, project,
    recover_laser_ids, sample_descriptors, wavelet_denoise, AzimuthWindow, CameraCrop, CameraImage,
    DenseDescriptors, EdgeConfig, EdgeStats, IndexMap, LaserIds, ProjectionStats, ReflectanceMap,
    ViewHead, WaveletStats, WindowEstimate,
};
use crate::matching::{Match, MatchingLayer};
use crate::pose::ransac::{self, RansacOutcome};
use crate::{Intrinsics, Pose};

use super::config::Config;
use super::correspondences::{build_correspondences, MatchSources};
use super::error::RegisterError;
use super::workspace::Workspace;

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

/// What the front end did.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FrontEnd {
    /// Laser-id recovery.
    pub laser_ids: LaserIds,
    /// Projection.
    pub projection: ProjectionStats,
    /// Wavelet filter.
    pub wavelet: WaveletStats,
    /// Reflectance edge pixels.
    pub edges_r: EdgeStats,
    /// Camera edge pixels.
    pub edges_c: EdgeStats,
    /// Where the camera crop sits.
    pub crop: CameraCrop,
    /// Intrinsics of the full-resolution image.
    pub intrinsics: Intrinsics,
}

/// The result of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// LiDAR -> camera extrinsic.
    pub pose: Pose,
    /// Matches from the matching layer.
    pub matches: usize,
    /// Correspondences handed to RANSAC.
    pub correspondences: usize,
    /// RANSAC's outcome (inliers, RMS, iterations).
    pub ransac: RansacOutcome,
}

/// The per-frame pipeline for one [`Config`].
#[derive(Debug, Clone, Copy)]
pub struct Registrar {
    config: Config,
}

impl Registrar {
    /// A registrar for `config`, checked by [`Config::validate`].
    pub fn new(config: Config) -> Result<Self, RegisterError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    fn check_workspace(&self, ws: &Workspace<'_>) -> Result<(), RegisterError> {
        if ws.config == self.config {
            Ok(())
        } else {
            Err(RegisterError::InvalidConfig)
        }
    }

    /// Laser ids, projection, wavelet filter and edge pixels of the sweep; camera preprocessing
    /// and edge pixels of the image. Leaves the CNN inputs in the workspace.
    pub fn front_end(
        &self,
        ws: &mut Workspace<'_>,
        sweep: &Sweep<'_>,
        camera: &CameraFrame<'_>,
    ) -> Result<FrontEnd, RegisterError> {
        self.check_workspace(ws)?;
        ws.n_edges_r = 0;
        ws.n_edges_c = 0;
        ws.n_matches = 0;
        ws.n_corr = 0;
        let cfg = &self.config;
        let n = sweep.points.len();
        if n > cfg.max_points {
            return Err(RegisterError::WorkspaceTooSmall {
                needed: n,
                got: cfg.max_points,
            });
        }
        let (h, w) = (cfg.projection.height, cfg.projection.width);
        let ids = &mut ws.p.laser_ids[..n];
        let laser_ids = recover_laser_ids(sweep.points, sweep.rings, &cfg.laser_ids, ids)?;
        let mut map = ReflectanceMap::new(ws.p.map, h, w)?;
        let mut index = IndexMap::new(ws.p.index, h, w)?;
        let projection = project(sweep.points, ids, &cfg.projection, &mut map, &mut index)?;
        let wavelet = wavelet_denoise(&mut map, &cfg.wavelet, ws.p.scratch)?;
        let edges_r = edge_pixels(
            map.grey(),
            Some(&index),
            &cfg.reflectance_edges,
            ws.p.scratch,
            ws.p.edges_r,
        )?;
        ws.n_edges_r = edges_r.selected;
        let mut crop_img =
            CameraImage::new(ws.p.crop, self.config.crop.height, self.config.crop.width)?;
        let crop = preprocess_camera(camera.rgb, camera.width, camera.height, &mut crop_img)?;
        let edges_c = edge_pixels(
            crop_img.grey(),
            None,
            &cfg.camera_edges,
            ws.p.scratch,
            ws.p.edges_c,
        )?;
        ws.n_edges_c = edges_c.selected;
        Ok(FrontEnd {
            laser_ids,
            projection,
            wavelet,
            edges_r,
            edges_c,
            crop,
            intrinsics: camera.intrinsics,
        })
    }

    /// The window stage's estimate ([`crate::frontend::window`]) from the reflectance branch's
    /// dense map and the view head, over the LiDAR edge pixels the front end selected (the
    /// whole map). Writes `d_r` (overwritten by [`Self::match_features`] later).
    pub fn estimate_window(
        &self,
        ws: &mut Workspace<'_>,
        reflectance: &DenseDescriptors<'_>,
        head: &ViewHead<'_>,
    ) -> Result<WindowEstimate, RegisterError> {
        self.check_workspace(ws)?;
        let c = self.config.descriptor_dim;
        if head.dim() != c || reflectance.channels() != c {
            return Err(RegisterError::FeatureShape);
        }
        let nr = ws.n_edges_r;
        if nr == 0 {
            return Err(RegisterError::NoReflectanceEdges);
        }
        let edges = &ws.p.edges_r[..nr];
        sample_descriptors(reflectance, edges, &mut ws.p.desc_r[..nr * c])?;
        let w = self.config.projection.width;
        let est = estimate_window(
            head,
            edges,
            &ws.p.desc_r[..nr * c],
            self.config.window.width,
            w,
            ws.p.scratch,
        )?;
        Ok(est)
    }

    /// Selects the LiDAR edge pixels again, only inside `window`, at most
    /// `config.window.max_edges` of them (the map and index map of the last front end stay).
    pub fn select_window_edges(
        &self,
        ws: &mut Workspace<'_>,
        window: &AzimuthWindow,
    ) -> Result<EdgeStats, RegisterError> {
        self.check_workspace(ws)?;
        let cfg = &self.config;
        let (h, w) = (cfg.projection.height, cfg.projection.width);
        ws.n_edges_r = 0;
        ws.n_matches = 0;
        ws.n_corr = 0;
        let map = ReflectanceMap::new(ws.p.map, h, w)?;
        let index = IndexMap::new(ws.p.index, h, w)?;
        let edge_cfg = EdgeConfig {
            max_pixels: cfg.window.max_edges.min(cfg.max_reflectance_edges()),
            ..cfg.reflectance_edges
        };
        let stats = edge_pixels_in_window(
            map.grey(),
            Some(&index),
            window,
            &edge_cfg,
            ws.p.scratch,
            ws.p.edges_r,
        )?;
        ws.n_edges_r = stats.selected;
        Ok(stats)
    }

    /// Samples `d_r` and `d_c` at the edge pixels and runs the matching layer; returns the
    /// number of matches (also in [`Workspace::matches`], best score first, so that the
    /// correspondences built from them are in the order PROSAC draws from).
    pub fn match_features(
        &self,
        ws: &mut Workspace<'_>,
        features: &DenseFeatures<'_>,
        layer: &MatchingLayer<'_>,
    ) -> Result<usize, RegisterError> {
        self.check_workspace(ws)?;
        let c = self.config.descriptor_dim;
        if layer.dim() != c
            || features.reflectance.channels() != c
            || features.camera.channels() != c
        {
            return Err(RegisterError::FeatureShape);
        }
        ws.n_matches = 0;
        ws.n_corr = 0;
        let (nr, nc) = (ws.n_edges_r, ws.n_edges_c);
        if nr == 0 {
            return Err(RegisterError::NoReflectanceEdges);
        }
        if nc == 0 {
            return Err(RegisterError::NoCameraEdges);
        }
        sample_descriptors(
            &features.reflectance,
            &ws.p.edges_r[..nr],
            &mut ws.p.desc_r[..nr * c],
        )?;
        sample_descriptors(
            &features.camera,
            &ws.p.edges_c[..nc],
            &mut ws.p.desc_c[..nc * c],
        )?;
        let n = layer.match_in_place(
            ws.p.desc_r,
            nr,
            ws.p.desc_c,
            nc,
            ws.p.match_scratch,
            ws.p.match_index,
            ws.p.matches,
        )?;
        sort_by_score(&mut ws.p.matches[..n]);
        ws.n_matches = n;
        Ok(n)
    }

    /// Turns the matches into 3D-2D correspondences through the index map into `points` (the
    /// sweep as the pose should see it); returns their number.
    pub fn correspondences(
        &self,
        ws: &mut Workspace<'_>,
        points: &[[f32; 4]],
        front: &FrontEnd,
    ) -> Result<usize, RegisterError> {
        self.check_workspace(ws)?;
        let src = MatchSources {
            edges_r: &ws.p.edges_r[..ws.n_edges_r],
            edges_c: &ws.p.edges_c[..ws.n_edges_c],
            index: &ws.p.index[..self.config.map_len()],
            map_width: self.config.projection.width,
            points,
            crop: front.crop,
        };
        let n = build_correspondences(
            &src,
            &ws.p.matches[..ws.n_matches],
            ws.p.correspondences,
            ws.p.origin,
        );
        ws.n_corr = n;
        Ok(n)
    }

    /// EPnP + LO-RANSAC + LM on the workspace's correspondences with the full-resolution
    /// intrinsics; the inlier mask lands in [`Workspace::inliers`].
    pub fn estimate_pose(
        &self,
        ws: &mut Workspace<'_>,
        intrinsics: &Intrinsics,
    ) -> Result<RansacOutcome, RegisterError> {
        self.check_workspace(ws)?;
        let n = ws.n_corr;
        let out = ransac::estimate(
            &ws.p.correspondences[..n],
            intrinsics,
            &self.config.ransac,
            &mut ws.p.inliers[..n],
        )?;
        Ok(out)
    }

    /// Matching, correspondences and pose estimation in one call.
    pub fn back_end(
        &self,
        ws: &mut Workspace<'_>,
        points: &[[f32; 4]],
        front: &FrontEnd,
        features: &DenseFeatures<'_>,
        layer: &MatchingLayer<'_>,
    ) -> Result<Registration, RegisterError> {
        let matches = self.match_features(ws, features, layer)?;
        let correspondences = self.correspondences(ws, points, front)?;
        let ransac = self.estimate_pose(ws, &front.intrinsics)?;
        Ok(Registration {
            pose: ransac.pose,
            matches,
            correspondences,
            ransac,
        })
    }

    /// The whole frame when the features are already known (for example computed by an
    /// accelerator from the previous call's CNN inputs, or by an oracle): `front_end` then
    /// `back_end` on the same sweep.
    pub fn register(
        &self,
        ws: &mut Workspace<'_>,
        sweep: &Sweep<'_>,
        camera: &CameraFrame<'_>,
        features: &DenseFeatures<'_>,
        layer: &MatchingLayer<'_>,
    ) -> Result<Registration, RegisterError> {
        let front = self.front_end(ws, sweep, camera)?;
        self.back_end(ws, sweep.points, &front, features, layer)
    }
}

/// Best score first; equal scores by reflectance, then camera index, so the order is a function
/// of the match set alone.
fn sort_by_score(matches: &mut [Match]) {
    matches.sort_unstable_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.r.cmp(&b.r))
            .then(a.c.cmp(&b.c))
    });
}
