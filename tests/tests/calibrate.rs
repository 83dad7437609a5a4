//! `eepnet calibrate` against recordings the project did not write: ROS 2 MCAP bags made from
//! the real KITTI raw frames of `../shared/data/kitti_raw` by the reference Python writer
//! (`mcap-ros2-support`, `tests/mcap/make_bag.py`, in the project's own environment from
//! `tools/venv tests`), zstd-compressed and uncompressed. The reader's results are checked
//! against the source files; every output format is read back by independent code (scipy,
//! `tests/mcap/check_outputs.py`); bad recordings must give clear errors.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use common::{eepnet, read_json, shared, TempDir};
use eepnet_core::protocol::metrics::RegistrationError;
use eepnet_core::Pose;
use eepnet_io::dataset::Dataset;
use eepnet_io::kitti::read_velodyne;
use eepnet_io::rgb::read_image;
use eepnet_io::ros::{Bag, BagOptions};
use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn drive() -> PathBuf {
    shared("kitti_raw/2011_09_26/2011_09_26_drive_0005_sync")
}

/// The tests' Python environment (`tools/venv tests`: made once, reused after).
fn python() -> PathBuf {
    static READY: OnceLock<PathBuf> = OnceLock::new();
    READY
        .get_or_init(|| {
            let out = Command::new("bash")
                .arg(root().join("tools/venv"))
                .arg("tests")
                .stderr(std::process::Stdio::inherit())
                .output()
                .expect("running tools/venv tests");
            assert!(out.status.success(), "tools/venv tests failed");
            PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
        })
        .clone()
}

/// The test recordings and their manifest, written once per test run.
fn bags() -> &'static (PathBuf, Value) {
    static BAGS: OnceLock<(PathBuf, Value)> = OnceLock::new();
    BAGS.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("calibrate-bags");
        let _ = std::fs::remove_dir_all(&dir);
        let out = Command::new(python())
            .arg(root().join("tests/mcap/make_bag.py"))
            .arg("--drive")
            .arg(drive())
            .arg("--out")
            .arg(&dir)
            .output()
            .expect("running make_bag.py");
        assert!(
            out.status.success(),
            "make_bag.py failed:\n{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let m = std::fs::read_to_string(dir.join("manifest.json")).unwrap();
        (dir, serde_json::from_str(&m).unwrap())
    })
}

fn opts() -> BagOptions {
    BagOptions {
        max_dt_ns: 50_000_000,
        ..BagOptions::default()
    }
}

fn pose16(v: &Value) -> Pose {
    let m: Vec<f64> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    Pose::from_row_major_3x4(&m[..12].try_into().unwrap()).unwrap()
}

