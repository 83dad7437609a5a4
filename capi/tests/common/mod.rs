//! A recorded KITTI frame prepared for the C ABI: the paper's perturbation, the core's front
//! end (for the index map the oracle reads), oracle features and weights, the true azimuth
//! window (what a view head would hand the ABI; oracle features have none of their own), and
//! the registration the Rust API gives for the same inputs under the ABI's configuration.

#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::Arc;

use eepnet_capi::{
    EepnetFeatureMap, EepnetFeatures, EepnetImage, EepnetResult, EepnetStatus, EepnetSweep,
    EepnetWeights,
};
use eepnet_core::frontend::{AzimuthWindow, DenseDescriptors};
use eepnet_core::pipeline::{
    CameraFrame, Config, DenseFeatures, Frame, KnownFeatures, NetworkOutput, Registrar,
    Registration, Sweep, WindowSource,
};
use eepnet_core::protocol::Perturbation;
use eepnet_core::rng::SplitMix64;
use eepnet_core::{Intrinsics, Pose};
use eepnet_host::run::oracle::{oracle_features, oracle_weights, OracleScene};
use eepnet_host::run::register::oracle_window;
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::kitti::{load_frame, KittiFrame};

/// The frame and perturbation the C tests use.
pub const FRAME: &str = "000000";
/// Seed of the paper's perturbation draw.
pub const PERTURB_SEED: u64 = 3;
/// RANSAC seed.
pub const RANSAC_SEED: u64 = 0x00EE_F0E7;

pub struct Prepared {
    pub frame: KittiFrame,
    /// The rotated sweep (the map is projected from it).
    pub projected: Vec<[f32; 4]>,
    /// The rotated and translated sweep (the pose sees it).
    pub posed: Vec<[f32; 4]>,
    pub gt: Pose,
    pub k: Intrinsics,
    pub feat_r: Vec<f32>,
    pub feat_c: Arc<Vec<f32>>,
    pub weights: Vec<f32>,
    /// The true azimuth window (first column, width).
    pub window: AzimuthWindow,
    /// What the core's Rust API gives for these inputs and [`RANSAC_SEED`].
    pub reference: Registration,
}

pub fn data_dir() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/kitti"
    ))
}

pub fn prepare() -> Prepared {
    let dir = data_dir();
    let frame = load_frame(&dir, FRAME)
        .unwrap_or_else(|e| panic!("{}: frame {FRAME}: {e:#}", dir.display()));
    let k = frame.calib.intrinsics(2).unwrap();
    let calib = frame.calib.velo_to_cam(2).unwrap();
    let p = Perturbation::draw(
        &mut SplitMix64::new(PERTURB_SEED),
        Perturbation::PAPER_MAX_TRANSLATION_M,
    );
    let mut projected = frame.points.clone();
    p.rotate(&mut projected);
    let mut posed = projected.clone();
    p.translate(&mut posed);
    let gt = p.ground_truth(&calib);

    let mut config = eepnet_capi::CONFIG;
    config.ransac.seed = RANSAC_SEED;
    let registrar = Registrar::new(config).unwrap();
    let mut host_ws = HostWorkspace::new(&config);
    let mut ws = host_ws.view().unwrap();
    let camera = CameraFrame {
        rgb: &frame.image.data,
        width: frame.image.width,
        height: frame.image.height,
        intrinsics: k,
    };
    let sweep = Sweep {
        points: &projected,
        rings: None,
    };
    let front = registrar.front_end(&mut ws, &sweep, &camera).unwrap();
    let (h, w, c) = (
        config.projection.height,
        config.projection.width,
        config.descriptor_dim,
    );
    let feats = oracle_features(
        c,
        &OracleScene {
            index: ws.index_map(),
            map_height: h,
            map_width: w,
            points: &posed,
            gt,
            intrinsics: k,
            crop: front.crop,
        },
    );
    let weights = oracle_weights(c);
    let window = oracle_window(
        ws.reflectance_edges(),
        ws.index_map(),
        &posed,
        &gt,
        &k,
        &front.crop,
        &config,
    )
    .expect("the camera sees LiDAR edge pixels");
    let dense = DenseFeatures {
        reflectance: DenseDescriptors::new(&feats.reflectance, c, h, w, 1).unwrap(),
        camera: DenseDescriptors::new(&feats.camera, c, config.crop.height, config.crop.width, 1)
            .unwrap(),
    };
    // The reference: the core's one sequence on the same inputs, with these features.
    let mut network = KnownFeatures(NetworkOutput {
        features: dense,
        weights: &weights,
        window: Some(WindowSource::Known(window)),
    });
    let input = Frame {
        sweep,
        posed: &posed,
        camera,
    };
    let reference = registrar.register(&mut ws, &input, &mut network).unwrap();
    Prepared {
        frame,
        projected,
        posed,
        gt,
        k,
        feat_r: feats.reflectance,
        feat_c: feats.camera,
        weights,
        window,
        reference,
    }
}

