//! Pooled dense refinement: from a coarse pose, all 6 degrees of freedom of the LiDAR -> camera
//! extrinsic over all frames of a recording at once, on a whole-image objective (issue 25).
//!
//! **Objective** (Levinson and Thrun's edge alignment, [`Objective::Edges`]): per frame, the LiDAR
//! points at depth discontinuities (the nearer point of a range jump along its scan line) and at
//! reflectance edges, each weighted by the size of the jump ([`lidar_edges`]); and the camera
//! image's gradient magnitude at full resolution, normalised by its 98th percentile and clipped
//! to 1 ([`image_edges`]), blurred by a Gaussian of `sigma` pixels. The score of a pose is the
//! weighted mean of the blurred map, bilinearly interpolated, at the projections of the edge
//! points (0 outside the image), averaged over frames. It is smooth in the pose (the blur and the
//! interpolation), so a pattern search converges below a pixel.
//!
//! The alternative measured ([`Objective::Mi`], Pandey et al.): mutual information between the
//! LiDAR reflectance of every point in view and the image's grey level under it (32 x 32 joint
//! histogram, bilinear in the image, over all frames). docs/calibrate.md has the comparison and
//! why edges are the default.
//!
//! **Parameters**: `x = (wx, wy, wz, vx, vy, vz)` perturbs a pose `T0` in the camera frame,
//! `R = Exp(w) R0`, `t = Exp(w) t0 + v`: a rotation about the camera centre (it moves every pixel
//! alike, whatever the depth) and a translation of the camera (it moves a pixel by `f v / z`).
//! Axis names: `rx` (tilt, about the camera's x), `ry` (pan, about its y), `rz` (roll, about the
//! optical axis), `tx`, `ty`, `tz` (right, down, forward).
//!
//! **Search** ([`refine`]): multi-start at the coarsest blur (every start pose given, each with
//! tilt, pan and roll offsets), a compass (pattern) search on the best few, then the best one
//! through the finer blurs, each level's steps from two pixels down to a sixteenth of the blur.
//!
//! **Honesty** ([`profile`]): the score sampled along each axis around the optimum gives each
//! axis's curvature, whether the optimum is a clear peak, and a per-axis resolution; per-frame
//! refinements from the pooled optimum ([`per_frame`]) give the frames' agreement and the spread
//! behind the one-sigma uncertainty.

use eepnet_core::frontend::EdgePixel;
use eepnet_core::prior::EdgeField;
use eepnet_core::{Intrinsics, Pose};
use nalgebra::{Rotation3, Vector3};
use serde::Serialize;

use eepnet_io::rgb::RgbImage;

/// Names of the six parameters (module doc).
pub const AXES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

/// A LiDAR point kept for the objective.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgePoint {
    /// Point, sweep coordinates, metres.
    pub p: [f32; 3],
    /// Weight, (0, 1].
    pub w: f32,
    /// Reflectance, 0..1.
    pub refl: f32,
}

/// Which whole-image objective.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// LiDAR depth and reflectance edges on the blurred image gradient magnitude.
    Edges,
    /// Mutual information between reflectance and grey level.
    Mi,
}

/// One frame as the refinement sees it.
#[derive(Debug, Clone)]
pub struct FrameEdges {
    /// Frame id.
    pub id: String,
    /// Camera matrix.
    pub k: Intrinsics,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// LiDAR edge points.
    pub points: Vec<EdgePoint>,
    /// All points (subsampled) with their reflectance, for the MI objective.
    pub all_points: Vec<EdgePoint>,
    /// Image gradient magnitude, 0..1, row-major.
    pub edges: Vec<f32>,
    /// Grey level, 0..1, row-major (MI objective).
    pub grey: Vec<f32>,
    /// Median depth of the edge points under the start pose, metres (sets translation steps).
    pub depth: f64,
}

/// Settings of the refinement.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineConfig {
    /// The objective.
    pub objective: Objective,
    /// Blur of each level, pixels, coarse to fine.
    pub sigmas: Vec<f64>,
    /// Pitch (about the camera x) offsets tried at the coarsest level, degrees.
    pub tilt_offsets_deg: Vec<f64>,
    /// Pan (about the camera y) offsets tried, degrees.
    pub pan_offsets_deg: Vec<f64>,
    /// Roll (about the optical axis) offsets tried, degrees.
    pub roll_offsets_deg: Vec<f64>,
    /// Starts kept for the coarse pattern search.
    pub keep_starts: usize,
    /// Also scan the full circle of azimuths (a level camera at the LiDAR origin, pitched and
    /// rolled by the offsets) pooled over all frames at the coarsest blur: the frames' own
    /// coarse poses are often wrong where the rig is not level.
    pub scan_azimuth_step_deg: Option<f64>,
    /// Where the full-circle scan puts the camera along its own optical axis, metres (0: at the
    /// LiDAR's origin; negative: ahead of it, toward the scene). Each scanned rotation is scored
    /// at each of these. A camera on the vehicle's skin looking out has the LiDAR (on the roof,
    /// near the middle) behind it along its axis, by up to about a metre for a side or rear
    /// camera; at the coarse blur the true rotation scored with the camera at the origin can
    /// fall below a wrong direction (synthetic drive `side43`, the LiDAR 0.94 m behind the
    /// camera: 2.87 at the origin against 4.31 at the true pose and 3.83 for the best wrong
    /// direction). Only offsets `<= 0`: moving the camera forward only narrows the azimuth band
    /// a point in view can lie in, so the scan's band (computed at the origin) stays a superset.
    pub scan_forward_m: Vec<f64>,
    /// Most edge points per frame.
    pub max_points: usize,
    /// Least edge points in view of a frame for it to count.
    pub min_points: usize,
    /// Most rotation from the start pose, degrees (per axis).
    pub max_rotation_deg: f64,
    /// Most translation from the start pose, metres (per axis).
    pub max_translation_m: f64,
    /// Most evaluations of one compass search.
    pub max_evals: usize,
}

/// The largest translation step of a compass search, metres.
pub const MAX_TRANSLATION_STEP_M: f64 = 0.2;

impl RefineConfig {
    /// The search bounds as parameters.
    pub fn bound(&self) -> [f64; 6] {
        let r = self.max_rotation_deg.to_radians();
        let t = self.max_translation_m;
        [r, r, r, t, t, t]
    }
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            objective: Objective::Edges,
            sigmas: vec![16.0, 8.0, 4.0, 2.0, 1.0],
            tilt_offsets_deg: vec![-6.0, -3.0, 0.0, 3.0, 6.0],
            pan_offsets_deg: vec![-2.0, 0.0, 2.0],
            roll_offsets_deg: vec![-3.0, 0.0, 3.0],
            keep_starts: 8,
            scan_azimuth_step_deg: Some(1.0),
            scan_forward_m: vec![0.0, -0.5, -1.0],
            max_points: 4000,
            min_points: 50,
            max_rotation_deg: 10.0,
            max_translation_m: 1.5,
            max_evals: 1000,
        }
    }
}

/// `T0` perturbed by `x` (module doc).
pub fn apply(t0: &Pose, x: &[f64; 6]) -> Pose {
    let r = Rotation3::new(Vector3::new(x[0], x[1], x[2]));
    Pose::new(
        r * t0.rotation,
        r * t0.translation + Vector3::new(x[3], x[4], x[5]),
    )
}

/// The `x` with `apply(t0, x) == t` (inverse of [`apply`]).
pub fn delta(t0: &Pose, t: &Pose) -> [f64; 6] {
    let r = t.rotation * t0.rotation.inverse();
    let w = r.scaled_axis();
    let v = t.translation - r * t0.translation;
    [w.x, w.y, w.z, v.x, v.y, v.z]
}

/// The LiDAR edge points of a sweep (module doc), at most `max` of them (evenly strided). Points
/// are neighbours when consecutive in the sweep's order, on the same ring when rings are known,
/// and within 0.6 deg of azimuth of each other.
pub fn lidar_edges(points: &[[f32; 4]], rings: Option<&[u16]>, max: usize) -> Vec<EdgePoint> {
    let n = points.len();
    let range = |p: &[f32; 4]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    let az = |p: &[f32; 4]| p[1].atan2(p[0]);
    let near = |a: usize, b: usize| {
        if let Some(r) = rings {
            if r.get(a) != r.get(b) {
                return false;
            }
        }
        let mut d = (az(&points[a]) - az(&points[b])).abs();
        if d > std::f32::consts::PI {
            d = 2.0 * std::f32::consts::PI - d;
        }
        d < 0.6f32.to_radians()
    };
    let mut out = Vec::new();
    for i in 1..n.saturating_sub(1) {
        let p = &points[i];
        let r = range(p);
        if !(2.0..=80.0).contains(&r) {
            continue;
        }
        let (a, b) = (near(i - 1, i), near(i, i + 1));
        if !a && !b {
            continue;
        }
        let mut disc = 0.0f32;
        if a {
            disc = disc.max(range(&points[i - 1]) - r);
        }
        if b {
            disc = disc.max(range(&points[i + 1]) - r);
        }
        let wd = if disc > (0.3f32).max(0.05 * r) {
            (disc.min(4.0) / 4.0).sqrt()
        } else {
            0.0
        };
        let wr = if a && b {
            let d = (points[i + 1][3] - points[i - 1][3]).abs();
            if d > 0.12 {
                (d / 0.4).min(1.0)
            } else {
                0.0
            }
        } else {
            0.0
        };
        let w = wd.max(wr);
        if w > 0.0 {
            out.push(EdgePoint {
                p: [p[0], p[1], p[2]],
                w,
                refl: p[3],
            });
        }
    }
    stride(out, max)
}

