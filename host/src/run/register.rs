//! One KITTI-style frame through the whole pipeline, with the paper's perturbation protocol and
//! per-stage timings: the engine behind `eepnet register` and the oracle tests.

use std::time::Instant;

use anyhow::{bail, Context, Result};
use eepnet_core::frontend::{
    centred_on, circular_mean_column, sample_descriptors, AzimuthWindow, CameraCrop,
    DenseDescriptors, DescriptorLayout, EdgePixel, ViewHead,
};
use eepnet_core::geometry::MIN_DEPTH_M;
use eepnet_core::pipeline::{
    CameraFrame, Chosen, Config, DenseFeatures, FeatureNetwork, Frame, FrontEnd, Hypothesis,
    NetworkInputs, NetworkOutput, PoseSource, PriorOutcome, RegisterError, Registrar, Registration,
    Stage, StageProbe, Sweep, WindowSource, Workspace,
};
use eepnet_core::prior::search::CANDIDATES;
use eepnet_core::protocol::metrics::RegistrationError;
use eepnet_core::protocol::Perturbation;
use eepnet_core::rng::SplitMix64;
use eepnet_core::{Intrinsics, Pose};
use nalgebra::Vector3;

use crate::run::network::Network;
use crate::run::oracle::{oracle_features, oracle_weights, OracleScene};
use crate::run::timing::{ms_since, StageClock, StageTimings};
use crate::run::workspace::HostWorkspace;
use eepnet_io::dataset::Sample;
use eepnet_io::kitti::KittiFrame;
use eepnet_io::matching_input::MatchingInput;
use std::sync::Arc;

/// Where the dense descriptors come from.
#[derive(Debug, Clone)]
pub enum FeatureSource {
    /// Ground-truth position codes ([`crate::run::oracle`]).
    Oracle,
    /// The CNN ([`crate::run::network`]), loaded once and shared by every worker.
    Model(Arc<Network>),
}

/// How to run a frame.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Camera 2 (left colour, P2) or 3 (right colour, P3); used by [`run_frame`] only (a
    /// [`Sample`] has its camera chosen when loaded).
    pub camera: usize,
    /// Seed of the paper's perturbation; `None` registers the frame as recorded.
    pub perturb_seed: Option<u64>,
    /// Replace this share of the correspondences by random pixels before RANSAC (a robustness
    /// check), with this seed.
    pub corrupt: Option<(f64, u64)>,
    /// The features.
    pub features: FeatureSource,
    /// Whether and how the LiDAR edge pixels are spent inside the azimuth window the camera
    /// sees (`eepnet_core::frontend::window`).
    pub window: WindowMode,
    /// Keep the matching layer's inputs of the frame (its weights and the descriptors sampled at
    /// the edge pixels) in [`FrameOutcome::matching_input`], for `register --dump-matching`.
    pub keep_matching_input: bool,
}

impl RunOptions {
    /// The paper's protocol on camera 2: the perturbation drawn from `seed`, no corruption, no
    /// window.
    pub fn perturbed(features: FeatureSource, seed: u64) -> Self {
        Self {
            camera: 2,
            perturb_seed: Some(seed),
            corrupt: None,
            features,
            window: WindowMode::Off,
            keep_matching_input: false,
        }
    }
}

/// The window stage of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WindowMode {
    /// The whole map, as the paper.
    #[default]
    Off,
    /// The window the network's view head picks; the whole map when its confidence is below
    /// `Config::window.min_confidence`.
    Model,
    /// The true window from the ground truth (a ceiling for the learned one; a check, not the
    /// product).
    Oracle,
}

/// What the window stage did in a frame.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct WindowReport {
    /// The mode asked for.
    pub mode: WindowMode,
    /// Whether the edges were selected inside the window (false: low confidence, whole map).
    pub used: bool,
    /// First column and width of the window.
    pub start: usize,
    /// Columns.
    pub width: usize,
    /// The view head's confidence (1 for the oracle).
    pub confidence: f32,
    /// Columns between the window's centre and the oracle window's, when the ground truth is
    /// known.
    pub error_columns: Option<f32>,
    /// LiDAR edge pixels selected for matching.
    pub edges: usize,
}

