//! One frame on static buffers, through the core's stage sequence.
//!
//! ```text
//! Registrar::stage_front_end        laser ids, projection, wavelet, both edge sets, camera crop
//! Registrar::stage_features         the accelerator's features (inputs here), checked
//! Registrar::stage_window           when the inputs carry a window: LiDAR edges again inside it
//! Registrar::stage_azimuth          camera edge field, search for the level camera's azimuth
//! Registrar::stage_prior            EPnP + LM on the pairs the azimuth predicts -> T0 (once per
//!                                   azimuth hypothesis when the azimuth is weak)
//! Registrar::stage_matching         descriptor sampling, matching in corridors around T0's
//!                                   predictions (once per hypothesis); dense alone when there
//!                                   is no prior
//! Registrar::stage_correspondences  matches -> 3D-2D through the index map (once per matching)
//! Registrar::stage_pose             EPnP + LO-RANSAC + LM (once per matching)
//! Registrar::stage_select           the matching pose or T0, by the edge score
//! ```
//!
//! [`process_frame`] hands the frame to the core's one entry, [`Registrar::register_with`], with
//! the accelerator's features behind the core's `FeatureNetwork` trait (checked every frame,
//! with the window when [`FrameInputs::window`] is `Some`); the core calls the caller's
//! [`StageProbe`] around each stage. A frame without a window does not enter
//! [`Stage::Window`]. Each stage's
//! body is an `#[inline(never)]` core method with a fixed name ([`stage_function`]), so an
//! instruction counter attributes cost to it: the harness runs the frame under
//! `valgrind --tool=callgrind`, collecting only inside [`process_frame`] (so that the front end a
//! scenario runs while preparing its inputs does not count), and reads each stage's inclusive
//! count. Nothing here allocates, reads a clock or panics on data: every failure is a
//! [`RegisterError`].

use eepnet_core::frontend::{AzimuthWindow, DenseDescriptors};
use eepnet_core::pipeline::{
    CameraFrame, DenseFeatures, FeatureNetwork, Frame, NetworkInputs, NetworkOutput, RegisterError,
    Registrar, Registration, Stage, StageProbe, Sweep, WindowSource, Workspace,
};
use eepnet_core::{Correspondence, Intrinsics};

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
    /// Reflectance-branch dense features, `H x W x C` (pixel-major) at stride 1.
    pub feat_r: &'a [f32],
    /// Camera-branch dense features, `160 x 512 x C` (pixel-major) at stride 1.
    pub feat_c: &'a [f32],
    /// Matching-layer weights (`eepnet_core::matching::weights_len(C)`).
    pub weights: &'a [f32],
    /// The azimuth window of the map the camera sees, columns of the `W`-column map, when the
    /// caller knows one (the previous frame's, or the view head's from the accelerator): the
    /// frame then runs [`Stage::Window`] with it (confidence 1), which selects the LiDAR edge
    /// pixels again inside it. `None`: no window stage, the edge pixels of the whole map.
    pub window: Option<AzimuthWindow>,
}

/// The stages the image runs, in the core's order ([`Stage::ALL`]: front end, features, window,
/// azimuth, prior, matching, correspondences, pose, select). Per-stage measurements are arrays in
/// this order; a stage the frame did not enter (the window without a window in the inputs; the
/// prior and select when the azimuth search found no direction) leaves its entry at zero.
pub const STAGES: [Stage; Stage::COUNT] = Stage::ALL;

/// Position of `stage` in [`STAGES`].
pub const fn slot(stage: Stage) -> usize {
    stage.index()
}

// Every stage sits where `slot` says.
const _: () = {
    let mut i = 0;
    while i < STAGES.len() {
        assert!(slot(STAGES[i]) == i);
        i += 1;
    }
};

/// The symbol of `stage`'s body in the core (what callgrind shows, after the module path): the
/// `#[inline(never)]` `Registrar` method the core's sequence runs it in.
pub const fn stage_function(stage: Stage) -> &'static str {
    match stage {
        Stage::FrontEnd => "Registrar::stage_front_end",
        Stage::Features => "Registrar::stage_features",
        Stage::Azimuth => "Registrar::stage_azimuth",
        Stage::Prior => "Registrar::stage_prior",
        Stage::Select => "Registrar::stage_select",
        Stage::Window => "Registrar::stage_window",
        Stage::Matching => "Registrar::stage_matching",
        Stage::Correspondences => "Registrar::stage_correspondences",
        Stage::Pose => "Registrar::stage_pose",
    }
}

