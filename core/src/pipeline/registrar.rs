//! [`Registrar`]: one frame from sweep and image to pose, every stage in one entry point.
//!
//! ```text
//! register(ws, frame, network, probe)
//!   FrontEnd:         sweep -> laser ids -> reflectance + index map -> wavelet -> O_r
//!                     image -> red, x0.5, crop 160 x 512             -> O_c
//!   Features:         network.run(map, crop, ...) -> D_r, D_c, matching weights, window source
//!   Window:           view head (or a known window) -> O_r again, inside it     (when named)
//!   Azimuth:          camera edge field, search for psi over the window or 360 deg (Config::prior)
//!   Prior:            EPnP + LM on (256 of) the pairs psi predicts -> T0 (a nominal: itself)
//!   Matching:         d_r, d_c sampled at O_r, O_c -> matching layer -> matches: in corridors
//!                     around T0's predictions (Config::prior.corridor_px); dense alone without
//!                     a prior
//!   (hypotheses)      no clear winner: Prior and the back end again for each of the search's
//!                     runners-up (Config::prior.hypotheses), dense beside them when
//!                     Config::prior.dense_when_weak; the highest merit goes on
//!   Correspondences:  matches -> 3D-2D through the index map into frame.posed
//!   Pose:             LO-RANSAC + LM -> pose (hypotheses: LM from the guide pose, else EPnP)
//!   Select:           the matching pose, if its edge score beats T0's; else T0     (with a prior)
//! ```
//!
//! **The stage sequence is here and only here.** [`Registrar::register_with`] runs the
//! [`Stage`]s in order and calls the caller's [`StageProbe`] around each (`enter`, `exit`) and
//! once between the correspondences and the pose (`on_correspondences`, the one place where a
//! caller may alter data between stages); [`Registrar::register`] is the same with [`NoProbe`].
//! The CNN runs wherever the deployment has it and reaches the sequence through
//! [`FeatureNetwork`] (tract on the host, recorded features in the firmware image, a callback
//! in the C ABI). A host times the stages with a probe that reads a clock, the firmware
//! simulator paints the stack; nothing here reads a clock. Each stage's body is one
//! `#[inline(never)]` method named after the stage (`stage_front_end`, `stage_features`,
//! `stage_window`, `stage_azimuth`, `stage_prior`, `stage_matching`, `stage_correspondences`,
//! `stage_pose`, `stage_select`), so an instruction
//! counter (the firmware simulator's callgrind run) attributes cost by symbol.
//!
//! `Frame::posed` is the sweep again because the index map holds point indices: for the
//! paper's evaluation protocol the caller projects the rotated sweep and the pose sees the
//! rotated *and translated* one. [`Registrar::front_end`] alone (the preprocessing, for dataset
//! building and inspection) is the one prefix of the sequence a caller may run by itself.

use crate::frontend::{
    edge_pixels, edge_pixels_in_window, estimate_window, preprocess_camera, project,
    recover_laser_ids_finite_later, sample_descriptors, wavelet_denoise, AzimuthWindow,
    CameraImage, DenseDescriptors, EdgeConfig, EdgeStats, IndexMap, ReflectanceMap, ViewHead,
    WindowEstimate,
};
use crate::geometry::Subset;
use crate::matching::{
    CorridorStats, Corridors, Descriptors, Match, MatchingLayer, ScoreKernel, SortedEdges,
};
use crate::pose::epnp;
use crate::pose::ransac::{self, RansacOutcome};
use crate::pose::refine::{refine_lm, LmConfig};
use crate::prior::search::{
    edge_score, nominal_estimate, nominal_turn, optical_azimuth, turned, MIN_RANGE_M,
};
use crate::prior::{
    search_azimuth, AzimuthCandidate, AzimuthEstimate, EdgeField, EdgePoints, LevelPoints,
    SearchRange,
};
use crate::{Correspondence, Intrinsics, Pose};
use nalgebra::Vector3;

use super::config::Config;
use super::correspondences::{build_correspondences, MatchSources};
use super::error::RegisterError;
use super::frame::{CameraFrame, DenseFeatures, Frame, Sweep, WindowSource};
use super::network::{FeatureNetwork, NetworkInputs, NetworkOutput};
use super::outcome::{
    Chosen, FrontEnd, Hypotheses, Hypothesis, PoseSource, PriorOutcome, Registration, WindowOutcome,
};
use super::stage::{NoProbe, Stage, StageProbe};
use super::workspace::Workspace;

/// The per-frame pipeline for one [`Config`].
#[derive(Clone, Copy)]
pub struct Registrar {
    config: Config,
    kernel: Option<&'static (dyn ScoreKernel + Sync)>,
}

impl core::fmt::Debug for Registrar {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Registrar")
            .field("config", &self.config)
            .field("kernel", &self.kernel.map(|k| k.name()))
            .finish()
    }
}

impl Registrar {
    /// A registrar for `config`, checked by [`Config::validate`].
    pub fn new(config: Config) -> Result<Self, RegisterError> {
        config.validate()?;
        Ok(Self {
            config,
            kernel: None,
        })
    }

