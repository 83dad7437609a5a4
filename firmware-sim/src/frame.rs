//! One frame, stage by stage, on static buffers.
//!
//! ```text
//! fw_stage_front_end       laser ids, projection, wavelet, both edge sets, camera crop
//! (the accelerator runs the CNN on the front end's outputs; its features are inputs here)
//! fw_stage_matching        descriptor sampling at the edge pixels, matching layer
//! fw_stage_correspondences matches -> 3D-2D through the index map
//! fw_stage_pose            EPnP + LO-RANSAC + LM
//! ```
//!
//! Each stage is an `#[inline(never)]` function with a fixed name, so an instruction counter
//! attributes cost to it (the harness runs the frame under `valgrind --tool=callgrind` and reads
//! each function's inclusive count). Nothing here allocates, reads a clock or panics on data:
//! every failure is a [`RegisterError`].

use eepnet_core::frontend::DenseDescriptors;
use eepnet_core::matching::MatchingLayer;
use eepnet_core::pipeline::{
    CameraFrame, FrontEnd, RegisterError, Registrar, Registration, Stage, StageProbe, Sweep,
    Workspace,
};
use eepnet_core::pose::ransac::RansacOutcome;
use eepnet_core::Intrinsics;

/// A frame's inputs, borrowed from the image's input buffers.
#[derive(Debug, Clone, Copy)]
pub struct FrameInputs<'a> {
    /// The sweep for the front end, `[x, y, z, reflectance]` (metres, 0..1).
    pub sweep: &'a [[f32; 4]],
    /// The same points as the pose should see them (same order and length as `sweep`).
    pub posed: &'a [[f32; 4]],
    /// RGB8 image, `width x height x 3` bytes.
    pub rgb: &'a [u8],
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Full-resolution intrinsics, pixels.
    pub intrinsics: Intrinsics,
    /// Reflectance-branch dense features, `C x H x W` at stride 1.
    pub feat_r: &'a [f32],
    /// Camera-branch dense features, `C x 160 x 512` at stride 1.
    pub feat_c: &'a [f32],
    /// Matching-layer weights (`eepnet_core::matching::weights_len(C)`).
    pub weights: &'a [f32],
}

/// The stages the image runs, in order: every [`Stage`] but [`Stage::Window`] (the image has
/// no view head). Per-stage measurements are arrays in this order.
pub const STAGES: [Stage; 4] = [
    Stage::FrontEnd,
    Stage::Matching,
    Stage::Correspondences,
    Stage::Pose,
];

/// Position of `stage` in [`STAGES`], `None` for one the image does not run.
pub const fn slot(stage: Stage) -> Option<usize> {
    match stage {
        Stage::FrontEnd => Some(0),
        Stage::Window => None,
        Stage::Matching => Some(1),
        Stage::Correspondences => Some(2),
        Stage::Pose => Some(3),
    }
}

/// The stage function's name for `stage` (what callgrind shows, after the module path).
pub const fn stage_function(stage: Stage) -> &'static str {
    match stage {
        Stage::FrontEnd => "fw_stage_front_end",
        Stage::Window => "Registrar::stage_window",
        Stage::Matching => "fw_stage_matching",
        Stage::Correspondences => "fw_stage_correspondences",
        Stage::Pose => "fw_stage_pose",
    }
}

/// Laser ids, projection, wavelet, both edge sets and the camera crop.
#[inline(never)]
pub fn fw_stage_front_end(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    inputs: &FrameInputs<'_>,
) -> Result<FrontEnd, RegisterError> {
    registrar.front_end(
        ws,
        &Sweep {
            points: inputs.sweep,
            rings: None,
        },
        &CameraFrame {
            rgb: inputs.rgb,
            width: inputs.width,
            height: inputs.height,
            intrinsics: inputs.intrinsics,
        },
    )
}

/// Descriptor sampling and the matching layer (weights checked here, every frame).
#[inline(never)]
pub fn fw_stage_matching(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    inputs: &FrameInputs<'_>,
) -> Result<usize, RegisterError> {
    let cfg = registrar.config();
    let c = cfg.descriptor_dim;
    let (h, w) = (cfg.projection.height, cfg.projection.width);
    let features = eepnet_core::pipeline::DenseFeatures {
        reflectance: DenseDescriptors::new(inputs.feat_r, c, h, w, 1)?,
        camera: DenseDescriptors::new(inputs.feat_c, c, cfg.crop.height, cfg.crop.width, 1)?,
    };
    let layer = MatchingLayer::new(c, inputs.weights)?.with_threshold(cfg.match_threshold)?;
    registrar.match_features(ws, &features, &layer)
}

/// Matches to 3D-2D correspondences through the index map into the posed sweep.
#[inline(never)]
pub fn fw_stage_correspondences(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    inputs: &FrameInputs<'_>,
    front: &FrontEnd,
) -> Result<usize, RegisterError> {
    registrar.correspondences(ws, inputs.posed, front)
}

/// EPnP + LO-RANSAC + LM on the correspondences.
#[inline(never)]
pub fn fw_stage_pose(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    intrinsics: &Intrinsics,
) -> Result<RansacOutcome, RegisterError> {
    registrar.estimate_pose(ws, intrinsics)
}

/// What a frame did: how far it got and its result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameOutcome {
    /// Stages that ran (a failing stage counts; the ones after it do not run).
    pub stages_run: usize,
    /// Reflectance and camera edge pixels (0 when the front end failed).
    pub edges: (usize, usize),
    /// Matches (0 when matching did not run or failed).
    pub matches: usize,
    /// Correspondences (0 when the stage did not run).
    pub correspondences: usize,
    /// The registration, or the typed error of the stage that failed.
    pub result: Result<Registration, RegisterError>,
}

/// Runs one frame through every stage, calling `probe` around each.
pub fn process_frame<P: StageProbe>(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    inputs: &FrameInputs<'_>,
    probe: &mut P,
) -> FrameOutcome {
    let mut out = FrameOutcome {
        stages_run: 0,
        edges: (0, 0),
        matches: 0,
        correspondences: 0,
        result: Err(RegisterError::InvalidConfig),
    };
    if inputs.posed.len() != inputs.sweep.len() {
        out.result = Err(RegisterError::InvalidConfig);
        return out;
    }
    out.result = run_stages(registrar, ws, inputs, probe, &mut out);
    out
}

fn run_stages<P: StageProbe>(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    inputs: &FrameInputs<'_>,
    probe: &mut P,
    out: &mut FrameOutcome,
) -> Result<Registration, RegisterError> {
    out.stages_run = 1;
    probe.enter(Stage::FrontEnd);
    let front = fw_stage_front_end(registrar, ws, inputs);
    probe.exit(Stage::FrontEnd);
    let front = front?;
    out.edges = (front.edges_r.selected, front.edges_c.selected);

    out.stages_run = 2;
    probe.enter(Stage::Matching);
    let matches = fw_stage_matching(registrar, ws, inputs);
    probe.exit(Stage::Matching);
    out.matches = matches?;

    out.stages_run = 3;
    probe.enter(Stage::Correspondences);
    let corr = fw_stage_correspondences(registrar, ws, inputs, &front);
    probe.exit(Stage::Correspondences);
    out.correspondences = corr?;

    out.stages_run = 4;
    probe.enter(Stage::Pose);
    let ransac = fw_stage_pose(registrar, ws, &inputs.intrinsics);
    probe.exit(Stage::Pose);
    let ransac = ransac?;
    Ok(Registration {
        pose: ransac.pose,
        matches: out.matches,
        correspondences: out.correspondences,
        ransac,
    })
}