#[test]
fn bags_read_back_match_the_source_frames() {
    let (dir, manifest) = bags();
    let data = Dataset::open(&drive(), 2).unwrap();
    for name in ["zstd", "plain"] {
        let m = &manifest[name];
        let bag = Bag::open(&dir.join(format!("drive_{name}.mcap")), &opts()).unwrap();
        // Topics picked automatically, frames named from the headers.
        assert_eq!(bag.lidar_topic, m["lidar_topic"].as_str().unwrap());
        assert_eq!(bag.image_topic, m["image_topic"].as_str().unwrap());
        assert_eq!(
            bag.camera_info_topic,
            m["camera_info_topic"].as_str().unwrap()
        );
        assert_eq!(bag.lidar_frame, "velo_link");
        assert_eq!(bag.camera_frame, "camera_color_left");
        assert_eq!(bag.compressed, name == "plain");
        let frames = m["frames"].as_array().unwrap();
        assert_eq!(frames.len(), 14);
        assert_eq!(bag.sweeps, 14);
        assert_eq!(
            bag.images,
            14 + m["extra_images"].as_u64().unwrap() as usize
        );
        assert_eq!(bag.pairs.len(), 14, "{name}: every sweep has its image");
        for (p, f) in bag.pairs.iter().zip(frames) {
            assert_eq!(p.lidar_stamp_ns, f["lidar_stamp_ns"].as_i64().unwrap());
            assert_eq!(p.image_stamp_ns, f["image_stamp_ns"].as_i64().unwrap());
        }
        // A tolerance below the recorded offset pairs nothing (3 ms zstd, 20 ms plain).
        let tight = BagOptions {
            max_dt_ns: 2_000_000,
            ..BagOptions::default()
        };
        let e = Bag::open(&dir.join(format!("drive_{name}.mcap")), &tight).unwrap_err();
        assert!(format!("{e:#}").contains("within 2 ms"), "{e:#}");
        // The recorded extrinsic (a two-hop /tf_static chain) and the camera.
        let recorded = bag.recorded.expect("tf_static links the frames");
        let want = pose16(&m["T_lidar_to_camera"]);
        let e = RegistrationError::between(&want, &recorded);
        // The chain goes through quaternions, which orthonormalise KITTI's rotation (its
        // `calib_velo_to_cam.txt` matrix is orthonormal to about 1e-7 only): measured 1.5e-6 deg.
        assert!(e.geodesic_deg < 1e-4 && e.rte_m < 1e-6, "{e:?}");
        let k = m["k"].as_array().unwrap();
        assert_eq!(bag.intrinsics.fx, k[0].as_f64().unwrap());
        assert_eq!(bag.intrinsics.cy, k[5].as_f64().unwrap());
        let mut seen = 0;
        let all: Vec<usize> = (0..14).collect();
        bag.for_each_pair(&all, |i, s| {
            let f = &frames[i];
            let id = f["id"].as_str().unwrap();
            let src = read_velodyne(Path::new(f["velodyne"].as_str().unwrap())).unwrap();
            assert_eq!(s.points.len(), f["points"].as_u64().unwrap() as usize);
            assert_eq!(s.points.len(), src.len());
            for (a, b) in s.points.iter().zip(&src) {
                assert_eq!(a[..3], b[..3], "{name} frame {id}: coordinates bit for bit");
                let tol = if name == "plain" {
                    0.5 / 255.0 + 1e-6
                } else {
                    0.0
                };
                assert!(
                    (a[3] - b[3].clamp(0.0, 1.0)).abs() <= tol,
                    "{name} {id}: {a:?} {b:?}"
                );
            }
            assert!(s.rings.is_none());
            let png = read_image(Path::new(f["image"].as_str().unwrap())).unwrap();
            assert_eq!((s.image.width, s.image.height), (png.width, png.height));
            assert_eq!(s.image.width, f["width"].as_u64().unwrap() as usize);
            if name == "zstd" {
                assert_eq!(s.image.data, png.data, "bgr8 decoded to the source's RGB");
            } else {
                let mad = s
                    .image
                    .data
                    .iter()
                    .zip(&png.data)
                    .map(|(a, b)| f64::from(a.abs_diff(*b)))
                    .sum::<f64>()
                    / png.data.len() as f64;
                // Quality 95 with PIL's default 4:2:0 chroma subsampling: measured up to 4.7 on
                // these frames' colour edges.
                assert!(mad < 8.0, "JPEG quality 95: mean abs difference {mad}");
            }
            // The dataset reader's calibration and intrinsics of the same frame.
            let d = data.load(id).unwrap();
            let e = RegistrationError::between(&d.calib.unwrap(), &s.calib.unwrap());
            // Within the quaternions' orthonormalisation (see above): measured 1.5e-6 deg.
            assert!(e.geodesic_deg < 1e-4 && e.rte_m < 1e-6, "{e:?}");
            assert!((d.intrinsics.fx - s.intrinsics.fx).abs() < 1e-9);
            assert!((d.intrinsics.cx - s.intrinsics.cx).abs() < 1e-9);
            seen += 1;
            Ok(())
        })
        .unwrap();
        assert_eq!(seen, 14);
    }
}

fn run_ok(args: &[&str]) -> String {
    let out = eepnet(args);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "eepnet {args:?} failed:\n{text}");
    text
}

