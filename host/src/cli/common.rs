//! What the commands that run the pipeline share: the feature source, loading a frame with its
//! warnings, the "no pose" outcome (exit status 3), and the ceilings on sizes given on the
//! command line (each refused with an error that says the bound).

use std::path::Path;

use anyhow::{bail, ensure, Context, Result};
use clap::ValueEnum;
use eepnet_core::pipeline::{Config, ConfigField};
use eepnet_core::pose::ransac::{HypothesisSource, RansacConfig, RansacSetting};
use eepnet_core::pose::sampler::Sampling;
use eepnet_core::prior::PriorConfig;
use eepnet_core::Pose;
use eepnet_host::run::network::{default_model_path, BuiltInModel, Network};
use eepnet_host::run::register::FeatureSource;
use eepnet_host::run::register::WindowMode;
use std::sync::Arc;

/// Where descriptors come from.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum Features {
    /// Ground-truth position codes: checks the pipeline and the calibration, not a network.
    Oracle,
    /// The built-in CNN (ONNX, run by tract; `calibrate` has its own), or the one given with
    /// `--model`.
    Model,
    /// An ablation: the CNN with its camera descriptors set to zero, so that guided matching
    /// pairs each LiDAR edge with the nearest camera edge in its corridor (the distance term
    /// alone); the reflectance side and the view head as `model`.
    ModelNoCamera,
}

impl Features {
    /// Lower-case name, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Oracle => "oracle",
            Self::Model => "model",
            Self::ModelNoCamera => "model-no-camera",
        }
    }
}

/// Where the descriptors come from: the flags shared by every command that runs the CNN.
#[derive(clap::Args, Debug, Clone)]
pub struct FeatureArgs {
    /// Descriptor source: `model` (the CNN; the default), `oracle` (ground-truth position
    /// codes, a check of the pipeline and of a dataset's calibration, not a product) or
    /// `model-no-camera` (an ablation: the CNN's camera descriptors zeroed).
    #[arg(long, value_enum)]
    pub features: Option<Features>,
    /// ONNX model for `--features model` or `model-no-camera` (default: `$EEPNET_MODEL`, else the
    /// one built into this binary for the command: models/eepnet-micro-cpu.onnx for `calibrate`,
    /// models/eepnet-micro-sep-h32-corridor2.onnx for the others).
    #[arg(long)]
    pub model: Option<std::path::PathBuf>,
    /// Threads the CNN runs a frame on (0: one per core). One is as fast for the built-in
    /// micro models (micro-sep-h32, micro-cpu, micro); the larger configs gain from more
    /// (bench/tract_vs_onnxruntime.last.txt).
    #[arg(long, default_value_t = 1)]
    pub cnn_threads: usize,
}

impl FeatureArgs {
    /// `--features`, `model` unless given.
    pub fn features(&self) -> Features {
        self.features.unwrap_or(Features::Model)
    }

    /// The feature source ([`feature_source`]) for the run's `config`, with the per-frame
    /// built-in model unless `--model` or `$EEPNET_MODEL` names one.
    pub fn source(&self, config: &Config) -> Result<FeatureSource> {
        self.source_with(config, BuiltInModel::Registration)
    }

    /// [`FeatureArgs::source`] with `built_in` as the model when none is named.
    pub fn source_with(&self, config: &Config, built_in: BuiltInModel) -> Result<FeatureSource> {
        feature_source(
            self.features(),
            self.model.as_deref(),
            self.cnn_threads,
            config,
            built_in,
        )
    }
}

/// What a command that registers frames sets up from its flags, in this order: the run's
/// `Config` (from `builder`), the feature source loaded for it, and the window mode
/// (`--window`, else [`default_window`]), checked against the source.
pub fn run_setup(
    builder: ConfigBuilder,
    net: &FeatureArgs,
    window: &WindowArgs,
) -> Result<(Config, FeatureSource, WindowMode)> {
    let config = builder
        .window(window)
        .dense_by_default(dense_for(net.features()))
        .build()?;
    let features = net.source(&config)?;
    let mode = window.mode_or(default_window(&features, &config));
    check_window_source(mode, &features)?;
    Ok((config, features, mode))
}

