//! The scenario suite: a recorded frame as it is, and frames built from a recording that drive
//! the stages of the image's pipeline ([`CONFIG`]: geometry first) to their bounds or feed them
//! garbage.
//!
//! | scenario | what it is | what it drives |
//! |---|---|---|
//! | `recorded` | the recording as it is (real frame, oracle features, its true azimuth window) | the normal path: every stage, guided matching (each azimuth hypothesis when the azimuth is weak) |
//! | `worst` | built by [`super::guided`]: three level-camera directions 120 deg apart each see a patch of LiDAR edges land on one block of 3000 camera edge pixels, so the azimuth search has no clear winner; every LiDAR edge pixel's predicted pixel under the prior pose inside that block | guided matching for each of the three azimuth hypotheses, every row of every run at its share of the pair budget (`PriorConfig::corridor_pairs`: every fifth of the 3000 rows matched, `PriorConfig::corridor_rows` = 640, 54 candidates each, 27 in a runner-up's run), each followed by RANSAC: the matching stage's worst case (the candidates are the nearest two rows of each corridor, so the random partners lie along one row and RANSAC finds a consensus early: its cap is reached in `worst-corridor` and `worst-prior`) |
//! | `worst-corridor` | the same with one direction: a confident azimuth | every corridor at its share of the budget, RANSAC at its cap, one hypothesis: the worst case while the azimuth is sure |
//! | `worst-prior` | random reflectance only where a level camera sees, a noise image | every LiDAR edge pixel in view, so the prior pose is solved on 3000 pairs |
//! | `no-prior` | the recording's geometry with random reflectance per point and a random-noise image (both edge sets full, `N_r = N_c = 3000`); features built so that every reflectance edge pixel has one exact camera partner (the most mutual matches the layer can give); partners paired at random, so no pose explains them (RANSAC runs to its iteration cap without consensus); every point of the posed sweep placed inside the camera view at 3 to 60 m; the front end's sweep shrunk by 1/64 (the map, its edges and the laser ids unchanged: exact in binary floating point), so every LiDAR edge point is nearer than the azimuth search's 3 m and no prior is found | the front end at its worst (both edge sets full), the azimuth search finding nothing in reach, and the frame's end with `RegisterError::NoPrior`: the image runs no dense matching (`PriorConfig::dense_when_weak` off), so a frame without a prior costs no matching |
//! | `no-prior-window` | `no-prior` with the frame's true azimuth window in its inputs | the window stage (1000 LiDAR edge pixels inside 256 columns), then no prior |
//! | `empty` | no points, a black image, zero features | the early exits |
//! | `nan` | every point and every feature NaN, the recorded image | rejection of non-finite data |
//!
//! Scenario inputs are built here, before the frame, in the harness (std); the frame itself
//! then runs as any other.

#[allow(unused_imports)]
use std::prelude::rust_2021::*;
#[allow(unused_imports)]
use std::{format, vec};

use eepnet_core::frontend::{
    centred_on, circular_mean_column, AzimuthWindow, CameraCrop, EdgePixel,
};
use eepnet_core::geometry::MIN_DEPTH_M;
use eepnet_core::pipeline::{Registrar, WindowSource, Workspace};
use eepnet_core::rng::SplitMix64;

use super::fill::{
    camera_of, fill_camera_codes, fill_noise, fill_partner_codes, run_to_matching, sweep_of,
};
use super::guided;
use super::recording::{load, RecordMeta};
use crate::frame::FrameInputs;
use crate::{InputStorage, Storage, CONFIG};

/// One scenario of the suite (the module doc says what each drives).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// The recording as it is.
    Recorded,
    /// Weak azimuth: every corridor full, guided matching for each hypothesis, RANSAC at its
    /// cap each time.
    Worst,
    /// Confident azimuth: every corridor full, RANSAC at its cap, one hypothesis.
    WorstCorridor,
    /// Every LiDAR edge pixel in the camera's view: the prior pose on 3000 pairs.
    WorstPrior,
    /// No prior (every LiDAR edge point nearer than 3 m): the frame ends after the azimuth
    /// search.
    NoPrior,
    /// [`Scenario::NoPrior`] with a known window: the window stage, then no prior.
    NoPriorWindow,
    /// No points, a black image.
    Empty,
    /// NaN points and features.
    Nan,
}

