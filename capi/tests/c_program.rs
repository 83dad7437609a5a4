//! The C program `tests/c/register_frame.c`, compiled with the machine's gcc
//! (`-std=c11 -Wall -Wextra -Werror`) against `libeepnet_capi.a` and `include/eepnet.h`, registers
//! a recorded KITTI frame (perturbed as in the paper, oracle features) and checks the pose
//! against the ground truth, a set of bad calls, and its stack use. This test writes the frame's
//! raw buffers, builds and runs the program, and checks that the pose it prints is bit for bit
//! the one the core's Rust API gives for the same inputs, for the hosted library and for the
//! bare-metal one (`capi/bare/`: no `std`, `panic = "abort"`).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{pose_matrix, prepare, RANSAC_SEED};
use eepnet_core::pipeline::Config;

/// Native libraries the Rust static library needs on Linux (`cargo rustc -p eepnet-capi --lib
/// --crate-type staticlib -- --print native-static-libs`).
const NATIVE_LIBS: &[&str] = &[
    "-lgcc_s",
    "-lutil",
    "-lrt",
    "-lpthread",
    "-lm",
    "-ldl",
    "-lc",
];

/// Worst RRE and RTE the C program accepts (the oracle reaches at most 0.60 deg and 0.12 m over
/// the 280 clean real cases, see the README).
const MAX_RRE_DEG: f64 = 1.0;
const MAX_RTE_M: f64 = 0.3;

/// The `libeepnet_capi.a` the C program links. The library's only dependency is the core, so
/// `cargo build -p eepnet-capi --lib` in the test's own profile and target dir builds (or finds
/// fresh) just the core and this crate, in seconds: it never unifies features with the host's
/// dependencies, so it never rebuilds tract. Cargo names the archive in its JSON artifact
/// messages.
fn staticlib() -> PathBuf {
    let (target_dir, profile) = target_and_profile();
    built_archive(
        &["build", "-p", "eepnet-capi", "--lib"],
        &target_dir,
        &profile,
    )
}

/// The bare-metal variant (`capi/bare/`: no `std`, `panic = "abort"`), built in its own
/// workspace under `<target>/capi-bare` so that no feature of this workspace reaches it.
fn bare_staticlib() -> PathBuf {
    let (target_dir, profile) = target_and_profile();
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("bare/Cargo.toml");
    built_archive(
        &["build", "--manifest-path", manifest.to_str().unwrap()],
        &target_dir.join("capi-bare"),
        &profile,
    )
}

/// The target dir and cargo profile this test executable was built in.
fn target_and_profile() -> (PathBuf, String) {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test executable lives in <target>/<profile>/deps");
    let target_dir = profile_dir.parent().unwrap().to_path_buf();
    let profile = match profile_dir.file_name().and_then(|n| n.to_str()) {
        Some("debug") => "dev".to_string(),
        Some(other) => other.to_string(),
        None => panic!("no profile dir above {}", exe.display()),
    };
    (target_dir, profile)
}

/// Runs `cargo ARGS` and returns the `eepnet_capi` static library it names.
fn built_archive(args: &[&str], target_dir: &Path, profile: &str) -> PathBuf {
    let out = Command::new(env!("CARGO"))
        .args(args)
        .args(["--profile", profile])
        .args(["--message-format=json-render-diagnostics", "--target-dir"])
        .arg(target_dir)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cargo");
    assert!(
        out.status.success(),
        "cargo could not build eepnet-capi ({args:?}):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    for line in stdout.lines() {
        let Ok(msg) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let is_lib = msg["reason"] == "compiler-artifact"
            && msg["target"]["name"] == "eepnet_capi"
            && msg["target"]["kind"]
                .as_array()
                .is_some_and(|k| k.iter().any(|x| x == "staticlib"));
        if !is_lib {
            continue;
        }
        let files = msg["filenames"].as_array().into_iter().flatten();
        if let Some(a) = files.filter_map(|f| f.as_str()).find(|f| f.ends_with(".a")) {
            return PathBuf::from(a);
        }
    }
    panic!("cargo named no libeepnet_capi .a artifact:\n{stdout}");
}

