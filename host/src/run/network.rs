//! The CNN (paper 3.2.2-3.2.3) from ONNX with tract: the shipped model's dense descriptors, and
//! the matching layer's weights stored beside them in the same file.
//!
//! The file (written by `train/export.py`) has two inputs, `camera` `1 x 1 x 160 x 512` and
//! `reflectance` `1 x 1 x 64 x 1024` (the core's crop and reflectance map, `0..255`), and two
//! outputs, `desc_camera` `1 x C x 40 x 128` and `desc_reflectance` `1 x C x 16 x 256` (stride
//! 4). The matching weights are the float initializer [`WEIGHTS_INITIALIZER`] in the core's
//! layout (`eepnet_core::matching::weights_len`). The model is optimised once for these fixed
//! shapes at load time; [`Network::run`] is then safe to call from several threads at once.
//! [`Network::with_threads`] spreads one frame's matrix products over a private thread pool
//! (tract's rayon executor); the default is one thread, which is what `eval` wants when it runs
//! frames in parallel.
//!
//! **Metadata** (`eepnet.*` properties, written by `export.py`) is range-checked on load by
//! [`ModelMetadata::parse`], before the graph is built: `eepnet.stride` a whole number from 1 to
//! [`MAX_STRIDE`] dividing the crop (160 x 512) and the map; `eepnet.dim` from 1 to [`MAX_DIM`]
//! and equal to the outputs' width; `eepnet.format` `eepnet-model-1`; `eepnet.steps` a whole
//! number; `eepnet.config` at most 64 printable characters. A missing key takes its default
//! (stride 4, config `unknown`).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, ensure, Context, Result};
use eepnet_core::frontend::{CropConfig, DenseDescriptors, DescriptorLayout, ViewHead};
use eepnet_core::pipeline::{
    DenseFeatures, FeatureNetwork, NetworkInputs, NetworkOutput, RegisterError, WindowSource,
};

/// The model's camera input height: the paper's crop, which the shipped model is trained on.
const CROP_HEIGHT: usize = CropConfig::PAPER.height;
/// The model's camera input width (see [`CROP_HEIGHT`]).
const CROP_WIDTH: usize = CropConfig::PAPER.width;
use crate::run::l2_tail;
use eepnet_core::matching::weights_len;
use tract_linalg::multithread::{multithread_tract_scope, Executor};
use tract_onnx::pb::ModelProto;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::OpState;
use tract_onnx::tract_core::plan::EvalContext;

/// Name of the initializer that carries the matching layer's weights.
pub const WEIGHTS_INITIALIZER: &str = "eepnet.matching_weights";

/// Name of the optional initializer with the view head's `C + 1` weights
/// (`eepnet_core::frontend::ViewHead`); models without it can still run the window stage on the
/// matching layer's reflectance matchability (`w_zr`, `b_zr`).
pub const VIEW_INITIALIZER: &str = "eepnet.view_weights";

/// The shipped model, relative to the workspace root: the one every per-frame command runs
/// (`register`, `eval`, `demo`, the firmware's recordings).
pub const DEFAULT_MODEL: &str = "models/eepnet-micro-sep-h32-corridor2.onnx";

/// The shipped model's bytes, built into the binary: `eepnet` runs its default model wherever
/// the binary is copied or installed, with no source tree beside it.
pub static SHIPPED_MODEL: &[u8] =
    include_bytes!("../../../models/eepnet-micro-sep-h32-corridor2.onnx");

/// The model `calibrate` runs by default, relative to the workspace root: offline, a recording's
/// pooled coarse stage gains more from descriptors that match better than from a faster CNN
/// (models/README.md: with the shipped per-frame model the rig-varied synthetic drives at 20
/// frames end `doubtful`, 14.5 and 70.7 deg off; with this one `good`, 0.055 and 0.049 deg).
pub const CALIBRATION_MODEL: &str = "models/eepnet-micro-cpu.onnx";

/// [`CALIBRATION_MODEL`]'s bytes, built into the binary.
pub static CALIBRATION_MODEL_BYTES: &[u8] = include_bytes!("../../../models/eepnet-micro-cpu.onnx");

/// Which of the two built-in models a command runs when no `--model` or `$EEPNET_MODEL` says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BuiltInModel {
    /// [`SHIPPED_MODEL`]: per-frame registration.
    Registration,
    /// [`CALIBRATION_MODEL_BYTES`]: `calibrate`.
    Calibration,
}

