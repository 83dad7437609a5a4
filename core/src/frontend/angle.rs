//! Fast `atan2` for the per-point azimuths of laser-id recovery and projection.
//!
//! `libm::atan2f` costs about as much as the whole rest of a point's projection; this minimax
//! polynomial (degree 11, odd) on `[-1, 1]` plus octant folding is accurate to about 1e-5 rad,
//! far below the 6.1e-3 rad of one map column at W = 1024 and the 5e-3 rad ring-jump threshold.

use core::f32::consts::{FRAC_PI_2, PI};

/// `atan2(y, x)` in radians, in `[-pi, pi]`, with absolute error below 2e-5 rad.
/// Returns 0 for `(0, 0)`, like `atan2f`. Branch-free (selects only), so loops over many
/// points vectorise.
#[inline]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    let ax = libm::fabsf(x);
    let ay = libm::fabsf(y);
    let swap = ay > ax;
    let num = if swap { ax } else { ay };
    let den = if swap { ay } else { ax };
    // den == 0 only at (0, 0): 0 / MIN_POSITIVE = 0.
    let t = num / den.max(f32::MIN_POSITIVE);
    let t2 = t * t;
    let p = -0.011_721_2_f32;
    let p = p * t2 + 0.052_653_32;
    let p = p * t2 - 0.116_432_87;
    let p = p * t2 + 0.193_543_46;
    let p = p * t2 - 0.332_623_47;
    let p = p * t2 + 0.999_977_26;
    let r = p * t;
    let r = if swap { FRAC_PI_2 - r } else { r };
    let r = if x < 0.0 { PI - r } else { r };
    if y < 0.0 {
        -r
    } else {
        r
    }
}

/// [`fast_atan2`] of a block of points at once: `out[k] = atan2(sy * p[k][1], sx * p[k][0])`
/// for `k < min(points.len(), out.len())`. A separate loop so that it vectorises.
#[inline]
pub fn atan2_block(points: &[[f32; 4]], sy: f32, sx: f32, out: &mut [f32]) {
    for (o, p) in out.iter_mut().zip(points) {
        *o = fast_atan2(sy * p[1], sx * p[0]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_libm_within_2e5_rad() {
        let mut worst = 0.0f32;
        for i in 0..3600 {
            let a = (i as f32) * 0.1f32.to_radians() - PI;
            for r in [0.01f32, 1.0, 80.0] {
                let (y, x) = (r * libm::sinf(a), r * libm::cosf(a));
                let e = libm::fabsf(fast_atan2(y, x) - libm::atan2f(y, x));
                let e = if e > PI { 2.0 * PI - e } else { e };
                worst = worst.max(e);
            }
        }
        assert!(worst < 2e-5, "worst error {worst}");
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
        assert_eq!(fast_atan2(0.0, -1.0), PI);
    }
}
