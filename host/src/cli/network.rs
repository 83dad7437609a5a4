//! `eepnet features`: run the CNN (tract) on raw inputs, write raw outputs, time it.
//!
//! Used by the tract-vs-PyTorch parity test (`train/tests/test_parity.py`) and by
//! `bench/tract_vs_onnxruntime.py`. Inputs and outputs are little-endian `f32` files in C order:
//! `--camera` `160 x 512`, `--reflectance` `64 x 1024` (zeros when omitted);
//! `OUT.camera.f32` `C x 40 x 128` and `OUT.reflectance.f32` `C x 16 x 256`.

use eepnet_io::{errln, outln};
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::common::{check_threads, resolve_threads};
use anyhow::{ensure, Result};
use clap::Args;
use eepnet_core::frontend::CropConfig;
use serde_json::json;

/// Arguments of `eepnet features`.
#[derive(Args, Debug)]
pub struct FeaturesArgs {
    /// ONNX model (default: the shipped one).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Camera crop, raw little-endian f32, 160 x 512.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// Reflectance map, raw little-endian f32, 64 x 1024.
    #[arg(long)]
    pub reflectance: Option<PathBuf>,
    /// Write OUT.camera.f32 and OUT.reflectance.f32.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Timed runs after one warm-up (at most 10000).
    #[arg(long, default_value_t = 1)]
    pub repeats: usize,
    /// Threads for one run (0: one per core; at most 4 per core).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Also time every node of tract's plan over the repeats (median ms each): the slowest
    /// nodes and the time per op kind go to stderr, every node into the JSON's `profile`.
    #[arg(long)]
    pub profile: bool,
}

fn read_f32(path: &Path, n: usize) -> Result<Vec<f32>> {
    let b = eepnet_io::files::read_capped(path, 4 * n as u64, "raw f32 input")?;
    ensure!(
        b.len() == 4 * n,
        "{}: {} bytes, expected {} ({} f32)",
        path.display(),
        b.len(),
        4 * n,
        n
    );
    Ok(b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn write_f32(path: &Path, v: &[f32]) -> Result<()> {
    let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    eepnet_io::files::write_atomic(path, &b)
}

fn out_path(o: &Path, ext: &str) -> PathBuf {
    PathBuf::from(format!("{}.{ext}", o.display()))
}

/// The ten slowest nodes and the time per op kind, to stderr.
fn print_profile(nodes: &[(String, String, f64)]) {
    let total: f64 = nodes.iter().map(|n| n.2).sum();
    let mut by_op: Vec<(String, f64, usize)> = Vec::new();
    for (_, op, ms) in nodes {
        match by_op.iter_mut().find(|b| &b.0 == op) {
            Some(b) => {
                b.1 += ms;
                b.2 += 1;
            }
            None => by_op.push((op.clone(), *ms, 1)),
        }
    }
    by_op.sort_by(|a, b| b.1.total_cmp(&a.1));
    errln!(
        "tract plan: {} nodes, {total:.2} ms summed (medians)",
        nodes.len()
    );
    for (op, ms, n) in &by_op {
        errln!(
            "  {op:<24} {n:>4} nodes {ms:>8.2} ms {:>5.1} %",
            100.0 * ms / total
        );
    }
    let mut slow: Vec<&(String, String, f64)> = nodes.iter().collect();
    slow.sort_by(|a, b| b.2.total_cmp(&a.2));
    errln!("slowest nodes:");
    for (n, op, ms) in slow.iter().take(10) {
        errln!("  {ms:>7.3} ms  {op:<16} {n}");
    }
}

/// Runs `eepnet features`.
pub fn features(a: &FeaturesArgs) -> Result<()> {
    let cfg = crate::common::ConfigBuilder::new().build()?;
    let (mh, mw) = (cfg.projection.height, cfg.projection.width);
    check_threads("--threads", a.threads)?;
    ensure!(
        a.repeats <= 10_000,
        "--repeats {}: at most 10000",
        a.repeats
    );
    if let Some(o) = &a.out {
        for ext in ["camera.f32", "reflectance.f32"] {
            eepnet_io::files::check_output_file(&out_path(o, ext), "--out")?;
        }
    }
    let t = Instant::now();
    let net = crate::common::load_model(
        a.model.as_deref(),
        mh,
        mw,
        eepnet_host::run::network::BuiltInModel::Registration,
    )?
    .with_threads(resolve_threads(a.threads));
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let cam = match &a.camera {
        Some(p) => read_f32(p, CropConfig::PAPER.pixels())?,
        None => vec![0.0; CropConfig::PAPER.pixels()],
    };
    let refl = match &a.reflectance {
        Some(p) => read_f32(p, mh * mw)?,
        None => vec![0.0; mh * mw],
    };
    let mut out = net.run(&cam, &refl)?;
    let mut times = Vec::with_capacity(a.repeats);
    for _ in 0..a.repeats {
        let t = Instant::now();
        out = net.run(&cam, &refl)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let profile = if a.profile {
        let nodes = net.profile(&cam, &refl, a.repeats)?;
        print_profile(&nodes);
        nodes
            .iter()
            .map(|(n, o, ms)| json!({"node": n, "op": o, "ms": ms}))
            .collect()
    } else {
        Vec::new()
    };
    if let Some(o) = &a.out {
        write_f32(&out_path(o, "camera.f32"), &out.camera)?;
        write_f32(&out_path(o, "reflectance.f32"), &out.reflectance)?;
    }
    outln!(
        "{}",
        json!({
            "model": net.path().display().to_string(),
            "config": net.config,
            "dim": net.dim(),
            "camera_shape": [out.camera_shape.0, out.camera_shape.1],
            "reflectance_shape": [out.reflectance_shape.0, out.reflectance_shape.1],
            "load_ms": load_ms,
            "threads": net.threads(),
            "ms_min": times.first(),
            "ms_median": times.get(times.len() / 2),
            "profile": profile,
        })
    )?;
    Ok(())
}