/// What a frame did: how far it got and its result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameOutcome {
    /// Distinct stages that ran (a failing stage counts; the ones after it do not run).
    /// Features or weights that the checks refuse fail [`Stage::Features`], whose outputs they
    /// are; a window the check refuses fails it too (the window comes with the features).
    pub stages_run: usize,
    /// How many times the frame entered each stage ([`STAGES`] order): prior, matching,
    /// correspondences and pose once per azimuth hypothesis tested (up to three, when the
    /// azimuth search had no clear winner).
    pub entries: [u8; STAGES.len()],
    /// Reflectance and camera edge pixels (0 when the front end failed): the reflectance count
    /// is the window stage's selection inside the window when that stage ran and used it, the
    /// front end's over the whole map otherwise.
    pub edges: (usize, usize),
    /// Matches (0 when matching did not run or failed).
    pub matches: usize,
    /// Correspondences (0 when the stage did not run).
    pub correspondences: usize,
    /// The registration, or the typed error of the stage that failed.
    pub result: Result<Registration, RegisterError>,
}

/// The caller's probe, counting the entries into each stage.
struct Counted<'p, P> {
    probe: &'p mut P,
    entries: [u8; STAGES.len()],
}

impl<P: StageProbe> StageProbe for Counted<'_, P> {
    fn enter(&mut self, stage: Stage) {
        let n = &mut self.entries[slot(stage)];
        *n = n.saturating_add(1);
        self.probe.enter(stage);
    }
    fn exit(&mut self, stage: Stage) {
        self.probe.exit(stage);
    }
    fn on_correspondences(&mut self, correspondences: &mut [Correspondence]) {
        self.probe.on_correspondences(correspondences);
    }
}

/// The accelerator's features of a frame, as the image receives them: checked every frame
/// against the configuration (shape, weights, window), then handed to the core's
/// [`Stage::Features`].
struct RecordedFeatures<'a> {
    inputs: &'a FrameInputs<'a>,
}

impl FeatureNetwork for RecordedFeatures<'_> {
    fn run<'s>(&'s mut self, net: &NetworkInputs<'_>) -> Result<NetworkOutput<'s>, RegisterError> {
        let i = self.inputs;
        let cfg = net.config;
        let c = cfg.descriptor_dim;
        let (h, w) = (cfg.projection.height, cfg.projection.width);
        let features = DenseFeatures {
            reflectance: DenseDescriptors::pixel_major(i.feat_r, c, h, w, 1)?,
            camera: DenseDescriptors::pixel_major(i.feat_c, c, cfg.crop.height, cfg.crop.width, 1)?,
        };
        // The caller's window, checked every frame (start reduced to the map, a window of no
        // columns refused).
        let window = match i.window {
            Some(win) => Some(WindowSource::Known(AzimuthWindow::new(
                win.start,
                win.width,
                win.map_width,
            )?)),
            None => None,
        };
        Ok(NetworkOutput {
            features,
            weights: i.weights,
            window,
        })
    }
}

/// Runs one frame through the core's stages, which call `probe` around each.
#[inline(never)]
pub fn process_frame<P: StageProbe>(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    inputs: &FrameInputs<'_>,
    probe: &mut P,
) -> FrameOutcome {
    let frame = Frame {
        sweep: Sweep {
            points: inputs.sweep,
            rings: None,
        },
        posed: inputs.posed,
        camera: CameraFrame {
            rgb: inputs.rgb,
            width: inputs.width,
            height: inputs.height,
            intrinsics: inputs.intrinsics,
        },
    };
    let mut counted = Counted {
        probe,
        entries: [0; STAGES.len()],
    };
    let mut network = RecordedFeatures { inputs };
    let result = registrar.register_with(ws, &frame, &mut network, &mut counted);
    let front = ws
        .front_end()
        .map_or((0, 0), |f| (f.edges_r.selected, f.edges_c.selected));
    let window_edges = ws.window().and_then(|w| w.edges).map(|e| e.selected);
    FrameOutcome {
        stages_run: counted.entries.iter().filter(|&&n| n > 0).count(),
        entries: counted.entries,
        edges: (window_edges.unwrap_or(front.0), front.1),
        // What the stages that ran left (the front end cleared the counts of the last frame).
        matches: ws.matches().len(),
        correspondences: ws.correspondences().len(),
        result,
    }
}
