//! Seeded, time-bounded fuzzing of the host's readers, as ordinary tests (stable toolchain, no
//! cargo-fuzz): the PCD reader (header and LZF), the LZF decoder alone, the velodyne reader, the
//! object and odometry calibration readers, the intrinsics and extrinsic JSON, the model
//! metadata, the ROS 2 MCAP reader (seeds kept in `tests/fuzz-seeds/mcap/`) and the firmware
//! image's recording reader. (The C ABI's `eepnet_register` has its own structure-aware fuzzer,
//! `capi/tests/fuzz_register.rs`; the core's entry points are property-tested in
//! `core_never_panics.rs`.) Each target starts from seeds built from the real files in `../shared/data/`
//! (small PCDs in all three encodings from the real sweep's first points, the real
//! calibrations and JSON files) and mutates them: bit flips, interesting bytes, inserted,
//! deleted and duplicated runs, splices between seeds, and, in text, numbers replaced by
//! interesting ones (0, -1, 2^32, 2^64, 1e308, nan, inf, ...), the mutations that find
//! overflowing header arithmetic and non-rigid calibrations.
//!
//! A panic is a failure (the input is written to the temp directory and printed in hex), and so
//! is one input that takes more than 5 seconds (a hang). Every target runs for
//! `EEPNET_FUZZ_MS` milliseconds (default 1500) and prints its executions per second
//! (`cargo test -p eepnet-tests --test fuzz_readers -- --nocapture`). The seed is
//! `EEPNET_FUZZ_SEED` (default: fixed), so a run repeats.

mod common;

use common::{shared, write_pcd, TempDir};
use eepnet_core::rng::SplitMix64;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::time::{Duration, Instant};

