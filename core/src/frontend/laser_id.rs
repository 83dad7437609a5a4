//! Laser ids (the rows of the LaserID x azimuth map, paper section 3.1).
//!
//! Three sources, picked by [`LaserIdMethod`]:
//!
//! - **Ring field**: the driver's per-point ring number. Drivers disagree on whether ring 0 is the
//!   top or the bottom beam, so the ids are flipped when the mean elevation rises with the ring.
//! - **Point order** (KITTI): a raw HDL-64E sweep is stored ring by ring. With
//!   `a_i = -atan2(y_i, -x_i)`, `a` rises within a ring and a new ring starts where
//!   `a_{i+1} - a_i < -0.005 rad`; the ring of point `i` is the number of such jumps before it.
//!   The result is validated: at most the sensor's ring count, at least half of it, and mean
//!   elevation strictly falling from row to row (row 0 = top beam). A shuffled or
//!   motion-compensated sweep fails these checks with a typed error.
//! - **Elevation binning** (RangeNet++): `row = floor((up - elev) / (up - down) * rings)` over the
//!   vertical field `[down, up]` (default +3 / -25 deg), clamped. Works for any sweep, but the
//!   HDL-64E's uneven beam spacing leaves some rows empty and merges others.
//!
//! [`LaserIdMethod::Auto`] (the default) uses the ring field when there is one, else point order,
//! and falls back to elevation binning when point order fails validation.

use super::angle::atan2_block;
use super::error::FrontendError;
use crate::floor::floor_f32;

/// The most rings (rows of laser ids) the front end handles.
pub const MAX_RINGS: usize = 256;

/// Where the laser ids come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum LaserIdMethod {
    /// The sensor driver's ring field, one id per point.
    RingField,
    /// Recovery from the point order of a ring-by-ring sweep (KITTI).
    PointOrder,
    /// Binning of the elevation angle over the configured vertical field.
    ElevationBins,
    /// Ring field if given, else point order, else elevation bins if point order fails.
    #[default]
    Auto,
}

/// Settings of laser-id recovery.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct LaserIdConfig {
    /// Which source to use.
    pub method: LaserIdMethod,
    /// The sensor's ring count (64 for the HDL-64E), at most [`MAX_RINGS`].
    pub rings: usize,
    /// Azimuth drop, radians (positive), that starts a new ring in point order (0.005).
    pub jump_rad: f32,
    /// Upper edge of the vertical field for elevation binning, degrees (+3).
    pub fov_up_deg: f32,
    /// Lower edge of the vertical field for elevation binning, degrees (-25).
    pub fov_down_deg: f32,
}

impl LaserIdConfig {
    /// KITTI's Velodyne HDL-64E: 64 rings, 0.005 rad jump, +3 / -25 deg field, `Auto`.
    pub const HDL64: Self = Self {
        method: LaserIdMethod::Auto,
        rings: 64,
        jump_rad: 0.005,
        fov_up_deg: 3.0,
        fov_down_deg: -25.0,
    };
}

impl Default for LaserIdConfig {
    fn default() -> Self {
        Self::HDL64
    }
}

/// What laser-id recovery found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct LaserIds {
    /// Number of rings: one more than the largest id written.
    pub rings: usize,
    /// The source actually used (never `Auto`).
    pub method: LaserIdMethod,
}

/// Writes the laser id of every point into `out[..points.len()]` (row 0 = top beam) and
/// returns how many rings there are and which source was used.
///
/// `points` are `[x, y, z, reflectance]` in metres (LiDAR frame); `ring_field` is the driver's
/// ring per point, if any. Non-finite points, an empty sweep, a short `out` or `ring_field`,
/// and failed validation are typed errors.
pub fn recover_laser_ids(
    points: &[[f32; 4]],
    ring_field: Option<&[u16]>,
    cfg: &LaserIdConfig,
    out: &mut [u16],
) -> Result<LaserIds, FrontendError> {
    check_input(points, cfg, out)?;
    first_non_finite(points)?;
    recover_checked(points, ring_field, cfg, out)
}

