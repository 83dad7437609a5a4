//! The LaserID x azimuth projection (paper section 3.1, Fig. 1 b).
//!
//! Row = laser id, column = azimuth bin
//! `col = floor(0.5 * (yaw / pi + 1) * W)`, `yaw = -atan2(y, x)`, clamped to `[0, W-1]`
//! (the authors' rule: the forward direction is the middle column, left of the car is left in
//! the map). Where several points hit one pixel, the nearest (smallest range) wins; on a tie the
//! earlier point stays. The index map records which point won.
//!
//! **Rows when `H` differs from the ring count `R`.** Laser id `r` owns the band of rows
//! `[floor(r H / R), floor((r + 1) H / R))`. For `H < R` (the paper's 32 x 512 ablation on a
//! 64-beam sweep) two rings share a row and the nearest point wins; for `H > R` (128 x 2048) each
//! point is written into every row of its band, so the map has no empty stripes and every filled
//! pixel still holds a point whose laser id and azimuth map back to it.
//!
//! **Pixel values.** Reflectance mode, as the authors build it: `intensity + 1/255` (so a point
//! of zero reflectance is not mistaken for an empty pixel), then scaled so the map maximum is
//! 255. Depth mode (the paper's depth-map ablation, Table 3): the range `sqrt(x^2+y^2+z^2)` in
//! metres, scaled the same way. Empty pixels are 0 in both.

use super::angle::{atan2_block, fast_atan2};
use super::error::FrontendError;
use super::image::{IndexMap, ReflectanceMap};
use super::laser_id::MAX_RINGS;
use crate::floor::floor_f32;
use core::f32::consts::FRAC_1_PI;

/// What each pixel of the projection map shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MapMode {
    /// LiDAR reflectance (the paper's choice).
    #[default]
    Reflectance,
    /// Range in metres (the depth-map ablation).
    Depth,
}

/// Size and content of the projection map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ProjectionConfig {
    /// Map rows `H` (64).
    pub height: usize,
    /// Map columns `W`, azimuth bins over 360 deg (1024).
    pub width: usize,
    /// Ring count `R` of the laser ids (64); ids must be below it.
    pub rings: usize,
    /// Reflectance or depth.
    pub mode: MapMode,
}

impl ProjectionConfig {
    /// The paper's 64 x 1024 reflectance map of a 64-beam sweep.
    pub const KITTI: Self = Self {
        height: 64,
        width: 1024,
        rings: 64,
        mode: MapMode::Reflectance,
    };
}

impl Default for ProjectionConfig {
    fn default() -> Self {
        Self::KITTI
    }
}

/// What the projection did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ProjectionStats {
    /// Map pixels that hold a point.
    pub filled: usize,
    /// Points projected (all of them; losers of a pixel included).
    pub points: usize,
}

impl ProjectionStats {
    /// Share of map pixels with a point, 0..1.
    pub fn fill_rate(&self, cfg: &ProjectionConfig) -> f32 {
        self.filled as f32 / (cfg.height * cfg.width) as f32
    }
}

/// Column of a LiDAR point (x forward, y left) in a map `width` bins wide:
/// `floor(0.5 * (-atan2(y, x) / pi + 1) * width)`, clamped to `[0, width-1]`.
#[inline]
pub fn column_of(x: f32, y: f32, width: usize) -> usize {
    column_from_atan2(fast_atan2(y, x), width)
}

/// Points per block of the vectorised `atan2`.
const BLOCK: usize = 64;

/// [`column_of`] from `atan2(y, x)` already computed.
#[inline]
fn column_from_atan2(atan2: f32, width: usize) -> usize {
    let c = map_coordinate(atan2, width);
    if width > MAX_FLOOR_WIDTH {
        let last = width.saturating_sub(1).min(i32::MAX as usize) as i32;
        return (c as i32).clamp(0, last) as usize;
    }
    column_in_floor_range(c, width)
}

/// The map coordinate `0.5 (-atan2 / pi + 1) W` of a point whose `atan2(y, x)` is `atan2`.
#[inline]
fn map_coordinate(atan2: f32, width: usize) -> f32 {
    let yaw = -atan2;
    (yaw * FRAC_1_PI + 1.0) * (0.5 * width as f32)
}

