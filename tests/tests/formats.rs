//! Every format reader against a real file and against a malformed copy of it: KITTI velodyne,
//! object, odometry and raw calibrations, PNG images, PCD (binary_compressed as recorded, and
//! the same sweep rewritten as ascii and binary), camera intrinsics and extrinsic JSON, and the
//! layout detection behind `--data`.

mod common;

use common::{copy_object_frame, shared, write_pcd, TempDir};
use eepnet_core::protocol::metrics::RegistrationError;
use eepnet_io::dataset::{
    read_camera_model, read_extrinsic, read_odometry_calib, read_raw_calib, Dataset, Layout,
};
use eepnet_io::kitti::{read_velodyne, KittiCalib};
use eepnet_io::pcd::{parse_pcd, read_pcd};
use eepnet_io::rgb::read_image;

fn err_text(e: impl std::fmt::Display) -> String {
    format!("{e:#}")
}

/// The error of `r`, which must have failed (the value is not printed: it can be a whole sweep).
fn must_fail<T, E: std::fmt::Display>(r: Result<T, E>, what: &str) -> String {
    match r {
        Ok(_) => panic!("{what}: expected an error"),
        Err(e) => err_text(e),
    }
}

#[test]
fn velodyne_and_object_calibration() {
    let k = shared("kitti");
    let pts = read_velodyne(&k.join("velodyne/000000.bin")).unwrap();
    assert!(pts.len() > 100_000 && pts.iter().all(|p| p.iter().all(|v| v.is_finite())));
    let c = KittiCalib::read(&k.join("calib/000000.txt")).unwrap();
    assert!((c.intrinsics(2).unwrap().fx - 707.0493).abs() < 1e-9);
    let t = TempDir::new("fmt-velo");
    let bad = t.join("x.bin");
    std::fs::write(&bad, vec![0u8; 33]).unwrap();
    let e = must_fail(read_velodyne(&bad), "read_velodyne(&bad)");
    assert!(e.contains("x.bin") && e.contains("33 bytes"), "{e}");
    std::fs::write(&bad, "P0: 1 2 3\n").unwrap();
    assert!(must_fail(KittiCalib::read(&bad), "KittiCalib::read(&bad)")
        .contains("P0: 3 values, expected 12"));
}

#[test]
fn images() {
    let img = read_image(&shared("kitti/image_2/000000.png")).unwrap();
    assert_eq!(
        (img.width, img.height, img.data.len()),
        (1224, 370, 1224 * 370 * 3)
    );
    let t = TempDir::new("fmt-img");
    let bad = t.join("a.png");
    std::fs::write(&bad, b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR").unwrap();
    let e = must_fail(read_image(&bad), "read_image(&bad)");
    assert!(e.contains("a.png: cannot decode the image"), "{e}");
}

/// An odometry sequence built from real object-layout files: `calib.txt` holds the frame's
/// `P0..P3` and `Tr = R0_rect Tr_velo_to_cam` (odometry's Tr already maps into the rectified
/// camera 0), so both layouts must give the same intrinsics and extrinsic.
#[test]
fn odometry_layout_matches_the_object_layout() {
    let src = shared("kitti");
    let c = KittiCalib::read(&src.join("calib/000000.txt")).unwrap();
    let t = TempDir::new("fmt-odo");
    let seq = t.join("sequences/09");
    for d in ["velodyne", "image_2"] {
        std::fs::create_dir_all(seq.join(d)).unwrap();
    }
    std::fs::copy(
        src.join("velodyne/000000.bin"),
        seq.join("velodyne/000000.bin"),
    )
    .unwrap();
    std::fs::copy(
        src.join("image_2/000000.png"),
        seq.join("image_2/000000.png"),
    )
    .unwrap();
    let (r0, tr) = (&c.r0_rect, &c.tr_velo_to_cam);
    let odo = |r: usize, k: usize| (0..3).map(|j| r0[3 * r + j] * tr[4 * j + k]).sum::<f64>();
    let row = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:e}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut text = String::new();
    for (i, p) in c.p.iter().enumerate() {
        text += &format!("P{i}: {}\n", row(p));
    }
    let odo_rows: Vec<f64> = (0..3)
        .flat_map(|r| (0..4).map(move |k| odo(r, k)))
        .collect();
    text += &format!("Tr: {}\n", row(&odo_rows));
    std::fs::write(seq.join("calib.txt"), &text).unwrap();

    let d = Dataset::open(&t.0, 2).unwrap();
    assert_eq!(d.layout, Layout::KittiOdometry);
    assert_eq!(d.frame_ids().unwrap(), vec!["09/000000".to_string()]);
    let s = d.load("09/000000").unwrap();
    let obj = Dataset::open(&src, 2).unwrap().load("000000").unwrap();
    let e = RegistrationError::between(&obj.calib.unwrap(), &s.calib.unwrap());
    assert!(e.rte_m < 1e-6 && e.geodesic_deg < 1e-6, "{e:?}");
    assert_eq!(s.intrinsics, obj.intrinsics);
    // The sequence folder itself is a layout too.
    assert_eq!(
        Dataset::open(&seq, 2).unwrap().frame_ids().unwrap(),
        vec!["000000"]
    );

    std::fs::write(seq.join("calib.txt"), text.replace("Tr:", "Tx:")).unwrap();
    let e = must_fail(
        read_odometry_calib(&seq.join("calib.txt")),
        "read_odometry_calib(&seq.join(",
    );
    assert!(e.contains("calib.txt") && e.contains("no Tr"), "{e}");
}

