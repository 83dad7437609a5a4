//! `eepnet calibrate`: a whole recording (a ROS 2 MCAP bag, or a folder of any layout `register`
//! reads) in, one LiDAR -> camera extrinsic out, with its quality and in the formats users paste
//! ([`eepnet_host::run::calibrate`] has the method and the verdict's rule, [`eepnet_host::io::ros`] how a
//! bag is read).
//!
//! Exit status: 0 with a `good` or `doubtful` calibration, 3 when `failed`, 1 for input it
//! cannot run on, 2 for a usage error.
//!
//! The outputs are one set ([`eepnet_host::io::output::OutputSet`]): built beside `--out` and
//! swapped in whole at the end, so an error or an interrupted run leaves the previous set as it
//! was, and every flag is checked before anything is created. A `failed` calibration ships
//! nothing deployable: only `calibration.json` (with the verdict and why) and the overlays. A
//! `doubtful` one carries the verdict in a comment of every deployable file.

use std::path::PathBuf;

use anyhow::{bail, ensure, Context, Result};
use clap::Args;
use eepnet_core::pipeline::Config;
use eepnet_core::protocol::metrics::RegistrationError;
use eepnet_core::Pose;
use eepnet_host::io::dataset::{Dataset, Sample};
use eepnet_host::io::output::OutputSet;
use eepnet_host::io::ros::{Bag, BagOptions};
use eepnet_host::report::figure::{registration_figure, Panel};
use eepnet_host::run::calibrate::{
    assess, check_frame_name, pool, run_frame, ErrorReport, FrameRun, Outputs, Verdict, AGREE_DEG,
    AGREE_M,
};
use eepnet_host::run::refine::{self, FrameEdges, Objective, PriorInfo, RefineConfig};
use eepnet_host::run::register::{FeatureSource, RunOptions, WindowMode};
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_host::{errln, outln};
use serde_json::{json, Value};

use crate::common::{feature_source, Features, NoPose, PoseArgs, Usage, WindowArgs};

