//! Runs the training suite (`train/tests`, pytest) against this build of `eepnet`: dataset shards
//! read by numpy, the PyTorch matching layer against the core's, a few training steps with a
//! resume, ONNX export with onnxruntime and tract parity, and two-process DDP on CPU (gloo).
//!
//! The Python environment is the project's own (`train/setup_venv.sh`, created once, reused).

use std::path::Path;
use std::process::Command;

#[test]
fn python_training_suite() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let setup = Command::new("bash")
        .arg(root.join("train/setup_venv.sh"))
        .status()
        .expect("running train/setup_venv.sh");
    assert!(setup.success(), "train/setup_venv.sh failed");
    let out = Command::new(root.join("train/.venv/bin/python"))
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "train/tests",
        ])
        .current_dir(&root)
        .env("EEPNET_BIN", env!("CARGO_BIN_EXE_eepnet"))
        .output()
        .expect("running pytest");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "train/tests failed:\n{text}");
    assert!(text.contains(" passed"), "pytest ran no test:\n{text}");
}