impl BuiltInModel {
    /// The ONNX bytes.
    pub fn bytes(self) -> &'static [u8] {
        match self {
            Self::Registration => SHIPPED_MODEL,
            Self::Calibration => CALIBRATION_MODEL_BYTES,
        }
    }

    /// The file it was built from, relative to the workspace root.
    pub fn file(self) -> &'static str {
        match self {
            Self::Registration => DEFAULT_MODEL,
            Self::Calibration => CALIBRATION_MODEL,
        }
    }

    /// How messages and reports name it.
    pub fn name(self) -> String {
        format!("{} (built in)", self.file())
    }
}

/// The default model's path: `$EEPNET_MODEL`, else [`DEFAULT_MODEL`] under the source tree this
/// binary was built from (what the tests read; the commands load the built-in bytes,
/// [`Network::load_built_in`], unless `$EEPNET_MODEL` is set).
pub fn default_model_path() -> PathBuf {
    if let Some(p) = std::env::var_os("EEPNET_MODEL") {
        return PathBuf::from(p);
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(DEFAULT_MODEL)
}

type Plan = Arc<TypedRunnableModel>;

/// One loaded, optimised feature extractor.
#[derive(Debug, Clone)]
pub struct Network {
    plan: Plan,
    /// `eps` of each output's L2 normalisation when it runs beside tract ([`l2_tail`]).
    tails: [Option<f32>; 2],
    /// Camera descriptors set to zero (an ablation, [`Network::with_camera_ablated`]).
    camera_ablated: bool,
    weights: Vec<f32>,
    view: Option<Vec<f32>>,
    dim: usize,
    /// Input pixels per feature cell.
    pub stride: usize,
    /// Training config name from the file's metadata (`eepnet.config`), if present.
    pub config: String,
    /// Map (height, width) of the reflectance input.
    pub map_shape: (usize, usize),
    path: PathBuf,
    executor: Executor,
    threads: usize,
}

/// Dense descriptor maps of one frame: channel-major (`C x H x W`) from [`Network::run`],
/// pixel-major (`H x W x C`) from [`Network::run_pixel_major`] (`layout` says which).
#[derive(Debug, Clone)]
pub struct DenseMaps {
    /// How `camera` and `reflectance` are laid out.
    pub layout: DescriptorLayout,
    /// Camera branch, `C x 40 x 128` (`40 x 128 x C` when `layout` is pixel-major).
    pub camera: Vec<f32>,
    /// Reflectance branch, `C x 16 x 256` (`16 x 256 x C` when `layout` is pixel-major).
    pub reflectance: Vec<f32>,
    /// Camera map (height, width).
    pub camera_shape: (usize, usize),
    /// Reflectance map (height, width).
    pub reflectance_shape: (usize, usize),
}

fn matching_weights(proto: &ModelProto) -> Result<Vec<f32>> {
    float_initializer(proto, WEIGHTS_INITIALIZER)?
        .with_context(|| format!("no initializer {WEIGHTS_INITIALIZER} (matching weights)"))
}

/// The float initializer `name`, `None` when the file has none of that name.
fn float_initializer(proto: &ModelProto, name: &str) -> Result<Option<Vec<f32>>> {
    let graph = proto.graph.as_ref().context("no graph")?;
    let Some(t) = graph.initializer.iter().find(|t| t.name == name) else {
        return Ok(None);
    };
    let w: Vec<f32> = if !t.raw_data.is_empty() {
        ensure!(t.raw_data.len() % 4 == 0, "{name}: bad length");
        t.raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    } else {
        t.float_data.clone()
    };
    ensure!(
        w.iter().all(|v| v.is_finite()),
        "{name} holds non-finite values"
    );
    Ok(Some(w))
}

/// Largest `eepnet.stride` taken.
pub const MAX_STRIDE: usize = 32;
/// Largest `eepnet.dim` taken.
pub const MAX_DIM: usize = 1024;

/// A model file's `eepnet.*` metadata, checked (module doc).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelMetadata {
    /// Input pixels per feature cell.
    pub stride: usize,
    /// Descriptor width, when given.
    pub dim: Option<usize>,
    /// Training config name.
    pub config: String,
}

