//! `eepnet synth` as a user meets it: byte-identical output for one seed, frames every tool
//! reads, and clear errors.

use std::path::Path;
use std::process::Command;

fn eepnet(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_eepnet"))
        .args(args)
        .output()
        .expect("run eepnet")
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in ["velodyne", "image_2", "calib"] {
        let mut names: Vec<_> = std::fs::read_dir(dir.join(sub))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        names.sort();
        for p in names {
            out.push((
                p.strip_prefix(dir).unwrap().display().to_string(),
                std::fs::read(&p).unwrap(),
            ));
        }
    }
    out
}

#[test]
fn same_seed_gives_byte_identical_files_that_load() {
    let base = std::env::temp_dir().join(format!("eepnet-cli-synth-{}", std::process::id()));
    let (a, b) = (base.join("a"), base.join("b"));
    for d in [&a, &b] {
        let out = eepnet(&[
            "synth",
            "--out",
            d.to_str().unwrap(),
            "--frames",
            "2",
            "--seed",
            "5",
            "--start",
            "3",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.len(), 6);
    assert!(fa == fb, "two runs with one seed differ");
    let names: Vec<&str> = fa.iter().map(|(n, _)| n.as_str()).collect();
    assert!(
        names.contains(&"velodyne/000004.bin") && names.contains(&"calib/000003.txt"),
        "{names:?}"
    );
    let f = eepnet_io::kitti::load_frame(&a, "000004").unwrap();
    assert!(f.points.len() > 60_000);
    assert_eq!((f.image.width, f.image.height), (1242, 375));
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn a_file_as_output_directory_is_a_one_line_error() {
    let p = std::env::temp_dir().join(format!("eepnet-cli-synth-file-{}", std::process::id()));
    std::fs::write(&p, b"x").unwrap();
    let out = eepnet(&["synth", "--out", p.to_str().unwrap(), "--frames", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("is not a directory") && err.lines().count() == 1,
        "{err}"
    );
    let _ = std::fs::remove_file(&p);
    let help = eepnet(&["synth", "--help"]);
    assert!(String::from_utf8_lossy(&help.stdout).contains("byte-identical"));
}
