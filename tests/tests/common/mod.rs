//! Helpers shared by the tests that run the `eepnet` binary or copy real data.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `../shared/data/NAME`.
pub fn shared(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data")).join(name)
}

/// The `eepnet` binary of this build: `target/<profile>/eepnet`, beside this test's `deps/`.
/// `cargo test --workspace` (the CI command) builds it, because the host crate's own CLI tests
/// need it; run alone, this crate's tests need `cargo build -p eepnet-host` first.
pub fn eepnet_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>");
    let bin = dir.join(format!("eepnet{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.is_file(),
        "{} not built: run `cargo test --workspace` or `cargo build -p eepnet-host` first",
        bin.display()
    );
    bin
}

/// Runs `eepnet args`.
pub fn eepnet(args: &[&str]) -> Output {
    Command::new(eepnet_bin())
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("run eepnet")
}

/// A fresh empty temporary directory for `name`, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    /// Creates it.
    pub fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("eepnet-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("create temp dir");
        Self(d)
    }

    /// `self / rel`.
    pub fn join(&self, rel: &str) -> PathBuf {
        self.0.join(rel)
    }

    /// As a `&str` (temp paths are UTF-8 here).
    pub fn s(&self) -> &str {
        self.0.to_str().expect("utf-8 temp path")
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Copies frame `id` of the real object layout into `dir` (an object layout of one frame).
pub fn copy_object_frame(dir: &Path, id: &str) {
    let src = shared("kitti");
    for (sub, ext) in [("velodyne", "bin"), ("image_2", "png"), ("calib", "txt")] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        std::fs::copy(
            src.join(sub).join(format!("{id}.{ext}")),
            dir.join(sub).join(format!("{id}.{ext}")),
        )
        .unwrap();
    }
}

/// The JSON file at `p` (a report the binary wrote), panicking with its path if unreadable.
pub fn read_json(p: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: not JSON ({e})", p.display()))
}

/// The last stdout line as JSON.
pub fn last_json(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {text}"))
}

/// A PCD file of `points` with fields `x y z intensity ring`, `DATA ascii` or `binary`.
pub fn write_pcd(points: &[[f32; 4]], rings: &[u16], data: &str) -> Vec<u8> {
    let n = points.len();
    let mut f = format!(
        "# written by the tests\nVERSION 0.7\nFIELDS x y z intensity ring\nSIZE 4 4 4 4 2\n\
         TYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )
    .into_bytes();
    for (p, r) in points.iter().zip(rings) {
        if data == "ascii" {
            f.extend_from_slice(format!("{} {} {} {} {r}\n", p[0], p[1], p[2], p[3]).as_bytes());
        } else {
            p.iter().for_each(|v| f.extend_from_slice(&v.to_le_bytes()));
            f.extend_from_slice(&r.to_le_bytes());
        }
    }
    f
}