impl ModelMetadata {
    /// Checks the `(key, value)` properties for a `map_height x map_width` map (module doc).
    pub fn parse(props: &[(&str, &str)], map_height: usize, map_width: usize) -> Result<Self> {
        let get = |k: &str| props.iter().find(|(key, _)| *key == k).map(|(_, v)| *v);
        let whole = |k: &str, v: &str| -> Result<u64> {
            v.trim()
                .parse::<u64>()
                .with_context(|| format!("metadata {k} = {v:?}: not a whole number"))
        };
        let stride = match get("eepnet.stride") {
            None => 4,
            Some(v) => {
                let s = whole("eepnet.stride", v)?;
                ensure!(
                    (1..=MAX_STRIDE as u64).contains(&s),
                    "metadata eepnet.stride = {s}: expected 1 to {MAX_STRIDE}"
                );
                let s = s as usize;
                ensure!(
                    [CROP_HEIGHT, CROP_WIDTH, map_height, map_width]
                        .iter()
                        .all(|d| d % s == 0),
                    "metadata eepnet.stride = {s} does not divide the {CROP_HEIGHT} x {CROP_WIDTH} \
                     crop and the {map_height} x {map_width} map"
                );
                s
            }
        };
        let dim = match get("eepnet.dim") {
            None => None,
            Some(v) => {
                let d = whole("eepnet.dim", v)?;
                ensure!(
                    (1..=MAX_DIM as u64).contains(&d),
                    "metadata eepnet.dim = {d}: expected 1 to {MAX_DIM}"
                );
                Some(d as usize)
            }
        };
        if let Some(f) = get("eepnet.format") {
            ensure!(
                f == "eepnet-model-1",
                "metadata eepnet.format = {f:?}: this build reads eepnet-model-1"
            );
        }
        if let Some(v) = get("eepnet.steps") {
            whole("eepnet.steps", v)?;
        }
        let config = match get("eepnet.config") {
            None => "unknown".to_string(),
            Some(c) => {
                ensure!(
                    !c.is_empty() && c.chars().count() <= 64 && !c.chars().any(char::is_control),
                    "metadata eepnet.config: expected 1 to 64 printable characters"
                );
                c.to_string()
            }
        };
        Ok(Self {
            stride,
            dim,
            config,
        })
    }
}

