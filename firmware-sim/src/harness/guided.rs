//! The scenarios of the geometry-first stages (`worst`, `worst-corridor`, `worst-prior`): the
//! inputs that drive the azimuth search, the prior pose and guided matching to their bounds.
//!
//! **Corridors full** (`worst`, `worst-corridor`). The image is grey but for one block of the
//! camera crop, [`PATCH`] (176 x 80 crop pixels), striped with a period of 4 crop pixels and
//! random levels, so that every pixel of the block fires the camera's Sobel and the 3000 camera
//! edge pixels are spread at random over it (about 21 % of its pixels; every corridor disc
//! inside it holds about 95). The sweep keeps the recording's geometry; random reflectance goes
//! only to
//!
//! - the points a level camera at the sensor origin looking along each of [`looks`] (one
//!   direction, or three 120 deg apart for `worst`) puts inside the block's centre: the LiDAR
//!   edge pixels there lay themselves on the camera's edges in that direction, so the azimuth
//!   search finds it (one direction: a clear winner; three: no clear winner, confidence below
//!   `PriorConfig::min_confidence`, so dense matching runs beside the guided one);
//! - a sector behind the car ([`BACK_HALF_DEG`] either side of 180 deg, below the crop's lowest
//!   row in every direction, so never in view), which fills the LiDAR edge budget to
//!   `N_r = 3000`.
//!
//! Every other point has reflectance 0, which the map cannot tell from an empty pixel, so it
//! makes no edges. After a first run of the core's sequence up to the prior pose `T0`
//! (features with no weights: the frame stops at the matching layer's check), every LiDAR edge
//! pixel that the prior stage did not pair (the sector behind) has the point behind it in the
//! posed sweep moved onto a ray of `T0` through a random pixel of the block's centre. So `T0`
//! (solved on the pairs, whose points did not move) predicts every LiDAR edge pixel inside the
//! block, and each corridor holds at least [`eepnet_core::matching::MAX_CANDIDATES`] camera
//! edge pixels: the scan stops at its cap on every matched row (every fifth of the 3000, by
//! the row budget `PriorConfig::corridor_rows` = 640; the row's share of the pair budget,
//! [`Corridors::row_cap`]: 54 of 600 matched rows at the default 32 768, so the run scores
//! nearly the whole budget; a runner-up's half, 27). The features give each LiDAR edge pixel
//! the code of one of the camera edge pixels its corridor scan visits, at random, at least 4
//! crop pixels from the prediction (outside RANSAC's 6 px threshold at full resolution): the
//! partners spread over the corridor's 13 or so rows, so no pose explains more than a small
//! share of the matches and RANSAC runs to its cap, in the guided run and in the dense one.
//!
//! **Every LiDAR edge in view** (`worst-prior`). A noise image (camera edges everywhere) and
//! random reflectance only for the points a level camera looking along +x sees in the crop:
//! the search's score (mean field times the square root of the count in view) is highest where
//! most edges are in view, so the prior stage pairs (nearly) every LiDAR edge pixel and solves
//! EPnP and LM on 3000 pairs. The features pair the edges at random (as `no-prior`).

#[allow(unused_imports)]
use std::prelude::rust_2021::*;
#[allow(unused_imports)]
use std::{format, vec};

use eepnet_core::frontend::{CameraCrop, EdgePixel};
use eepnet_core::matching::{Corridors, SortedEdges, MAX_CANDIDATES};
use eepnet_core::pipeline::{Registrar, Workspace};
use eepnet_core::prior::search::MIN_RANGE_M;
use eepnet_core::rng::SplitMix64;
use eepnet_core::Intrinsics;

use super::fill::{
    camera_of, code, fill_camera_codes, fill_noise, fill_partner_codes, run_to_matching, sweep_of,
};
use super::recording::RecordMeta;
use crate::frame::FrameInputs;
use crate::{feature_index, InputStorage, Storage, CONFIG};

