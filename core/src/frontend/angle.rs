//! Fast `atan2` for the per-point azimuths of laser-id recovery and projection.
//!
//! `libm::atan2f` costs about as much as the whole rest of a point's projection; this minimax
//! polynomial (degree 11, odd) on `[-1, 1]` plus octant folding is accurate to about 1e-5 rad,
//! far below the 6.1e-3 rad of one map column at W = 1024 and the 5e-3 rad ring-jump threshold.

use core::f32::consts::{FRAC_PI_2, PI};

/// `atan2(y, x)` in radians, in `[-pi, pi]`, with absolute error below 2e-5 rad.
/// Returns 0 for `(0, 0)`, like `atan2f`.
#[inline]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    let ax = libm::fabsf(x);
    let ay = libm::fabsf(y);
    let (num, den) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if den == 0.0 {
        return if x < 0.0 { PI } else { 0.0 };
    }
    let t = num / den;
    let t2 = t * t;
    let p = -0.011_721_2_f32;
    let p = p * t2 + 0.052_653_32;
    let p = p * t2 - 0.116_432_87;
    let p = p * t2 + 0.193_543_46;
    let p = p * t2 - 0.332_623_47;
    let p = p * t2 + 0.999_977_26;
    let mut r = p * t;
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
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