/// What a frame gave.
#[derive(Debug, Clone)]
pub struct FrameOutcome {
    /// Ground-truth LiDAR (as given to the pose) -> camera, when the calibration is known.
    pub gt: Option<Pose>,
    /// The extrinsic a user had before registering: the recorded calibration, applied to the
    /// sweep as given to the pose (off by the perturbation when there is one).
    pub input: Option<Pose>,
    /// The perturbation drawn, if any.
    pub perturbation: Option<Perturbation>,
    /// Front-end statistics, when the front end ran.
    pub front: Option<FrontEnd>,
    /// Matches and correspondences found (0 when the stage did not run).
    pub matches: usize,
    /// Correspondences handed to RANSAC.
    pub correspondences: usize,
    /// Of those, the ones within the RANSAC threshold of their ground-truth projection, when the
    /// ground truth is known: the inliers a perfect RANSAC would find (a diagnostic of the
    /// features; RANSAC itself never sees the ground truth).
    pub true_correspondences: Option<usize>,
    /// The frame's pose, or why the frame failed.
    pub result: std::result::Result<FramePose, RegisterError>,
    /// The rig prior, when it ran and found a direction.
    pub prior: Option<PriorReport>,
    /// Errors against `gt` when a pose came out.
    pub error: Option<RegistrationError>,
    /// The window stage, when it ran.
    pub window: Option<WindowReport>,
    /// LiDAR edge pixels handed to the matcher whose points the camera sees (ground truth
    /// known): the ones that can have a partner.
    pub edges_in_view: Option<usize>,
    /// Per-stage timings: the core's stages as its sequence ran them, the features and the
    /// whole frame.
    pub timings_ms: StageTimings,
    /// The matching layer's inputs, when [`RunOptions::keep_matching_input`] asked for them and
    /// the frame reached the matching stage.
    pub matching_input: Option<MatchingInput>,
}

/// A frame's pose and which stage produced it, with RANSAC's figures when it ran and found a
/// pose (zeros otherwise; also when the prior was kept over RANSAC's pose, the figures are
/// RANSAC's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramePose {
    /// LiDAR (as posed) -> camera.
    pub pose: Pose,
    /// Which stage produced it.
    pub source: PoseSource,
    /// RANSAC inliers (0 without a RANSAC pose).
    pub inliers: usize,
    /// RMS reprojection error of those inliers, pixels (0 without).
    pub rms_px: f64,
    /// RANSAC iterations (0 without).
    pub iterations: u32,
    /// What the guided matching did (its last round), when it ran.
    pub corridors: Option<eepnet_core::matching::CorridorStats>,
}

impl FrameOutcome {
    /// A frame's outcome with its ground truth, input extrinsic, perturbation and result; the
    /// stages' figures empty until filled.
    fn new(
        gt: Option<Pose>,
        input: Option<Pose>,
        perturbation: Option<Perturbation>,
        result: std::result::Result<FramePose, RegisterError>,
    ) -> Self {
        Self {
            gt,
            input,
            perturbation,
            front: None,
            matches: 0,
            correspondences: 0,
            true_correspondences: None,
            result,
            prior: None,
            error: None,
            window: None,
            edges_in_view: None,
            timings_ms: StageTimings::default(),
            matching_input: None,
        }
    }
}

impl FramePose {
    fn of(r: &Registration) -> Self {
        Self {
            pose: r.pose,
            source: r.source,
            inliers: r.ransac.map_or(0, |x| x.inliers),
            rms_px: r.ransac.map_or(0.0, |x| x.rms_px),
            iterations: r.ransac.map_or(0, |x| x.iterations),
            corridors: r.corridors,
        }
    }
}

/// The name of a pose's source in reports (`prior`, `matching`).
pub fn source_name(s: PoseSource) -> &'static str {
    match s {
        PoseSource::Prior => "prior",
        PoseSource::Matching => "matching",
    }
}

