//! `eepnet calibrate`: a whole recording (a ROS 2 MCAP bag, or a folder of any layout `register`
//! reads) in, one LiDAR -> camera extrinsic out, with its quality and in the formats users paste
//! ([`eepnet_host::run::calibrate`] has the method and the verdict's rule, [`eepnet_io::ros`] how a
//! bag is read).
//!
//! Exit status: 0 with a `good` or `doubtful` calibration, 3 when `failed`, 1 for input it
//! cannot run on, 2 for a usage error.
//!
//! The outputs are one set ([`eepnet_io::output::OutputSet`]): built beside `--out` and
//! swapped in whole at the end, so an error or an interrupted run leaves the previous set as it
//! was, and every flag is checked before anything is created. A `failed` calibration ships
//! nothing deployable: only `calibration.json` (with the verdict and why) and the overlays. A
//! `doubtful` one carries the verdict in a comment of every deployable file.

use std::path::PathBuf;

use anyhow::{bail, ensure, Context, Result};
use clap::Args;
use eepnet_core::pipeline::Config;
use eepnet_core::pose::ransac::{HypothesisSource, RansacConfig};
use eepnet_core::protocol::metrics::RegistrationError;
use eepnet_core::Pose;
use eepnet_core::{Intrinsics, PoseError};
use eepnet_host::report::figure::{registration_figure, Panel};
use eepnet_host::run::calibrate::{
    assess, check_frame_name, pool, run_frame, ErrorReport, FrameReport, FrameRun, Outputs, Pooled,
    Quality, Verdict, AGREE_DEG, AGREE_M,
};
use eepnet_host::run::network::BuiltInModel;
use eepnet_host::run::refine::{self, FrameEdges, Objective, PriorInfo, RefineConfig};
use eepnet_host::run::register::{FeatureSource, RunOptions, WindowMode};
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::dataset::{Dataset, Sample};
use eepnet_io::output::OutputSet;
use eepnet_io::ros::{Bag, BagOptions};
use eepnet_io::{errln, outln};
use serde_json::{json, Value};

use crate::common::{ConfigBuilder, FeatureArgs, Features, NoPose, PoseArgs, Usage, WindowArgs};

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
    #[command(flatten)]
    pub net: FeatureArgs,
    /// RANSAC iteration cap of the pooled estimate, 1 to 200000 (PROSAC reaches uniform draws
    /// at the cap; the worst case, no consensus over 1000 frames, takes minutes).
    #[arg(long, default_value_t = 20_000,
          value_parser = crate::common::count_u32::<1, MAX_POOL_ITERATIONS>)]
    pub pool_iterations: u32,
    #[command(flatten)]
    pub pose: PoseArgs,
    #[command(flatten)]
    pub window: WindowArgs,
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
            eepnet_io::kitti::KittiCalib::parse(&text)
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

/// What the flags decide before any frame is read.
struct Plan {
    config: Config,
    features: FeatureSource,
    window: WindowMode,
    objective: Option<Objective>,
    /// A `--prior` file, read before the work (`tf_static` is read from the bag).
    prior_file: Option<Pose>,
}