/// Arguments of `eepnet calibrate`.
#[derive(Args, Debug)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["bag", "data"])))]
pub struct CalibrateArgs {
    /// A ROS 2 recording (MCAP) with a PointCloud2, an Image or CompressedImage and a
    /// CameraInfo topic.
    #[arg(long)]
    pub bag: Option<PathBuf>,
    /// Or a dataset directory: any layout `eepnet register` reads (KITTI object, odometry, raw;
    /// PCD with an intrinsics JSON).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Colour camera of a KITTI dataset: 2 or 3.
    #[arg(long, default_value_t = 2)]
    pub camera: usize,
    /// The PointCloud2 topic (default: the only one).
    #[arg(long)]
    pub lidar_topic: Option<String>,
    /// The Image or CompressedImage topic (default: the only one).
    #[arg(long)]
    pub image_topic: Option<String>,
    /// The CameraInfo topic (default: the only one, or the one beside the image topic).
    #[arg(long)]
    pub camera_info_topic: Option<String>,
    /// Largest difference between a sweep's and its image's header stamps, milliseconds.
    #[arg(long, default_value_t = 50.0)]
    pub max_dt_ms: f64,
    /// Use at most this many frames, evenly spaced over the recording: 1 to 1000 (about a
    /// second a frame with the model).
    #[arg(long, default_value_t = 100, value_parser = crate::common::count::<1, MAX_FRAMES>)]
    pub max_frames: usize,
    /// Use exactly these frames: comma-separated 0-based indices into the recording's pairs (or
    /// the dataset's frame list), e.g. `0,4,9`.
    #[arg(long, value_delimiter = ',')]
    pub frames: Option<Vec<usize>>,
    /// Output directory, replaced whole at the end: calibration.json, calibration.urdf,
    /// calibration.yaml, tf.txt, kitti_calib.txt, overlay_best.png, overlay_worst.png (a
    /// `failed` calibration writes only calibration.json and the overlays). An existing one may
    /// hold only these names.
    #[arg(long)]
    pub out: PathBuf,
    /// Name of the LiDAR frame in the outputs (default: the sweeps' header.frame_id, or
    /// `velodyne` for a dataset). ROS frame ids: letters, digits, `_` and `/`.
    #[arg(long)]
    pub lidar_frame: Option<String>,
    /// Name of the camera's optical frame in the outputs (default: the images' header.frame_id,
    /// or `camera` for a dataset). ROS frame ids: letters, digits, `_` and `/`.
    #[arg(long)]
    pub camera_frame: Option<String>,
    /// Descriptor source (`oracle` needs a recorded extrinsic and only checks the pipeline).
    #[arg(long, value_enum, default_value_t = Features::Model)]
    pub features: Features,
    /// ONNX model for `--features model` (default: the shipped one).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Threads the CNN runs a frame on (0: one per core).
    #[arg(long, default_value_t = 1)]
    pub cnn_threads: usize,
    /// RANSAC iteration cap of the pooled estimate, 1 to 200000 (PROSAC reaches uniform draws
    /// at the cap; the worst case, no consensus over 1000 frames, takes minutes).
    #[arg(long, default_value_t = 20_000,
          value_parser = crate::common::count_u32::<1, MAX_POOL_ITERATIONS>)]
    pub pool_iterations: u32,
    #[command(flatten)]
    pub pose: PoseArgs,
    /// Window stage (`register --window`): default `model` when the model has its own view head,
    /// else `off`.
    #[arg(long, value_enum)]
    pub window: Option<WindowMode>,
    /// Columns of the window (of the map's 1024).
    #[arg(long, default_value_t = Config::KITTI.window.width)]
    pub window_width: usize,
    /// Most LiDAR edge pixels selected inside the window, 1 to 20000.
    #[arg(long, default_value_t = Config::KITTI.window.max_edges,
          value_parser = crate::common::count::<1, { crate::common::MAX_WINDOW_EDGES }>)]
    pub window_edges: usize,
    /// Least view-head confidence to use the window.
    #[arg(long, default_value_t = Config::KITTI.window.min_confidence)]
    pub window_min_confidence: f32,
    /// Pooled dense refinement of all 6 DoF over all frames (docs/calibrate.md): `edges`
    /// (LiDAR depth and reflectance edges on the blurred image gradient), `mi` (mutual
    /// information of reflectance and grey level), `off` (the pooled RANSAC estimate as it is);
    /// `auto`: `edges`, or `off` with `--features oracle` (which checks the matching pipeline).
    #[arg(long, value_enum, default_value_t = RefineMode::Auto)]
    pub refine: RefineMode,
    /// A nominal extrinsic to start the refinement from instead of the frames' coarse poses: a
    /// calibration.json of ours (its T_lidar_to_camera), a KITTI object-format calibration file
    /// (Tr_velo_to_cam with R0_rect and P<camera>, as `--camera`), a text of 12 or 16 numbers
    /// (a 3 x 4 or 4 x 4 LiDAR -> camera matrix, row-major, p_cam = T p_lidar), or `tf_static`
    /// (the recording's /tf_static). It narrows the search to --prior-deg and --prior-m around
    /// it and is reported against the result, never copied into it. (KITTI raw's
    /// calib_velo_to_cam.txt is to the unrectified camera 0: pass the drive's own calibration
    /// as a 3 x 4 of the rectified camera instead.)
    #[arg(long)]
    pub prior: Option<String>,
    /// The prior's rotation uncertainty, degrees (search offsets, and a result further off is
    /// `doubtful`).
    #[arg(long, default_value_t = 2.0)]
    pub prior_deg: f64,
    /// The prior's translation uncertainty, metres.
    #[arg(long, default_value_t = 0.2)]
    pub prior_m: f64,
}

/// `--refine`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RefineMode {
    /// `edges`, or `off` with oracle features.
    Auto,
    /// Edge alignment.
    Edges,
    /// Mutual information.
    Mi,
    /// No refinement.
    Off,
}