/// What the rig prior gave a frame, for reports.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PriorReport {
    /// The prior pose `T0` (LiDAR as posed -> camera).
    #[serde(skip)]
    pub pose: Pose,
    /// The camera azimuth found, degrees (LiDAR frame as the map shows it).
    pub psi_deg: f64,
    /// Pitch found, degrees.
    pub pitch_deg: f64,
    /// Roll found, degrees.
    pub roll_deg: f64,
    /// The search's confidence, 0..1.
    pub confidence: f32,
    /// Whether the full circle was searched (no usable window).
    pub full_circle: bool,
    /// LiDAR edge pixels in view at the estimate.
    pub in_view: usize,
    /// The azimuth's standardised edge score (0: chance; `AzimuthEstimate::standing`).
    pub standing: f64,
    /// Whether the level prior is doubtful (`standing` below
    /// `eepnet_core::prior::search::LEVEL_DOUBT_STANDING`): the camera may be pitched or rolled
    /// beyond the tolerance, or the azimuth wrong.
    pub level_doubtful: bool,
    /// Edge score of `T0`.
    pub score: f64,
    /// Edge score of the matching pose, when there was one.
    pub matching_score: Option<f64>,
    /// Errors of `T0` against the ground truth, when known.
    #[serde(skip)]
    pub error: Option<RegistrationError>,
    /// `T0`'s RRE against the ground truth, degrees.
    pub rre_deg: Option<f64>,
    /// `T0`'s RTE, metres.
    pub rte_m: Option<f64>,
    /// `T0`'s geodesic rotation error, degrees.
    pub geodesic_deg: Option<f64>,
    /// Signed azimuth error against the ground truth's optical axis, degrees.
    pub psi_error_deg: Option<f64>,
    /// `T0`'s rotation error in the camera's axes ([`rotation_error_camera_deg`]).
    pub rotation_error_camera_deg: Option<[f64; 3]>,
    /// The azimuth hypotheses' guided runs (`PriorConfig::hypotheses`; the estimate first;
    /// empty slots `null`): only when the azimuth had no clear winner.
    pub hypotheses: [Option<HypothesisReport>; CANDIDATES],
    /// The dense run tested beside them (`PriorConfig::dense_when_weak`).
    pub dense_hypothesis: Option<HypothesisReport>,
    /// Which went on: the index in `hypotheses`, or `"dense"`; `null` when none was tested.
    pub chosen_hypothesis: Option<ChosenReport>,
}

/// One azimuth hypothesis a frame tested ([`eepnet_core::pipeline::Hypothesis`]), for reports.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct HypothesisReport {
    /// Its azimuth, degrees (`null`: the dense run found no pose).
    pub psi_deg: Option<f64>,
    /// Signed error against the ground truth's optical axis, degrees.
    pub psi_error_deg: Option<f64>,
    /// Edge score of its prior pose.
    pub prior_score: f64,
    /// RANSAC inliers of its guided matching.
    pub inliers: usize,
    /// Their summed match probability.
    pub inlier_mass: f64,
    /// What the hypotheses are compared by (`Hypothesis::merit`).
    pub merit: f64,
    /// Edge score of its matching pose.
    pub matching_score: Option<f64>,
}