#[test]
fn raw_drive_calibration() {
    let drive = shared("kitti_raw/2011_09_26/2011_09_26_drive_0005_sync");
    let (_, c, size) = read_raw_calib(&drive, 2).unwrap();
    assert_eq!(size, (1242, 375));
    let k = c.intrinsics(2).unwrap();
    assert!((k.fx - 721.5377).abs() < 1e-9 && (k.cx - 609.5593).abs() < 1e-9);
    // Camera 3 is P_rect_03: its baseline is about 0.47 m to the right of camera 2's.
    let (_, c3, _) = read_raw_calib(&drive, 3).unwrap();
    let d = c3.velo_to_cam(3).unwrap().translation - c.velo_to_cam(2).unwrap().translation;
    assert!((d.x + 0.532).abs() < 0.01, "{d:?}");

    let d = Dataset::open(&shared("kitti_raw"), 2).unwrap();
    assert_eq!(d.layout, Layout::KittiRaw);
    let ids = d.frame_ids().unwrap();
    assert_eq!(ids.len(), 14);
    assert_eq!(ids[0], "0000000000");
    // The date folder and the drive folder open the same drive.
    for dir in [shared("kitti_raw/2011_09_26"), drive.clone()] {
        assert_eq!(Dataset::open(&dir, 2).unwrap().frame_ids().unwrap(), ids);
    }
    let e = must_fail(d.load("0000000001"), "d.load(0000000001)");
    assert!(e.contains("frame 0000000001 does not exist"), "{e}");
    // This copy of the drive has no image_03.
    let e = must_fail(
        Dataset::open(&drive, 3).unwrap().load(&ids[0]),
        "Dataset::open(&drive, 3).unwra",
    );
    assert!(e.contains("image_03/data/0000000000.png"), "{e}");
    let t = TempDir::new("fmt-raw");
    let fake = t.join("date/drive");
    std::fs::create_dir_all(&fake).unwrap();
    std::fs::write(t.join("date/calib_cam_to_cam.txt"), "P_rect_02: 1 2\n").unwrap();
    let e = must_fail(read_raw_calib(&fake, 2), "read_raw_calib(&fake, 2)");
    assert!(e.contains("P_rect_02: 2 values, expected 12"), "{e}");
}

#[test]
fn pcd_in_all_three_encodings() {
    let path = shared("pcd_ring/calib.pcd");
    let s = read_pcd(&path).unwrap();
    assert_eq!(s.points.len(), 85_546);
    assert_eq!(s.dropped_non_finite, 0);
    let rings = s.rings.clone().unwrap();
    assert_eq!(rings.iter().max(), Some(&63));
    assert_eq!(rings.iter().min(), Some(&0));
    let max_i = s.points.iter().map(|p| p[3]).fold(0.0f32, f32::max);
    assert!(
        max_i > 0.5 && max_i <= 1.0,
        "intensity scaled to 0..1: {max_i}"
    );
    for data in ["ascii", "binary"] {
        let again = parse_pcd(&write_pcd(&s.points, &rings, data)).unwrap();
        assert_eq!(again, s, "{data}");
    }
    let bytes = std::fs::read(&path).unwrap();
    let t = TempDir::new("fmt-pcd");
    let bad = t.join("cut.pcd");
    // The recorded file has 3870 bytes of padding after its LZF stream.
    std::fs::write(&bad, &bytes[..bytes.len() - 10_000]).unwrap();
    let e = must_fail(read_pcd(&bad), "truncated PCD");
    assert!(e.contains("cut.pcd") && e.contains("truncated"), "{e}");
    // A flipped byte inside the LZF stream: an error, never a panic (it may still decode to
    // the right length, so only its not panicking is certain; a corrupt length is caught).
    let mut flip = bytes.clone();
    let at = flip.len() / 2;
    flip[at] ^= 0xff;
    let _ = parse_pcd(&flip);
    let mut wrong = bytes.clone();
    let data_at = bytes
        .windows(22)
        .position(|w| w == b"DATA binary_compressed")
        .unwrap()
        + 23;
    wrong[data_at + 4] ^= 0x01;
    must_fail(parse_pcd(&wrong), "wrong uncompressed size");
    std::fs::write(
        &bad,
        b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA ascii\n",
    )
    .unwrap();
    assert!(must_fail(read_pcd(&bad), "no z").contains("no z field"));
}

