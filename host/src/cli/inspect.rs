//! `eepnet inspect`: runs the core's front end ([`Registrar::front_end_with`], the shipped
//! stage, on `Config::KITTI` with the map size and wavelet levels of the flags) on one frame of
//! any layout `register` reads, writes pictures of what it made, and prints a JSON summary as the
//! last line (ring count, fill rate, edge counts, timing). With `--iterations N` the timing is
//! the median over N runs (used by `bench/frontend_vs_opencv.py`).

use anyhow::{anyhow, Context, Result};
use clap::Args;
use eepnet_core::frontend::{IndexMap, MapMode, WaveletConfig};

use crate::common::ConfigBuilder;
use eepnet_core::pipeline::{CameraFrame, Config, FrontEnd, Registrar, Stage, Sweep, Workspace};
use eepnet_host::report::picture::{draw_edges, grey, heat_map, save, stack, unfiltered_map};
use eepnet_host::run::register::PerturbedSweep;
use eepnet_host::run::timing::{ms_since, StageClock, StageTimings};
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::dataset::{Dataset, Sample};
use eepnet_io::{errln, outln};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `eepnet inspect`.
#[derive(Args, Debug)]
pub struct InspectArgs {
    /// A dataset directory: KITTI object, odometry or raw layout, or PCD files (detected; camera 2).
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
    /// Map rows, 1 to 4096 (the core's `Config::MAX_SIDE`; 128-beam sensors use 128).
    #[arg(long, default_value_t = Config::KITTI.projection.height)]
    pub height: usize,
    /// Map columns, 1 to 4096 (the core's `Config::MAX_SIDE`).
    #[arg(long, default_value_t = Config::KITTI.projection.width)]
    pub width: usize,
    /// Skip writing pictures.
    #[arg(long)]
    pub no_pictures: bool,
}

/// Largest `--iterations`.
const MAX_ITERATIONS: usize = 10_000;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// What one inspected frame gave.
struct Inspected<'a> {
    sample: &'a Sample,
    sweep: &'a PerturbedSweep,
    config: &'a Config,
    front: FrontEnd,
}

/// Runs `eepnet inspect`.
pub fn inspect(a: &InspectArgs) -> Result<()> {
    anyhow::ensure!(
        a.iterations <= MAX_ITERATIONS,
        "--iterations {}: at most {MAX_ITERATIONS}",
        a.iterations
    );
    if !a.no_pictures {
        eepnet_io::files::check_output_dir(&a.out, "--out")?;
    }
    let sample = Dataset::open(&a.data, 2)?.load(&a.frame)?;
    for w in &sample.warnings {
        errln!("warning: {w}");
    }
    let config = ConfigBuilder::new()
        .map(a.height, a.width, a.levels, sample.points.len())
        .build()?;
    if a.seed.is_some() && sample.calib.is_none() {
        anyhow::bail!(
            "{}: --seed needs the recorded LiDAR -> camera extrinsic (for the ground truth), and none is given",
            sample.sweep_path.display()
        );
    }
    // The paper's protocol: the front end sees the rotated sweep.
    let sweep = PerturbedSweep::new(&sample.points, a.seed);
    let registrar = Registrar::new(config).context("pipeline configuration")?;
    let mut host = HostWorkspace::new(&config);
    let mut ws = host.view()?;
    let points = Sweep {
        points: &sweep.projected,
        rings: sample.rings.as_deref(),
    };
    let camera = CameraFrame {
        rgb: &sample.image.data,
        width: sample.image.width,
        height: sample.image.height,
        intrinsics: sample.intrinsics,
    };
    let mut times = Vec::new();
    let mut front = None;
    for _ in 0..a.iterations.max(1) {
        let mut clock = StageClock::default();
        let t = Instant::now();
        let f = registrar
            .front_end_with(&mut ws, &points, &camera, &mut clock)
            .map_err(|e| anyhow!("{}: {e}", sample.sweep_path.display()))?;
        clock.ms.total = ms_since(t);
        times.push(clock.ms);
        front = Some(f);
    }
    let front = front.context("no run")?;
    let r = Inspected {
        sample: &sample,
        sweep: &sweep,
        config: &config,
        front,
    };
    let pictures = if a.no_pictures {
        Vec::new()
    } else {
        std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
        write_pictures(&a.out, &r, &ws)?
    };
    print_summary(a, &r, &times, &pictures)
}

