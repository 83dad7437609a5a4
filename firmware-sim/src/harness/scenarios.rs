//! The scenario suite: a recorded frame as it is, and frames built from a recording that drive
//! every stage to its bound or feed it garbage.
//!
//! | scenario | what it is | what it drives |
//! |---|---|---|
//! | `recorded` | the recording as it is (real or synthetic frame, oracle features) | the normal path |
//! | `worst` | the recording's geometry with random reflectance per point and a random-noise image (both edge sets full, `N_r = N_c = 3000`); features built so that every reflectance edge pixel has one exact camera partner (the most mutual matches the layer can give); partners paired at random, so no pose explains them (RANSAC runs to its iteration cap without consensus); every point of the posed sweep placed inside the camera view at 3 to 60 m, so no residual is skipped as behind the camera | every stage at its bound |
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
    centred_on, circular_mean_column, AzimuthWindow, CameraCrop, DenseDescriptors, EdgePixel,
};
use eepnet_core::geometry::MIN_DEPTH_M;
use eepnet_core::pipeline::{
    CameraFrame, DenseFeatures, Frame, KnownFeatures, NetworkOutput, Registrar, Sweep, WindowSource,
};
use eepnet_core::rng::SplitMix64;

use super::recording::{load, RecordMeta};
use crate::frame::FrameInputs;
use crate::{InputStorage, Storage, CONFIG};

/// One scenario of the suite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// The recording as it is.
    Recorded,
    /// Every stage at its bound (see the module doc).
    Worst,
    /// [`Scenario::Worst`] with a known window: every stage, the window stage included, at
    /// its bound (see the module doc).
    WorstWindow,
    /// No points, a black image.
    Empty,
    /// NaN points and features.
    Nan,
}

impl Scenario {
    /// Every scenario.
    pub const ALL: [Scenario; 5] = [
        Scenario::Recorded,
        Scenario::Worst,
        Scenario::WorstWindow,
        Scenario::Empty,
        Scenario::Nan,
    ];

    /// Its command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Recorded => "recorded",
            Scenario::Worst => "worst",
            Scenario::WorstWindow => "worst-window",
            Scenario::Empty => "empty",
            Scenario::Nan => "nan",
        }
    }

    /// Parses a command-line name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.name() == s)
    }
}

/// The position code of crop pixel `q`: `C / 2` (cos, sin) pairs over wavelengths log-spaced
/// from 3 to 800 px at golden-angle directions, unit length (the oracle's code).
fn code(q: [f64; 2], out: &mut [f32]) {
    let m = out.len() / 2;
    let norm = 1.0 / (m as f64).sqrt();
    for k in 0..m {
        let t = if m > 1 {
            k as f64 / (m - 1) as f64
        } else {
            0.0
        };
        let wavelength = 3.0 * (800.0f64 / 3.0).powf(t);
        let theta = k as f64 * 2.399_963_229_728_653;
        let w = std::f64::consts::TAU / wavelength;
        let (s, c) = (w * theta.cos() * q[0] + w * theta.sin() * q[1]).sin_cos();
        out[2 * k] = (c * norm) as f32;
        out[2 * k + 1] = (s * norm) as f32;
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
        Scenario::Worst => {
            worst(&meta, inputs, storage, false)?;
        }
        Scenario::WorstWindow => meta.window = worst(&meta, inputs, storage, true)?,
    }
    Ok(meta)
}