impl Scenario {
    /// Every scenario.
    pub const ALL: [Scenario; 8] = [
        Scenario::Recorded,
        Scenario::Worst,
        Scenario::WorstCorridor,
        Scenario::WorstPrior,
        Scenario::NoPrior,
        Scenario::NoPriorWindow,
        Scenario::Empty,
        Scenario::Nan,
    ];

    /// Its command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Recorded => "recorded",
            Scenario::Worst => "worst",
            Scenario::WorstCorridor => "worst-corridor",
            Scenario::WorstPrior => "worst-prior",
            Scenario::NoPrior => "no-prior",
            Scenario::NoPriorWindow => "no-prior-window",
            Scenario::Empty => "empty",
            Scenario::Nan => "nan",
        }
    }

    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.name() == s)
    }
}

/// Fills `inputs` (and uses `storage` as scratch for the worst case's front end) for scenario
/// `s` from recording `bytes`; returns the frame's scalars.
pub fn prepare(
    s: Scenario,
    bytes: &[u8],
    inputs: &mut InputStorage,
    storage: &mut Storage,
) -> Result<RecordMeta, String> {
    let mut meta = load(bytes, inputs)?;
    // The recording's window goes with its frame only; a built scenario brings its own.
    if s != Scenario::Recorded {
        meta.window = None;
    }
    match s {
        Scenario::Recorded => {}
        Scenario::Empty => {
            meta.n_points = 0;
            inputs.rgb.fill(0);
            inputs.feat_r.fill(0.0);
            inputs.feat_c.fill(0.0);
        }
        Scenario::Nan => {
            let n = meta.n_points;
            inputs.sweep[..n].fill([f32::NAN; 4]);
            inputs.posed[..n].fill([f32::NAN; 4]);
            inputs.feat_r.fill(f32::NAN);
            inputs.feat_c.fill(f32::NAN);
        }
        Scenario::Worst => guided::corridors(&meta, inputs, storage, true)?,
        Scenario::WorstCorridor => guided::corridors(&meta, inputs, storage, false)?,
        Scenario::WorstPrior => guided::all_in_view(&meta, inputs, storage)?,
        Scenario::NoPrior => {
            worst(&meta, inputs, storage, false)?;
        }
        Scenario::NoPriorWindow => meta.window = worst(&meta, inputs, storage, true)?,
    }
    Ok(meta)
}

/// The `no-prior` scenario's inputs (module doc); with `windowed`, those of `no-prior-window`,
/// whose window it returns.
fn worst(
    meta: &RecordMeta,
    inputs: &mut InputStorage,
    storage: &mut Storage,
    windowed: bool,
) -> Result<Option<AzimuthWindow>, String> {
    let name = if windowed {
        "no-prior-window"
    } else {
        "no-prior"
    };
    let mut rng = SplitMix64::new(0x00F1_4D5E);
    fill_noise(meta, inputs, &mut rng);
    // The front end once, to know the edge pixels the features must address.
    let registrar = Registrar::new(CONFIG).map_err(|e| e.to_string())?;
    let mut ws = storage.workspace(&CONFIG).map_err(|e| e.to_string())?;
    let probe_inputs = meta.inputs(inputs);
    // The same core stages the measured frame runs: callgrind collects only inside
    // `process_frame`, so these runs do not count.
    let front = registrar
        .front_end(&mut ws, &sweep_of(&probe_inputs), &camera_of(&probe_inputs))
        .map_err(|e| format!("{name}: front end failed: {e}"))?;
    // The window, from the recorded geometry (the posed sweep is still the recording's), and
    // the LiDAR edge pixels the window stage selects again inside it.
    let window = if windowed {
        let w = true_window(
            ws.reflectance_edges(),
            ws.index_map(),
            probe_inputs.posed,
            meta,
            &front.crop,
        )
        .ok_or("no-prior-window: no reflectance edge pixel in the camera's view")?;
        select_in_window(&registrar, &mut ws, &probe_inputs, w)?;
        Some(w)
    } else {
        None
    };
    let (er, ec) = (ws.reflectance_edges(), ws.camera_edges());
    if er.is_empty() || ec.is_empty() {
        return Err(format!("{name}: no edge pixels"));
    }
    fill_camera_codes(&mut inputs.feat_c);
    fill_partner_codes(er, ec, &mut inputs.feat_r);
    place_in_view(meta, &mut inputs.posed[..meta.n_points], &mut rng);
    // Out of the azimuth search's reach: every point nearer than its 3 m (the map is the same).
    shrink(&mut inputs.sweep[..meta.n_points]);
    Ok(window)
}