#[test]
fn camera_json_files() {
    let dir = shared("pcd_ring");
    let m = read_camera_model(&dir.join("center_camera-intrinsic.json")).unwrap();
    assert_eq!(m.size, Some((1920, 1200)));
    assert!((m.k.fx - 2117.31).abs() < 1e-9 && (m.dist[4] - 0.429959).abs() < 1e-12);
    let x = read_extrinsic(&dir.join("top_center_lidar-to-center_camera-extrinsic.json")).unwrap();
    assert!((x.translation.z + 0.551037).abs() < 1e-9);
    let t = TempDir::new("fmt-json");
    let bad = t.join("cam-intrinsic.json");
    std::fs::write(&bad, r#"{"cam_dist": [0, 0, 0, 0, 0]}"#).unwrap();
    assert!(
        must_fail(read_camera_model(&bad), "read_camera_model(&bad)").contains("no camera matrix")
    );
    std::fs::write(&bad, r#"{"K": [1, 0, 2, 0, 1]}"#).unwrap();
    assert!(
        must_fail(read_camera_model(&bad), "read_camera_model(&bad)")
            .contains("5 values, expected 9")
    );
    std::fs::write(&bad, "{").unwrap();
    assert!(must_fail(read_camera_model(&bad), "read_camera_model(&bad)").contains("not JSON"));
    std::fs::write(
        &bad,
        r#"{"T": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#,
    )
    .unwrap();
    assert!(
        must_fail(read_extrinsic(&bad), "read_extrinsic(&bad)").contains("not a rigid transform")
    );
}

#[test]
fn pcd_layout_undistorts_and_uses_the_ring_field() {
    let d = Dataset::open(&shared("pcd_ring"), 2).unwrap();
    assert_eq!(d.layout, Layout::Pcd);
    assert_eq!(d.frame_ids().unwrap(), vec!["calib"]);
    let s = d.load("calib").unwrap();
    assert!(s.rings.is_some() && s.calib.is_some());
    assert!(s.warnings.iter().any(|w| w.contains("undistorted")));
    let raw = read_image(&shared("pcd_ring/calib.png")).unwrap();
    assert_eq!((s.image.width, s.image.height), (raw.width, raw.height));
    assert!(s.image.data != raw.data);
    // A copy without the extrinsic loads with an unknown calibration.
    let t = TempDir::new("fmt-pcddir");
    for f in ["calib.pcd", "calib.png", "center_camera-intrinsic.json"] {
        std::fs::copy(shared("pcd_ring").join(f), t.join(f)).unwrap();
    }
    assert!(Dataset::open(&t.0, 2)
        .unwrap()
        .load("calib")
        .unwrap()
        .calib
        .is_none());
    std::fs::remove_file(t.join("center_camera-intrinsic.json")).unwrap();
    let e = must_fail(
        Dataset::open(&t.0, 2).unwrap().load("calib"),
        "Dataset::open(&t.0, 2).unwrap(",
    );
    assert!(e.contains("calib.pcd: no camera intrinsics file"), "{e}");
}

#[test]
fn object_layout_detection() {
    let t = TempDir::new("fmt-obj");
    copy_object_frame(&t.0, "000001");
    let d = Dataset::open(&t.0, 2).unwrap();
    assert_eq!(d.layout, Layout::KittiObject);
    assert_eq!(d.frame_ids().unwrap(), vec!["000001"]);
    assert!(Dataset::open(&t.0, 4).is_err());
}
