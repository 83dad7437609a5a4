//! Hostile input, hostile files, hostile environments (issue 17), each built from the real
//! frames in `../shared/data/`: header arithmetic that would wrap, calibrations that are not
//! rigid, FIFOs and `/dev/zero` in place of a file, a closed stdout, sizes without a ceiling,
//! frame ids that escape, outputs that must be complete or absent, and answers that mislead.
//! Every case: a one-line error that names the file or the flag and says what is wrong, exit
//! status 1 (2 for clap's usage errors), no panic, no hang.

mod common;

use common::{copy_object_frame, eepnet_bin, shared, write_pcd, TempDir};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const ID: &str = "000000";

/// Runs `eepnet args` with a deadline: a hang is a test failure, not a stuck test run.
fn run(args: &[&str]) -> Output {
    let mut child = Command::new(eepnet_bin())
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run eepnet");
    let t0 = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("eepnet {args:?} hung (killed after 60 s)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Checks the error contract and returns the error line: exit status 1, one line (warnings
/// and `dataset`'s announcement aside) starting `error: `, containing every string of `must`, no
/// panic.
fn fails(args: &[&str], must: &[&str]) -> String {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| !l.starts_with("warning:") && !l.starts_with("building "))
        .collect();
    assert_eq!(lines.len(), 1, "{args:?}: not one line: {err}");
    assert!(lines[0].starts_with("error: "), "{err}");
    for m in must {
        assert!(
            lines[0].contains(m),
            "{args:?}: error does not say {m:?}: {err}"
        );
    }
    lines[0].to_string()
}

fn register(dir: &Path, extra: &[&str], must: &[&str]) -> String {
    let mut a = vec!["register", "--data", dir.to_str().unwrap(), "--frame", ID];
    a.extend_from_slice(extra);
    fails(&a, must)
}

fn mkfifo(p: &Path) {
    let _ = std::fs::remove_file(p);
    let st = Command::new("mkfifo").arg(p).status().expect("mkfifo");
    assert!(st.success());
}

/// A PCD directory (the real `pcd_ring` frame) whose `calib.pcd` is `pcd`.
fn pcd_dir(t: &TempDir, pcd: &[u8], extrinsic: Option<&str>, intrinsic: Option<&str>) {
    let src = shared("pcd_ring");
    std::fs::copy(src.join("calib.png"), t.join("calib.png")).unwrap();
    let intr = t.join("center_camera-intrinsic.json");
    match intrinsic {
        Some(text) => std::fs::write(&intr, text).unwrap(),
        None => {
            std::fs::copy(src.join("center_camera-intrinsic.json"), &intr).unwrap();
        }
    }
    let ext = t.join("top_center_lidar-to-center_camera-extrinsic.json");
    match extrinsic {
        Some(text) => std::fs::write(&ext, text).unwrap(),
        None => {
            std::fs::copy(
                src.join("top_center_lidar-to-center_camera-extrinsic.json"),
                &ext,
            )
            .unwrap();
        }
    }
    std::fs::write(t.join("calib.pcd"), pcd).unwrap();
}

fn real_pcd() -> eepnet_io::pcd::PcdSweep {
    eepnet_io::pcd::read_pcd(&shared("pcd_ring/calib.pcd")).unwrap()
}

/// `write_pcd`'s file with its header line `key ...` replaced by `line`.
fn with_header(pcd: &[u8], key: &str, line: &str) -> Vec<u8> {
    let at = pcd
        .windows(key.len() + 2)
        .position(|w| w[0] == b'\n' && &w[1..=key.len()] == key.as_bytes())
        .expect("header key")
        + 1;
    let end = at + pcd[at..].iter().position(|&b| b == b'\n').unwrap();
    let mut out = pcd[..at].to_vec();
    out.extend_from_slice(line.as_bytes());
    out.extend_from_slice(&pcd[end..]);
    out
}

#[test]
fn pcd_header_arithmetic_is_checked_before_allocation() {
    use eepnet_io::pcd::parse_pcd;
    let s = real_pcd();
    let rings = s.rings.clone().unwrap();
    let bin = write_pcd(&s.points, &rings, "binary");
    let n = s.points.len();
    let e = |b: &[u8]| format!("{:#}", parse_pcd(b).expect_err("must fail"));
    // Fewer POINTS than WIDTH x HEIGHT: refused, not cut short.
    let fewer = with_header(&bin, "POINTS", &format!("POINTS {}", n - 100));
    assert!(
        e(&fewer).contains("differs from WIDTH x HEIGHT"),
        "{}",
        e(&fewer)
    );
    // Products past 64 bits.
    let wide = with_header(&bin, "WIDTH", "WIDTH 4294967296");
    let wide = with_header(&wide, "HEIGHT", "HEIGHT 4294967296");
    assert!(e(&wide).contains("overflows"), "{}", e(&wide));
    let huge = with_header(&bin, "POINTS", "POINTS 18446744073709551615");
    let huge = with_header(&huge, "WIDTH", "WIDTH 18446744073709551615");
    assert!(e(&huge).contains("more than the 2097152"), "{}", e(&huge));
    let count = with_header(&bin, "COUNT", "COUNT 1 1 1 1 1 2305843009213693952");
    let count = with_header(&count, "FIELDS", "FIELDS x y z intensity ring pad");
    let count = with_header(&count, "SIZE", "SIZE 4 4 4 4 2 8");
    let count = with_header(&count, "TYPE", "TYPE F F F F U F");
    assert!(
        e(&count).contains("COUNT 2305843009213693952"),
        "{}",
        e(&count)
    );
    let record = with_header(&count, "COUNT", "COUNT 1 1 1 1 1 4096");
    let record = with_header(&record, "FIELDS", "FIELDS x y z intensity ring pad");
    let many: String = (0..3).map(|i| format!(" p{i}")).collect();
    let record = with_header(
        &record,
        "FIELDS",
        &format!("FIELDS x y z intensity ring pad{many}"),
    );
    let record = with_header(&record, "SIZE", "SIZE 4 4 4 4 2 8 8 8 8");
    let record = with_header(&record, "TYPE", "TYPE F F F F U F F F F");
    let record = with_header(&record, "COUNT", "COUNT 1 1 1 1 1 4096 4096 4096 4096");
    assert!(
        e(&record).contains("point record over 65536"),
        "{}",
        e(&record)
    );
    // A compressed header whose sizes claim 4 GiB: refused before any allocation.
    let mut c = with_header(&bin, "DATA", "DATA binary_compressed");
    let at = c.len() - 16 * n - 2 * n;
    c.truncate(at);
    c.extend_from_slice(&8u32.to_le_bytes());
    c.extend_from_slice(&u32::MAX.to_le_bytes());
    c.extend_from_slice(&[0u8; 8]);
    assert!(
        e(&c).contains("decompresses to 4294967295 bytes"),
        "{}",
        e(&c)
    );
    // The CLI on the truncated-header file: one line naming the file.
    let t = TempDir::new("hostile-pcd");
    pcd_dir(&t, &fewer, None, None);
    fails(
        &["register", "--data", t.s(), "--frame", "calib"],
        &["calib.pcd", "POINTS", "differs from WIDTH x HEIGHT"],
    );
}

/// The object calibration of frame 000000 with the line `key: ...` replaced by `key: vals`.
fn calib_with(dir: &Path, key: &str, vals: &str) {
    let src = std::fs::read_to_string(shared("kitti/calib/000000.txt")).unwrap();
    let text: String = src
        .lines()
        .map(|l| {
            if l.starts_with(&format!("{key}:")) {
                format!("{key}: {vals}\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    std::fs::write(dir.join("calib/000000.txt"), text).unwrap();
}

#[test]
fn calibrations_that_are_not_rigid_are_refused_on_load() {
    let t = TempDir::new("hostile-calib");
    copy_object_frame(&t.0, ID);
    let tr = "6.927964e-03 -9.999722e-01 -2.757829e-03 -2.457729e-02 -1.162982e-03 \
              2.749836e-03 -9.999955e-01 -6.127237e-02 9.999753e-01 6.931141e-03 \
              -1.143899e-03 -3.321029e-01";
    for (key, vals, says) in [
        ("R0_rect", "0 0 0 0 0 0 0 0 0", "not a rotation"),
        ("R0_rect", "1 0 0 1 0 0 1 0 0", "not a rotation"),
        ("R0_rect", "-1 0 0 0 1 0 0 0 1", "a reflection"),
        ("R0_rect", "1.01 0 0 0 1.01 0 0 0 1.01", "not a rotation"),
        // Sheared, determinant exactly 1.
        (
            "Tr_velo_to_cam",
            "1 0.5 0 0 0 1 0 0 0 0 1 0",
            "not a rotation",
        ),
        ("P2", "-707 0 604 45 0 707 180 0 0 0 1 0", "focal lengths"),
        ("P2", "707 0 604 45 0 707 180 0 0 0 2 0", "K[2][2]"),
    ] {
        calib_with(&t.0, key, vals);
        register(&t.0, &[], &["calib/000000.txt", key, says]);
    }
    // The stated tolerance: 8e-4 off orthonormal loads, 1e-2 does not.
    calib_with(&t.0, "Tr_velo_to_cam", tr);
    calib_with(&t.0, "R0_rect", "1.0004 0 0 0 1 0 0 0 1");
    let out = run(&["register", "--data", t.s(), "--frame", ID]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    calib_with(&t.0, "R0_rect", "1.005 0 0 0 1 0 0 0 1");
    register(&t.0, &[], &["R0_rect", "tolerance 1e-3"]);

    // Raw: a reflecting velo-to-cam R names calib_velo_to_cam.txt.
    let r = TempDir::new("hostile-raw");
    let src = shared("kitti_raw/2011_09_26");
    let drive = r.join("2011_09_26/2011_09_26_drive_0005_sync");
    for sub in ["velodyne_points/data", "image_02/data"] {
        std::fs::create_dir_all(drive.join(sub)).unwrap();
    }
    std::fs::copy(
        src.join("calib_cam_to_cam.txt"),
        r.join("2011_09_26/calib_cam_to_cam.txt"),
    )
    .unwrap();
    let sd = src.join("2011_09_26_drive_0005_sync");
    for f in [
        "velodyne_points/data/0000000000.bin",
        "image_02/data/0000000000.png",
    ] {
        std::fs::copy(sd.join(f), drive.join(f)).unwrap();
    }
    std::fs::write(
        r.join("2011_09_26/calib_velo_to_cam.txt"),
        "R: 1 0 0 0 1 0 0 0 -1\nT: 0 0 0\n",
    )
    .unwrap();
    fails(
        &["register", "--data", r.s(), "--frame", "0000000000"],
        &["calib_velo_to_cam.txt", "R is not a rotation", "reflection"],
    );

    // PCD: a 4 x 4 whose bottom row is not 0 0 0 1, a sheared extrinsic, and a principal point
    // outside the 1920 x 1200 image.
    let s = real_pcd();
    let pcd = write_pcd(&s.points, s.rings.as_ref().unwrap(), "binary");
    let p = TempDir::new("hostile-pcdcal");
    let ext = |m: &str| format!(r#"{{"sensor_calib": {{"data": {m}}}}}"#);
    let good = "[[0.00382471, -0.999992, -0.00070554, -0.0125114], \
                [-0.0132276, 0.000654817, -0.999912, -0.379526], \
                [0.999905, 0.00383377, -0.0132251, -0.551037]";
    pcd_dir(
        &p,
        &pcd,
        Some(&ext(&format!("{good}, [0, 0, 1, 1]]"))),
        None,
    );
    fails(
        &["register", "--data", p.s(), "--frame", "calib"],
        &["extrinsic.json", "bottom row"],
    );
    let sheared = "[[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]";
    pcd_dir(&p, &pcd, Some(&ext(sheared)), None);
    fails(
        &["register", "--data", p.s(), "--frame", "calib"],
        &["extrinsic.json", "not a rigid transform"],
    );
    let intr = r#"{"cam_K": [[2117, 0, 5000], [0, 2113, 656], [0, 0, 1]],
                   "img_dist_w": 1920, "img_dist_h": 1200}"#;
    pcd_dir(&p, &pcd, None, Some(intr));
    fails(
        &["register", "--data", p.s(), "--frame", "calib"],
        &[
            "intrinsic.json",
            "principal point (5000, 656) is outside the 1920 x 1200 image",
        ],
    );
    let intr = r#"{"cam_K": [[2117, 0, 924], [0, 2113, 656], [0, 0, 1]],
                   "img_dist_w": 1920.5, "img_dist_h": 1200}"#;
    pcd_dir(&p, &pcd, None, Some(intr));
    fails(
        &["register", "--data", p.s(), "--frame", "calib"],
        &["intrinsic.json", "image size 1920.5 x 1200"],
    );
    // Single-camera PCD data: --camera 3 is refused.
    pcd_dir(&p, &pcd, None, None);
    fails(
        &[
            "register",
            "--data",
            p.s(),
            "--frame",
            "calib",
            "--camera",
            "3",
        ],
        &["PCD data has one camera"],
    );
}

#[test]
fn special_files_are_refused_without_blocking() {
    let t = TempDir::new("hostile-fifo");
    copy_object_frame(&t.0, ID);
    let calib = t.join("calib/000000.txt");
    let saved = std::fs::read(&calib).unwrap();
    mkfifo(&calib);
    register(&t.0, &[], &["000000.txt", "not a regular file"]);
    std::fs::remove_file(&calib).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &calib).unwrap();
    register(&t.0, &[], &["000000.txt", "not a regular file"]);
    std::fs::remove_file(&calib).unwrap();
    std::fs::write(&calib, &saved).unwrap();

    let png = t.join("image_2/000000.png");
    let saved_png = std::fs::read(&png).unwrap();
    mkfifo(&png);
    register(&t.0, &[], &["000000.png", "not a regular file"]);
    std::fs::remove_file(&png).unwrap();
    std::fs::write(&png, &saved_png).unwrap();

    // A sweep of more than max_points x 16 bytes is refused from its size, before reading
    // (a sparse file: 1 GiB that takes no disk).
    let bin = t.join("velodyne/000000.bin");
    let saved_bin = std::fs::read(&bin).unwrap();
    std::fs::remove_file(&bin).unwrap();
    std::fs::File::create(&bin)
        .unwrap()
        .set_len(1 << 30)
        .unwrap();
    let t0 = Instant::now();
    register(
        &t.0,
        &[],
        &["000000.bin", "1073741824 bytes, more than the 2400000"],
    );
    assert!(t0.elapsed() < Duration::from_secs(10), "read the sweep?");
    std::fs::write(&bin, &saved_bin).unwrap();

    // A FIFO as the model.
    let model = t.join("model.onnx");
    mkfifo(&model);
    register(
        &t.0,
        &["--features", "model", "--model", model.to_str().unwrap()],
        &["model.onnx", "not a regular file"],
    );
}

#[test]
fn frame_ids_are_checked_once_for_every_command_and_missing_files_say_why() {
    let t = TempDir::new("hostile-ids");
    let data = t.join("data");
    copy_object_frame(&data, ID);
    let d = data.to_str().unwrap();
    let out = t.join("x.rec");
    for bad in ["../data/000000", "..", "a/b", ""] {
        fails(
            &[
                "record",
                "--data",
                d,
                "--frame",
                bad,
                "--out",
                out.to_str().unwrap(),
            ],
            &["frame id"],
        );
        fails(
            &[
                "inspect",
                "--data",
                d,
                "--frame",
                bad,
                "--out",
                t.join("i").to_str().unwrap(),
            ],
            &["frame id"],
        );
        fails(&["register", "--data", d, "--frame", bad], &["frame id"]);
    }
    assert!(!out.exists());
    // A dangling link, a directory and a link loop in place of a sweep: listed by eval, and
    // reported as what they are, not as "does not exist".
    let velo = data.join("velodyne");
    std::os::unix::fs::symlink(t.join("gone.bin"), velo.join("000001.bin")).unwrap();
    std::fs::create_dir(velo.join("000002.bin")).unwrap();
    std::os::unix::fs::symlink(velo.join("000003.bin"), velo.join("000003.bin")).unwrap();
    for (id, says) in [
        ("000001", "a symbolic link to"),
        ("000002", "is a directory"),
        ("000003", "symbolic link that cannot be followed"),
    ] {
        let e = fails(&["register", "--data", d, "--frame", id], &[says]);
        assert!(!e.contains("does not exist in"), "{e}");
    }
    fails(
        &["register", "--data", d, "--frame", "000009"],
        &["frame 000009 does not exist"],
    );
    // demo --frame without --data is a usage error, not ignored.
    let out = run(&["demo", "--frame", ID, "--features", "oracle"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--data"));
}

#[test]
fn sizes_have_ceilings_that_the_error_states() {
    let t = TempDir::new("hostile-sizes");
    copy_object_frame(&t.0, ID);
    let d = t.s();
    let o = t.join("o");
    let o = o.to_str().unwrap();
    // A map larger than the core takes: the core's rule, with the flag's name (a usage error).
    let out = run(&[
        "inspect", "--data", d, "--frame", ID, "--out", o, "--height", "100000", "--width",
        "100000",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--height 100000: must be 1 to 4096"), "{err}");
    fails(
        &["eval", "--data", d, "--threads", "100000"],
        &["--threads 100000", "at most"],
    );
    fails(
        &["eval", "--data", d, "--threads", "0"],
        &["--threads must be at least 1"],
    );
    fails(
        &["eval", "--data", d, "--frames", "0"],
        &["--frames must be at least 1"],
    );
    fails(
        &[
            "eval",
            "--data",
            d,
            "--perturbations",
            "18446744073709551615",
        ],
        &["--perturbations must be 1 to 100000"],
    );
    fails(
        &[
            "register",
            "--data",
            d,
            "--frame",
            ID,
            "--features",
            "model",
            "--cnn-threads",
            "4096",
        ],
        &["--cnn-threads 4096", "at most"],
    );
    fails(
        &["dataset", "--data", d, "--out", o, "--shard-size", "100000"],
        &["--shard-size must be 1 to 1024"],
    );
    // synth: the index overflow is found before a frame is written.
    let s = t.join("synth");
    fails(
        &[
            "synth",
            "--out",
            s.to_str().unwrap(),
            "--start",
            "4294967295",
            "--frames",
            "2",
        ],
        &["frame ids end at 999999"],
    );
    assert!(!s.exists() || std::fs::read_dir(&s).unwrap().next().is_none());
    fails(
        &["synth", "--out", s.to_str().unwrap(), "--frames", "0"],
        &["--frames must be at least 1"],
    );
}

#[test]
fn output_paths_are_checked_before_the_work_and_outputs_are_complete_or_absent() {
    let t = TempDir::new("hostile-out");
    let data = t.join("data");
    copy_object_frame(&data, ID);
    let d = data.to_str().unwrap();
    let t0 = Instant::now();
    fails(
        &[
            "register",
            "--data",
            d,
            "--frame",
            ID,
            "--picture",
            "/nonexistent/dir/fig.png",
        ],
        &["--picture /nonexistent/dir/fig.png", "does not exist"],
    );
    fails(
        &[
            "register",
            "--data",
            d,
            "--frame",
            ID,
            "--picture",
            t.join("fig.jpg").to_str().unwrap(),
        ],
        &["--picture", "name it *.png"],
    );
    fails(
        &["eval", "--data", d, "--json", t.s()],
        &["--json", "is a directory"],
    );
    fails(
        &["record", "--data", d, "--frame", ID, "--out", t.s()],
        &["--out", "is a directory"],
    );
    // Refused before any frame ran (a frame takes seconds; the checks milliseconds).
    assert!(t0.elapsed() < Duration::from_secs(20));
    let left: Vec<_> = std::fs::read_dir(&t.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(left.is_empty(), "{left:?}");

    // dataset: the first frame makes a shard, the second has a broken calibration; the run
    // fails naming it and leaves neither shards nor a manifest.
    let two = t.join("two");
    copy_object_frame(&two, "000000");
    copy_object_frame(&two, "000001");
    let c = two.join("calib/000001.txt");
    let text = std::fs::read_to_string(&c).unwrap();
    std::fs::write(&c, text.replace("R0_rect: 9.99", "R0_rect: 1.99")).unwrap();
    let ds = t.join("ds");
    fails(
        &[
            "dataset",
            "--data",
            two.to_str().unwrap(),
            "--out",
            ds.to_str().unwrap(),
            "--perturbations",
            "1",
            "--shard-size",
            "1",
        ],
        &["000001.txt", "R0_rect"],
    );
    let left: Vec<_> = std::fs::read_dir(&ds).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_closed_or_full_stdout_is_no_panic() {
    let t = TempDir::new("hostile-pipe");
    copy_object_frame(&t.0, ID);
    let fig = t.join("fig.png");
    // The reader goes away at once: the output is dropped, the work (the picture) completes,
    // and the exit status is the work's.
    let mut child = Command::new(eepnet_bin())
        .args(["register", "--data", t.s(), "--frame", ID, "--json"])
        .args(["--picture", fig.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(eepnet_io::rgb::read_image(&fig).is_ok());
    // A full disk behind stdout: an error that says so.
    let full = std::fs::File::create("/dev/full").unwrap();
    let out = Command::new(eepnet_bin())
        .args(["register", "--data", t.s(), "--frame", ID])
        .stdout(full)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("writing to stdout") && !err.contains("panicked"),
        "{err}"
    );
}

#[test]
fn model_metadata_is_range_checked() {
    use eepnet_host::run::network::ModelMetadata;
    let ok = ModelMetadata::parse(
        &[
            ("eepnet.stride", "4"),
            ("eepnet.dim", "64"),
            ("eepnet.config", "micro"),
        ],
        64,
        1024,
    )
    .unwrap();
    assert_eq!(
        (ok.stride, ok.dim, ok.config.as_str()),
        (4, Some(64), "micro")
    );
    for (k, v, says) in [
        ("eepnet.stride", "0", "expected 1 to 32"),
        ("eepnet.stride", "x", "not a whole number"),
        ("eepnet.stride", "3", "does not divide"),
        (
            "eepnet.stride",
            "18446744073709551616",
            "not a whole number",
        ),
        ("eepnet.dim", "0", "expected 1 to 1024"),
        ("eepnet.format", "eepnet-model-9", "reads eepnet-model-1"),
        ("eepnet.steps", "-1", "not a whole number"),
        ("eepnet.config", "a\u{1b}[2J", "printable"),
    ] {
        let e = ModelMetadata::parse(&[(k, v)], 64, 1024)
            .expect_err(k)
            .to_string();
        assert!(e.contains(k) && e.contains(says), "{k} = {v:?}: {e}");
    }
}

/// A setting the core refuses is a usage error (exit status 2) that names the flag, its value
/// and the core's rule; nothing runs. The rule is the core's own (`ConfigField::rule`), so the
/// message cannot drift from what the core checks.
#[test]
fn settings_the_core_refuses_name_their_flag() {
    use eepnet_core::pipeline::ConfigField as F;
    use eepnet_core::pose::ransac::RansacSetting as R;
    use eepnet_core::prior::PriorSetting as P;
    let t = TempDir::new("hostile-settings");
    copy_object_frame(&t.0, ID);
    let d = t.s();
    let cases: [(&[&str], &str, F); 7] = [
        (
            &["--threshold-px=-1"],
            "--threshold-px -1",
            F::Ransac(R::Threshold),
        ),
        (
            &["--sample-size", "3"],
            "--sample-size 3",
            F::Ransac(R::SampleSize),
        ),
        (
            &["--prosac-growth", "0"],
            "--prosac-growth 0",
            F::Ransac(R::Sampling),
        ),
        (
            &["--corridor-px", "100"],
            "--corridor-px 100",
            F::Prior(P::CorridorRadius),
        ),
        (
            &["--tilt-tolerance", "50"],
            "--tilt-tolerance 50",
            F::Prior(P::TiltTolerance),
        ),
        (
            &["--replace-factor", "0.5"],
            "--replace-factor 0.5",
            F::Prior(P::ReplaceFactor),
        ),
        (
            &["--window-width", "2000"],
            "--window-width 2000",
            F::WindowWidth,
        ),
    ];
    for (flags, says, field) in cases {
        let mut args = vec![
            "register",
            "--data",
            d,
            "--frame",
            ID,
            "--features",
            "oracle",
        ];
        args.extend_from_slice(flags);
        let out = run(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(
            err.contains(field.rule()),
            "{args:?}: {err} (rule {})",
            field.rule()
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}
