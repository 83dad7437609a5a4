//! Statistics of a frame, for comparing synthetic frames with real ones: sweep size, the share of
//! points the camera sees, the reflectance map's fill rate, the intensity distribution, edge
//! pixels on both sides (from the core front end, exactly as the pipeline computes them), and how
//! often a LiDAR edge point lands within 2 px of a camera edge pixel under the true extrinsic
//! (the ground-truth match rule of NOTES.md; it measures whether edges co-occur).

use crate::run::workspace::HostWorkspace;
use anyhow::{anyhow, Context, Result};
use eepnet_core::pipeline::{CameraFrame, Config, Registrar, Sweep};
use eepnet_io::dataset::Sample;
use nalgebra::Vector3;

/// The numbers of one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameStats {
    /// Points in the sweep.
    pub points: f64,
    /// Share of points in front of the camera and inside the image, 0..1.
    pub in_view: f64,
    /// Share of the 64 x 1024 map's pixels that hold a point, 0..1.
    pub fill: f64,
    /// Share of points with intensity 0.
    pub zero_intensity: f64,
    /// Intensity deciles 10 %, 20 %, ..., 90 %.
    pub deciles: [f64; 9],
    /// Reflectance-map edge candidates (above threshold) and selected pixels.
    pub edges_r: [f64; 2],
    /// Camera edge candidates and selected pixels.
    pub edges_c: [f64; 2],
    /// Share of selected LiDAR edge points projecting into the crop that have a selected camera
    /// edge pixel within 2 px (true extrinsic).
    pub matched: f64,
    /// Mean of the camera crop's red channel, 0..255.
    pub red_mean: f64,
}

/// The configuration the statistics are taken in: the paper's KITTI preset.
pub const STATS_CONFIG: Config = Config::KITTI;

/// Computes the statistics of `frame` (its camera, its recorded extrinsic) with the core's front
/// end ([`Registrar::front_end`]) on [`STATS_CONFIG`], in `ws` (built for it).
pub fn frame_stats(frame: &Sample, ws: &mut HostWorkspace) -> Result<FrameStats> {
    let opts = STATS_CONFIG;
    let registrar = Registrar::new(opts).context("statistics configuration")?;
    let mut ws = ws.view()?;
    let camera = CameraFrame {
        rgb: &frame.image.data,
        width: frame.image.width,
        height: frame.image.height,
        intrinsics: frame.intrinsics,
    };
    let sweep = Sweep {
        points: &frame.points,
        rings: frame.rings.as_deref(),
    };
    let r = registrar
        .front_end(&mut ws, &sweep, &camera)
        .map_err(|e| anyhow!("{}: {e}", frame.sweep_path.display()))?;
    let k = frame.intrinsics;
    let pose = frame.calib.with_context(|| {
        format!(
            "{}: statistics need the recorded LiDAR -> camera extrinsic",
            frame.sweep_path.display()
        )
    })?;
    let (w, h) = (frame.image.width as f64, frame.image.height as f64);
    let n = frame.points.len().max(1) as f64;
    let in_view = frame
        .points
        .iter()
        .filter(|p| {
            let c = pose.transform(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            k.project(&c)
                .is_some_and(|uv| uv[0] >= 0.0 && uv[0] < w && uv[1] >= 0.0 && uv[1] < h)
        })
        .count() as f64
        / n;
    let mut ints: Vec<f32> = frame.points.iter().map(|p| p[3]).collect();
    ints.sort_by(f32::total_cmp);
    let zero = ints.iter().filter(|&&v| v <= 0.0).count() as f64 / n;
    let deciles = core::array::from_fn(|q| {
        ints.get(ints.len() * (q + 1) / 10).copied().unwrap_or(0.0) as f64
    });
    // Co-occurrence: LiDAR edge points against a 2-px-dilated mask of camera edge pixels.
    let (cw, ch) = (opts.crop.width, opts.crop.height);
    let mut mask = vec![false; cw * ch];
    for e in ws.camera_edges() {
        for dv in -2i32..=2 {
            for du in -2i32..=2 {
                if du * du + dv * dv > 4 {
                    continue;
                }
                let (u, v) = (e.u as i32 + du, e.v as i32 + dv);
                if u >= 0 && v >= 0 && (u as usize) < cw && (v as usize) < ch {
                    mask[v as usize * cw + u as usize] = true;
                }
            }
        }
    }
    let kc = r.crop.intrinsics(&k);
    let (mut inside, mut hit) = (0usize, 0usize);
    let wm = opts.projection.width;
    let index = ws.index_map();
    for e in ws.reflectance_edges() {
        let Some(&i) = index.get(e.v as usize * wm + e.u as usize) else {
            continue;
        };
        let Some(p) = frame.points.get(i as usize) else {
            continue;
        };
        let c = pose.transform(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        let Some(uv) = kc.project(&c) else { continue };
        let (u, v) = (uv[0].round(), uv[1].round());
        if u < 0.0 || v < 0.0 || u >= cw as f64 || v >= ch as f64 {
            continue;
        }
        inside += 1;
        hit += usize::from(mask[v as usize * cw + u as usize]);
    }
    let crop = ws.camera_crop();
    let red_mean = crop.iter().map(|&v| v as f64).sum::<f64>() / crop.len().max(1) as f64;
    Ok(FrameStats {
        points: frame.points.len() as f64,
        in_view,
        fill: r.projection.fill_rate(&opts.projection) as f64,
        zero_intensity: zero,
        deciles,
        edges_r: [r.edges_r.candidates as f64, r.edges_r.selected as f64],
        edges_c: [r.edges_c.candidates as f64, r.edges_c.selected as f64],
        matched: if inside > 0 {
            hit as f64 / inside as f64
        } else {
            0.0
        },
        red_mean,
    })
}

/// Named rows of a [`FrameStats`] (for tables).
pub fn rows(s: &FrameStats) -> Vec<(String, f64)> {
    let mut v = vec![
        ("points per sweep".to_string(), s.points),
        ("share in camera view".into(), s.in_view),
        ("map fill rate (64 x 1024)".into(), s.fill),
        ("intensity = 0 share".into(), s.zero_intensity),
    ];
    for (q, d) in s.deciles.iter().enumerate() {
        v.push((format!("intensity decile {}0 %", q + 1), *d));
    }
    v.push(("reflectance edge candidates".into(), s.edges_r[0]));
    v.push(("reflectance edges selected".into(), s.edges_r[1]));
    v.push(("camera edge candidates".into(), s.edges_c[0]));
    v.push(("camera edges selected".into(), s.edges_c[1]));
    v.push(("LiDAR edges with camera edge <= 2 px".into(), s.matched));
    v.push(("camera crop red mean".into(), s.red_mean));
    v
}

/// Mean and standard deviation of each row over frames.
pub fn summarise(all: &[FrameStats]) -> Vec<(String, f64, f64)> {
    let Some(first) = all.first() else {
        return Vec::new();
    };
    let names = rows(first);
    let n = all.len() as f64;
    names
        .iter()
        .enumerate()
        .map(|(k, (name, _))| {
            let vals: Vec<f64> = all.iter().map(|s| rows(s)[k].1).collect();
            let mean = vals.iter().sum::<f64>() / n;
            let var = vals.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
            (name.clone(), mean, var.sqrt())
        })
        .collect()
}