impl Network {
    /// Loads and optimises `path` for a `map_height x map_width` reflectance map. Errors name the
    /// file: not ONNX, wrong input or output shapes, missing matching weights.
    pub fn load(path: &Path, map_height: usize, map_width: usize) -> Result<Self> {
        let proto = tract_onnx::onnx()
            .proto_model_for_path(path)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("{}: not a readable ONNX file", path.display()))?;
        Self::from_proto_tails_first(&proto, path, map_height, map_width)
    }

    /// One of the models built into the binary (`$EEPNET_MODEL` does not apply here).
    pub fn load_built_in(which: BuiltInModel, map_height: usize, map_width: usize) -> Result<Self> {
        let proto = tract_onnx::onnx()
            .proto_model_for_read(&mut std::io::Cursor::new(which.bytes()))
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| {
                format!(
                    "the built-in model {}: not a readable ONNX file",
                    which.file()
                )
            })?;
        Self::from_proto(
            &proto,
            Path::new(&which.name()),
            map_height,
            map_width,
            true,
        )
    }

    /// [`Network::from_proto`] with the L2 tails beside tract, else (any error on that road) the
    /// plan as the file has it, whose error is the one reported.
    fn from_proto_tails_first(
        proto: &tract_onnx::pb::ModelProto,
        path: &Path,
        map_height: usize,
        map_width: usize,
    ) -> Result<Self> {
        Self::from_proto(proto, path, map_height, map_width, true)
            .or_else(|_| Self::from_proto(proto, path, map_height, map_width, false))
    }

    /// [`Network::load`] from the parsed file; `path` names it in errors. With `split_tails` the
    /// outputs' L2 normalisation runs beside tract ([`l2_tail`]).
    fn from_proto(
        proto: &tract_onnx::pb::ModelProto,
        path: &Path,
        map_height: usize,
        map_width: usize,
        split_tails: bool,
    ) -> Result<Self> {
        let ctx = || format!("model {}", path.display());
        let onnx = tract_onnx::onnx();
        let weights = matching_weights(proto).with_context(ctx)?;
        let view = float_initializer(proto, VIEW_INITIALIZER).with_context(ctx)?;
        let props: Vec<(&str, &str)> = proto
            .metadata_props
            .iter()
            .map(|p| (p.key.as_str(), p.value.as_str()))
            .collect();
        let meta = ModelMetadata::parse(&props, map_height, map_width).with_context(ctx)?;
        let (stride, config) = (meta.stride, meta.config.clone());
        let model = onnx
            .model_for_proto_model(proto)
            .map_err(|e| anyhow::anyhow!("{e:?}"))
            .with_context(ctx)?;
        ensure!(
            model.inputs.len() == 2 && model.outputs.len() == 2,
            "{}: expected 2 inputs (camera, reflectance) and 2 outputs, found {} and {}",
            path.display(),
            model.inputs.len(),
            model.outputs.len()
        );
        let (model, tails) = if split_tails {
            move_tails_out(model, proto).with_context(ctx)?
        } else {
            (model, [None, None])
        };
        let model = model
            .with_input_fact(0, f32::fact([1, 1, CROP_HEIGHT, CROP_WIDTH]).into())
            .and_then(|m| m.with_input_fact(1, f32::fact([1, 1, map_height, map_width]).into()))
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| anyhow::anyhow!("{e:?}"))
            .with_context(|| {
                format!(
                    "{}: cannot run with inputs 1x1x{CROP_HEIGHT}x{CROP_WIDTH} and 1x1x{map_height}x{map_width}",
                    path.display()
                )
            })?;
        let mut net = Self {
            plan: model,
            tails,
            camera_ablated: false,
            weights,
            view,
            dim: 0,
            stride,
            config,
            map_shape: (map_height, map_width),
            path: path.to_path_buf(),
            executor: Executor::SingleThread,
            threads: 1,
        };
        let probe = net.run_raw(
            &vec![0.0; CROP_HEIGHT * CROP_WIDTH],
            &vec![0.0; map_height * map_width],
            DescriptorLayout::ChannelMajor,
        )?;
        net.dim = probe.0;
        if let Some(d) = meta.dim {
            ensure!(
                d == net.dim,
                "{}: metadata eepnet.dim = {d}, the outputs are {}-d",
                path.display(),
                net.dim
            );
        }
        let want = [
            (CROP_HEIGHT / stride, CROP_WIDTH / stride),
            (map_height / stride, map_width / stride),
        ];
        if [probe.1.camera_shape, probe.1.reflectance_shape] != want {
            bail!(
                "{}: outputs are {:?} and {:?}, expected {:?} and {:?} at stride {stride}",
                path.display(),
                probe.1.camera_shape,
                probe.1.reflectance_shape,
                want[0],
                want[1]
            );
        }
        ensure!(
            net.weights.len() == weights_len(net.dim),
            "{}: {WEIGHTS_INITIALIZER} has {} values, a {}-d matching layer needs {}",
            path.display(),
            net.weights.len(),
            net.dim,
            weights_len(net.dim)
        );
        if let Some(v) = &net.view {
            ensure!(
                v.len() == ViewHead::weights_len(net.dim),
                "{}: {VIEW_INITIALIZER} has {} values, a {}-d view head needs {}",
                path.display(),
                v.len(),
                net.dim,
                ViewHead::weights_len(net.dim)
            );
        }
        Ok(net)
    }

    /// With `ablated`, every camera descriptor this network returns is zero: the ablation of
    /// `--features model-no-camera` (what guided matching does with geometry alone).
    pub fn with_camera_ablated(mut self, ablated: bool) -> Self {
        self.camera_ablated = ablated;
        self
    }

    /// Runs each frame on `threads` threads (a pool of its own; 0 or 1: the calling thread).
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self.executor = if self.threads > 1 {
            Executor::multithread_with_name(self.threads, "eepnet-cnn")
        } else {
            Executor::SingleThread
        };
        self
    }

    /// Threads one frame runs on.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Descriptor width `C`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The matching layer's weights, core layout.
    pub fn matching_weights(&self) -> &[f32] {
        &self.weights
    }

    /// The view head's `C + 1` weights: the file's [`VIEW_INITIALIZER`], or else the matching
    /// layer's reflectance matchability (`w_zr`, `b_zr`: "has a partner", which implies "in
    /// view"). The second field says which.
    pub fn view_weights(&self) -> (&[f32], bool) {
        match &self.view {
            Some(v) => (v, true),
            None => {
                let c = self.dim;
                (&self.weights[c * c + c..][..c + 1], false)
            }
        }
    }

    /// The file this came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs the CNN on the core's camera crop (`160 x 512`) and reflectance map.
    pub fn run(&self, camera: &[f32], reflectance: &[f32]) -> Result<DenseMaps> {
        Ok(self
            .run_raw(camera, reflectance, DescriptorLayout::ChannelMajor)?
            .1)
    }

    /// [`Network::run`] with the maps pixel-major (each cell's descriptor contiguous), what the
    /// core samples fastest: the heads' L2 tail and the transposition are one pass
    /// ([`l2_tail::to_pixel_major`]), the values the same bits as [`Network::run`]'s.
    pub fn run_pixel_major(&self, camera: &[f32], reflectance: &[f32]) -> Result<DenseMaps> {
        Ok(self
            .run_raw(camera, reflectance, DescriptorLayout::PixelMajor)?
            .1)
    }

    /// Times every node of the plan over `repeats` runs (after one warm-up) on these inputs:
    /// `(node name, op name, median ms)`, in plan order. For `eepnet features --profile`.
    pub fn profile(
        &self,
        camera: &[f32],
        reflectance: &[f32],
        repeats: usize,
    ) -> Result<Vec<(String, String, f64)>> {
        let (mh, mw) = self.map_shape;
        let mut state = tract_onnx::tract_core::plan::SimpleState::new(&self.plan)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let mut times: Vec<Vec<f64>> = Vec::new();
        let mut names: Vec<(String, String)> = Vec::new();
        for r in 0..=repeats.max(1) {
            let cam = Tensor::from_shape(&[1, 1, CROP_HEIGHT, CROP_WIDTH], camera)?;
            let refl = Tensor::from_shape(&[1, 1, mh, mw], reflectance)?;
            let mut k = 0;
            let eval = timed_eval(|ctx, st, node, input| {
                let t = Instant::now();
                let out = tract_onnx::tract_core::plan::eval(ctx, st, node, input);
                let ms = t.elapsed().as_secs_f64() * 1e3;
                if r > 0 {
                    if times.len() <= k {
                        times.push(Vec::new());
                        names.push((node.name.clone(), node.op().name().to_string()));
                    }
                    times[k].push(ms);
                }
                k += 1;
                out
            });
            multithread_tract_scope(self.executor.clone(), || {
                state.run_plan_with_eval(tvec!(cam.into(), refl.into()), eval)
            })
            .map_err(|e| anyhow::anyhow!("{}: inference failed: {e:?}", self.path.display()))?;
        }
        Ok(names
            .into_iter()
            .zip(times)
            .map(|((n, o), mut t)| {
                t.sort_by(f64::total_cmp);
                (n, o, t[t.len() / 2])
            })
            .collect())
    }

    fn run_raw(
        &self,
        camera: &[f32],
        reflectance: &[f32],
        layout: DescriptorLayout,
    ) -> Result<(usize, DenseMaps)> {
        let (mh, mw) = self.map_shape;
        let cam = Tensor::from_shape(&[1, 1, CROP_HEIGHT, CROP_WIDTH], camera)
            .map_err(|e| anyhow::anyhow!("camera input: {e}"))?;
        let refl = Tensor::from_shape(&[1, 1, mh, mw], reflectance)
            .map_err(|e| anyhow::anyhow!("reflectance input: {e}"))?;
        let out = multithread_tract_scope(self.executor.clone(), || {
            self.plan.run(tvec!(cam.into(), refl.into()))
        })
        .map_err(|e| anyhow::anyhow!("{}: inference failed: {e:?}", self.path.display()))?;
        let shape = |t: &TValue| -> Result<(usize, usize, usize)> {
            let s = t.shape();
            ensure!(
                s.len() == 4 && s[0] == 1,
                "{}: output shape {s:?}, expected 1 x C x H x W",
                self.path.display()
            );
            Ok((s[1], s[2], s[3]))
        };
        let (cc, ch, cw) = shape(&out[0])?;
        let (rc, rh, rw) = shape(&out[1])?;
        ensure!(
            cc == rc,
            "{}: descriptor widths differ ({cc} and {rc})",
            self.path.display()
        );
        let data = |t: &TValue, tail: Option<f32>| -> Result<Vec<f32>> {
            let a = t
                .to_plain_array_view::<f32>()
                .map_err(|e| anyhow::anyhow!("{}: output is not f32: {e}", self.path.display()))?;
            match (layout, a.as_slice()) {
                (DescriptorLayout::PixelMajor, Some(src)) => {
                    let mut v = Vec::new();
                    l2_tail::to_pixel_major(src, cc, tail, &mut v);
                    Ok(v)
                }
                (_, contiguous) => {
                    // One copy; element by element only for a strided view (about 2 ms a
                    // frame for the shipped model's maps when it was the only way).
                    let mut v: Vec<f32> = match contiguous {
                        Some(src) => src.to_vec(),
                        None => a.iter().copied().collect(),
                    };
                    if let Some(eps) = tail {
                        l2_tail::normalise(&mut v, cc, eps);
                    }
                    if layout == DescriptorLayout::PixelMajor {
                        let src = std::mem::take(&mut v);
                        l2_tail::to_pixel_major(&src, cc, None, &mut v);
                    }
                    Ok(v)
                }
            }
        };
        Ok((
            cc,
            DenseMaps {
                layout,
                camera: if self.camera_ablated {
                    vec![0.0; out[0].len()]
                } else {
                    data(&out[0], self.tails[0])?
                },
                reflectance: data(&out[1], self.tails[1])?,
                camera_shape: (ch, cw),
                reflectance_shape: (rh, rw),
            },
        ))
    }
}