/// Scales every point by 1/64, exactly (a power of two): azimuth, elevation, the order of the
/// ranges and so the map, the index map and the laser ids stay as they were, and the farthest
/// point of a KITTI sweep (about 120 m) comes nearer than 2 m.
fn shrink(points: &mut [[f32; 4]]) {
    for p in points {
        for x in &mut p[..3] {
            *x *= 1.0 / 64.0;
        }
    }
}

/// Runs the core's one sequence up to the window stage with the known window `w`, so that
/// the workspace holds the LiDAR edge pixels that stage selects inside it: features of the
/// right shape with no weights, so that the frame stops at the matching layer's weight check,
/// right after the window stage.
fn select_in_window(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    inputs: &FrameInputs<'_>,
    w: AzimuthWindow,
) -> Result<(), String> {
    run_to_matching(registrar, ws, inputs, Some(WindowSource::Known(w)))?;
    let stage = ws
        .window()
        .ok_or("no-prior-window: the window stage did not run")?;
    if !stage.used {
        return Err("no-prior-window: the window stage did not use the known window".into());
    }
    Ok(())
}

/// Every posed point inside the camera view (under the true pose), 3 to 60 m deep.
fn place_in_view(meta: &RecordMeta, posed: &mut [[f32; 4]], rng: &mut SplitMix64) {
    let inv = meta.gt.inverse().to_row_major_4x4();
    let k = meta.intrinsics;
    for p in posed.iter_mut() {
        let u = rng.uniform(0.0, meta.width as f64);
        let vv = rng.uniform(0.0, meta.height as f64);
        let z = rng.uniform(3.0, 60.0);
        let cam = [(u - k.cx) * z / k.fx, (vv - k.cy) * z / k.fy, z];
        for r in 0..3 {
            let m = &inv[4 * r..4 * r + 4];
            p[r] = (m[0] * cam[0] + m[1] * cam[1] + m[2] * cam[2] + m[3]) as f32;
        }
    }
}

/// The frame's true window as the host computes it (`eepnet_host::run::register::oracle_window`):
/// `CONFIG.window.width` columns centred on the circular mean column of the reflectance edge
/// pixels `edges` whose points (through `index`, the index map, into `posed`, metres) project
/// into `crop` under the ground truth `meta.gt`; `None` when none does.
fn true_window(
    edges: &[EdgePixel],
    index: &[u32],
    posed: &[[f32; 4]],
    meta: &RecordMeta,
    crop: &CameraCrop,
) -> Option<AzimuthWindow> {
    let w = CONFIG.projection.width;
    let m = meta.gt.to_row_major_4x4();
    let k = meta.intrinsics;
    let in_view = |e: &&EdgePixel| {
        let point = index
            .get(usize::from(e.v) * w + usize::from(e.u))
            .and_then(|&i| posed.get(i as usize));
        let Some(p) = point else {
            return false;
        };
        let x = [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])];
        let c: [f64; 3] = std::array::from_fn(|r| {
            m[4 * r] * x[0] + m[4 * r + 1] * x[1] + m[4 * r + 2] * x[2] + m[4 * r + 3]
        });
        if c[2] <= MIN_DEPTH_M {
            return false;
        }
        let [u, v] = crop.from_full([k.fx * c[0] / c[2] + k.cx, k.fy * c[1] / c[2] + k.cy]);
        (-0.5..crop.width as f64 - 0.5).contains(&u)
            && (-0.5..crop.height as f64 - 0.5).contains(&v)
    };
    let seen = edges.iter().filter(in_view).map(|e| usize::from(e.u));
    let centre = circular_mean_column(seen, w)?;
    centred_on(centre, CONFIG.window.width, w).ok()
}