    /// The same registrar with the matching layer's scores computed by `kernel` (for example a
    /// host's AVX-512 kernel; the matches are identical, only the speed differs).
    pub fn with_kernel(self, kernel: &'static (dyn ScoreKernel + Sync)) -> Self {
        Self {
            kernel: Some(kernel),
            ..self
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The one check of the workspace a frame makes, at its entry point: built (and its every
    /// buffer checked, [`Workspace::from_parts`]) for this registrar's `Config`. The stages
    /// then rely on it.
    fn check_workspace(&self, ws: &Workspace<'_>) -> Result<(), RegisterError> {
        if ws.config == self.config {
            Ok(())
        } else {
            Err(RegisterError::WorkspaceMismatch)
        }
    }

    /// The whole frame, every stage in order ([`Stage::ALL`]): the front end, the CNN through
    /// `network` ([`Stage::Features`]), the window stage when the network names a window
    /// source, then matching (with the network's weights and `Config::match_threshold`),
    /// correspondences through the index map into `frame.posed`, and LO-RANSAC + LM (hypotheses
    /// by LM from the guide pose when matching was guided, else by EPnP).
    ///
    /// A frame the rig prior finds no pose for ends with [`RegisterError::NoPrior`] unless
    /// `Config::prior.dense_when_weak` (then dense matching runs alone, the paper's pipeline).
    ///
    /// What each stage left stays in the workspace, also when a later stage fails:
    /// [`Workspace::front_end`], [`Workspace::window`], the edge pixels, matches,
    /// correspondences and inlier mask (of the hypothesis that went on when several were
    /// tested).
    pub fn register(
        &self,
        ws: &mut Workspace<'_>,
        frame: &Frame<'_>,
        network: &mut dyn FeatureNetwork,
    ) -> Result<Registration, RegisterError> {
        self.register_with(ws, frame, network, &mut NoProbe)
    }

    /// [`Registrar::register`] with `probe` around each stage, and its
    /// [`StageProbe::on_correspondences`] between the correspondences and the pose.
    pub fn register_with(
        &self,
        ws: &mut Workspace<'_>,
        frame: &Frame<'_>,
        network: &mut dyn FeatureNetwork,
        probe: &mut impl StageProbe,
    ) -> Result<Registration, RegisterError> {
        self.check_workspace(ws)?;
        ws.front = None;
        ws.window = None;
        ws.prior = None;
        ws.guided_descriptors = false;
        if frame.posed.len() != frame.sweep.points.len() {
            return Err(RegisterError::PosedSweepLength {
                points: frame.sweep.points.len(),
                posed: frame.posed.len(),
            });
        }
        // Intrinsics no stage can use: the caller's error, said before any stage runs.
        if !frame.camera.intrinsics.is_valid() {
            return Err(RegisterError::Pose(crate::PoseError::NonFinite));
        }
        let front = self.run_front_end(ws, &frame.sweep, &frame.camera, probe)?;
        let net = staged(probe, Stage::Features, || {
            self.stage_features(ws, &front, network)
        })?;
        let window = match &net.window {
            Some(source) => {
                let w = staged(probe, Stage::Window, || self.stage_window(ws, source))?;
                ws.window = Some(w);
                Some(w)
            }
            None => None,
        };
        let prior = if self.config.prior.enabled {
            let az = staged(probe, Stage::Azimuth, || {
                self.stage_azimuth(ws, frame.sweep.points, &front, window.as_ref())
            })?;
            match az {
                Some(az) => staged(probe, Stage::Prior, || {
                    self.stage_prior(ws, frame, &front, az)
                })?,
                None => None,
            }
        } else {
            None
        };
        ws.prior = prior;
        if self.config.prior.enabled && prior.is_none() && !self.config.prior.dense_when_weak {
            // An empty side says more than "no prior" (the search had nothing to lay).
            return Err(match (ws.n_edges_r, ws.n_edges_c) {
                (0, _) => RegisterError::NoReflectanceEdges,
                (_, 0) => RegisterError::NoCameraEdges,
                _ => RegisterError::NoPrior,
            });
        }
        let guide = prior.filter(|_| self.config.prior.corridor_px > 0.0);
        let (prior, back) = match self.matching_layer(&net) {
            Err(e) => (prior, Err(e)),
            Ok(layer) => {
                let m = BackEnd {
                    points: frame.posed,
                    front: &front,
                    features: &net.features,
                    layer: &layer,
                    guide: None,
                    max_iterations: None,
                    max_pairs: None,
                };
                match guide {
                    None => (prior, self.back_end_with(ws, &m, probe)),
                    Some(p) => {
                        let (p, r) = self.guided_hypotheses(ws, frame, &m, p, probe);
                        (Some(p), r)
                    }
                }
            }
        };
        let back = back.map(|r| Registration { window, ..r });
        match prior {
            None => back,
            Some(p) => staged(probe, Stage::Select, || {
                self.stage_select(ws, frame.posed, &front, window, p, back)
            }),
        }
    }

    /// Guided matching from the prior `p`; when the azimuth had no clear winner, the search's
    /// alternatives too ([`crate::prior::PriorConfig::hypotheses`]), each with its own prior
    /// pose and guided matching, and dense matching when `dense_when_weak` (it finds partners
    /// no prior looking the wrong way can). The result of the highest [`Hypothesis::merit`]
    /// goes on, with its prior (the estimate's for the dense run; ties stay with the one tested
    /// first: the estimate, then the alternatives best first, then dense). The leader's
    /// matches and correspondences are kept aside ([`Workspace::keep`]) while the next run
    /// overwrites them, and put back when it stays ahead, so that the workspace ends with the
    /// winner's.
    fn guided_hypotheses(
        &self,
        ws: &mut Workspace<'_>,
        frame: &Frame<'_>,
        m: &BackEnd<'_, '_>,
        p: PriorOutcome,
        probe: &mut impl StageProbe,
    ) -> (PriorOutcome, Result<Registration, RegisterError>) {
        let pc = &self.config.prior;
        let (r, h) = self.guided_back_end(ws, m, &p, probe);
        // A caller's error (features or weights that do not fit) ends the frame: every other
        // hypothesis would meet it too.
        let callers = matches!(&r, Err(e) if !e.is_no_pose_outcome());
        if callers || p.azimuth.confidence >= pc.min_confidence {
            return (p, r);
        }
        let mut tested = Hypotheses::default();
        tested.tested[0] = Some(h);
        let mut lead = Lead(p, r, h.merit(), Chosen::Azimuth(0));
        // Whether the workspace's buffers hold the leader's results (else the kept ones do).
        let mut live = true;
        let n = usize::from(pc.hypotheses).saturating_sub(1);
        // The runners-up's RANSAC and guided matching at their own caps.
        let runner_up = BackEnd {
            max_iterations: Some(pc.alternative_iterations),
            max_pairs: Some(pc.alternative_pairs),
            ..*m
        };
        for (k, alt) in p.azimuth.alternatives.iter().take(n).enumerate() {
            let Some(alt) = alt else { continue };
            // Aside before the prior stage overwrites the buffers.
            if let Err(e) = keep_if(ws, &mut live) {
                return (p, Err(e));
            }
            let Some(q) = self.alternative_prior(ws, frame, &runner_up, &p, *alt, probe) else {
                continue;
            };
            let (r, h) = self.guided_back_end(ws, &runner_up, &q, probe);
            tested.tested[k + 1] = Some(h);
            (lead, live) = lead.or(Lead(q, r, h.merit(), Chosen::Azimuth((k + 1) as u8)));
        }
        if pc.dense_when_weak {
            if let Err(e) = keep_if(ws, &mut live) {
                return (p, Err(e));
            }
            let (r, h) = self.dense_back_end(ws, m, &p, probe);
            tested.dense = Some(h);
            (lead, live) = lead.or(Lead(p, r, h.merit(), Chosen::Dense));
        }
        if !live {
            ws.restore_kept();
        }
        let Lead(mut q, r, _, chosen) = lead;
        tested.chosen = chosen;
        q.hypotheses = tested;
        (q, r)
    }

    /// The prior pose of alternative azimuth `alt` of `p`'s search (level), through
    /// [`Stage::Prior`]; `None` when it has too few pairs or a degenerate set.
    fn alternative_prior(
        &self,
        ws: &mut Workspace<'_>,
        frame: &Frame<'_>,
        m: &BackEnd<'_, '_>,
        p: &PriorOutcome,
        alt: AzimuthCandidate,
        probe: &mut impl StageProbe,
    ) -> Option<PriorOutcome> {
        let az = AzimuthEstimate {
            psi: alt.psi,
            score: alt.score,
            pitch: 0.0,
            roll: 0.0,
            ..p.azimuth
        };
        staged(probe, Stage::Prior, || {
            self.stage_prior(ws, frame, m.front, az)
        })
        .ok()
        .flatten()
    }

    /// Guided matching from `p`'s pose, and what it gave as a [`Hypothesis`].
    fn guided_back_end(
        &self,
        ws: &mut Workspace<'_>,
        m: &BackEnd<'_, '_>,
        p: &PriorOutcome,
        probe: &mut impl StageProbe,
    ) -> (Result<Registration, RegisterError>, Hypothesis) {
        let r = self.back_end_with(
            ws,
            &BackEnd {
                guide: Some(p.pose),
                ..*m
            },
            probe,
        );
        let h = self.hypothesis(ws, m, p, Some(p.azimuth.psi), &r);
        (r, h)
    }

    /// Dense matching (no guide), and what it gave as a [`Hypothesis`] (its `psi` the azimuth
    /// its pose looks along).
    fn dense_back_end(
        &self,
        ws: &mut Workspace<'_>,
        m: &BackEnd<'_, '_>,
        p: &PriorOutcome,
        probe: &mut impl StageProbe,
    ) -> (Result<Registration, RegisterError>, Hypothesis) {
        let r = self.back_end_with(ws, &BackEnd { guide: None, ..*m }, probe);
        let psi = r.as_ref().ok().map(|r| {
            let axis = r.pose.rotation.inverse() * Vector3::z();
            libm::atan2(axis.y, axis.x)
        });
        let h = self.hypothesis(ws, m, p, psi, &r);
        (r, h)
    }

    /// What a back-end run `r` (the one the workspace holds) from prior `p` gave.
    fn hypothesis(
        &self,
        ws: &Workspace<'_>,
        m: &BackEnd<'_, '_>,
        p: &PriorOutcome,
        psi: Option<f64>,
        r: &Result<Registration, RegisterError>,
    ) -> Hypothesis {
        let mut h = Hypothesis {
            psi,
            prior_score: p.score,
            inliers: 0,
            inlier_mass: 0.0,
            matching_score: None,
        };
        if let Ok(r) = r {
            h.inliers = r.ransac.map_or(0, |x| x.inliers);
            h.inlier_mass = inlier_mass(ws);
            h.matching_score = self.pose_edge_score(ws, m.points, m.front, &r.pose).ok();
        }
        h
    }

    /// `S(pose)` over the edge pixels' points in `points` against the camera edge field the
    /// azimuth stage left in the scratch.
    fn pose_edge_score(
        &self,
        ws: &Workspace<'_>,
        points: &[[f32; 4]],
        front: &FrontEnd,
        pose: &Pose,
    ) -> Result<f64, RegisterError> {
        let field = EdgeField::view(
            ws.p.scratch,
            self.config.crop.width,
            self.config.crop.height,
        )
        .ok_or(RegisterError::WorkspaceMismatch)?;
        let k_crop = front.crop.intrinsics(&front.intrinsics);
        Ok(edge_score(&self.edge_points(ws, points), pose, &k_crop, &field).0)
    }

    /// [`Stage::FrontEnd`] alone: laser ids, projection, wavelet filter and edge pixels of the
    /// sweep; camera preprocessing and edge pixels of the image. Leaves the CNN inputs in the
    /// workspace ([`Workspace::reflectance_map`], [`Workspace::camera_crop`]): for callers that
    /// want the preprocessing only (dataset building, inspection); a frame runs it inside
    /// [`Registrar::register`].
    pub fn front_end(
        &self,
        ws: &mut Workspace<'_>,
        sweep: &Sweep<'_>,
        camera: &CameraFrame<'_>,
    ) -> Result<FrontEnd, RegisterError> {
        self.front_end_with(ws, sweep, camera, &mut NoProbe)
    }

    /// [`Registrar::front_end`] with `probe` around the stage.
    pub fn front_end_with(
        &self,
        ws: &mut Workspace<'_>,
        sweep: &Sweep<'_>,
        camera: &CameraFrame<'_>,
        probe: &mut impl StageProbe,
    ) -> Result<FrontEnd, RegisterError> {
        self.check_workspace(ws)?;
        self.run_front_end(ws, sweep, camera, probe)
    }

    fn run_front_end(
        &self,
        ws: &mut Workspace<'_>,
        sweep: &Sweep<'_>,
        camera: &CameraFrame<'_>,
        probe: &mut impl StageProbe,
    ) -> Result<FrontEnd, RegisterError> {
        ws.front = None;
        ws.window = None;
        let front = staged(probe, Stage::FrontEnd, || {
            self.stage_front_end(ws, sweep, camera)
        })?;
        ws.front = Some(front);
        Ok(front)
    }

    /// The matching layer of the network's weights, with the configured threshold and the
    /// registrar's kernel.
    fn matching_layer<'s>(
        &self,
        net: &NetworkOutput<'s>,
    ) -> Result<MatchingLayer<'s>, RegisterError> {
        let layer = MatchingLayer::new(self.config.descriptor_dim, net.weights)?
            .with_threshold(self.config.match_threshold)?;
        Ok(match self.kernel {
            Some(k) => layer.with_kernel(k),
            None => layer,
        })
    }

    /// [`Stage::Matching`], [`Stage::Correspondences`] and [`Stage::Pose`]: `d_r` and `d_c`
    /// sampled at the edge pixels, the matching layer, 3D-2D correspondences through the index
    /// map into `points` (the sweep as the pose should see it), LO-RANSAC + LM with the
    /// full-resolution intrinsics (hypotheses from `guide`'s pose, else EPnP).
    #[inline(never)]
    fn back_end_with(
        &self,
        ws: &mut Workspace<'_>,
        m: &BackEnd<'_, '_>,
        probe: &mut impl StageProbe,
    ) -> Result<Registration, RegisterError> {
        let first = self.back_end_round(ws, m, m.guide.map(|t| (t, 0)), probe);
        let Some(_) = m.guide else {
            return first;
        };
        let mut best = first?;
        for round in 1..self.config.prior.corridor_rounds {
            match self.back_end_round(ws, m, Some((best.pose, round)), probe) {
                Ok(r) => best = r,
                Err(_) => break,
            }
        }
        Ok(best)
    }

    /// One round of the back end: matching (guided by `guide`'s pose in its round's corridors,
    /// else dense), correspondences, pose.
    fn back_end_round(
        &self,
        ws: &mut Workspace<'_>,
        m: &BackEnd<'_, '_>,
        guide: Option<(Pose, u8)>,
        probe: &mut impl StageProbe,
    ) -> Result<Registration, RegisterError> {
        let (points, front) = (m.points, m.front);
        let (matches, corridors) =
            staged(probe, Stage::Matching, || self.stage_matching(ws, m, guide))?;
        let correspondences = staged(probe, Stage::Correspondences, || {
            self.stage_correspondences(ws, points, front)
        })?;
        probe.on_correspondences(ws.correspondences_mut());
        let ransac = staged(probe, Stage::Pose, || {
            self.stage_pose(ws, &front.intrinsics, guide.map(|g| g.0), m.max_iterations)
        })?;
        Ok(Registration {
            pose: ransac.pose,
            source: PoseSource::Matching,
            front: *front,
            window: None,
            prior: None,
            matches,
            corridors,
            correspondences,
            ransac: Some(ransac),
        })
    }

    /// The body of [`Stage::Features`]: the network on the front end's outputs.
    #[inline(never)]
    fn stage_features<'s>(
        &self,
        ws: &Workspace<'_>,
        front: &FrontEnd,
        network: &'s mut dyn FeatureNetwork,
    ) -> Result<NetworkOutput<'s>, RegisterError> {
        let inputs = NetworkInputs {
            config: &self.config,
            reflectance_map: ws.reflectance_map(),
            index_map: ws.index_map(),
            camera_crop: ws.camera_crop(),
            reflectance_edges: ws.reflectance_edges(),
            camera_edges: ws.camera_edges(),
            front,
        };
        network.run(&inputs)
    }

    /// The body of [`Stage::FrontEnd`].
    #[inline(never)]
    fn stage_front_end(
        &self,
        ws: &mut Workspace<'_>,
        sweep: &Sweep<'_>,
        camera: &CameraFrame<'_>,
    ) -> Result<FrontEnd, RegisterError> {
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
        // Finiteness is the projection's test (it reads every point anyway).
        let laser_ids =
            recover_laser_ids_finite_later(sweep.points, sweep.rings, &cfg.laser_ids, ids)?;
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

    /// The body of [`Stage::Window`].
    #[inline(never)]
    fn stage_window(
        &self,
        ws: &mut Workspace<'_>,
        source: &WindowSource<'_>,
    ) -> Result<WindowOutcome, RegisterError> {
        let (window, confidence) = match source {
            WindowSource::Head { reflectance, head } => {
                let est = self.view_head_window(ws, reflectance, head)?;
                (est.window, est.confidence)
            }
            WindowSource::Known(window) => (*window, 1.0),
        };
        let used = confidence >= self.config.window.min_confidence;
        let edges = if used {
            Some(self.select_window_edges(ws, &window)?)
        } else {
            None
        };
        Ok(WindowOutcome {
            window,
            confidence,
            used,
            edges,
        })
    }

    /// The view head's window ([`crate::frontend::window`]) from the reflectance branch's dense
    /// map, over the LiDAR edge pixels the front end selected (the whole map). Writes `d_r`.
    fn view_head_window(
        &self,
        ws: &mut Workspace<'_>,
        reflectance: &DenseDescriptors<'_>,
        head: &ViewHead<'_>,
    ) -> Result<WindowEstimate, RegisterError> {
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
    fn select_window_edges(
        &self,
        ws: &mut Workspace<'_>,
        window: &AzimuthWindow,
    ) -> Result<EdgeStats, RegisterError> {
        let cfg = &self.config;
        let (h, w) = (cfg.projection.height, cfg.projection.width);
        ws.n_edges_r = 0;
        ws.n_matches = 0;
        ws.n_corr = 0;
        let map = ReflectanceMap::new(ws.p.map, h, w)?;
        let index = IndexMap::new(ws.p.index, h, w)?;
        let edge_cfg = EdgeConfig {
            // At most `N_r`: `Config::validate` holds it.
            max_pixels: cfg.window.max_edges,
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

    /// The LiDAR edge pixels with the points of `points` behind them.
    fn edge_points<'w>(&self, ws: &'w Workspace<'_>, points: &'w [[f32; 4]]) -> EdgePoints<'w> {
        EdgePoints {
            edges: ws.reflectance_edges(),
            index: ws.index_map(),
            map_width: self.config.projection.width,
            points,
        }
    }

    /// The body of [`Stage::Azimuth`]: the camera edge field (in the shared scratch, where it
    /// stays until [`Stage::Select`]) and the search for `psi`, pitch and roll on the points
    /// the map shows; over the window the window stage used (plus the margin), else the full
    /// circle. `None` when no direction sees `Config::prior.min_points` edge pixels. With a
    /// nominal extrinsic (`Config::prior.nominal`) no search: its own azimuth
    /// ([`nominal_estimate`]).
    #[inline(never)]
    fn stage_azimuth(
        &self,
        ws: &mut Workspace<'_>,
        points: &[[f32; 4]],
        front: &FrontEnd,
        window: Option<&WindowOutcome>,
    ) -> Result<Option<AzimuthEstimate>, RegisterError> {
        let cfg = &self.config;
        let (cw, ch) = (cfg.crop.width, cfg.crop.height);
        EdgeField::build(
            ws.p.scratch,
            cw,
            ch,
            &ws.p.edges_c[..ws.n_edges_c],
            cfg.prior.field_radius_px,
        )?;
        let field =
            EdgeField::view(ws.p.scratch, cw, ch).ok_or(RegisterError::WorkspaceMismatch)?;
        let k_crop = front.crop.intrinsics(&front.intrinsics);
        if let Some(t) = &cfg.prior.nominal {
            let pts = self.edge_points(ws, points);
            let d = nominal_turn(&pts, t, &k_crop, &field, &cfg.prior);
            return Ok(Some(nominal_estimate(&pts, &turned(t, d), &k_crop, &field)));
        }
        let range = match window {
            Some(w) if w.used => {
                let mw = cfg.projection.width as f64;
                let yaw = (2.0 * f64::from(w.window.centre()) / mw - 1.0) * core::f64::consts::PI;
                let half = f64::from(cfg.prior.window_margin_deg).to_radians();
                SearchRange::Around {
                    centre: -yaw,
                    half_width: half,
                    // The confidence over the whole window plus the margin, as when the
                    // search covered it: is this peak alone in all the window could mean?
                    context: w.window.width as f64 / mw * core::f64::consts::PI + half,
                }
            }
            _ => SearchRange::Full,
        };
        // The matching scratch is free until this frame's first guided run. The points are
        // built from the workspace's fields (not `edge_points`, which borrows all of it) so
        // that the scratch can be lent beside them.
        ws.guided_descriptors = false;
        let pts = EdgePoints {
            edges: &ws.p.edges_r[..ws.n_edges_r],
            index: &ws.p.index[..cfg.map_len()],
            map_width: cfg.projection.width,
            points,
        };
        let level = LevelPoints::pack(&pts, ws.p.match_scratch, ws.p.match_index)
            .ok_or(RegisterError::WorkspaceMismatch)?;
        Ok(search_azimuth(
            &pts, &level, &k_crop, &field, range, &cfg.prior,
        ))
    }

    /// The body of [`Stage::Prior`]: the pairs the azimuth predicts (the point as the pose sees
    /// it, the full-resolution pixel of the sensor-centred point under the estimate's rotation)
    /// in the correspondence buffer, then EPnP + LM on at most [`PRIOR_POSE_PAIRS`] of them,
    /// evenly spaced. `None` when too few pairs or a degenerate set. With a nominal extrinsic
    /// (`Config::prior.nominal`) the prior pose is
    /// that one, scored.
    #[inline(never)]
    fn stage_prior(
        &self,
        ws: &mut Workspace<'_>,
        frame: &Frame<'_>,
        front: &FrontEnd,
        az: AzimuthEstimate,
    ) -> Result<Option<PriorOutcome>, RegisterError> {
        if let Some(nominal) = self.config.prior.nominal {
            ws.n_matches = 0;
            ws.n_corr = 0;
            // The turn the azimuth stage found: the estimate's azimuth against the nominal's.
            let t = turned(&nominal, az.psi - optical_azimuth(&nominal));
            let score = self.pose_edge_score(ws, frame.posed, front, &t)?;
            return Ok(Some(PriorOutcome {
                azimuth: az,
                pose: t,
                pairs: 0,
                score,
                matching_score: None,
                hypotheses: Hypotheses::default(),
            }));
        }
        let rot = Pose::new(az.rotation(), Vector3::zeros());
        let k = front.intrinsics;
        let k_crop = front.crop.intrinsics(&k);
        let cap = ws.p.correspondences.len();
        let mut n = 0;
        let pts = EdgePoints {
            edges: &ws.p.edges_r[..ws.n_edges_r],
            index: &ws.p.index[..self.config.map_len()],
            map_width: self.config.projection.width,
            points: frame.sweep.points,
        };
        for (i, x) in pts.iter() {
            if n == cap {
                break;
            }
            let c = rot.transform(&x);
            if x.norm_squared() < MIN_RANGE_M * MIN_RANGE_M || c.z <= MIN_RANGE_M * 0.5 {
                continue;
            }
            let Some(px) = k_crop.project(&c) else {
                continue;
            };
            let inside = (-0.5..front.crop.width as f64 - 0.5).contains(&px[0])
                && (-0.5..front.crop.height as f64 - 0.5).contains(&px[1]);
            let (Some(full), Some(p)) = (k.project(&c), frame.posed.get(i)) else {
                continue;
            };
            if !inside {
                continue;
            }
            ws.p.correspondences[n] =
                Correspondence::new([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])], full);
            n += 1;
        }
        ws.n_matches = 0;
        ws.n_corr = 0;
        if n < self.config.prior.min_points {
            return Ok(None);
        }
        let corr = evenly_spaced(&mut ws.p.correspondences[..n], PRIOR_POSE_PAIRS);
        let Ok(init) = epnp::solve(corr, Subset::All, &k) else {
            return Ok(None);
        };
        let pose = refine_lm(corr, Subset::All, &k, &init.pose, &LmConfig::DEFAULT)
            .map_or(init.pose, |r| r.pose);
        let score = self.pose_edge_score(ws, frame.posed, front, &pose)?;
        Ok(Some(PriorOutcome {
            azimuth: az,
            pose,
            pairs: n,
            score,
            matching_score: None,
            hypotheses: Hypotheses::default(),
        }))
    }

    /// The body of [`Stage::Select`]: the matching pose replaces the prior when its edge
    /// score over the posed points beats the prior's by `Config::prior.replace_factor`, or
    /// when the azimuth search had no clear winner (`Config::prior.min_confidence`); a frame
    /// whose matching found no pose ([`RegisterError::is_no_pose_outcome`]) keeps the prior,
    /// and any other back-end error (a caller's) is returned.
    #[inline(never)]
    fn stage_select(
        &self,
        ws: &mut Workspace<'_>,
        posed: &[[f32; 4]],
        front: &FrontEnd,
        window: Option<WindowOutcome>,
        mut prior: PriorOutcome,
        back: Result<Registration, RegisterError>,
    ) -> Result<Registration, RegisterError> {
        let from_prior =
            |prior: PriorOutcome, m: usize, corridors, c: usize, ransac| Registration {
                pose: prior.pose,
                source: PoseSource::Prior,
                front: *front,
                window,
                prior: Some(prior),
                matches: m,
                corridors,
                correspondences: c,
                ransac,
            };
        let r = match back {
            // A caller's error (features or weights that do not fit) is reported, not covered
            // by the prior.
            Err(e) if !e.is_no_pose_outcome() => return Err(e),
            Err(_) => from_prior(prior, ws.n_matches, None, ws.n_corr, None),
            Ok(r) => {
                let s1 = self.pose_edge_score(ws, posed, front, &r.pose)?;
                prior.matching_score = Some(s1);
                let margin =
                    libm::fabs(prior.score) * f64::from(self.config.prior.replace_factor - 1.0);
                let weak = prior.azimuth.confidence < self.config.prior.min_confidence;
                if weak || s1 > prior.score + margin {
                    Registration {
                        prior: Some(prior),
                        ..r
                    }
                } else {
                    from_prior(prior, r.matches, r.corridors, r.correspondences, r.ransac)
                }
            }
        };
        ws.prior = Some(prior);
        Ok(r)
    }

    /// The body of [`Stage::Matching`]: guided in corridors around `guide`'s pose (its round),
    /// else dense. Either samples `d_r` and `d_c` at the edge pixels and runs the matching
    /// layer; returns the number of matches (also in [`Workspace::matches`], best score first,
    /// so that the correspondences built from them are in the order PROSAC draws from).
    #[inline(never)]
    fn stage_matching(
        &self,
        ws: &mut Workspace<'_>,
        m: &BackEnd<'_, '_>,
        guide: Option<(Pose, u8)>,
    ) -> Result<(usize, Option<CorridorStats>), RegisterError> {
        match guide {
            Some((t, round)) => self.match_guided(ws, m, &t, round),
            None => self.match_dense(ws, m.features, m.layer).map(|n| (n, None)),
        }
    }

    /// The checks both matchings start with (the workspace, the features' and the layer's
    /// width, both edge sets non-empty); clears the matches and correspondences and returns
    /// `(N_r, N_c, C)`.
    fn matching_inputs(
        &self,
        ws: &mut Workspace<'_>,
        features: &DenseFeatures<'_>,
        layer: &MatchingLayer<'_>,
    ) -> Result<(usize, usize, usize), RegisterError> {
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
        Ok((nr, nc, c))
    }

    /// Dense matching (the paper's): every LiDAR edge pixel against every camera edge pixel.
    /// Not inlined, so that its stack frame and the guided one's are not merged into
    /// [`Stage::Matching`]'s (the firmware's stack budget).
    #[inline(never)]
    fn match_dense(
        &self,
        ws: &mut Workspace<'_>,
        features: &DenseFeatures<'_>,
        layer: &MatchingLayer<'_>,
    ) -> Result<usize, RegisterError> {
        let (nr, nc, c) = self.matching_inputs(ws, features, layer)?;
        ws.guided_descriptors = false;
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

    /// [`Stage::Matching`] with a pose `t0` (guided matching; the prior pose in round 0, the
    /// previous round's pose after it): sorts the camera edge pixels by row (the corridor
    /// search's order), samples `d_r` and `d_c`, and matches each LiDAR edge pixel only against
    /// the camera edge pixels within the round's radius
    /// ([`crate::prior::PriorConfig::corridor_radius`]) of the crop pixel `t0` predicts for the
    /// point behind it ([`MatchingLayer::match_in_corridors`]); the matches land best score
    /// first.
    #[inline(never)]
    fn match_guided(
        &self,
        ws: &mut Workspace<'_>,
        m: &BackEnd<'_, '_>,
        t0: &Pose,
        round: u8,
    ) -> Result<(usize, Option<CorridorStats>), RegisterError> {
        let f = m.features;
        let (nr, nc, c) = self.matching_inputs(ws, f, m.layer)?;
        let reused = ws.guided_descriptors;
        let edges_c = SortedEdges::sort(&mut ws.p.edges_c[..nc]);
        let edges_r = &ws.p.edges_r[..nr];
        let descriptors = if reused {
            Descriptors::Reused
        } else {
            sample_descriptors(&f.reflectance, edges_r, &mut ws.p.desc_r[..nr * c])?;
            sample_descriptors(&f.camera, edges_c.pixels(), &mut ws.p.desc_c[..nc * c])?;
            Descriptors::Raw
        };
        let k_crop = m.front.crop.intrinsics(&m.front.intrinsics);
        let pts = EdgePoints {
            edges: edges_r,
            index: &ws.p.index[..self.config.map_len()],
            map_width: self.config.projection.width,
            points: m.points,
        };
        let predict = |i: usize| -> Option<[f32; 2]> {
            let x = pts.point(i)?;
            let cam = t0.transform(&x);
            if cam.z <= MIN_RANGE_M * 0.5 {
                return None;
            }
            k_crop.project(&cam).map(|p| [p[0] as f32, p[1] as f32])
        };
        let corridors = Corridors {
            radius_px: self.config.prior.corridor_radius(round),
            distance_weight: self.config.prior.corridor_distance_weight,
            max_pairs: m.max_pairs.map_or(self.config.prior.corridor_pairs, |p| {
                p.min(self.config.prior.corridor_pairs)
            }) as usize,
            max_rows: self.config.prior.corridor_rows as usize,
            predict: &predict,
        };
        let stats = m.layer.match_in_corridors(
            ws.p.desc_r,
            nr,
            edges_c,
            ws.p.desc_c,
            &corridors,
            descriptors,
            ws.p.match_scratch,
            ws.p.match_index,
            ws.p.matches,
        );
        // Whatever the call did to the buffers, only a completed run leaves them reusable.
        ws.guided_descriptors = stats.is_ok();
        let stats = stats?;
        let n = stats.matches;
        sort_by_score(&mut ws.p.matches[..n]);
        ws.n_matches = n;
        Ok((n, Some(stats)))
    }

    /// The body of [`Stage::Correspondences`]: the matches to 3D-2D correspondences through the
    /// index map into `points` (the sweep as the pose should see it); returns their number.
    #[inline(never)]
    fn stage_correspondences(
        &self,
        ws: &mut Workspace<'_>,
        points: &[[f32; 4]],
        front: &FrontEnd,
    ) -> Result<usize, RegisterError> {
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

    /// The body of [`Stage::Pose`]: LO-RANSAC + LM on the workspace's correspondences with the
    /// full-resolution intrinsics, its hypotheses from the guide pose the matching was guided by
    /// (when there is one and [`RansacConfig::hypotheses`](ransac::RansacConfig::hypotheses)
    /// says so), else by EPnP; the inlier mask lands in [`Workspace::inliers`].
    #[inline(never)]
    fn stage_pose(
        &self,
        ws: &mut Workspace<'_>,
        intrinsics: &Intrinsics,
        guide: Option<Pose>,
        max_iterations: Option<u32>,
    ) -> Result<RansacOutcome, RegisterError> {
        let n = ws.n_corr;
        let mut cfg = self.config.ransac;
        if let Some(cap) = max_iterations {
            cfg.max_iterations = cfg.max_iterations.min(cap);
        }
        let out = ransac::estimate_near(
            &ws.p.correspondences[..n],
            intrinsics,
            &cfg,
            guide.as_ref(),
            &mut ws.p.inliers[..n],
            ws.p.ransac_columns,
        )?;
        Ok(out)
    }
}

/// What the back end runs on: the posed points, the front end's outcome, the network's
/// features, the matching layer, and the prior pose when the matching is guided.
#[derive(Clone, Copy)]
struct BackEnd<'a, 'l> {
    points: &'a [[f32; 4]],
    front: &'a FrontEnd,
    features: &'a DenseFeatures<'l>,
    layer: &'a MatchingLayer<'l>,
    guide: Option<Pose>,
    /// RANSAC's iteration cap when below the configuration's (an azimuth's runner-up).
    max_iterations: Option<u32>,
    /// Guided matching's pair budget when below the configuration's (an azimuth's runner-up).
    max_pairs: Option<u32>,
}

/// A tested hypothesis: its prior, its back end's result, its merit, which it is.
struct Lead(
    PriorOutcome,
    Result<Registration, RegisterError>,
    f64,
    Chosen,
);

impl Lead {
    /// `self`, unless `other` has a strictly higher merit (ties stay with `self`); and whether
    /// `other` (the run just made, whose results the workspace holds) took the lead.
    fn or(self, other: Lead) -> (Lead, bool) {
        if other.2 > self.2 {
            (other, true)
        } else {
            (self, false)
        }
    }
}

/// Keeps the workspace's back-end results aside when they are the leader's (`live`); after
/// it, the buffers are free for the next run (`live` false).
fn keep_if(ws: &mut Workspace<'_>, live: &mut bool) -> Result<(), RegisterError> {
    if *live {
        ws.keep()?;
        *live = false;
    }
    Ok(())
}

/// The sum of the match probabilities of the workspace's RANSAC inliers.
fn inlier_mass(ws: &Workspace<'_>) -> f64 {
    let n = ws.n_corr;
    ws.p.inliers[..n]
        .iter()
        .zip(&ws.p.origin[..n])
        .filter(|(&inlier, _)| inlier)
        .filter_map(|(_, &o)| ws.p.matches.get(o as usize))
        .map(|m| f64::from(m.score))
        .sum()
}

/// Runs `body` as `stage`: `probe.enter`, the stage, `probe.exit` (also when it fails).
#[inline(always)]
fn staged<T>(probe: &mut impl StageProbe, stage: Stage, body: impl FnOnce() -> T) -> T {
    probe.enter(stage);
    let out = body();
    probe.exit(stage);
    out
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

/// The prior pose is solved on at most this many of the predicted pairs, evenly spaced
/// through them. The pairs are exact (a point and its own pixel under the azimuth's rotation),
/// so any few dozen in general position give the same pose; 256 keep it to rounding while
/// EPnP and LM cost a twelfth of what all 3000 did (the firmware's `worst-prior`: three prior
/// poses on about 3000 pairs each, 31.2 M instructions).
pub const PRIOR_POSE_PAIRS: usize = 256;

/// Moves every `ceil(len / most)`-th item of `items` to its front and returns those (all of
/// them when there are at most `most`).
fn evenly_spaced<T: Copy>(items: &mut [T], most: usize) -> &[T] {
    let step = items.len().div_ceil(most.max(1)).max(1);
    let mut kept = 0;
    for i in (0..items.len()).step_by(step) {
        items[kept] = items[i];
        kept += 1;
    }
    &items[..kept]
}