/// `model` with each graph output that is an L2-normalisation tail ([`l2_tail::find`]) replaced
/// by the tensor it normalises, and the tails' `eps` by output.
fn move_tails_out(
    model: InferenceModel,
    proto: &ModelProto,
) -> Result<(InferenceModel, [Option<f32>; 2])> {
    let graph = proto.graph.as_ref().context("no graph")?;
    let tails: Vec<Option<l2_tail::L2Tail>> = graph
        .output
        .iter()
        .map(|o| l2_tail::find(graph, &o.name))
        .collect();
    if tails.len() != 2 || tails.iter().all(Option::is_none) {
        return Ok((model, [None, None]));
    }
    let names: Vec<&str> = graph
        .output
        .iter()
        .zip(&tails)
        .map(|(o, t)| t.as_ref().map_or(o.name.as_str(), |t| t.input.as_str()))
        .collect();
    let model = model
        .with_outputs_by_name(names)
        .map_err(|e| anyhow::anyhow!("{e:?}"))
        .context("moving the L2 normalisation out of the plan")?;
    Ok((model, [0, 1].map(|i| tails[i].as_ref().map(|t| t.eps))))
}

/// `f`, typed as the evaluation hook `SimpleState::run_plan_with_eval` takes (a closure's
/// lifetimes are not inferred that general on their own).
fn timed_eval<F>(f: F) -> F
where
    F: for<'a, 'b, 'c> FnMut(
        &'a EvalContext<'a>,
        Option<&'b mut (dyn OpState + 'static)>,
        &'c TypedNode,
        TVec<TValue>,
    ) -> TractResult<TVec<TValue>>,
{
    f
}