/// [`recover_laser_ids`] for a caller that tests the points' finiteness itself, after: the
/// front end, whose projection tests every point anyway (the separate scan was 2.3 M of its
/// 33 M instructions on a KITTI sweep in the firmware image). Non-finite points give
/// meaningless ids here, never a panic; any error is [`FrontendError::NonFinite`] of the first
/// such point when there is one, so the caller sees what [`recover_laser_ids`] would say.
pub(crate) fn recover_laser_ids_finite_later(
    points: &[[f32; 4]],
    ring_field: Option<&[u16]>,
    cfg: &LaserIdConfig,
    out: &mut [u16],
) -> Result<LaserIds, FrontendError> {
    check_input(points, cfg, out)?;
    recover_checked(points, ring_field, cfg, out).map_err(|e| match first_non_finite(points) {
        Err(nf) => nf,
        Ok(()) => e,
    })
}

/// The ids once the input's shape is checked.
fn recover_checked(
    points: &[[f32; 4]],
    ring_field: Option<&[u16]>,
    cfg: &LaserIdConfig,
    out: &mut [u16],
) -> Result<LaserIds, FrontendError> {
    let out = &mut out[..points.len()];
    let method = match (cfg.method, ring_field) {
        (LaserIdMethod::Auto, Some(_)) => LaserIdMethod::RingField,
        (LaserIdMethod::Auto, None) => {
            return match from_point_order(points, cfg, out) {
                Ok(rings) => Ok(LaserIds {
                    rings,
                    method: LaserIdMethod::PointOrder,
                }),
                Err(_) => Ok(LaserIds {
                    rings: from_elevation(points, cfg, out),
                    method: LaserIdMethod::ElevationBins,
                }),
            };
        }
        (m, _) => m,
    };
    let rings = match method {
        LaserIdMethod::RingField => from_ring_field(points, ring_field.unwrap_or(&[]), cfg, out)?,
        LaserIdMethod::PointOrder => from_point_order(points, cfg, out)?,
        _ => from_elevation(points, cfg, out),
    };
    Ok(LaserIds { rings, method })
}

fn check_input(points: &[[f32; 4]], cfg: &LaserIdConfig, out: &[u16]) -> Result<(), FrontendError> {
    let fov_ok = cfg.fov_up_deg.is_finite()
        && cfg.fov_down_deg.is_finite()
        && cfg.fov_up_deg > cfg.fov_down_deg;
    if cfg.rings == 0 || cfg.rings > MAX_RINGS || !fov_ok {
        return Err(FrontendError::InvalidConfig);
    }
    if points.is_empty() {
        return Err(FrontendError::EmptyInput);
    }
    if out.len() < points.len() {
        return Err(FrontendError::BufferTooSmall {
            needed: points.len(),
            got: out.len(),
        });
    }
    Ok(())
}

/// [`FrontendError::NonFinite`] of the first point with a NaN or infinite value.
fn first_non_finite(points: &[[f32; 4]]) -> Result<(), FrontendError> {
    match points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        Some(index) => Err(FrontendError::NonFinite { index }),
        None => Ok(()),
    }
}

/// Points per block of the vectorised `atan2`.
const BLOCK: usize = 64;

/// The azimuth-jump rule; validated. Returns the ring count.
///
/// Two passes: the jumps alone first (the ids, and [`FrontendError::TooManyRings`] as soon as
/// there are too many: a sweep turned by the evaluation protocol's yaw wraps inside every ring
/// and fails there, about half way through), then the rows' mean elevations for the
/// validation, only for a sweep that got that far. The sums are the same, in the same order,
/// as one pass with a run per ring made.
fn from_point_order(
    points: &[[f32; 4]],
    cfg: &LaserIdConfig,
    out: &mut [u16],
) -> Result<usize, FrontendError> {
    let rings = point_order_jumps(points, cfg, out)?;
    if 2 * rings < cfg.rings {
        return Err(FrontendError::TooFewRings {
            found: rings,
            max: cfg.rings,
        });
    }
    let mut rows = RowElevation::new();
    for (p, &id) in points.iter().zip(out.iter()) {
        rows.add(p, usize::from(id));
    }
    match rows.order(rings) {
        RowOrder::Falling => Ok(rings),
        RowOrder::Rising => Err(FrontendError::RingOrder { row: 0 }),
        RowOrder::Broken(row) => Err(FrontendError::RingOrder { row }),
    }
}