/// Whether a frame runs dense matching beside the guided runs for a weak azimuth by default: with oracle features (their position codes single out the
/// partner in the whole image, so the dense run rescues a prior looking the wrong way), not
/// with the model (its dense run won none of the weak cases of the training drive,
/// docs/matching.md).
pub fn dense_for(features: Features) -> bool {
    features == Features::Oracle
}

/// The window mode when `--window` is not given: `model` for a network in the geometry-first
/// pipeline (the azimuth search starts from its window; a model with no view head of its own
/// uses its matching layer's matchability, [`Network::view_weights`]), else `off` (oracle
/// features have no view head; the paper's pipeline has no window).
pub fn default_window(features: &FeatureSource, config: &Config) -> WindowMode {
    match features {
        FeatureSource::Model(_) if config.prior.enabled => WindowMode::Model,
        _ => WindowMode::Off,
    }
}

/// The feature source for `features`; `model` is the `--model` path, if given; the CNN runs one
/// frame on `cnn_threads` threads (0: one per core), on the map size and descriptor width of
/// the run's `config`. Loading the network (and refusing a file that is not ONNX or has the
/// wrong shapes) happens here, once.
pub fn feature_source(
    features: Features,
    model: Option<&Path>,
    cnn_threads: usize,
    config: &Config,
    built_in: BuiltInModel,
) -> Result<FeatureSource> {
    match features {
        Features::Oracle => {
            if let Some(m) = model {
                bail!(
                    "--model {} needs --features model (--features oracle uses no network)",
                    m.display()
                );
            }
            Ok(FeatureSource::Oracle)
        }
        Features::Model | Features::ModelNoCamera => {
            check_threads("--cnn-threads", cnn_threads)?;
            let cfg = config;
            let net = load_model(model, cfg.projection.height, cfg.projection.width, built_in)?
                .with_threads(resolve_threads(cnn_threads))
                .with_camera_ablated(features == Features::ModelNoCamera);
            anyhow::ensure!(
                net.dim() == cfg.descriptor_dim,
                "{}: {}-d descriptors, the pipeline is built for {}",
                net.path().display(),
                net.dim(),
                cfg.descriptor_dim
            );
            Ok(FeatureSource::Model(Arc::new(net)))
        }
    }
}

/// The network for a `map_height x map_width` map: `model` when given (else `$EEPNET_MODEL`
/// when set), checked first as a file (no FIFO or device, at most
/// [`eepnet_io::files::MAX_MODEL_BYTES`]); else the built-in model `built_in`.
pub fn load_model(
    model: Option<&Path>,
    map_height: usize,
    map_width: usize,
    built_in: BuiltInModel,
) -> Result<Network> {
    let path = match model {
        Some(p) => p.to_path_buf(),
        None if std::env::var_os("EEPNET_MODEL").is_some() => default_model_path(),
        None => {
            return Network::load_built_in(built_in, map_height, map_width)
                .with_context(|| rows_hint(map_height))
        }
    };
    // A FIFO or a device in place of the model would block or never end.
    if let Some(why) = eepnet_io::files::describe_path(&path) {
        bail!("model {why}");
    }
    let len = std::fs::metadata(&path).map_or(0, |m| m.len());
    let cap = eepnet_io::files::MAX_MODEL_BYTES;
    ensure!(
        len <= cap,
        "model {}: {len} bytes, more than the {cap} a model file may have",
        path.display()
    );
    eepnet_io::output::note_input(&path);
    Network::load(&path, map_height, map_width).with_context(|| rows_hint(map_height))
}

/// What a network that cannot take the map says beside its error.
fn rows_hint(map_height: usize) -> String {
    format!(
        "the network on a {map_height}-row map (--map-rows; the shipped model needs at least 32)"
    )
}

/// `n`, or one per core when `n` is 0.
pub fn resolve_threads(n: usize) -> usize {
    if n > 0 {
        n
    } else {
        cores()
    }
}

/// This machine's cores.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Threads per core a thread flag may ask for: more only wait on each other.
pub const THREADS_PER_CORE: usize = 4;

