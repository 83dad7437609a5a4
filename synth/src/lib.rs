//! # eepnet-synth
//!
//! The synthetic world: procedural streets seen by a simulated HDL-64E and KITTI's left colour
//! camera, written in the KITTI object layout so every tool reads synthetic and real frames alike.
//!
//! - [`scene`]: layouts (street, junction, open road, alley, parking lot) and materials, each with
//!   a near-infrared reflectance for the LiDAR and an RGB albedo for the camera.
//! - [`geom`]: ray casting over boxes, cylinders, ellipsoids and the ground plane, indexed by a
//!   uniform grid.
//! - [`lidar`]: the sweep, ring by ring in KITTI's order, with an explicit ring per point.
//! - [`camera`]: the image, with sun, sky, shadows, exposure, vignetting, blur and noise.
//!
//! [`render_frame`] makes frame `index` of the stream `seed`; the same pair always gives the same
//! bytes, whatever the number of threads. [`write_frame`] writes it as `velodyne/ID.bin`,
//! `image_2/ID.png`, `calib/ID.txt`.

pub mod camera;
pub mod geom;
pub mod layout;
pub mod lidar;
pub mod pnp_scene;
pub mod scene;
pub mod texture;

use anyhow::{Context, Result};
use eepnet_core::Pose;
use eepnet_io::kitti::{KittiCalib, KittiFrame};
use eepnet_io::rgb::RgbImage;
use nalgebra::{Rotation3, Vector3};
use std::path::Path;
use texture::{gauss, hash};

pub use lidar::{LidarConfig, LidarModel};
pub use scene::Layout;

/// The KITTI calibration the synthetic rig starts from (object benchmark frame 000000).
pub const KITTI_CALIB: &str = "\
P0: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 0.000000000000e+00 0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P1: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 -3.797842000000e+02 0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P2: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 4.575831000000e+01 0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 -3.454157000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 4.981016000000e-03
P3: 7.070493000000e+02 0.000000000000e+00 6.040814000000e+02 -3.341081000000e+02 0.000000000000e+00 7.070493000000e+02 1.805066000000e+02 2.330660000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 3.201153000000e-03
R0_rect: 9.999128000000e-01 1.009263000000e-02 -8.511932000000e-03 -1.012729000000e-02 9.999406000000e-01 -4.037671000000e-03 8.470675000000e-03 4.123522000000e-03 9.999556000000e-01
Tr_velo_to_cam: 6.927964000000e-03 -9.999722000000e-01 -2.757829000000e-03 -2.457729000000e-02 -1.162982000000e-03 2.749836000000e-03 -9.999955000000e-01 -6.127237000000e-02 9.999753000000e-01 6.931141000000e-03 -1.143899000000e-03 -3.321029000000e-01
Tr_imu_to_velo: 9.999976000000e-01 7.553071000000e-04 -2.035826000000e-03 -8.086759000000e-01 -7.854027000000e-04 9.998898000000e-01 -1.482298000000e-02 3.195559000000e-01 2.024406000000e-03 1.482454000000e-02 9.998881000000e-01 -7.997231000000e-01
";

/// KITTI's `Tr_imu_to_velo` of the same recording day (written unchanged; nothing here uses it).
const TR_IMU_TO_VELO: [f64; 12] = [
    9.999976e-01,
    7.553071e-04,
    -2.035826e-03,
    -8.086759e-01,
    -7.854027e-04,
    9.998898e-01,
    -1.482298e-02,
    3.195559e-01,
    2.024406e-03,
    1.482454e-02,
    9.998881e-01,
    -7.997231e-01,
];