/// The block of camera edge pixels, crop pixels: columns `[0, 1)`, rows `[2, 3)` (below the
/// horizon of a level camera, where the sweep has returns in every direction). About 2600 of
/// its 10 368 pixels are selected (the rest of the 3000 on the ring of Sobel responses around
/// it): a corridor disc inside it holds about 120 camera edge pixels, and its 64 candidates
/// span about 10 rows, so the partners can be spread far enough that no single pose explains
/// more than about a fifth of them.
pub const PATCH: [usize; 4] = [184, 328, 76, 148];
/// The non-paired LiDAR edge pixels are predicted this far inside [`PATCH`], crop pixels.
const PREDICT_MARGIN: f64 = 12.0;
/// The points given random reflectance in each looking direction land this far inside
/// [`PATCH`] (columns, rows), crop pixels: room for the map's edge pixels next to them and for
/// the azimuth search settling anywhere on the block's plateau of field values.
const LOOK_MARGIN: [f64; 2] = [52.0, 10.0];
/// Draws of the random reflectance tried before giving up: the azimuth search may settle
/// anywhere on the block's plateau of field values, and a draw whose paired LiDAR edge pixels
/// land too near the block's side (where a corridor disc is cut) is drawn again.
const DRAWS: u64 = 8;
/// Half width of the sector behind the car that fills the LiDAR edge budget, degrees.
pub const BACK_HALF_DEG: f64 = 45.0;
/// The sector behind keeps below this elevation, degrees: under the crop's lowest row for a
/// level camera in every direction, so it is never in view, never paired by the prior stage
/// and never scored by the azimuth search.
const BACK_BELOW_DEG: f64 = -14.5;
/// Half width of the sector `worst-prior` gives random reflectance, degrees (inside the
/// crop's horizontal field of view, about 35 deg either side).
const VIEW_HALF_DEG: f64 = 30.0;

/// The level-camera directions (radians, LiDAR frame as the map shows it) whose views land on
/// [`PATCH`]: one (a clear winner), or three 120 deg apart (no clear winner).
pub fn looks(weak: bool) -> &'static [f64] {
    const TAU3: f64 = std::f64::consts::TAU / 3.0;
    if weak {
        &[0.0, TAU3, -TAU3]
    } else {
        &[0.0]
    }
}

/// The camera frame of point `p` for a level camera at the origin looking along `psi`
/// (`eepnet_core::prior::level_rotation(psi, 0, 0)`).
fn level_camera(psi: f64, p: &[f32; 4]) -> [f64; 3] {
    let (s, c) = psi.sin_cos();
    let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    [s * x - c * y, -z, c * x + s * y]
}

/// `m` (row-major 4 x 4) applied to `x`.
fn apply(m: &[f64; 16], x: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| {
        m[4 * r] * x[0] + m[4 * r + 1] * x[1] + m[4 * r + 2] * x[2] + m[4 * r + 3]
    })
}

/// Pixel of camera point `c` under `k`, when in front of the camera.
fn project(k: &Intrinsics, c: [f64; 3]) -> Option<[f64; 2]> {
    (c[2] > MIN_RANGE_M * 0.5).then(|| [k.fx * c[0] / c[2] + k.cx, k.fy * c[1] / c[2] + k.cy])
}

/// Whether crop pixel `q` lies `margin` (columns, rows) inside [`PATCH`].
fn in_patch(q: [f64; 2], margin: [f64; 2]) -> bool {
    let [u0, u1, v0, v1] = PATCH.map(|x| x as f64);
    (u0 + margin[0]..u1 - margin[0]).contains(&q[0])
        && (v0 + margin[1]..v1 - margin[1]).contains(&q[1])
}

/// The image's crop, as the front end will cut it.
fn crop_of(meta: &RecordMeta) -> Result<CameraCrop, String> {
    CameraCrop::centred(
        meta.width,
        meta.height,
        CONFIG.crop.width,
        CONFIG.crop.height,
    )
    .map_err(|e| format!("crop: {e}"))
}

/// A grey image with [`PATCH`] striped dark and bright every 2 crop pixels (4 full-resolution
/// pixels), each crop pixel's level drawn at random (dark 0 to 70, bright 185 to 255): every
/// pixel of the block fires the camera's Sobel (at least 460 against the threshold of 80), with
/// random strengths, so that the selection's 3000 are spread at random over the block.
fn draw_patch(meta: &RecordMeta, rgb: &mut [u8], crop: &CameraCrop, rng: &mut SplitMix64) {
    let w = meta.width;
    rgb[..w * meta.height * 3].fill(128);
    let [u0, u1, v0, v1] = PATCH;
    for y in v0..v1 {
        for x in u0..u1 {
            let level = (rng.next_u64() % 71) as u8;
            let value = if (x / 2) % 2 == 0 { level } else { 185 + level };
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (fx, fy) = (2 * (x + crop.x0) + dx, 2 * (y + crop.y0) + dy);
                if fx < w && fy < meta.height {
                    rgb[3 * (fy * w + fx)..][..3].fill(value);
                }
            }
        }
    }
}

