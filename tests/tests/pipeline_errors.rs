//! Frames the pipeline cannot register give typed errors, never a panic or a NaN pose:
//! no edges (black image, empty sweep), no overlap with the camera, every point behind it.

use std::path::PathBuf;

use eepnet_core::frontend::FrontendError;
use eepnet_core::pipeline::{CameraFrame, Config, Frame, RegisterError, Registrar, Sweep};
use eepnet_host::run::oracle::OracleNetwork;
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::kitti::{load_frame, KittiFrame};

fn frame() -> KittiFrame {
    let dir = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/kitti"
    ));
    load_frame(&dir, "000000").unwrap()
}

/// Runs the whole pipeline with oracle features for `points` (as recorded, no perturbation).
fn register(f: &KittiFrame, points: &[[f32; 4]], rgb: &[u8]) -> Result<(), RegisterError> {
    let cfg = Config::KITTI;
    let mut host = HostWorkspace::new(&cfg);
    let mut ws = host.view()?;
    let reg = Registrar::new(cfg)?;
    let k = f.calib.intrinsics(2).unwrap();
    let gt = f.calib.velo_to_cam(2).unwrap();
    let camera = CameraFrame {
        rgb,
        width: f.image.width,
        height: f.image.height,
        intrinsics: k,
    };
    let sweep = Sweep {
        points,
        rings: None,
    };
    let mut oracle = OracleNetwork::new(points, gt, k);
    let r = reg.register(&mut ws, &Frame::recorded(sweep, camera), &mut oracle)?;
    assert!(r.pose.is_finite());
    Ok(())
}

#[test]
fn the_recorded_frame_registers() {
    let f = frame();
    register(&f, &f.points, &f.image.data).unwrap();
}

#[test]
fn black_image_has_no_camera_edges() {
    let f = frame();
    let black = vec![0u8; f.image.data.len()];
    assert_eq!(
        register(&f, &f.points, &black),
        Err(RegisterError::NoCameraEdges)
    );
}

#[test]
fn empty_sweep_is_a_front_end_error() {
    let f = frame();
    assert_eq!(
        register(&f, &[], &f.image.data),
        Err(RegisterError::Frontend(FrontendError::EmptyInput))
    );
}

#[test]
fn no_overlap_or_all_behind_gives_a_pose_error() {
    let f = frame();
    // Keep only the points behind the car (x < 0): none is in front of the forward camera.
    let behind: Vec<[f32; 4]> = f.points.iter().copied().filter(|p| p[0] < -2.0).collect();
    assert!(behind.len() > 10_000);
    match register(&f, &behind, &f.image.data) {
        Err(RegisterError::Pose(_)) => {}
        other => panic!("expected a pose error, got {other:?}"),
    }
}

#[test]
fn oversized_sweep_is_refused() {
    let f = frame();
    let many = vec![[10.0f32, 0.0, 0.0, 0.5]; Config::KITTI.max_points + 1];
    assert!(matches!(
        register(&f, &many, &f.image.data),
        Err(RegisterError::WorkspaceTooSmall { .. })
    ));
}
