//! The simulated left colour camera (KITTI's `image_2`): a pinhole with P2's intrinsics looking
//! through the rectified camera frame, one ray per pixel.
//!
//! Shading: `albedo * (sun * max(0, n.s) * lit + sky * (0.6 + 0.4 n_z))`, where `lit` is a shadow
//! ray towards the sun; glass adds a dim reflection of the sky; rays that hit nothing see a sky
//! graded from horizon to zenith with a sun disc. Then, in order: the scene's exposure, a
//! filmic tone curve and the sRGB gamma, vignetting (`1 - 0.35 r^2`, `r` = distance from the
//! principal point over the half diagonal), a light 3 x 3 blur (weights 1 4 1: lens and demosaicing), and
//! sensor noise (N(0, 2 + 4 sqrt(level)) levels of 255), rounded to 8 bits. Noise comes from a
//! hash of the pixel, so rows render in parallel and frames are reproducible.

use super::geom::{dot, madd, normalise, V3};
use super::scene::Scene;
use super::texture::{gauss, hash};
use eepnet_core::{Intrinsics, Pose};
use rayon::prelude::*;

/// Renders the camera image (`width x height`, interleaved RGB8).
///
/// `k` are the intrinsics, `velo_to_cam` maps LiDAR points into this camera's frame
/// (`p_cam = R p + t`), `key` seeds the noise.
pub fn render(
    scene: &Scene,
    k: &Intrinsics,
    velo_to_cam: &Pose,
    width: usize,
    height: usize,
    key: u64,
) -> Vec<u8> {
    let r = velo_to_cam.rotation.matrix();
    let t = velo_to_cam.translation;
    // Camera centre and axes in the LiDAR frame: c = -R^T t; the ray through a pixel is R^T d_cam.
    let c = -(r.transpose() * t);
    let [sx, sy, yaw] = scene.sensor;
    let (cy, sn) = (yaw.cos(), yaw.sin());
    let to_world = |v: [f64; 3]| -> V3 {
        let (x, y) = (v[0] as f32, v[1] as f32);
        [cy * x - sn * y, sn * x + cy * y, v[2] as f32]
    };
    let origin = {
        let w = to_world([c.x, c.y, c.z]);
        [w[0] + sx, w[1] + sy, w[2]]
    };
    let rt = r.transpose();
    let cols: Vec<V3> = (0..3)
        .map(|j| to_world([rt[(0, j)], rt[(1, j)], rt[(2, j)]]))
        .collect();
    let (cam_x, cam_y, cam_z) = (cols[0], cols[1], cols[2]);
    let light = &scene.light;
    let exposure = 0.5 * light.exposure;
    let mut linear = vec![[0.0f32; 3]; width * height];
    linear
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(v, row)| {
            let ny = ((v as f64 + 0.5 - k.cy) / k.fy) as f32;
            for (u, px) in row.iter_mut().enumerate() {
                let nx = ((u as f64 + 0.5 - k.cx) / k.fx) as f32;
                let d = normalise(madd(madd(cam_z, cam_x, nx), cam_y, ny));
                *px = shade(scene, origin, d);
            }
        });
    // Tone map, vignette.
    let (hw, hh) = (width as f32 / 2.0, height as f32 / 2.0);
    let diag2 = hw * hw + hh * hh;
    // Tone curve and gamma, `255 (1 - exp(-1.6 x))^(1 / 2.2)`, tabulated over x in [0, 8]
    // (linear interpolation; the curve is within 1e-3 of 255 beyond).
    const STEPS: usize = 4096;
    const X_MAX: f32 = 8.0;
    let lut: Vec<f32> = (0..=STEPS)
        .map(|k| {
            let x = k as f32 * X_MAX / STEPS as f32;
            (1.0 - (-1.6 * x).exp()).powf(1.0 / 2.2) * 255.0
        })
        .collect();
    let tone = |x: f32| {
        let f = (x.max(0.0) * (STEPS as f32 / X_MAX)).min(STEPS as f32 - 1.0);
        let k = f as usize;
        lut[k] + (lut[k + 1] - lut[k]) * (f - k as f32)
    };
    let mut srgb = vec![[0.0f32; 3]; width * height];
    srgb.par_chunks_mut(width)
        .zip(linear.par_chunks(width))
        .enumerate()
        .for_each(|(v, (out, inp))| {
            for (u, (o, i)) in out.iter_mut().zip(inp).enumerate() {
                let (du, dv) = (u as f32 - k.cx as f32, v as f32 - k.cy as f32);
                let vig = 1.0 - 0.35 * (du * du + dv * dv) / diag2;
                for ch in 0..3 {
                    o[ch] = tone(i[ch] * exposure * vig);
                }
            }
        });
    // 3 x 3 binomial blur and noise.
    let mut out = vec![0u8; width * height * 3];
    out.par_chunks_mut(width * 3)
        .enumerate()
        .for_each(|(v, row)| {
            let vs = [v.saturating_sub(1), v, (v + 1).min(height - 1)];
            for u in 0..width {
                let us = [u.saturating_sub(1), u, (u + 1).min(width - 1)];
                let mut acc = [0.0f32; 3];
                for (a, &vv) in vs.iter().enumerate() {
                    for (b, &uu) in us.iter().enumerate() {
                        let w = [1.0, 4.0, 1.0][a] * [1.0, 4.0, 1.0][b];
                        let p = srgb[vv * width + uu];
                        for ch in 0..3 {
                            acc[ch] += w * p[ch];
                        }
                    }
                }
                let h = hash(key, (v * width + u) as u64);
                for ch in 0..3 {
                    let level = acc[ch] / 36.0;
                    let sigma = 2.0 + 4.0 * (level / 255.0).sqrt();
                    let n = sigma * gauss(hash(h, ch as u64));
                    row[u * 3 + ch] = (level + n).round().clamp(0.0, 255.0) as u8;
                }
            }
        });
    out
}