/// Refuses more than [`THREADS_PER_CORE`] threads per core for `flag`.
pub fn check_threads(flag: &str, n: usize) -> Result<()> {
    let max = THREADS_PER_CORE * cores();
    ensure!(
        n <= max,
        "{flag} {n}: at most {max} ({THREADS_PER_CORE} per core of this machine's {})",
        cores()
    );
    Ok(())
}

/// Most seeded perturbations per frame (`--perturbations`).
pub const MAX_PERTURBATIONS: usize = 100_000;

/// Most cases (frames x perturbations) one `eval` or `dataset` run takes.
pub const MAX_CASES: usize = 10_000_000;

/// Refuses `--perturbations` outside 1 ..= [`MAX_PERTURBATIONS`], and `frames x perturbations`
/// above [`MAX_CASES`]; returns the number of cases.
pub fn check_cases(frames: usize, perturbations: usize) -> Result<usize> {
    ensure!(
        (1..=MAX_PERTURBATIONS).contains(&perturbations),
        "--perturbations must be 1 to {MAX_PERTURBATIONS}, not {perturbations}"
    );
    frames
        .checked_mul(perturbations)
        .filter(|&n| n <= MAX_CASES)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{frames} frames x {perturbations} perturbations: more than the {MAX_CASES} cases one run takes"
            )
        })
}

/// Checks before the work that `path` (given with `flag`) can be written as a PNG picture.
pub fn check_picture_path(path: &Path, flag: &str) -> Result<()> {
    use eepnet_io::output::{resolve, Target};
    // `-`, a device or a FIFO takes the PNG whatever its name.
    let through = matches!(resolve(path, flag), Ok(Target::Stdout | Target::Through(_)));
    ensure!(
        through || image::ImageFormat::from_path(path).ok() == Some(image::ImageFormat::Png),
        "{flag} {}: the picture is a PNG, name it *.png",
        path.display()
    );
    eepnet_io::files::check_output_file(path, flag)
}

/// Registration ran and found no pose (or a calibration's verdict is `failed`): a result;
/// `main` exits with status 3.
#[derive(Debug)]
pub struct NoPose(pub String);

impl std::fmt::Display for NoPose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "no pose: {}", self.0)
    }
}

impl std::error::Error for NoPose {}

/// The largest RANSAC iteration cap of one frame (`--max-iterations`): with the most
/// correspondences a frame gives, a run of them takes seconds, not hours.
pub const MAX_FRAME_ITERATIONS: u64 = 100_000;
/// The most LiDAR edge pixels of the window stage (`--window-edges`; the edge stage selects at
/// most a few thousand).
pub const MAX_WINDOW_EDGES: u64 = 20_000;

/// A clap value parser for a count from `LO` to `HI`: the bound is in the error, exit status 2.
pub fn count<const LO: u64, const HI: u64>(s: &str) -> Result<usize, String> {
    let v: u64 = s
        .trim()
        .parse()
        .map_err(|_| format!("not a whole number; give {LO} to {HI}"))?;
    if !(LO..=HI).contains(&v) {
        return Err(format!("must be {LO} to {HI}"));
    }
    usize::try_from(v).map_err(|_| format!("must be {LO} to {HI}"))
}

/// [`count`] as a `u32`.
pub fn count_u32<const LO: u64, const HI: u64>(s: &str) -> Result<u32, String> {
    let v = count::<LO, HI>(s)?;
    u32::try_from(v).map_err(|_| format!("must be {LO} to {HI}"))
}

/// A flag's value the command cannot run with (out of its stated range, or contradicting
/// another flag): a usage error like clap's own, `main` exits with status 2.
#[derive(Debug)]
pub struct Usage(pub String);

impl std::fmt::Display for Usage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Usage {}

/// `Err(Usage(..))` with a formatted message.
#[macro_export]
macro_rules! usage {
    ($($t:tt)*) => {
        return Err($crate::common::Usage(format!($($t)*)).into())
    };
}