fn stride<T: Copy>(v: Vec<T>, max: usize) -> Vec<T> {
    if v.len() <= max || max == 0 {
        return v;
    }
    let step = v.len() as f64 / max as f64;
    (0..max).map(|i| v[(i as f64 * step) as usize]).collect()
}

/// Every `k`-th point of a sweep with its reflectance (the MI objective's samples).
pub fn all_points(points: &[[f32; 4]], max: usize) -> Vec<EdgePoint> {
    let v: Vec<EdgePoint> = points
        .iter()
        .filter(|p| {
            let r2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
            r2 > 4.0
        })
        .map(|p| EdgePoint {
            p: [p[0], p[1], p[2]],
            w: 1.0,
            refl: p[3].clamp(0.0, 1.0),
        })
        .collect();
    stride(v, max)
}

/// Grey level of an RGB image, 0..1.
pub fn grey(img: &RgbImage) -> Vec<f32> {
    img.data
        .chunks_exact(3)
        .map(|c| {
            (0.299 * f32::from(c[0]) + 0.587 * f32::from(c[1]) + 0.114 * f32::from(c[2])) / 255.0
        })
        .collect()
}

/// Gradient magnitude (Sobel on the grey level after a 3 x 3 binomial), normalised by its 98th
/// percentile and clipped to 1.
pub fn image_edges(grey: &[f32], w: usize, h: usize) -> Vec<f32> {
    let g = gauss_blur(grey, w, h, 0.8);
    let mut m = vec![0.0f32; w * h];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w - 1 {
            let at = |dx: isize, dy: isize| {
                g[(y as isize + dy) as usize * w + (x as isize + dx) as usize]
            };
            let gx =
                at(1, -1) + 2.0 * at(1, 0) + at(1, 1) - at(-1, -1) - 2.0 * at(-1, 0) - at(-1, 1);
            let gy =
                at(-1, 1) + 2.0 * at(0, 1) + at(1, 1) - at(-1, -1) - 2.0 * at(0, -1) - at(1, -1);
            m[y * w + x] = (gx * gx + gy * gy).sqrt();
        }
    }
    let mut s: Vec<f32> = m.iter().copied().filter(|v| *v > 0.0).collect();
    if s.is_empty() {
        return m;
    }
    let k = ((s.len() as f64 * 0.98) as usize).min(s.len() - 1);
    let (_, p, _) = s.select_nth_unstable_by(k, f32::total_cmp);
    let p = p.max(1e-6);
    for v in &mut m {
        *v = (*v / p).min(1.0);
    }
    m
}

/// Separable Gaussian blur (kernel radius 3 sigma) for small sigma, three box passes (the
/// widths of Kovesi's approximation) for larger ones; edges clamp.
pub fn gauss_blur(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    if sigma <= 1.2 {
        let r = (3.0 * sigma).ceil() as isize;
        let k: Vec<f32> = (-r..=r)
            .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
            .collect();
        let s: f32 = k.iter().sum();
        let k: Vec<f32> = k.iter().map(|v| v / s).collect();
        let pass = |src: &[f32],
                    dst: &mut [f32],
                    n: usize,
                    stride: usize,
                    lines: usize,
                    lstride: usize| {
            let ru = r as usize;
            for l in 0..lines {
                let base = l * lstride;
                for i in 0..n {
                    let mut acc = 0.0;
                    if i >= ru && i + ru < n {
                        let s0 = base + (i - ru) * stride;
                        for (j, kv) in k.iter().enumerate() {
                            acc += kv * src[s0 + j * stride];
                        }
                    } else {
                        for (j, kv) in k.iter().enumerate() {
                            let q = (i as isize + j as isize - r).clamp(0, n as isize - 1) as usize;
                            acc += kv * src[base + q * stride];
                        }
                    }
                    dst[base + i * stride] = acc;
                }
            }
        };
        let mut tmp = vec![0.0; w * h];
        pass(src, &mut tmp, w, 1, h, w);
        let mut out = vec![0.0; w * h];
        pass(&tmp, &mut out, h, w, w, 1);
        return out;
    }
    // Kovesi: three boxes whose variances sum to sigma^2.
    let n = 3.0;
    let wl = ((12.0 * sigma * sigma / n + 1.0).sqrt()).floor();
    let wl = if wl as i64 % 2 == 0 { wl - 1.0 } else { wl };
    let wu = wl + 2.0;
    let m =
        ((12.0 * sigma * sigma - n * wl * wl - 4.0 * n * wl - 3.0 * n) / (-4.0 * wl - 4.0)).round();
    let mut cur = src.to_vec();
    let mut tmp = vec![0.0; w * h];
    for i in 0..3 {
        let r = (if (i as f64) < m { wl } else { wu } as usize - 1) / 2;
        box_pass(&cur, &mut tmp, w, 1, h, w, r);
        box_pass(&tmp, &mut cur, h, w, w, 1, r);
    }
    cur
}

/// A running-sum box of radius `r` along lines of `n` samples (clamped ends).
fn box_pass(
    src: &[f32],
    dst: &mut [f32],
    n: usize,
    stride: usize,
    lines: usize,
    lstride: usize,
    r: usize,
) {
    let inv = 1.0 / (2 * r + 1) as f32;
    let ri = r as isize;
    for l in 0..lines {
        let base = l * lstride;
        let get = |i: isize| src[base + (i.clamp(0, n as isize - 1) as usize) * stride];
        let mut acc: f32 = (-ri..=ri).map(get).sum();
        for i in 0..n as isize {
            dst[base + i as usize * stride] = acc * inv;
            acc += get(i + ri + 1) - get(i - ri);
        }
    }
}

/// Bilinear sample of a `w x h` map at `(u, v)` (pixel centres at integers), 0 outside.
#[inline]
fn bilinear(m: &[f32], w: usize, h: usize, u: f64, v: f64) -> f32 {
    if !(u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64) {
        return 0.0;
    }
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
    let a = m[y0 * w + x0] * (1.0 - fx) + m[y0 * w + x1] * fx;
    let b = m[y1 * w + x0] * (1.0 - fx) + m[y1 * w + x1] * fx;
    a * (1.0 - fy) + b * fy
}

/// One blur level of every frame: the maps the objective reads.
pub struct Level {
    /// Blur, pixels.
    pub sigma: f64,
    /// Image pixels per map pixel: the blurred maps are kept at `1 / scale` of the image's
    /// resolution ([`level_scale`]).
    scale: usize,
    maps: Vec<Vec<f32>>,
    /// Mean and standard deviation of each map over its image.
    stats: Vec<(f64, f64)>,
}

fn map_stats(m: &[f32]) -> (f64, f64) {
    let n = m.len().max(1) as f64;
    let mean = m.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = m
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    (mean, var.sqrt().max(1e-9))
}

impl Level {
    /// The blurred edge maps (edges objective) or the grey images (MI: blurred too, which
    /// smooths its histogram) of `frames` at `sigma`.
    pub fn build(frames: &[FrameEdges], sigma: f64, objective: Objective) -> Self {
        let scale = level_scale(sigma);
        let maps = frames
            .iter()
            .map(|f| {
                let blurred = match objective {
                    Objective::Edges => gauss_blur(&f.edges, f.width, f.height, sigma),
                    Objective::Mi => gauss_blur(&f.grey, f.width, f.height, sigma),
                };
                decimate(&blurred, f.width, f.height, scale)
            })
            .collect::<Vec<_>>();
        let stats = maps.iter().map(|m| map_stats(m)).collect();
        Self {
            sigma,
            scale,
            maps,
            stats,
        }
    }

    /// The map of a `w x h` image at image pixel `(u, v)` (bilinear in the kept map).
    #[inline]
    fn sample(&self, map: &[f32], w: usize, h: usize, u: f64, v: f64) -> f32 {
        if self.scale == 1 {
            return bilinear(map, w, h, u, v);
        }
        let s = self.scale as f64;
        let (wl, hl) = (w.div_ceil(self.scale), h.div_ceil(self.scale));
        bilinear(map, wl, hl, (u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5)
    }
}

/// Image pixels per map pixel at blur `sigma`: half the blur (at least 1), so a level's map
/// keeps about 2 pixels per sigma (16 px: 1/8 resolution, 8 px: 1/4, 4 px: 1/2, 2 and 1 px:
/// full), and one level of a 50-frame recording fits the caches (docs/calibrate.md, Speed).
fn level_scale(sigma: f64) -> usize {
    ((sigma / 2.0).floor() as usize).max(1)
}

/// The means of `s x s` blocks of a `w x h` map (the last row and column of blocks partial).
fn decimate(m: &[f32], w: usize, h: usize, s: usize) -> Vec<f32> {
    if s <= 1 {
        return m.to_vec();
    }
    let (wl, hl) = (w.div_ceil(s), h.div_ceil(s));
    let mut out = vec![0.0f32; wl * hl];
    for (yl, row) in out.chunks_exact_mut(wl).enumerate() {
        let ys = yl * s..((yl + 1) * s).min(h);
        for (xl, o) in row.iter_mut().enumerate() {
            let xs = xl * s..((xl + 1) * s).min(w);
            let n = (ys.len() * xs.len()) as f32;
            let sum: f32 = ys
                .clone()
                .map(|y| m[y * w + xs.start..y * w + xs.end].iter().sum::<f32>())
                .sum();
            *o = sum / n;
        }
    }
    out
}

/// The score of one frame under `pose`: how far the map under the in-view edge points is above
/// the map's mean, in standard errors, `sum w (M(u) - mean) / (std sqrt(sum w^2))`, so that poses
/// seeing different points compare fairly (a pose is not better for merely seeing more).
fn frame_edge_score(
    f: &FrameEdges,
    (level, map, stats): (&Level, &[f32], (f64, f64)),
    pose: &Pose,
    step: usize,
) -> f64 {
    edge_sum(f, (level, map, stats), pose, f.points.iter().step_by(step))
}

/// The edge score of `points` (of frame `f`) under `pose` ([`frame_edge_score`]'s sum).
fn edge_sum<'a>(
    f: &FrameEdges,
    (level, map, stats): (&Level, &[f32], (f64, f64)),
    pose: &Pose,
    points: impl Iterator<Item = &'a EdgePoint>,
) -> f64 {
    let r = pose.rotation.matrix();
    let t = pose.translation;
    let (w, h) = (f.width as f64, f.height as f64);
    let (mut s, mut w2) = (0.0f64, 0.0f64);
    for e in points {
        let p = Vector3::new(f64::from(e.p[0]), f64::from(e.p[1]), f64::from(e.p[2]));
        let c = r * p + t;
        if c.z < 0.5 {
            continue;
        }
        let u = f.k.fx * c.x / c.z + f.k.cx;
        let v = f.k.fy * c.y / c.z + f.k.cy;
        if !(u >= 0.0 && v >= 0.0 && u <= w - 1.0 && v <= h - 1.0) {
            continue;
        }
        let wi = f64::from(e.w);
        s += wi * (f64::from(level.sample(map, f.width, f.height, u, v)) - stats.0);
        w2 += wi * wi;
    }
    if w2 > 0.0 {
        s / (stats.1 * w2.sqrt())
    } else {
        0.0
    }
}