/// Checks every flag, builds the run's `Config` and loads the network: nothing is created
/// before the work (the output set is built beside `--out` at the end).
fn plan(a: &CalibrateArgs) -> Result<Plan> {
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
    for p in [&a.bag, &a.data].into_iter().flatten() {
        eepnet_io::output::note_input(p);
    }
    eepnet_io::output::check_set(&a.out, "--out", OUTPUT_NAMES)?;
    let config = ConfigBuilder::new()
        .pose(&a.pose)
        .window(&a.window)
        // As `register`: with the azimuth hypotheses the dense run beside them changed no
        // calibration of tools/calibrate_vs_frames.sh and doubled the time (docs/calibrate.md).
        .dense_by_default(crate::common::dense_for(a.net.features()))
        // One hypothesis: the runners-up win some frames with a wrong direction, and the pooled
        // frames then disagree (side43, 50 frames: good at 0.120 deg with one, doubtful at
        // 45.8 deg with three; the other sets within 0.01 deg; docs/calibrate.md).
        .hypotheses_by_default(1)
        // EPnP hypotheses: a frame's level prior may be far off on a rig that breaks the level
        // assumption, and hypotheses from it cannot leave it (side43, 20 frames: good at 0.049
        // deg / 0.011 m with EPnP, doubtful at 66.3 deg with hypotheses from the prior;
        // docs/calibrate.md). The per-frame pose is a small part of calibrate's time.
        .ransac_hypotheses_by_default(HypothesisSource::Epnp)
        // The full-circle scan at 0.5 deg (the per-frame default, 1 deg, is a bound for the
        // firmware): at 1 deg side43 at 20 frames went from good (0.049 deg) to doubtful (13.3
        // deg), rig42 at 50 from good (0.040) to doubtful (6.7; tools/calibrate_vs_frames.sh).
        .full_circle_step_by_default(0.5)
        .build()?;
    let features = a.net.source_with(&config, BuiltInModel::Calibration)?;
    // `model` only for a network with its own view head. The shipped model's window (its
    // matching layer's matchability) is KITTI's forward camera: on a side camera every frame's
    // prior then agrees on one wrong azimuth, and the pooled verdict called a pose 72.6 deg
    // off `good` (synthetic side43, 20 frames, tools/calibrate_vs_frames.sh); with the whole
    // map the frames disagree and the full-circle scan decides (docs/calibrate.md).
    let window = a.window.mode_or(match &features {
        FeatureSource::Model(net) if net.view_weights().1 => WindowMode::Model,
        _ => WindowMode::Off,
    });
    crate::common::check_window_source(window, &features)?;
    let objective = match a.refine {
        RefineMode::Off => None,
        RefineMode::Auto if a.net.features() == Features::Oracle => None,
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
    let prior_file = match a.prior.as_deref() {
        Some(spec) if spec != "tf_static" => Some(read_prior(spec, a.camera, None)?),
        _ => None,
    };
    Ok(Plan {
        config,
        features,
        window,
        objective,
        prior_file,
    })
}

/// The opened recording or dataset, and the names of its two frames.
struct Input {
    source: Source,
    recorded_from: &'static str,
    lidar_frame: String,
    camera_frame: String,
}

/// Opens `--bag` or `--data` and says what it holds.
fn open_input(a: &CalibrateArgs) -> Result<Input> {
    let (source, recorded_from, lidar_frame, camera_frame) = match (&a.bag, &a.data) {
        (Some(path), _) => {
            let bag = open_bag(a, path)?;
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
            let names = ("velodyne".to_string(), "camera".to_string());
            (
                Source::Data(d, ids),
                "dataset calibration",
                names.0,
                names.1,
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
            let what = "the images' header.frame_id";
            check_frame_name(&camera_frame, what, "--camera-frame")?;
            camera_frame
        }
    };
    Ok(Input {
        source,
        recorded_from,
        lidar_frame,
        camera_frame,
    })
}

/// Opens the bag at `path` with the topic flags and prints what it holds.
fn open_bag(a: &CalibrateArgs, path: &std::path::Path) -> Result<Bag> {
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
    Ok(bag)
}

/// Every frame run on its own.
struct Frames {
    /// (index into the source, its run), in order.
    runs: Vec<(usize, FrameRun)>,
    /// (index, why), frames that did not load or run.
    skipped: Vec<(usize, String)>,
    /// The recorded extrinsic (the first frame's), if any.
    recorded: Option<Pose>,
    /// The first frame's camera matrix and image size: the outputs'.
    k: Intrinsics,
    size: (usize, usize),
    /// The frames' edges for the refinement (when it runs).
    edges: Vec<FrameEdges>,
}

/// Runs the pipeline on the frames `which`, one at a time, with a line of progress each.
fn run_frames(
    a: &CalibrateArgs,
    plan: &mut Plan,
    source: &Source,
    which: &[usize],
) -> Result<Frames> {
    let opts = RunOptions {
        camera: a.camera,
        perturb_seed: None,
        corrupt: None,
        features: plan.features.clone(),
        window: plan.window,
        keep_matching_input: false,
    };
    let config = &mut plan.config;
    let mut ws = HostWorkspace::new(config);
    let mut runs: Vec<(usize, FrameRun)> = Vec::new();
    let mut skipped: Vec<(usize, String)> = Vec::new();
    let mut load_skipped: Vec<(usize, String)> = Vec::new();
    let (mut recorded, mut first) = (None, None);
    let mut edges: Vec<FrameEdges> = Vec::new();
    source.each(
        which,
        |i, sample| {
            for w in &sample.warnings {
                errln!("warning: {w}");
            }
            first.get_or_insert((sample.intrinsics, (sample.image.width, sample.image.height)));
            recorded = recorded.or(sample.calib);
            match run_frame(&sample, config, &mut ws, &opts) {
                Ok(r) => {
                    let done = runs.len() + skipped.len() + 1;
                    print_frame(done, which.len(), &sample, &r)?;
                    if let Some(obj) = plan.objective {
                        edges.push(FrameEdges::new(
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
    let (k, size) = first.context("no frame")?;
    Ok(Frames {
        runs,
        skipped,
        recorded,
        k,
        size,
        edges,
    })
}

/// One line of progress: frame `done` of `total`.
fn print_frame(done: usize, total: usize, sample: &Sample, r: &FrameRun) -> Result<()> {
    let own = match &r.outcome.result {
        Ok(o) => format!("own estimate {} inliers, {:.2} px", o.inliers, o.rms_px),
        Err(e) => format!("no estimate of its own ({e})"),
    };
    outln!(
        "frame {done}/{total} ({}): {} points, {} correspondences, {own} [{:.0} ms]",
        sample.id,
        sample.points.len(),
        r.correspondences.len(),
        r.outcome.timings_ms.total
    )
}

/// The pooled RANSAC estimate over every frame's correspondences and its quality.
struct Coarse {
    frames: Vec<FrameRun>,
    pooled: Result<Pooled, PoseError>,
    reports: Vec<FrameReport>,
    quality: Quality,
    pool_cfg: RansacConfig,
}

fn pool_frames(a: &CalibrateArgs, config: &Config, f: &Frames) -> Coarse {
    let frames: Vec<FrameRun> = f.runs.iter().map(|(_, r)| r.clone()).collect();
    let mut pool_cfg = config.ransac;
    pool_cfg.max_iterations = a.pool_iterations;
    let r = &a.pose.ransac;
    pool_cfg.sampling = r
        .sampling
        .sampling(r.prosac_growth.unwrap_or(a.pool_iterations));
    let pooled = pool(&frames, &f.k, &pool_cfg);
    let (reports, quality) = assess(&frames, &pooled, &pool_cfg, f.recorded.as_ref());
    Coarse {
        frames,
        pooled,
        reports,
        quality,
        pool_cfg,
    }
}

/// `--prior`, read (`tf_static` from the recording).
fn prior_info(
    a: &CalibrateArgs,
    file: Option<Pose>,
    recorded: Option<Pose>,
) -> Result<Option<PriorInfo>> {
    let pose = match (a.prior.as_deref(), file) {
        (_, Some(p)) => p,
        (Some(spec), None) => read_prior(spec, a.camera, recorded)?,
        (None, None) => return Ok(None),
    };
    Ok(Some(PriorInfo {
        source: format!("--prior {}", a.prior.as_deref().unwrap_or("")),
        pose,
        uncertainty_deg: a.prior_deg,
        uncertainty_m: a.prior_m,
    }))
}

/// The pooled dense refinement's result.
struct Refinement {
    result: refine::Refined,
    assessed: refine::Assessed,
    starts: Vec<Pose>,
    cfg: RefineConfig,
    ms: f64,
}

/// The refinement's start poses: the prior, or clusters of the frames' coarse poses and the
/// pooled one.
fn starts(coarse: &Coarse, prior: Option<&PriorInfo>, cfg: &mut RefineConfig) -> Vec<Pose> {
    if let Some(p) = prior {
        let u = p.uncertainty_deg;
        cfg.tilt_offsets_deg = vec![-u, 0.0, u];
        cfg.pan_offsets_deg = vec![-u, 0.0, u];
        cfg.roll_offsets_deg = vec![-u, 0.0, u];
        cfg.scan_azimuth_step_deg = None;
        return vec![p.pose];
    }
    let mut poses: Vec<Pose> = coarse
        .frames
        .iter()
        .filter_map(|f| f.outcome.result.as_ref().ok().map(|o| o.pose))
        .collect();
    if let (Ok(p), false) = (&coarse.pooled, coarse.quality.verdict == Verdict::Failed) {
        poses.push(p.outcome.pose);
    }
    // No rig has its camera 5 m or more from its LiDAR: such a pose is no start.
    poses.retain(|p| p.inverse().translation.norm() < 5.0);
    refine::cluster_starts(&poses, 4)
        .into_iter()
        .map(|c| c.0)
        .collect()
}

/// Refines all 6 DoF over all frames from the start poses (docs/calibrate.md); `None` when
/// there is no start.
fn refine_frames(
    objective: Objective,
    frames: &mut Frames,
    coarse: &Coarse,
    prior: Option<&PriorInfo>,
) -> Option<Refinement> {
    let t = std::time::Instant::now();
    let mut cfg = RefineConfig {
        objective,
        ..RefineConfig::default()
    };
    let starts = starts(coarse, prior, &mut cfg);
    if starts.is_empty() {
        errln!("refine: no coarse pose in any frame: nothing to refine");
        return None;
    }
    for f in &mut frames.edges {
        // The full-circle scan needs every direction.
        let around: &[Pose] = if cfg.scan_azimuth_step_deg.is_some() {
            &[]
        } else {
            &starts
        };
        f.restrict(around, 4 * cfg.max_points);
    }
    let mut progress = |l: String| {
        errln!("{l}");
    };
    let result = refine::refine(
        &frames.edges,
        &starts,
        &cfg,
        frames.recorded.as_ref(),
        &mut progress,
    )?;
    // The drift check's reference: the user's prior, else the pooled estimate when its frames
    // agree (a tighter bound than the coarse stage's fixed one).
    let agreeing = coarse_bound(coarse);
    let bound = prior.or(agreeing.as_ref());
    let assessed = refine::assess(&frames.edges, &result, &cfg, bound, &mut progress);
    Some(Refinement {
        result,
        assessed,
        starts,
        cfg,
        ms: t.elapsed().as_secs_f64() * 1e3,
    })
}

/// The pooled estimate and its frames' spread as the refinement's drift bound, when the pooled
/// stage's verdict is `good` ([`refine::agreeing_coarse`]).
fn coarse_bound(coarse: &Coarse) -> Option<PriorInfo> {
    let q = &coarse.quality;
    let pooled = coarse.pooled.as_ref().ok()?;
    match (q.verdict, q.spread_median_deg, q.spread_median_m) {
        (Verdict::Good, Some(d), Some(m)) => {
            Some(refine::agreeing_coarse(pooled.outcome.pose, d, m))
        }
        _ => None,
    }
}

/// What the run concludes: the estimate, its verdict and why.
struct Conclusion {
    est: Option<Pose>,
    verdict: Verdict,
    why: String,
    rule: String,
    ref_error: Option<RegistrationError>,
}

fn conclude(
    objective: Option<Objective>,
    coarse: &Coarse,
    refined: Option<&Refinement>,
    recorded: Option<Pose>,
) -> Conclusion {
    let q = &coarse.quality;
    let (est, verdict, why, rule) = match (objective, refined) {
        (None, _) => (
            coarse.pooled.as_ref().ok().map(|p| p.outcome.pose),
            q.verdict,
            q.failure.clone().unwrap_or_else(|| q.rule.clone()),
            q.rule.clone(),
        ),
        (Some(_), None) => (
            None,
            Verdict::Failed,
            "refinement: no coarse pose in any frame".to_string(),
            refine::rule(),
        ),
        (Some(_), Some(r)) => {
            let reasons = &r.assessed.quality.reasons;
            let why = if reasons.is_empty() {
                refine::rule()
            } else {
                reasons.join("; ")
            };
            (
                Some(r.result.pose),
                r.assessed.quality.verdict,
                why,
                refine::rule(),
            )
        }
    };
    let ref_error = est
        .zip(recorded)
        .map(|(e, r)| RegistrationError::between(&r, &e));
    Conclusion {
        est,
        verdict,
        why,
        rule,
        ref_error,
    }
}

/// `eepnet calibrate`.
pub fn calibrate(a: &CalibrateArgs) -> Result<()> {
    let mut plan = plan(a)?;
    let input = open_input(a)?;
    let which = select(input.source.len(), a.max_frames, a.frames.as_deref())?;
    let mut frames = run_frames(a, &mut plan, &input.source, &which)?;
    let coarse = pool_frames(a, &plan.config, &frames);
    let prior = prior_info(a, plan.prior_file, frames.recorded)?;
    let refined = plan
        .objective
        .and_then(|o| refine_frames(o, &mut frames, &coarse, prior.as_ref()));
    let end = conclude(plan.objective, &coarse, refined.as_ref(), frames.recorded);
    let run = Run {
        a,
        plan: &plan,
        input: &input,
        frames: &frames,
        coarse: &coarse,
        refined: refined.as_ref(),
        prior: prior.as_ref(),
        end: &end,
    };
    run.print()?;
    run.write()?;
    if end.verdict == Verdict::Failed {
        let why = if plan.objective.is_some() {
            end.why.clone()
        } else {
            coarse
                .quality
                .failure
                .clone()
                .unwrap_or_else(|| "no other frame supports the pooled estimate".into())
        };
        return Err(NoPose(format!("calibration failed: {why}")).into());
    }
    Ok(())
}

/// Everything a finished run reports and writes.
struct Run<'a> {
    a: &'a CalibrateArgs,
    plan: &'a Plan,
    input: &'a Input,
    frames: &'a Frames,
    coarse: &'a Coarse,
    refined: Option<&'a Refinement>,
    prior: Option<&'a PriorInfo>,
    end: &'a Conclusion,
}

impl Run<'_> {
    /// The summary on stdout.
    fn print(&self) -> Result<()> {
        outln!()?;
        self.print_coarse()?;
        match self.refined {
            Some(r) => self.print_refined(r)?,
            None if self.plan.objective.is_some() => {
                outln!("refinement: no coarse pose to start from")?
            }
            None => {}
        }
        outln!("verdict: {} ({})", self.end.verdict.name(), self.end.rule)
    }

    fn print_coarse(&self) -> Result<()> {
        let (q, n) = (&self.coarse.quality, self.coarse.frames.len());
        match &self.coarse.pooled {
            Ok(p) => outln!(
                "pooled RANSAC over {n} frames: {} inliers of {} correspondences, RMS {:.2} px (verdict of that stage: {})",
                p.outcome.inliers,
                p.correspondences,
                p.outcome.rms_px,
                q.verdict.name()
            )?,
            Err(e) => outln!("no pooled RANSAC estimate: {e}")?,
        }
        match self.end.est {
            Some(pose) => {
                outln!("T_lidar_to_camera (p_cam = T p_lidar):")?;
                for r in pose.to_row_major_4x4().chunks(4) {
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
            q.frames_with_estimate,
            q.frames,
            fmt(q.spread_median_deg, "deg"),
            fmt(q.spread_median_m, "m")
        )?;
        outln!(
            "frames agreeing (own estimate within {AGREE_DEG} deg and {AGREE_M} m): {} of {} ({:.0} %); supporting (>= {} pooled inliers): {}",
            q.frames_agreeing,
            q.frames,
            q.agree_share * 100.0,
            eepnet_host::run::calibrate::SUPPORT_MIN_INLIERS,
            q.frames_supporting
        )?;
        if let Some(e) = &self.end.ref_error {
            outln!(
                "against the recorded extrinsic ({}): geodesic {:.3} deg, translation {:.3} m, RRE {:.3} deg",
                self.input.recorded_from, e.geodesic_deg, e.rte_m, e.rre_deg
            )?;
        }
        Ok(())
    }

    fn print_refined(&self, r: &Refinement) -> Result<()> {
        let q = &r.assessed.quality;
        outln!(
            "refined ({}) from {} start pose(s) over {} frames ({} with edges in view) [{:.1} s]: score {:.4} ({:.2} x chance), moved {:.3} deg {:.3} m off the pooled coarse pose",
            match r.cfg.objective { Objective::Edges => "edges", Objective::Mi => "mi" },
            r.starts.len(),
            q.frames,
            q.frames_in_view,
            r.ms / 1e3,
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
        for (p, u) in r.assessed.profiles.iter().zip(&q.uncertainty) {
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
        if let Some(p) = self.prior {
            outln!(
                "against the prior ({}): geodesic {:.3} deg, translation {:.3} m (its uncertainty {} deg, {} m)",
                p.source,
                eepnet_core::protocol::metrics::geodesic_deg(&p.pose, &r.result.pose),
                (p.pose.translation - r.result.pose.translation).norm(),
                p.uncertainty_deg,
                p.uncertainty_m
            )?;
        }
        for reason in &q.reasons {
            outln!("  doubt: {reason}")?;
        }
        Ok(())
    }

    /// The output set, built beside `--out` and swapped in at the end.
    fn write(&self) -> Result<()> {
        let set = OutputSet::begin(&self.a.out, "--out", OUTPUT_NAMES)?;
        let mut written = Vec::new();
        let mut put = |name: &str, bytes: &[u8]| -> Result<()> {
            eepnet_io::files::write_atomic(&set.path(name), bytes)?;
            written.push(name.to_string());
            Ok(())
        };
        let calib = self.calibration_json()?;
        put(
            "calibration.json",
            format!("{}\n", serde_json::to_string_pretty(&calib)?).as_bytes(),
        )?;
        if let Some(o) = &self.deployable() {
            put("calibration.urdf", o.urdf()?.as_bytes())?;
            put("calibration.yaml", o.autoware_yaml()?.as_bytes())?;
            put("tf.txt", o.tf_line()?.as_bytes())?;
            put("kitti_calib.txt", o.kitti(&self.frames.k).as_bytes())?;
        }
        if let Some(pose) = self.end.est {
            for (name, fig) in self.overlays(pose)? {
                eepnet_host::report::picture::save(&fig, &set.path(&name))?;
                written.push(name);
            }
        }
        set.commit()?;
        outln!("wrote {}: {}", self.a.out.display(), written.join(", "))
    }

    /// The deployable files' contents: none for a failed calibration; a doubtful one's carry
    /// the verdict in a comment.
    fn deployable(&self) -> Option<Outputs> {
        let (end, input) = (self.end, self.input);
        end.est.filter(|_| end.verdict != Verdict::Failed).map(|p| Outputs {
            t_lidar_to_camera: p,
            lidar_frame: input.lidar_frame.clone(),
            camera_frame: input.camera_frame.clone(),
            note: (end.verdict != Verdict::Good).then(|| {
                format!(
                    "verdict: {} ({}); check overlay_best.png and overlay_worst.png before using it",
                    end.verdict.name(),
                    end.why
                )
            }),
        })
    }

    /// Overlays of the frames with the most and the fewest pooled inliers.
    fn overlays(&self, pose: Pose) -> Result<Vec<(String, image::RgbImage)>> {
        let (reports, runs) = (&self.coarse.reports, &self.frames.runs);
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
        let mut pictures = Vec::new();
        let recorded_from = self.input.recorded_from;
        self.input.source.each(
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
        Ok(pictures)
    }

    /// `calibration.json`.
    fn calibration_json(&self) -> Result<Value> {
        let (end, f) = (self.end, self.frames);
        let k = &f.k;
        Ok(json!({
            "verdict": end.verdict.name(),
            "why": end.why,
            "convention": "p_cam = T_lidar_to_camera * p_lidar: homogeneous 4 x 4, row-major, metres; the LiDAR frame as its sweeps are recorded, the camera frame the optical one (x right, y down, z forward) of the pinhole camera `intrinsics`",
            "T_lidar_to_camera": end.est.as_ref().map(pose_json),
            "T_camera_to_lidar": end.est.as_ref().map(|p| pose_json(&p.inverse())),
            "lidar_frame": self.input.lidar_frame,
            "camera_frame": self.input.camera_frame,
            "intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": f.size.0, "height": f.size.1},
            "quality": self.quality_json()?,
            "uncertainty": self.refined.map(|r| {
                r.assessed.quality.uncertainty.iter().map(|u| (u.axis.to_string(), json!({"sigma": u.sigma, "unit": u.unit, "from": u.from}))).collect::<serde_json::Map<String, Value>>()
            }),
            "pool": if self.plan.objective.is_some() { serde_json::to_value(&self.coarse.quality)? } else { Value::Null },
            "refinement": self.refined.map(|r| json!({
                "objective": r.cfg.objective,
                "sigmas_px": r.cfg.sigmas,
                "starts": r.starts.iter().map(pose_json).collect::<Vec<_>>(),
                "start_used": r.result.start,
                "coarse_T_lidar_to_camera": pose_json(&r.result.coarse),
                "levels": r.result.levels,
                "profiles": r.assessed.profiles,
                "frames": r.assessed.frames,
                "ms": r.ms,
            })),
            "prior": self.prior_json(),
            "reference": f.recorded.map(|r| json!({
                "source": self.input.recorded_from,
                "T_lidar_to_camera": pose_json(&r),
                "error": end.ref_error.map(ErrorReport::from),
            })),
            "frames": self.frames_json(),
            "skipped": f.skipped.iter().map(|(i, e)| {
                let mut v = self.input.source.frame_json(*i);
                if let Value::Object(m) = &mut v { m.insert("reason".into(), json!(e)); }
                v
            }).collect::<Vec<_>>(),
            "source": self.source_json(),
            "settings": self.settings_json(),
            "eepnet_version": env!("CARGO_PKG_VERSION"),
        }))
    }

    fn quality_json(&self) -> Result<Value> {
        Ok(match self.refined {
            Some(r) => serde_json::to_value(&r.assessed.quality)?,
            None if self.plan.objective.is_some() => {
                json!({"verdict": "failed", "reasons": [self.end.why.clone()]})
            }
            None => serde_json::to_value(&self.coarse.quality)?,
        })
    }

    fn prior_json(&self) -> Option<Value> {
        self.prior.map(|p| {
            let d = self
                .refined
                .map(|r| RegistrationError::between(&p.pose, &r.result.pose));
            json!({
                "source": p.source,
                "T_lidar_to_camera": pose_json(&p.pose),
                "uncertainty_deg": p.uncertainty_deg,
                "uncertainty_m": p.uncertainty_m,
                "result_minus_prior": d.map(ErrorReport::from),
            })
        })
    }

    fn frames_json(&self) -> Vec<Value> {
        self.frames
            .runs
            .iter()
            .zip(&self.coarse.reports)
            .map(|((i, _), r)| {
                let mut v = serde_json::to_value(r).unwrap_or(Value::Null);
                if let (Value::Object(m), Value::Object(extra)) =
                    (&mut v, self.input.source.frame_json(*i))
                {
                    m.extend(extra);
                }
                v
            })
            .collect()
    }

    fn source_json(&self) -> Value {
        match &self.input.source {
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
                "max_dt_ms": self.a.max_dt_ms,
                "distortion_plumb_bob": b.distortion,
            }),
            Source::Data(d, ids) => json!({
                "data": d.root,
                "layout": format!("{:?}", d.layout),
                "camera": self.a.camera,
                "frames": ids.len(),
            }),
        }
    }

    fn settings_json(&self) -> Value {
        let (a, c) = (self.a, &self.plan.config);
        let hypotheses = match c.ransac.hypotheses {
            HypothesisSource::FromGuide => "guide",
            HypothesisSource::Epnp => "epnp",
        };
        json!({
            "features": a.net.features().name(),
            // The file the run's network came from (the built-in one's name when none was
            // named), null without a network.
            "model": match &self.plan.features {
                FeatureSource::Model(net) => Some(net.path().display().to_string()),
                _ => None,
            },
            "window": self.plan.window,
            "pipeline": a.pose.pipeline,
            "threshold_px": c.ransac.threshold_px,
            "sample_size": c.ransac.sample_size,
            "frame_iterations": c.ransac.max_iterations,
            "frame_hypotheses": hypotheses,
            "pool_iterations": a.pool_iterations,
            "pool_min_inliers": self.coarse.pool_cfg.min_inliers,
            "min_inliers": c.ransac.min_inliers,
        })
    }
}