/// Which hypothesis went on, for reports: its index, or `"dense"`.
#[derive(Debug, Clone, Copy, serde::Serialize)]
#[serde(untagged)]
pub enum ChosenReport {
    /// Index in `PriorReport::hypotheses`.
    Azimuth(u8),
    /// The dense run (the string `"dense"`).
    Dense(&'static str),
}

impl HypothesisReport {
    fn of(h: &Hypothesis, gt: Option<&Pose>) -> Self {
        Self {
            psi_deg: h.psi.map(f64::to_degrees),
            psi_error_deg: h.psi.zip(gt).map(|(psi, g)| psi_error_deg(psi, g)),
            prior_score: h.prior_score,
            inliers: h.inliers,
            inlier_mass: h.inlier_mass,
            merit: h.merit(),
            matching_score: h.matching_score,
        }
    }
}

/// The rotation error of `est` against `gt` as a rotation vector in the camera's axes, degrees:
/// `log(R_est R_gt^T)` = (x: pitch, the optical axis up or down; y: the azimuth about the
/// camera's vertical; z: roll about the optical axis). A diagnostic of which axis a stage
/// gets wrong; its norm is the geodesic error.
pub fn rotation_error_camera_deg(gt: &Pose, est: &Pose) -> [f64; 3] {
    let d = est.rotation * gt.rotation.inverse();
    let v = d.scaled_axis();
    [v.x.to_degrees(), v.y.to_degrees(), v.z.to_degrees()]
}

/// Signed `psi - truth` (degrees, in `(-180, 180]`), `truth` the azimuth of `gt`'s optical axis.
fn psi_error_deg(psi: f64, gt: &Pose) -> f64 {
    let axis = gt.rotation.inverse() * Vector3::z();
    let truth = axis.y.atan2(axis.x);
    let d = (psi - truth).rem_euclid(std::f64::consts::TAU);
    (if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    })
    .to_degrees()
}

impl PriorReport {
    fn of(p: &PriorOutcome, gt: Option<&Pose>) -> Self {
        let az = &p.azimuth;
        let error = gt.map(|g| RegistrationError::between(g, &p.pose));
        Self {
            rre_deg: error.map(|e| e.rre_deg),
            rte_m: error.map(|e| e.rte_m),
            geodesic_deg: error.map(|e| e.geodesic_deg),
            pose: p.pose,
            psi_deg: az.psi.to_degrees(),
            pitch_deg: az.pitch.to_degrees(),
            roll_deg: az.roll.to_degrees(),
            confidence: az.confidence,
            full_circle: az.full_circle,
            in_view: az.in_view,
            standing: az.standing,
            level_doubtful: az.level_doubtful(),
            score: p.score,
            matching_score: p.matching_score,
            error,
            psi_error_deg: gt.map(|g| psi_error_deg(az.psi, g)),
            rotation_error_camera_deg: gt.map(|g| rotation_error_camera_deg(g, &p.pose)),
            hypotheses: p
                .hypotheses
                .tested
                .map(|h| h.map(|h| HypothesisReport::of(&h, gt))),
            dense_hypothesis: p.hypotheses.dense.map(|h| HypothesisReport::of(&h, gt)),
            chosen_hypothesis: p.hypotheses.tested[0].map(|_| match p.hypotheses.chosen {
                Chosen::Azimuth(i) => ChosenReport::Azimuth(i),
                Chosen::Dense => ChosenReport::Dense("dense"),
            }),
        }
    }
}

/// The paper's perturbation drawn from `seed` (yaw in `[0, 2 pi)`, x and y in `[-10, 10]` m).
pub fn draw_perturbation(seed: u64) -> Perturbation {
    Perturbation::draw(
        &mut SplitMix64::new(seed),
        Perturbation::PAPER_MAX_TRANSLATION_M,
    )
}

/// A sweep under the paper's protocol (NOTES.md): the copy the front end projects (rotated about
/// z) and the copy the pose stage sees (rotated, then translated in x and y). Without a
/// perturbation both are the sweep as recorded.
#[derive(Debug, Clone)]
pub struct PerturbedSweep {
    /// The draw, if any.
    pub perturbation: Option<Perturbation>,
    /// Rotated points, LiDAR frame, metres: what the reflectance map shows.
    pub projected: Vec<[f32; 4]>,
    /// Rotated and translated points: what the index map hands to the pose.
    pub posed: Vec<[f32; 4]>,
}

impl PerturbedSweep {
    /// `points` perturbed by the draw of `seed`, or as recorded when `seed` is `None`.
    pub fn new(points: &[[f32; 4]], seed: Option<u64>) -> Self {
        let perturbation = seed.map(draw_perturbation);
        let mut projected = points.to_vec();
        if let Some(p) = &perturbation {
            p.rotate(&mut projected);
        }
        let mut posed = projected.clone();
        if let Some(p) = &perturbation {
            p.translate(&mut posed);
        }
        Self {
            perturbation,
            projected,
            posed,
        }
    }