/// The ring of each point by the jump rule into `out`; the ring count, or
/// [`FrontendError::TooManyRings`] at the first jump too many.
fn point_order_jumps(
    points: &[[f32; 4]],
    cfg: &LaserIdConfig,
    out: &mut [u16],
) -> Result<usize, FrontendError> {
    let mut ring = 0usize;
    let mut prev = f32::NEG_INFINITY;
    // atan2(y, -x) a block at a time (vectorised), then the sequential jump rule.
    let mut atan = [0.0f32; BLOCK];
    for (chunk, ids) in points.chunks(BLOCK).zip(out.chunks_mut(BLOCK)) {
        atan2_block(chunk, 1.0, -1.0, &mut atan);
        for (id, &t) in ids.iter_mut().zip(&atan[..chunk.len()]) {
            let a = -t;
            if a - prev < -cfg.jump_rad {
                ring += 1;
                if ring >= cfg.rings {
                    return Err(FrontendError::TooManyRings {
                        found: ring + 1,
                        max: cfg.rings,
                    });
                }
            }
            prev = a;
            *id = ring as u16;
        }
    }
    Ok(ring + 1)
}

/// The driver's ring field, flipped when ring 0 is the bottom beam.
fn from_ring_field(
    points: &[[f32; 4]],
    field: &[u16],
    cfg: &LaserIdConfig,
    out: &mut [u16],
) -> Result<usize, FrontendError> {
    if field.len() < points.len() {
        return Err(FrontendError::BufferTooSmall {
            needed: points.len(),
            got: field.len(),
        });
    }
    let mut rings = 0usize;
    for (index, (&r, id)) in field.iter().zip(out.iter_mut()).enumerate() {
        if usize::from(r) >= cfg.rings {
            return Err(FrontendError::RingOutOfRange {
                index,
                ring: usize::from(r),
            });
        }
        rings = rings.max(usize::from(r) + 1);
        *id = r;
    }
    let mut rows = RowElevation::new();
    points
        .iter()
        .zip(out.iter())
        .for_each(|(p, &r)| rows.add(p, usize::from(r)));
    match rows.order(rings) {
        RowOrder::Falling => {}
        RowOrder::Rising => out.iter_mut().for_each(|r| *r = (rings - 1) as u16 - *r),
        RowOrder::Broken(row) => return Err(FrontendError::RingOrder { row }),
    }
    Ok(rings)
}

/// Elevation binning over `[fov_down, fov_up]`; returns the configured ring count.
fn from_elevation(points: &[[f32; 4]], cfg: &LaserIdConfig, out: &mut [u16]) -> usize {
    // Row `r >= 1` starts below the elevation `e_r = up - r (up - down) / rings`, so a point's
    // row is the number of those edges at or above its elevation: where a binary search on
    // [`elevation_key`] (monotone in the elevation) ends, found from a table ([`RowEdges`]),
    // with no `atan2` or `floor` per point (they were two thirds of the front end's laser ids
    // on KITTI frames).
    let up = f64::from(cfg.fov_up_deg).to_radians();
    let step = (up - f64::from(cfg.fov_down_deg).to_radians()) / cfg.rings as f64;
    let mut keys = [0.0f32; MAX_RINGS];
    let keys = &mut keys[..cfg.rings - 1];
    for (r, k) in keys.iter_mut().enumerate() {
        *k = angle_key(up - (r + 1) as f64 * step);
    }
    let table = RowEdges::new(keys);
    // Each block's keys first, in a loop that vectorises (the division, the selects); then
    // the rows, one point at a time (the bucket's `sqrt` and the walk do not).
    let mut block = [0.0f32; BLOCK];
    let mut buckets = [0u32; BLOCK];
    for (chunk, ids) in points.chunks(BLOCK).zip(out.chunks_mut(BLOCK)) {
        for (k, p) in block.iter_mut().zip(chunk) {
            *k = point_key(p);
        }
        let Some(t) = &table else {
            for (id, &key) in ids.iter_mut().zip(&block) {
                *id = keys.partition_point(|&k| k >= key) as u16;
            }
            continue;
        };
        for (b, &key) in buckets.iter_mut().zip(&block) {
            *b = t.bucket(key);
        }
        for ((id, &key), &b) in ids.iter_mut().zip(&block).zip(&buckets) {
            *id = t.row_from(key, b) as u16;
        }
    }
    cfg.rings
}

