//! The whole pipeline on the 28 real KITTI frames with oracle features, under the paper's
//! perturbation protocol (10 seeded draws per frame), clean and with half the correspondences
//! replaced by random pixels.
//!
//! Bounds are what the pipeline measurably reaches (see docs/pipeline.md, "Oracle check"): the oracle
//! pairs each LiDAR edge point with the camera edge pixel nearest to its true projection, so the
//! correspondences carry the map's quantisation (one map column is about 4.4 full-resolution
//! pixels at KITTI's focal length) and the offset between LiDAR and image edges. Measured over
//! these 280 cases: clean, median RRE 0.135 deg, worst 0.60 deg, worst RTE 0.12 m; with 50 %
//! corrupted, median 0.21 deg, worst 0.99 deg, worst RTE 0.24 m. Every case must register.

use std::path::PathBuf;

use eepnet_core::pipeline::Config;
use eepnet_host::run::register::{run_frame, FeatureSource, RunOptions, WindowMode};
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::kitti::{frame_ids, load_frame, KittiFrame};

fn data_dir() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/kitti"
    ))
}

/// `(rre_deg, rte_m)` per case, `None` for a failed registration.
fn sweep(frames: &[KittiFrame], corrupt: Option<f64>) -> Vec<Option<(f64, f64)>> {
    let config = Config::KITTI;
    let cases: Vec<(usize, u64)> = (0..frames.len())
        .flat_map(|f| (0..10u64).map(move |s| (f, s)))
        .collect();
    let halves: Vec<&[(usize, u64)]> = cases.chunks(cases.len().div_ceil(2)).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = halves
            .iter()
            .map(|part| {
                scope.spawn(move || {
                    let mut ws = HostWorkspace::new(&config);
                    part.iter()
                        .map(|&(f, seed)| {
                            let opts = RunOptions {
                                camera: 2,
                                perturb_seed: Some(seed),
                                corrupt: corrupt.map(|c| (c, seed ^ 0xC0)),
                                features: FeatureSource::Oracle,
                                window: WindowMode::Off,
                                keep_matching_input: false,
                            };
                            let o = run_frame(&frames[f], &config, &mut ws, &opts).unwrap();
                            o.error.map(|e| (e.rre_deg, e.rte_m))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn check(results: &[Option<(f64, f64)>], worst_rre: f64, worst_rte: f64, median_rre: f64) {
    assert_eq!(results.len(), 280);
    let ok: Vec<(f64, f64)> = results.iter().flatten().copied().collect();
    assert_eq!(ok.len(), 280, "every case must register");
    for (i, (rre, rte)) in ok.iter().enumerate() {
        assert!(
            *rre < worst_rre && *rte < worst_rte,
            "case {i}: RRE {rre} deg, RTE {rte} m"
        );
    }
    let m = median(ok.iter().map(|r| r.0).collect());
    assert!(m < median_rre, "median RRE {m} deg");
}

#[test]
fn oracle_registers_every_real_frame_clean_and_half_corrupted() {
    let dir = data_dir();
    let frames: Vec<KittiFrame> = frame_ids(&dir)
        .unwrap()
        .iter()
        .map(|id| load_frame(&dir, id).unwrap())
        .collect();
    assert_eq!(frames.len(), 28);
    check(&sweep(&frames, None), 1.0, 0.2, 0.25);
    check(&sweep(&frames, Some(0.5)), 2.0, 0.35, 0.35);
}
