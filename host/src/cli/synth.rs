//! `eepnet synth`: writes synthetic frames in the KITTI object layout, or (with `--stats`)
//! prints their statistics beside those of real frames, or (with `--pictures`) draws them beside
//! a real frame.

use anyhow::{bail, Context, Result};
use clap::Args;
use eepnet_core::frontend::{IndexMap, MapMode};
use eepnet_host::report::frame_stats::{frame_stats, summarise, FrameStats, STATS_CONFIG};
use eepnet_host::report::picture::{grey, heat, heat_map, save, stack, unfiltered_map};
use eepnet_host::run::workspace::HostWorkspace;
use eepnet_io::dataset::{Dataset, Sample};
use eepnet_io::{errln, outln};
use eepnet_synth::{render_frame, write_frame, SynthOptions};
use image::{Rgb, RgbImage};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `eepnet synth`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:\n  \
    eepnet synth --out /tmp/synth --frames 100 --seed 7\n  \
    eepnet synth --stats --real ../shared/data/kitti --frames 20 --seed 7\n  \
    eepnet synth --pictures docs/synth --frames 3 --seed 7 --real ../shared/data/kitti\n\
The same --seed (and --start, --frames, jitter) always gives byte-identical files.")]
pub struct SynthArgs {
    /// Output directory (KITTI object layout: velodyne/, image_2/, calib/, synth.json), built
    /// beside it and swapped in whole at the end; an existing one may hold only these names.
    #[arg(long, required_unless_present_any = ["stats", "pictures", "time_only"])]
    pub out: Option<PathBuf>,
    /// Number of frames (at least 1; --start + --frames at most 1000000, six-digit ids).
    #[arg(long, default_value_t = 10)]
    pub frames: u32,
    /// Seed of the frame stream.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Index of the first frame (frame ids are zero-padded indices).
    #[arg(long, default_value_t = 0)]
    pub start: u32,
    /// Per-frame jitter of Tr_velo_to_cam: rotation standard deviation per axis, degrees.
    #[arg(long, default_value_t = 0.0)]
    pub jitter_deg: f64,
    /// Per-frame jitter of Tr_velo_to_cam: translation standard deviation per axis, metres.
    #[arg(long, default_value_t = 0.0)]
    pub jitter_m: f64,
    /// Rig: camera azimuth about the LiDAR's +z, degrees (0: KITTI's forward camera; 90: a
    /// left side camera). The rig flags move KITTI's camera 2 alike in every frame.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub rig_azimuth_deg: f64,
    /// Rig: camera pitch, degrees (about its x; positive looks down).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub rig_pitch_deg: f64,
    /// Rig: camera roll, degrees (about its optical axis).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub rig_roll_deg: f64,
    /// Rig: lever arm added to the camera centre, `x,y,z` in the LiDAR frame, metres.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub rig_lever_m: Option<Vec<f64>>,
    /// The simulated LiDAR: its laser elevations (the ring count) and azimuth step.
    #[arg(long, value_enum, default_value_t = LidarArg::Hdl64)]
    pub lidar: LidarArg,
    /// Intensity written per unit of reflectance: 1 as KITTI's files (0..1, two decimals), 255
    /// as most drivers' 8-bit intensity (whole numbers); 1 to 65535.
    #[arg(long, default_value_t = 1.0)]
    pub intensity_scale: f32,
    /// Image width, pixels, 64 to 4096 (KITTI: 1242); the intrinsics scale with it.
    #[arg(long, default_value_t = 1242)]
    pub image_width: usize,
    /// Image height, pixels, 64 to 4096 (KITTI: 375).
    #[arg(long, default_value_t = 375)]
    pub image_height: usize,
    /// Focal length relative to KITTI's at this image size, 0.2 to 5 (0.5: twice the field of
    /// view); the principal point is kept.
    #[arg(long, default_value_t = 1.0)]
    pub focal_scale: f64,
    /// Print a statistics table of the synthetic frames beside the real frames of --real
    /// (renders in memory; writes nothing unless --out is given).
    #[arg(long)]
    pub stats: bool,
    /// Real frames for --stats and --pictures (any layout `register` reads; camera 2).
    #[arg(long, default_value = "../shared/data/kitti")]
    pub real: PathBuf,
    /// Draw camera image, projected sweep, reflectance map and depth map of each synthetic frame
    /// and of the first real frame (or --real-frame) into this directory.
    #[arg(long)]
    pub pictures: Option<PathBuf>,
    /// The real frame drawn by --pictures (default: the first).
    #[arg(long)]
    pub real_frame: Option<String>,
    /// Render the frames and report the time per frame, writing nothing.
    #[arg(long)]
    pub time_only: bool,
}