/// Random reflectance for the points `pick` keeps (front end and posed sweep alike), 0 for
/// every other (which the map cannot tell from an empty pixel: no edges there).
fn reflectance_where(
    inputs: &mut InputStorage,
    n: usize,
    rng: &mut SplitMix64,
    pick: impl Fn(&[f32; 4]) -> bool,
) {
    for (p, q) in inputs.sweep[..n]
        .iter_mut()
        .zip(inputs.posed[..n].iter_mut())
    {
        let r = if pick(p) { rng.next_f64() as f32 } else { 0.0 };
        p[3] = r;
        q[3] = r;
    }
}

/// Whether `p` lies within `half` (radians) of straight behind the car and below
/// [`BACK_BELOW_DEG`].
fn behind(p: &[f32; 4], half: f64) -> bool {
    let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let azimuth = y.atan2(x);
    let elevation = z.atan2(x.hypot(y)).to_degrees();
    std::f64::consts::PI - azimuth.abs() < half && elevation < BACK_BELOW_DEG
}

/// Whether `p` is at least 3 m away (the azimuth search and the prior score no nearer point).
fn far_enough(p: &[f32; 4]) -> bool {
    let r2 = p[..3]
        .iter()
        .map(|&x| f64::from(x) * f64::from(x))
        .sum::<f64>();
    r2 >= MIN_RANGE_M * MIN_RANGE_M
}

/// The core's sequence up to the prior pose, with features of the right shape and no weights:
/// the frame stops at the matching layer's weight check, the workspace holds the edge pixels
/// and the prior ([`Workspace::prior`]).
fn run_to_prior(
    registrar: &Registrar,
    ws: &mut Workspace<'_>,
    inputs: &FrameInputs<'_>,
) -> Result<(), String> {
    run_to_matching(registrar, ws, inputs, None)
}

/// The inputs of `worst` (`weak`) and `worst-corridor` (module doc): the first of [`DRAWS`]
/// draws that gives every corridor its [`MAX_CANDIDATES`].
pub fn corridors(
    meta: &RecordMeta,
    inputs: &mut InputStorage,
    storage: &mut Storage,
    weak: bool,
) -> Result<(), String> {
    let posed = inputs.posed[..meta.n_points].to_vec();
    let mut why = String::new();
    for draw in 0..DRAWS {
        inputs.posed[..meta.n_points].copy_from_slice(&posed);
        match corridors_draw(meta, inputs, storage, weak, 0x00C0_221D + draw) {
            Ok(()) => return Ok(()),
            Err(e) => why = e,
        }
    }
    Err(format!("{why} (in each of {DRAWS} draws)"))
}