    /// The true LiDAR (as posed) -> camera transform, given the recorded calibration.
    pub fn ground_truth(&self, calib: &Pose) -> Pose {
        self.perturbation.map_or(*calib, |p| p.ground_truth(calib))
    }
}

/// The sweep as the pose stage sees it: rotated and translated by `perturbation` (the paper's
/// protocol), or as recorded.
pub fn posed_points(points: &[[f32; 4]], perturbation: Option<&Perturbation>) -> Vec<[f32; 4]> {
    let mut posed = points.to_vec();
    if let Some(p) = perturbation {
        p.rotate(&mut posed);
        p.translate(&mut posed);
    }
    posed
}

/// Runs `frame` (camera `opts.camera`) through the pipeline of `config` in `ws` (which must be
/// built for `config`); see [`run_sample`].
pub fn run_frame(
    frame: &KittiFrame,
    config: &Config,
    ws: &mut HostWorkspace,
    opts: &RunOptions,
) -> Result<FrameOutcome> {
    let sample = Sample::from_kitti(frame, opts.camera)?;
    run_sample(&sample, config, ws, opts)
}

/// Runs `sample` through the pipeline of `config` in `ws` (which must be built for `config`).
///
/// With `opts.perturb_seed` the sweep is perturbed by the paper's protocol and the ground truth
/// is the recorded calibration composed with the inverse perturbation; without it the frame is
/// registered as recorded and the ground truth is the recorded calibration, if any. A pipeline
/// that finds no pose is an `Ok` outcome whose `result` says why; `Err` is for inputs the run
/// cannot start on (oracle features without a known calibration, a bad configuration).
pub fn run_sample(
    sample: &Sample,
    config: &Config,
    ws: &mut HostWorkspace,
    opts: &RunOptions,
) -> Result<FrameOutcome> {
    let calib = sample.calib;
    if matches!(opts.features, FeatureSource::Oracle) && calib.is_none() {
        bail!(
            "{}: oracle features need the recorded LiDAR -> camera extrinsic, and none is given",
            sample.sweep_path.display()
        );
    }
    if let Some(rings) = &sample.rings {
        let max = config.laser_ids.rings;
        if let Some((i, r)) = rings
            .iter()
            .enumerate()
            .find(|(_, &r)| usize::from(r) >= max)
        {
            bail!(
                "{}: point {i} has ring {r}, but the map has {max} rows (a sensor with more beams? \
                 --map-rows sets them, up to 128)",
                sample.sweep_path.display()
            );
        }
    }
    let registrar = Registrar::new(*config)
        .context("pipeline configuration")?
        .with_kernel(eepnet_kernels::best());
    let sweep = PerturbedSweep::new(&sample.points, opts.perturb_seed);
    let gt = calib.map(|c| sweep.ground_truth(&c));
    let t_all = Instant::now();
    let mut probe = FrameProbe {
        clock: StageClock::default(),
        corrupt: opts.corrupt,
        image_size: (sample.image.width, sample.image.height),
    };
    let base = (gt, calib, sweep.perturbation);
    let mut out = register_frame(&registrar, ws, sample, &sweep, opts, &mut probe, base);
    out.timings_ms = probe.clock.ms;
    out.timings_ms.total = ms_since(t_all);
    if let (Ok(r), Some(gt)) = (&out.result, &gt) {
        out.error = Some(RegistrationError::between(gt, &r.pose));
    }
    Ok(out)
}

/// What the host hangs on the core's stage sequence: a clock around each stage, and, between
/// the correspondences and the pose, the `--corrupt` robustness check (the true
/// correspondences are counted after the frame, on the run that went on: after the
/// corruption, the ones RANSAC can still find).
struct FrameProbe {
    clock: StageClock,
    corrupt: Option<(f64, u64)>,
    /// Width and height of the full-resolution image, pixels.
    image_size: (usize, usize),
}

impl StageProbe for FrameProbe {
    fn enter(&mut self, stage: Stage) {
        self.clock.enter(stage);
    }

