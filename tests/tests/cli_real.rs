//! The `eepnet` binary on all real frames with oracle features: `register` on every frame of
//! `../shared/data/kitti` as recorded (and one perturbed), on the raw drive and on the PCD sweep,
//! and `eval` with K = 1 over the 28 KITTI frames. Error bounds leave room over what was
//! measured: the 28 frames as recorded gave RRE at most 0.46 deg (median 0.135), RTE at most
//! 0.073 m; perturbed cases stay within the bounds of tests/tests/oracle_real.rs. About 20 s in
//! the dev profile on two shared cores, most of it the 28 + 1 `register` runs and `eval`.

mod common;

use common::{eepnet, last_json, read_json, shared, TempDir};

/// A JSON array of numbers.
fn f64s(v: &serde_json::Value) -> Vec<f64> {
    let a = v.as_array().unwrap_or_else(|| panic!("not an array: {v}"));
    a.iter().map(|x| x.as_f64().unwrap()).collect()
}

fn register_ok(data: &str, frame: &str, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "register",
        "--data",
        data,
        "--frame",
        frame,
        "--json",
        "--features",
        "oracle",
    ];
    args.extend_from_slice(extra);
    let out = eepnet(&args);
    assert!(
        out.status.success(),
        "{frame}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = last_json(&out);
    for key in ["rre_deg", "rte_m", "inliers", "matches", "timings_ms"] {
        assert!(!j[key].is_null(), "{frame}: no {key} in {j}");
    }
    assert_eq!(j["pose"].as_array().map(Vec::len), Some(16));
    assert_eq!(j["gt_pose"].as_array().map(Vec::len), Some(16));
    assert!(j["rre_deg"].as_f64().unwrap() < 1.5, "{frame}: {j}");
    assert!(j["rte_m"].as_f64().unwrap() < 0.3, "{frame}: {j}");
    j
}

#[test]
fn register_every_kitti_frame_as_recorded() {
    let dir = shared("kitti");
    let ids = eepnet_io::kitti::frame_ids(&dir).unwrap();
    assert_eq!(ids.len(), 28);
    let d = dir.to_str().unwrap();
    // Two at a time: the binary is single-threaded per frame.
    std::thread::scope(|s| {
        for half in ids.chunks(14) {
            s.spawn(move || half.iter().for_each(|id| drop(register_ok(d, id, &[]))));
        }
    });
    let j = register_ok(d, "000010", &["--perturb-seed", "42"]);
    assert_eq!(j["perturb_seed"].as_u64(), Some(42));
}

#[test]
fn register_raw_drive_and_pcd_sweep() {
    let raw = shared("kitti_raw");
    register_ok(raw.to_str().unwrap(), "0000000152", &[]);
    let pcd = shared("pcd_ring");
    let t = TempDir::new("cli-pcd");
    let pic = t.join("fig.png");
    let j = register_ok(
        pcd.to_str().unwrap(),
        "calib",
        &["--perturb-seed", "1", "--picture", pic.to_str().unwrap()],
    );
    assert_eq!(j["ring_field"], true);
    let fig = image::open(&pic).unwrap();
    // Input, estimate, ground truth, 6 px apart.
    assert_eq!((fig.width(), fig.height()), (1920, 3 * 1206));
}