/// Reads `--prior` (see its help): `tf_static` is `recorded` (the bag's), else a file.
pub fn read_prior(spec: &str, camera: usize, recorded: Option<Pose>) -> Result<Pose> {
    if spec == "tf_static" {
        return recorded.context(
            "--prior tf_static: the recording's /tf_static does not link the LiDAR and camera frames (or the input is not a bag)",
        );
    }
    let path = std::path::Path::new(spec);
    let text = std::fs::read_to_string(path).with_context(|| format!("--prior {spec}: reading"))?;
    let pose = if let Ok(v) = serde_json::from_str::<Value>(&text) {
        let m = v
            .get("T_lidar_to_camera")
            .and_then(|m| m.as_array())
            .with_context(|| format!("--prior {spec}: JSON without a T_lidar_to_camera array"))?;
        let m: Vec<f64> = m.iter().filter_map(|x| x.as_f64()).collect();
        ensure!(
            m.len() == 16,
            "--prior {spec}: T_lidar_to_camera has {} numbers, not 16",
            m.len()
        );
        let a: [f64; 12] = m[..12].try_into().expect("12");
        Pose::from_row_major_3x4(&a)
    } else if text.contains("Tr_velo_to_cam") {
        Some(
            eepnet_host::io::kitti::KittiCalib::parse(&text)
                .and_then(|c| c.velo_to_cam(camera))
                .with_context(|| format!("--prior {spec}"))?,
        )
    } else {
        let v: Vec<f64> = text
            .split(|c: char| c.is_whitespace() || c == ',' || c == ';' || c == '[' || c == ']')
            .filter(|t| !t.is_empty())
            .map(|t| t.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .with_context(|| format!("--prior {spec}: not a calibration.json, a KITTI calibration or 12 / 16 numbers"))?;
        ensure!(
            v.len() == 12 || v.len() == 16,
            "--prior {spec}: {} numbers, expected 12 or 16",
            v.len()
        );
        let a: [f64; 12] = v[..12].try_into().expect("12");
        Pose::from_row_major_3x4(&a)
    };
    let pose = pose.with_context(|| format!("--prior {spec}: not a rigid transform"))?;
    ensure!(pose.is_finite(), "--prior {spec}: not finite");
    Ok(pose)
}

/// The most frames `--max-frames` takes.
pub const MAX_FRAMES: u64 = 1000;
/// The largest `--pool-iterations`.
pub const MAX_POOL_ITERATIONS: u64 = 200_000;

/// Every name `calibrate` writes into `--out`: an existing `--out` may hold only these (it is
/// replaced whole).
pub const OUTPUT_NAMES: &[&str] = &[
    "calibration.json",
    "calibration.urdf",
    "calibration.yaml",
    "tf.txt",
    "kitti_calib.txt",
    "overlay_best.png",
    "overlay_worst.png",
];

/// Where the frames come from.
enum Source {
    Bag(Box<Bag>),
    Data(Dataset, Vec<String>),
}

impl Source {
    fn len(&self) -> usize {
        match self {
            Self::Bag(b) => b.pairs.len(),
            Self::Data(_, ids) => ids.len(),
        }
    }

    /// Calls `f(i, sample)` for the frames `which` (indices into the source), in order; a frame
    /// of a dataset that does not load is reported to `skip`.
    fn each(
        &self,
        which: &[usize],
        mut f: impl FnMut(usize, Sample) -> Result<()>,
        mut skip: impl FnMut(usize, String),
    ) -> Result<()> {
        match self {
            Self::Bag(b) => b.for_each_pair(which, f),
            Self::Data(d, ids) => {
                for &i in which {
                    match d.load(&ids[i]).and_then(|s| s.validate().map(|()| s)) {
                        Ok(s) => f(i, s)?,
                        Err(e) => skip(i, format!("{e:#}")),
                    }
                }
                Ok(())
            }
        }
    }

    /// Extra JSON about frame `i` (stamps, files).
    fn frame_json(&self, i: usize) -> Value {
        match self {
            Self::Bag(b) => {
                let p = &b.pairs[i];
                json!({
                    "pair": i,
                    "lidar_message": p.lidar_index,
                    "image_message": p.image_index,
                    "lidar_stamp_ns": p.lidar_stamp_ns,
                    "image_stamp_ns": p.image_stamp_ns,
                    "dt_ms": p.dt_ms(),
                })
            }
            Self::Data(_, ids) => json!({ "index": i, "frame": ids[i] }),
        }
    }
}

/// The indices of `n` frames to run: `frames` if given (checked), else at most `max` evenly
/// spaced ones.
pub fn select(n: usize, max: usize, frames: Option<&[usize]>) -> Result<Vec<usize>> {
    if let Some(f) = frames {
        ensure!(!f.is_empty(), "--frames is empty");
        if let Some(bad) = f.iter().find(|&&i| i >= n) {
            bail!(
                "--frames {bad}: the recording has {n} frames (0 to {})",
                n.saturating_sub(1)
            );
        }
        let mut v = f.to_vec();
        v.sort_unstable();
        v.dedup();
        return Ok(v);
    }
    ensure!(max > 0, "--max-frames must be at least 1");
    Ok(match max {
        _ if n <= max => (0..n).collect(),
        1 => vec![n / 2],
        _ => {
            let mut v: Vec<usize> = (0..max)
                .map(|i| ((i * (n - 1)) as f64 / (max - 1) as f64).round() as usize)
                .collect();
            v.dedup();
            v
        }
    })
}

fn pose_json(p: &Pose) -> Value {
    json!(p.to_row_major_4x4())
}

/// `eepnet calibrate`.
pub fn calibrate(a: &CalibrateArgs) -> Result<()> {
    ensure!(
        a.max_dt_ms.is_finite() && a.max_dt_ms >= 0.0,
        "--max-dt-ms must be a non-negative number of milliseconds, not {}",
        a.max_dt_ms
    );
    for (f, flag) in [
        (&a.lidar_frame, "--lidar-frame"),
        (&a.camera_frame, "--camera-frame"),
    ] {
        if let Some(name) = f {
            check_frame_name(name, flag, flag).map_err(|e| Usage(format!("{e:#}")))?;
        }
    }
    if let Some(p) = &a.bag {
        eepnet_host::io::output::note_input(p);
    }
    if let Some(p) = &a.data {
        eepnet_host::io::output::note_input(p);
    }
    // Nothing is created before the work: the set is built beside --out at the end.
    eepnet_host::io::output::check_set(&a.out, "--out", OUTPUT_NAMES)?;
    let features = feature_source(a.features, a.model.as_deref(), a.cnn_threads)?;
    let window = a.window.unwrap_or(match &features {
        FeatureSource::Model(net) if net.view_weights().1 => WindowMode::Model,
        _ => WindowMode::Off,
    });
    crate::common::check_window_source(window, &features)?;
    let mut config = Config::KITTI;
    a.pose.apply(&mut config)?;
    WindowArgs {
        window,
        window_width: a.window_width,
        window_edges: a.window_edges,
        window_min_confidence: a.window_min_confidence,
    }
    .apply(&mut config)?;
    crate::common::validate(&config)?;
    let objective = match a.refine {
        RefineMode::Off => None,
        RefineMode::Auto if a.features == Features::Oracle => None,
        RefineMode::Auto | RefineMode::Edges => Some(Objective::Edges),
        RefineMode::Mi => Some(Objective::Mi),
    };
    for (v, flag) in [(a.prior_deg, "--prior-deg"), (a.prior_m, "--prior-m")] {
        if !(v.is_finite() && v > 0.0 && v <= 90.0) {
            return Err(Usage(format!(
                "{flag} must be a positive number (at most 90), not {v}"
            ))
            .into());
        }
    }
    if a.prior.is_some() && objective.is_none() {
        return Err(Usage("--prior needs the refinement (--refine edges or mi)".into()).into());
    }
    // A prior file is read before any work (tf_static once the bag is open).
    let prior_file = match a.prior.as_deref() {
        Some(spec) if spec != "tf_static" => Some(read_prior(spec, a.camera, None)?),
        _ => None,
    };

    let (source, recorded_from, lidar_frame, camera_frame) = match (&a.bag, &a.data) {
        (Some(path), _) => {
            let bag = Bag::open(
                path,
                &BagOptions {
                    lidar_topic: a.lidar_topic.clone(),
                    image_topic: a.image_topic.clone(),
                    camera_info_topic: a.camera_info_topic.clone(),
                    max_dt_ns: (a.max_dt_ms * 1e6).round() as i64,
                },
            )?;
            for w in &bag.warnings {
                errln!("warning: {w}");
            }
            outln!(
                "{}: {} sweeps on {}, {} images on {} ({}), camera {}; {} pairs within {} ms{}",
                path.display(),
                bag.sweeps,
                bag.lidar_topic,
                bag.images,
                bag.image_topic,
                if bag.compressed { "compressed" } else { "raw" },
                bag.camera_info_topic,
                bag.pairs.len(),
                a.max_dt_ms,
                if bag.recorded.is_some() {
                    "; /tf_static links the two frames (the reference)"
                } else {
                    ""
                }
            )?;
            let (l, c) = (bag.lidar_frame.clone(), bag.camera_frame.clone());
            (Source::Bag(Box::new(bag)), "tf_static", l, c)
        }
        (None, Some(dir)) => {
            let d = Dataset::open(dir, a.camera)?;
            let ids = d.frame_ids()?;
            ensure!(!ids.is_empty(), "{}: no frames", dir.display());
            outln!(
                "{}: {:?} layout, {} frames",
                dir.display(),
                d.layout,
                ids.len()
            )?;
            (
                Source::Data(d, ids),
                "dataset calibration",
                "velodyne".to_string(),
                "camera".to_string(),
            )
        }
        (None, None) => bail!("give --bag FILE or --data DIR"),
    };
    let lidar_frame = match &a.lidar_frame {
        Some(f) => f.clone(),
        None => {
            check_frame_name(&lidar_frame, "the sweeps' header.frame_id", "--lidar-frame")?;
            lidar_frame
        }
    };
    let camera_frame = match &a.camera_frame {
        Some(f) => f.clone(),
        None => {
            check_frame_name(
                &camera_frame,
                "the images' header.frame_id",
                "--camera-frame",
            )?;
            camera_frame
        }
    };
    let which = select(source.len(), a.max_frames, a.frames.as_deref())?;

    let opts = RunOptions {
        camera: a.camera,
        perturb_seed: None,
        corrupt: None,
        features,
        window,
        keep_matching_input: false,
    };
    let mut ws = HostWorkspace::new(&config);
    let mut runs: Vec<(usize, FrameRun)> = Vec::new();
    let mut skipped: Vec<(usize, String)> = Vec::new();
    let mut load_skipped: Vec<(usize, String)> = Vec::new();
    let mut recorded: Option<Pose> = None;
    let mut k0 = None;
    let mut size0 = (0, 0);
    let mut edge_frames: Vec<FrameEdges> = Vec::new();
    let total = which.len();
    source.each(
        &which,
        |i, sample| {
            for w in &sample.warnings {
                errln!("warning: {w}");
            }
            if k0.is_none() {
                k0 = Some(sample.intrinsics);
                size0 = (sample.image.width, sample.image.height);
            }
            if recorded.is_none() {
                recorded = sample.calib;
            }
            match run_frame(&sample, &mut config, &mut ws, &opts) {
                Ok(r) => {
                    let own = match &r.outcome.result {
                        Ok(o) => format!("own estimate {} inliers, {:.2} px", o.inliers, o.rms_px),
                        Err(e) => format!("no estimate of its own ({e})"),
                    };
                    outln!(
                        "frame {}/{} ({}): {} points, {} correspondences, {own} [{:.0} ms]",
                        runs.len() + skipped.len() + 1,
                        total,
                        sample.id,
                        sample.points.len(),
                        r.correspondences.len(),
                        r.outcome.timings_ms.total
                    )?;
                    if let Some(obj) = objective {
                        edge_frames.push(FrameEdges::new(
                            &sample.id,
                            &sample.points,
                            sample.rings.as_deref(),
                            &sample.image,
                            &sample.intrinsics,
                            obj == Objective::Mi,
                        ));
                    }
                    runs.push((i, r));
                }
                Err(e) => {
                    errln!("warning: frame {} skipped: {e:#}", sample.id);
                    skipped.push((i, format!("{e:#}")));
                }
            }
            Ok(())
        },
        |i, e| {
            errln!("warning: frame {i} skipped: {e}");
            load_skipped.push((i, e));
        },
    )?;
    skipped.extend(load_skipped);
    skipped.sort_by_key(|s| s.0);
    ensure!(
        !runs.is_empty(),
        "no frame could be run ({} skipped)",
        skipped.len()
    );
    let k = k0.context("no frame")?;
    let frames: Vec<FrameRun> = runs.iter().map(|(_, r)| r.clone()).collect();
    let mut pool_cfg = config.ransac;
    pool_cfg.max_iterations = a.pool_iterations;
    pool_cfg.sampling = a
        .pose
        .sampling
        .sampling(a.pose.prosac_growth.unwrap_or(a.pool_iterations));
    let pooled = pool(&frames, &k, &pool_cfg);
    let (reports, quality) = assess(&frames, &pooled, &pool_cfg, recorded.as_ref());

    // Refinement (docs/calibrate.md).
    let prior = match (a.prior.as_deref(), prior_file) {
        (_, Some(p)) => Some(PriorInfo {
            source: format!("--prior {}", a.prior.as_deref().unwrap_or("")),
            pose: p,
            uncertainty_deg: a.prior_deg,
            uncertainty_m: a.prior_m,
        }),
        (Some(spec), None) => Some(PriorInfo {
            source: "--prior tf_static".into(),
            pose: read_prior(spec, a.camera, recorded)?,
            uncertainty_deg: a.prior_deg,
            uncertainty_m: a.prior_m,
        }),
        _ => None,
    };
    let refine_t = std::time::Instant::now();
    let refined = match objective {
        None => None,
        Some(obj) => {
            let mut cfg = RefineConfig {
                objective: obj,
                ..RefineConfig::default()
            };
            let starts: Vec<Pose> = match &prior {
                Some(p) => {
                    let u = p.uncertainty_deg;
                    cfg.tilt_offsets_deg = vec![-u, 0.0, u];
                    cfg.pan_offsets_deg = vec![-u, 0.0, u];
                    cfg.roll_offsets_deg = vec![-u, 0.0, u];
                    cfg.scan_azimuth_step_deg = None;
                    vec![p.pose]
                }
                None => {
                    let mut poses: Vec<Pose> = frames
                        .iter()
                        .filter_map(|f| f.outcome.result.as_ref().ok().map(|o| o.pose))
                        .collect();
                    if let (Ok(p), false) = (&pooled, quality.verdict == Verdict::Failed) {
                        poses.push(p.outcome.pose);
                    }
                    // No rig has its camera 5 m or more from its LiDAR: such a pose is no start.
                    poses.retain(|p| p.inverse().translation.norm() < 5.0);
                    refine::cluster_starts(&poses, 4)
                        .into_iter()
                        .map(|c| c.0)
                        .collect()
                }
            };
            if starts.is_empty() {
                errln!("refine: no coarse pose in any frame: nothing to refine");
                None
            } else {
                for f in &mut edge_frames {
                    if cfg.scan_azimuth_step_deg.is_some() {
                        // The full-circle scan needs every direction.
                        f.restrict(&[], 4 * cfg.max_points);
                    } else {
                        f.restrict(&starts, 4 * cfg.max_points);
                    }
                }
                let mut progress = |l: String| {
                    errln!("{l}");
                };
                refine::refine(
                    &edge_frames,
                    &starts,
                    &cfg,
                    recorded.as_ref(),
                    &mut progress,
                )
                .map(|r| {
                    let asd = refine::assess(&edge_frames, &r, &cfg, prior.as_ref(), &mut progress);
                    (r, asd, starts, cfg)
                })
            }
        }
    };
    let refine_ms = refine_t.elapsed().as_secs_f64() * 1e3;
    let verdict = match (&objective, &refined) {
        (None, _) => quality.verdict,
        (Some(_), None) => Verdict::Failed,
        (Some(_), Some((_, asd, _, _))) => asd.quality.verdict,
    };

    // Report.
    let est = match (&objective, &refined) {
        (None, _) => pooled.as_ref().ok().map(|p| p.outcome.pose),
        (Some(_), r) => r.as_ref().map(|r| r.0.pose),
    };
    let ref_error = est
        .zip(recorded)
        .map(|(e, r)| RegistrationError::between(&r, &e));
    outln!()?;
    match &pooled {
        Ok(p) => outln!(
            "pooled RANSAC over {} frames: {} inliers of {} correspondences, RMS {:.2} px (verdict of that stage: {})",
            frames.len(),
            p.outcome.inliers,
            p.correspondences,
            p.outcome.rms_px,
            quality.verdict.name()
        )?,
        Err(e) => outln!("no pooled RANSAC estimate: {e}")?,
    }
    match est {
        Some(pose) => {
            let m = pose.to_row_major_4x4();
            outln!("T_lidar_to_camera (p_cam = T p_lidar):")?;
            for r in m.chunks(4) {
                outln!(
                    "  {:>10.6} {:>10.6} {:>10.6} {:>10.6}",
                    r[0],
                    r[1],
                    r[2],
                    r[3]
                )?;
            }
        }
        None => outln!("no estimate")?,
    }
    let fmt = |v: Option<f64>, u: &str| v.map_or("-".into(), |v| format!("{v:.3} {u}"));
    outln!(
        "per-frame estimates: {} of {} frames; spread to the pooled one (median): {}, {}",
        quality.frames_with_estimate,
        quality.frames,
        fmt(quality.spread_median_deg, "deg"),
        fmt(quality.spread_median_m, "m")
    )?;
    outln!(
        "frames agreeing (own estimate within {AGREE_DEG} deg and {AGREE_M} m): {} of {} ({:.0} %); supporting (>= {} pooled inliers): {}",
        quality.frames_agreeing,
        quality.frames,
        quality.agree_share * 100.0,
        eepnet_host::run::calibrate::SUPPORT_MIN_INLIERS,
        quality.frames_supporting
    )?;
    if let Some(e) = &ref_error {
        outln!(
            "against the recorded extrinsic ({recorded_from}): geodesic {:.3} deg, translation {:.3} m, RRE {:.3} deg",
            e.geodesic_deg, e.rte_m, e.rre_deg
        )?;
    }
    if let Some((r, asd, starts, _)) = &refined {
        let q = &asd.quality;
        outln!(
            "refined ({}) from {} start pose(s) over {} frames ({} with edges in view) [{:.1} s]: score {:.4} ({:.2} x chance), moved {:.3} deg {:.3} m off the pooled coarse pose",
            objective.map_or("", |o| match o { Objective::Edges => "edges", Objective::Mi => "mi" }),
            starts.len(),
            q.frames,
            q.frames_in_view,
            refine_ms / 1e3,
            q.score,
            q.score_ratio,
            q.drift_deg,
            q.drift_m
        )?;
        let fmtp = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2} px"));
        outln!(
            "frames agreeing (own refinement within {} deg and {} m): {} of {}; median overlay residual {} (coarse pose: {})",
            refine::AGREE_DEG,
            refine::AGREE_M,
            q.frames_agreeing,
            q.frames_in_view,
            fmtp(q.residual_median_px),
            fmtp(q.coarse_residual_median_px)
        )?;
        outln!(
            "per axis (camera frame; rx tilt, ry pan, rz roll; tx right, ty down, tz forward):"
        )?;
        for (p, u) in asd.profiles.iter().zip(&q.uncertainty) {
            outln!(
                "  {}: one sigma {:.3} {} ({}), curvature {:.3} /{}^2, drop at the outer samples {:.1} %{}",
                p.axis,
                u.sigma,
                u.unit,
                u.from,
                p.curvature,
                p.unit,
                p.outer_drop * 100.0,
                if p.constrained { "" } else { "  NOT CONSTRAINED" }
            )?;
        }
        if let Some(p) = &prior {
            outln!(
                "against the prior ({}): geodesic {:.3} deg, translation {:.3} m (its uncertainty {} deg, {} m)",
                p.source,
                eepnet_core::protocol::metrics::geodesic_deg(&p.pose, &r.pose),
                (p.pose.translation - r.pose.translation).norm(),
                p.uncertainty_deg,
                p.uncertainty_m
            )?;
        }
        for reason in &q.reasons {
            outln!("  doubt: {reason}")?;
        }
    } else if objective.is_some() {
        outln!("refinement: no coarse pose to start from")?;
    }
    let rule = match (&objective, &refined) {
        (None, _) => quality.rule.clone(),
        (Some(_), _) => refine::rule(),
    };
    outln!("verdict: {} ({rule})", verdict.name())?;

    // Outputs, built beside --out and swapped in at the end.
    let set = OutputSet::begin(&a.out, "--out", OUTPUT_NAMES)?;
    let mut written = Vec::new();
    let mut put = |name: &str, bytes: &[u8]| -> Result<()> {
        eepnet_host::io::files::write_atomic(&set.path(name), bytes)?;
        written.push(name.to_string());
        Ok(())
    };
    let frames_json: Vec<Value> = runs
        .iter()
        .zip(&reports)
        .map(|((i, _), r)| {
            let mut v = serde_json::to_value(r).unwrap_or(Value::Null);
            if let (Value::Object(m), Value::Object(extra)) = (&mut v, source.frame_json(*i)) {
                m.extend(extra);
            }
            v
        })
        .collect();
    let source_json = match &source {
        Source::Bag(b) => json!({
            "bag": b.path,
            "lidar_topic": b.lidar_topic,
            "image_topic": b.image_topic,
            "camera_info_topic": b.camera_info_topic,
            "topics": b.topics,
            "sweeps": b.sweeps,
            "images": b.images,
            "pairs": b.pairs.len(),
            "unpaired_sweeps": b.unpaired_sweeps,
            "max_dt_ms": a.max_dt_ms,
            "distortion_plumb_bob": b.distortion,
        }),
        Source::Data(d, ids) => json!({
            "data": d.root,
            "layout": format!("{:?}", d.layout),
            "camera": a.camera,
            "frames": ids.len(),
        }),
    };
    let why = match (&objective, &refined) {
        (None, _) => quality
            .failure
            .clone()
            .unwrap_or_else(|| quality.rule.clone()),
        (Some(_), None) => "refinement: no coarse pose in any frame".to_string(),
        (Some(_), Some((_, asd, _, _))) if asd.quality.reasons.is_empty() => refine::rule(),
        (Some(_), Some((_, asd, _, _))) => asd.quality.reasons.join("; "),
    };
    // A failed calibration ships nothing deployable.
    let outputs = est.filter(|_| verdict != Verdict::Failed).map(|p| Outputs {
        t_lidar_to_camera: p,
        lidar_frame: lidar_frame.clone(),
        camera_frame: camera_frame.clone(),
        note: (verdict != Verdict::Good).then(|| {
            format!(
                "verdict: {} ({why}); check overlay_best.png and overlay_worst.png before using it",
                verdict.name()
            )
        }),
    });
    let calib = json!({
        "verdict": verdict.name(),
        "why": why,
        "convention": "p_cam = T_lidar_to_camera * p_lidar: homogeneous 4 x 4, row-major, metres; the LiDAR frame as its sweeps are recorded, the camera frame the optical one (x right, y down, z forward) of the pinhole camera `intrinsics`",
        "T_lidar_to_camera": est.as_ref().map(pose_json),
        "T_camera_to_lidar": est.as_ref().map(|p| pose_json(&p.inverse())),
        "lidar_frame": lidar_frame,
        "camera_frame": camera_frame,
        "intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": size0.0, "height": size0.1},
        "quality": match &refined {
            Some((_, asd, _, _)) => serde_json::to_value(&asd.quality)?,
            None if objective.is_some() => json!({"verdict": "failed", "reasons": [why.clone()]}),
            None => serde_json::to_value(&quality)?,
        },
        "uncertainty": refined.as_ref().map(|(_, asd, _, _)| {
            asd.quality.uncertainty.iter().map(|u| (u.axis.to_string(), json!({"sigma": u.sigma, "unit": u.unit, "from": u.from}))).collect::<serde_json::Map<String, Value>>()
        }),
        "pool": if objective.is_some() { serde_json::to_value(&quality)? } else { Value::Null },
        "refinement": refined.as_ref().map(|(r, asd, starts, cfg)| json!({
            "objective": cfg.objective,
            "sigmas_px": cfg.sigmas,
            "starts": starts.iter().map(pose_json).collect::<Vec<_>>(),
            "start_used": r.start,
            "coarse_T_lidar_to_camera": pose_json(&r.coarse),
            "levels": r.levels,
            "profiles": asd.profiles,
            "frames": asd.frames,
            "ms": refine_ms,
        })),
        "prior": prior.as_ref().map(|p| {
            let d = refined.as_ref().map(|(r, _, _, _)| RegistrationError::between(&p.pose, &r.pose));
            json!({
                "source": p.source,
                "T_lidar_to_camera": pose_json(&p.pose),
                "uncertainty_deg": p.uncertainty_deg,
                "uncertainty_m": p.uncertainty_m,
                "result_minus_prior": d.map(ErrorReport::from),
            })
        }),
        "reference": recorded.map(|r| json!({
            "source": recorded_from,
            "T_lidar_to_camera": pose_json(&r),
            "error": ref_error.map(ErrorReport::from),
        })),
        "frames": frames_json,
        "skipped": skipped.iter().map(|(i, e)| {
            let mut v = source.frame_json(*i);
            if let Value::Object(m) = &mut v { m.insert("reason".into(), json!(e)); }
            v
        }).collect::<Vec<_>>(),
        "source": source_json,
        "settings": {
            "features": a.features.name(),
            "model": a.model,
            "window": window,
            "threshold_px": config.ransac.threshold_px,
            "sample_size": config.ransac.sample_size,
            "frame_iterations": config.ransac.max_iterations,
            "pool_iterations": a.pool_iterations,
            "min_inliers": config.ransac.min_inliers,
        },
        "eepnet_version": env!("CARGO_PKG_VERSION"),
    });
    put(
        "calibration.json",
        format!("{}\n", serde_json::to_string_pretty(&calib)?).as_bytes(),
    )?;
    if let Some(o) = &outputs {
        put("calibration.urdf", o.urdf()?.as_bytes())?;
        put("calibration.yaml", o.autoware_yaml()?.as_bytes())?;
        put("tf.txt", o.tf_line()?.as_bytes())?;
        put("kitti_calib.txt", o.kitti(&k).as_bytes())?;
    }
    // Overlays: the frames with the most and the fewest pooled inliers.
    if let Some(pose) = est {
        let best = (0..reports.len()).max_by_key(|&j| (reports[j].pooled_inliers, usize::MAX - j));
        let worst = (0..reports.len()).min_by_key(|&j| (reports[j].pooled_inliers, j));
        let mut want: Vec<(usize, &str)> = Vec::new();
        if let Some(b) = best {
            want.push((b, "best"));
        }
        if let Some(w) = worst.filter(|&w| Some(w) != best) {
            want.push((w, "worst"));
        }
        let idx: Vec<usize> = want.iter().map(|(j, _)| runs[*j].0).collect();
        let mut pictures: Vec<(String, image::RgbImage)> = Vec::new();
        source.each(
            &idx,
            |i, s| {
                let Some(&(j, tag)) = want.iter().find(|(j, _)| runs[*j].0 == i) else {
                    return Ok(());
                };
                let err = |p: &Pose| s.calib.map(|r| RegistrationError::between(&r, p));
                let mut panels = vec![Panel {
                    title: format!(
                        "{tag} frame {}: pooled estimate, {} of its {} correspondences inliers",
                        s.id, reports[j].pooled_inliers, reports[j].correspondences
                    ),
                    pose: Some(pose),
                    error: err(&pose),
                }];
                if let Some(r) = s.calib {
                    panels.push(Panel {
                        title: format!("recorded ({recorded_from})"),
                        pose: Some(r),
                        error: None,
                    });
                }
                let fig = registration_figure(&s.image, &s.intrinsics, &s.points, &panels);
                pictures.push((format!("overlay_{tag}.png"), fig));
                Ok(())
            },
            |_, _| {},
        )?;
        for (name, fig) in pictures {
            eepnet_host::report::picture::save(&fig, &set.path(&name))?;
            written.push(name);
        }
    }
    set.commit()?;
    outln!("wrote {}: {}", a.out.display(), written.join(", "))?;
    if verdict == Verdict::Failed {
        return Err(NoPose(format!(
            "calibration failed: {}",
            if objective.is_some() {
                why.clone()
            } else {
                quality
                    .failure
                    .clone()
                    .unwrap_or_else(|| "no other frame supports the pooled estimate".into())
            }
        ))
        .into());
    }
    Ok(())
}