/// Settings of the synthetic rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthOptions {
    /// Image width, pixels (KITTI: 1242).
    pub width: usize,
    /// Image height, pixels (KITTI: 375).
    pub height: usize,
    /// Focal length relative to KITTI's camera at this image size (1: KITTI's 721.5 px at 1242
    /// wide; 0.5: a lens of twice the field of view), principal point kept.
    pub focal_scale: f64,
    /// The LiDAR.
    pub lidar: LidarConfig,
    /// Standard deviation of the per-frame rotation jitter of `Tr_velo_to_cam`, degrees per axis
    /// (0: KITTI's extrinsic exactly).
    pub jitter_deg: f64,
    /// Standard deviation of the per-frame translation jitter, metres per axis.
    pub jitter_m: f64,
    /// The rig (every frame alike; zeros: KITTI's rig): see [`Rig`].
    pub rig: Rig,
}

/// A rig that breaks the level assumption: KITTI's camera turned to azimuth `azimuth_deg`
/// (about the LiDAR's +z, counter-clockwise from +x: 90 looks left), then pitched by
/// `pitch_deg` (about the camera's x, positive looks down) and rolled by `roll_deg` (about its
/// optical axis), its centre moved by `lever_m` (LiDAR frame, metres) after the turn:
/// `R = Rx(pitch) Rz(roll) R_kitti Rz(-azimuth)`, `c = Rz(azimuth) c_kitti + lever`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Rig {
    /// Camera azimuth, degrees.
    pub azimuth_deg: f64,
    /// Pitch, degrees.
    pub pitch_deg: f64,
    /// Roll, degrees.
    pub roll_deg: f64,
    /// Lever arm added to the camera centre, LiDAR frame, metres.
    pub lever_m: [f64; 3],
}

impl Rig {
    /// Whether this is KITTI's rig unchanged.
    pub fn is_kitti(&self) -> bool {
        *self == Self::default()
    }

    /// The camera pose `t` (LiDAR -> camera) moved onto this rig.
    pub fn apply(&self, t: &Pose) -> Pose {
        let z = |a: f64| Rotation3::from_axis_angle(&Vector3::z_axis(), a);
        let psi = self.azimuth_deg.to_radians();
        let r = Rotation3::from_axis_angle(&Vector3::x_axis(), self.pitch_deg.to_radians())
            * z(self.roll_deg.to_radians())
            * t.rotation
            * z(-psi);
        let c = z(psi) * t.inverse().translation + Vector3::from(self.lever_m);
        Pose::new(r, -(r * c))
    }
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            width: 1242,
            height: 375,
            focal_scale: 1.0,
            lidar: LidarConfig::KITTI,
            jitter_deg: 0.0,
            jitter_m: 0.0,
            rig: Rig::default(),
        }
    }
}

/// One synthetic frame.
#[derive(Debug, Clone)]
pub struct SynthFrame {
    /// `[x, y, z, intensity]` in KITTI's order (metres, LiDAR frame; intensity 0..1 in steps of
    /// 0.01).
    pub points: Vec<[f32; 4]>,
    /// The laser of each point, 0 = top beam (the same ids point-order recovery gives back).
    pub rings: Vec<u16>,
    /// The left colour camera's image (`image_2`).
    pub image: RgbImage,
    /// Calibration; `calib.velo_to_cam(2)` is the true extrinsic of this frame.
    pub calib: KittiCalib,
    /// The layout drawn.
    pub layout: Layout,
}

impl SynthFrame {
    /// The frame as [`eepnet_io::kitti::load_frame`] would give it back after [`write_frame`].
    pub fn to_kitti(&self, id: &str) -> KittiFrame {
        KittiFrame {
            id: id.to_string(),
            points: self.points.clone(),
            image: self.image.clone(),
            calib: self.calib.clone(),
        }
    }
}

