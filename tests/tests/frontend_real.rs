//! The core front end on all 28 real KITTI frames in `../shared/data/kitti`.
//!
//! Bounds were measured on these frames (`eepnet inspect` on each) and leave room for the
//! variation one would expect from other HDL-64E frames:
//! - rings: exactly 64 by point order on every frame (the HDL-64E has 64 lasers, and every KITTI
//!   sweep here is stored ring by ring), with mean elevation falling row by row;
//! - fill rate of the 64 x 1024 map: measured 0.820 .. 0.903; asserted 0.75 .. 0.95 (about 115 k
//!   points for 65 k pixels, minus sky and the car's own shadow on the ground);
//! - reflectance edge candidates: measured 8.9 k .. 17.7 k, camera 8.4 k .. 18.7 k; asserted
//!   above 3000 (so N = 3000 is always reached) and under 40 % of the pixels (the thresholds still
//!   discriminate).

use eepnet_core::frontend::{
    column_of, edge_pixels, project, recover_laser_ids, rows_of, CameraImage, EdgeConfig,
    EdgePixel, FrontendError, IndexMap, LaserIdConfig, LaserIdMethod, ProjectionConfig,
    ReflectanceMap,
};
use eepnet_core::pipeline::{CameraFrame, Config, FrontEnd, Registrar, Sweep, Workspace};
use eepnet_core::protocol::{points_in_view, Perturbation};
use eepnet_core::rng::SplitMix64;
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::kitti::{frame_ids, load_frame, parse_velodyne, KittiFrame};
use std::path::PathBuf;

fn data() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/kitti"
    ))
}

/// The core's front end ([`Registrar::front_end`], `Config::KITTI`) on `points` and the image
/// of `f` (camera 2).
fn front_end(f: &KittiFrame, points: &[[f32; 4]], ws: &mut Workspace<'_>) -> FrontEnd {
    let camera = CameraFrame {
        rgb: &f.image.data,
        width: f.image.width,
        height: f.image.height,
        intrinsics: f.calib.intrinsics(2).unwrap(),
    };
    let sweep = Sweep {
        points,
        rings: None,
    };
    Registrar::new(Config::KITTI)
        .unwrap()
        .front_end(ws, &sweep, &camera)
        .expect("front end")
}

fn frames() -> Vec<KittiFrame> {
    let ids = frame_ids(&data()).expect("list frames");
    assert_eq!(
        ids.len(),
        28,
        "expected the 28 frames of ../shared/data/kitti"
    );
    ids.iter()
        .map(|id| load_frame(&data(), id).expect("load frame"))
        .collect()
}

#[test]
fn all_frames_rings_fill_edges_within_measured_bounds() {
    let cfg = Config::KITTI;
    let mut host = HostWorkspace::new(&cfg);
    for f in frames() {
        let mut ws = host.view().unwrap();
        let r = front_end(&f, &f.points, &mut ws);
        assert_eq!(r.laser_ids.rings, 64, "frame {}", f.id);
        assert_eq!(
            r.laser_ids.method,
            LaserIdMethod::PointOrder,
            "frame {}",
            f.id
        );
        let fill = r.projection.fill_rate(&cfg.projection);
        assert!((0.75..0.95).contains(&fill), "frame {}: fill {fill}", f.id);
        for (st, px) in [(r.edges_r, 64 * 1024), (r.edges_c, 160 * 512)] {
            assert!(
                st.candidates > 3000 && st.candidates < px * 2 / 5,
                "frame {}: {st:?}",
                f.id
            );
            assert_eq!(st.selected, 3000, "frame {}", f.id);
        }
        // Every selected reflectance edge pixel leads back to a 3D point.
        let index = ws.index_map().to_vec();
        for e in ws.reflectance_edges() {
            let i = usize::from(e.v) * 1024 + usize::from(e.u);
            assert_ne!(index[i], IndexMap::EMPTY, "frame {}", f.id);
        }
    }
}

