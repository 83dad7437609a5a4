//! `eepnet inspect`: runs the front end on one KITTI frame, writes pictures of every stage, and
//! prints a JSON summary as the last line (ring count, fill rate, edge counts, stage timings).
//! With `--iterations N` the stage timings are medians over N runs (used by
//! `bench/frontend_vs_opencv.py`).

use anyhow::{Context, Result};
use clap::Args;
use eepnet_core::frontend::{
    project, FrontendError, IndexMap, MapMode, ProjectionConfig, ReflectanceMap, WaveletConfig,
};
use eepnet_core::pipeline::Config;
use eepnet_host::io::kitti::{load_frame, KittiFrame};
use eepnet_host::outln;
use eepnet_host::report::picture::{draw_edges, grey, heat_map, save, stack};
use eepnet_host::run::frontend_run::{
    run_frontend, FrontendBuffers, FrontendOptions, FrontendReport, StageMicros,
};
use eepnet_host::run::register::draw_perturbation;
use serde_json::json;
use std::path::{Path, PathBuf};

/// Arguments of `eepnet inspect`.
#[derive(Args, Debug)]
pub struct InspectArgs {
    /// KITTI object-layout directory (velodyne/, image_2/, calib/).
    #[arg(long)]
    pub data: PathBuf,
    /// Frame id, e.g. 000000.
    #[arg(long)]
    pub frame: String,
    /// Directory for the pictures (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Runs of the front end; timings are medians (at most 10000).
    #[arg(long, default_value_t = 1)]
    pub iterations: usize,
    /// Apply the paper's perturbation drawn from this seed (rotate, project, translate).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Wavelet levels.
    #[arg(long, default_value_t = WaveletConfig::PAPER.levels)]
    pub levels: u8,
    /// Map rows (at most 512).
    #[arg(long, default_value_t = Config::KITTI.projection.height)]
    pub height: usize,
    /// Map columns (at most 8192).
    #[arg(long, default_value_t = Config::KITTI.projection.width)]
    pub width: usize,
    /// Skip writing pictures.
    #[arg(long)]
    pub no_pictures: bool,
}

/// Largest `--height`: 512 rows (128-beam sensors use 128).
const MAX_MAP_HEIGHT: usize = 512;
/// Largest `--width`: 8192 columns (4 x the densest common map).
const MAX_MAP_WIDTH: usize = 8192;
/// Largest `--iterations`.
const MAX_ITERATIONS: usize = 10_000;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

fn median_micros(all: &[StageMicros]) -> StageMicros {
    let m = |f: fn(&StageMicros) -> f64| median(all.iter().map(f).collect());
    StageMicros {
        laser_ids: m(|s| s.laser_ids),
        projection: m(|s| s.projection),
        wavelet: m(|s| s.wavelet),
        edges_reflectance: m(|s| s.edges_reflectance),
        camera: m(|s| s.camera),
        edges_camera: m(|s| s.edges_camera),
        total: m(|s| s.total),
    }
}

/// Runs `eepnet inspect`.
pub fn inspect(a: &InspectArgs) -> Result<()> {
    anyhow::ensure!(
        (1..=MAX_MAP_HEIGHT).contains(&a.height) && (1..=MAX_MAP_WIDTH).contains(&a.width),
        "--height {} --width {}: the map is at most {MAX_MAP_HEIGHT} x {MAX_MAP_WIDTH}",
        a.height,
        a.width
    );
    anyhow::ensure!(
        a.iterations <= MAX_ITERATIONS,
        "--iterations {}: at most {MAX_ITERATIONS}",
        a.iterations
    );
    if !a.no_pictures {
        eepnet_host::io::files::check_output_dir(&a.out, "--out")?;
    }
    let frame = load_frame(&a.data, &a.frame)?;
    let mut opts = FrontendOptions::default();
    opts.wavelet.levels = a.levels;
    opts.projection.height = a.height;
    opts.projection.width = a.width;
    let calib = frame.calib.velo_to_cam(2)?;
    let perturb = a.seed.map(|s| (draw_perturbation(s), calib));
    let mut bufs = FrontendBuffers::default();
    let mut times = Vec::new();
    let mut report = None;
    for _ in 0..a.iterations.max(1) {
        let mut points = frame.points.clone();
        let r = run_frontend(&mut points, &frame.image, &opts, perturb, &mut bufs)?;
        times.push(r.micros);
        report = Some(r);
    }
    let report = report.context("no run")?;
    let pictures = if a.no_pictures {
        Vec::new()
    } else {
        std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
        write_pictures(&a.out, &frame, &opts, &report, &bufs)?
    };
    print_summary(a, &frame, &opts, &report, median_micros(&times), &pictures)
}