/// A [`Network`] as the core's [`FeatureNetwork`]: the CNN on the frame's front-end outputs,
/// its matching weights, and no window stage (the host's `run::register` adds the view head
/// and the oracle on top of this for `register` and `eval`).
#[derive(Debug)]
pub struct CnnFeatures<'n> {
    net: &'n Network,
    /// The last run's maps, pixel-major ([`Network::run_pixel_major`]).
    maps: Option<DenseMaps>,
    /// Whether the output carries the view head's window source ([`CnnFeatures::with_view_head`]).
    view_head: bool,
    /// Why the last run failed, for the caller's message (the core's error only says
    /// `RegisterError::Network`).
    pub last_error: Option<String>,
}

impl<'n> CnnFeatures<'n> {
    /// The core's view of `net`.
    pub fn new(net: &'n Network) -> Self {
        Self {
            net,
            maps: None,
            view_head: false,
            last_error: None,
        }
    }

    /// The same, with the network's view head as the window stage's source
    /// ([`Network::view_weights`]): what `--window model` runs.
    pub fn with_view_head(mut self) -> Self {
        self.view_head = true;
        self
    }
}

impl FeatureNetwork for CnnFeatures<'_> {
    fn run<'s>(
        &'s mut self,
        inputs: &NetworkInputs<'_>,
    ) -> std::result::Result<NetworkOutput<'s>, RegisterError> {
        let maps = self
            .net
            .run_pixel_major(inputs.camera_crop, inputs.reflectance_map)
            .map_err(|e| {
                self.last_error = Some(format!("{e:#}"));
                RegisterError::Network
            })?;
        let maps = self.maps.insert(maps);
        let (cfg, s, c) = (inputs.config, self.net.stride, self.net.dim());
        let features = DenseFeatures {
            reflectance: DenseDescriptors::pixel_major(
                &maps.reflectance,
                c,
                cfg.projection.height / s,
                cfg.projection.width / s,
                s,
            )?,
            camera: DenseDescriptors::pixel_major(
                &maps.camera,
                c,
                cfg.crop.height / s,
                cfg.crop.width / s,
                s,
            )?,
        };
        let window = match self.view_head {
            true => Some(WindowSource::Head {
                reflectance: features.reflectance,
                head: ViewHead::new(c, self.net.view_weights().0)?,
            }),
            false => None,
        };
        Ok(NetworkOutput {
            features,
            weights: self.net.matching_weights(),
            window,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use eepnet_core::rng::SplitMix64;

    #[test]
    fn both_built_in_models_load_and_calibrate_has_its_own() {
        let reg = Network::load_built_in(BuiltInModel::Registration, 64, 1024).unwrap();
        let cal = Network::load_built_in(BuiltInModel::Calibration, 64, 1024).unwrap();
        assert_eq!((reg.dim(), cal.dim()), (64, 64));
        // The files' own metadata, not the names given to them.
        assert_eq!(reg.config, "micro-sep-h32");
        assert_eq!(cal.config, "micro-cpu");
    }

    #[test]
    fn the_tails_beside_tract_give_tracts_descriptors() {
        let proto = tract_onnx::onnx()
            .proto_model_for_read(&mut std::io::Cursor::new(SHIPPED_MODEL))
            .unwrap();
        let graph = proto.graph.as_ref().unwrap();
        // The shipped model's two heads end in the tail.
        for o in &graph.output {
            assert!(l2_tail::find(graph, &o.name).is_some(), "{}", o.name);
        }
        let name = BuiltInModel::Registration.name();
        let path = Path::new(&name);
        let split = Network::from_proto(&proto, path, 64, 1024, true).unwrap();
        let whole = Network::from_proto(&proto, path, 64, 1024, false).unwrap();
        assert!(split.tails.iter().all(Option::is_some));
        assert!(whole.tails.iter().all(Option::is_none));
        let mut rng = SplitMix64::new(5);
        let cam: Vec<f32> = (0..CROP_HEIGHT * CROP_WIDTH)
            .map(|_| rng.uniform(0.0, 1.0) as f32)
            .collect();
        let refl: Vec<f32> = (0..64 * 1024)
            .map(|_| rng.uniform(0.0, 1.0) as f32)
            .collect();
        let (a, b) = (
            split.run(&cam, &refl).unwrap(),
            whole.run(&cam, &refl).unwrap(),
        );
        assert_eq!(
            (a.camera_shape, a.reflectance_shape),
            (b.camera_shape, b.reflectance_shape)
        );
        for (x, y) in [(&a.camera, &b.camera), (&a.reflectance, &b.reflectance)] {
            assert_eq!(x.len(), y.len());
            let worst = x
                .iter()
                .zip(y)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "largest difference {worst}");
        }
        // Pixel-major is the same map transposed, to the bit, with the tail beside tract or not.
        for (net, cm) in [(&split, &a), (&whole, &b)] {
            let pm = net.run_pixel_major(&cam, &refl).unwrap();
            assert_eq!(pm.layout, DescriptorLayout::PixelMajor);
            let c = net.dim();
            for (x, y) in [(&cm.camera, &pm.camera), (&cm.reflectance, &pm.reflectance)] {
                let plane = x.len() / c;
                assert_eq!(x.len(), y.len());
                let same = (0..plane)
                    .all(|p| (0..c).all(|k| x[k * plane + p].to_bits() == y[p * c + k].to_bits()));
                assert!(
                    same,
                    "the pixel-major map is not the channel-major one transposed"
                );
            }
        }
    }
}