fn print_summary(
    a: &InspectArgs,
    r: &Inspected<'_>,
    times: &[StageTimings],
    pictures: &[String],
) -> Result<()> {
    let f = &r.front;
    let fill = f.projection.fill_rate(&r.config.projection);
    // Medians over the iterations, microseconds.
    let us = |get: fn(&StageTimings) -> f64| 1e3 * median(times.iter().map(get).collect());
    let front_end_us = us(|t| *t.stage(Stage::FrontEnd));
    let total_us = us(|t| t.total);
    outln!(
        "frame {}: {} points, {} rings ({:?}), fill {:.3}, edges {} / {} (reflectance), {} / {} (camera), {:.0} us",
        r.sample.id,
        r.sample.points.len(),
        f.laser_ids.rings,
        f.laser_ids.method,
        fill,
        f.edges_r.selected,
        f.edges_r.candidates,
        f.edges_c.selected,
        f.edges_c.candidates,
        total_us
    )?;
    let perturbation = r.sweep.perturbation.zip(r.sample.calib).map(|(p, calib)| {
        json!({
            "seed": a.seed,
            "yaw_rad": p.yaw_rad,
            "tx_m": p.tx_m,
            "ty_m": p.ty_m,
            "ground_truth": r.sweep.ground_truth(&calib).to_row_major_4x4().to_vec(),
        })
    });
    let j = json!({
        "frame": r.sample.id,
        "points": r.sample.points.len(),
        "rings": f.laser_ids.rings,
        "laser_id_method": format!("{:?}", f.laser_ids.method),
        "map": [r.config.projection.height, r.config.projection.width],
        "fill_rate": fill,
        "wavelet_levels": r.config.wavelet.levels,
        "wavelet_zeroed": f.wavelet.zeroed,
        "wavelet_kept": f.wavelet.kept,
        "edges_reflectance": f.edges_r.selected,
        "edge_candidates_reflectance": f.edges_r.candidates,
        "edges_camera": f.edges_c.selected,
        "edge_candidates_camera": f.edges_c.candidates,
        "crop_offset": [f.crop.x0, f.crop.y0],
        "iterations": a.iterations.max(1),
        // The core's front end is one stage (Registrar::front_end); `total` is the call.
        "stage_us": { Stage::FrontEnd.key(): front_end_us, "total": total_us },
        "perturbation": perturbation,
        "pictures": pictures,
    });
    outln!("{j}")?;
    Ok(())
}

/// Map rows are drawn 3 times, camera pixels 2 x 2.
const MAP_SCALE: (usize, usize) = (1, 3);
const CAM_SCALE: (usize, usize) = (2, 2);

fn write_pictures(out: &Path, r: &Inspected<'_>, ws: &Workspace<'_>) -> Result<Vec<String>> {
    let cfg = r.config;
    let (h, w) = (cfg.projection.height, cfg.projection.width);
    let rings = r.sample.rings.as_deref();
    let index = ws.index_map();
    let hole = |i: usize| index.get(i).is_none_or(|&k| k == IndexMap::EMPTY);
    let (map_raw, _) = unfiltered_map(&r.sweep.projected, rings, cfg, MapMode::Reflectance)?;
    let map = ws.reflectance_map();
    let raw = grey(&map_raw, h, w, MAP_SCALE, 1.0, hole);
    let filtered = grey(map, h, w, MAP_SCALE, 1.0, |_| false);
    let diff: Vec<f32> = map_raw
        .iter()
        .zip(map)
        .map(|(a, f)| (a - f).abs())
        .collect();
    let removed = heat_map(&diff, h, w, MAP_SCALE, 3.0, |_| false);
    // The depth-mode map of the core (the paper's depth ablation) of the same (rotated) sweep,
    // shown near = bright: `1 - sqrt(range / max)` through the heat ramp.
    let (depth, _) = unfiltered_map(&r.sweep.projected, rings, cfg, MapMode::Depth)?;
    let depth: Vec<f32> = depth
        .iter()
        .map(|&v| {
            if v > 0.0 {
                255.0 * (1.0 - (v / 255.0).sqrt())
            } else {
                0.0
            }
        })
        .collect();
    let depth_img = heat_map(&depth, h, w, MAP_SCALE, 1.0, hole);
    let mut edges_r = grey(map, h, w, MAP_SCALE, 0.7, |_| false);
    draw_edges(&mut edges_r, ws.reflectance_edges(), MAP_SCALE);
    let (cw, ch) = (cfg.crop.width, cfg.crop.height);
    let crop = ws.camera_crop();
    let cam = grey(crop, ch, cw, CAM_SCALE, 1.0, |_| false);
    let mut edges_c = grey(crop, ch, cw, CAM_SCALE, 0.7, |_| false);
    draw_edges(&mut edges_c, ws.camera_edges(), CAM_SCALE);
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
