//! One frame's inputs to the per-frame core, as one little-endian binary file that the firmware
//! simulator (`firmware-sim/`) replays: the engine behind `eepnet record`.
//!
//! The file holds what an ECU would have in memory when a frame starts: the sweep, the camera
//! image and its intrinsics, the dense features the accelerator would deliver (here the oracle's,
//! [`crate::run::oracle`], stride 1) and the matching weights; plus the ground truth and the
//! host's own result for the frame, so a replay can be checked bit for bit.
//!
//! The host's result is that of [`CONFIG`], the host's default pipeline (`eepnet register`
//! without flags: geometry first), which is the firmware image's configuration too, with
//! oracle features and the true azimuth window (`eepnet register --features oracle --window
//! oracle --no-dense-fallback`): the window stands in for the view head's, which oracle
//! features have none of; the image runs the window stage on it as on the head's. Without a
//! window the full-circle azimuth search on oracle features looks the wrong way on most
//! perturbations of a frame (KITTI 000000: 10 of the seeds 0-11), and only dense matching,
//! which the image does not run, could rescue it. The rig-prior stages need nothing beyond the
//! sweep, the image, the features and the window: the prior pose and the corridors come from
//! the sweep and the intrinsics. The header names the prior's settings, so that a replay under
//! another configuration is refused instead of failing the bit-for-bit check.
//!
//! ## Format `EEPREC05` (all numbers little-endian, no padding)
//!
//! | field | type | meaning |
//! |---|---|---|
//! | magic | 8 bytes | `EEPREC05` |
//! | n_points | u32 | points in the sweep |
//! | image_width, image_height | u32, u32 | camera image, pixels |
//! | fx, fy, cx, cy | 4 x f64 | full-resolution intrinsics, pixels |
//! | perturbed | u32 | 1 when the paper's perturbation applies, else 0 |
//! | yaw, tx, ty | 3 x f64 | the perturbation (rad, m, m; zeros when not perturbed) |
//! | gt | 12 x f64 | true LiDAR (rotated and translated sweep) -> camera pose, 3 x 4 row-major |
//! | dim | u32 | descriptor width `C` |
//! | map_h, map_w | u32, u32 | reflectance feature map (= the projection map), stride 1 |
//! | crop_h, crop_w | u32, u32 | camera feature map (= the crop, 160 x 512), stride 1 |
//! | n_weights | u32 | matching weights, `2 (C^2 + 2C + 1)` |
//! | prior | u32 | 1 when the host ran the rig prior (`PriorConfig::enabled`), else 0 |
//! | corridor_px | f32 | guided matching's corridor radius, crop pixels (`PriorConfig::corridor_px`) |
//! | corridor_rounds | u32 | rounds of guided matching (`PriorConfig::corridor_rounds`) |
//! | dense_when_weak | u32 | 1 when dense matching runs beside guided for a weak azimuth |
//! | hypotheses | u32 | azimuth hypotheses tested for a weak azimuth (`PriorConfig::hypotheses`) |
//! | corridor_pairs | u32 | guided matching's pair budget a run (`PriorConfig::corridor_pairs`; since `EEPREC04`) |
//! | corridor_rows | u32 | guided matching's row budget a run (`PriorConfig::corridor_rows`; since `EEPREC05`) |
//! | alternative_iterations | u32 | RANSAC's cap for the azimuth's runners-up (`PriorConfig::alternative_iterations`; since `EEPREC05`) |
//! | alternative_pairs | u32 | guided matching's pair budget for the azimuth's runners-up (`PriorConfig::alternative_pairs`; since `EEPREC05`) |
//! | full_circle_step | f32 | the full-circle azimuth scan's step, degrees (`PriorConfig::full_circle_step_deg`; since `EEPREC05`) |
//! | window_start, window_width | u32, u32 | the true azimuth window handed to the window stage, map columns (width 0: none) |
//! | host_ok | u32 | 1 when the host registered the frame |
//! | host_pose | 12 x f64 | the host's estimate (zeros when it failed), 3 x 4 row-major |
//! | host_inliers, host_matches | u32, u32 | the host's inlier and match counts |
//! | points | n_points x 4 x f32 | `x, y, z, reflectance`, file order, as recorded (unperturbed) |
//! | rgb | w x h x 3 x u8 | interleaved RGB, row-major |
//! | feat_r | C x map_h x map_w x f32 | reflectance features, channel-major |
//! | feat_c | C x crop_h x crop_w x f32 | camera features, channel-major |
//! | weights | n_weights x f32 | matching layer, layout of `eepnet_core::matching::weights_len` |
//!
//! The replay rotates the sweep by `yaw` before the front end and translates it by `(tx, ty)`
//! before the back end, the paper's protocol as `eepnet register --perturb-seed` runs it.

use std::path::Path;

use anyhow::{bail, Context, Result};
use eepnet_core::pipeline::{CameraFrame, Config, Registrar, Sweep};
use eepnet_core::protocol::Perturbation;
use eepnet_core::Pose;

use crate::run::oracle::{oracle_features, oracle_weights, OracleScene};
use crate::run::register::{run_frame, FeatureSource, PerturbedSweep, RunOptions, WindowMode};
use crate::run::workspace::HostWorkspace;
use eepnet_io::kitti;

/// The file's first 8 bytes.
pub const MAGIC: &[u8; 8] = b"EEPREC05";

/// The configuration the host's result is recorded with: the host's default pipeline
/// ([`Config::KITTI_GEOMETRY`], what `eepnet register` and `eval` run with their default
/// flags), which the firmware image (`eepnet_firmware_sim::CONFIG`) runs too.
pub const CONFIG: Config = Config::KITTI_GEOMETRY;