/// One draw of [`corridors`], from `seed`.
fn corridors_draw(
    meta: &RecordMeta,
    inputs: &mut InputStorage,
    storage: &mut Storage,
    weak: bool,
    seed: u64,
) -> Result<(), String> {
    let name = if weak { "worst" } else { "worst-corridor" };
    let n = meta.n_points;
    let crop = crop_of(meta)?;
    let k_crop = crop.intrinsics(&meta.intrinsics);
    let mut rng = SplitMix64::new(seed);
    draw_patch(meta, &mut inputs.rgb, &crop, &mut rng);
    let back = BACK_HALF_DEG.to_radians();
    reflectance_where(inputs, n, &mut rng, |p| {
        let seen = looks(weak).iter().any(|&psi| {
            project(&k_crop, level_camera(psi, p)).is_some_and(|q| in_patch(q, LOOK_MARGIN))
        });
        seen && far_enough(p) || behind(p, back)
    });
    inputs.feat_r.fill(0.0);
    fill_camera_codes(&mut inputs.feat_c);
    let registrar = Registrar::new(CONFIG).map_err(|e| e.to_string())?;
    let mut ws = storage.workspace(&CONFIG).map_err(|e| e.to_string())?;
    run_to_prior(&registrar, &mut ws, &meta.inputs(inputs))?;
    let prior = *ws
        .prior()
        .ok_or(format!("{name}: the azimuth search found no prior"))?;
    let conf = prior.azimuth.confidence;
    if weak != (conf < CONFIG.prior.min_confidence) {
        return Err(format!(
            "{name}: azimuth confidence {conf} (psi {:.2} deg), wanted it {} {}",
            prior.azimuth.psi.to_degrees(),
            if weak { "below" } else { "at least" },
            CONFIG.prior.min_confidence
        ));
    }
    let er: Vec<EdgePixel> = ws.reflectance_edges().to_vec();
    let ec: Vec<EdgePixel> = ws.camera_edges().to_vec();
    let index: Vec<u32> = ws.index_map().to_vec();
    let t0 = prior.pose.to_row_major_4x4();
    let inv = prior.pose.inverse().to_row_major_4x4();
    let (k, w) = (meta.intrinsics, CONFIG.projection.width);
    let psi = prior.azimuth.psi;
    // Each LiDAR edge pixel's point: a pair of the prior stage stays (T0 was solved on it);
    // any other moves onto a ray of T0 through the block's centre.
    let mut predicted = Vec::with_capacity(er.len());
    for e in &er {
        let j = index[usize::from(e.v) * w + usize::from(e.u)] as usize;
        let s = &inputs.sweep[j];
        let paired = far_enough(s)
            && project(&k_crop, level_camera(psi, s)).is_some_and(|q| {
                (-0.5..CONFIG.crop.width as f64 - 0.5).contains(&q[0])
                    && (-0.5..CONFIG.crop.height as f64 - 0.5).contains(&q[1])
            });
        if !paired {
            let m = PREDICT_MARGIN;
            let [u0, u1, v0, v1] = PATCH.map(|x| x as f64);
            let q = [rng.uniform(u0 + m, u1 - m), rng.uniform(v0 + m, v1 - m)];
            let full = crop.to_full(q);
            let z = rng.uniform(3.0, 60.0);
            let cam = [(full[0] - k.cx) * z / k.fx, (full[1] - k.cy) * z / k.fy, z];
            let x = apply(&inv, cam);
            inputs.posed[j][..3].copy_from_slice(&x.map(|v| v as f32));
        }
        let p = &inputs.posed[j];
        let x = [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])];
        predicted.push(project(&k_crop, apply(&t0, x)));
    }
    // The frame must see the same prior after the move (its pairs' points did not move).
    run_to_prior(&registrar, &mut ws, &meta.inputs(inputs))?;
    let again = ws.prior().map(|p| p.pose.to_row_major_4x4());
    if again != Some(t0) {
        return Err(format!(
            "{name}: moving the unpaired points changed the prior pose"
        ));
    }
    // Every corridor full: at least MAX_CANDIDATES camera edge pixels in each disc (the scan
    // visits the whole disc when it has to, so it stops at the cap on every row).
    let radius = f64::from(CONFIG.prior.corridor_radius(0));
    let short = predicted
        .iter()
        .filter(|q| !q.is_some_and(|q| in_disc(&ec, q, radius) >= MAX_CANDIDATES))
        .count();
    if short > 0 {
        return Err(format!(
            "{name}: {short} of {} corridors hold fewer than {MAX_CANDIDATES} camera edge pixels",
            er.len()
        ));
    }
    fill_corridor_partners(&er, &ec, &predicted, &mut inputs.feat_r, &mut rng);
    Ok(())
}

/// Camera edge pixels of `ec` within `radius` crop pixels of `q`.
fn in_disc(ec: &[EdgePixel], q: [f64; 2], radius: f64) -> usize {
    ec.iter()
        .filter(|e| {
            let (du, dv) = (f64::from(e.u) - q[0], f64::from(e.v) - q[1]);
            du * du + dv * dv <= radius * radius
        })
        .count()
}

/// The candidates guided matching scores for a prediction `q` (crop pixels) among the camera
/// edge pixels `rows` (their columns by row): the disc of `radius` visited row by row from
/// `q`'s outwards, stopping at `cap` (the core's share of its pair budget a row,
/// [`Corridors::row_cap`]), as the core's corridor scan does; as (row, position in the row).
fn scanned(
    rows: &[Vec<(u16, bool)>],
    q: [f64; 2],
    (radius, cap): (f64, usize),
    out: &mut Vec<(usize, usize)>,
) {
    out.clear();
    let reach = radius.floor() as i64;
    let v0 = q[1].round() as i64;
    for k in 0..=2 * reach {
        let dv = if k % 2 == 0 { k / 2 } else { -(k + 1) / 2 };
        let v = v0 + dv;
        let Some(row) = usize::try_from(v).ok().and_then(|v| rows.get(v)) else {
            continue;
        };
        let dy = v as f64 - q[1];
        let rem = radius * radius - dy * dy;
        if rem < 0.0 {
            continue;
        }
        let half = rem.sqrt();
        for (i, &(u, _)) in row.iter().enumerate() {
            if (q[0] - half..=q[0] + half).contains(&f64::from(u)) {
                if out.len() == cap {
                    return;
                }
                out.push((v as usize, i));
            }
        }
    }
}