/// The thinned edge points of one frame (every `step`-th, as [`score`] takes them) sorted by
/// azimuth, for the full-circle scan: a camera at the LiDAR's origin sees only a band of
/// azimuths around its axis ([`AzimuthIndex::band`]), so each scanned pose scores only the points
/// in it.
struct AzimuthIndex {
    /// Azimuth of each kept point, radians in `[-pi, pi]`, ascending.
    az: Vec<f64>,
    /// The kept points themselves, in the same order (contiguous: each scanned pose reads one
    /// run of them, not scattered points of the frame).
    pts: Vec<EdgePoint>,
    /// Largest `|elevation|` of the kept points, radians.
    max_elevation: f64,
    /// Largest angle between the optical axis and a ray through the image, radians.
    half_view: f64,
}

impl AzimuthIndex {
    fn new(f: &FrameEdges, step: usize) -> Self {
        let mut v: Vec<(f64, usize)> = Vec::new();
        let mut max_elevation = 0.0f64;
        for (i, e) in f.points.iter().enumerate().step_by(step) {
            let (x, y, z) = (f64::from(e.p[0]), f64::from(e.p[1]), f64::from(e.p[2]));
            v.push((y.atan2(x), i));
            max_elevation = max_elevation.max(z.atan2(x.hypot(y)).abs());
        }
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (w, h) = (f.width as f64, f.height as f64);
        let tx = f.k.cx.max(w - f.k.cx) / f.k.fx;
        let ty = f.k.cy.max(h - f.k.cy) / f.k.fy;
        Self {
            az: v.iter().map(|p| p.0).collect(),
            pts: v.iter().map(|p| f.points[p.1]).collect(),
            max_elevation,
            half_view: tx.hypot(ty).atan(),
        }
    }

    /// Half-width (radians) of the azimuth band around the axis outside which no point can be
    /// in view of a camera whose axis is `pitch` (radians) off level: the angle `theta` between
    /// a point at azimuth offset `d` and elevation `e` and the axis at elevation `e0` has
    /// `cos theta = cos e cos e0 cos d + sin e sin e0 <= cos d + sin|e|max sin|e0|`, and a point in
    /// view has `theta <= half_view`.
    fn band(&self, pitch: f64) -> f64 {
        let bound = self.half_view.cos() - self.max_elevation.sin() * pitch.abs().sin();
        if bound <= -1.0 {
            std::f64::consts::PI
        } else {
            bound.min(1.0).acos() + 1e-6
        }
    }

    /// The points within `half` radians of azimuth `psi`, in azimuth order.
    fn around(&self, psi: f64, half: f64) -> impl Iterator<Item = &EdgePoint> + '_ {
        use std::f64::consts::{PI, TAU};
        let wrap = |a: f64| (a + PI).rem_euclid(TAU) - PI;
        let (lo, hi) = (wrap(psi - half), wrap(psi + half));
        let at = |a: f64| self.az.partition_point(|&x| x < a);
        let (i, j) = (at(lo), self.az.partition_point(|&x| x <= hi));
        let (first, second) = if half >= PI {
            (0..self.az.len(), 0..0)
        } else if lo <= hi {
            (i..j, 0..0)
        } else {
            (i..self.az.len(), 0..j)
        };
        self.pts[first].iter().chain(&self.pts[second])
    }
}

/// [`score`] of a scanned pose `pose` (a camera at the LiDAR's origin looking along azimuth
/// `psi`, its axis `pitch` off level) with the edge objective: only the points in each frame's
/// azimuth band ([`AzimuthIndex::band`]) are projected; the others cannot be in view.
fn scan_score(
    frames: &[FrameEdges],
    level: &Level,
    index: &[AzimuthIndex],
    pose: &Pose,
    psi: f64,
    pitch: f64,
) -> f64 {
    if frames.is_empty() {
        return 0.0;
    }
    frames
        .iter()
        .zip(level.maps.iter().zip(&level.stats))
        .zip(index)
        .map(|((f, (m, st)), ix)| {
            let band = ix.band(pitch);
            edge_sum(f, (level, m, *st), pose, ix.around(psi, band))
        })
        .sum::<f64>()
        / frames.len() as f64
}

const MI_BINS: usize = 32;

/// Mutual information (nats) of reflectance and grey level over every frame's points in view.
fn mi_score(frames: &[FrameEdges], level: &Level, pose: &Pose, step: usize) -> f64 {
    let mut joint = vec![0.0f64; MI_BINS * MI_BINS];
    let mut n = 0.0;
    let r = pose.rotation.matrix();
    for (f, map) in frames.iter().zip(&level.maps) {
        for e in f.all_points.iter().step_by(step) {
            let p = Vector3::new(f64::from(e.p[0]), f64::from(e.p[1]), f64::from(e.p[2]));
            let c = r * p + pose.translation;
            if c.z < 0.5 {
                continue;
            }
            let u = f.k.fx * c.x / c.z + f.k.cx;
            let v = f.k.fy * c.y / c.z + f.k.cy;
            if !(u >= 0.0 && v >= 0.0 && u <= (f.width - 1) as f64 && v <= (f.height - 1) as f64) {
                continue;
            }
            let g = f64::from(level.sample(map, f.width, f.height, u, v)).clamp(0.0, 1.0);
            let a = f64::from(e.refl) * (MI_BINS - 1) as f64;
            let b = g * (MI_BINS - 1) as f64;
            // Bilinear (Parzen) binning: smooth in the pose.
            let (a0, b0) = (a.floor() as usize, b.floor() as usize);
            let (fa, fb) = (a - a0 as f64, b - b0 as f64);
            let (a1, b1) = ((a0 + 1).min(MI_BINS - 1), (b0 + 1).min(MI_BINS - 1));
            joint[a0 * MI_BINS + b0] += (1.0 - fa) * (1.0 - fb);
            joint[a1 * MI_BINS + b0] += fa * (1.0 - fb);
            joint[a0 * MI_BINS + b1] += (1.0 - fa) * fb;
            joint[a1 * MI_BINS + b1] += fa * fb;
            n += 1.0;
        }
    }
    if n < 10.0 {
        return 0.0;
    }
    let mut pa = [0.0f64; MI_BINS];
    let mut pb = [0.0f64; MI_BINS];
    for i in 0..MI_BINS {
        for j in 0..MI_BINS {
            let v = joint[i * MI_BINS + j] / n;
            pa[i] += v;
            pb[j] += v;
        }
    }
    let mut mi = 0.0;
    for i in 0..MI_BINS {
        for j in 0..MI_BINS {
            let v = joint[i * MI_BINS + j] / n;
            if v > 0.0 {
                mi += v * (v / (pa[i] * pb[j])).ln();
            }
        }
    }
    mi
}

/// The pooled score of `pose` at `level` (every `step`-th point), higher is better.
pub fn score(
    frames: &[FrameEdges],
    level: &Level,
    objective: Objective,
    pose: &Pose,
    step: usize,
) -> f64 {
    match objective {
        Objective::Edges => {
            if frames.is_empty() {
                return 0.0;
            }
            frames
                .iter()
                .zip(level.maps.iter().zip(&level.stats))
                .map(|(f, (m, st))| frame_edge_score(f, (level, m, *st), pose, step))
                .sum::<f64>()
                / frames.len() as f64
        }
        Objective::Mi => mi_score(frames, level, pose, step),
    }
}

/// The pixel-equivalent step of each axis: a rotation of `1 / f` rad, a translation of
/// `depth / f` m (one pixel at the median depth).
pub fn pixel_scale(frames: &[FrameEdges]) -> [f64; 6] {
    let f = frames.first().map_or(700.0, |f| 0.5 * (f.k.fx + f.k.fy));
    let mut d: Vec<f64> = frames.iter().map(|f| f.depth).collect();
    d.sort_by(f64::total_cmp);
    let depth = d.get(d.len() / 2).copied().unwrap_or(10.0).max(2.0);
    let r = 1.0 / f;
    let t = depth / f;
    [r, r, r, t, t, t]
}