/// Window-stage settings shared by `register`, `eval`, `demo` and `calibrate`.
#[derive(clap::Args, Debug, Clone)]
pub struct WindowArgs {
    /// Spend the LiDAR edge pixels inside the azimuth window the camera sees: `model` (the
    /// network's view head; the whole map when unsure), `oracle` (the true window, a check) or
    /// `off` (the whole map, as the paper). Default: `model` with `--features model` and
    /// `--pipeline geometry`, else `off`; `calibrate`: `model` only for a model with its own
    /// view head (the shipped one has none).
    #[arg(long, value_enum)]
    pub window: Option<WindowMode>,
    /// Columns of the window (of the map's 1024).
    #[arg(long, default_value_t = Config::KITTI.window.width)]
    pub window_width: usize,
    /// Most LiDAR edge pixels selected inside the window, 1 to 20000.
    #[arg(long, default_value_t = Config::KITTI.window.max_edges,
          value_parser = count::<1, MAX_WINDOW_EDGES>)]
    pub window_edges: usize,
    /// Least view-head confidence (share of the view mass inside the window) to use it.
    #[arg(long, default_value_t = Config::KITTI.window.min_confidence)]
    pub window_min_confidence: f32,
}

impl WindowArgs {
    /// `--window`, or `default` when it is not given.
    pub fn mode_or(&self, default: WindowMode) -> WindowMode {
        self.window.unwrap_or(default)
    }
}

/// Refuses `--window model` with oracle features: they have no view head, so the window would
/// silently be the true one while the report said "model".
pub fn check_window_source(window: WindowMode, features: &FeatureSource) -> Result<()> {
    if window == WindowMode::Model && matches!(features, FeatureSource::Oracle) {
        bail!(
            "--window model needs --features model: oracle features have no view head \
             (--window oracle uses the true window)"
        );
    }
    Ok(())
}

/// RANSAC settings: one set of flags for every command that runs it (`register`, `eval`,
/// `calibrate`, `demo`, the pose benchmarks), defaults the pipeline's
/// ([`RansacConfig::GUIDED`] for `--pipeline geometry`, else [`RansacConfig::PAPER`]).
#[derive(clap::Args, Debug, Clone)]
pub struct RansacArgs {
    /// RANSAC inlier threshold, full-resolution pixels.
    #[arg(long, default_value_t = RansacConfig::PAPER.threshold_px)]
    pub threshold_px: f64,
    /// RANSAC iteration cap, 1 to 100000 (fewer are drawn when the inlier share found
    /// allows). Default: 500 with `--pipeline geometry` (it starts from the prior; measured no
    /// loss against 2000 on the training drive), 2000 with `--pipeline paper` and the pose
    /// benchmarks; OpenCV's is 100.
    #[arg(long, value_parser = count_u32::<1, MAX_FRAME_ITERATIONS>)]
    pub max_iterations: Option<u32>,
    /// Points per RANSAC sample, 4 (EPnP's least) to 8; OpenCV draws 5.
    #[arg(long, default_value_t = RansacConfig::PAPER.sample_size)]
    pub sample_size: usize,
    /// How RANSAC draws its samples (PROSAC: best-scored correspondences first).
    #[arg(long, value_enum, default_value_t = SamplingArg::Prosac)]
    pub sampling: SamplingArg,
    /// PROSAC's T_N: the draws after which its samples are uniform over all correspondences
    /// (default: the iteration cap).
    #[arg(long)]
    pub prosac_growth: Option<u32>,
    /// How a RANSAC sample becomes a hypothesis. Default: `guide` with `--pipeline geometry`
    /// (LM from the prior pose the matches were found around; EPnP where there is no prior),
    /// `epnp` with `--pipeline paper`, the pose benchmarks and `calibrate` (whose per-frame
    /// level prior may be far off on a side camera: docs/calibrate.md).
    #[arg(long = "ransac-hypotheses", value_enum)]
    pub ransac_hypotheses: Option<HypothesisSourceArg>,
}

impl RansacArgs {
    /// Writes these settings into `r` (the core checks them: [`RansacConfig::first_invalid`]);
    /// `r`'s own iteration cap stays unless `--max-iterations` is given.
    pub fn apply(&self, r: &mut RansacConfig) {
        r.threshold_px = self.threshold_px;
        r.max_iterations = self.max_iterations.unwrap_or(r.max_iterations);
        r.sample_size = self.sample_size;
        let growth = self.prosac_growth.unwrap_or(r.max_iterations);
        r.sampling = self.sampling.sampling(growth);
        r.min_inliers = r.min_inliers.max(self.sample_size + 1);
        if let Some(h) = self.ransac_hypotheses {
            r.hypotheses = h.hypotheses();
        }
    }
}

