//! A small seeded PRNG for RANSAC and the perturbation protocol: SplitMix64 (Steele, Lea and
//! Flood 2014). Deterministic across platforms; not cryptographic.

/// SplitMix64 generator. The same seed gives the same stream on every platform.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub const fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform `f64` in `[0, 1)` with 53 random bits.
    #[inline]
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform `f64` in `[lo, hi)`.
    #[inline]
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// A uniform `f32` in `[-1, 1)` from the top 24 bits (test and benchmark inputs).
    #[inline]
    pub fn symmetric_f32(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    /// A uniform integer in `[0, n)` (Lemire's multiply-shift; `n = 0` gives 0).
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Fills `out` with distinct indices in `[0, n)` (rejection of repeats; `out.len()` is a
    /// minimal sample, so this is cheap). Returns `false` if `n < out.len()`.
    pub fn distinct_indices(&mut self, n: usize, out: &mut [usize]) -> bool {
        if n < out.len() {
            return false;
        }
        let mut filled = 0;
        while filled < out.len() {
            let candidate = self.below(n);
            if !out[..filled].contains(&candidate) {
                out[filled] = candidate;
                filled += 1;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_values() {
        // Reference stream of SplitMix64 seeded with 1234567 (from the published C code).
        let mut r = SplitMix64::new(1234567);
        assert_eq!(r.next_u64(), 6457827717110365317);
        assert_eq!(r.next_u64(), 3203168211198807973);
    }

    #[test]
    fn distinct_and_in_range() {
        let mut r = SplitMix64::new(7);
        let mut idx = [0usize; 5];
        for _ in 0..1000 {
            assert!(r.distinct_indices(6, &mut idx));
            for (i, a) in idx.iter().enumerate() {
                assert!(*a < 6);
                assert!(!idx[..i].contains(a));
            }
        }
        assert!(!r.distinct_indices(4, &mut idx));
        for _ in 0..1000 {
            let x = r.next_f64();
            assert!((0.0..1.0).contains(&x));
        }
    }
}