/// A compass search maximising `f` from `x0` inside `|x_i| <= bound_i`: each axis tried at
/// `+-step`; a sweep with no gain halves every step, down to `min_step`; at most `max_evals`
/// evaluations. Returns the best point, its value and the evaluations used.
pub fn compass(
    f: &mut dyn FnMut(&[f64; 6]) -> f64,
    x0: [f64; 6],
    step: [f64; 6],
    min_step: [f64; 6],
    bound: [f64; 6],
    max_evals: usize,
) -> ([f64; 6], f64, usize) {
    let inside = |y: &[f64; 6]| (0..6).all(|i| y[i].abs() <= bound[i]);
    let mut f = |y: &[f64; 6]| if inside(y) { f(y) } else { f64::NEG_INFINITY };
    let mut x = x0;
    let mut fx = f(&x);
    let mut evals = 1;
    let mut s = step;
    while evals < max_evals {
        let mut improved = false;
        for i in 0..6 {
            if s[i] == 0.0 {
                continue;
            }
            for dir in [1.0, -1.0] {
                let mut y = x;
                y[i] += dir * s[i];
                let fy = f(&y);
                evals += 1;
                if fy > fx {
                    // Keep going while it pays.
                    let (mut xb, mut fb) = (y, fy);
                    loop {
                        let mut z = xb;
                        z[i] += dir * s[i];
                        let fz = f(&z);
                        evals += 1;
                        if fz > fb && evals < max_evals {
                            xb = z;
                            fb = fz;
                        } else {
                            break;
                        }
                    }
                    x = xb;
                    fx = fb;
                    improved = true;
                    break;
                }
            }
        }
        if !improved {
            let mut done = true;
            for i in 0..6 {
                s[i] *= 0.5;
                if s[i] >= min_step[i] {
                    done = false;
                }
            }
            if done {
                break;
            }
        }
    }
    (x, fx, evals)
}

/// Hypotheses are pruned to the best two once the blur is this small, pixels.
const PRUNE_BELOW_PX: f64 = 4.0;

/// Every how many-th point the multi-start scores (the same for all: the score grows with the
/// square root of the points counted).
const SCAN_THIN: usize = 8;

/// One level's result.
#[derive(Debug, Clone, Serialize)]
pub struct LevelReport {
    /// Blur, pixels.
    pub sigma_px: f64,
    /// Score at the level's end.
    pub score: f64,
    /// Evaluations.
    pub evaluations: usize,
    /// Geodesic move over the level, degrees.
    pub moved_deg: f64,
    /// Translation move over the level, metres.
    pub moved_m: f64,
    /// Milliseconds.
    pub ms: f64,
}

/// The refinement's result.
#[derive(Debug, Clone)]
pub struct Refined {
    /// The refined pose.
    pub pose: Pose,
    /// The coarse pose: the start it came from (a cluster of the frames' geometry poses, or the
    /// prior).
    pub coarse: Pose,
    /// Index of the start it came from.
    pub start: usize,
    /// Per level.
    pub levels: Vec<LevelReport>,
}

/// Multi-start, coarse to fine (module doc). `starts` are candidate poses (at least one);
/// `progress` gets one line per stage.
pub fn refine(
    frames: &[FrameEdges],
    starts: &[Pose],
    cfg: &RefineConfig,
    reference: Option<&Pose>,
    progress: &mut dyn FnMut(String),
) -> Option<Refined> {
    if frames.is_empty() || starts.is_empty() || cfg.sigmas.is_empty() {
        return None;
    }
    let px = pixel_scale(frames);
    let obj = cfg.objective;
    let coarse = Level::build(frames, cfg.sigmas[0], obj);
    // Starts with tilt, pan and roll offsets, scored on a quarter of the points.
    let scan_t = std::time::Instant::now();
    let mut cands: Vec<(f64, usize, Pose)> = Vec::new();
    for (si, s) in starts.iter().enumerate() {
        for &p in &cfg.tilt_offsets_deg {
            for &y in &cfg.pan_offsets_deg {
                for &r in &cfg.roll_offsets_deg {
                    let x = [
                        p.to_radians(),
                        y.to_radians(),
                        r.to_radians(),
                        0.0,
                        0.0,
                        0.0,
                    ];
                    let pose = apply(s, &x);
                    cands.push((score(frames, &coarse, obj, &pose, SCAN_THIN), si, pose));
                }
            }
        }
    }
    let given = starts.len();
    let mut starts: Vec<Pose> = starts.to_vec();
    if let Some(step) = cfg.scan_azimuth_step_deg.filter(|s| *s > 0.0) {
        let si = starts.len();
        starts.push(Pose::new(
            eepnet_core::prior::level_rotation(0.0, 0.0, 0.0),
            Vector3::zeros(),
        ));
        let n = (360.0 / step).round() as usize;
        let mut scan = 0;
        // Offsets ahead of the origin only (the field's doc); none given: the origin.
        let mut forward: Vec<f64> = cfg
            .scan_forward_m
            .iter()
            .copied()
            .filter(|z| *z <= 0.0)
            .collect();
        if forward.is_empty() {
            forward.push(0.0);
        }
        let index: Vec<AzimuthIndex> = match obj {
            Objective::Edges => frames
                .iter()
                .map(|f| AzimuthIndex::new(f, SCAN_THIN))
                .collect(),
            Objective::Mi => Vec::new(),
        };
        for a in 0..n {
            let psi = (a as f64 * step).to_radians();
            for &p in &cfg.tilt_offsets_deg {
                for &r in &cfg.roll_offsets_deg {
                    let rot =
                        eepnet_core::prior::level_rotation(psi, p.to_radians(), r.to_radians());
                    for &tz in &forward {
                        let pose = Pose::new(rot, Vector3::new(0.0, 0.0, tz));
                        let sc = match obj {
                            Objective::Edges => {
                                scan_score(frames, &coarse, &index, &pose, psi, p.to_radians())
                            }
                            Objective::Mi => score(frames, &coarse, obj, &pose, SCAN_THIN),
                        };
                        cands.push((sc, si, pose));
                        scan += 1;
                    }
                }
            }
        }
        progress(format!(
            "refine: full-circle azimuth scan, {scan} poses at blur {} px [{:.0} ms with the starts' offsets]",
            cfg.sigmas[0],
            scan_t.elapsed().as_secs_f64() * 1e3
        ));
    }
    let starts = &starts[..];
    cands.sort_by(|a, b| b.0.total_cmp(&a.0));
    // Distinct hypotheses: each given start's best offset first (the coarse blur ranks azimuths
    // poorly, so the scan must not crowd out what the frames agree on), then the rest; a
    // candidate within 4 deg of a kept one is dropped.
    let mut kept: Vec<(f64, usize, Pose)> = Vec::new();
    for si in 0..given {
        if let Some(c) = cands.iter().find(|c| c.1 == si) {
            if kept.len() < cfg.keep_starts.max(1) {
                kept.push(*c);
            }
        }
    }
    for c in cands {
        if kept.len() >= cfg.keep_starts.max(1) {
            break;
        }
        if kept
            .iter()
            .all(|k| eepnet_core::protocol::metrics::geodesic_deg(&k.2, &c.2) > 4.0)
        {
            kept.push(c);
        }
    }
    let cands = kept;
    if let Some(r) = reference {
        progress(format!(
            "refine: (diagnostic) the reference's score at blur {} px: {:.4}",
            cfg.sigmas[0],
            score(frames, &coarse, obj, r, SCAN_THIN)
        ));
    }
    progress(format!(
        "refine: {} starts ({} poses x {} offsets) scored at blur {} px, best {:.4}",
        cands.len(),
        starts.len(),
        cands.len() / starts.len(),
        cfg.sigmas[0],
        cands[0].0
    ));
    let steps = |sigma: f64| -> ([f64; 6], [f64; 6]) {
        let mut st = [0.0; 6];
        let mut mn = [0.0; 6];
        for i in 0..6 {
            st[i] = px[i] * 2.0 * sigma;
            mn[i] = px[i] * sigma / 16.0;
            if i >= 3 {
                st[i] = st[i].min(MAX_TRANSLATION_STEP_M);
                mn[i] = mn[i].min(st[i] / 4.0);
            }
        }
        (st, mn)
    };
    let bound = cfg.bound();
    let thin = |sigma: f64| {
        if sigma >= 8.0 {
            4
        } else if sigma >= 4.0 {
            2
        } else {
            1
        }
    };
    // Every kept start goes down the whole pyramid (levels outer, so one level's maps are in
    // memory at a time); the best score at the finest blur wins: the coarse blurs do not tell
    // azimuth hypotheses apart reliably, the fine ones do.
    struct Hyp {
        si: usize,
        coarse: Pose,
        pose: Pose,
        levels: Vec<LevelReport>,
        /// Blur at which it joins (the coarser levels skipped).
        join_px: f64,
    }
    let mut hyps: Vec<Hyp> = cands
        .iter()
        .take(cfg.keep_starts.max(1))
        .map(|(_, si, pose)| Hyp {
            si: *si,
            coarse: *pose,
            pose: *pose,
            levels: Vec::new(),
            join_px: f64::INFINITY,
        })
        .collect();
    // Each given start also joins unchanged at the 4 px blur: a start already within a degree
    // or so can be pulled off by the heavy blurs' bias (seen on a 50-frame synthetic drive).
    for (si, s) in starts.iter().enumerate().take(given) {
        hyps.push(Hyp {
            si,
            coarse: *s,
            pose: *s,
            levels: Vec::new(),
            join_px: PRUNE_BELOW_PX,
        });
    }
    let all_frames = frames;
    let n_levels = cfg.sigmas.len();
    let mut level0 = Some(coarse);
    let mut owned: Vec<FrameEdges> = Vec::new();
    for (li, &sigma) in cfg.sigmas.iter().enumerate() {
        // Only the points the remaining hypotheses can see (re-chosen as they are pruned).
        if li == 0 || owned.len() != all_frames.len() || sigma <= PRUNE_BELOW_PX {
            let hposes: Vec<Pose> = hyps.iter().map(|h| h.pose).collect();
            owned = all_frames
                .iter()
                .map(|f| {
                    let mut g = f.clone();
                    g.restrict(&hposes, cfg.max_points);
                    g
                })
                .collect();
        }
        let frames = &owned[..];
        let t = std::time::Instant::now();
        let level = match level0.take() {
            Some(l) => l,
            None => Level::build(frames, sigma, obj),
        };
        let build_ms = t.elapsed().as_secs_f64() * 1e3;
        let nh = hyps.len();
        for (hi, h) in hyps.iter_mut().enumerate() {
            if sigma > h.join_px {
                continue;
            }
            let t = std::time::Instant::now();
            // Bounds about the hypothesis's own start pose.
            let base = h.coarse;
            let start = h.pose;
            let x0 = delta(&base, &start);
            let mut f = |x: &[f64; 6]| score(frames, &level, obj, &apply(&base, x), thin(sigma));
            let (mut st, mn) = steps(sigma);
            if li == 0 {
                // Rotation only at the coarsest blur: a free translation games the heavy blur.
                for v in &mut st[3..] {
                    *v = 0.0;
                }
            }
            let (x, fx, ev) = compass(&mut f, x0, st, mn, bound, cfg.max_evals);
            h.pose = apply(&base, &x);
            let r = LevelReport {
                sigma_px: sigma,
                score: fx,
                evaluations: ev + if li == 0 { cands.len() } else { 0 },
                moved_deg: eepnet_core::protocol::metrics::geodesic_deg(&start, &h.pose),
                moved_m: (start.translation - h.pose.translation).norm(),
                ms: t.elapsed().as_secs_f64() * 1e3 + if hi == 0 { build_ms } else { 0.0 },
            };
            progress(format!(
                "refine: level {}/{n_levels} blur {sigma} px, hypothesis {}/{} (start {}): score {fx:.4}, moved {:.3} deg {:.3} m, {ev} evaluations [{:.0} ms]",
                li + 1,
                hi + 1,
                nh,
                h.si + 1,
                r.moved_deg,
                r.moved_m,
                r.ms
            ));
            h.levels.push(r);
        }
        if let Some(r) = reference {
            progress(format!(
                "refine: (diagnostic) the reference's score at blur {sigma} px: {:.4}",
                score(frames, &level, obj, r, thin(sigma))
            ));
        }
        // Below a blur of 4 px only the best two go on (the fine blurs tell hypotheses apart).
        if sigma <= PRUNE_BELOW_PX && hyps.len() > 2 {
            let last = |h: &Hyp| h.levels.last().map_or(f64::NEG_INFINITY, |l| l.score);
            hyps.sort_by(|a, b| last(b).total_cmp(&last(a)));
            hyps.truncate(2);
        }
    }
    let best = hyps.into_iter().max_by(|a, b| {
        let s = |h: &Hyp| h.levels.last().map_or(f64::NEG_INFINITY, |l| l.score);
        s(a).total_cmp(&s(b))
    })?;
    let (pose, si, levels) = (best.pose, best.si, best.levels);
    // The coarse pose: the start, or for the azimuth scan the scanned pose itself.
    let coarse_pose = if si + 1 == starts.len() && cfg.scan_azimuth_step_deg.is_some() {
        best.coarse
    } else {
        starts[si]
    };
    Some(Refined {
        pose,
        coarse: coarse_pose,
        start: si,
        levels,
    })
}