#[test]
fn dataset_reads_every_layout_eval_reads() {
    // A PCD sweep with a ring field: `dataset` used to read only the KITTI object layout.
    let t = TempDir::new("cli-dataset-pcd");
    let out = t.join("ds");
    let o = eepnet(&[
        "dataset",
        "--data",
        shared("pcd_ring").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--perturbations",
        "2",
        "--seed",
        "4",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: serde_json::Value = read_json(&out.join("manifest.json"));
    let samples = m["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 2);
    assert!(samples.iter().all(|s| s["frame"] == "calib"), "{m}");
    assert!(out.join(m["shards"][0].as_str().unwrap()).is_file());
}

#[test]
fn eval_over_the_kitti_frames() {
    let t = TempDir::new("cli-eval");
    let json = t.join("eval.json");
    let out = eepnet(&[
        "eval",
        "--data",
        shared("kitti").to_str().unwrap(),
        "--perturbations",
        "1",
        "--seed",
        "3",
        "--features",
        "oracle",
        "--json",
        json.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("| EEPNet-rs (oracle)"), "{text}");
    let j: serde_json::Value = read_json(&json);
    assert_eq!(j["cases"].as_u64(), Some(28));
    assert_eq!(j["seed"].as_u64(), Some(3));
    assert_eq!(j["acc"].as_f64(), Some(1.0), "{}", j["acc"]);
    // 28 of 28: the Wilson 95 % interval is 0.879 .. 1.
    let ci = &j["acc_ci95"];
    assert!((ci[0].as_f64().unwrap() - 0.879).abs() < 1e-3, "{ci}");
    assert!((ci[1].as_f64().unwrap() - 1.0).abs() < 1e-9, "{ci}");
    assert!(
        text.contains("Acc 100.00 % of 28 cases, 95 % interval 87.9 .. 100.0 %"),
        "{text}"
    );
    assert_eq!(j["bad_rate"].as_f64(), Some(0.0));
    // The geometry-first defaults: PROSAC with T_N equal to the 500-iteration cap
    // (`--pipeline paper`: 2000, checked in eval_defaults_to_the_built_in_model_and_its_window).
    let r = &j["ransac"];
    assert_eq!(r["max_iterations"].as_u64(), Some(500), "{r}");
    assert_eq!(r["sampling"]["kind"], "prosac", "{r}");
    assert_eq!(r["sampling"]["growth_samples"].as_u64(), Some(500), "{r}");
    assert!(j["rre_mean"].as_f64().unwrap() < 0.5 && j["rte_mean"].as_f64().unwrap() < 0.1);
    // The rotation error about the camera's axes: a rotation vector whose norm is the
    // geodesic error, and its medians, small with oracle features and printed.
    for c in j["per_case"].as_array().unwrap() {
        let v = f64s(&c["rotation_error_camera_deg"]);
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let geo = c["geodesic_deg"].as_f64().unwrap();
        assert!(
            (norm - geo).abs() < 1e-6 * geo.max(1.0),
            "{v:?} against {geo}"
        );
    }
    let axes = &j["rotation_axes"];
    for k in ["pitch_median_deg", "azimuth_median_deg", "roll_median_deg"] {
        assert!((0.0..0.5).contains(&axes[k].as_f64().unwrap()), "{axes}");
    }
    assert!(
        text.contains("rotation error about the camera's axes, median |deg|: pitch "),
        "{text}"
    );
    // Oracle features: about half the correspondences are true (52.8 % on frame 000000); a
    // broken ground truth or count would give 0.
    let true_share = j["true_share"].as_f64().unwrap();
    assert!((0.3..=1.0).contains(&true_share), "true_share {true_share}");
    let cases = j["per_case"].as_array().unwrap();
    assert!(cases
        .iter()
        .all(|c| c["true_correspondences"].as_u64().unwrap() <= c["matches"].as_u64().unwrap()));
    assert_eq!(cases[0]["seed"].as_u64(), Some(3));
    assert_eq!(cases[27]["seed"].as_u64(), Some(30));
    // Case seeds repeat through `register`.
    let c = &cases[5];
    let r = register_ok(
        shared("kitti").to_str().unwrap(),
        c["frame"].as_str().unwrap(),
        &["--perturb-seed", &c["seed"].to_string()],
    );
    assert_eq!(r["rre_deg"].as_f64(), c["rre_deg"].as_f64());
}

/// With no `--features` or `--window`, `eval` runs the shipped model (the copy built into the
/// binary, with no `$EEPNET_MODEL` and run from a directory with no source tree) and its window,
/// and `--pipeline paper` drops the window.
#[test]
fn eval_defaults_to_the_built_in_model_and_its_window() {
    let t = TempDir::new("cli-eval-defaults");
    let kitti = std::fs::canonicalize(shared("kitti")).unwrap();
    let run = |extra: &[&str]| {
        let out = std::process::Command::new(common::eepnet_bin())
            .args(["eval", "--data", kitti.to_str().unwrap(), "--frames", "2"])
            .args([
                "--perturbations",
                "1",
                "--threads",
                "1",
                "--json",
                "eval.json",
            ])
            .args(extra)
            .current_dir(&t.0)
            .env_remove("EEPNET_MODEL")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        read_json(&t.join("eval.json"))
    };
    let j = run(&[]);
    assert_eq!(j["features"], "model", "{}", j["features"]);
    assert_eq!(j["pipeline"], "geometry", "{}", j["pipeline"]);
    let cases = j["per_case"].as_array().unwrap();
    assert_eq!(cases.len(), 2);
    assert!(cases.iter().all(|c| c["window"]["mode"] == "model"), "{j}");
    assert_eq!(j["ransac"]["max_iterations"].as_u64(), Some(500));
    // The hypotheses' summary: the cases with a prior, and shares that add up.
    let h = &j["hypotheses"];
    assert_eq!(h["cases"].as_u64(), Some(2), "{h}");
    let f = |k: &str| h[k].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&f("tested")), "{h}");
    assert!(f("runner_up") + f("dense") <= 1.0 + 1e-9, "{h}");
    let weak = cases
        .iter()
        .filter(|c| !c["prior"]["chosen_hypothesis"].is_null())
        .count();
    assert!((f("tested") - weak as f64 / 2.0).abs() < 1e-9, "{h}");
    // The paper's pipeline: no window, and the paper's 2000-iteration cap.
    let j = run(&["--pipeline", "paper"]);
    let cases = j["per_case"].as_array().unwrap();
    assert!(cases.iter().all(|c| c["window"]["mode"] != "model"), "{j}");
    assert_eq!(j["ransac"]["max_iterations"].as_u64(), Some(2000));
    assert_eq!(
        j["ransac"]["sampling"]["growth_samples"].as_u64(),
        Some(2000)
    );
    // A flag overrides either.
    let j = run(&["--max-iterations", "300"]);
    assert_eq!(j["ransac"]["max_iterations"].as_u64(), Some(300));
    assert_eq!(
        j["ransac"]["sampling"]["growth_samples"].as_u64(),
        Some(300)
    );
}

/// Writes one synthetic frame (seed 31) into `out` with the extra `synth` flags.
fn synth_one(out: &std::path::Path, extra: &[&str]) {
    let mut args = vec!["synth", "--out", out.to_str().unwrap(), "--frames", "1"];
    args.extend_from_slice(&["--seed", "31"]);
    args.extend_from_slice(extra);
    let o = eepnet(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `synth --lidar` writes other sensors (16 and 128 rings), and `--map-rows` gives the map one row
/// a ring: both register with oracle features.
#[test]
fn other_lidars_register_with_their_map_rows() {
    let t = TempDir::new("cli-lidars");
    for (lidar, rows) in [("os128", "128"), ("vlp16", "16")] {
        let out = t.join(lidar);
        synth_one(&out, &["--lidar", lidar]);
        let mark: serde_json::Value = read_json(&out.join("synth.json"));
        assert_eq!(mark["lidar"], lidar);
        assert_eq!(mark["rings"].as_u64().unwrap().to_string(), rows);
        let j = register_ok(
            out.to_str().unwrap(),
            "000000",
            &["--map-rows", rows, "--perturb-seed", "3"],
        );
        assert!(j["rre_deg"].as_f64().unwrap() < 1.5, "{lidar}: {j}");
    }
}

/// A camera pitched 8 deg and rolled -4 deg breaks the level assumption: the prior says it is
/// doubtful (its edges stand below chance there), in the JSON and in the text; on a real KITTI
/// frame it does not.
#[test]
fn a_pitched_camera_makes_the_level_prior_say_it_is_doubtful() {
    let t = TempDir::new("cli-pitched");
    let out = t.join("pitched");
    synth_one(&out, &["--rig-pitch-deg", "8", "--rig-roll-deg=-4"]);
    let run = |data: &str, frame: &str| {
        let o = eepnet(&[
            "register",
            "--data",
            data,
            "--frame",
            frame,
            "--perturb-seed",
            "1",
            "--json",
        ]);
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        (last_json(&o), text)
    };
    let (j, text) = run(out.to_str().unwrap(), "000000");
    assert_eq!(j["prior"]["level_doubtful"], true, "{j}");
    assert!(j["prior"]["standing"].as_f64().unwrap() < 1.0, "{j}");
    assert!(text.contains("doubtful: the edges stand only"), "{text}");
    let (j, text) = run(shared("kitti").to_str().unwrap(), "000000");
    assert_eq!(j["prior"]["level_doubtful"], false, "{j}");
    assert!(!text.contains("doubtful:"), "{text}");
}

/// `synth`'s sensor and camera values out of range are usage errors that name the flag, and
/// nothing is written.
#[test]
fn synth_refuses_sensor_and_camera_values_out_of_range() {
    let t = TempDir::new("cli-synth-bounds");
    let out = t.join("never");
    for (flag, value) in [
        ("--focal-scale", "9"),
        ("--image-width", "10"),
        ("--image-height", "5000"),
        ("--intensity-scale", "0"),
    ] {
        let o = eepnet(&["synth", "--out", out.to_str().unwrap(), flag, value]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}: {err}");
        assert!(err.contains(flag), "{flag} {value}: {err}");
        assert!(!out.exists(), "{flag} {value}: something was written");
    }
    let o = eepnet(&["synth", "--out", out.to_str().unwrap(), "--lidar", "hdl16"]);
    assert_eq!(o.status.code(), Some(2));
}

/// With no clear winner, the runners-up of the azimuth search are tested too: on a validation
/// frame whose best edge score looks 12.9 deg off (`kitti_raw` 0000000071, perturbation 60), the
/// second hypothesis (0.2 deg off) carries the higher merit and the frame registers; with the
/// estimate alone (`--hypotheses 1`) it does not. The hypothesis that went on is the one of the
/// highest merit among those tested.
#[test]
fn a_runner_up_azimuth_rescues_a_wrong_estimate() {
    let data = shared("kitti_raw");
    let run = |extra: &[&str]| {
        let mut args = vec!["register", "--data", data.to_str().unwrap()];
        args.extend_from_slice(&["--frame", "0000000071"]);
        args.extend_from_slice(&["--perturb-seed", "60", "--json"]);
        args.extend_from_slice(extra);
        let out = eepnet(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        last_json(&out)
    };
    let j = run(&[]);
    let prior = &j["prior"];
    let tested: Vec<&serde_json::Value> = prior["hypotheses"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|h| !h.is_null())
        .collect();
    assert_eq!(tested.len(), 3, "{prior}");
    let merit = |h: &serde_json::Value| h["merit"].as_f64().unwrap();
    let chosen = prior["chosen_hypothesis"].as_u64().unwrap() as usize;
    assert_eq!(chosen, 1, "{prior}");
    let best_other = tested
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != chosen)
        .map(|(_, h)| merit(h))
        .chain(
            prior["dense_hypothesis"]
                .as_object()
                .map(|_| merit(&prior["dense_hypothesis"])),
        )
        .fold(0.0, f64::max);
    assert!(merit(tested[chosen]) > best_other, "{prior}");
    assert!(
        prior["psi_error_deg"].as_f64().unwrap().abs() < 1.0,
        "{prior}"
    );
    assert!(j["rre_deg"].as_f64().unwrap() < 5.0, "{j}");
    assert!(j["rte_m"].as_f64().unwrap() < 2.0, "{j}");
    // The estimate alone looks the wrong way.
    let j = run(&["--hypotheses", "1"]);
    assert!(j["rre_deg"].as_f64().unwrap() > 5.0, "{j}");
    assert!(j["prior"]["psi_error_deg"].as_f64().unwrap().abs() > 10.0);
}

/// `register --prior FILE`: a nominal extrinsic instead of the level prior's search. The true
/// one is kept as it is; one turned 1 deg in azimuth (and 0.5 deg in pitch, 0.1 m off) is turned
/// back within `--prior-deg` and ends nearer the truth than it started (KITTI 000000 as
/// recorded: 1.50 -> 1.00 deg measured). With `--perturb-seed` or `--pipeline paper` it is a
/// usage error (exit 2), and a file that is not an extrinsic is an error naming the file.
#[test]
fn a_nominal_extrinsic_is_the_prior_and_is_turned_within_its_tolerance() {
    let t = TempDir::new("cli-nominal");
    let kitti = shared("kitti");
    let data = kitti.to_str().unwrap();
    let truth = register_ok(data, "000000", &[]);
    let gt = f64s(&truth["gt_pose"]);
    let write = |name: &str, m: &[f64]| {
        let text: Vec<String> = m.iter().map(|v| format!("{v:.12}")).collect();
        let p = t.join(name);
        std::fs::write(&p, text.join(" ")).unwrap();
        p
    };
    let run = |prior: &std::path::Path, extra: &[&str]| {
        let mut args = vec!["register", "--data", data, "--frame", "000000", "--json"];
        args.extend_from_slice(&["--prior", prior.to_str().unwrap()]);
        args.extend_from_slice(extra);
        eepnet(&args)
    };
    let exact = write("exact.txt", &gt);
    let out = run(&exact, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("the nominal extrinsic of --prior"));
    let j = last_json(&out);
    assert!(j["rre_deg"].as_f64().unwrap() < 0.05, "{j}");
    assert!(j["rte_m"].as_f64().unwrap() < 0.01, "{j}");
    assert_eq!(j["prior"]["confidence"].as_f64(), Some(1.0), "{j}");
    // Turned 1 deg about the camera's y axis (the LiDAR's z, near enough), 0.5 deg about its x.
    let (a, b) = (1f64.to_radians(), 0.5f64.to_radians());
    let ry = [
        [a.cos(), 0.0, a.sin()],
        [0.0, 1.0, 0.0],
        [-a.sin(), 0.0, a.cos()],
    ];
    let rx = [
        [1.0, 0.0, 0.0],
        [0.0, b.cos(), -b.sin()],
        [0.0, b.sin(), b.cos()],
    ];
    let mul = |p: &[[f64; 3]; 3], q: &[[f64; 3]; 3]| -> [[f64; 3]; 3] {
        std::array::from_fn(|i| std::array::from_fn(|k| (0..3).map(|j| p[i][j] * q[j][k]).sum()))
    };
    let r = mul(
        &mul(&ry, &rx),
        &std::array::from_fn(|i| std::array::from_fn(|k| gt[4 * i + k])),
    );
    let mut off = gt.clone();
    for i in 0..3 {
        off[4 * i..4 * i + 3].copy_from_slice(&r[i]);
        off[4 * i + 3] += [0.1, -0.1, 0.05][i];
    }
    let off = write("off.txt", &off);
    let as_is = last_json(&run(&off, &["--prior-deg", "0"]));
    let turned = last_json(&run(&off, &[]));
    let (e0, e1) = (
        as_is["rre_deg"].as_f64().unwrap(),
        turned["rre_deg"].as_f64().unwrap(),
    );
    assert!(
        e0 > 1.0 && e1 < e0 - 0.2,
        "as given {e0} deg, turned {e1} deg"
    );
    // Refused combinations and files.
    for extra in [&["--perturb-seed", "1"][..], &["--pipeline", "paper"][..]] {
        let o = run(&exact, extra);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{extra:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(String::from_utf8_lossy(&o.stderr).contains("--prior"));
    }
    let junk = t.join("junk.txt");
    std::fs::write(&junk, "not an extrinsic").unwrap();
    let o = run(&junk, &[]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("junk.txt"),
        "{o:?}"
    );
}
