//! Pictures of the front end for a person: maps, filtered maps, edge pixels over their images.
//!
//! The 64-row LiDAR maps are stretched vertically (each row drawn `row_scale` times) so that
//! rings can be told apart on a screen; the camera crop is drawn at x2. Edge pixels are drawn in
//! two colours by the operator that fired: orange for `Sobel_left` (bright side on the left),
//! cyan for `Sobel_right`.

use anyhow::{anyhow, Context, Result};
use eepnet_core::frontend::{
    project, recover_laser_ids, EdgePixel, FrontendError, IndexMap, MapMode, ProjectionConfig,
    ReflectanceMap,
};
use eepnet_core::pipeline::Config;
use image::{Rgb, RgbImage};
use std::path::Path;

/// Colour of an empty map pixel (no point): dark navy, so holes differ from black reflectance.
pub const EMPTY: [u8; 3] = [10, 20, 60];
const LEFT: [u8; 3] = [255, 140, 0];
const RIGHT: [u8; 3] = [0, 230, 255];

/// A grey 0..255 image drawn at `(sx, sy)` pixels per pixel; `empty(i)` paints pixel `i` as a hole.
pub fn grey(
    px: &[f32],
    h: usize,
    w: usize,
    (sx, sy): (usize, usize),
    dim: f32,
    empty: impl Fn(usize) -> bool,
) -> RgbImage {
    RgbImage::from_fn((w * sx) as u32, (h * sy) as u32, |x, y| {
        let i = (y as usize / sy) * w + x as usize / sx;
        if empty(i) {
            return Rgb(EMPTY);
        }
        let g = (px.get(i).copied().unwrap_or(0.0) * dim).clamp(0.0, 255.0) as u8;
        Rgb([g, g, g])
    })
}

/// A colour ramp (black - purple - red - yellow - white) for `t` in 0..1.
pub fn heat(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.0, 0.0, 0.0],
        [90.0, 20.0, 140.0],
        [220.0, 40.0, 40.0],
        [255.0, 200.0, 0.0],
        [255.0, 255.0, 230.0],
    ];
    let t = t.clamp(0.0, 1.0) * 4.0;
    let k = (t as usize).min(3);
    let f = t - k as f32;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    [0, 1, 2].map(|c| (a[c] + (b[c] - a[c]) * f) as u8)
}

/// A 0..255 image through [`heat`] at `(sx, sy)`; `empty(i)` paints holes.
pub fn heat_map(
    px: &[f32],
    h: usize,
    w: usize,
    scale: (usize, usize),
    gain: f32,
    empty: impl Fn(usize) -> bool,
) -> RgbImage {
    let (sx, sy) = scale;
    RgbImage::from_fn((w * sx) as u32, (h * sy) as u32, |x, y| {
        let i = (y as usize / sy) * w + x as usize / sx;
        if empty(i) {
            return Rgb(EMPTY);
        }
        Rgb(heat(px.get(i).copied().unwrap_or(0.0) * gain / 255.0))
    })
}

/// Draws edge pixels onto `img` (drawn at `(sx, sy)`), coloured by operator.
pub fn draw_edges(img: &mut RgbImage, edges: &[EdgePixel], (sx, sy): (usize, usize)) {
    for e in edges {
        let c = if e.response > 0.0 { LEFT } else { RIGHT };
        for dy in 0..sy {
            for dx in 0..sx {
                let (x, y) = (usize::from(e.u) * sx + dx, usize::from(e.v) * sy + dy);
                if x < img.width() as usize && y < img.height() as usize {
                    img.put_pixel(x as u32, y as u32, Rgb(c));
                }
            }
        }
    }
}

/// Stacks images vertically with a 6-pixel gap (for side-by-side comparisons).
pub fn stack(parts: &[&RgbImage]) -> RgbImage {
    let w = parts.iter().map(|p| p.width()).max().unwrap_or(1);
    let h: u32 = parts.iter().map(|p| p.height() + 6).sum();
    let mut out = RgbImage::from_pixel(w, h.max(1), Rgb([255, 255, 255]));
    let mut y0 = 0;
    for p in parts {
        image::imageops::replace(&mut out, *p, 0, i64::from(y0));
        y0 += p.height() + 6;
    }
    out
}

/// Saves a PNG, whole or not at all ([`eepnet_io::files::write_atomic`]).
pub fn save(img: &RgbImage, path: &Path) -> Result<()> {
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .with_context(|| format!("encoding {}", path.display()))?;
    eepnet_io::files::write_atomic(path, &buf.into_inner())
}

/// The LiDAR map of `points` (metres, LiDAR frame) as the front end projects it before the
/// wavelet filter, with its index map, for pictures: the [`eepnet_core::pipeline::Registrar`]
/// filters its map in place, so a picture of the unfiltered map (or of the depth map of the
/// paper's ablation, `mode`) runs the core's laser ids and projection again with `config`'s
/// settings. `H x W` each, row-major.
pub fn unfiltered_map(
    points: &[[f32; 4]],
    rings: Option<&[u16]>,
    config: &Config,
    mode: MapMode,
) -> Result<(Vec<f32>, Vec<u32>)> {
    let (h, w) = (config.projection.height, config.projection.width);
    let e = |e: FrontendError| anyhow!("{e}");
    let mut ids = vec![0u16; points.len()];
    recover_laser_ids(points, rings, &config.laser_ids, &mut ids).map_err(e)?;
    let (mut px, mut ix) = (vec![0.0f32; h * w], vec![0u32; h * w]);
    let mut map = ReflectanceMap::new(&mut px, h, w).map_err(e)?;
    let mut index = IndexMap::new(&mut ix, h, w).map_err(e)?;
    let cfg = ProjectionConfig {
        mode,
        ..config.projection
    };
    project(points, &ids, &cfg, &mut map, &mut index).map_err(e)?;
    Ok((px, ix))
}