/// Widest map whose columns [`column_in_floor_range`] takes (`floor_f32`'s 2^22; `Config`
/// allows 4096, and [`project`] refuses wider).
const MAX_FLOOR_WIDTH: usize = 1 << 22;

/// The column of map coordinate `c` in a map at most [`MAX_FLOOR_WIDTH`] wide:
/// `(c as i32).clamp(0, W - 1)`, clamped first in `f32` (NaN to 0, as `as` does; yaw = pi is
/// kept off the end), then floored by `floor_f32` (truncation, for `c >= 0`), without `as`'s
/// saturating conversion (a scalar sequence on x86-64, and it kept the block from vectorising).
#[inline]
fn column_in_floor_range(c: f32, width: usize) -> usize {
    let last = width.saturating_sub(1) as f32;
    floor_f32(c.max(0.0).min(last)) as usize
}

/// The band of map rows `[first, end)` that laser id `ring` owns (see the module doc).
#[inline]
pub fn rows_of(ring: usize, rings: usize, height: usize) -> (usize, usize) {
    let first = ring * height / rings;
    let end = ((ring + 1) * height / rings).max(first + 1).min(height);
    (first, end)
}

/// Projects the sweep into `map` and `index` (both `cfg.height x cfg.width`).
///
/// `points` are `[x, y, z, reflectance]` (metres, reflectance 0..1), `laser_ids` one per point
/// from [`super::laser_id::recover_laser_ids`]. Errors: empty sweep, non-finite point, laser id
/// not below `cfg.rings`, short `laser_ids`, map shapes unlike `cfg`, more than `u32::MAX - 1`
/// points, `cfg.rings` above [`MAX_RINGS`], a map of `u32::MAX` cells or more or wider than
/// 2^22 columns ([`FrontendError::InvalidConfig`]).
pub fn project(
    points: &[[f32; 4]],
    laser_ids: &[u16],
    cfg: &ProjectionConfig,
    map: &mut ReflectanceMap<'_>,
    index: &mut IndexMap<'_>,
) -> Result<ProjectionStats, FrontendError> {
    check(points, laser_ids, cfg, map, index)?;
    let idx = index.indices_mut();
    idx.fill(IndexMap::EMPTY);
    // While points land, the map's own pixels hold the squared range of each pixel's nearest
    // point so far (no second buffer, no reads of the old winner); the values come after.
    let nearest = map.pixels_mut();
    nearest.fill(f32::INFINITY);
    let len = idx.len().min(nearest.len());
    let width = cfg.width as u32;
    // Row bands per ring, computed once (an integer division per point costs more than the
    // rest of its projection).
    let mut bands = [(0u32, 0u32); MAX_RINGS];
    for (r, b) in bands.iter_mut().enumerate().take(cfg.rings) {
        let (first, end) = rows_of(r, cfg.rings, cfg.height);
        *b = ((first * cfg.width) as u32, (end * cfg.width) as u32);
    }
    let (mut atan, mut cols, mut r2s) = ([0.0f32; BLOCK], [0u32; BLOCK], [0.0f32; BLOCK]);
    let blocks = points.chunks(BLOCK).zip(laser_ids.chunks(BLOCK));
    for (b, (chunk, ids)) in blocks.enumerate() {
        // Per-point arithmetic for the whole block first, in loops that vectorise; then the
        // scatter into the map, which cannot.
        if chunk.iter().fold(false, |bad, p| {
            bad | p.iter().fold(false, |b, &v| b | not_finite(v))
        }) {
            let k = chunk.iter().position(|p| p.iter().any(|&v| not_finite(v)));
            return Err(FrontendError::NonFinite {
                index: b * BLOCK + k.unwrap_or(0),
            });
        }
        atan2_block(chunk, 1.0, 1.0, &mut atan);
        for ((c, r), (&a, p)) in cols.iter_mut().zip(&mut r2s).zip(atan.iter().zip(chunk)) {
            *c = column_in_floor_range(map_coordinate(a, cfg.width), cfg.width) as u32;
            *r = range2(p);
        }
        let per_point = ids.iter().zip(cols.iter().zip(&r2s));
        for (k, (&ring, (&col, &r2))) in per_point.enumerate() {
            let i = b * BLOCK + k;
            let ring = usize::from(ring);
            let Some(&(first, end)) = bands.get(ring).filter(|_| ring < cfg.rings) else {
                return Err(FrontendError::RingOutOfRange { index: i, ring });
            };
            // The band's rows inside both buffers (they are the map's size, checked): the
            // loop's reads then carry no bounds tests of their own.
            let (mut at, end) = ((first + col) as usize, (end as usize).min(len));
            while at < end {
                // Selects, not branches: which point wins is data, not a predictable pattern.
                // The points are finite, so `r2` and `nearest` are never NaN and the select
                // is `min` (without its NaN handling).
                let best = nearest[at];
                let closer = r2 < best;
                nearest[at] = if closer { r2 } else { best };
                idx[at] = if closer { i as u32 } else { idx[at] };
                at += width as usize;
            }
        }
    }
    let filled = fill_values(points, cfg.mode, idx, map.pixels_mut());
    Ok(ProjectionStats {
        filled,
        points: points.len(),
    })
}