/// The score along one axis around the optimum.
#[derive(Debug, Clone, Serialize)]
pub struct AxisProfile {
    /// Axis name ([`AXES`]).
    pub axis: &'static str,
    /// Unit of `offsets`: `deg` or `m`.
    pub unit: &'static str,
    /// Offsets sampled.
    pub offsets: Vec<f64>,
    /// Score at each offset, relative to the optimum's (1 at 0).
    pub relative_score: Vec<f64>,
    /// Curvature at the optimum: the relative drop per unit squared, `-(J(h)+J(-h)-2 J0)/(h^2 J0)`
    /// at the innermost samples.
    pub curvature: f64,
    /// Relative drop at the outermost samples (the smaller side).
    pub outer_drop: f64,
    /// Whether some sampled offset scores above the optimum (by more than 1e-4).
    pub beaten: bool,
    /// A clear optimum: not beaten, and the outer drop at least [`MIN_OUTER_DROP`].
    pub constrained: bool,
    /// The offset at which the score drops by [`RESOLUTION_DROP`] of itself
    /// (`sqrt(2 RESOLUTION_DROP / curvature)`), the axis's resolution; in `unit`.
    pub resolution: f64,
}

/// An axis is constrained when the score drops by at least this share at the outer samples.
pub const MIN_OUTER_DROP: f64 = 0.03;
/// The relative drop that defines an axis's resolution.
pub const RESOLUTION_DROP: f64 = 0.002;
/// Profile offsets of the rotation axes, degrees.
pub const ROT_OFFSETS_DEG: [f64; 4] = [0.1, 0.25, 0.5, 1.0];
/// Profile offsets of the translation axes, metres.
pub const TRANS_OFFSETS_M: [f64; 4] = [0.02, 0.05, 0.1, 0.2];

/// The score sampled along each axis around `pose` at blur `sigma` (module doc).
pub fn profile(
    frames: &[FrameEdges],
    level: &Level,
    pose: &Pose,
    objective: Objective,
) -> Vec<AxisProfile> {
    let j0 = score(frames, level, objective, pose, 1);
    (0..6)
        .map(|i| {
            let (unit, offs, to_param): (&str, &[f64], f64) = if i < 3 {
                ("deg", &ROT_OFFSETS_DEG, 1f64.to_radians())
            } else {
                ("m", &TRANS_OFFSETS_M, 1.0)
            };
            let mut offsets = Vec::new();
            let mut rel = Vec::new();
            for &o in offs
                .iter()
                .rev()
                .map(|o| -o)
                .collect::<Vec<_>>()
                .iter()
                .chain([0.0].iter())
                .chain(offs.iter())
            {
                let mut x = [0.0; 6];
                x[i] = o * to_param;
                let j = if o == 0.0 {
                    j0
                } else {
                    score(frames, level, objective, &apply(pose, &x), 1)
                };
                offsets.push(o);
                rel.push(if j0 > 0.0 { j / j0 } else { 0.0 });
            }
            let n = offs.len();
            let h = offs[0];
            let (jm, jp) = (rel[n - 1], rel[n + 1]);
            let curvature = (2.0 - jm - jp) / (h * h);
            let outer_drop = (1.0 - rel[0]).min(1.0 - rel[2 * n]);
            let beaten = rel.iter().any(|&r| r > 1.0 + 1e-4);
            let resolution = if curvature > 0.0 {
                (2.0 * RESOLUTION_DROP / curvature).sqrt()
            } else {
                f64::INFINITY
            };
            AxisProfile {
                axis: AXES[i],
                unit,
                offsets,
                relative_score: rel,
                curvature,
                outer_drop,
                beaten,
                constrained: !beaten && outer_drop >= MIN_OUTER_DROP && j0 > 0.0,
                resolution,
            }
        })
        .collect()
}

/// Each frame refined alone from `pose` at `level` (a compass search from a 2 px step); `None`
/// for a frame with fewer than `cfg.min_points` edge points in view.
pub fn per_frame(
    frames: &[FrameEdges],
    level: &Level,
    pose: &Pose,
    cfg: &RefineConfig,
) -> Vec<Option<Pose>> {
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            if in_view(f, pose) < cfg.min_points {
                return None;
            }
            let one = std::slice::from_ref(f);
            let lv = Level {
                sigma: level.sigma,
                scale: level.scale,
                maps: vec![level.maps[i].clone()],
                stats: vec![level.stats[i]],
            };
            let px = pixel_scale(one);
            let mut st = px.map(|v| v * 2.0);
            let mut mn = px.map(|v| v / 16.0);
            for i in 3..6 {
                st[i] = st[i].min(MAX_TRANSLATION_STEP_M);
                mn[i] = mn[i].min(st[i] / 4.0);
            }
            let mut g = |x: &[f64; 6]| score(one, &lv, cfg.objective, &apply(pose, x), 1);
            let (x, _, _) = compass(&mut g, [0.0; 6], st, mn, cfg.bound(), cfg.max_evals / 2);
            Some(apply(pose, &x))
        })
        .collect()
}

/// Edge points of `f` that project into its image under `pose`.
pub fn in_view(f: &FrameEdges, pose: &Pose) -> usize {
    f.points
        .iter()
        .filter(|e| {
            let c = pose.transform(&Vector3::new(
                f64::from(e.p[0]),
                f64::from(e.p[1]),
                f64::from(e.p[2]),
            ));
            c.z > 0.5 && {
                let u = f.k.fx * c.x / c.z + f.k.cx;
                let v = f.k.fy * c.y / c.z + f.k.cy;
                u >= 0.0 && v >= 0.0 && u < f.width as f64 && v < f.height as f64
            }
        })
        .count()
}

impl FrameEdges {
    /// A frame for the refinement: every LiDAR edge point and (with `keep_grey`, the MI
    /// objective's input) a subsample of all points; [`FrameEdges::restrict`] then keeps those the
    /// start poses can see.
    pub fn new(
        id: &str,
        points: &[[f32; 4]],
        rings: Option<&[u16]>,
        image: &RgbImage,
        k: &Intrinsics,
        keep_grey: bool,
    ) -> Self {
        let (w, h) = (image.width, image.height);
        let g = grey(image);
        let edges = image_edges(&g, w, h);
        Self {
            id: id.to_string(),
            k: *k,
            width: w,
            height: h,
            points: lidar_edges(points, rings, usize::MAX),
            all_points: if keep_grey {
                all_points(points, 40_000)
            } else {
                Vec::new()
            },
            edges,
            grey: if keep_grey { g } else { Vec::new() },
            depth: 10.0,
        }
    }