/// The flag that sets RANSAC setting `s` and its value in `r`; `None` for one no flag sets.
pub fn ransac_flag(r: &RansacConfig, s: RansacSetting) -> Option<(&'static str, String)> {
    Some(match s {
        RansacSetting::Threshold => ("--threshold-px", r.threshold_px.to_string()),
        RansacSetting::MaxIterations => ("--max-iterations", r.max_iterations.to_string()),
        RansacSetting::SampleSize => ("--sample-size", r.sample_size.to_string()),
        RansacSetting::Sampling => match r.sampling {
            Sampling::Prosac { growth_samples } => ("--prosac-growth", growth_samples.to_string()),
            Sampling::Uniform => return None,
        },
        RansacSetting::Confidence => ("--confidence", r.confidence.to_string()),
        RansacSetting::Sprt => return None,
    })
}

/// Pose-stage settings shared by `register`, `eval` and `calibrate`: RANSAC and the pipeline.
#[derive(clap::Args, Debug, Clone)]
pub struct PoseArgs {
    #[command(flatten)]
    pub ransac: RansacArgs,
    /// The pipeline: `geometry` runs the level rig prior (azimuth search, prior pose by EPnP on
    /// the pairs it predicts) and keeps the matching pose only when its edge score is better;
    /// `paper` is the paper's pose from matching alone (the ablation).
    #[arg(long, value_enum, default_value_t = PipelineArg::Geometry)]
    pub pipeline: PipelineArg,
    /// Most camera pitch off level the prior searches, degrees, 0 to 45 (roll: half of it).
    #[arg(long, default_value_t = PriorConfig::LEVEL.tilt_tolerance_deg)]
    pub tilt_tolerance: f32,
    /// Guided matching (`--pipeline geometry`): each LiDAR edge pixel is matched only against
    /// the camera edge pixels within this radius of where the prior pose puts it, crop pixels
    /// (half the full resolution), 0 to 64; 0 runs the dense matching layer instead.
    #[arg(long, default_value_t = PriorConfig::LEVEL.corridor_px)]
    pub corridor_px: f32,
    /// Weight of the distance to the predicted pixel in the guided matching's scores, 0 to 1000
    /// (0: the descriptors alone; large: the nearest camera edge pixel wins).
    #[arg(long, default_value_t = PriorConfig::LEVEL.corridor_distance_weight)]
    pub corridor_weight: f32,
    /// Rounds of guided matching, 1 to 4: each matches around the pose of the round before, in
    /// corridors of half its radius.
    #[arg(long, default_value_t = PriorConfig::LEVEL.corridor_rounds,
          value_parser = clap::value_parser!(u8).range(1..=4))]
    pub corridor_rounds: u8,
    /// Pair budget of one guided-matching run, 1024 to 1048576: each LiDAR edge pixel in view
    /// may take its share (at most 64, at least 1), nearest first, so a run scores at most
    /// the larger of this and the number of those pixels.
    #[arg(long, default_value_t = PriorConfig::LEVEL.corridor_pairs)]
    pub corridor_pairs: u32,
    /// Row budget of one guided-matching run, 64 to 65536: when more LiDAR edge pixels are in
    /// reach of the camera edges, every k-th of them is matched (k the least that leaves at
    /// most this many). A wider --corridor-px reaches more rows: widen this with it.
    #[arg(long, default_value_t = PriorConfig::LEVEL.corridor_rows)]
    pub corridor_rows: u32,
    /// RANSAC's iteration cap for the azimuth's runners-up (the second and third hypotheses
    /// of a weak azimuth), 1 to 100000; the estimate's run keeps --ransac-iterations.
    #[arg(long, default_value_t = PriorConfig::LEVEL.alternative_iterations)]
    pub alternative_iterations: u32,
    /// Guided matching's pair budget for the azimuth's runners-up, 1024 to 1048576; the
    /// estimate's run keeps --corridor-pairs.
    #[arg(long, default_value_t = PriorConfig::LEVEL.alternative_pairs)]
    pub alternative_pairs: u32,
    /// Step of the azimuth search's coarse scan when it spans the whole circle (no usable
    /// view-head window), degrees, above 0 and at most 10; its peaks are searched again at
    /// the coarse step (0.5 deg). Default 1; `calibrate` 0.5.
    #[arg(long)]
    pub full_circle_step: Option<f32>,
    /// Run dense matching beside the guided one when the azimuth search had no clear winner,
    /// as one more hypothesis: it finds partners no prior looking the wrong way can, at the
    /// dense layer's cost. The default with `--features oracle` (globally distinctive
    /// descriptors); off with the model, whose dense run never won on the training drive
    /// (docs/matching.md).
    #[arg(long, overrides_with = "no_dense_fallback")]
    pub dense_fallback: bool,
    /// Never run dense matching beside the guided one (the default with the model).
    #[arg(long, overrides_with = "dense_fallback")]
    pub no_dense_fallback: bool,
    /// Azimuth hypotheses tested when the search had no clear winner, 1 to 3: the best and
    /// the runners-up, each with its own prior pose and guided matching; the one whose RANSAC
    /// inliers carry the most match probability times the fourth power of its matching pose's
    /// edge score goes on. Default: 3; 1 in
    /// `calibrate`, whose pooled frames agree best on the estimate alone (docs/calibrate.md).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=3))]
    pub hypotheses: Option<u8>,
    /// The matching pose replaces the prior only when its edge score beats the prior's by this
    /// factor (at least 1; a weak azimuth's prior yields to any matching pose).
    #[arg(long, default_value_t = PriorConfig::LEVEL.replace_factor)]
    pub replace_factor: f32,
    /// Rows of the reflectance map: the LiDAR's ring count, 16 to 128 and a multiple of 4 (the
    /// CNN's stride): 64 for KITTI's HDL-64E (the default), 128 for a 128-beam sensor. A sweep
    /// whose ring field holds a ring at or above it is refused; fewer rings leave rows empty.
    #[arg(long, default_value_t = 64, value_parser = map_rows)]
    pub map_rows: usize,
}