/// The calibration of frame `index`: KITTI's, with `Tr_velo_to_cam` jittered as `opts` asks.
pub fn frame_calib(seed: u64, index: u32, opts: &SynthOptions) -> KittiCalib {
    let mut calib = KittiCalib::parse(KITTI_CALIB).expect("built-in calibration parses");
    if !opts.rig.is_kitti() {
        // Tr' with P2 R0_rect Tr' the rig's camera: Tr' = (B R0)^-1 T2', B R0 = T2 Tr^-1.
        let tr = Pose::from_row_major_3x4(&calib.tr_velo_to_cam).expect("built-in Tr is rigid");
        let t2 = calib.velo_to_cam(2).expect("built-in calibration");
        let b_r0 = t2.compose(&tr.inverse());
        let tr2 = b_r0.inverse().compose(&opts.rig.apply(&t2));
        let m = tr2.to_row_major_4x4();
        calib.tr_velo_to_cam.copy_from_slice(&m[..12]);
    }
    if opts.jitter_deg > 0.0 || opts.jitter_m > 0.0 {
        let h = hash(seed ^ 0xCA11B, index as u64);
        let g = |k: u64| f64::from(gauss(hash(h, k)));
        let rot = Rotation3::new(Vector3::new(g(1), g(2), g(3)) * opts.jitter_deg.to_radians());
        let tr = &calib.tr_velo_to_cam;
        let r = nalgebra::Matrix3::new(
            tr[0], tr[1], tr[2], tr[4], tr[5], tr[6], tr[8], tr[9], tr[10],
        );
        let r = rot.matrix() * r;
        let t = Vector3::new(tr[3], tr[7], tr[11]) + Vector3::new(g(4), g(5), g(6)) * opts.jitter_m;
        let m = Pose::new(Rotation3::from_matrix_unchecked(r), t).to_row_major_4x4();
        calib.tr_velo_to_cam.copy_from_slice(&m[..12]);
    }
    calib
}

/// Renders frame `index` of the stream `seed`: a new scene, its sweep and its image.
pub fn render_frame(seed: u64, index: u32, opts: &SynthOptions) -> Result<SynthFrame> {
    let scene = layout::generate(seed, index);
    let calib = frame_calib(seed, index, opts);
    let key = hash(seed, index as u64);
    let pose: Pose = calib.velo_to_cam(2)?;
    let k = calib.intrinsics(2)?;
    // The image is rendered at the size asked; the intrinsics scale with it.
    let (sx, sy) = (opts.width as f64 / 1242.0, opts.height as f64 / 375.0);
    let f = opts.focal_scale;
    let k_img = eepnet_core::Intrinsics::new(k.fx * sx * f, k.fy * sy * f, k.cx * sx, k.cy * sy);
    let (sweep, data) = rayon::join(
        || lidar::sweep(&scene, &opts.lidar, key),
        || camera::render(&scene, &k_img, &pose, opts.width, opts.height, key ^ 0xC4),
    );
    let mut calib = calib;
    if (sx, sy) != (1.0, 1.0) {
        for p in calib.p.iter_mut() {
            for (c, s) in [
                (0, sx),
                (1, sx),
                (2, sx),
                (3, sx),
                (4, sy),
                (5, sy),
                (6, sy),
                (7, sy),
            ] {
                p[c] *= s;
            }
        }
    }
    if f != 1.0 {
        // P' = diag(f, f, 1) about the principal point: row_i' = f (row_i - c_i row_2) + c_i
        // row_2 (rows 0 and 1; row 2 is `[0, 0, 1, t_z]` in KITTI's P matrices).
        for p in calib.p.iter_mut() {
            let (cx, cy) = (p[2], p[6]);
            for (row, c) in [(0, cx), (4, cy)] {
                for j in 0..4 {
                    p[row + j] = f * (p[row + j] - c * p[8 + j]) + c * p[8 + j];
                }
            }
        }
    }
    Ok(SynthFrame {
        points: sweep.points,
        rings: sweep.rings,
        image: RgbImage {
            width: opts.width,
            height: opts.height,
            data,
        },
        calib,
        layout: scene.layout,
    })
}

fn sci(v: f64) -> String {
    // KITTI's `%.12e`: mantissa, then a signed exponent of at least two digits.
    let s = format!("{v:.12e}");
    let (m, e) = s.split_once('e').unwrap_or((&s, "0"));
    let e: i32 = e.parse().unwrap_or(0);
    let sign = if e < 0 { '-' } else { '+' };
    format!("{m}e{sign}{:02}", e.abs())
}