    fn exit(&mut self, stage: Stage) {
        self.clock.exit(stage);
    }

    fn on_correspondences(&mut self, correspondences: &mut [eepnet_core::Correspondence]) {
        if let Some((share, seed)) = self.corrupt {
            corrupt(correspondences, share, seed, self.image_size);
        }
    }
}

/// The host's [`FeatureNetwork`] for one frame: the CNN or the oracle, and the window source
/// of `opts.window`. It keeps what it computed (the features, the weights, the true window) for
/// the reports after the frame.
struct HostNetwork<'a> {
    opts: &'a RunOptions,
    /// The sweep as posed, for the oracle's codes and the true window.
    posed: &'a [[f32; 4]],
    /// Ground truth (LiDAR as posed -> camera), when the calibration is known.
    gt: Option<Pose>,
    intrinsics: Intrinsics,
    dense_r: Vec<f32>,
    dense_c: Arc<Vec<f32>>,
    /// The layout of `dense_r` and `dense_c`: pixel-major from the CNN (sampled fastest),
    /// channel-major from the oracle.
    layout: DescriptorLayout,
    stride: usize,
    weights: Vec<f32>,
    /// The true window, when the window stage is on and the ground truth is known.
    oracle_window: Option<AzimuthWindow>,
}

impl<'a> HostNetwork<'a> {
    fn new(opts: &'a RunOptions, posed: &'a [[f32; 4]], gt: Option<Pose>, k: Intrinsics) -> Self {
        Self {
            opts,
            posed,
            gt,
            intrinsics: k,
            dense_r: Vec::new(),
            dense_c: Arc::new(Vec::new()),
            layout: DescriptorLayout::ChannelMajor,
            stride: 1,
            weights: Vec::new(),
            oracle_window: None,
        }
    }

    /// The dense features over the stored maps.
    fn features(&self, cfg: &Config) -> std::result::Result<DenseFeatures<'_>, RegisterError> {
        let (h, w, s, c) = (
            cfg.projection.height,
            cfg.projection.width,
            self.stride,
            cfg.descriptor_dim,
        );
        let dense = match self.layout {
            DescriptorLayout::ChannelMajor => DenseDescriptors::new,
            DescriptorLayout::PixelMajor => DenseDescriptors::pixel_major,
        };
        Ok(DenseFeatures {
            reflectance: dense(&self.dense_r, c, h / s, w / s, s)?,
            camera: dense(&self.dense_c, c, cfg.crop.height / s, cfg.crop.width / s, s)?,
        })
    }
}

impl FeatureNetwork for HostNetwork<'_> {
    fn run<'s>(
        &'s mut self,
        inputs: &NetworkInputs<'_>,
    ) -> std::result::Result<NetworkOutput<'s>, RegisterError> {
        let cfg = inputs.config;
        let (h, w, c) = (
            cfg.projection.height,
            cfg.projection.width,
            cfg.descriptor_dim,
        );
        let k = self.intrinsics;
        match &self.opts.features {
            FeatureSource::Oracle => {
                // run_sample refuses oracle features without a calibration.
                let gt = self.gt.ok_or(RegisterError::Network)?;
                let feats = oracle_features(
                    c,
                    &OracleScene {
                        index: inputs.index_map,
                        map_height: h,
                        map_width: w,
                        points: self.posed,
                        gt,
                        intrinsics: k,
                        crop: inputs.front.crop,
                    },
                );
                (self.dense_r, self.dense_c, self.stride) = (feats.reflectance, feats.camera, 1);
                self.layout = DescriptorLayout::ChannelMajor;
                self.weights = oracle_weights(c);
            }
            FeatureSource::Model(net) => {
                let maps = net
                    .run_pixel_major(inputs.camera_crop, inputs.reflectance_map)
                    .map_err(|_| RegisterError::Network)?;
                (self.dense_r, self.dense_c) = (maps.reflectance, Arc::new(maps.camera));
                self.layout = maps.layout;
                self.stride = net.stride;
                self.weights = net.matching_weights().to_vec();
            }
        }
        // The true window: the window itself for `Oracle` (and for `Model` with oracle features,
        // which have no view head), the reference of the error otherwise.
        self.oracle_window = match (self.opts.window, self.gt) {
            (WindowMode::Off, _) | (_, None) => None,
            (_, Some(gt)) => oracle_window(
                inputs.reflectance_edges,
                inputs.index_map,
                self.posed,
                &gt,
                &k,
                &inputs.front.crop,
                cfg,
            ),
        };
        let features = self.features(cfg)?;
        let window = match (&self.opts.window, &self.opts.features) {
            (WindowMode::Model, FeatureSource::Model(net)) => Some(WindowSource::Head {
                reflectance: features.reflectance,
                head: ViewHead::new(c, net.view_weights().0)?,
            }),
            (WindowMode::Oracle, _) | (WindowMode::Model, FeatureSource::Oracle) => {
                self.oracle_window.map(WindowSource::Known)
            }
            (WindowMode::Off, _) => None,
        };
        Ok(NetworkOutput {
            features,
            weights: &self.weights,
            window,
        })
    }
}

