//! Every kind of bad input the `eepnet` binary can meet, each written as a malformed copy of a
//! real frame into a temporary directory: a one-line error naming the file and what is wrong,
//! exit status 1, and no panic or backtrace. Non-finite points are dropped with a count (a
//! warning, not an error); a frame the pipeline cannot register is a result (exit status 3).

mod common;

use common::{copy_object_frame, eepnet, last_json, read_json, shared, write_pcd, TempDir};
use std::path::Path;

const ID: &str = "000000";

/// Runs `register` on `dir` and checks the error contract; returns stderr.
fn fails(dir: &Path, extra: &[&str], must_name: &Path, what: &str) -> String {
    let mut args = vec!["register", "--data", dir.to_str().unwrap(), "--frame", ID];
    args.extend_from_slice(extra);
    let out = eepnet(&args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(1), "exit status for {what}: {err}");
    assert!(
        !err.contains("panicked") && !err.contains("backtrace"),
        "{err}"
    );
    let lines: Vec<&str> = err.lines().filter(|l| !l.starts_with("warning:")).collect();
    assert_eq!(lines.len(), 1, "not one line: {err}");
    assert!(lines[0].starts_with("error: "), "{err}");
    let name = must_name.file_name().unwrap().to_str().unwrap();
    assert!(lines[0].contains(name), "error does not name {name}: {err}");
    assert!(
        lines[0].contains(what),
        "error does not say {what:?}: {err}"
    );
    err
}

fn points(dir: &Path) -> Vec<[f32; 4]> {
    eepnet_io::kitti::read_velodyne(&dir.join("velodyne").join(format!("{ID}.bin"))).unwrap()
}

fn write_points(dir: &Path, pts: &[[f32; 4]]) {
    let mut b = Vec::with_capacity(16 * pts.len());
    for p in pts {
        p.iter().for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
    }
    std::fs::write(dir.join("velodyne").join(format!("{ID}.bin")), b).unwrap();
}

#[test]
fn velodyne_files() {
    let t = TempDir::new("velo");
    copy_object_frame(&t.0, ID);
    let bin = t.join("velodyne/000000.bin");
    let bytes = std::fs::read(&bin).unwrap();
    std::fs::write(&bin, &bytes[..bytes.len() - 5]).unwrap();
    fails(&t.0, &[], &bin, "not a multiple of 16");

    std::fs::write(&bin, b"").unwrap();
    fails(&t.0, &[], &bin, "empty sweep");

    write_points(
        &t.0,
        &[[f32::NAN, 1.0, 1.0, 0.5], [f32::INFINITY, 0.0, 0.0, 0.1]],
    );
    fails(&t.0, &[], &bin, "empty sweep");

    // Only points behind the car: none in front of the forward camera.
    std::fs::write(&bin, &bytes).unwrap();
    let behind: Vec<[f32; 4]> = points(&t.0).into_iter().filter(|p| p[0] < -2.0).collect();
    write_points(&t.0, &behind);
    fails(&t.0, &[], &bin, "no point lies in front of the camera");
}