/// The reference pose as the C ABI writes it, 4 x 4 row-major.
pub fn pose_matrix(p: &Pose) -> [f64; 16] {
    let m = p.rotation.matrix();
    let mut out = [0.0; 16];
    for i in 0..3 {
        for j in 0..3 {
            out[4 * i + j] = m[(i, j)];
        }
        out[4 * i + 3] = p.translation[i];
    }
    out[15] = 1.0;
    out
}

/// The C structs over the prepared buffers.
pub struct CInputs {
    pub sweep: EepnetSweep,
    pub image: EepnetImage,
    pub features: EepnetFeatures,
    pub weights: EepnetWeights,
}

impl Prepared {
    pub fn c_inputs(&self) -> CInputs {
        let img = &self.frame.image;
        let c = Config::KITTI.descriptor_dim as u32;
        CInputs {
            sweep: EepnetSweep {
                points: self.projected.as_ptr().cast(),
                n_points: self.projected.len(),
                pose_points: self.posed.as_ptr().cast(),
                rings: std::ptr::null(),
            },
            image: EepnetImage {
                rgb: img.data.as_ptr(),
                len: img.data.len(),
                width: img.width as u32,
                height: img.height as u32,
                stride: 3 * img.width as u32,
                fx: self.k.fx,
                fy: self.k.fy,
                cx: self.k.cx,
                cy: self.k.cy,
            },
            features: EepnetFeatures {
                reflectance: EepnetFeatureMap {
                    data: self.feat_r.as_ptr(),
                    len: self.feat_r.len(),
                    channels: c,
                    height: Config::KITTI.projection.height as u32,
                    width: Config::KITTI.projection.width as u32,
                    stride: 1,
                },
                camera: EepnetFeatureMap {
                    data: self.feat_c.as_ptr(),
                    len: self.feat_c.len(),
                    channels: c,
                    height: Config::KITTI.crop.height as u32,
                    width: Config::KITTI.crop.width as u32,
                    stride: 1,
                },
                window_start: self.window.start as u32,
                window_width: self.window.width as u32,
            },
            weights: EepnetWeights {
                data: self.weights.as_ptr(),
                len: self.weights.len(),
            },
        }
    }
}

/// A result filled with values no call writes (NaN pose, 7s, `Panic`), so that a test sees
/// whether `eepnet_register` overwrote every field.
pub fn poisoned_result() -> EepnetResult {
    EepnetResult {
        pose: [f64::NAN; 16],
        rms_px: f64::NAN,
        matches: 7,
        correspondences: 7,
        inliers: 7,
        iterations: 7,
        status: EepnetStatus::Panic,
        prior_flags: 7,
        detail: [7; 3],
        prior: eepnet_capi::EepnetPrior {
            psi_rad: f64::NAN,
            pitch_rad: f64::NAN,
            roll_rad: f64::NAN,
            confidence: f64::NAN,
            standing: f64::NAN,
        },
    }
}