/// [`elevation_key`], or on the z axis (and for a point that is not finite, where `x^2 + y^2 >
/// 0` fails) `+inf` above the sensor, `-inf` below it, 0 at it. Branch-free, so that a block
/// of points vectorises.
#[inline(always)]
fn point_key(p: &[f32; 4]) -> f32 {
    let rho2 = p[0] * p[0] + p[1] * p[1];
    let key = p[2] * libm::fabsf(p[2]) / rho2;
    let axis = if p[2] > 0.0 {
        f32::INFINITY
    } else if p[2] < 0.0 {
        f32::NEG_INFINITY
    } else {
        0.0
    };
    if rho2 > 0.0 {
        key
    } else {
        axis
    }
}

/// Buckets of [`RowEdges`] over the rows' span of `tan(elevation)`.
const ROW_BUCKETS: usize = 512;

/// Where the binary search over the row edges' keys would end, found from a table over
/// `tan(elevation)` (nearly uniform in the row edges, unlike the keys) and a step or two:
/// the same comparisons as the search, so the same row.
struct RowEdges<'k> {
    keys: &'k [f32],
    lo: f32,
    scale: f32,
    /// Keys at or above the top of the bucket after the next: at most the count of any key
    /// in the bucket (one bucket of slack for rounding).
    start: [u16; ROW_BUCKETS],
}

impl<'k> RowEdges<'k> {
    /// `None` without keys, with a key at a pole (infinite), or when the keys span too little
    /// of `tan` for the table's slack (one key; a field of about a thousandth of a degree).
    fn new(keys: &'k [f32]) -> Option<Self> {
        let (&top, &bottom) = (keys.first()?, keys.last()?);
        if !(top.is_finite() && bottom.is_finite()) {
            return None;
        }
        let (lo, hi) = (tan_of(bottom), tan_of(top));
        // Buckets far wider than an f32 step of `tan` there (at least 32 eps |tan|max, 16
        // ulp), or no table (a single key, a field of a few thousandths of a degree): the
        // slack of one bucket must cover the rounding and `approx_sqrt`'s few ulp.
        // (`lo` and `hi` are finite: the keys are.)
        if hi - lo < 16384.0 * f32::EPSILON * libm::fabsf(lo).max(libm::fabsf(hi)) {
            return None;
        }
        let scale = ROW_BUCKETS as f32 / (hi - lo);
        let mut start = [0u16; ROW_BUCKETS];
        for (b, s) in start.iter_mut().enumerate() {
            let upper = lo + (b + 2) as f32 / scale;
            let k = upper * libm::fabsf(upper);
            *s = keys.partition_point(|&x| x >= k) as u16;
        }
        scale.is_finite().then_some(Self {
            keys,
            lo,
            scale,
            start,
        })
    }

    /// The number of keys at or above `key` (the row).
    #[cfg(test)]
    fn row(&self, key: f32) -> usize {
        self.row_from(key, self.bucket(key))
    }

    /// The bucket of `key`'s `tan(elevation)`, clamped to the table (a key below the span
    /// takes the first bucket, one above it the last), or [`ROW_BUCKETS`] where that is not
    /// finite (a NaN, a pole) or the key is subnormal.
    /// Branch-free, in float arithmetic alone (so a block of keys vectorises): `tan` by
    /// [`approx_sqrt`], within a few ulp.
    ///
    /// Any bucket whose start is at most the row gives the row, the walk adding the rest: the
    /// table's bucket of slack covers the few ulp (a bucket is at least `16384 eps |tan|max /
    /// 512`, 16 ulp of the largest `tan`, [`RowEdges::new`]); a bucket too high only
    /// lengthens the walk; below the span the first bucket's start leaves out only keys above
    /// it, and the last bucket's start is 0.
    #[inline(always)]
    fn bucket(&self, key: f32) -> u32 {
        let t = approx_sqrt(libm::fabsf(key));
        let t = if key < 0.0 { -t } else { t };
        let x = (t - self.lo) * self.scale;
        // `max` and `min` take the number over a NaN: tested first. (`approx_sqrt` of an
        // infinity is not `inf`: the poles take the search too; nor is it within a few ulp of a
        // subnormal, which a field of 1e-18 deg could tell apart: those take the search.)
        let subnormal = key != 0.0 && libm::fabsf(key) < f32::MIN_POSITIVE;
        let search = !x.is_finite() || subnormal;
        let b = floor_f32(x.max(0.0).min(ROW_BUCKETS as f32 - 1.0));
        if search {
            ROW_BUCKETS as u32
        } else {
            b
        }
    }