    /// Keeps the points some start can see (in front of its camera, within 40 % of the width and
    /// 60 % of the height outside the image; every point when `starts` is empty), at most `max_points` edge points (twice that of
    /// the MI samples), and sets the depth scale from the first start.
    pub fn restrict(&mut self, starts: &[Pose], max_points: usize) {
        let (w, h, k) = (self.width as f64, self.height as f64, self.k);
        let visible = |e: &EdgePoint| {
            let v = Vector3::new(f64::from(e.p[0]), f64::from(e.p[1]), f64::from(e.p[2]));
            starts.is_empty()
                || starts.iter().any(|s| {
                    let c = s.transform(&v);
                    if c.z < 0.5 {
                        return false;
                    }
                    let u = k.fx * c.x / c.z + k.cx;
                    let vv = k.fy * c.y / c.z + k.cy;
                    u > -0.4 * w && u < 1.4 * w && vv > -0.6 * h && vv < 1.6 * h
                })
        };
        let pts: Vec<EdgePoint> = self.points.iter().copied().filter(visible).collect();
        self.points = stride(pts, max_points);
        let all: Vec<EdgePoint> = self.all_points.iter().copied().filter(visible).collect();
        self.all_points = stride(all, 2 * max_points);
        let mut depths: Vec<f64> = self
            .points
            .iter()
            .filter_map(|e| {
                let c = starts.first()?.transform(&Vector3::new(
                    f64::from(e.p[0]),
                    f64::from(e.p[1]),
                    f64::from(e.p[2]),
                ));
                (c.z > 0.5).then_some(c.z)
            })
            .collect();
        depths.sort_by(f64::total_cmp);
        self.depth = depths.get(depths.len() / 2).copied().unwrap_or(10.0);
    }
}

/// Points this close to an image edge count in the overlay residual, pixels.
pub const RESIDUAL_INLIER_PX: f64 = 10.0;

/// The overlay residual: the median distance, pixels, from the in-view edge points of `f` under
/// `pose` to the nearest strong image edge (gradient at least 0.5 of the 98th percentile), over
/// the points within [`RESIDUAL_INLIER_PX`] of one (many LiDAR edges have no image edge, and
/// would swamp it; placed at random, the median of the rest would be about 5 px); `None` with
/// fewer than 10 such points.
pub fn residual_px(f: &FrameEdges, pose: &Pose) -> Option<f64> {
    const RADIUS: f32 = 32.0;
    let (w, h) = (f.width, f.height);
    if w > usize::from(u16::MAX) || h > usize::from(u16::MAX) {
        return None;
    }
    let edges: Vec<EdgePixel> = f
        .edges
        .iter()
        .enumerate()
        .filter(|(_, &v)| v >= 0.5)
        .map(|(i, &v)| EdgePixel {
            u: (i % w) as u16,
            v: (i / w) as u16,
            response: v,
        })
        .collect();
    let mut storage = vec![0.0f32; w * h];
    let field = EdgeField::build(&mut storage, w, h, &edges, RADIUS).ok()?;
    let mut d: Vec<f64> = f
        .points
        .iter()
        .filter_map(|e| {
            let c = pose.transform(&Vector3::new(
                f64::from(e.p[0]),
                f64::from(e.p[1]),
                f64::from(e.p[2]),
            ));
            if c.z < 0.5 {
                return None;
            }
            let u = f.k.fx * c.x / c.z + f.k.cx;
            let v = f.k.fy * c.y / c.z + f.k.cy;
            if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
                return None;
            }
            let d = f64::from(RADIUS * (1.0 - field.at(u, v)));
            (d < RESIDUAL_INLIER_PX).then_some(d)
        })
        .collect();
    if d.len() < 10 {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

/// A frame agrees with the pooled refined pose when its own refinement from it stays within
/// this geodesic angle, degrees...
pub const AGREE_DEG: f64 = 0.5;
/// ... and this translation, metres (one frame constrains the translation weakly).
pub const AGREE_M: f64 = 0.25;
/// `good` needs at least this many agreeing frames, ...
pub const GOOD_MIN_AGREEING: usize = 3;
/// ... making at least this share of the frames with points in view, ...
pub const GOOD_MIN_AGREE_SHARE: f64 = 0.5;
/// ... and a median overlay residual ([`residual_px`]) of at most this, pixels.
pub const GOOD_MAX_RESIDUAL_PX: f64 = 3.0;
/// The refined score must exceed the chance score (the pose panned by 5 and 10 deg each way)
/// by this factor, or the calibration fails: no alignment was found.
pub const MIN_SCORE_RATIO: f64 = 1.1;
/// `good` needs the refined score at least this many times the chance score: a clear
/// alignment. Every right answer of docs/calibrate.md's table scores 2.4 to 22.9 times chance
/// (the real validation drive 2.4-2.6, the synthetic drives 8.6 and more); a wrong one that
/// passed every other test (a side camera pitched 5 deg, 20 frames, 43.7 deg off) scored 1.15,
/// and the other wrong answers 1.0 to 2.3.
pub const GOOD_MIN_SCORE_RATIO: f64 = 1.5;

/// How clearly the refined pose stands above chance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Alignment {
    /// Under [`MIN_SCORE_RATIO`] (or no score): the calibration failed.
    None,
    /// Under [`GOOD_MIN_SCORE_RATIO`]: at best doubtful.
    Weak,
    /// Clear.
    Clear,
}

/// The [`Alignment`] of a refined score `ratio` times the chance score.
fn alignment(ratio: f64) -> Alignment {
    if ratio.is_nan() || ratio < MIN_SCORE_RATIO {
        Alignment::None
    } else if ratio < GOOD_MIN_SCORE_RATIO {
        Alignment::Weak
    } else {
        Alignment::Clear
    }
}
/// The coarse stage's uncertainty: a refined pose further than this from the coarse one
/// (geodesic, degrees: the level prior's 2 deg plus the largest tilt offset the multi-start
/// searches, 6 deg)...
pub const COARSE_UNCERTAINTY_DEG: f64 = 8.0;
/// ... or this (translation, metres: the level prior puts the camera at the LiDAR's origin, and
/// lever arms reach a metre) is `doubtful`.
pub const COARSE_UNCERTAINTY_M: f64 = 1.0;
/// When the frames' own coarse estimates agree (the pooled stage's verdict `good`), the coarse
/// stage's uncertainty is this many times their median spread about the pooled estimate...
pub const COARSE_SPREAD_FACTOR: f64 = 3.0;
/// ... but at least this (degrees) ...
pub const COARSE_MIN_UNCERTAINTY_DEG: f64 = 1.0;
/// ... and this (metres), and at most [`COARSE_UNCERTAINTY_DEG`] and [`COARSE_UNCERTAINTY_M`].
pub const COARSE_MIN_UNCERTAINTY_M: f64 = 0.1;

/// The pooled coarse estimate `pose` as the bound on the refinement's drift, when its frames
/// agree with a median spread of `spread_deg` and `spread_m` about it: a refinement that walks
/// further than [`COARSE_SPREAD_FACTOR`] times that spread left a consensus the frames built,
/// which an objective with a wrong optimum does (5 frames of `synth41`: 0.52 m off the pooled
/// pose whose frames agree to 0.09 m, and 0.44 m off the truth).
pub fn agreeing_coarse(pose: Pose, spread_deg: f64, spread_m: f64) -> PriorInfo {
    let bound = |spread: f64, lo: f64, hi: f64| (COARSE_SPREAD_FACTOR * spread).clamp(lo, hi);
    PriorInfo {
        source: "the pooled coarse estimate (its frames agree)".into(),
        pose,
        uncertainty_deg: bound(
            spread_deg,
            COARSE_MIN_UNCERTAINTY_DEG,
            COARSE_UNCERTAINTY_DEG,
        ),
        uncertainty_m: bound(spread_m, COARSE_MIN_UNCERTAINTY_M, COARSE_UNCERTAINTY_M),
    }
}

/// A prior the user gave (or the recording's /tf_static), with its stated uncertainty.
#[derive(Debug, Clone, Serialize)]
pub struct PriorInfo {
    /// Where it came from.
    pub source: String,
    /// The prior, `p_cam = T p_lidar`.
    #[serde(skip)]
    pub pose: Pose,
    /// Its rotation uncertainty, degrees (search offsets and the drift check use it).
    pub uncertainty_deg: f64,
    /// Its translation uncertainty, metres.
    pub uncertainty_m: f64,
}

/// One frame's part in the refined calibration.
#[derive(Debug, Clone, Serialize)]
pub struct RefinedFrame {
    /// Frame id.
    pub id: String,
    /// Edge points kept.
    pub edge_points: usize,
    /// Of them, in view under the refined pose.
    pub in_view: usize,
    /// Geodesic angle of its own refinement from the pooled pose, degrees.
    pub to_pooled_deg: Option<f64>,
    /// Translation of its own refinement from the pooled pose, metres.
    pub to_pooled_m: Option<f64>,
    /// Within [`AGREE_DEG`] and [`AGREE_M`].
    pub agrees: bool,
    /// Overlay residual under the refined pose, pixels.
    pub residual_px: Option<f64>,
    /// Overlay residual under the coarse pose, pixels.
    pub coarse_residual_px: Option<f64>,
}

/// Per-axis one-sigma uncertainty.
#[derive(Debug, Clone, Serialize)]
pub struct AxisSigma {
    /// Axis ([`AXES`]).
    pub axis: &'static str,
    /// One sigma, degrees (rotation axes) or metres (translation axes).
    pub sigma: f64,
    /// Unit of `sigma`.
    pub unit: &'static str,
    /// What it came from: `spread` (the frames' own refinements: robust standard deviation over
    /// the square root of their number) or `curvature` (the profile's resolution, when larger or
    /// with fewer than 3 frames).
    pub from: &'static str,
}

