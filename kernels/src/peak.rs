//! The core's fused multiply-add peak, measured.

use std::time::Instant;

/// Single-precision GFLOP/s of one core (2 per fused multiply-add), measured by a loop of
/// independent FMA chains in the widest vectors this CPU runs (AVX-512 when present, else
/// AVX2 + FMA; `None` on a CPU with neither). Takes about `ms` milliseconds; best of three
/// runs.
pub fn fma_peak_gflops(ms: u64) -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F.
            return Some(best_of(ms, |iters| unsafe { x86::chains_avx512(iters) }));
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA.
            return Some(best_of(ms, |iters| unsafe { x86::chains_avx2(iters) }));
        }
    }
    let _ = ms;
    None
}

/// GFLOP/s of `run(iters)` (which returns the flops it did), best of three after a warm-up.
fn best_of(ms: u64, run: impl Fn(u64) -> f64) -> f64 {
    let mut iters = 1u64 << 16;
    let _ = run(iters);
    loop {
        let t = Instant::now();
        std::hint::black_box(run(iters));
        if t.elapsed().as_millis() as u64 * 3 >= ms || iters > 1 << 34 {
            break;
        }
        iters *= 2;
    }
    (0..3)
        .map(|_| {
            let t = Instant::now();
            let flops = run(iters);
            flops / t.elapsed().as_secs_f64() / 1e9
        })
        .fold(0.0, f64::max)
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use core::arch::x86_64::*;

    /// `iters` steps of 16 independent 16-lane FMA chains; returns the flops done.
    #[target_feature(enable = "avx512f")]
    pub(super) fn chains_avx512(iters: u64) -> f64 {
        let x = _mm512_set1_ps(0.999_999);
        let y = _mm512_set1_ps(1e-7);
        let mut acc = [_mm512_set1_ps(1.0); 16];
        for _ in 0..iters {
            for a in acc.iter_mut() {
                *a = _mm512_fmadd_ps(*a, x, y);
            }
        }
        let mut s = _mm512_setzero_ps();
        for a in acc {
            s = _mm512_add_ps(s, a);
        }
        std::hint::black_box(_mm512_reduce_add_ps(s));
        iters as f64 * 16.0 * 16.0 * 2.0
    }

    /// The same in 8-lane AVX2 with 12 chains.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn chains_avx2(iters: u64) -> f64 {
        let x = _mm256_set1_ps(0.999_999);
        let y = _mm256_set1_ps(1e-7);
        let mut acc = [_mm256_set1_ps(1.0); 12];
        for _ in 0..iters {
            for a in acc.iter_mut() {
                *a = _mm256_fmadd_ps(*a, x, y);
            }
        }
        let mut s = _mm256_setzero_ps();
        for a in acc {
            s = _mm256_add_ps(s, a);
        }
        let mut lanes = [0.0f32; 8];
        // SAFETY: `lanes` holds 8 floats.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), s) };
        std::hint::black_box(lanes);
        iters as f64 * 12.0 * 8.0 * 2.0
    }
}