/// `--map-rows`: 16 to 128, a multiple of 4.
fn map_rows(s: &str) -> Result<usize, String> {
    let n = count::<16, 128>(s)?;
    if n % 4 != 0 {
        return Err(format!("{n} is not a multiple of 4 (the CNN's stride)"));
    }
    Ok(n)
}

/// `--pipeline`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PipelineArg {
    /// Geometry first: the level rig prior, then matching where it scores better.
    Geometry,
    /// The paper's: the pose from dense matching, EPnP + RANSAC alone.
    Paper,
}

/// `--sampling`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SamplingArg {
    /// PROSAC: the best-scored matches first, widening to all (Chum and Matas 2005).
    Prosac,
    /// Uniform over all correspondences, as OpenCV's solvePnPRansac.
    Uniform,
}

/// `--ransac-hypotheses`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum HypothesisSourceArg {
    /// LM on the sample from the prior pose (`HypothesisSource::FromGuide`).
    Guide,
    /// EPnP on the sample, as the paper.
    Epnp,
}

impl HypothesisSourceArg {
    /// The core's setting.
    pub fn hypotheses(self) -> HypothesisSource {
        match self {
            Self::Guide => HypothesisSource::FromGuide,
            Self::Epnp => HypothesisSource::Epnp,
        }
    }
}

impl SamplingArg {
    /// The core's rule, PROSAC with `T_N = growth` draws.
    pub fn sampling(self, growth: u32) -> Sampling {
        match self {
            Self::Prosac => Sampling::Prosac {
                growth_samples: growth,
            },
            Self::Uniform => Sampling::Uniform,
        }
    }
}

