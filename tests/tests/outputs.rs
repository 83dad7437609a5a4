//! Outputs that never destroy what they land on, and a failed calibration that ships nothing
//! (issue 28). Every case runs the `eepnet` binary on a temporary directory built from the real
//! frames of `../shared/data/`: devices, FIFOs, links and the run's own inputs as outputs,
//! interrupted runs, output sets, frame names, bounds on counts, exit statuses, and the shared
//! checks of camera models and point fields. Device nodes are made with `mknod` when running as
//! root; otherwise those cases are skipped with a message.

mod common;

use common::{copy_object_frame, eepnet_bin, read_json, shared, write_pcd, TempDir};
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const ID: &str = "000000";

/// Runs `eepnet args` with a deadline (a hang is a failure).
fn run(args: &[&str]) -> Output {
    let child = Command::new(eepnet_bin())
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run eepnet");
    wait(child, args)
}

fn wait(mut child: std::process::Child, args: &[&str]) -> Output {
    let t0 = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if t0.elapsed() > Duration::from_secs(180) {
            let _ = child.kill();
            panic!("eepnet {args:?} hung (killed after 180 s)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs and checks the exit status; returns stderr.
fn status(args: &[&str], code: i32) -> String {
    let o = run(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(code), "eepnet {args:?}:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

/// Hidden temporary files (`.NAME.partial-...`) under `dir`, recursively.
fn partials(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in rd {
        let p = e.unwrap().path();
        if p.file_name()
            .unwrap()
            .to_string_lossy()
            .contains(".partial")
        {
            out.push(p.clone());
        }
        if p.is_dir() && !p.is_symlink() {
            out.extend(partials(&p));
        }
    }
    out
}

/// `mknod PATH c MAJOR MINOR`; `false` (with a message) when not permitted (not root).
fn mknod(p: &Path, major: u32, minor: u32) -> bool {
    let ok = Command::new("mknod")
        .arg(p)
        .args(["c", &major.to_string(), &minor.to_string()])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        eprintln!(
            "skipped: cannot mknod {} (not root?): the device-node cases need root",
            p.display()
        );
    }
    ok
}

fn is_char_device(p: &Path) -> bool {
    std::fs::symlink_metadata(p).is_ok_and(|m| m.file_type().is_char_device())
}

fn data_dir(t: &TempDir) -> (PathBuf, String) {
    let data = t.join("data");
    copy_object_frame(&data, ID);
    let s = data.to_str().unwrap().to_string();
    (data, s)
}

fn eval_json(d: &str, json: &str) -> Vec<String> {
    [
        "eval",
        "--data",
        d,
        "--perturbations",
        "1",
        "--threads",
        "1",
        "--json",
        json,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn devices_are_written_through_never_replaced() {
    let t = TempDir::new("out-dev");
    let (_, d) = data_dir(&t);
    let null = t.join("null");
    let full = t.join("full");
    if !(mknod(&null, 1, 3) && mknod(&full, 1, 7)) {
        return;
    }
    // /dev/null's twin takes the JSON and stays a device; exit 0.
    status(&strs(&eval_json(&d, null.to_str().unwrap())), 0);
    assert!(is_char_device(&null), "the null device was replaced");
    // /dev/full's twin: the write fails (no space), exit 1, and it is still a device.
    let err = status(&strs(&eval_json(&d, full.to_str().unwrap())), 1);
    assert!(err.contains("No space left"), "{err}");
    assert!(is_char_device(&full), "the full device was replaced");
    // record --out and register --picture on a device: the same.
    let args = [
        "record",
        "--data",
        &d,
        "--frame",
        ID,
        "--out",
        null.to_str().unwrap(),
    ];
    status(&args, 0);
    assert!(is_char_device(&null));
    assert!(partials(&t.0).is_empty(), "{:?}", partials(&t.0));
}

#[test]
fn fifos_and_stdout_are_written_through_and_links_followed() {
    let t = TempDir::new("out-fifo");
    let (_, d) = data_dir(&t);
    // A FIFO as --picture: the PNG comes out of the pipe; the FIFO stays a FIFO.
    let fifo = t.join("pic.fifo");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let f2 = fifo.clone();
    let reader = std::thread::spawn(move || std::fs::read(&f2).unwrap());
    let o = run(&[
        "register",
        "--data",
        &d,
        "--frame",
        ID,
        "--features",
        "oracle",
        "--picture",
        fifo.to_str().unwrap(),
    ]);
    assert!(
        matches!(o.status.code(), Some(0) | Some(3)),
        "{}",
        stderr(&o)
    );
    let png = reader.join().unwrap();
    assert!(png.starts_with(b"\x89PNG"), "{} bytes", png.len());
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());

    // `-`: the JSON alone on stdout (the report goes to stderr), and it parses.
    let o = run(&strs(&eval_json(&d, "-")));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("stdout is not the JSON alone ({e})"));
    assert!(j.is_object(), "{j}");
    assert!(stderr(&o).contains("json: -"), "{}", stderr(&o));

    // A symbolic link: its target gets the JSON, the link stays a link.
    let target = t.join("target.json");
    std::fs::write(&target, b"old").unwrap();
    let link = t.join("link.json");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    status(&strs(&eval_json(&d, link.to_str().unwrap())), 0);
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    let j: serde_json::Value = read_json(&target);
    assert!(j.is_object());
    assert!(partials(&t.0).is_empty(), "{:?}", partials(&t.0));
}

#[test]
fn outputs_never_overwrite_the_runs_inputs() {
    let t = TempDir::new("out-inputs");
    let (data, d) = data_dir(&t);
    let calib = data.join("calib/000000.txt");
    let png = data.join("image_2/000000.png");
    let before = (std::fs::read(&calib).unwrap(), std::fs::read(&png).unwrap());
    let err = status(&strs(&eval_json(&d, calib.to_str().unwrap())), 1);
    assert!(
        err.contains("000000.txt") && err.contains("one of this run's inputs"),
        "{err}"
    );
    let err = status(
        &[
            "register",
            "--data",
            &d,
            "--frame",
            ID,
            "--features",
            "oracle",
            "--picture",
            png.to_str().unwrap(),
        ],
        1,
    );
    assert!(err.contains("one of this run's inputs"), "{err}");
    // Through a hard link too (same device and inode).
    let hard = t.join("hard.png");
    std::fs::hard_link(&png, &hard).unwrap();
    let err = status(
        &[
            "register",
            "--data",
            &d,
            "--frame",
            ID,
            "--features",
            "oracle",
            "--picture",
            hard.to_str().unwrap(),
        ],
        1,
    );
    assert!(err.contains("one of this run's inputs"), "{err}");
    assert_eq!(
        (std::fs::read(&calib).unwrap(), std::fs::read(&png).unwrap()),
        before
    );
    // calibrate: --out the dataset itself is refused before anything is written.
    let err = status(
        &[
            "calibrate",
            "--data",
            &d,
            "--features",
            "oracle",
            "--out",
            &d,
        ],
        1,
    );
    assert!(err.contains("--out"), "{err}");
    assert_eq!(std::fs::read(&calib).unwrap(), before.0);
    assert!(partials(&t.0).is_empty(), "{:?}", partials(&t.0));
}

/// Sends `sig` to a `synth` run once its temporary set exists; returns the exit status.
fn interrupt_synth(out: &Path, sig: &str) -> Option<i32> {
    let child = Command::new(eepnet_bin())
        .args(["synth", "--out", out.to_str().unwrap(), "--frames", "400"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let parent = out.parent().unwrap();
    let t0 = Instant::now();
    // Wait for a frame inside the temporary set, so the signal lands in the middle.
    loop {
        let inside = partials(parent)
            .iter()
            .any(|p| p.join("calib/000000.txt").exists());
        if inside || t0.elapsed() > Duration::from_secs(60) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let st = Command::new("kill")
        .args([&format!("-{sig}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    wait(child, &["synth"]).status.code()
}

#[test]
fn output_sets_are_swapped_whole_and_interrupts_leave_the_previous_set() {
    let t = TempDir::new("out-sets");
    let out = t.join("synth");
    // First set: 2 frames.
    status(
        &["synth", "--out", out.to_str().unwrap(), "--frames", "2"],
        0,
    );
    assert!(out.join("synth.json").is_file());
    let calib1 = std::fs::read(out.join("calib/000001.txt")).unwrap();
    // A second, smaller set replaces it whole: frame 1 is gone.
    status(
        &["synth", "--out", out.to_str().unwrap(), "--frames", "1"],
        0,
    );
    assert!(!out.join("calib/000001.txt").exists());
    assert!(out.join("calib/000000.txt").is_file());
    status(
        &["synth", "--out", out.to_str().unwrap(), "--frames", "2"],
        0,
    );
    // SIGTERM and SIGINT in the middle of a run: 143 and 130, the previous set as it was, no
    // temporary folder left.
    for (sig, code) in [("TERM", 143), ("INT", 130)] {
        assert_eq!(interrupt_synth(&out, sig), Some(code), "SIG{sig}");
        assert!(partials(&t.0).is_empty(), "{:?}", partials(&t.0));
        assert_eq!(
            std::fs::read(out.join("calib/000001.txt")).unwrap(),
            calib1,
            "SIG{sig}"
        );
        assert!(out.join("synth.json").is_file());
        assert!(!out.join("calib/000002.txt").exists());
    }
    // A directory with files of its own is not replaced.
    let mine = t.join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("thesis.tex"), b"mine").unwrap();
    let err = status(
        &["synth", "--out", mine.to_str().unwrap(), "--frames", "1"],
        1,
    );
    assert!(err.contains("thesis.tex"), "{err}");
    assert_eq!(std::fs::read(mine.join("thesis.tex")).unwrap(), b"mine");
}

fn calibrate(d: &str, out: &Path, extra: &[&str]) -> Output {
    let mut a = vec![
        "calibrate",
        "--data",
        d,
        "--features",
        "oracle",
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    run(&a)
}

const DEPLOYABLE: [&str; 4] = [
    "calibration.urdf",
    "calibration.yaml",
    "tf.txt",
    "kitti_calib.txt",
];

fn drive() -> PathBuf {
    shared("kitti_raw/2011_09_26/2011_09_26_drive_0005_sync")
}

#[test]
fn a_failed_calibration_ships_nothing_deployable_and_a_doubtful_one_says_so() {
    let t = TempDir::new("out-calib");
    let d = drive();
    let d = d.to_str().unwrap();
    // Two frames with oracle features: a pooled estimate, but too few frames to agree: doubtful.
    let out = t.join("doubtful");
    let o = calibrate(d, &out, &["--frames", "0,13"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cal = read_json(&out.join("calibration.json"));
    assert_eq!(cal["verdict"], "doubtful", "{}", cal["quality"]);
    for f in DEPLOYABLE {
        let text = std::fs::read_to_string(out.join(f)).unwrap();
        assert!(text.contains("verdict: doubtful"), "{f}:\n{text}");
    }
    // The commented files still read back: KITTI by the project's reader, URDF as XML, YAML.
    eepnet_io::kitti::KittiCalib::parse(
        &std::fs::read_to_string(out.join("kitti_calib.txt")).unwrap(),
    )
    .unwrap();
    let urdf = std::fs::read_to_string(out.join("calibration.urdf")).unwrap();
    assert_eq!(
        xml_attr(&urdf, "parent", "link").as_deref(),
        Some("velodyne")
    );
    let y = yaml_rust2::YamlLoader::load_from_str(
        &std::fs::read_to_string(out.join("calibration.yaml")).unwrap(),
    )
    .unwrap();
    assert!(y[0]["velodyne"]["camera"]["x"].as_f64().is_some(), "{y:?}");

    // A threshold of a hundredth of a pixel: the pooled estimate has almost no inliers: failed,
    // exit 3, only calibration.json (verdict and why) and the overlays.
    let out = t.join("failed");
    let o = calibrate(d, &out, &["--frames", "0,13", "--threshold-px", "0.01"]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let cal = read_json(&out.join("calibration.json"));
    assert_eq!(cal["verdict"], "failed");
    assert!(!cal["why"].as_str().unwrap().is_empty(), "{cal}");
    for f in DEPLOYABLE {
        assert!(
            !out.join(f).exists(),
            "{f} written for a failed calibration"
        );
    }
    assert!(partials(&t.0).is_empty(), "{:?}", partials(&t.0));

    // Flags are checked before --out is created.
    let out = t.join("never");
    for (extra, code) in [
        (["--pool-iterations", "0"], 2),
        (["--pool-iterations", "4294967295"], 2),
        (["--max-frames", "0"], 2),
        (["--lidar-frame", "velo\"<&"], 2),
        (["--camera-frame", ""], 2),
        (["--max-dt-ms", "nan"], 1),
    ] {
        let o = calibrate(d, &out, &extra);
        assert_eq!(o.status.code(), Some(code), "{extra:?}: {}", stderr(&o));
        assert!(!out.exists(), "{extra:?} created --out");
    }
    let o = calibrate(d, &out, &["--lidar-frame", "velo\"<&"]);
    assert!(stderr(&o).contains("velo\\\"<&"), "{}", stderr(&o));
    assert!(partials(&t.0).is_empty(), "{:?}", partials(&t.0));
}

/// The value of attribute `attr` of the first element `elem` of `xml`, read by an XML parser.
fn xml_attr(xml: &str, elem: &str, attr: &str) -> Option<String> {
    use quick_xml::events::Event;
    let mut r = quick_xml::Reader::from_str(xml);
    loop {
        match r.read_event().expect("well-formed XML") {
            Event::Start(e) | Event::Empty(e) if e.name().as_ref() == elem.as_bytes() => {
                let a = e.try_get_attribute(attr).unwrap()?;
                return Some(a.unescape_value().unwrap().into_owned());
            }
            Event::Eof => return None,
            _ => {}
        }
    }
}

#[test]
fn frame_names_are_escaped_by_the_writers_and_read_back() {
    use eepnet_core::Pose;
    use eepnet_host::run::calibrate::{check_frame_name, Outputs};
    // The library writers escape what they are given: XML attributes, YAML keys.
    for (l, c) in [
        ("velo\"<&>'", "cam\nera: {x: 1}"),
        ("a]]>--b", "# c"),
        ("velodyne", "camera_optical/link"),
    ] {
        let o = Outputs {
            t_lidar_to_camera: Pose::identity(),
            lidar_frame: l.into(),
            camera_frame: c.into(),
            note: Some("verdict: doubtful (a <note> -- with \"quotes\"\nand a newline)".into()),
        };
        let urdf = o.urdf().unwrap();
        assert_eq!(
            xml_attr(&urdf, "parent", "link").as_deref(),
            Some(l),
            "{urdf}"
        );
        assert_eq!(
            xml_attr(&urdf, "child", "link").as_deref(),
            Some(c),
            "{urdf}"
        );
        let y = yaml_rust2::YamlLoader::load_from_str(&o.autoware_yaml().unwrap()).unwrap();
        let h = y[0].as_hash().unwrap();
        assert_eq!(h.len(), 1, "{y:?}");
        assert_eq!(y[0][l][c]["z"].as_f64(), Some(0.0), "{y:?}");
        // tf.txt has no escape: it refuses such names.
        assert_eq!(
            o.tf_line().is_ok(),
            check_frame_name(l, "l", "--lidar-frame").is_ok()
                && check_frame_name(c, "c", "--camera-frame").is_ok()
        );
    }
    let e = check_frame_name("velo<", "the sweeps' header.frame_id", "--lidar-frame")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("\"velo<\"") && e.contains("--lidar-frame"),
        "{e}"
    );
    assert!(check_frame_name("", "x", "--lidar-frame").is_err());
    assert!(check_frame_name("base_link/velodyne_1", "x", "--lidar-frame").is_ok());
}

#[test]
fn counts_have_bounds_stated_in_help_and_error() {
    for (args, bound) in [
        (vec!["pose-demo", "--matches", "4294967295"], "100000"),
        (
            vec!["pose-demo", "--max-iterations", "4294967295"],
            "100000",
        ),
        (vec!["match-bench", "--n-r", "100000000"], "8192"),
        (vec!["match-bench", "--dim", "100000"], "256"),
        (vec!["match-bench", "--repeats", "1000000"], "100"),
        (
            vec![
                "register",
                "--data",
                ".",
                "--frame",
                ID,
                "--max-iterations",
                "4294967295",
            ],
            "100000",
        ),
        (
            vec![
                "calibrate",
                "--data",
                ".",
                "--out",
                "x",
                "--pool-iterations",
                "4294967295",
            ],
            "200000",
        ),
        (
            vec![
                "calibrate",
                "--data",
                ".",
                "--out",
                "x",
                "--window-edges",
                "99999999",
            ],
            "20000",
        ),
    ] {
        let err = status(&args, 2);
        assert!(err.contains(bound), "{args:?}: {err}");
        let help = run(&[args[0], "--help"]);
        assert_eq!(help.status.code(), Some(0));
        let help = String::from_utf8_lossy(&help.stdout).replace(['\n', ' '], "");
        assert!(
            help.contains(bound),
            "{}: --help does not say {bound}",
            args[0]
        );
    }
}

#[test]
fn exit_statuses_are_distinct() {
    let t = TempDir::new("out-exit");
    let (data, d) = data_dir(&t);
    // 2: usage.
    status(&["register", "--no-such-flag"], 2);
    status(&["register", "--data", &d], 2);
    // 1: bad input.
    status(&["register", "--data", &d, "--frame", "000009"], 1);
    // 3: no pose (a black image has no camera edges).
    image::RgbImage::from_pixel(1224, 370, image::Rgb([0, 0, 0]))
        .save(data.join("image_2/000000.png"))
        .unwrap();
    let err = status(
        &[
            "register",
            "--data",
            &d,
            "--frame",
            ID,
            "--features",
            "oracle",
        ],
        3,
    );
    assert!(err.starts_with("no pose: "), "{err}");
    // 0: help.
    status(&["--help"], 0);
}

/// A PCD directory (the real `pcd_ring` frame) whose sweep is `pcd` and intrinsics `intr`.
fn pcd_dir(t: &TempDir, pcd: &[u8], intr: Option<&str>) -> String {
    let src = shared("pcd_ring");
    let d = t.join("pcd");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::copy(src.join("calib.png"), d.join("calib.png")).unwrap();
    let i = d.join("center_camera-intrinsic.json");
    match intr {
        Some(text) => std::fs::write(&i, text).unwrap(),
        None => {
            std::fs::copy(src.join("center_camera-intrinsic.json"), &i).unwrap();
        }
    }
    std::fs::copy(
        src.join("top_center_lidar-to-center_camera-extrinsic.json"),
        d.join("top_center_lidar-to-center_camera-extrinsic.json"),
    )
    .unwrap();
    std::fs::write(d.join("calib.pcd"), pcd).unwrap();
    d.to_str().unwrap().to_string()
}

#[test]
fn readers_share_the_checks_of_camera_models_and_point_fields() {
    let real = eepnet_io::pcd::read_pcd(&shared("pcd_ring/calib.pcd")).unwrap();
    let rings = real.rings.clone().unwrap();
    let pcd = write_pcd(&real.points, &rings, "binary");
    // No intensity field: refused, unless --no-intensity (then a warning says the cost).
    let text = String::from_utf8_lossy(&pcd[..200]).into_owned();
    assert!(text.contains("FIELDS x y z intensity ring"));
    let no_i = {
        let mut v = pcd.clone();
        let at = v.windows(9).position(|w| w == b"intensity").unwrap();
        v[at..at + 9].copy_from_slice(b"noise_val");
        v
    };
    let t = TempDir::new("out-pcd");
    let d = pcd_dir(&t, &no_i, None);
    let reg = [
        "register",
        "--data",
        d.as_str(),
        "--frame",
        "calib",
        "--features",
        "oracle",
    ];
    let err = status(&reg, 1);
    assert!(
        err.contains("no intensity field") && err.contains("--no-intensity"),
        "{err}"
    );
    let mut with = reg.to_vec();
    with.push("--no-intensity");
    let o = run(&with);
    assert!(
        matches!(o.status.code(), Some(0) | Some(3)),
        "{}",
        stderr(&o)
    );
    assert!(
        stderr(&o).contains("--no-intensity: the reflectance map is flat"),
        "{}",
        stderr(&o)
    );
    // Duplicate field names and COUNT 0.
    let dup = {
        let at = pcd.windows(5).position(|w| w == b"ring\n").unwrap();
        let mut v = pcd[..at].to_vec();
        v.extend_from_slice(b"x\n");
        v.extend_from_slice(&pcd[at + 5..]);
        v
    };
    let t2 = TempDir::new("out-pcd-dup");
    let d2 = pcd_dir(&t2, &dup, None);
    let err = status(&["register", "--data", &d2, "--frame", "calib"], 1);
    assert!(err.contains("appears twice"), "{err}");
    // A JSON camera matrix with skew or K[2][2] != 1, or 3 distortion coefficients.
    for (intr, says) in [
        (r#"{"K": [1000, 5, 960, 0, 1000, 600, 0, 0, 1]}"#, "skew"),
        (r#"{"K": [1000, 0, 960, 0, 1000, 600, 0, 0, 2]}"#, "K[2][2]"),
        (
            r#"{"K": [1000, 0, 960, 0, 1000, 600, 0, 0, 1], "D": [0.1, 0.01, 0.001]}"#,
            "3 distortion coefficients",
        ),
    ] {
        let t3 = TempDir::new("out-pcd-k");
        let d3 = pcd_dir(&t3, &pcd, Some(intr));
        let err = status(&["register", "--data", &d3, "--frame", "calib"], 1);
        assert!(err.contains(says), "{intr}: {err}");
    }
}

use eepnet_io::ros::cdr::CdrWriter as Cdr;

/// A one-point PointCloud2 with the fields `(name, offset, count)` (float32 each).
fn cloud(fields: &[(&str, u32, u32)]) -> Vec<u8> {
    let mut w = Cdr::new();
    w.u32(1).u32(0).string("velodyne").u32(1).u32(1);
    w.u32(fields.len() as u32);
    for (n, off, count) in fields {
        w.string(n).u32(*off).u8(7).u32(*count);
    }
    w.u8(0).u32(16).u32(16);
    let mut data = Vec::new();
    for v in [5.0f32, 1.0, 0.5, 0.3] {
        data.extend_from_slice(&v.to_le_bytes());
    }
    w.bytes(&data);
    w.0
}

fn camera_info(d: &[f64], k: [f64; 9]) -> eepnet_io::ros::cdr::CameraInfo {
    let mut w = Cdr::new();
    w.u32(1).u32(0).string("camera").u32(370).u32(1224);
    w.string("plumb_bob");
    w.u32(d.len() as u32);
    for v in d {
        w.f64(*v);
    }
    for v in k {
        w.f64(v);
    }
    for v in [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] {
        w.f64(v);
    }
    for v in [
        k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
    ] {
        w.f64(v);
    }
    w.u32(0).u32(0);
    eepnet_io::ros::cdr::read_camera_info(&w.0).unwrap()
}

#[test]
fn bag_messages_get_the_same_checks() {
    use eepnet_io::ros::camera_model;
    use eepnet_io::ros::cdr::{read_compressed_image, read_point_cloud};
    let xyzi = [("x", 0, 1), ("y", 4, 1), ("z", 8, 1), ("intensity", 12, 1)];
    let c = read_point_cloud(&cloud(&xyzi)).unwrap();
    assert_eq!(c.points.len(), 1);
    let e = read_point_cloud(&cloud(&[
        ("x", 0, 1),
        ("y", 4, 0),
        ("z", 8, 1),
        ("intensity", 12, 1),
    ]))
    .unwrap_err()
    .to_string();
    assert!(e.contains("`y` has count 0"), "{e}");
    let e = read_point_cloud(&cloud(&[
        ("x", 0, 1),
        ("y", 4, 1),
        ("z", 8, 1),
        ("x", 12, 1),
    ]))
    .unwrap_err()
    .to_string();
    assert!(e.contains("`x` appears twice"), "{e}");
    let e = read_point_cloud(&cloud(&[("x", 0, 1), ("y", 4, 1), ("z", 8, 1)]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no intensity field") && e.contains("--no-intensity"),
        "{e}"
    );

    let k = [700.0, 0.0, 600.0, 0.0, 700.0, 180.0, 0.0, 0.0, 1.0];
    assert!(camera_model(&camera_info(&[0.0; 5], k), false).is_ok());
    let mut skew = k;
    skew[1] = 2.0;
    let e = camera_model(&camera_info(&[0.0; 5], skew), false).unwrap_err();
    assert!(format!("{e:#}").contains("skew"), "{e:#}");
    let mut k22 = k;
    k22[8] = 0.5;
    let e = camera_model(&camera_info(&[0.0; 5], k22), false).unwrap_err();
    assert!(format!("{e:#}").contains("K[2][2]"), "{e:#}");
    let e = camera_model(&camera_info(&[0.1, 0.01, 0.001], k), false).unwrap_err();
    assert!(
        format!("{e:#}").contains("3 distortion coefficients"),
        "{e:#}"
    );

    // A JPEG cut in half is refused; the whole one decodes.
    let img = image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([x as u8 * 4, y as u8 * 5, 90]));
    let mut jpg = std::io::Cursor::new(Vec::new());
    img.write_to(&mut jpg, image::ImageFormat::Jpeg).unwrap();
    let jpg = jpg.into_inner();
    let msg = |b: &[u8]| {
        let mut w = Cdr::new();
        w.u32(1).u32(0).string("camera").string("jpeg").bytes(b);
        w.0
    };
    assert_eq!(read_compressed_image(&msg(&jpg)).unwrap().image.width, 64);
    let e = read_compressed_image(&msg(&jpg[..jpg.len() / 2]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut off"), "{e}");
}
