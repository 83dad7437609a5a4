//! `eepnet dataset`: frames -> perturbed, preprocessed, labelled training shards.

use eepnet_io::{errln, outln};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, ensure, Context, Result};
use clap::Args;
use eepnet_core::pipeline::{Config, Registrar};
use eepnet_io::dataset::Dataset;

use crate::common::check_cases;
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_host::training::trainset::{
    build_sample, sample_seed, write_shard, Manifest, Sample, LABEL_RADIUS_PX,
};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

/// Arguments of `eepnet dataset`.
#[derive(Args, Debug)]
pub struct DatasetArgs {
    /// Frames in any layout `eval` reads (KITTI object, odometry or raw, or PCD; detected), with
    /// their LiDAR-camera calibration: synthetic or real.
    #[arg(long)]
    pub data: PathBuf,
    /// Output directory (created; must not already hold a dataset).
    #[arg(long)]
    pub out: PathBuf,
    /// Seeded perturbations per frame (the paper's protocol: yaw in [0, 2pi), x, y in [-10, 10] m).
    #[arg(long, default_value_t = 4)]
    pub perturbations: usize,
    /// Dataset seed; every sample's perturbation seed derives from it and is in the manifest.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Colour camera: 2 (left, P2) or 3 (right, P3).
    #[arg(long, default_value_t = 2)]
    pub camera: usize,
    /// Samples per shard file (at most 1024: a shard is built in memory, about 0.2 MB a sample).
    #[arg(long, default_value_t = 64)]
    pub shard_size: usize,
    /// Use only the first N frames (sorted by id; at least 1).
    #[arg(long)]
    pub max_frames: Option<usize>,
}

/// Runs `eepnet dataset`.
pub fn dataset(a: &DatasetArgs) -> Result<()> {
    check_cases(1, a.perturbations)?;
    ensure!(
        (1..=MAX_SHARD_SIZE).contains(&a.shard_size),
        "--shard-size must be 1 to {MAX_SHARD_SIZE}, not {}",
        a.shard_size
    );
    ensure!(a.max_frames != Some(0), "--max-frames must be at least 1");
    let data = Dataset::open(&a.data, a.camera)?;
    let mut ids = data.frame_ids()?;
    if let Some(m) = a.max_frames {
        ids.truncate(m);
    }
    if ids.is_empty() {
        bail!("{}: no frames", a.data.display());
    }
    check_cases(ids.len(), a.perturbations)?;
    let manifest_path = a.out.join("manifest.json");
    if !eepnet_io::files::is_absent(&manifest_path) {
        bail!(
            "{} already holds a dataset; choose another --out or remove it",
            a.out.display()
        );
    }
    eepnet_io::files::check_output_dir(&a.out, "--out")?;
    // The manifest marks the dataset complete and is written last; on an error the shards of
    // this run are removed, so --out holds a whole dataset or none.
    let mut written: Vec<std::path::PathBuf> = Vec::new();
    let r = build(a, &data, &ids, &manifest_path, &mut written);
    if r.is_err() {
        for p in &written {
            let _ = std::fs::remove_file(p);
        }
    }
    r
}

/// Largest `--shard-size`.
const MAX_SHARD_SIZE: usize = 1024;

fn build(
    a: &DatasetArgs,
    data: &Dataset,
    ids: &[String],
    manifest_path: &std::path::Path,
    written: &mut Vec<std::path::PathBuf>,
) -> Result<()> {
    let cfg = crate::common::ConfigBuilder::new().build()?;
    let registrar = Registrar::new(cfg).context("pipeline configuration")?;
    let total = ids.len() * a.perturbations;
    errln!(
        "building {total} samples ({} frames x {} perturbations, seed {}) from {} into {}",
        ids.len(),
        a.perturbations,
        a.seed,
        a.data.display(),
        a.out.display()
    );
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} samples, {per_sec}, eta {eta}")
            .expect("static template"),
    );
    let t0 = Instant::now();
    let mut manifest = Manifest {
        format: "eepnet-dataset-1",
        source: a.data.display().to_string(),
        camera: a.camera,
        seed: a.seed,
        perturbations: a.perturbations,
        max_edges: cfg.max_reflectance_edges().max(cfg.max_camera_edges()),
        map: [cfg.projection.height, cfg.projection.width],
        crop: [cfg.crop.height, cfg.crop.width],
        label_radius_px: LABEL_RADIUS_PX,
        shards: Vec::new(),
        samples: Vec::new(),
    };
    let frames_per_chunk = a.shard_size.div_ceil(a.perturbations).max(1);
    let mut pending: Vec<Sample> = Vec::new();
    let indexed: Vec<(usize, &String)> = ids.iter().enumerate().collect();
    for chunk in indexed.chunks(frames_per_chunk) {
        let made: Vec<Vec<Sample>> = chunk
            .par_iter()
            .map_init(
                || HostWorkspace::new(&cfg),
                |ws, &(fi, id)| -> Result<Vec<Sample>> {
                    let frame = data.load(id)?;
                    let out = (0..a.perturbations)
                        .map(|k| build_sample(&frame, sample_seed(a.seed, fi, k), &registrar, ws))
                        .collect::<Result<Vec<_>>>()?;
                    bar.inc(a.perturbations as u64);
                    Ok(out)
                },
            )
            .collect::<Result<_>>()?;
        pending.extend(made.into_iter().flatten());
        while pending.len() >= a.shard_size {
            let rest = pending.split_off(a.shard_size);
            flush(&a.out, &mut manifest, &pending, &cfg, written)?;
            pending = rest;
        }
    }
    if !pending.is_empty() {
        flush(&a.out, &mut manifest, &pending, &cfg, written)?;
    }
    bar.finish_and_clear();
    let positives: usize = manifest.samples.iter().map(|s| s.positives).sum();
    let lidar: usize = manifest.samples.iter().map(|s| s.n_r).sum();
    let text = serde_json::to_string_pretty(&manifest)?;
    eepnet_io::files::write_atomic(manifest_path, text.as_bytes())?;
    let secs = t0.elapsed().as_secs_f64();
    outln!(
        "wrote {} samples in {} shards to {} in {secs:.1} s ({:.1} samples/s); {:.1} % of LiDAR edges have a true pair",
        manifest.samples.len(),
        manifest.shards.len(),
        a.out.display(),
        manifest.samples.len() as f64 / secs,
        100.0 * positives as f64 / lidar.max(1) as f64
    )?;
    Ok(())
}

fn flush(
    out: &std::path::Path,
    m: &mut Manifest,
    samples: &[Sample],
    cfg: &Config,
    written: &mut Vec<std::path::PathBuf>,
) -> Result<()> {
    let (name, lines) = write_shard(out, m.shards.len(), samples, cfg)?;
    written.push(out.join(&name));
    m.shards.push(name);
    m.samples.extend(lines);
    Ok(())
}