#[test]
fn non_finite_points_are_dropped_with_a_count() {
    let t = TempDir::new("nan");
    copy_object_frame(&t.0, ID);
    let mut pts = points(&t.0);
    for i in (0..pts.len()).step_by(1000) {
        pts[i][i % 3] = if i % 2 == 0 {
            f32::NAN
        } else {
            f32::NEG_INFINITY
        };
    }
    let n = pts.len().div_ceil(1000);
    write_points(&t.0, &pts);
    // Oracle features: the check is that the sweep the reader kept still registers exactly.
    let out = eepnet(&[
        "register",
        "--data",
        t.s(),
        "--frame",
        ID,
        "--json",
        "--features",
        "oracle",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(&format!("dropped {n} points with a non-finite coordinate")),
        "{err}"
    );
    assert!(err.contains("000000.bin"), "{err}");
    let j = last_json(&out);
    assert_eq!(j["points"].as_u64().unwrap() as usize, pts.len() - n);
    assert!(j["rre_deg"].as_f64().unwrap() < 1.0, "{j}");
}

#[test]
fn images() {
    let t = TempDir::new("img");
    copy_object_frame(&t.0, ID);
    let png = t.join("image_2/000000.png");
    let bytes = std::fs::read(&png).unwrap();
    std::fs::write(&png, &bytes[..bytes.len() / 2]).unwrap();
    fails(&t.0, &[], &png, "cannot decode the image");

    std::fs::write(&png, b"P2 calibration, not a picture\n").unwrap();
    fails(&t.0, &[], &png, "not a PNG image");

    // A smaller image than the calibration's camera.
    image::RgbImage::from_pixel(600, 200, image::Rgb([90, 90, 90]))
        .save(&png)
        .unwrap();
    fails(&t.0, &[], &png, "principal point");

    // Camera 3's image is not in this layout.
    std::fs::write(&png, &bytes).unwrap();
    fails(
        &t.0,
        &["--camera", "3"],
        &t.join("image_3/000000.png"),
        "cannot open",
    );
}

#[test]
fn raw_image_size_must_match_the_calibration() {
    let t = TempDir::new("rawsize");
    let src = shared("kitti_raw/2011_09_26");
    let drive = t.join("2011_09_26/2011_09_26_drive_0005_sync");
    for sub in ["velodyne_points/data", "image_02/data"] {
        std::fs::create_dir_all(drive.join(sub)).unwrap();
    }
    for f in ["calib_cam_to_cam.txt", "calib_velo_to_cam.txt"] {
        std::fs::copy(src.join(f), t.join(&format!("2011_09_26/{f}"))).unwrap();
    }
    let sd = src.join("2011_09_26_drive_0005_sync");
    let bin = "velodyne_points/data/0000000000.bin";
    std::fs::copy(sd.join(bin), drive.join(bin)).unwrap();
    let png = drive.join("image_02/data/0000000000.png");
    image::RgbImage::from_pixel(1240, 375, image::Rgb([90, 90, 90]))
        .save(&png)
        .unwrap();
    let out = eepnet(&["register", "--data", t.s(), "--frame", "0000000000"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("0000000000.png: image is 1240 x 375") && err.contains("gives 1242 x 375"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");

    // The calibration without camera 2's rectified projection.
    std::fs::copy(sd.join("image_02/data/0000000000.png"), &png).unwrap();
    let c2c = t.join("2011_09_26/calib_cam_to_cam.txt");
    let text = std::fs::read_to_string(&c2c).unwrap();
    let cut: String = text
        .lines()
        .filter(|l| !l.starts_with("P_rect_02"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&c2c, cut).unwrap();
    let out = eepnet(&["register", "--data", t.s(), "--frame", "0000000000"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("calib_cam_to_cam.txt: no P_rect_02"), "{err}");
}

#[test]
fn calibration_missing_a_matrix() {
    let t = TempDir::new("calib");
    copy_object_frame(&t.0, ID);
    let calib = t.join("calib/000000.txt");
    let text = std::fs::read_to_string(&calib).unwrap();
    for key in ["P2", "Tr_velo_to_cam", "R0_rect"] {
        let cut: String = text
            .lines()
            .filter(|l| !l.starts_with(&format!("{key}:")))
            .map(|l| format!("{l}\n"))
            .collect();
        std::fs::write(&calib, cut).unwrap();
        fails(&t.0, &[], &calib, &format!("no {key}"));
    }
    std::fs::write(&calib, text.replace("P2: 7.07", "P2: 7.0x")).unwrap();
    fails(&t.0, &[], &calib, "bad number");
}

#[test]
fn frame_ids_and_directories() {
    let t = TempDir::new("ids");
    copy_object_frame(&t.0, ID);
    let out = eepnet(&["register", "--data", t.s(), "--frame", "999999"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("frame 999999 does not exist") && err.contains("1 frames, 000000 .. 000000"),
        "{err}"
    );
    let out = eepnet(&["register", "--data", "/nonexistent/kitti", "--frame", ID]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/kitti: no such directory"));
    let out = eepnet(&[
        "register",
        "--data",
        t.join("calib").to_str().unwrap(),
        "--frame",
        ID,
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a dataset this tool reads"));
}

#[test]
fn a_model_that_is_not_onnx_or_has_the_wrong_shapes_is_refused() {
    let t = TempDir::new("model");
    copy_object_frame(&t.0, ID);
    let junk = t.join("junk.onnx");
    std::fs::write(&junk, b"not onnx").unwrap();
    // A valid ONNX file with the right inputs and stride-8 outputs (made with the onnx package).
    let wrong = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/wrong_stride.onnx");
    for (model, want) in [
        (junk.clone(), "junk.onnx: not a readable ONNX file"),
        (wrong.clone(), "wrong_stride.onnx: outputs are (20, 64) and (8, 128), expected (40, 128) and (16, 256)"),
    ] {
        let out = eepnet(&[
            "register",
            "--data",
            t.s(),
            "--frame",
            ID,
            "--features",
            "model",
            "--model",
            model.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(want), "{err}");
    }
}

#[test]
fn no_pose_is_a_result() {
    let t = TempDir::new("nopose");
    copy_object_frame(&t.0, ID);
    // A black image has no camera edges: the pipeline runs and reports why there is no pose.
    image::RgbImage::from_pixel(1224, 370, image::Rgb([0, 0, 0]))
        .save(t.join("image_2/000000.png"))
        .unwrap();
    let out = eepnet(&["register", "--data", t.s(), "--frame", ID, "--json"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(
        err.starts_with("no pose: ") && !err.contains("panicked"),
        "{err}"
    );
    let j = last_json(&out);
    assert_eq!(j["ok"], false);
    assert!(j["pose"].is_null() && j["gt_pose"].is_array(), "{j}");
    // eval counts it as a failure and still exits 0.
    let json = t.join("eval.json");
    let out = eepnet(&[
        "eval",
        "--data",
        t.s(),
        "--perturbations",
        "2",
        "--seed",
        "5",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = read_json(&json);
    assert_eq!(
        (j["cases"].as_u64(), j["acc"].as_f64()),
        (Some(2), Some(0.0))
    );
    assert_eq!(
        (j["bad_rate"].as_f64(), j["failed_rate"].as_f64()),
        (Some(1.0), Some(1.0))
    );
}

#[test]
fn rings_beyond_the_map_rows() {
    let t = TempDir::new("rings");
    let src = shared("pcd_ring");
    for f in [
        "calib.png",
        "center_camera-intrinsic.json",
        "top_center_lidar-to-center_camera-extrinsic.json",
    ] {
        std::fs::copy(src.join(f), t.join(f)).unwrap();
    }
    let s = eepnet_io::pcd::read_pcd(&src.join("calib.pcd")).unwrap();
    let rings: Vec<u16> = s.rings.unwrap().iter().map(|r| r + 10).collect();
    let pcd = t.join("calib.pcd");
    std::fs::write(&pcd, write_pcd(&s.points, &rings, "binary")).unwrap();
    let out = eepnet(&["register", "--data", t.s(), "--frame", "calib"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.contains("calib.pcd: point") && last.contains("the map has 64 rows"),
        "{err}"
    );
    assert!(last.contains("--map-rows"), "{err}");
    // With rows for every ring it registers (oracle features and the paper's pipeline: the
    // check is the map, not a network trained on 64 rows or the prior's full-circle search).
    let out = eepnet(&[
        "register",
        "--pipeline",
        "paper",
        "--data",
        t.s(),
        "--frame",
        "calib",
        "--features",
        "oracle",
        "--map-rows",
        "128",
        "--json",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let j = last_json(&out);
    assert!(j["rre_deg"].as_f64().unwrap() < 2.0, "{j}");
    // Not a multiple of the CNN's stride, or out of range: a usage error.
    for rows in ["18", "8", "256"] {
        let out = eepnet(&[
            "register",
            "--data",
            t.s(),
            "--frame",
            "calib",
            "--map-rows",
            rows,
        ]);
        assert_eq!(out.status.code(), Some(2), "--map-rows {rows}");
    }
}