impl PoseArgs {
    /// Writes these settings into `config` ([`ConfigBuilder::build`] checks them).
    fn apply(&self, config: &mut Config) {
        let geometry = self.pipeline == PipelineArg::Geometry;
        if self.map_rows != config.projection.height {
            config.projection.height = self.map_rows;
            config.projection.rings = self.map_rows;
            config.laser_ids.rings = self.map_rows;
            // Room for the sweep: about 2400 points a ring (a 2048-column sensor's).
            config.max_points = config.max_points.max(self.map_rows * 2400);
        }
        if !geometry {
            config.ransac = RansacConfig::PAPER;
        }
        self.ransac.apply(&mut config.ransac);
        config.prior = PriorConfig {
            enabled: geometry,
            tilt_tolerance_deg: self.tilt_tolerance,
            corridor_px: self.corridor_px,
            corridor_distance_weight: self.corridor_weight,
            corridor_rounds: self.corridor_rounds,
            corridor_pairs: self.corridor_pairs,
            corridor_rows: self.corridor_rows,
            alternative_iterations: self.alternative_iterations,
            alternative_pairs: self.alternative_pairs,
            full_circle_step_deg: self
                .full_circle_step
                .unwrap_or(config.prior.full_circle_step_deg),
            dense_when_weak: self.dense_fallback,
            hypotheses: self.hypotheses.unwrap_or(config.prior.hypotheses),
            replace_factor: self.replace_factor,
            ..config.prior
        };
    }
}

/// The one way a command builds its pipeline [`Config`]: [`Config::KITTI_GEOMETRY`] (the
/// default pipeline, geometry first), then the command's flags, checked by the
/// core ([`Config::validate`], the one copy of the rules) with the flag's name in the error.
#[derive(Debug, Clone, Copy)]
pub struct ConfigBuilder {
    config: Config,
    /// Neither `--dense-fallback` nor `--no-dense-fallback` was given: the command decides
    /// ([`ConfigBuilder::dense_by_default`]).
    dense_auto: bool,
    /// `--hypotheses` was not given ([`ConfigBuilder::hypotheses_by_default`]).
    hypotheses_auto: bool,
    /// `--ransac-hypotheses` was not given ([`ConfigBuilder::ransac_hypotheses_by_default`]).
    ransac_hypotheses_auto: bool,
    /// `--full-circle-step` was not given ([`ConfigBuilder::full_circle_step_by_default`]).
    full_circle_step_auto: bool,
}

impl Default for ConfigBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl ConfigBuilder {
    /// [`Config::KITTI_GEOMETRY`], as `register` and `eval` run it by default.
    pub fn new() -> Self {
        Self {
            config: Config::KITTI_GEOMETRY,
            dense_auto: true,
            hypotheses_auto: true,
            ransac_hypotheses_auto: true,
            full_circle_step_auto: true,
        }
    }

    /// The pose-stage flags (`PoseArgs`: RANSAC, `--pipeline`, the prior and its corridors).
    pub fn pose(mut self, args: &PoseArgs) -> Self {
        args.apply(&mut self.config);
        self.dense_auto = !(args.dense_fallback || args.no_dense_fallback);
        self.hypotheses_auto = args.hypotheses.is_none();
        self.ransac_hypotheses_auto = args.ransac.ransac_hypotheses.is_none();
        self.full_circle_step_auto = args.full_circle_step.is_none();
        self
    }

    /// The full-circle azimuth scan's step (`PriorConfig::full_circle_step_deg`), unless
    /// `--full-circle-step` said.
    pub fn full_circle_step_by_default(mut self, deg: f32) -> Self {
        if self.full_circle_step_auto {
            self.config.prior.full_circle_step_deg = deg;
        }
        self
    }

    /// How RANSAC's samples become hypotheses (`source`), unless `--ransac-hypotheses` said.
    pub fn ransac_hypotheses_by_default(mut self, source: HypothesisSource) -> Self {
        if self.ransac_hypotheses_auto {
            self.config.ransac.hypotheses = source;
        }
        self
    }

    /// A nominal extrinsic as the prior (`PriorConfig::nominal`; `register --prior`), turned
    /// within `+- turn_deg` (`PriorConfig::window_margin_deg`).
    pub fn nominal(mut self, pose: Option<Pose>, turn_deg: f32) -> Self {
        if pose.is_some() {
            self.config.prior.nominal = pose;
            self.config.prior.window_margin_deg = turn_deg;
        }
        self
    }

    /// The azimuth hypotheses of a weak azimuth (`n`), unless `--hypotheses` said.
    pub fn hypotheses_by_default(mut self, n: u8) -> Self {
        if self.hypotheses_auto {
            self.config.prior.hypotheses = n;
        }
        self
    }

