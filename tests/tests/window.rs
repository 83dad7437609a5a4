//! The azimuth window stage on real frames: with the true (oracle) window the LiDAR edge pixels
//! are spent where the camera looks, which raises the share of them with a partner, and the
//! pipeline still registers; a window below the confidence floor falls back to the whole map;
//! the alike-t view head finds the camera's window on real frames.

use std::path::PathBuf;

use eepnet_core::pipeline::Config;
use eepnet_host::run::network::{default_model_path, Network};
use eepnet_host::run::register::{run_sample, FeatureSource, RunOptions, WindowMode};
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::dataset::Dataset;
use std::sync::Arc;

fn kitti() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/kitti"
    ))
}

#[test]
fn the_oracle_window_concentrates_the_edges_where_the_camera_looks() {
    let data = Dataset::open(&kitti(), 2).unwrap();
    let config = Config::KITTI;
    let mut ws = HostWorkspace::new(&config);
    for (id, seed) in [("000000", 1u64), ("000003", 2), ("209005", 3)] {
        let sample = data.load(id).unwrap();
        let run = |window, ws: &mut HostWorkspace| {
            let opts = RunOptions {
                window,
                keep_matching_input: false,
                ..RunOptions::perturbed(FeatureSource::Oracle, seed)
            };
            run_sample(&sample, &config, ws, &opts).unwrap()
        };
        let off = run(WindowMode::Off, &mut ws);
        let on = run(WindowMode::Oracle, &mut ws);
        assert!(off.window.is_none());
        let w = on.window.expect("the window stage ran");
        assert!(w.used && w.confidence == 1.0 && w.error_columns == Some(0.0));
        assert_eq!(w.width, config.window.width);
        assert!(
            w.edges <= config.window.max_edges && w.edges > 500,
            "{id}: {w:?}"
        );
        // The edges now lie in the window, and far more of them are in the camera's view.
        let share = |o: &eepnet_host::run::register::FrameOutcome| {
            o.edges_in_view.unwrap() as f64 / o.front.unwrap().edges_r.selected.max(1) as f64
        };
        let (s_off, s_on) = (
            share(&off),
            on.edges_in_view.unwrap() as f64 / w.edges as f64,
        );
        assert!(
            s_off < 0.2 && s_on > 2.5 * s_off,
            "{id}: in view {s_on:.3} with, {s_off:.3} without"
        );
        let e = on.error.expect("registers with the oracle window");
        assert!(e.is_accurate(), "{id}: {e:?}");
    }
}

/// The confidence rule and its fallback, with a model whose view head is the matching layer's
/// matchability (micro has no head of its own): at `min_confidence = 1` the window is never
/// trusted and the whole map's edge pixels go on; at 0 it always is, and only as many edge
/// pixels as the window allows go on.
#[test]
fn a_window_below_the_confidence_floor_falls_back_to_the_whole_map() {
    let net = Arc::new(Network::load(&default_model_path(), 64, 1024).unwrap());
    let data = Dataset::open(&kitti(), 2).unwrap();
    let sample = data.load("000000").unwrap();
    let opts = RunOptions {
        window: WindowMode::Model,
        keep_matching_input: false,
        ..RunOptions::perturbed(FeatureSource::Model(net), 5)
    };
    let mut seen = Vec::new();
    for floor in [1.0f32, 0.0] {
        let mut config = Config::KITTI;
        config.window.min_confidence = floor;
        let mut ws = HostWorkspace::new(&config);
        let o = run_sample(&sample, &config, &mut ws, &opts).unwrap();
        let w = o.window.expect("the window stage ran");
        let selected = o.front.unwrap().edges_r.selected;
        assert!((0.0..1.0).contains(&w.confidence), "{w:?}");
        assert_eq!(w.mode, WindowMode::Model);
        assert_eq!(w.width, config.window.width);
        if floor == 1.0 {
            assert!(!w.used, "{w:?}");
            assert_eq!(w.edges, selected, "the fallback keeps every edge pixel");
        } else {
            assert!(w.used, "{w:?}");
            assert!(
                w.edges <= config.window.max_edges && w.edges < selected,
                "{w:?}"
            );
        }
        seen.push((w.start, w.confidence));
    }
    // The floor changes whether the window is used, not which window the head picks.
    assert_eq!(seen[0], seen[1]);
}

/// The alike-t model (`models/eepnet-alike-t.onnx`, trained with the view head) finds the
/// camera's window on real frames: measured within 32 columns (11 deg) of the true window in 93 %
/// of 140 `kitti` cases and 98 % of 140 cases of the unseen `kitti_raw` drive
/// (`models/README.md`). Here: 8 cases, at least 6 within 32 columns.
#[test]
fn the_alike_t_view_head_finds_the_window_the_camera_sees() {
    let path = default_model_path().with_file_name("eepnet-alike-t.onnx");
    let net = Arc::new(Network::load(&path, 64, 1024).unwrap());
    let data = Dataset::open(&kitti(), 2).unwrap();
    let config = Config::KITTI;
    let mut ws = HostWorkspace::new(&config);
    let mut near = 0;
    let mut lines = Vec::new();
    for (k, id) in ["000000", "000003", "000007", "209005"].iter().enumerate() {
        let sample = data.load(id).unwrap();
        for seed in [10 + k as u64, 20 + k as u64] {
            let opts = RunOptions {
                window: WindowMode::Model,
                keep_matching_input: false,
                ..RunOptions::perturbed(FeatureSource::Model(net.clone()), seed)
            };
            let o = run_sample(&sample, &config, &mut ws, &opts).unwrap();
            let w = o.window.expect("the window stage ran");
            let e = w.error_columns.expect("the ground truth is known");
            near += usize::from(w.used && e <= 32.0);
            lines.push(format!(
                "{id} seed {seed}: {e:.0} columns, confidence {:.2}",
                w.confidence
            ));
        }
    }
    assert!(
        near >= 6,
        "{near} of 8 within 32 columns:\n{}",
        lines.join("\n")
    );
}