/// The core's sequence on `frame` with `probe` and the host's network (the CNN or the oracle),
/// then what the reports want from the workspace it left, into `out` (its ground truth, input
/// and perturbation set, the rest filled here).
fn register_frame(
    registrar: &Registrar,
    host_ws: &mut HostWorkspace,
    frame: &Sample,
    sweep: &PerturbedSweep,
    opts: &RunOptions,
    probe: &mut FrameProbe,
    (gt, input, perturbation): (Option<Pose>, Option<Pose>, Option<Perturbation>),
) -> FrameOutcome {
    let cfg = *registrar.config();
    let k = frame.intrinsics;
    let posed = &sweep.posed;
    let outcome = |result| FrameOutcome::new(gt, input, perturbation, result);
    let mut ws = match host_ws.view() {
        Ok(ws) => ws,
        Err(e) => return outcome(Err(e)),
    };
    let input = Frame {
        sweep: Sweep {
            points: &sweep.projected,
            rings: frame.rings.as_deref(),
        },
        posed,
        camera: CameraFrame {
            rgb: &frame.image.data,
            width: frame.image.width,
            height: frame.image.height,
            intrinsics: k,
        },
    };
    let mut network = HostNetwork::new(opts, posed, gt, k);
    let result = registrar.register_with(&mut ws, &input, &mut network, probe);
    let mut out = outcome(result.map(|r| FramePose::of(&r)));
    // What the stages that ran left, also when a later one failed (0 for one that did not run).
    out.front = ws.front_end().copied();
    out.prior = ws.prior().map(|p| PriorReport::of(p, out.gt.as_ref()));
    out.matches = ws.matches().len();
    out.correspondences = ws.correspondences().len();
    // Of the run that went on (the workspace ends with its correspondences, also when
    // several hypotheses ran), within RANSAC's threshold of the ground truth's projection.
    let thr2 = cfg.ransac.threshold_px * cfg.ransac.threshold_px;
    out.true_correspondences = out.gt.map(|gt| {
        ws.correspondences()
            .iter()
            .filter(|c| c.squared_error(&gt, &k).is_some_and(|e| e < thr2))
            .count()
    });
    if let Some(stage) = ws.window() {
        // Oracle features have no view head: a `Model` window was the true one, and says so.
        let mode = match (opts.window, &opts.features) {
            (WindowMode::Model, FeatureSource::Oracle) => WindowMode::Oracle,
            (m, _) => m,
        };
        out.window = Some(WindowReport {
            mode,
            used: stage.used,
            start: stage.window.start,
            width: stage.window.width,
            confidence: stage.confidence,
            error_columns: network
                .oracle_window
                .map(|o| column_distance(o.centre(), stage.window.centre(), cfg.projection.width)),
            edges: ws.reflectance_edges().len(),
        });
    }
    if let (Some(gt), Some(front)) = (out.gt, out.front) {
        let (index, w) = (ws.index_map(), cfg.projection.width);
        out.edges_in_view = Some(
            ws.reflectance_edges()
                .iter()
                .filter(|e| edge_in_view(e, index, w, posed, &gt, &k, &front.crop))
                .count(),
        );
    }
    if opts.keep_matching_input && out.front.is_some() {
        // Never changes the frame's outcome: features that cannot be sampled are not kept.
        out.matching_input = network
            .features(&cfg)
            .ok()
            .and_then(|f| matching_input(&f, &ws, &network.weights));
    }
    out
}