fn check(
    points: &[[f32; 4]],
    laser_ids: &[u16],
    cfg: &ProjectionConfig,
    map: &ReflectanceMap<'_>,
    index: &IndexMap<'_>,
) -> Result<(), FrontendError> {
    if cfg.height == 0 || cfg.width == 0 || cfg.rings == 0 || cfg.rings > MAX_RINGS {
        return Err(FrontendError::InvalidConfig);
    }
    if map.height() != cfg.height
        || map.width() != cfg.width
        || index.height() != cfg.height
        || index.width() != cfg.width
    {
        return Err(FrontendError::ShapeMismatch);
    }
    if points.is_empty() {
        return Err(FrontendError::EmptyInput);
    }
    if points.len() >= IndexMap::EMPTY as usize
        || cfg.height * cfg.width >= u32::MAX as usize
        || cfg.width > MAX_FLOOR_WIDTH
    {
        return Err(FrontendError::InvalidConfig);
    }
    if laser_ids.len() < points.len() {
        return Err(FrontendError::BufferTooSmall {
            needed: points.len(),
            got: laser_ids.len(),
        });
    }
    Ok(())
}

/// NaN or infinite, by the exponent bits (a form that vectorises).
#[inline]
fn not_finite(v: f32) -> bool {
    v.to_bits() & 0x7f80_0000 == 0x7f80_0000
}

#[inline]
fn range2(p: &[f32; 4]) -> f32 {
    p[0] * p[0] + p[1] * p[1] + p[2] * p[2]
}