fn print_summary(
    a: &InspectArgs,
    frame: &KittiFrame,
    opts: &FrontendOptions,
    r: &FrontendReport,
    t: StageMicros,
    pictures: &[String],
) -> Result<()> {
    let fill = r.projection.fill_rate(&opts.projection);
    outln!(
        "frame {}: {} points, {} rings ({:?}), fill {:.3}, edges {} / {} (reflectance), {} / {} (camera), {:.0} us",
        frame.id,
        frame.points.len(),
        r.laser_ids.rings,
        r.laser_ids.method,
        fill,
        r.edges_reflectance.selected,
        r.edges_reflectance.candidates,
        r.edges_camera.selected,
        r.edges_camera.candidates,
        t.total
    )?;
    let perturbation = r.perturbed.map(|p| {
        json!({
            "seed": a.seed,
            "yaw_rad": p.perturbation.yaw_rad,
            "tx_m": p.perturbation.tx_m,
            "ty_m": p.perturbation.ty_m,
            "ground_truth": p.ground_truth.to_row_major_4x4().to_vec(),
        })
    });
    let j = json!({
        "frame": frame.id,
        "points": frame.points.len(),
        "rings": r.laser_ids.rings,
        "laser_id_method": format!("{:?}", r.laser_ids.method),
        "map": [opts.projection.height, opts.projection.width],
        "fill_rate": fill,
        "wavelet_levels": opts.wavelet.levels,
        "wavelet_zeroed": r.wavelet.zeroed,
        "wavelet_kept": r.wavelet.kept,
        "edges_reflectance": r.edges_reflectance.selected,
        "edge_candidates_reflectance": r.edges_reflectance.candidates,
        "edges_camera": r.edges_camera.selected,
        "edge_candidates_camera": r.edges_camera.candidates,
        "crop_offset": [r.crop.x0, r.crop.y0],
        "iterations": a.iterations.max(1),
        "stage_us": t,
        "perturbation": perturbation,
        "pictures": pictures,
    });
    outln!("{j}")?;
    Ok(())
}

/// Map rows are drawn 3 times, camera pixels 2 x 2.
const MAP_SCALE: (usize, usize) = (1, 3);
const CAM_SCALE: (usize, usize) = (2, 2);

fn write_pictures(
    out: &Path,
    frame: &KittiFrame,
    opts: &FrontendOptions,
    r: &FrontendReport,
    b: &FrontendBuffers,
) -> Result<Vec<String>> {
    let (h, w) = (opts.projection.height, opts.projection.width);
    let hole = |i: usize| b.index.get(i).is_none_or(|&k| k == IndexMap::EMPTY);
    let raw = grey(&b.map_raw, h, w, MAP_SCALE, 1.0, hole);
    let filtered = grey(&b.map, h, w, MAP_SCALE, 1.0, |_| false);
    let diff: Vec<f32> = b
        .map_raw
        .iter()
        .zip(&b.map)
        .map(|(a, f)| (a - f).abs())
        .collect();
    let removed = heat_map(&diff, h, w, MAP_SCALE, 3.0, |_| false);
    let depth = depth_map(frame, opts, r, b)?;
    let depth_img = heat_map(&depth, h, w, MAP_SCALE, 1.0, hole);
    let mut edges_r = grey(&b.map, h, w, MAP_SCALE, 0.7, |_| false);
    let n_r = r.edges_reflectance.selected;
    draw_edges(&mut edges_r, &b.edges_reflectance[..n_r], MAP_SCALE);
    let (cw, ch) = opts.crop;
    let cam = grey(&b.camera, ch, cw, CAM_SCALE, 1.0, |_| false);
    let mut edges_c = grey(&b.camera, ch, cw, CAM_SCALE, 0.7, |_| false);
    let n_c = r.edges_camera.selected;
    draw_edges(&mut edges_c, &b.edges_camera[..n_c], CAM_SCALE);
    let files = [
        ("reflectance_raw.png", &raw),
        ("reflectance_filtered.png", &filtered),
        ("wavelet_removed.png", &removed),
        ("depth.png", &depth_img),
        ("edges_reflectance.png", &edges_r),
        ("camera_red.png", &cam),
        ("edges_camera.png", &edges_c),
    ];
    let mut names = Vec::new();
    for (name, img) in files {
        save(img, &out.join(name))?;
        names.push(name.to_string());
    }
    let overview = stack(&[&raw, &filtered, &removed, &edges_r]);
    save(&overview, &out.join("reflectance_stages.png"))?;
    names.push("reflectance_stages.png".into());
    Ok(names)
}

/// The depth-mode map of the core (the paper's depth ablation) of the same (rotated) sweep,
/// shown near = bright: `1 - sqrt(range / max)` through the heat ramp.
fn depth_map(
    frame: &KittiFrame,
    opts: &FrontendOptions,
    r: &FrontendReport,
    b: &FrontendBuffers,
) -> Result<Vec<f32>> {
    let (h, w) = (opts.projection.height, opts.projection.width);
    let mut points = frame.points.clone();
    if let Some(p) = r.perturbed {
        p.perturbation.rotate(&mut points);
    }
    let cfg = ProjectionConfig {
        mode: MapMode::Depth,
        rings: r.laser_ids.rings.max(opts.projection.rings),
        ..opts.projection
    };
    let (mut px, mut ix) = (vec![0.0f32; h * w], vec![0u32; h * w]);
    let e = |e: FrontendError| anyhow::anyhow!("{e}");
    let mut map = ReflectanceMap::new(&mut px, h, w).map_err(e)?;
    let mut index = IndexMap::new(&mut ix, h, w).map_err(e)?;
    project(&points, &b.laser_ids, &cfg, &mut map, &mut index).map_err(e)?;
    Ok(px
        .iter()
        .map(|&v| {
            if v > 0.0 {
                255.0 * (1.0 - (v / 255.0).sqrt())
            } else {
                0.0
            }
        })
        .collect())
}