/// The matching layer's inputs as the back end will see them: `weights`, and the descriptors
/// sampled at the edge pixels the front end (and the window stage) selected; `None` where the
/// matching stage would refuse them (no edge pixels, features of different widths, a pixel
/// outside a map).
fn matching_input(
    features: &DenseFeatures<'_>,
    ws: &Workspace<'_>,
    weights: &[f32],
) -> Option<MatchingInput> {
    let c = features.reflectance.channels();
    let (er, ec) = (ws.reflectance_edges(), ws.camera_edges());
    if er.is_empty() || ec.is_empty() || features.camera.channels() != c {
        return None;
    }
    let mut d_r = vec![0.0f32; er.len() * c];
    let mut d_c = vec![0.0f32; ec.len() * c];
    sample_descriptors(&features.reflectance, er, &mut d_r).ok()?;
    sample_descriptors(&features.camera, ec, &mut d_c).ok()?;
    Some(MatchingInput {
        n_r: er.len(),
        n_c: ec.len(),
        dim: c,
        weights: weights.to_vec(),
        d_r,
        d_c,
    })
}

/// The true window: `Config::window.width` columns centred on the circular mean column of the
/// LiDAR edge pixels whose points (as posed) project into the crop under `gt`; `None` when none
/// does.
pub fn oracle_window(
    edges: &[EdgePixel],
    index: &[u32],
    posed: &[[f32; 4]],
    gt: &Pose,
    k: &Intrinsics,
    crop: &CameraCrop,
    cfg: &Config,
) -> Option<AzimuthWindow> {
    let w = cfg.projection.width;
    let seen = edges
        .iter()
        .filter(|e| edge_in_view(e, index, w, posed, gt, k, crop));
    let centre = circular_mean_column(seen.map(|e| usize::from(e.u)), w)?;
    centred_on(centre, cfg.window.width, w).ok()
}

/// Whether the point behind LiDAR edge pixel `e` (through `index`, a `map_width`-column index
/// map, into `posed`) projects into the crop under `gt`: the edge pixels that can have a partner.
pub fn edge_in_view(
    e: &EdgePixel,
    index: &[u32],
    map_width: usize,
    posed: &[[f32; 4]],
    gt: &Pose,
    k: &Intrinsics,
    crop: &CameraCrop,
) -> bool {
    let Some(&i) = index.get(usize::from(e.v) * map_width + usize::from(e.u)) else {
        return false;
    };
    let Some(p) = posed.get(i as usize) else {
        return false;
    };
    let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let c = gt.transform(&x);
    match k.project(&c) {
        Some(full) if c.z > MIN_DEPTH_M => {
            let [u, v] = crop.from_full(full);
            (-0.5..crop.width as f64 - 0.5).contains(&u)
                && (-0.5..crop.height as f64 - 0.5).contains(&v)
        }
        _ => false,
    }
}

/// Circular distance between two columns of a `w`-column map.
fn column_distance(a: f32, b: f32, w: usize) -> f32 {
    let w = w as f32;
    let d = (a - b).abs() % w;
    d.min(w - d)
}

/// Replaces the pixel of a `share` of the correspondences by a uniform random pixel of an image
/// of `(width, height)` pixels.
fn corrupt(
    corr: &mut [eepnet_core::Correspondence],
    share: f64,
    seed: u64,
    (width, height): (usize, usize),
) {
    let mut rng = SplitMix64::new(seed);
    let (w, h) = (width as f64, height as f64);
    for c in corr.iter_mut() {
        if rng.next_f64() < share {
            c.pixel = [rng.uniform(0.0, w), rng.uniform(0.0, h)];
        }
    }
}