fn pose_3x4(p: &Pose) -> [f64; 12] {
    let m = p.to_row_major_4x4();
    let mut o = [0.0; 12];
    o.copy_from_slice(&m[..12]);
    o
}

/// What [`record_frame`] made.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The file's bytes (format in the module doc).
    pub bytes: Vec<u8>,
    /// Points in the sweep.
    pub points: usize,
    /// Image width and height, pixels.
    pub image: (usize, usize),
    /// Whether the host registered the frame.
    pub host_ok: bool,
}

/// Records frame `id` of the KITTI-layout directory `data` (camera P2), perturbed by the
/// paper's protocol with `perturb_seed` when given.
pub fn record_frame(data: &Path, id: &str, perturb_seed: Option<u64>) -> Result<Recording> {
    let frame = kitti::load_frame(data, id)
        .with_context(|| format!("loading frame {id} from {}", data.display()))?;
    let config = CONFIG;
    let camera = 2;
    let k = frame.calib.intrinsics(camera)?;
    let calib = frame.calib.velo_to_cam(camera)?;
    if frame.points.len() > config.max_points {
        bail!(
            "{}: {} points, more than the {} the configuration holds",
            id,
            frame.points.len(),
            config.max_points
        );
    }

    // The host's own result, for the replay to compare with.
    let mut ws = HostWorkspace::new(&config);
    let opts = RunOptions {
        camera,
        perturb_seed,
        corrupt: None,
        features: FeatureSource::Oracle,
        window: WindowMode::Oracle,
        keep_matching_input: false,
    };
    let host = run_frame(&frame, &config, &mut ws, &opts)?;

    // The same perturbation run_frame drew, and the oracle features of that frame.
    let sweep = PerturbedSweep::new(&frame.points, perturb_seed);
    let (perturbation, projected, posed) = (sweep.perturbation, &sweep.projected, &sweep.posed);
    let gt = sweep.ground_truth(&calib);
    let registrar = Registrar::new(config).context("pipeline configuration")?;
    let mut view = ws.view()?;
    let front = registrar
        .front_end(
            &mut view,
            &Sweep {
                points: projected,
                rings: None,
            },
            &CameraFrame {
                rgb: &frame.image.data,
                width: frame.image.width,
                height: frame.image.height,
                intrinsics: k,
            },
        )
        .context("front end")?;
    let (h, w) = (config.projection.height, config.projection.width);
    let c = config.descriptor_dim;
    let feats = oracle_features(
        c,
        &OracleScene {
            index: view.index_map(),
            map_height: h,
            map_width: w,
            points: posed,
            gt,
            intrinsics: k,
            crop: front.crop,
        },
    );
    let weights = oracle_weights(c);

    let mut b: Vec<u8> = Vec::new();
    let u32s = |b: &mut Vec<u8>, v: &[u32]| v.iter().for_each(|x| b.extend(x.to_le_bytes()));
    let f64s = |b: &mut Vec<u8>, v: &[f64]| v.iter().for_each(|x| b.extend(x.to_le_bytes()));
    let f32s = |b: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| b.extend(x.to_le_bytes()));
    b.extend(MAGIC);
    u32s(
        &mut b,
        &[
            frame.points.len() as u32,
            frame.image.width as u32,
            frame.image.height as u32,
        ],
    );
    f64s(&mut b, &[k.fx, k.fy, k.cx, k.cy]);
    u32s(&mut b, &[u32::from(perturbation.is_some())]);
    let p = perturbation.unwrap_or(Perturbation {
        yaw_rad: 0.0,
        tx_m: 0.0,
        ty_m: 0.0,
    });
    f64s(&mut b, &[p.yaw_rad, p.tx_m, p.ty_m]);
    f64s(&mut b, &pose_3x4(&gt));
    u32s(
        &mut b,
        &[
            c as u32,
            h as u32,
            w as u32,
            config.crop.height as u32,
            config.crop.width as u32,
            weights.len() as u32,
            u32::from(config.prior.enabled),
        ],
    );
    b.extend(config.prior.corridor_px.to_le_bytes());
    u32s(
        &mut b,
        &[
            u32::from(config.prior.corridor_rounds),
            u32::from(config.prior.dense_when_weak),
            u32::from(config.prior.hypotheses),
            config.prior.corridor_pairs,
            config.prior.corridor_rows,
            config.prior.alternative_iterations,
            config.prior.alternative_pairs,
        ],
    );
    b.extend(config.prior.full_circle_step_deg.to_le_bytes());
    let window = host.window.as_ref().map_or((0, 0), |w| (w.start, w.width));
    u32s(&mut b, &[window.0 as u32, window.1 as u32]);
    match &host.result {
        Ok(r) => {
            u32s(&mut b, &[1]);
            f64s(&mut b, &pose_3x4(&r.pose));
            u32s(&mut b, &[r.inliers as u32, host.matches as u32]);
        }
        Err(_) => {
            u32s(&mut b, &[0]);
            f64s(&mut b, &[0.0; 12]);
            u32s(&mut b, &[0, host.matches as u32]);
        }
    }
    for pt in &frame.points {
        f32s(&mut b, pt);
    }
    b.extend(&frame.image.data);
    f32s(&mut b, &feats.reflectance);
    f32s(&mut b, &feats.camera);
    f32s(&mut b, &weights);

    Ok(Recording {
        points: frame.points.len(),
        image: (frame.image.width, frame.image.height),
        host_ok: host.result.is_ok(),
        bytes: b,
    })
}