/// `--lidar`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LidarArg {
    /// Velodyne HDL-64E as KITTI recorded it (64 rings).
    Hdl64,
    /// Velodyne VLP-16 (16 rings, +-15 deg).
    Vlp16,
    /// Velodyne HDL-32E (32 rings, +10.7 to -30.7 deg).
    Hdl32,
    /// Ouster OS1-128 (128 rings, +-22.5 deg, 1024 columns); register it with `--map-rows 128`.
    Os128,
}

impl LidarArg {
    fn model(self) -> eepnet_synth::LidarModel {
        use eepnet_synth::LidarModel as M;
        match self {
            Self::Hdl64 => M::Hdl64,
            Self::Vlp16 => M::Vlp16,
            Self::Hdl32 => M::Hdl32,
            Self::Os128 => M::Os128,
        }
    }
}

/// One past the last frame index (ids are six digits).
const MAX_FRAME_END: u64 = 1_000_000;

/// Written last, when every frame of the set is on disk: the set's parameters.
const COMPLETE_MARK: &str = "synth.json";
/// Every name `synth` writes into `--out`; an existing `--out` may hold only these (it is
/// replaced whole).
const OUTPUT_NAMES: &[&str] = &["velodyne", "image_2", "calib", COMPLETE_MARK];

/// The rig and sensor `a` asks for; a value out of its range is a usage error (exit status 2).
fn options(a: &SynthArgs) -> Result<SynthOptions> {
    if !(a.jitter_deg.is_finite()
        && a.jitter_deg >= 0.0
        && a.jitter_m.is_finite()
        && a.jitter_m >= 0.0)
    {
        crate::usage!("--jitter-deg and --jitter-m must be finite and not negative");
    }
    let lever = a.rig_lever_m.clone().unwrap_or_else(|| vec![0.0; 3]);
    if lever.len() != 3 {
        crate::usage!(
            "--rig-lever-m takes three numbers, x,y,z (metres), not {}",
            lever.len()
        );
    }
    let rig = eepnet_synth::Rig {
        azimuth_deg: a.rig_azimuth_deg,
        pitch_deg: a.rig_pitch_deg,
        roll_deg: a.rig_roll_deg,
        lever_m: [lever[0], lever[1], lever[2]],
    };
    if !([rig.azimuth_deg, rig.pitch_deg, rig.roll_deg]
        .iter()
        .all(|v| v.is_finite() && v.abs() <= 360.0)
        && rig.lever_m.iter().all(|v| v.is_finite() && v.abs() <= 10.0))
    {
        crate::usage!("--rig-azimuth-deg, --rig-pitch-deg and --rig-roll-deg must be finite, at most 360 in size; --rig-lever-m three finite numbers of at most 10 m");
    }
    let sizes = [a.image_width, a.image_height];
    if !sizes.iter().all(|n| (64..=4096).contains(n)) {
        crate::usage!(
            "--image-width {} and --image-height {}: each must be 64 to 4096 pixels",
            a.image_width,
            a.image_height
        );
    }
    if !(a.focal_scale.is_finite() && (0.2..=5.0).contains(&a.focal_scale)) {
        crate::usage!("--focal-scale {}: must be 0.2 to 5", a.focal_scale);
    }
    if !(a.intensity_scale.is_finite() && (1.0..=65535.0).contains(&a.intensity_scale)) {
        crate::usage!(
            "--intensity-scale {}: must be 1 to 65535",
            a.intensity_scale
        );
    }
    Ok(SynthOptions {
        width: a.image_width,
        height: a.image_height,
        focal_scale: a.focal_scale,
        lidar: eepnet_synth::LidarConfig {
            intensity_scale: a.intensity_scale,
            ..eepnet_synth::LidarConfig::of(a.lidar.model())
        },
        jitter_deg: a.jitter_deg,
        jitter_m: a.jitter_m,
        rig,
    })
}