/// The refined calibration's quality and verdict.
#[derive(Debug, Clone, Serialize)]
pub struct RefinedQuality {
    /// The verdict.
    pub verdict: crate::run::calibrate::Verdict,
    /// Why it is not `good` (empty when good).
    pub reasons: Vec<String>,
    /// The rule, in words.
    pub rule: String,
    /// Frames refined.
    pub frames: usize,
    /// Frames with at least `min_points` edge points in view.
    pub frames_in_view: usize,
    /// Frames agreeing.
    pub frames_agreeing: usize,
    /// Score at the refined pose (final blur).
    pub score: f64,
    /// Its ratio to the chance score.
    pub score_ratio: f64,
    /// Median of the frames' overlay residuals, pixels.
    pub residual_median_px: Option<f64>,
    /// The same under the coarse pose.
    pub coarse_residual_median_px: Option<f64>,
    /// Geodesic move from the pooled coarse pose, degrees.
    pub drift_deg: f64,
    /// Translation move from it, metres.
    pub drift_m: f64,
    /// The axes the recording did not constrain.
    pub unconstrained_axes: Vec<&'static str>,
    /// Per-axis one sigma.
    pub uncertainty: Vec<AxisSigma>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// The rule of the refined verdict, in words.
pub fn rule() -> String {
    format!(
        "failed: no refined pose, or its score under {MIN_SCORE_RATIO} x the chance score (the pose panned 5 and 10 deg);          good: the score at least {GOOD_MIN_SCORE_RATIO} x the chance score, every axis a clear optimum (score drops >= {:.0} % at +-1 deg / +-0.2 m, no sample above it),          >= {GOOD_MIN_AGREEING} frames and >= {:.0} % of the frames in view agree (own refinement within {AGREE_DEG} deg and {AGREE_M} m),          median overlay residual <= {GOOD_MAX_RESIDUAL_PX} px, within the coarse stage's uncertainty ({COARSE_UNCERTAINTY_DEG} deg, {COARSE_UNCERTAINTY_M} m; when the frames' coarse estimates agree, {COARSE_SPREAD_FACTOR} x their spread about the pooled one, at least {COARSE_MIN_UNCERTAINTY_DEG} deg and {COARSE_MIN_UNCERTAINTY_M} m; a prior's own when given)          and of the prior, if any; doubtful: otherwise, with the reasons",
        MIN_OUTER_DROP * 100.0,
        GOOD_MIN_AGREE_SHARE * 100.0
    )
}

/// Everything the verdict needs about a refinement.
pub struct Assessed {
    /// Per frame.
    pub frames: Vec<RefinedFrame>,
    /// Profiles at the final blur.
    pub profiles: Vec<AxisProfile>,
    /// The quality and verdict.
    pub quality: RefinedQuality,
}

/// Profiles, per-frame refinements, residuals and the verdict of `r` (module doc, [`rule`]).
pub fn assess(
    frames: &[FrameEdges],
    r: &Refined,
    cfg: &RefineConfig,
    prior: Option<&PriorInfo>,
    progress: &mut dyn FnMut(String),
) -> Assessed {
    use crate::run::calibrate::Verdict;
    use eepnet_core::protocol::metrics::geodesic_deg;
    let sigma = cfg.sigmas.last().copied().unwrap_or(1.0);
    let t = std::time::Instant::now();
    let level = Level::build(frames, sigma, cfg.objective);
    let profiles = profile(frames, &level, &r.pose, cfg.objective);
    let j = score(frames, &level, cfg.objective, &r.pose, 1);
    let chance: f64 = [-10.0f64, -5.0, 5.0, 10.0]
        .iter()
        .map(|d| {
            score(
                frames,
                &level,
                cfg.objective,
                &apply(&r.pose, &[0.0, d.to_radians(), 0.0, 0.0, 0.0, 0.0]),
                1,
            )
        })
        .sum::<f64>()
        / 4.0;
    let ratio = if chance > 0.0 {
        j / chance
    } else if j > 0.0 {
        f64::INFINITY
    } else {
        0.0
    };
    progress(format!(
        "refine: profiles and chance score [{:.0} ms]",
        t.elapsed().as_secs_f64() * 1e3
    ));
    let t = std::time::Instant::now();
    let own = per_frame(frames, &level, &r.pose, cfg);
    drop(level);
    progress(format!(
        "refine: {} frames refined alone [{:.0} ms]",
        frames.len(),
        t.elapsed().as_secs_f64() * 1e3
    ));
    let rows: Vec<RefinedFrame> = frames
        .iter()
        .zip(&own)
        .map(|(f, o)| {
            let d = o.map(|p| {
                (
                    geodesic_deg(&r.pose, &p),
                    (p.translation - r.pose.translation).norm(),
                )
            });
            RefinedFrame {
                id: f.id.clone(),
                edge_points: f.points.len(),
                in_view: in_view(f, &r.pose),
                to_pooled_deg: d.map(|d| d.0),
                to_pooled_m: d.map(|d| d.1),
                agrees: d.is_some_and(|(a, m)| a <= AGREE_DEG && m <= AGREE_M),
                residual_px: residual_px(f, &r.pose),
                coarse_residual_px: residual_px(f, &r.coarse),
            }
        })
        .collect();
    let in_view_frames = own.iter().filter(|o| o.is_some()).count();
    let agreeing = rows.iter().filter(|r| r.agrees).count();
    // Uncertainty: robust spread of the agreeing frames' own refinements, per axis.
    let deltas: Vec<[f64; 6]> = own
        .iter()
        .zip(&rows)
        .filter(|(_, row)| row.agrees)
        .filter_map(|(o, _)| o.map(|p| delta(&r.pose, &p)))
        .collect();
    let uncertainty: Vec<AxisSigma> = (0..6)
        .map(|i| {
            let to_unit = if i < 3 { 1f64.to_degrees() } else { 1.0 };
            let res = profiles[i].resolution;
            let spread = (deltas.len() >= 3).then(|| {
                let v: Vec<f64> = deltas.iter().map(|d| d[i] * to_unit).collect();
                let m = median(v.clone()).unwrap_or(0.0);
                let mad = median(v.iter().map(|x| (x - m).abs()).collect()).unwrap_or(0.0);
                1.4826 * mad / (deltas.len() as f64).sqrt()
            });
            let (sigma, from) = match spread {
                Some(s) if s >= res => (s, "spread"),
                _ => (res, "curvature"),
            };
            AxisSigma {
                axis: AXES[i],
                sigma,
                unit: if i < 3 { "deg" } else { "m" },
                from,
            }
        })
        .collect();
    let unconstrained: Vec<&'static str> = profiles
        .iter()
        .filter(|p| !p.constrained)
        .map(|p| p.axis)
        .collect();
    let residual = median(rows.iter().filter_map(|r| r.residual_px).collect());
    let coarse_residual = median(rows.iter().filter_map(|r| r.coarse_residual_px).collect());
    let (unc_deg, unc_m, from) = match prior {
        Some(p) => (p.uncertainty_deg, p.uncertainty_m, p.source.as_str()),
        None => (
            COARSE_UNCERTAINTY_DEG,
            COARSE_UNCERTAINTY_M,
            "the coarse stage",
        ),
    };
    let (drift_deg, drift_m) = (
        geodesic_deg(&r.coarse, &r.pose),
        (r.coarse.translation - r.pose.translation).norm(),
    );
    let mut reasons = Vec::new();
    let failed = alignment(ratio) == Alignment::None;
    match alignment(ratio) {
        Alignment::None => reasons.push(format!(
            "no alignment: the refined score is {ratio:.3} x the chance score (needs {MIN_SCORE_RATIO})"
        )),
        Alignment::Weak => reasons.push(format!(
            "weak alignment: the refined score is {ratio:.3} x the chance score (good: >= {GOOD_MIN_SCORE_RATIO})"
        )),
        Alignment::Clear => {}
    }
    if !unconstrained.is_empty() {
        reasons.push(format!(
            "the recording does not constrain {} (no clear optimum of the score along them)",
            unconstrained.join(", ")
        ));
    }
    let share = if in_view_frames > 0 {
        agreeing as f64 / in_view_frames as f64
    } else {
        0.0
    };
    if agreeing < GOOD_MIN_AGREEING || share < GOOD_MIN_AGREE_SHARE {
        reasons.push(format!(
            "{agreeing} of {in_view_frames} frames agree (own refinement within {AGREE_DEG} deg and {AGREE_M} m; good needs {GOOD_MIN_AGREEING} and {:.0} %)",
            GOOD_MIN_AGREE_SHARE * 100.0
        ));
    }
    match residual {
        Some(v) if v <= GOOD_MAX_RESIDUAL_PX => {}
        Some(v) => reasons.push(format!(
            "median overlay residual {v:.2} px (good: <= {GOOD_MAX_RESIDUAL_PX})"
        )),
        None => reasons.push("no overlay residual (too few edge points in view)".into()),
    }
    let (pd, pm) = match prior {
        Some(p) => (
            geodesic_deg(&p.pose, &r.pose),
            (p.pose.translation - r.pose.translation).norm(),
        ),
        None => (drift_deg, drift_m),
    };
    if pd > unc_deg || pm > unc_m {
        reasons.push(format!(
            "the refined pose is {pd:.2} deg and {pm:.3} m off {from}, beyond its uncertainty ({unc_deg:.2} deg, {unc_m:.3} m)"
        ));
    }
    let verdict = if failed {
        Verdict::Failed
    } else if reasons.is_empty() {
        Verdict::Good
    } else {
        Verdict::Doubtful
    };
    Assessed {
        frames: rows,
        profiles,
        quality: RefinedQuality {
            verdict,
            reasons,
            rule: rule(),
            frames: frames.len(),
            frames_in_view: in_view_frames,
            frames_agreeing: agreeing,
            score: j,
            score_ratio: ratio,
            residual_median_px: residual,
            coarse_residual_median_px: coarse_residual,
            drift_deg,
            drift_m,
            unconstrained_axes: unconstrained,
            uncertainty,
        },
    }
}

/// Greedy clusters of `poses` (within 3 deg and 0.5 m of a representative), largest first: the
/// representative (the member with the most neighbours) and the cluster's size. Clusters under
/// a quarter of the largest (and single poses, when some cluster has more) are dropped: a
/// start the frames do not repeat is not worth a hypothesis.
pub fn cluster_starts(poses: &[Pose], max: usize) -> Vec<(Pose, usize)> {
    use eepnet_core::protocol::metrics::geodesic_deg;
    let close = |a: &Pose, b: &Pose| {
        geodesic_deg(a, b) <= 3.0 && (a.translation - b.translation).norm() <= 0.5
    };
    let mut left: Vec<Pose> = poses.to_vec();
    let mut out = Vec::new();
    while !left.is_empty() && out.len() < max {
        let (bi, bn) = left
            .iter()
            .enumerate()
            .map(|(i, p)| (i, left.iter().filter(|q| close(p, q)).count()))
            .max_by_key(|&(i, n)| (n, usize::MAX - i))
            .unwrap_or((0, 0));
        let rep = left[bi];
        left.retain(|q| !close(&rep, q));
        out.push((rep, bn));
    }
    let top = out.first().map_or(0, |c| c.1);
    let least = if top > 1 {
        (top as f64 / 4.0).ceil().max(2.0) as usize
    } else {
        1
    };
    out.retain(|c| c.1 >= least);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The banded scan scores exactly what the full score does (up to the order of the sum):
    /// points all around the sensor, elevations up to 40 deg, every scanned pitch and roll.
    #[test]
    fn the_scan_skips_only_points_out_of_view() {
        let mut rng = eepnet_core::rng::SplitMix64::new(3);
        let (w, h) = (620usize, 190usize);
        let points: Vec<EdgePoint> = (0..4000)
            .map(|_| {
                let (a, r) = (rng.uniform(-3.2, 3.2), rng.uniform(2.0, 60.0));
                let z = r * rng.uniform(-0.8, 0.8);
                EdgePoint {
                    p: [(r * a.cos()) as f32, (r * a.sin()) as f32, z as f32],
                    w: rng.uniform(0.1, 1.0) as f32,
                    refl: 0.5,
                }
            })
            .collect();
        let edges: Vec<f32> = (0..w * h).map(|_| rng.uniform(0.0, 1.0) as f32).collect();
        let f = FrameEdges {
            id: "t".into(),
            k: eepnet_core::Intrinsics::new(350.0, 350.0, 300.0, 100.0),
            width: w,
            height: h,
            points,
            all_points: Vec::new(),
            grey: edges.clone(),
            edges,
            depth: 10.0,
        };
        let frames = [f];
        let level = Level::build(&frames, 4.0, Objective::Edges);
        let index = [AzimuthIndex::new(&frames[0], 3)];
        let mut compared = 0;
        for a in 0..72 {
            let psi = f64::from(a) * 5f64.to_radians();
            for pitch in [-6.0f64, 0.0, 6.0] {
                for roll in [-3.0f64, 3.0] {
                    let rot = eepnet_core::prior::level_rotation(
                        psi,
                        pitch.to_radians(),
                        roll.to_radians(),
                    );
                    // At the origin and ahead of it along the axis (the scan's forward
                    // offsets): the band computed at the origin holds every point in view.
                    for tz in [0.0, -0.5, -1.0] {
                        let pose = Pose::new(rot, Vector3::new(0.0, 0.0, tz));
                        let full = score(&frames, &level, Objective::Edges, &pose, 3);
                        let banded =
                            scan_score(&frames, &level, &index, &pose, psi, pitch.to_radians());
                        assert!(
                            (full - banded).abs() <= 1e-9 * full.abs().max(1.0),
                            "{full} {banded} at {tz} m"
                        );
                        compared += usize::from(full != 0.0);
                    }
                }
            }
        }
        assert!(compared > 1200, "{compared}");
        // And it scores only a band of them.
        let band = index[0].band(0.0);
        for psi in [-3.0, -1.0, 0.0, 2.0, 3.1] {
            let n = index[0].around(psi, band).count();
            let all = index[0].az.len();
            assert!(n * 3 < all, "{n} of {all} around {psi} (band {band})");
        }
        // The band is narrower than the circle for this camera and these elevations.
        assert!(
            index[0].band(6f64.to_radians()) < 1.2,
            "{}",
            index[0].band(0.1)
        );
    }

    /// The agreeing frames' bound is three times their spread, within the floors and the
    /// coarse stage's fixed ceiling.
    #[test]
    fn agreeing_coarse_bounds_the_drift_by_the_spread() {
        let p = Pose::identity();
        let b = agreeing_coarse(p, 0.56, 0.086);
        assert!((b.uncertainty_deg - 1.68).abs() < 1e-9 && (b.uncertainty_m - 0.258).abs() < 1e-9);
        let tight = agreeing_coarse(p, 0.0, 0.0);
        assert_eq!(
            (tight.uncertainty_deg, tight.uncertainty_m),
            (COARSE_MIN_UNCERTAINTY_DEG, COARSE_MIN_UNCERTAINTY_M)
        );
        let loose = agreeing_coarse(p, 50.0, 5.0);
        assert_eq!(
            (loose.uncertainty_deg, loose.uncertainty_m),
            (COARSE_UNCERTAINTY_DEG, COARSE_UNCERTAINTY_M)
        );
    }

    #[test]
    fn a_weak_alignment_is_never_good() {
        // The measured cases (docs/calibrate.md): a wrong answer at 1.149 x chance that passed
        // every other test, the real validation drive's right ones at 2.4-2.6.
        assert_eq!(alignment(f64::NAN), Alignment::None);
        assert_eq!(alignment(1.05), Alignment::None);
        assert_eq!(alignment(1.149), Alignment::Weak);
        assert_eq!(alignment(2.427), Alignment::Clear);
        assert_eq!(alignment(f64::INFINITY), Alignment::Clear);
    }

    #[test]
    fn apply_and_delta_are_inverse() {
        let t0 = Pose::from_axis_angle(Vector3::new(1.2, -1.1, 1.2), Vector3::new(0.1, -0.2, 0.3));
        let x = [0.01, -0.02, 0.005, 0.1, -0.05, 0.2];
        let d = delta(&t0, &apply(&t0, &x));
        for i in 0..6 {
            assert!((d[i] - x[i]).abs() < 1e-12, "{d:?}");
        }
    }

    #[test]
    fn blur_keeps_the_mean_and_spreads_a_spike() {
        for sigma in [1.0, 6.0] {
            let (w, h) = (64, 48);
            let mut m = vec![0.0f32; w * h];
            m[24 * w + 32] = 1.0;
            let b = gauss_blur(&m, w, h, sigma);
            let s: f32 = b.iter().sum();
            assert!((s - 1.0).abs() < 1e-3, "{sigma}: {s}");
            // Variance along x about sigma^2.
            let var: f32 = (0..w)
                .map(|x| {
                    let col: f32 = (0..h).map(|y| b[y * w + x]).sum();
                    col * (x as f32 - 32.0).powi(2)
                })
                .sum();
            assert!(
                (var.sqrt() - sigma as f32).abs() < 0.25 * sigma as f32,
                "{sigma}: {}",
                var.sqrt()
            );
        }
    }

    #[test]
    fn compass_finds_the_peak_of_a_quadratic() {
        let c = [0.3, -0.2, 0.1, 0.05, -0.4, 0.25];
        let mut f = |x: &[f64; 6]| {
            -(0..6)
                .map(|i| (i as f64 + 1.0) * (x[i] - c[i]).powi(2))
                .sum::<f64>()
        };
        let (x, _, _) = compass(&mut f, [0.0; 6], [0.5; 6], [1e-5; 6], [10.0; 6], 100_000);
        for i in 0..6 {
            assert!((x[i] - c[i]).abs() < 1e-4, "{x:?}");
        }
        // A bound holds the search inside it.
        let (x, _, _) = compass(&mut f, [0.0; 6], [0.5; 6], [1e-5; 6], [0.1; 6], 100_000);
        assert!(
            (x[4] + 0.1).abs() < 1e-4 && (x[0] - 0.1).abs() < 1e-4,
            "{x:?}"
        );
        let (x, _, _) = compass(&mut f, [0.0; 6], [0.5; 6], [1e-5; 6], [10.0; 6], 100_000);
        for i in 0..6 {
            assert!((x[i] - c[i]).abs() < 1e-4, "{x:?}");
        }
    }

    #[test]
    fn depth_jumps_make_edge_points() {
        // One ring: a wall at 10 m with a post at 5 m in the middle.
        let pts: Vec<[f32; 4]> = (0..100)
            .map(|i| {
                let a = (i as f32 * 0.2 - 10.0).to_radians();
                let r = if (45..55).contains(&i) { 5.0 } else { 10.0 };
                [r * a.cos(), r * a.sin(), 0.0, 0.2]
            })
            .collect();
        let e = lidar_edges(&pts, None, 1000);
        assert_eq!(e.len(), 2, "{e:?}");
        assert!(e.iter().all(|p| (p.p[0].hypot(p.p[1]) - 5.0).abs() < 1e-3));
    }
}