/// Writes the raw value of each filled pixel, then scales so the maximum is 255. Returns the
/// filled count.
fn fill_values(points: &[[f32; 4]], mode: MapMode, idx: &[u32], pixels: &mut [f32]) -> usize {
    let mut filled = 0usize;
    let mut max = 0.0f32;
    for (v, &i) in pixels.iter_mut().zip(idx) {
        *v = match points.get(i as usize) {
            Some(p) => {
                filled += 1;
                match mode {
                    MapMode::Reflectance => p[3] + 1.0 / 255.0,
                    MapMode::Depth => libm::sqrtf(range2(p)),
                }
            }
            None => 0.0,
        };
        max = max.max(*v);
    }
    if max > 0.0 {
        let s = 255.0 / max;
        pixels.iter_mut().for_each(|v| *v *= s);
    }
    filled
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    #[test]
    fn columns_by_hand() {
        // Forward is the middle column, left (y > 0) is left of it, behind is the edges.
        assert_eq!(column_of(1.0, 0.0, 1024), 512);
        assert_eq!(column_of(0.0, 1.0, 1024), 256);
        assert_eq!(column_of(0.0, -1.0, 1024), 768);
        assert_eq!(column_of(-1.0, -1e-6, 1024), 1023);
        assert_eq!(column_of(-1.0, 1e-6, 1024), 0);
    }

    #[test]
    fn row_bands() {
        assert_eq!(rows_of(5, 64, 64), (5, 6));
        assert_eq!(rows_of(5, 64, 32), (2, 3));
        assert_eq!(rows_of(5, 64, 128), (10, 12));
        assert_eq!(rows_of(63, 64, 128), (126, 128));
    }

    #[test]
    fn nearest_wins_and_values_scale_to_255() {
        // Two points on one pixel (ring 1, forward) and one elsewhere.
        let pts = [
            [10.0, 0.0, 0.0, 0.9],
            [5.0, 0.0, 0.0, 0.4],
            [0.0, 3.0, 0.0, 0.0],
        ];
        let ids = [1u16, 1, 0];
        let cfg = ProjectionConfig {
            height: 2,
            width: 4,
            rings: 2,
            mode: MapMode::Reflectance,
        };
        let (mut m, mut ix) = ([0.0f32; 8], [0u32; 8]);
        let mut map = ReflectanceMap::new(&mut m, 2, 4).unwrap();
        let mut index = IndexMap::new(&mut ix, 2, 4).unwrap();
        let st = project(&pts, &ids, &cfg, &mut map, &mut index).unwrap();
        assert_eq!(st.filled, 2);
        assert_eq!(index.point_at(1, 2), Some(1));
        assert_eq!(index.point_at(0, 1), Some(2));
        let top = 0.4 + 1.0 / 255.0;
        assert!((map.get(1, 2).unwrap() - 255.0).abs() < 1e-3);
        let zero_refl = (1.0 / 255.0) / top * 255.0;
        assert!((map.get(0, 1).unwrap() - zero_refl).abs() < 1e-3);
        assert_eq!(map.get(0, 0), Some(0.0));
        let depth = ProjectionConfig {
            mode: MapMode::Depth,
            ..cfg
        };
        project(&pts, &ids, &depth, &mut map, &mut index).unwrap();
        assert!((map.get(1, 2).unwrap() - 255.0).abs() < 1e-3);
        assert!((map.get(0, 1).unwrap() - 153.0).abs() < 1e-3);
    }

    #[test]
    fn bad_input_is_typed() {
        let cfg = ProjectionConfig {
            height: 2,
            width: 4,
            rings: 2,
            mode: MapMode::Reflectance,
        };
        let (mut m, mut ix) = ([0.0f32; 8], [0u32; 8]);
        let mut map = ReflectanceMap::new(&mut m, 2, 4).unwrap();
        let mut index = IndexMap::new(&mut ix, 2, 4).unwrap();
        let e = project(&[], &[], &cfg, &mut map, &mut index);
        assert_eq!(e, Err(FrontendError::EmptyInput));
        let pts = [[1.0, 0.0, 0.0, 0.1], [1.0, f32::INFINITY, 0.0, 0.1]];
        let e = project(&pts, &[0, 0], &cfg, &mut map, &mut index);
        assert_eq!(e, Err(FrontendError::NonFinite { index: 1 }));
        let e = project(&pts[..1], &[2], &cfg, &mut map, &mut index);
        assert_eq!(e, Err(FrontendError::RingOutOfRange { index: 0, ring: 2 }));
        let wide = ProjectionConfig { width: 8, ..cfg };
        let e = project(&pts[..1], &[0], &wide, &mut map, &mut index);
        assert_eq!(e, Err(FrontendError::ShapeMismatch));
        // Wider than the block pass's floor handles (2^22 columns): refused, not misplaced.
        let w = MAX_FLOOR_WIDTH + 1;
        let (mut m, mut ix) = (std::vec![0.0f32; w], std::vec![0u32; w]);
        let mut map = ReflectanceMap::new(&mut m, 1, w).unwrap();
        let mut index = IndexMap::new(&mut ix, 1, w).unwrap();
        let huge = ProjectionConfig {
            height: 1,
            width: w,
            rings: 1,
            mode: MapMode::Reflectance,
        };
        let e = project(&pts[..1], &[0], &huge, &mut map, &mut index);
        assert_eq!(e, Err(FrontendError::InvalidConfig));
    }

    /// `column_of` on a map wider than 2^22 takes the saturating conversion: the same ends
    /// and middle as a narrow map's.
    #[test]
    fn columns_of_a_very_wide_map() {
        let w = MAX_FLOOR_WIDTH + 10;
        assert_eq!(column_of(1.0, 0.0, w), w / 2);
        assert_eq!(column_of(-1.0, -1e-6, w), w - 1);
        assert_eq!(column_of(-1.0, 1e-6, w), 0);
    }
}
