//! The `eepnet` binary as a user meets it: help, the demo's JSON, and clear errors.

use std::process::Command;

fn eepnet(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_eepnet"))
        .args(args)
        .output()
        .expect("run eepnet")
}

#[test]
fn help_lists_the_subcommands() {
    let out = eepnet(&["--help"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for cmd in ["demo", "pose-demo", "pnp-bench"] {
        assert!(text.contains(cmd), "help lacks {cmd}:\n{text}");
    }
}

#[test]
fn demo_registers_and_prints_json_last() {
    let out = eepnet(&["pose-demo", "--json", "--seed", "11"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().unwrap();
    let j: serde_json::Value = serde_json::from_str(last).unwrap();
    assert!(j["rre_deg"].as_f64().unwrap() < 0.5, "{j}");
    assert!(j["rte_m"].as_f64().unwrap() < 0.1, "{j}");
    assert!(j["inliers"].as_u64().unwrap() > 1000);
    assert_eq!(j["pose"].as_array().unwrap().len(), 16);
    assert_eq!(j["gt_pose"].as_array().unwrap().len(), 16);
    assert_eq!(j["seed"].as_u64(), Some(11));
}

#[test]
fn demo_is_deterministic() {
    let a = eepnet(&["pose-demo", "--json", "--seed", "3"]);
    let b = eepnet(&["pose-demo", "--json", "--seed", "3"]);
    let pose = |o: &std::process::Output| {
        let t = String::from_utf8_lossy(&o.stdout).to_string();
        let j: serde_json::Value = serde_json::from_str(t.lines().last().unwrap()).unwrap();
        j["pose"].clone()
    };
    assert_eq!(pose(&a), pose(&b));
}

#[test]
fn bad_input_is_a_clear_error() {
    let out = eepnet(&["pnp-bench", "--sets", "/nonexistent/sets.bin"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot open /nonexistent/sets.bin"), "{err}");

    let dir = std::env::temp_dir().join(format!("eepnet-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let junk = dir.join("junk.bin");
    std::fs::write(&junk, b"not a set file").unwrap();
    let out = eepnet(&["pnp-bench", "--sets", junk.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad magic"));
    std::fs::remove_dir_all(&dir).unwrap();

    let out = eepnet(&["pose-demo", "--inlier-ratio", "1.5"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--inlier-ratio"));
}

#[test]
fn impossible_scene_fails_with_a_typed_reason() {
    let out = eepnet(&["pose-demo", "--inlier-ratio", "0", "--max-iterations", "50"]);
    let err = String::from_utf8_lossy(&out.stderr);
    // Either no consensus (exit 1 with the reason), or by chance alignment a pose (exit 0);
    // never a panic (exit 101) or a signal.
    match out.status.code() {
        Some(0) => {}
        Some(1) => assert!(err.contains("pose estimation failed: "), "{err}"),
        other => panic!("unexpected exit {other:?}: {err}"),
    }
}