#[test]
fn every_filled_pixel_maps_back_to_its_point() {
    let f = load_frame(&data(), "000000").unwrap();
    for (h, w) in [(64, 1024), (32, 512), (128, 2048)] {
        let cfg = ProjectionConfig {
            height: h,
            width: w,
            ..ProjectionConfig::KITTI
        };
        let mut ids = vec![0u16; f.points.len()];
        recover_laser_ids(&f.points, None, &LaserIdConfig::HDL64, &mut ids).unwrap();
        let (mut m, mut ix) = (vec![0.0f32; h * w], vec![0u32; h * w]);
        let mut map = ReflectanceMap::new(&mut m, h, w).unwrap();
        let mut index = IndexMap::new(&mut ix, h, w).unwrap();
        let st = project(&f.points, &ids, &cfg, &mut map, &mut index).unwrap();
        assert!(st.filled > h * w / 2, "{h}x{w}: filled {}", st.filled);
        for row in 0..h {
            for col in 0..w {
                let Some(i) = index.point_at(row, col) else {
                    assert_eq!(map.get(row, col), Some(0.0));
                    continue;
                };
                let p = f.points[i];
                assert_eq!(column_of(p[0], p[1], w), col);
                let (first, end) = rows_of(usize::from(ids[i]), 64, h);
                assert!(
                    (first..end).contains(&row),
                    "{h}x{w}: row {row} not in {first}..{end}"
                );
                assert!(map.get(row, col).unwrap() > 0.0);
            }
        }
    }
}

#[test]
fn rotating_the_sweep_shifts_the_map_by_whole_columns() {
    let f = load_frame(&data(), "209000").unwrap();
    let (h, w) = (64, 1024);
    let mut ids = vec![0u16; f.points.len()];
    recover_laser_ids(&f.points, None, &LaserIdConfig::HDL64, &mut ids).unwrap();
    let cfg = ProjectionConfig::KITTI;
    let run = |pts: &[[f32; 4]]| {
        let (mut m, mut ix) = (vec![0.0f32; h * w], vec![0u32; h * w]);
        let mut map = ReflectanceMap::new(&mut m, h, w).unwrap();
        let mut index = IndexMap::new(&mut ix, h, w).unwrap();
        project(pts, &ids, &cfg, &mut map, &mut index).unwrap();
        ix
    };
    let base = run(&f.points);
    let k = 100usize;
    let yaw = k as f64 * std::f64::consts::TAU / w as f64;
    let mut rotated = f.points.clone();
    Perturbation {
        yaw_rad: yaw,
        tx_m: 0.0,
        ty_m: 0.0,
    }
    .rotate(&mut rotated);
    let turned = run(&rotated);
    // Rotating by +yaw lowers -atan2(y, x) by yaw: column c of the turned map is c + k before.
    let (mut same, mut filled) = (0usize, 0usize);
    for row in 0..h {
        for col in 0..w {
            let a = base[row * w + (col + k) % w];
            if a != IndexMap::EMPTY {
                filled += 1;
                same += usize::from(turned[row * w + col] == a);
            }
        }
    }
    // Points within float rounding of a column border may change sides: allow 1 %.
    assert!(
        same * 100 >= filled * 99,
        "{same} of {filled} pixels moved by exactly {k} columns"
    );
}

#[test]
fn selection_reaches_every_cell_with_a_candidate() {
    let f = load_frame(&data(), "000003").unwrap();
    let mut cam_px = vec![0.0f32; 160 * 512];
    let mut cam = CameraImage::new(&mut cam_px, 160, 512).unwrap();
    eepnet_core::frontend::preprocess_camera(
        &f.image.data,
        f.image.width,
        f.image.height,
        &mut cam,
    )
    .unwrap();
    let mut scratch = vec![0.0f32; 160 * 512];
    let mut out = vec![EdgePixel::default(); 3000];
    let cfg = EdgeConfig::CAMERA;
    let st = edge_pixels(cam.grey(), None, &cfg, &mut scratch, &mut out).unwrap();
    let cell = |i: usize| (i / 512 / 8) * 64 + (i % 512) / 8;
    let mut with_candidate = vec![false; 20 * 64];
    scratch
        .iter()
        .enumerate()
        .filter(|(_, &r)| r != 0.0)
        .for_each(|(i, _)| with_candidate[cell(i)] = true);
    let mut covered = vec![false; 20 * 64];
    for e in &out[..st.selected] {
        covered[cell(usize::from(e.v) * 512 + usize::from(e.u))] = true;
        assert!(e.strength() > cfg.threshold);
    }
    let n_cand = with_candidate.iter().filter(|&&c| c).count();
    assert!(n_cand <= 3000);
    assert_eq!(
        with_candidate, covered,
        "every cell with a candidate gets a pixel"
    );
}