#[test]
fn calibrate_writes_formats_that_scipy_reads_back_as_the_same_transform() {
    let (dir, manifest) = bags();
    let out = TempDir::new("calibrate-oracle");
    let bag = dir.join("drive_zstd.mcap");
    let text = run_ok(&[
        "calibrate",
        "--bag",
        bag.to_str().unwrap(),
        "--features",
        "oracle",
        "--frames",
        "0,6,13",
        "--out",
        out.s(),
    ]);
    assert!(text.contains("verdict: "), "{text}");
    let cal = read_json(&out.join("calibration.json"));
    assert!(cal["convention"]
        .as_str()
        .unwrap()
        .contains("p_cam = T_lidar_to_camera * p_lidar"));
    assert_eq!(cal["lidar_frame"], "velo_link");
    assert_eq!(cal["frames"].as_array().unwrap().len(), 3);
    assert_eq!(cal["source"]["pairs"], 14);
    // Per-frame RANSAC hypotheses by EPnP, not from the level prior (docs/calibrate.md).
    assert_eq!(cal["settings"]["frame_hypotheses"], "epnp");
    let est = pose16(&cal["T_lidar_to_camera"]);
    let inv = pose16(&cal["T_camera_to_lidar"]);
    assert!(est.compose(&inv).translation.norm() < 1e-9);
    // Oracle features: the pooled estimate is the recorded extrinsic up to the pixel noise.
    let want = pose16(&manifest["zstd"]["T_lidar_to_camera"]);
    let e = RegistrationError::between(&want, &est);
    assert!(e.geodesic_deg < 0.5 && e.rte_m < 0.1, "{e:?}");
    let q = &cal["quality"];
    assert_eq!(q["frames"], 3);
    assert!(q["inliers"].as_u64().unwrap() > 100, "{q}");
    assert_eq!(cal["reference"]["source"], "tf_static");
    for f in ["overlay_best.png", "overlay_worst.png"] {
        let img = image::open(out.join(f)).unwrap();
        assert!(img.width() >= 1242, "{f}");
    }
    // Independent read-back of every format.
    let check = Command::new(python())
        .arg(root().join("tests/mcap/check_outputs.py"))
        .arg(&out.0)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "check_outputs.py:\n{report}{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let r: Value = serde_json::from_str(report.trim()).unwrap();
    for name in ["json_inverse", "urdf", "autoware_yaml", "tf", "kitti"] {
        let t = pose16(&r["transforms"][name]);
        let e = RegistrationError::between(&est, &t);
        assert!(e.geodesic_deg < 1e-6 && e.rte_m < 1e-6, "{name}: {e:?}");
    }
    // No temporary files are left beside the outputs.
    for entry in std::fs::read_dir(&out.0).unwrap() {
        let n = entry.unwrap().file_name();
        assert!(!n.to_string_lossy().starts_with('.'), "{n:?}");
    }
}

#[test]
fn calibrate_takes_a_dataset_folder() {
    let out = TempDir::new("calibrate-data");
    run_ok(&[
        "calibrate",
        "--data",
        drive().to_str().unwrap(),
        "--features",
        "oracle",
        "--frames",
        "0,13",
        "--out",
        out.s(),
    ]);
    let cal = read_json(&out.join("calibration.json"));
    assert_eq!(cal["reference"]["source"], "dataset calibration");
    let err = &cal["reference"]["error"];
    assert!(err["geodesic_deg"].as_f64().unwrap() < 0.5, "{err}");
    assert_eq!(cal["frames"][1]["frame"], "0000000152");
    assert!(out.join("kitti_calib.txt").is_file());
}

fn fails_with(args: &[&str], needles: &[&str]) {
    let out = eepnet(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "eepnet {args:?}:\n{err}");
    for n in needles {
        assert!(
            err.contains(n),
            "eepnet {args:?}: expected `{n}` in:\n{err}"
        );
    }
}