/// The `worst` scenario's inputs (module doc); with `windowed`, those of `worst-window`, whose
/// window it returns.
fn worst(
    meta: &RecordMeta,
    inputs: &mut InputStorage,
    storage: &mut Storage,
    windowed: bool,
) -> Result<Option<AzimuthWindow>, String> {
    let name = if windowed {
        "worst-window"
    } else {
        "worst case"
    };
    let n = meta.n_points;
    let mut rng = SplitMix64::new(0x00F1_4D5E);
    // Random reflectance per point and a noise image: both edge sets fill up.
    for (p, q) in inputs.sweep[..n]
        .iter_mut()
        .zip(inputs.posed[..n].iter_mut())
    {
        let r = rng.next_f64() as f32;
        p[3] = r;
        q[3] = r;
    }
    for b in inputs.rgb[..meta.width * meta.height * 3].iter_mut() {
        *b = (rng.next_u64() >> 56) as u8;
    }
    // The front end once, to know the edge pixels the features must address.
    let registrar = Registrar::new(CONFIG).map_err(|e| e.to_string())?;
    let mut ws = storage.workspace(&CONFIG).map_err(|e| e.to_string())?;
    let probe_inputs = FrameInputs {
        sweep: &inputs.sweep[..n],
        posed: &inputs.posed[..n],
        rgb: &inputs.rgb[..meta.width * meta.height * 3],
        width: meta.width,
        height: meta.height,
        intrinsics: meta.intrinsics,
        feat_r: &inputs.feat_r,
        feat_c: &inputs.feat_c,
        weights: &inputs.weights,
        window: None,
    };
    // The same core stages the measured frame runs: callgrind collects only inside
    // `process_frame`, so these runs do not count.
    let front = registrar
        .front_end(
            &mut ws,
            &eepnet_core::pipeline::Sweep {
                points: probe_inputs.sweep,
                rings: None,
            },
            &eepnet_core::pipeline::CameraFrame {
                rgb: probe_inputs.rgb,
                width: probe_inputs.width,
                height: probe_inputs.height,
                intrinsics: probe_inputs.intrinsics,
            },
        )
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
        .ok_or("worst-window: no reflectance edge pixel in the camera's view")?;
        // The core's one sequence up to the window stage: features of the right shape with no
        // weights, so that the frame stops at the matching layer's weight check, right after
        // the window stage selected the edge pixels inside `w`.
        let (h, wm, c) = (
            CONFIG.projection.height,
            CONFIG.projection.width,
            CONFIG.descriptor_dim,
        );
        let dense = |data, hh, ww| DenseDescriptors::new(data, c, hh, ww, 1);
        let mut network = KnownFeatures(NetworkOutput {
            features: DenseFeatures {
                reflectance: dense(probe_inputs.feat_r, h, wm).map_err(|e| e.to_string())?,
                camera: dense(probe_inputs.feat_c, CONFIG.crop.height, CONFIG.crop.width)
                    .map_err(|e| e.to_string())?,
            },
            weights: &[],
            window: Some(WindowSource::Known(w)),
        });
        let frame = Frame {
            sweep: Sweep {
                points: probe_inputs.sweep,
                rings: None,
            },
            posed: probe_inputs.posed,
            camera: CameraFrame {
                rgb: probe_inputs.rgb,
                width: probe_inputs.width,
                height: probe_inputs.height,
                intrinsics: probe_inputs.intrinsics,
            },
        };
        let _ = registrar.register(&mut ws, &frame, &mut network);
        let stage = ws
            .window()
            .ok_or("worst-window: the window stage did not run")?;
        if !stage.used {
            return Err("worst-window: the window stage did not use the known window".into());
        }
        Some(w)
    } else {
        None
    };
    let er = ws.reflectance_edges();
    let ec = ws.camera_edges();
    if er.is_empty() || ec.is_empty() {
        return Err(format!("{name}: no edge pixels"));
    }
    let c = CONFIG.descriptor_dim;
    let mut v = vec![0.0f32; c];
    // Camera map: every crop pixel's own code.
    let plane_c = CONFIG.crop.pixels();
    for y in 0..CONFIG.crop.height {
        for x in 0..CONFIG.crop.width {
            code([x as f64, y as f64], &mut v);
            for (k, &val) in v.iter().enumerate() {
                inputs.feat_c[k * plane_c + y * CONFIG.crop.width + x] = val;
            }
        }
    }
    // Reflectance map: zero but at the edge pixels, where edge i carries the code of camera
    // edge sigma(i), a fixed pseudo-random permutation (a stride coprime to N_c).
    let (h, w) = (CONFIG.projection.height, CONFIG.projection.width);
    let plane_r = h * w;
    inputs.feat_r.fill(0.0);
    let nc = ec.len();
    let mut stride = 1103 % nc.max(1);
    while stride > 1 && gcd(stride, nc) != 1 {
        stride += 1;
    }
    for (i, e) in er.iter().enumerate() {
        let partner = &ec[(i * stride.max(1) + 17) % nc];
        code([f64::from(partner.u), f64::from(partner.v)], &mut v);
        let pix = usize::from(e.v) * w + usize::from(e.u);
        for (k, &val) in v.iter().enumerate() {
            inputs.feat_r[k * plane_r + pix] = val;
        }
    }
    // Every posed point inside the camera view (under the true pose), 3 to 60 m deep.
    let inv = meta.gt.inverse().to_row_major_4x4();
    let k = meta.intrinsics;
    for p in inputs.posed[..n].iter_mut() {
        let u = rng.uniform(0.0, meta.width as f64);
        let vv = rng.uniform(0.0, meta.height as f64);
        let z = rng.uniform(3.0, 60.0);
        let cam = [(u - k.cx) * z / k.fx, (vv - k.cy) * z / k.fy, z];
        for r in 0..3 {
            let m = &inv[4 * r..4 * r + 4];
            p[r] = (m[0] * cam[0] + m[1] * cam[1] + m[2] * cam[2] + m[3]) as f32;
        }
    }
    Ok(window)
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

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}
