//! The building blocks of the scenarios ([`super::scenarios`], [`super::guided`]): position
//! codes, noise, and the views of a frame's inputs the core takes.

use std::prelude::rust_2021::*;
use std::vec;

use eepnet_core::frontend::{DenseDescriptors, EdgePixel};
use eepnet_core::pipeline::{
    CameraFrame, DenseFeatures, Frame, KnownFeatures, NetworkOutput, Registrar, Sweep,
    WindowSource, Workspace,
};
use eepnet_core::rng::SplitMix64;

use super::recording::RecordMeta;
use crate::frame::FrameInputs;
use crate::{feature_index, InputStorage, CONFIG};

/// The position code of crop pixel `q`: `C / 2` (cos, sin) pairs over wavelengths log-spaced
/// from 3 to 800 px at golden-angle directions, unit length (the oracle's code).
pub fn code(q: [f64; 2], out: &mut [f32]) {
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

/// Random reflectance per point (front end and posed sweep alike) and a noise image: both
/// edge sets fill up.
pub fn fill_noise(meta: &RecordMeta, inputs: &mut InputStorage, rng: &mut SplitMix64) {
    let n = meta.n_points;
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
}

/// The front end's sweep of `inputs`.
pub fn sweep_of<'a>(inputs: &FrameInputs<'a>) -> Sweep<'a> {
    Sweep {
        points: inputs.sweep,
        rings: None,
    }
}

/// The camera frame of `inputs`.
pub fn camera_of<'a>(inputs: &FrameInputs<'a>) -> CameraFrame<'a> {
    CameraFrame {
        rgb: inputs.rgb,
        width: inputs.width,
        height: inputs.height,
        intrinsics: inputs.intrinsics,
    }
}

/// Camera map `feat_c`: every crop pixel's own code.
pub fn fill_camera_codes(feat_c: &mut [f32]) {
    let c = CONFIG.descriptor_dim;
    let mut v = vec![0.0f32; c];
    for y in 0..CONFIG.crop.height {
        for x in 0..CONFIG.crop.width {
            code([x as f64, y as f64], &mut v);
            for (k, &val) in v.iter().enumerate() {
                feat_c[feature_index(k, y * CONFIG.crop.width + x)] = val;
            }
        }
    }
}

/// Reflectance map `feat_r`: zero but at the edge pixels `er`, where edge i carries the code
/// of camera edge sigma(i) of `ec`, a fixed pseudo-random permutation (a stride coprime to
/// N_c).
pub fn fill_partner_codes(er: &[EdgePixel], ec: &[EdgePixel], feat_r: &mut [f32]) {
    let c = CONFIG.descriptor_dim;
    let mut v = vec![0.0f32; c];
    let w = CONFIG.projection.width;
    feat_r.fill(0.0);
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
            feat_r[feature_index(k, pix)] = val;
        }
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// Runs the core's one sequence on `inputs` with their recorded features, no matching weights
/// and the window source `window`: the frame stops at the matching layer's weight check (that
/// error is expected and dropped), and the workspace keeps what the stages before it left (edge
/// pixels, the window, the prior).
pub fn run_to_matching(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    inputs: &FrameInputs<'_>,
    window: Option<WindowSource<'_>>,
) -> Result<(), String> {
    let c = CONFIG.descriptor_dim;
    let dense =
        |data, hh, ww| DenseDescriptors::pixel_major(data, c, hh, ww, 1).map_err(|e| e.to_string());
    let (h, w) = (CONFIG.projection.height, CONFIG.projection.width);
    let mut network = KnownFeatures(NetworkOutput {
        features: DenseFeatures {
            reflectance: dense(inputs.feat_r, h, w)?,
            camera: dense(inputs.feat_c, CONFIG.crop.height, CONFIG.crop.width)?,
        },
        weights: &[],
        window,
    });
    let frame = Frame {
        sweep: sweep_of(inputs),
        posed: inputs.posed,
        camera: camera_of(inputs),
    };
    let _ = registrar.register(ws, &frame, &mut network);
    Ok(())
}