fn sky(scene: &Scene, d: V3) -> V3 {
    let l = &scene.light;
    let up = d[2].max(0.0).sqrt();
    let mut c = [
        l.horizon[0] + (l.zenith[0] - l.horizon[0]) * up,
        l.horizon[1] + (l.zenith[1] - l.horizon[1]) * up,
        l.horizon[2] + (l.zenith[2] - l.horizon[2]) * up,
    ];
    let s = dot(d, l.sun);
    if s > 0.9995 {
        c = [c[0] + 4.0, c[1] + 4.0, c[2] + 3.8];
    } else if s > 0.99 {
        let g = (s - 0.99) * 60.0;
        c = [c[0] + g, c[1] + g, c[2] + 0.9 * g];
    }
    c
}

fn shade(scene: &Scene, o: V3, d: V3) -> V3 {
    let mut t0 = 0.05;
    let mut found = None;
    // Gaps between leaves: a crown seen from outside lets the view through in patches.
    for _ in 0..3 {
        let Some(hit) = scene.grid.trace(o, d, t0, 2000.0) else {
            break;
        };
        let p = madd(o, d, hit.t);
        if scene.see_through(&hit, p) {
            t0 = hit.t + 0.05;
            continue;
        }
        found = Some(hit);
        break;
    }
    let Some(hit) = found else {
        return sky(scene, d);
    };
    let p = madd(o, d, hit.t);
    let m = scene.sample(&hit, p);
    let l = &scene.light;
    let n = hit.n;
    let ns = dot(n, l.sun);
    let lit = if ns > 0.0 {
        let q = madd(p, n, 0.01);
        if scene
            .grid
            .occluded_by(q, l.sun, 0.0, 300.0, &|prim, x| scene.blocks_sun(prim, x))
        {
            0.0
        } else {
            ns
        }
    } else {
        0.0
    };
    let amb = 0.6 + 0.4 * n[2];
    let mut c: V3 =
        core::array::from_fn(|ch| m.rgb[ch] * (l.sun_rgb[ch] * lit + l.sky_rgb[ch] * amb));
    if m.glass {
        // Reflection of the sky (and, in dim form, the street) off the glass.
        let r = madd(d, n, -2.0 * dot(d, n));
        let s = sky(scene, normalise([r[0], r[1], r[2].max(0.02)]));
        let f = 0.08 + 0.25 * (1.0 + dot(d, n)).powi(4);
        let dark = 0.4 + 0.6 * super::texture::unit(hash(scene.seed, (p[2] * 0.3) as i64 as u64));
        for (cc, sc) in c.iter_mut().zip(s) {
            *cc += f * sc * dark;
        }
    }
    // Haze with distance.
    let fog = 1.0 - (-hit.t / 900.0).exp();
    core::array::from_fn(|ch| c[ch] * (1.0 - fog) + l.horizon[ch] * fog)
}