fn budget() -> Duration {
    let ms = std::env::var("EEPNET_FUZZ_MS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1500);
    Duration::from_millis(ms)
}

fn base_seed() -> u64 {
    std::env::var("EEPNET_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0x1717_f00d)
}

const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "-1",
    "1",
    "2",
    "255",
    "65536",
    "4096",
    "4294967295",
    "4294967296",
    "2147483648",
    "9223372036854775807",
    "18446744073709551615",
    "18446744073709551616",
    "2305843009213693952",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "0.5",
    "1.0000001",
    "",
];

const BYTES: &[u8] = &[
    0, 1, 0x1f, 0x20, 0x7f, 0x80, 0xe0, 0xff, b'\n', b' ', b'-', b'.',
];

/// One mutation of `input` (a few stacked), drawing splices from `seeds`.
fn mutate(rng: &mut SplitMix64, input: &[u8], seeds: &[Vec<u8>], text: bool) -> Vec<u8> {
    let mut v = input.to_vec();
    let rounds = 1 + rng.below(4);
    for _ in 0..rounds {
        let len = v.len();
        match rng.below(if text { 8 } else { 7 }) {
            0 if len > 0 => {
                let i = rng.below(len);
                v[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                v[i] = BYTES[rng.below(BYTES.len())];
            }
            2 => {
                let i = rng.below(len + 1);
                let n = 1 + rng.below(16);
                let ins: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                v.splice(i..i, ins);
            }
            3 if len > 0 => {
                let i = rng.below(len);
                let n = 1 + rng.below((len - i).min(64));
                v.drain(i..i + n);
            }
            4 if len > 0 => {
                let i = rng.below(len);
                let n = 1 + rng.below((len - i).min(64));
                let dup = v[i..i + n].to_vec();
                let at = rng.below(v.len() + 1);
                v.splice(at..at, dup);
            }
            5 if len > 0 => v.truncate(rng.below(len)),
            6 => {
                let other = &seeds[rng.below(seeds.len())];
                if !other.is_empty() && len > 0 {
                    let i = rng.below(len);
                    let j = rng.below(other.len());
                    let n = rng.below((other.len() - j).min(256)) + 1;
                    v.splice(i..len.min(i + n), other[j..j + n].iter().copied());
                }
            }
            _ => replace_number(rng, &mut v),
        }
    }
    v
}

/// Replaces one run of number characters (in a text part of `v`) by an interesting number.
fn replace_number(rng: &mut SplitMix64, v: &mut Vec<u8>) {
    let is_num = |b: u8| b.is_ascii_digit() || b == b'.' || b == b'-' || b == b'e' || b == b'+';
    let starts: Vec<usize> = (0..v.len())
        .filter(|&i| v[i].is_ascii_digit() && (i == 0 || !is_num(v[i - 1])))
        .collect();
    if starts.is_empty() {
        return;
    }
    let s = starts[rng.below(starts.len())];
    let mut e = s;
    while e < v.len() && is_num(v[e]) {
        e += 1;
    }
    let n = NUMBERS[rng.below(NUMBERS.len())].as_bytes().to_vec();
    v.splice(s..e, n);
}

/// Runs `target` on mutations of `seeds` for the budget; fails on a panic or a slow input.
fn fuzz(name: &str, seeds: Vec<Vec<u8>>, text: bool, target: impl Fn(&[u8])) {
    let mut rng = SplitMix64::new(base_seed() ^ name.len() as u64 ^ seeds.len() as u64);
    let (t0, budget) = (Instant::now(), budget());
    let mut execs = 0u64;
    let mut slowest = Duration::ZERO;
    // The seeds themselves first.
    let mut queue: Vec<Vec<u8>> = seeds.clone();
    while t0.elapsed() < budget || !queue.is_empty() {
        let input = queue.pop().unwrap_or_else(|| {
            let base = &seeds[rng.below(seeds.len())];
            mutate(&mut rng, base, &seeds, text)
        });
        let t = Instant::now();
        let r = catch_unwind(AssertUnwindSafe(|| target(&input)));
        let dt = t.elapsed();
        execs += 1;
        slowest = slowest.max(dt);
        let bad = if r.is_err() {
            Some("panicked")
        } else if dt > Duration::from_secs(5) {
            // Generous: the test machine is shared; a hang never ends.
            Some("took more than 5 seconds")
        } else {
            None
        };
        if let Some(why) = bad {
            let path = std::env::temp_dir().join(format!("eepnet-fuzz-{name}-crash.bin"));
            let _ = std::fs::write(&path, &input);
            let hex: String = input.iter().take(512).map(|b| format!("{b:02x}")).collect();
            panic!(
                "fuzz {name}: an input {why} after {execs} executions; saved to {} \
                 (first 512 bytes: {hex})",
                path.display()
            );
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    eprintln!(
        "fuzz {name}: {execs} executions in {secs:.2} s ({:.0} execs/s), slowest {:.1} ms, 0 crashes",
        execs as f64 / secs,
        slowest.as_secs_f64() * 1e3
    );
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

/// LZF with literal runs only (valid liblzf output).
fn lzf_literals(raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for c in raw.chunks(32) {
        out.push((c.len() - 1) as u8);
        out.extend_from_slice(c);
    }
    out
}

/// Small PCD files from the real sweep's first points: ascii, binary, binary_compressed.
fn pcd_seeds() -> Vec<Vec<u8>> {
    let s = eepnet_io::pcd::read_pcd(&shared("pcd_ring/calib.pcd")).unwrap();
    let n = 64;
    let (pts, rings) = (&s.points[..n], &s.rings.as_ref().unwrap()[..n]);
    let ascii = write_pcd(pts, rings, "ascii");
    let binary = write_pcd(pts, rings, "binary");
    // binary_compressed: the same header, column-major data, LZF literals.
    let head_end = binary.len() - 18 * n;
    let mut raw = Vec::new();
    for f in 0..4 {
        for p in pts {
            raw.extend_from_slice(&p[f].to_le_bytes());
        }
    }
    for r in rings {
        raw.extend_from_slice(&r.to_le_bytes());
    }
    let lzf = lzf_literals(&raw);
    let mut comp = String::from_utf8(binary[..head_end].to_vec())
        .unwrap()
        .replace("DATA binary", "DATA binary_compressed")
        .into_bytes();
    comp.extend_from_slice(&(lzf.len() as u32).to_le_bytes());
    comp.extend_from_slice(&(raw.len() as u32).to_le_bytes());
    comp.extend_from_slice(&lzf);
    // The recorded file's own header with its first 4 kB of LZF data.
    let real = read(&shared("pcd_ring/calib.pcd"));
    vec![ascii, binary, comp, real[..real.len().min(4096)].to_vec()]
}

#[test]
fn fuzz_pcd_reader() {
    let seeds = pcd_seeds();
    for s in &seeds[..3] {
        assert!(eepnet_io::pcd::parse_pcd(s).is_ok(), "seed does not parse");
    }
    fuzz("pcd", seeds, true, |b| {
        if let Ok(s) = eepnet_io::pcd::parse_pcd(b) {
            assert!(s
                .points
                .iter()
                .all(|p| p[..3].iter().all(|v| v.is_finite())));
        }
    });
}

#[test]
fn fuzz_lzf_decoder() {
    let raw: Vec<u8> = read(&shared("pcd_ring/calib.pcd"))[..2048].to_vec();
    let mut seeds = vec![lzf_literals(&raw), vec![1, b'a', b'b', 4 << 5, 1]];
    seeds.push(raw[600..1400].to_vec());
    fuzz("lzf", seeds, false, |b| {
        let expected = b.first().map_or(0, |&x| usize::from(x) * 37);
        if let Ok(out) = eepnet_io::pcd::lzf_decompress(b, expected) {
            assert_eq!(out.len(), expected);
        }
        let _ = eepnet_io::pcd::lzf_decompress(b, usize::MAX);
    });
}

#[test]
fn fuzz_velodyne_reader() {
    let bin = read(&shared("kitti/velodyne/000000.bin"));
    let seeds = vec![bin[..1024].to_vec(), bin[4096..4096 + 160].to_vec()];
    fuzz("velodyne", seeds, false, |b| {
        if let Ok(p) = eepnet_io::kitti::parse_velodyne(b) {
            assert_eq!(p.len() * 16, b.len());
        }
    });
}

#[test]
fn fuzz_object_calibration() {
    let seeds: Vec<Vec<u8>> = ["000000", "000007", "209000"]
        .iter()
        .map(|id| read(&shared(&format!("kitti/calib/{id}.txt"))))
        .collect();
    fuzz("calibration", seeds, true, |b| {
        let Ok(text) = std::str::from_utf8(b) else {
            return;
        };
        if let Ok(c) = eepnet_io::kitti::KittiCalib::parse(text) {
            for cam in 0..5 {
                let _ = c.intrinsics(cam);
                if let Ok(p) = c.velo_to_cam(cam) {
                    assert!(p.to_row_major_4x4().iter().all(|v| v.is_finite()));
                }
            }
        }
    });
}

#[test]
fn fuzz_odometry_and_raw_calibration() {
    // Odometry `calib.txt` as the odometry tests build it (P0..P3 and Tr of a real frame), and
    // the real raw drive's two calibration files; read from a scratch file per execution.
    let obj = String::from_utf8(read(&shared("kitti/calib/000000.txt"))).unwrap();
    let odo: String = obj
        .lines()
        .filter(|l| l.starts_with('P'))
        .map(|l| format!("{l}\n"))
        .chain(
            obj.lines()
                .find(|l| l.starts_with("Tr_velo_to_cam"))
                .map(|l| format!("Tr:{}\n", l.trim_start_matches("Tr_velo_to_cam:"))),
        )
        .collect();
    let raw = shared("kitti_raw/2011_09_26");
    let c2c = read(&raw.join("calib_cam_to_cam.txt"));
    let v2c = read(&raw.join("calib_velo_to_cam.txt"));
    let t = TempDir::new("fuzz-calib");
    let drive = t.join("date/drive");
    std::fs::create_dir_all(&drive).unwrap();
    let (odo_path, c2c_path, v2c_path) = (
        t.join("calib.txt"),
        t.join("date/calib_cam_to_cam.txt"),
        t.join("date/calib_velo_to_cam.txt"),
    );
    std::fs::write(&c2c_path, &c2c).unwrap();
    std::fs::write(&v2c_path, &v2c).unwrap();
    let seeds = vec![odo.into_bytes(), c2c.clone(), v2c.clone()];
    fuzz("odometry+raw calibration", seeds, true, |b| {
        std::fs::write(&odo_path, b).unwrap();
        let _ = eepnet_io::dataset::read_odometry_calib(&odo_path);
        // The mutated text as each of the raw files in turn, the other one real.
        std::fs::write(&c2c_path, b).unwrap();
        let _ = eepnet_io::dataset::read_raw_calib(&drive, 2);
        std::fs::write(&c2c_path, &c2c).unwrap();
        std::fs::write(&v2c_path, b).unwrap();
        if let Ok((_, c, (w, h))) = eepnet_io::dataset::read_raw_calib(&drive, 2) {
            assert!(w >= 1 && h >= 1);
            let _ = c.velo_to_cam(2);
        }
        std::fs::write(&v2c_path, &v2c).unwrap();
    });
}

#[test]
fn fuzz_intrinsics_and_extrinsic_json() {
    let dir = shared("pcd_ring");
    let seeds = vec![
        read(&dir.join("center_camera-intrinsic.json")),
        read(&dir.join("top_center_lidar-to-center_camera-extrinsic.json")),
        br#"{"K": [700, 0, 600, 0, 700, 180, 0, 0, 1], "dist": [0.1, 0, 0, 0], "width": 1242, "height": 375}"#.to_vec(),
        br#"{"T": [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#.to_vec(),
    ];
    let p = Path::new("fuzz.json");
    fuzz("intrinsics/extrinsic JSON", seeds, true, |b| {
        let Ok(text) = std::str::from_utf8(b) else {
            return;
        };
        if let Ok(m) = eepnet_io::dataset::parse_camera_model(text, p) {
            assert!(m.k.is_valid());
            if let Some((w, h)) = m.size {
                assert!(m.k.cx > 0.0 && m.k.cx < w as f64 && m.k.cy > 0.0 && m.k.cy < h as f64);
            }
        }
        if let Ok(pose) = eepnet_io::dataset::parse_extrinsic(text, p) {
            assert!(pose.to_row_major_4x4().iter().all(|v| v.is_finite()));
        }
    });
}

#[test]
fn fuzz_model_metadata() {
    // Properties as export.py writes them for the shipped model, one "key=value" a line.
    let seeds = vec![
        b"eepnet.config=micro\neepnet.dim=64\neepnet.stride=4\neepnet.steps=12000\neepnet.format=eepnet-model-1\n"
            .to_vec(),
        b"eepnet.stride=8\neepnet.dim=128\n".to_vec(),
    ];
    fuzz("model metadata", seeds, true, |b| {
        let text = String::from_utf8_lossy(b);
        let props: Vec<(&str, &str)> = text.lines().filter_map(|l| l.split_once('=')).collect();
        for (h, w) in [(64, 1024), (32, 512), (128, 2048)] {
            if let Ok(m) = eepnet_host::run::network::ModelMetadata::parse(&props, h, w) {
                assert!(m.stride >= 1 && h % m.stride == 0 && 160 % m.stride == 0);
            }
        }
    });
}

/// The MCAP reader (`eepnet calibrate --bag`): seeds are the two small reference-writer bags of
/// `tests/fuzz-seeds/mcap/` (zstd with raw images and float fields; uncompressed with JPEG
/// images and mixed field types), made by `tests/mcap/make_bag.py --fuzz-seeds` from the real
/// KITTI raw frames. Each input is written to a file, opened and every pair decoded.
#[test]
fn fuzz_mcap_reader() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz-seeds/mcap");
    let seeds: Vec<Vec<u8>> = ["seed_zstd.mcap", "seed_plain.mcap"]
        .iter()
        .map(|n| read(&dir.join(n)))
        .collect();
    let tmp = TempDir::new("fuzz-mcap");
    let path = tmp.join("bag.mcap");
    let opts = eepnet_io::ros::BagOptions {
        max_dt_ns: 50_000_000,
        ..Default::default()
    };
    for s in &seeds {
        std::fs::write(&path, s).unwrap();
        let bag = eepnet_io::ros::Bag::open(&path, &opts).expect("seed bag opens");
        assert_eq!(bag.pairs.len(), 2, "each seed bag pairs its two frames");
    }
    fuzz("mcap", seeds, false, |b| {
        std::fs::write(&path, b).unwrap();
        if let Ok(bag) = eepnet_io::ros::Bag::open(&path, &opts) {
            let all: Vec<usize> = (0..bag.pairs.len()).collect();
            let _ = bag.for_each_pair(&all, |_, s| {
                assert_eq!(s.image.data.len(), s.image.width * s.image.height * 3);
                Ok(())
            });
        }
    });
}

/// The firmware image's recording reader (`EEPREC05`, what `eepnet record` writes and the
/// simulator loads into its static buffers). The seed is a real recording of KITTI frame
/// 000000; the mutations fall on its 356-byte header (counts, dims, intrinsics, perturbation,
/// poses, the prior's settings, the window, the host's result) and on its length, and the
/// reader must refuse or load without a panic.
#[test]
fn fuzz_firmware_recording() {
    use eepnet_firmware_sim::harness::recording::load;
    use eepnet_firmware_sim::InputStorage;
    use std::sync::Mutex;
    static INPUTS: Mutex<InputStorage> = Mutex::new(InputStorage::new());
    const HEADER: usize = 356;
    let rec = eepnet_host::run::record::record_frame(&shared("kitti"), "000000", Some(7))
        .expect("recording KITTI frame 000000")
        .bytes;
    let (head, body) = rec.split_at(HEADER);
    let lock = || INPUTS.lock().unwrap_or_else(|e| e.into_inner());
    assert!(load(&rec, &mut lock()).is_ok(), "the real recording loads");
    fuzz("firmware recording", vec![head.to_vec()], false, |h| {
        // Header from the fuzzer; the body whole, cut or extended by the header's first byte.
        let cut = h.first().map_or(0, |&x| usize::from(x) * 4099);
        let mut bytes = h.to_vec();
        match h.get(1).map_or(0, |x| x % 3) {
            0 => bytes.extend_from_slice(body),
            1 => bytes.extend_from_slice(&body[..body.len().saturating_sub(cut)]),
            _ => {
                bytes.extend_from_slice(body);
                bytes.extend(std::iter::repeat_n(0u8, cut % 97));
            }
        }
        let mut inputs = lock();
        if let Ok(meta) = load(&bytes, &mut inputs) {
            let f = meta.inputs(&inputs);
            assert_eq!(f.sweep.len(), meta.n_points);
        }
    });
}