    /// The row of `key` from its [`RowEdges::bucket`]: the keys at or above the bucket's
    /// slack, then a step or two; for a NaN, a pole or a subnormal key, the binary search.
    #[inline]
    fn row_from(&self, key: f32, bucket: u32) -> usize {
        let Some(&start) = self.start.get(bucket as usize) else {
            return self.keys.partition_point(|&k| k >= key);
        };
        let mut r = usize::from(start);
        while r < self.keys.len() && self.keys[r] >= key {
            r += 1;
        }
        r
    }
}

/// `sqrt(a)` for `a >= 0` within a few ulp (0 at 0; not finite, of either sign, for an
/// infinite or NaN `a`; subnormals imprecise but tiny), in float arithmetic and bit operations alone:
/// `libm::sqrtf` is a scalar instruction, which keeps a loop from vectorising. The inverse
/// square root from its bits' first guess, three Newton steps (relative error 3.4 % ->
/// 1.8e-3 -> 4.6e-6 -> rounding), times `a`.
#[inline(always)]
fn approx_sqrt(a: f32) -> f32 {
    let h = 0.5 * a;
    let mut y = f32::from_bits(0x5f37_59df_u32.wrapping_sub(a.to_bits() >> 1));
    for _ in 0..3 {
        y *= 1.5 - h * y * y;
    }
    a * y
}

/// `tan(e)` from [`elevation_key`]'s `tan(e) |tan(e)|`.
#[inline]
fn tan_of(key: f32) -> f32 {
    let t = libm::sqrtf(libm::fabsf(key));
    if key < 0.0 {
        -t
    } else {
        t
    }
}

/// [`elevation_key`] of the elevation `e` (radians): `tan(e) |tan(e)|`, infinite at and
/// beyond the poles.
fn angle_key(e: f64) -> f32 {
    let half_pi = core::f64::consts::FRAC_PI_2;
    if e >= half_pi {
        return f32::INFINITY;
    }
    if e <= -half_pi {
        return f32::NEG_INFINITY;
    }
    let t = libm::tan(e);
    (t * libm::fabs(t)) as f32
}

enum RowOrder {
    Falling,
    Rising,
    Broken(usize),
}

/// `tan(e) |tan(e)| = z |z| / (x^2 + y^2)` of a point at elevation `e`: monotone in `e`, with no
/// `sqrt` (libm's is a legacy-SSE instruction that stalls next to AVX code) and no `atan`.
/// `None` on the z axis.
#[inline]
fn elevation_key(p: &[f32; 4]) -> Option<f32> {
    let rho2 = p[0] * p[0] + p[1] * p[1];
    (rho2 > 0.0).then(|| p[2] * libm::fabsf(p[2]) / rho2)
}

/// Per-row sums of [`elevation_key`], to check that the mean elevation falls from row to row.
/// Rows without points are skipped.
struct RowElevation {
    key: [f32; MAX_RINGS],
    count: [f32; MAX_RINGS],
}

impl RowElevation {
    fn new() -> Self {
        Self {
            key: [0.0; MAX_RINGS],
            count: [0.0; MAX_RINGS],
        }
    }

    #[inline]
    fn add(&mut self, p: &[f32; 4], row: usize) {
        let r = row.min(MAX_RINGS - 1);
        if let Some(k) = elevation_key(p) {
            self.key[r] += k;
            self.count[r] += 1.0;
        }
    }