    /// Dense matching beside the guided runs for a weak azimuth (`dense`), unless
    /// `--dense-fallback` or `--no-dense-fallback` said: every command turns it on for oracle
    /// features only ([`dense_for`]).
    pub fn dense_by_default(mut self, dense: bool) -> Self {
        if self.dense_auto {
            self.config.prior.dense_when_weak = dense;
        }
        self
    }

    /// The window-stage flags.
    pub fn window(mut self, args: &WindowArgs) -> Self {
        let w = &mut self.config.window;
        w.width = args.window_width;
        w.max_edges = args.window_edges;
        w.min_confidence = args.window_min_confidence;
        self
    }

    /// `inspect`'s map and filter: a `height x width` map, `levels` wavelet levels, and room
    /// for `points` points (at least the default's).
    pub fn map(mut self, height: usize, width: usize, levels: u8, points: usize) -> Self {
        let c = &mut self.config;
        c.projection.height = height;
        c.projection.width = width;
        c.wavelet.levels = levels;
        c.max_points = c.max_points.max(points);
        self
    }

    /// The configuration, or a usage error naming the flag of the first setting out of range.
    pub fn build(self) -> Result<Config> {
        validate(&self.config)?;
        Ok(self.config)
    }
}

/// Refuses a configuration the core would refuse ([`Config::validate`], the one copy of the
/// rules), before any work, naming the flag that sets the field and its value: a usage error
/// (exit status 2).
pub fn validate(config: &Config) -> Result<()> {
    use eepnet_core::pipeline::RegisterError;
    config.validate().map_err(|e| match e {
        RegisterError::InvalidConfig(field) => match flag_of(config, field) {
            Some((flag, value)) => {
                let bound = match field {
                    ConfigField::WindowWidth => {
                        format!(" ({} columns here)", config.projection.width)
                    }
                    ConfigField::WindowEdges => {
                        format!(" ({} here)", config.max_reflectance_edges())
                    }
                    _ => String::new(),
                };
                Usage(format!("{flag} {value}: must be {}{bound}", field.rule())).into()
            }
            None => anyhow::anyhow!("configuration: {field}"),
        },
        e => anyhow::anyhow!("configuration: {e}"),
    })
}

/// The command-line flag that sets `field`, and its value in `config`; `None` for a setting no
/// flag sets.
fn flag_of(config: &Config, field: ConfigField) -> Option<(&'static str, String)> {
    use eepnet_core::prior::PriorSetting as P;
    use ConfigField as F;
    let (w, r, p) = (&config.window, &config.ransac, &config.prior);
    Some(match field {
        F::WindowWidth => ("--window-width", w.width.to_string()),
        F::WindowEdges => ("--window-edges", w.max_edges.to_string()),
        F::WindowMinConfidence => ("--window-min-confidence", w.min_confidence.to_string()),
        F::MapHeight => ("--height", config.projection.height.to_string()),
        F::MapWidth => ("--width", config.projection.width.to_string()),
        F::Ransac(s) => return ransac_flag(r, s),
        F::Prior(P::TiltTolerance) => ("--tilt-tolerance", p.tilt_tolerance_deg.to_string()),
        F::Prior(P::CorridorRadius) => ("--corridor-px", p.corridor_px.to_string()),
        F::Prior(P::CorridorWeight) => {
            ("--corridor-weight", p.corridor_distance_weight.to_string())
        }
        F::Prior(P::CorridorRounds) => ("--corridor-rounds", p.corridor_rounds.to_string()),
        F::Prior(P::CorridorPairs) => ("--corridor-pairs", p.corridor_pairs.to_string()),
        F::Prior(P::CorridorRows) => ("--corridor-rows", p.corridor_rows.to_string()),
        F::Prior(P::FullCircleStep) => ("--full-circle-step", p.full_circle_step_deg.to_string()),
        F::Prior(P::AlternativePairs) => ("--alternative-pairs", p.alternative_pairs.to_string()),
        F::Prior(P::AlternativeIterations) => (
            "--alternative-iterations",
            p.alternative_iterations.to_string(),
        ),
        F::Prior(P::Hypotheses) => ("--hypotheses", p.hypotheses.to_string()),
        F::Prior(P::ReplaceFactor) => ("--replace-factor", p.replace_factor.to_string()),
        _ => return None,
    })
}