#[test]
fn bad_real_input_gives_typed_errors() {
    let f = load_frame(&data(), "000001").unwrap();
    // Truncated file.
    let bytes = std::fs::read(data().join("velodyne/000001.bin")).unwrap();
    assert!(parse_velodyne(&bytes[..bytes.len() - 3]).is_err());
    let mut ids = vec![0u16; f.points.len()];
    let cfg = LaserIdConfig::HDL64;
    // Empty.
    assert_eq!(
        recover_laser_ids(&[], None, &cfg, &mut ids),
        Err(FrontendError::EmptyInput)
    );
    // NaN-laden.
    let mut nan = f.points.clone();
    for p in nan.iter_mut().skip(5000).step_by(7) {
        p[1] = f32::NAN;
    }
    assert_eq!(
        recover_laser_ids(&nan, None, &cfg, &mut ids),
        Err(FrontendError::NonFinite { index: 5000 })
    );
    // Shuffled (not ring-ordered): point order refuses, Auto falls back to elevation bins.
    let mut shuffled = f.points.clone();
    let mut rng = SplitMix64::new(3);
    for i in (1..shuffled.len()).rev() {
        shuffled.swap(i, rng.below(i + 1));
    }
    let po = LaserIdConfig {
        method: LaserIdMethod::PointOrder,
        ..cfg
    };
    assert!(matches!(
        recover_laser_ids(&shuffled, None, &po, &mut ids),
        Err(FrontendError::TooManyRings { .. })
    ));
    let auto = recover_laser_ids(&shuffled, None, &cfg, &mut ids).unwrap();
    assert_eq!(auto.method, LaserIdMethod::ElevationBins);
    // All behind the camera.
    let calib = f.calib.velo_to_cam(2).unwrap();
    let k = f.calib.intrinsics(2).unwrap();
    let behind: Vec<[f32; 4]> = f.points.iter().filter(|p| p[0] < -1.0).copied().collect();
    let mut vis = vec![0u32; f.points.len()];
    let (w, h) = (f.image.width, f.image.height);
    assert_eq!(
        points_in_view(&behind, &calib, &k, w, h, &mut vis),
        Err(FrontendError::NothingInView)
    );
    let seen = points_in_view(&f.points, &calib, &k, w, h, &mut vis).unwrap();
    assert!(seen > 10_000, "{seen} points in view");
}

#[test]
fn perturbation_ground_truth_projects_like_the_calibration() {
    let f = load_frame(&data(), "299000").unwrap();
    let calib = f.calib.velo_to_cam(2).unwrap();
    let k = f.calib.intrinsics(2).unwrap();
    let p = Perturbation::draw(
        &mut SplitMix64::new(2024),
        Perturbation::PAPER_MAX_TRANSLATION_M,
    );
    // The paper's protocol: rotate, project (the front end), translate.
    let mut pts = f.points.clone();
    p.rotate(&mut pts);
    let mut host = HostWorkspace::new(&Config::KITTI);
    front_end(&f, &pts, &mut host.view().unwrap());
    p.translate(&mut pts);
    let gt = p.ground_truth(&calib);
    let (mut n, w, h) = (0usize, f.image.width, f.image.height);
    let (mut va, mut vb) = (vec![0u32; pts.len()], vec![0u32; pts.len()]);
    let na = points_in_view(&f.points, &calib, &k, w, h, &mut va).unwrap();
    let nb = points_in_view(&pts, &gt, &k, w, h, &mut vb).unwrap();
    // Float rounding of the perturbed f32 points may move a point across the image border.
    assert!(na.abs_diff(nb) <= na / 1000, "{na} vs {nb}");
    for (a, b) in va[..na.min(nb)].iter().zip(&vb) {
        n += usize::from(a == b);
    }
    assert!(n * 100 >= na * 99);
}