#[test]
fn bad_bags_give_clear_errors() {
    let (dir, _) = bags();
    let tmp = TempDir::new("calibrate-bad");
    let cal = |bag: &Path, extra: &[&str]| {
        let mut a = vec![
            "calibrate".to_string(),
            "--bag".into(),
            bag.to_str().unwrap().into(),
            "--features".into(),
            "oracle".into(),
            "--out".into(),
            tmp.join("out").to_str().unwrap().into(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let run = |bag: &Path, extra: &[&str], needles: &[&str]| {
        let v = cal(bag, extra);
        let args: Vec<&str> = v.iter().map(String::as_str).collect();
        fails_with(&args, needles);
    };
    // Truncated: the recording stopped before the writer finished.
    let full = std::fs::read(dir.join("drive_zstd.mcap")).unwrap();
    let cut = tmp.join("cut.mcap");
    std::fs::write(&cut, &full[..full.len() * 3 / 5]).unwrap();
    run(&cut, &[], &["cut.mcap", "truncated"]);
    // Not an MCAP at all.
    let text = tmp.join("notes.mcap");
    std::fs::write(&text, "not a bag\n").unwrap();
    run(&text, &[], &["notes.mcap", "not an MCAP"]);
    // The LiDAR topic carries images: nothing is a PointCloud2.
    let wrong = dir.join("wrong_type.mcap");
    run(
        &wrong,
        &[],
        &[
            "no LiDAR topic",
            "/kitti/velo/pointcloud [sensor_msgs/msg/Image]",
        ],
    );
    // Asking for a topic of the wrong type.
    run(
        &dir.join("drive_zstd.mcap"),
        &["--lidar-topic", "/kitti/camera_color_left/image_raw"],
        &["carries sensor_msgs/msg/Image, not sensor_msgs/msg/PointCloud2"],
    );
    // A fisheye camera model.
    run(
        &dir.join("fisheye.mcap"),
        &[],
        &["`equidistant`", "plumb_bob"],
    );
    // Two LiDAR topics: the error lists them and names the flag.
    run(
        &dir.join("two_lidars.mcap"),
        &[],
        &["/kitti/velo/pointcloud", "/other/points", "--lidar-topic"],
    );
    // ... and the flag settles it.
    let v = cal(
        &dir.join("two_lidars.mcap"),
        &["--lidar-topic", "/other/points"],
    );
    let out = eepnet(&v.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        out.status.code() != Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn every_truncation_of_a_bag_is_an_error_not_a_panic() {
    let (dir, _) = bags();
    let full = std::fs::read(dir.join("two_lidars.mcap")).unwrap();
    let tmp = TempDir::new("calibrate-cuts");
    let mut rng = eepnet_core::rng::SplitMix64::new(18);
    let mut cuts: Vec<usize> = vec![0, 4, 8, 9, 30, 200, full.len() - 8, full.len() - 1];
    cuts.extend((0..12).map(|_| rng.below(full.len())));
    for cut in cuts {
        let p = tmp.join("cut.mcap");
        std::fs::write(&p, &full[..cut]).unwrap();
        let r = Bag::open(&p, &opts()).and_then(|b| b.for_each_pair(&[0, 1], |_, _| Ok(())));
        assert!(
            r.is_err(),
            "a bag cut at {cut} of {} bytes read as complete",
            full.len()
        );
    }
    // Flipped bytes inside the file: an error or a result, never a panic.
    for _ in 0..12 {
        let mut b = full.clone();
        for _ in 0..8 {
            let i = rng.below(b.len());
            b[i] ^= 1 << rng.below(8);
        }
        let p = tmp.join("flip.mcap");
        std::fs::write(&p, &b).unwrap();
        let _ = Bag::open(&p, &opts()).and_then(|b| b.for_each_pair(&[0, 1], |_, _| Ok(())));
    }
}

/// With no `--model` and no `$EEPNET_MODEL`, `calibrate` runs its own built-in model
/// (`eepnet-micro-cpu`: the pooled coarse stage needs its better matches; docs/calibrate.md),
/// not the per-frame default, and `calibration.json` names the one it ran.
#[test]
fn calibrate_runs_its_own_built_in_model_and_records_it() {
    let out = TempDir::new("calibrate-built-in");
    let run = Command::new(common::eepnet_bin())
        .args([
            "calibrate",
            "--data",
            drive().to_str().unwrap(),
            "--frames",
            "0,13",
            "--refine",
            "off",
            "--out",
            out.s(),
        ])
        .env_remove("EEPNET_MODEL")
        .output()
        .expect("run eepnet");
    // Two frames may well be `doubtful` (exit 0) or `failed` (exit 3); either writes the JSON.
    assert!(
        matches!(run.status.code(), Some(0 | 3)),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let cal = read_json(&out.join("calibration.json"));
    assert_eq!(
        cal["settings"]["model"], "models/eepnet-micro-cpu.onnx (built in)",
        "{}",
        cal["settings"]
    );
    assert_eq!(cal["settings"]["features"], "model");
}
