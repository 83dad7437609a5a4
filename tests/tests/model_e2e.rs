//! The shipped model (`models/`, ONNX run by tract) end to end: synthetic streets from held-out
//! seeds under the paper's perturbation, and every real frame of `../shared/data/kitti` through
//! `eval` with model features (no errors; registration failures are results).

mod common;

use std::sync::Arc;

use common::{eepnet, shared, TempDir};
use eepnet_core::pipeline::Config;
use eepnet_host::dataset::Sample;
use eepnet_host::network::{default_model_path, Network};
use eepnet_host::register::{run_sample, FeatureSource, RunOptions};
use eepnet_host::synth::{render_frame, SynthOptions};
use eepnet_host::workspace::HostWorkspace;

/// Frame-stream seed of the held-out synthetic test set (training used seeds 1 and 9).
const HELD_OUT_SEED: u64 = 31;

/// Accurate cases the shipped model must reach out of 20 (see models/README.md for the measured
/// figure this bound sits under).
const MIN_ACCURATE: usize = 18;

#[test]
fn synthetic_held_out_streets_register_with_the_shipped_model() {
    let cfg = Config::KITTI;
    let net = Network::load(
        &default_model_path(),
        cfg.projection.height,
        cfg.projection.width,
    )
    .expect("the shipped model loads");
    let features = FeatureSource::Model(Arc::new(net));
    let mut ws = HostWorkspace::new(&cfg);
    let mut accurate = 0;
    let mut lines = Vec::new();
    for i in 0..20u32 {
        let frame = render_frame(HELD_OUT_SEED, i, &SynthOptions::default()).unwrap();
        let sample = Sample::from_kitti(&frame.to_kitti(&format!("{i:06}")), 2).unwrap();
        let opts = RunOptions {
            camera: 2,
            perturb_seed: Some(1000 + u64::from(i)),
            corrupt: None,
            features: features.clone(),
        };
        let o = run_sample(&sample, &cfg, &mut ws, &opts).unwrap();
        let ok = o.error.is_some_and(|e| e.is_accurate());
        accurate += usize::from(ok);
        lines.push(format!(
            "frame {i}: {:?} matches {} {}",
            o.error.map(|e| (e.rre_deg, e.rte_m)),
            o.matches,
            o.result.as_ref().err().map(|e| e.to_string()).unwrap_or_default()
        ));
    }
    println!("{}", lines.join("\n"));
    assert!(
        accurate >= MIN_ACCURATE,
        "{accurate}/20 accurate, expected at least {MIN_ACCURATE}:\n{}",
        lines.join("\n")
    );
}

#[test]
fn every_real_kitti_frame_goes_through_eval_with_the_model() {
    let dir = shared("kitti");
    let t = TempDir::new("model-eval");
    let json = t.join("eval.json");
    let out = eepnet(&[
        "eval",
        "--data",
        dir.to_str().unwrap(),
        "--perturbations",
        "1",
        "--seed",
        "5",
        "--features",
        "model",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["cases"].as_u64(), Some(28), "{j}");
    let acc = j["acc"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&acc), "{j}");
}