/// `feat_r` at LiDAR edge pixel `i` of `er`: the code of one of the camera edge pixels of `ec`
/// that guided matching scores for it ([`scanned`] around its prediction), at least 4 crop
/// pixels away (outside RANSAC's 6 px at full resolution; one not given yet where there is
/// one). Zero elsewhere.
fn fill_corridor_partners(
    er: &[EdgePixel],
    ec: &[EdgePixel],
    predicted: &[Option<[f64; 2]>],
    feat_r: &mut [f32],
    rng: &mut SplitMix64,
) {
    let c = CONFIG.descriptor_dim;
    let w = CONFIG.projection.width;
    let radius = f64::from(CONFIG.prior.corridor_radius(0));
    let mut rows: Vec<Vec<(u16, bool)>> = vec![Vec::new(); CONFIG.crop.height];
    for e in ec {
        if let Some(r) = rows.get_mut(usize::from(e.v)) {
            r.push((e.u, false));
        }
    }
    let mut v = vec![0.0f32; c];
    let cap = row_cap(ec, predicted, radius);
    let (mut cands, mut pool) = (Vec::new(), Vec::new());
    for (e, q) in er.iter().zip(predicted) {
        let Some(q) = *q else { continue };
        scanned(&rows, q, (radius, cap), &mut cands);
        cands.retain(|&(r, i)| {
            let (du, dv) = (f64::from(rows[r][i].0) - q[0], r as f64 - q[1]);
            du * du + dv * dv >= 16.0
        });
        pool.clear();
        pool.extend(cands.iter().copied().filter(|&(r, i)| !rows[r][i].1));
        if pool.is_empty() {
            pool.extend_from_slice(&cands);
        }
        if pool.is_empty() {
            continue;
        }
        let (r, i) = pool[rng.below(pool.len())];
        rows[r][i].1 = true;
        code([f64::from(rows[r][i].0), r as f64], &mut v);
        let pix = usize::from(e.v) * w + usize::from(e.u);
        for (k, &val) in v.iter().enumerate() {
            feat_r[feature_index(k, pix)] = val;
        }
    }
}

/// The candidates a row may take in the core's scan for these predictions: its
/// [`Corridors::row_cap`] under [`CONFIG`]'s pair budget.
fn row_cap(ec: &[EdgePixel], predicted: &[Option<[f64; 2]>], radius: f64) -> usize {
    let mut sorted = ec.to_vec();
    let edges = SortedEdges::sort(&mut sorted);
    let predict = |i: usize| predicted[i].map(|q| [q[0] as f32, q[1] as f32]);
    let corridors = Corridors {
        radius_px: radius as f32,
        distance_weight: CONFIG.prior.corridor_distance_weight,
        max_pairs: CONFIG.prior.corridor_pairs as usize,
        max_rows: CONFIG.prior.corridor_rows as usize,
        predict: &predict,
    };
    corridors.row_cap(predicted.len(), edges)
}

/// The inputs of `worst-prior` (module doc).
pub fn all_in_view(
    meta: &RecordMeta,
    inputs: &mut InputStorage,
    storage: &mut Storage,
) -> Result<(), String> {
    let n = meta.n_points;
    let crop = crop_of(meta)?;
    let k_crop = crop.intrinsics(&meta.intrinsics);
    let mut rng = SplitMix64::new(0x00A1_1B1E);
    fill_noise(meta, inputs, &mut rng);
    let half = VIEW_HALF_DEG.to_radians();
    let (cw, ch) = (CONFIG.crop.width as f64, CONFIG.crop.height as f64);
    reflectance_where(inputs, n, &mut rng, |p| {
        let inside = project(&k_crop, level_camera(0.0, p))
            .is_some_and(|q| (4.0..cw - 4.0).contains(&q[0]) && (4.0..ch - 4.0).contains(&q[1]));
        inside && far_enough(p) && f64::from(p[1]).atan2(f64::from(p[0])).abs() < half
    });
    let registrar = Registrar::new(CONFIG).map_err(|e| e.to_string())?;
    let mut ws = storage.workspace(&CONFIG).map_err(|e| e.to_string())?;
    registrar
        .front_end(
            &mut ws,
            &sweep_of(&meta.inputs(inputs)),
            &camera_of(&meta.inputs(inputs)),
        )
        .map_err(|e| format!("worst-prior: front end failed: {e}"))?;
    let (er, ec) = (ws.reflectance_edges(), ws.camera_edges());
    if er.is_empty() || ec.is_empty() {
        return Err("worst-prior: no edge pixels".into());
    }
    fill_camera_codes(&mut inputs.feat_c);
    fill_partner_codes(er, ec, &mut inputs.feat_r);
    Ok(())
}