fn bar(n: u32, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(u64::from(n));
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// Runs `eepnet synth`.
pub fn synth(a: &SynthArgs) -> Result<()> {
    let opts = options(a)?;
    // Every bound before the first frame is written.
    if a.frames == 0 {
        bail!("--frames must be at least 1");
    }
    if u64::from(a.start) + u64::from(a.frames) > MAX_FRAME_END {
        bail!(
            "--start {} + --frames {}: frame ids end at {} (six digits)",
            a.start,
            a.frames,
            MAX_FRAME_END - 1
        );
    }
    if let Some(id) = &a.real_frame {
        eepnet_io::files::check_frame_id(id, 1)?;
    }
    if let Some(dir) = &a.out {
        eepnet_io::output::check_set(dir, "--out", OUTPUT_NAMES)?;
    }
    if let Some(dir) = &a.pictures {
        eepnet_io::files::check_output_dir(dir, "--pictures")?;
    }
    // The frames are built beside --out and swapped in whole at the end (an error or an
    // interrupted run leaves the previous set as it was); synth.json marks the set complete.
    let set = match &a.out {
        Some(dir) => Some(eepnet_io::output::OutputSet::begin(
            dir,
            "--out",
            OUTPUT_NAMES,
        )?),
        None => None,
    };
    let pb = bar(a.frames, "synth");
    let t0 = Instant::now();
    let mut render_s = 0.0;
    let mut stats = Vec::new();
    let mut ws = HostWorkspace::new(&STATS_CONFIG);
    for i in 0..a.frames {
        let index = a
            .start
            .checked_add(i)
            .context("--start + --frames overflows")?;
        let t = Instant::now();
        let frame = render_frame(a.seed, index, &opts)?;
        render_s += t.elapsed().as_secs_f64();
        let id = format!("{index:06}");
        if let Some(set) = &set {
            write_frame(set.dir(), &id, &frame)?;
        }
        let sample = Sample::from_kitti(&frame.to_kitti(&id), 2)?;
        if a.stats {
            stats.push(frame_stats(&sample, &mut ws)?);
        }
        if let Some(dir) = &a.pictures {
            pictures(&sample, &dir.join(format!("synth_s{}_{id}.png", a.seed)))?;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let n = f64::from(a.frames.max(1));
    errln!(
        "{} frames in {:.2} s: {:.3} s per frame rendering ({:.2} frames/s), {:.3} s per frame in all",
        a.frames,
        t0.elapsed().as_secs_f64(),
        render_s / n,
        n / render_s.max(1e-9),
        t0.elapsed().as_secs_f64() / n
    );
    if let (Some(dir), Some(set)) = (&a.out, set) {
        let mark = serde_json::json!({
            "format": "eepnet-synth-1",
            "complete": true,
            "seed": a.seed,
            "start": a.start,
            "frames": a.frames,
            "jitter_deg": a.jitter_deg,
            "jitter_m": a.jitter_m,
            "lidar": opts.lidar.model.name(),
            "rings": opts.lidar.model.elevations().len(),
            "intensity_scale": opts.lidar.intensity_scale,
            "image": [opts.width, opts.height],
            "focal_scale": opts.focal_scale,
            "rig": {
                "azimuth_deg": opts.rig.azimuth_deg,
                "pitch_deg": opts.rig.pitch_deg,
                "roll_deg": opts.rig.roll_deg,
                "lever_m": opts.rig.lever_m,
            },
        });
        eepnet_io::files::write_atomic(&set.path(COMPLETE_MARK), format!("{mark:#}\n").as_bytes())?;
        set.commit()?;
        outln!("wrote {} frames to {}", a.frames, dir.display())?;
    }
    if let Some(dir) = &a.pictures {
        let data = Dataset::open(&a.real, 2)?;
        let ids = data.frame_ids()?;
        if let Some(id) = a.real_frame.as_ref().or(ids.first()) {
            let real = data.load(id)?;
            // Frame ids of grouped layouts hold a '/'.
            let name = id.replace('/', "_");
            pictures(&real, &dir.join(format!("real_{name}.png")))?;
        }
    }
    if a.stats {
        print_stats(&a.real, &stats, &mut ws)?;
    }
    Ok(())
}

fn print_stats(real_dir: &Path, synth: &[FrameStats], ws: &mut HostWorkspace) -> Result<()> {
    let data = Dataset::open(real_dir, 2)?;
    let ids = data.frame_ids()?;
    if ids.is_empty() {
        bail!("{} holds no frames", real_dir.display());
    }
    let mut real = Vec::new();
    for id in &ids {
        let f = data.load(id)?;
        for w in &f.warnings {
            errln!("warning: {w}");
        }
        real.push(frame_stats(&f, ws)?);
    }
    let (r, s) = (summarise(&real), summarise(synth));
    outln!(
        "| statistic | real ({} frames) | synthetic ({} frames) |",
        real.len(),
        synth.len()
    )?;
    outln!("|---|---|---|")?;
    for (x, y) in r.iter().zip(&s) {
        let f = |m: f64, sd: f64| {
            if m.abs() >= 100.0 {
                format!("{m:.0} +- {sd:.0}")
            } else {
                format!("{m:.3} +- {sd:.3}")
            }
        };
        outln!("| {} | {} | {} |", x.0, f(x.1, x.2), f(y.1, y.2))?;
    }
    Ok(())
}

/// Two pictures beside `path`: `*_camera.png` (the camera image over the sweep projected on it
/// with the frame's extrinsic, coloured by range), `*_maps.png` (the 64 x 1024 reflectance map
/// over the depth map, rows drawn twice; navy = no point).
fn pictures(frame: &Sample, path: &Path) -> Result<()> {
    let cfg = STATS_CONFIG;
    let rings = frame.rings.as_deref();
    let (map, index) = unfiltered_map(&frame.points, rings, &cfg, MapMode::Reflectance)?;
    let (w, h) = (frame.image.width as u32, frame.image.height as u32);
    let cam = RgbImage::from_raw(w, h, frame.image.data.clone()).context("image size")?;
    let half = |im: &RgbImage| {
        image::imageops::resize(
            im,
            w * 2 / 5,
            h * 2 / 5,
            image::imageops::FilterType::Triangle,
        )
    };
    // The sweep over the image, coloured by range (near = bright).
    let mut overlay = image::imageops::colorops::grayscale(&cam);
    let mut over = RgbImage::from_fn(w, h, |x, y| {
        let g = overlay.get_pixel_mut(x, y).0[0] / 2;
        Rgb([g, g, g])
    });
    let k = frame.intrinsics;
    let pose = frame.calib.with_context(|| {
        format!(
            "{}: the picture needs the recorded LiDAR -> camera extrinsic",
            frame.sweep_path.display()
        )
    })?;
    for p in &frame.points {
        let c = pose.transform(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        if let Some(uv) = k.project(&c) {
            let (u, v) = (uv[0].floor(), uv[1].floor());
            if u >= 0.0 && v >= 0.0 && u < w as f64 - 1.0 && v < h as f64 - 1.0 {
                let col = heat(1.0 - (c.z as f32 / 60.0).min(1.0).sqrt());
                for (du, dv) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    over.put_pixel(u as u32 + du, v as u32 + dv, Rgb(col));
                }
            }
        }
    }
    let (mh, mw) = (cfg.projection.height, cfg.projection.width);
    let hole = |i: usize| index.get(i).is_none_or(|&k| k == IndexMap::EMPTY);
    let refl = grey(&map, mh, mw, (1, 2), 1.0, hole);
    let depth: Vec<f32> = index
        .iter()
        .map(|&i| match frame.points.get(i as usize) {
            Some(p) if i != IndexMap::EMPTY => {
                let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                255.0 * (1.0 - (r / 80.0).min(1.0).sqrt())
            }
            _ => 0.0,
        })
        .collect();
    let depth_img = heat_map(&depth, mh, mw, (1, 2), 1.0, hole);
    let stem = path.with_extension("");
    let name = |part: &str| PathBuf::from(format!("{}_{part}.png", stem.display()));
    save(&stack(&[&half(&cam), &half(&over)]), &name("camera"))?;
    save(&stack(&[&refl, &depth_img]), &name("maps"))
}
