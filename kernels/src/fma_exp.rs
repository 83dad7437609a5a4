//! The passes' exponential with fused multiply-adds.

use eepnet_core::matching::ExpApprox;

/// [`eepnet_core::matching::exp_approx`]'s Cephes polynomial, each multiply-add fused
/// (`f32::mul_add`): 9 fused operations where the portable one issues 9 multiplies and 9 adds.
/// Only fast where the caller is compiled with FMA enabled (the AVX-512 kernel's `assign`);
/// elsewhere `mul_add` is a library call. Results differ from the portable one's by rounding
/// (the test bounds both against `f64::exp`).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct FmaExp;

impl ExpApprox for FmaExp {
    #[inline(always)]
    fn exp(x: f32) -> f32 {
        const LOG2E: f32 = core::f32::consts::LOG2_E;
        const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23
        const C1: f32 = 0.693_359_4;
        const C2: f32 = -2.121_944_4e-4;
        let x = x.clamp(-87.0, 88.0);
        let t = x.mul_add(LOG2E, MAGIC);
        let n = t - MAGIC;
        let r = n.mul_add(-C2, n.mul_add(-C1, x));
        let r2 = r * r;
        let p = 1.987_569_2e-4f32
            .mul_add(r, 1.398_2e-3)
            .mul_add(r, 8.333_452e-3)
            .mul_add(r, 4.166_579_6e-2)
            .mul_add(r, 1.666_666_5e-1)
            .mul_add(r, 0.5);
        let y = p.mul_add(r2, r) + 1.0;
        let scale = f32::from_bits(t.to_bits().wrapping_add(127) << 23);
        y * scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_four_ulp_of_exp_over_the_range_and_clamped_outside() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x <= 88.0 {
            let want = f64::from(x).exp();
            let got = f64::from(FmaExp::exp(x));
            worst = worst.max(((got - want) / want).abs());
            x += 0.000_37;
        }
        assert!(worst < 4e-7, "relative error {worst}");
        assert_eq!(FmaExp::exp(0.0), 1.0);
        let tiny = FmaExp::exp(-1.0e30);
        assert!(tiny > 0.0 && tiny < 2e-38, "{tiny}");
        assert!(FmaExp::exp(1.0e30).is_finite());
    }
}