    fn order(&self, rings: usize) -> RowOrder {
        let (mut falling, mut rising) = (true, true);
        let mut first_break = None;
        let mut prev: Option<f32> = None;
        for row in 0..rings.min(MAX_RINGS) {
            if self.count[row] == 0.0 {
                continue;
            }
            let mean = self.key[row] / self.count[row];
            if let Some(p) = prev {
                if mean >= p {
                    falling = false;
                    first_break.get_or_insert(row);
                }
                if mean <= p {
                    rising = false;
                }
            }
            prev = Some(mean);
        }
        if falling {
            RowOrder::Falling
        } else if rising {
            RowOrder::Rising
        } else {
            RowOrder::Broken(first_break.unwrap_or(0))
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    /// Three rings of four points each, stored ring by ring, top ring first.
    fn three_rings() -> [[f32; 4]; 12] {
        let mut pts = [[0.0f32; 4]; 12];
        for ring in 0..3 {
            for k in 0..4 {
                // a = -atan2(y, -x) rises with k: az from -2.5 to 2.5 rad.
                let a = -2.5 + 5.0 * k as f32 / 3.0;
                let (x, y) = (-libm::cosf(-a), libm::sinf(-a));
                let z = 0.1 - 0.1 * ring as f32;
                pts[ring * 4 + k] = [10.0 * x, 10.0 * y, 10.0 * z, 0.5];
            }
        }
        pts
    }

    #[test]
    fn point_order_counts_jumps() {
        let pts = three_rings();
        let mut ids = [0u16; 12];
        let cfg = LaserIdConfig {
            rings: 4,
            ..LaserIdConfig::HDL64
        };
        let got = recover_laser_ids(&pts, None, &cfg, &mut ids).unwrap();
        assert_eq!(got.rings, 3);
        assert_eq!(got.method, LaserIdMethod::PointOrder);
        assert_eq!(ids, [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]);
    }

    #[test]
    fn too_many_rings_is_an_error_and_auto_falls_back() {
        let pts = three_rings();
        let mut ids = [0u16; 12];
        let cfg = LaserIdConfig {
            rings: 2,
            method: LaserIdMethod::PointOrder,
            ..LaserIdConfig::HDL64
        };
        let e = recover_laser_ids(&pts, None, &cfg, &mut ids).unwrap_err();
        assert_eq!(e, FrontendError::TooManyRings { found: 3, max: 2 });
        let auto = LaserIdConfig {
            method: LaserIdMethod::Auto,
            ..cfg
        };
        let got = recover_laser_ids(&pts, None, &auto, &mut ids).unwrap();
        assert_eq!(got.method, LaserIdMethod::ElevationBins);
    }

    #[test]
    fn upside_down_rings_are_an_order_error() {
        let mut pts = three_rings();
        for p in pts.iter_mut() {
            p[2] = -p[2];
        }
        let mut ids = [0u16; 12];
        let cfg = LaserIdConfig {
            rings: 4,
            method: LaserIdMethod::PointOrder,
            ..LaserIdConfig::HDL64
        };
        let e = recover_laser_ids(&pts, None, &cfg, &mut ids).unwrap_err();
        assert_eq!(e, FrontendError::RingOrder { row: 0 });
    }

    #[test]
    fn ring_field_is_flipped_when_ring_zero_is_the_bottom() {
        let pts = three_rings();
        let field = [2u16, 2, 2, 2, 1, 1, 1, 1, 0, 0, 0, 0];
        let mut ids = [0u16; 12];
        let got = recover_laser_ids(&pts, Some(&field), &LaserIdConfig::HDL64, &mut ids).unwrap();
        assert_eq!(got.method, LaserIdMethod::RingField);
        assert_eq!(ids, [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]);
    }

    #[test]
    fn elevation_bins_by_hand() {
        // One-degree rows from +3 deg: +2 deg -> row 1, -24.5 deg -> row 27, -78 deg clamps.
        let pts = [
            [10.0, 0.0, 10.0 * libm::tanf(2.0f32.to_radians()), 0.0],
            [10.0, 0.0, 10.0 * libm::tanf(-24.5f32.to_radians()), 0.0],
            [10.0, 0.0, -50.0, 0.0],
        ];
        let cfg = LaserIdConfig {
            rings: 28,
            method: LaserIdMethod::ElevationBins,
            ..LaserIdConfig::HDL64
        };
        let mut ids = [0u16; 3];
        recover_laser_ids(&pts, None, &cfg, &mut ids).unwrap();
        assert_eq!(ids, [1, 27, 27]);
    }

    /// The binary search on elevation keys gives the row of the formula
    /// `floor((up - elev) / (up - down) * rings)`, clamped, except for points within a hair of a
    /// row's edge (where the formula's own rounding decides), and never more than one row off.
    #[test]
    fn elevation_bins_follow_the_formula() {
        let mut rng = crate::rng::SplitMix64::new(11);
        for cfg in [
            LaserIdConfig::HDL64,
            LaserIdConfig {
                rings: 16,
                fov_up_deg: 15.0,
                fov_down_deg: -15.0,
                ..LaserIdConfig::HDL64
            },
            LaserIdConfig {
                rings: 128,
                fov_up_deg: 22.5,
                fov_down_deg: -22.5,
                ..LaserIdConfig::HDL64
            },
        ] {
            let mut pts = [[0.0f32; 4]; 4096];
            for p in pts.iter_mut() {
                let (a, e) = (rng.uniform(-3.1, 3.1), rng.uniform(-0.7, 0.4));
                let r = rng.uniform(1.0, 80.0);
                *p = [
                    (r * libm::cos(e) * libm::cos(a)) as f32,
                    (r * libm::cos(e) * libm::sin(a)) as f32,
                    (r * libm::sin(e)) as f32,
                    0.5,
                ];
            }
            pts[0] = [0.0, 0.0, 3.0, 0.5];
            pts[1] = [0.0, 0.0, -3.0, 0.5];
            let mut ids = [0u16; 4096];
            assert_eq!(from_elevation(&pts, &cfg, &mut ids), cfg.rings);
            let (up, down) = (cfg.fov_up_deg.to_radians(), cfg.fov_down_deg.to_radians());
            let top = (cfg.rings - 1) as f32;
            let mut off = 0;
            for (p, &id) in pts.iter().zip(&ids) {
                let elev = libm::atan2f(p[2], libm::sqrtf(p[0] * p[0] + p[1] * p[1]));
                let x = (up - elev) / (up - down) * cfg.rings as f32;
                let want = libm::floorf(x).clamp(0.0, top) as u16;
                if id != want {
                    off += 1;
                    assert!(
                        id.abs_diff(want) == 1 && (x - libm::roundf(x)).abs() < 1e-3,
                        "{p:?}: {id} {want}"
                    );
                }
            }
            assert!(off <= 4, "{off} of 4096 points off");
            assert_eq!((ids[0], ids[1]), (0, cfg.rings as u16 - 1));
        }
    }

    /// `approx_sqrt` is within 4 ulp of `sqrtf` on normal values, 0 at 0, not finite at
    /// infinity and NaN.
    #[test]
    fn the_approximate_square_root_is_within_four_ulp() {
        let mut worst = 0.0f32;
        for bits in (f32::MIN_POSITIVE.to_bits()..f32::INFINITY.to_bits()).step_by(4099) {
            let a = f32::from_bits(bits);
            let (got, want) = (approx_sqrt(a), libm::sqrtf(a));
            let ulp = f32::from_bits(want.to_bits() + 1) - want;
            worst = worst.max((got - want).abs() / ulp);
        }
        assert!(worst <= 4.0, "{worst} ulp");
        assert_eq!(approx_sqrt(0.0), 0.0);
        assert!(!approx_sqrt(f32::INFINITY).is_finite());
        assert!(approx_sqrt(f32::NAN).is_nan());
        assert!(approx_sqrt(1e-40) < 1e-19);
    }

    /// The table's row is the binary search's, for keys all over (and beyond) the rows' span,
    /// at the edges themselves, and without a table (one ring, or a key at a pole).
    #[test]
    fn the_row_table_ends_where_the_binary_search_does() {
        let mut rng = crate::rng::SplitMix64::new(7);
        for (rings, up, down) in [
            (64, 3.0f64, -25.0f64),
            (16, 15.0, -15.0),
            (128, 22.5, -22.5),
            (2, 1.0, -1.0),
            (2, 17.0, 10.0),
            (3, 20.00001, 20.0),
            (16, 20.0002, 20.0),
            (9, 30.0001, 30.0),
            (256, 3.0, 2.99),
            // Narrow fields that still get a table: buckets of a few tens of ulp of `tan`.
            (16, 20.05, 20.0),
            (64, 45.1, 45.0),
            (8, -30.0, -30.2),
            // A field of 1.7e-18 deg (nonsense, but accepted): its keys are subnormal, where
            // `approx_sqrt` is not within a few ulp (a review's counterexample).
            (64, 1.7e-18, 0.0),
        ] {
            let step = (up - down).to_radians() / rings as f64;
            let keys: std::vec::Vec<f32> = (1..rings)
                .map(|r| angle_key(up.to_radians() - r as f64 * step))
                .collect();
            // Too narrow a span has no table: the binary search itself.
            let table = RowEdges::new(&keys);
            let narrow = (0.04..0.5).contains(&(up - down));
            if (rings >= 16 && up - down >= 10.0) || narrow {
                assert!(table.is_some(), "{rings} {up} {down}");
            }
            let row = |key: f32| match &table {
                Some(t) => t.row(key),
                None => keys.partition_point(|&k| k >= key),
            };
            let probe = |key: f32| {
                assert_eq!(
                    row(key),
                    keys.partition_point(|&k| k >= key),
                    "{key} with {rings} rings"
                );
            };
            for &k in &keys {
                for d in 0..4u32 {
                    probe(f32::from_bits(k.to_bits().wrapping_add(d)));
                    probe(f32::from_bits(k.to_bits().wrapping_sub(d)));
                }
            }
            for _ in 0..20_000 {
                probe(rng.uniform(-0.6, 0.4) as f32);
            }
            // Keys inside the rows' span, where the buckets decide.
            let (lo, hi) = (keys[keys.len() - 1] as f64, keys[0] as f64);
            for _ in 0..20_000 {
                probe(rng.uniform(lo, hi) as f32);
            }
            for bits in (1..0x0080_0000u32).step_by(4099) {
                probe(f32::from_bits(bits));
                probe(-f32::from_bits(bits));
            }
            for k in [
                0.0,
                -0.0,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::NAN,
                1e30,
                -1e30,
            ] {
                probe(k);
            }
        }
        assert!(RowEdges::new(&[]).is_none());
        assert!(RowEdges::new(&[f32::INFINITY, 0.0]).is_none());
    }

    #[test]
    fn bad_input_is_typed() {
        let mut ids = [0u16; 4];
        let cfg = LaserIdConfig::HDL64;
        assert_eq!(
            recover_laser_ids(&[], None, &cfg, &mut ids),
            Err(FrontendError::EmptyInput)
        );
        let nan = [[1.0, 0.0, 0.0, 0.1], [f32::NAN, 0.0, 0.0, 0.1]];
        assert_eq!(
            recover_laser_ids(&nan, None, &cfg, &mut ids),
            Err(FrontendError::NonFinite { index: 1 })
        );
        let pts = [[1.0, 0.0, 0.0, 0.1]; 5];
        assert_eq!(
            recover_laser_ids(&pts, None, &cfg, &mut ids),
            Err(FrontendError::BufferTooSmall { needed: 5, got: 4 })
        );
        assert_eq!(
            recover_laser_ids(&pts[..2], Some(&[0, 70]), &cfg, &mut ids),
            Err(FrontendError::RingOutOfRange { index: 1, ring: 70 })
        );
    }

    /// The front end's variant leaves the finiteness test to the projection: non-finite points
    /// give ids (no panic, within the rings), and any error it does return names the first
    /// non-finite point, as the checked one would; on finite points the two agree.
    #[test]
    fn the_deferred_finiteness_test_still_names_the_first_bad_point() {
        let cfg = LaserIdConfig::HDL64;
        let mut ids = [0u16; 12];
        let mut bad = three_rings();
        bad[4][2] = f32::NAN;
        bad[7][0] = f32::INFINITY;
        // The NaN point's elevation breaks the point-order check, so Auto falls back to bins.
        let got = recover_laser_ids_finite_later(&bad, None, &cfg, &mut ids).unwrap();
        assert_eq!(got.method, LaserIdMethod::ElevationBins);
        // A method that fails on them reports the first non-finite point, not its own error.
        let order = LaserIdConfig {
            method: LaserIdMethod::PointOrder,
            ..cfg
        };
        let want = recover_laser_ids(&bad, None, &order, &mut ids);
        assert_eq!(want, Err(FrontendError::NonFinite { index: 4 }));
        assert_eq!(
            recover_laser_ids_finite_later(&bad, Some(&[99; 12]), &cfg, &mut ids),
            Err(FrontendError::NonFinite { index: 4 })
        );
        let good = three_rings();
        let (mut a, mut b) = ([0u16; 12], [0u16; 12]);
        assert_eq!(
            recover_laser_ids_finite_later(&good, None, &cfg, &mut a),
            recover_laser_ids(&good, None, &cfg, &mut b)
        );
        assert_eq!(a, b);
    }
}