/// The calibration file's text, with KITTI's keys (`P0..P3`, `R0_rect`, `Tr_velo_to_cam`,
/// `Tr_imu_to_velo`) and number format.
pub fn calib_text(c: &KittiCalib) -> String {
    let row = |key: &str, v: &[f64]| {
        let vals: Vec<String> = v.iter().map(|&x| sci(x)).collect();
        format!("{key}: {}\n", vals.join(" "))
    };
    let mut s = String::new();
    for (k, p) in c.p.iter().enumerate() {
        s += &row(&format!("P{k}"), p);
    }
    s += &row("R0_rect", &c.r0_rect);
    s += &row("Tr_velo_to_cam", &c.tr_velo_to_cam);
    s += &row("Tr_imu_to_velo", &TR_IMU_TO_VELO);
    s
}

/// The velodyne file's bytes: little-endian `f32` quadruples.
pub fn velodyne_bytes(points: &[[f32; 4]]) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect()
}

/// Writes `frame` as frame `id` of the object-layout directory `dir` (creating the folders).
/// Each file is written under a temporary name and renamed, so no half-written file is left
/// under its final name; the velodyne file, which makes the frame listed, goes last, and on an
/// error the files of this frame already written are removed: a frame is complete or absent.
pub fn write_frame(dir: &Path, id: &str, frame: &SynthFrame) -> Result<()> {
    let [velo, img, calib] = eepnet_io::kitti::frame_paths(dir, id);
    for p in [&velo, &img, &calib] {
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
    }
    let png = {
        let im = image::RgbImage::from_raw(
            frame.image.width as u32,
            frame.image.height as u32,
            frame.image.data.clone(),
        )
        .context("image buffer has the wrong size")?;
        let mut buf = std::io::Cursor::new(Vec::new());
        im.write_to(&mut buf, image::ImageFormat::Png)
            .context("encoding PNG")?;
        buf.into_inner()
    };
    let write = eepnet_io::files::write_atomic;
    let r = write(&calib, calib_text(&frame.calib).as_bytes())
        .and_then(|()| write(&img, &png))
        .and_then(|()| write(&velo, &velodyne_bytes(&frame.points)));
    if r.is_err() {
        for p in [&velo, &img, &calib] {
            let _ = std::fs::remove_file(p);
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::{HDL32_ELEVATIONS_DEG, OS128_ELEVATIONS_DEG};
    use eepnet_core::frontend::{recover_laser_ids, LaserIdConfig, LaserIdMethod};

    #[test]
    fn a_rig_moves_camera_2_as_asked() {
        let rig = Rig {
            azimuth_deg: 90.0,
            pitch_deg: 4.0,
            roll_deg: -2.0,
            lever_m: [0.3, -0.5, 0.2],
        };
        let base = frame_calib(1, 0, &SynthOptions::default())
            .velo_to_cam(2)
            .unwrap();
        let opts = SynthOptions {
            rig,
            ..SynthOptions::default()
        };
        let got = frame_calib(1, 0, &opts).velo_to_cam(2).unwrap();
        let want = rig.apply(&base);
        assert!(eepnet_core::protocol::metrics::geodesic_deg(&got, &want) < 1e-9);
        assert!((got.translation - want.translation).norm() < 1e-9);
        // The optical axis (camera +z) points along the LiDAR's +y (azimuth 90), tilted down 4 deg.
        let axis = got.rotation.inverse() * Vector3::z();
        assert!((axis.z + 4f64.to_radians().sin()).abs() < 0.02, "{axis:?}");
        assert!(axis.y > 0.99, "{axis:?}");
        // The camera centre moved by the lever arm from KITTI's, turned.
        let c0 = base.inverse().translation;
        let c = got.inverse().translation;
        let turned = Vector3::new(-c0.y, c0.x, c0.z) + Vector3::new(0.3, -0.5, 0.2);
        assert!((c - turned).norm() < 1e-9, "{c:?}");
    }

    /// Each LiDAR model fires exactly its rings, each point along its ring's elevation (the
    /// range noise is along the beam), and a scale of 255 writes whole numbers above 1.
    #[test]
    fn every_lidar_model_fires_its_rings_at_its_elevations() {
        for model in [
            LidarModel::Hdl64,
            LidarModel::Vlp16,
            LidarModel::Hdl32,
            LidarModel::Os128,
        ] {
            let opts = SynthOptions {
                lidar: LidarConfig {
                    intensity_scale: 255.0,
                    ..LidarConfig::of(model)
                },
                ..small()
            };
            let f = render_frame(5, 0, &opts).unwrap();
            let table = model.elevations();
            let mut seen = vec![false; table.len()];
            for (p, &r) in f.points.iter().zip(&f.rings) {
                let r = usize::from(r);
                seen[r] = true;
                let elev = p[2].atan2(p[0].hypot(p[1])).to_degrees();
                assert!((elev - table[r]).abs() < 0.01, "{model:?} ring {r}: {elev}");
                assert_eq!(p[3], p[3].round(), "{model:?}: intensity {}", p[3]);
            }
            assert!(seen.iter().all(|&s| s), "{model:?}: a ring never fired");
            assert!(
                f.points.iter().any(|p| p[3] > 1.0),
                "{model:?}: 8-bit scale"
            );
        }
        assert_eq!(LidarModel::Os128.elevations().len(), 128);
        assert!((OS128_ELEVATIONS_DEG[127] + 22.5).abs() < 1e-4);
        assert!((HDL32_ELEVATIONS_DEG[31] + 30.67).abs() < 0.01);
    }

    /// `focal_scale` scales fx and fy about a fixed principal point and leaves the pose alone.
    #[test]
    fn focal_scale_keeps_the_principal_point_and_the_pose() {
        let base = render_frame(3, 0, &small()).unwrap();
        let wide = SynthOptions {
            focal_scale: 0.5,
            ..small()
        };
        let f = render_frame(3, 0, &wide).unwrap();
        let (k0, k1) = (
            base.calib.intrinsics(2).unwrap(),
            f.calib.intrinsics(2).unwrap(),
        );
        assert!((k1.fx - 0.5 * k0.fx).abs() < 1e-9 && (k1.fy - 0.5 * k0.fy).abs() < 1e-9);
        assert!((k1.cx - k0.cx).abs() < 1e-9 && (k1.cy - k0.cy).abs() < 1e-9);
        let (t0, t1) = (
            base.calib.velo_to_cam(2).unwrap(),
            f.calib.velo_to_cam(2).unwrap(),
        );
        assert!((t0.translation - t1.translation).norm() < 1e-9);
        assert!(eepnet_core::protocol::metrics::geodesic_deg(&t0, &t1) < 1e-9);
    }

    fn small() -> SynthOptions {
        SynthOptions {
            width: 311,
            height: 94,
            ..SynthOptions::default()
        }
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("eepnet-synth-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn same_seed_same_frame_whatever_the_threads() {
        let a = render_frame(5, 1, &small()).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = pool.install(|| render_frame(5, 1, &small()).unwrap());
        assert_eq!(velodyne_bytes(&a.points), velodyne_bytes(&b.points));
        assert_eq!(a.rings, b.rings);
        assert_eq!(a.image.data, b.image.data);
        assert_eq!(calib_text(&a.calib), calib_text(&b.calib));
        let c = render_frame(5, 2, &small()).unwrap();
        assert_ne!(a.points.len(), c.points.len());
    }

    #[test]
    fn point_order_recovery_gives_back_the_true_rings() {
        for index in 0..2 {
            let f = render_frame(11, index, &small()).unwrap();
            assert!(f.points.len() > 60_000, "{} points", f.points.len());
            let cfg = LaserIdConfig {
                method: LaserIdMethod::PointOrder,
                ..LaserIdConfig::HDL64
            };
            let mut ids = vec![0u16; f.points.len()];
            let got = recover_laser_ids(&f.points, None, &cfg, &mut ids).unwrap();
            assert_eq!(got.rings, 64);
            assert_eq!(ids, f.rings);
            // Intensities are KITTI-quantised and in range.
            assert!(f.points.iter().all(|p| (0.0..=1.0).contains(&p[3])
                && ((p[3] * 100.0).round() - p[3] * 100.0).abs() < 1e-3));
        }
    }

    #[test]
    fn written_frames_load_back_byte_identical_across_runs() {
        let (d1, d2) = (scratch("a"), scratch("b"));
        let opts = SynthOptions {
            jitter_deg: 0.5,
            jitter_m: 0.02,
            ..small()
        };
        for d in [&d1, &d2] {
            let f = render_frame(3, 7, &opts).unwrap();
            write_frame(d, "000007", &f).unwrap();
        }
        let f = render_frame(3, 7, &opts).unwrap();
        let k = eepnet_io::kitti::load_frame(&d1, "000007").unwrap();
        assert_eq!(k.points, f.points);
        assert_eq!((k.image.width, k.image.height), (311, 94));
        assert_eq!(k.image.data, f.image.data);
        let (a, b) = (
            k.calib.velo_to_cam(2).unwrap(),
            f.calib.velo_to_cam(2).unwrap(),
        );
        assert!((a.translation - b.translation).norm() < 1e-9);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-6);
        // Jitter moved the extrinsic away from KITTI's.
        let base = KittiCalib::parse(KITTI_CALIB)
            .unwrap()
            .velo_to_cam(2)
            .unwrap();
        assert!(base.rotation.angle_to(&a.rotation) > 1e-4);
        let text = std::fs::read_to_string(d1.join("calib/000007.txt")).unwrap();
        for key in [
            "P0:",
            "P1:",
            "P2:",
            "P3:",
            "R0_rect:",
            "Tr_velo_to_cam:",
            "Tr_imu_to_velo:",
        ] {
            assert!(text.lines().any(|l| l.starts_with(key)), "{key}");
        }
        for sub in [
            "velodyne/000007.bin",
            "image_2/000007.png",
            "calib/000007.txt",
        ] {
            let (x, y) = (
                std::fs::read(d1.join(sub)).unwrap(),
                std::fs::read(d2.join(sub)).unwrap(),
            );
            assert!(x == y, "{sub} differs between runs");
        }
        assert_eq!(
            eepnet_io::kitti::frame_ids(&d1).unwrap(),
            vec!["000007".to_string()]
        );
        let _ = std::fs::remove_dir_all(&d1);
        let _ = std::fs::remove_dir_all(&d2);
    }

    #[test]
    fn unwritable_destination_is_a_clear_error() {
        let d = scratch("file");
        std::fs::write(&d, b"not a directory").unwrap();
        let f = render_frame(1, 0, &small()).unwrap();
        let e = write_frame(&d, "000000", &f).unwrap_err();
        assert!(format!("{e:#}").contains("creating"), "{e:#}");
        let _ = std::fs::remove_file(&d);
    }

    #[test]
    fn sweep_looks_like_a_kitti_sweep() {
        let f = render_frame(2, 0, &small()).unwrap();
        let n = f.points.len();
        assert!((60_000..140_000).contains(&n), "{n}");
        // Every ring is present, and no point is beyond 120 m.
        let mut per_ring = [0usize; 64];
        for &r in &f.rings {
            per_ring[r as usize] += 1;
        }
        assert!(per_ring.iter().all(|&c| c > 300), "{per_ring:?}");
        assert!(f
            .points
            .iter()
            .all(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() < 121.0));
        // The road is about 1.73 m below the sensor.
        let mut zs: Vec<f32> = f.points.iter().map(|p| p[2]).collect();
        zs.sort_by(f32::total_cmp);
        assert!((zs[n / 10] + 1.73).abs() < 0.15, "10 % z {}", zs[n / 10]);
    }
}