fn write_f32(path: &Path, v: &[f32]) {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn c_program_registers_a_recorded_frame() {
    run_c_program("hosted", &staticlib(), NATIVE_LIBS);
}

/// The same program and checks against the bare-metal library: no `std`, `panic = "abort"`,
/// linked with nothing but the C library (`-lm` is the C program's own `atan2`).
#[test]
fn c_program_links_the_bare_metal_library() {
    run_c_program("bare", &bare_staticlib(), &["-lm"]);
}

/// Writes a recorded frame's buffers, builds `tests/c/register_frame.c` against `lib` (with
/// `libs`), runs it and checks its pose bit for bit against the Rust API's.
fn run_c_program(variant: &str, lib: &Path, libs: &[&str]) {
    let p = prepare();
    // EEPNET_CAPI_FRAME_DIR keeps the buffers and the program there (to rerun it by hand,
    // for example against a release build of the library).
    let keep = std::env::var_os("EEPNET_CAPI_FRAME_DIR").map(PathBuf::from);
    let dir = keep.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("eepnet-capi-c-{variant}-{}", std::process::id()))
    });
    let dir = if keep.is_some() {
        dir.join(variant)
    } else {
        dir
    };
    std::fs::create_dir_all(&dir).unwrap();

    let flat = |v: &[[f32; 4]]| v.iter().flatten().copied().collect::<Vec<f32>>();
    write_f32(&dir.join("points.f32"), &flat(&p.projected));
    write_f32(&dir.join("pose_points.f32"), &flat(&p.posed));
    std::fs::write(dir.join("image.rgb"), &p.frame.image.data).unwrap();
    write_f32(&dir.join("feat_r.f32"), &p.feat_r);
    write_f32(&dir.join("feat_c.f32"), &p.feat_c);
    write_f32(&dir.join("weights.f32"), &p.weights);
    let cfg = Config::KITTI;
    let gt = pose_matrix(&p.gt);
    let gt_text: Vec<String> = gt.iter().map(|x| format!("{x:e}")).collect();
    let meta = format!(
        "{} {} {} {:e} {:e} {:e} {:e} {}\n{} {} {} 1 {} {} 1 {}\n{}\n{} {}\n{} {}\n",
        p.projected.len(),
        p.frame.image.width,
        p.frame.image.height,
        p.k.fx,
        p.k.fy,
        p.k.cx,
        p.k.cy,
        RANSAC_SEED,
        cfg.descriptor_dim,
        cfg.projection.height,
        cfg.projection.width,
        cfg.crop.height,
        cfg.crop.width,
        p.weights.len(),
        gt_text.join(" "),
        MAX_RRE_DEG,
        MAX_RTE_M,
        p.window.start,
        p.window.width,
    );
    std::fs::write(dir.join("meta.txt"), meta).unwrap();

    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let exe = dir.join("register_frame");
    let gcc = Command::new("gcc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-O2", "-I"])
        .arg(crate_dir.join("include"))
        .arg(crate_dir.join("tests/c/register_frame.c"))
        .arg(lib)
        .args(libs)
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("gcc must be installed to test the C ABI");
    assert!(
        gcc.status.success(),
        "gcc failed:\n{}",
        String::from_utf8_lossy(&gcc.stderr)
    );

    let run = Command::new(&exe).arg(&dir).output().unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    println!("{stdout}");
    assert!(
        run.status.success(),
        "register_frame failed ({}):\n{stdout}\n{}",
        run.status,
        String::from_utf8_lossy(&run.stderr)
    );

    let pose: Vec<f64> = stdout
        .lines()
        .find_map(|l| l.strip_prefix("pose="))
        .expect("the program prints the pose")
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    assert_eq!(
        pose,
        pose_matrix(&p.reference.pose),
        "the C call and the Rust API disagree"
    );
    let line = stdout.lines().find(|l| l.starts_with("matches=")).unwrap();
    let want = format!(
        "matches={} correspondences={} inliers={} iterations={}",
        p.reference.matches,
        p.reference.correspondences,
        p.reference
            .ransac
            .expect("the reference registers by matching")
            .inliers,
        p.reference
            .ransac
            .expect("the reference registers by matching")
            .iterations
    );
    assert!(line.starts_with(&want), "{line} vs {want}");
    if keep.is_none() {
        std::fs::remove_dir_all(&dir).ok();
    }
}
