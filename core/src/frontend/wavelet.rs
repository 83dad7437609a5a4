//! Wavelet filter of the reflectance map (paper section 3.2.1 and appendix A.2).
//!
//! A multi-level 2D **Haar** transform with orthonormal scaling (PyWavelets' `haar`), on each
//! 2x2 block `[a b; c d]`:
//! `LL = (a+b+c+d)/2`, `HL = (a-b+c-d)/2`, `LH = (a+b-c-d)/2`, `HH = (a-b-c+d)/2`.
//! At level 1 a step of height `h` between neighbours gives a detail coefficient of `h`, so the
//! paper's threshold 50 reads on the map's 0..255 scale. Haar because its 2x2 support keeps the
//! sharp vertical edges the Sobel stage looks for, needs no border extension on a 64-row map, and
//! makes each level one pass over the pixels.
//!
//! **Thresholding.** The paper says it two ways: section 3.2.1 "thresholding to remove
//! high-frequency components below a predetermined threshold" (hard thresholding: a detail
//! coefficient with `|c| < T` becomes 0, larger ones are kept as they are), and the appendix
//! "high-frequency coefficients exceeding this threshold were smoothed" (read as soft
//! thresholding, shrinking every coefficient by `T`). We use **hard** thresholding: the speckle
//! of single-point reflectance differences (small coefficients) goes, while real edges keep
//! their full contrast. Soft thresholding would lower every edge by 50 before a Sobel threshold
//! of 50, removing most true reflectance edges along with the noise. After the inverse transform
//! values are clamped to 0..255.
//!
//! In place on the map with one caller scratch of `H x W` values; `H` and `W` must be divisible
//! by `2^levels`.

use super::error::FrontendError;
use super::image::ReflectanceMap;

/// Settings of the wavelet filter.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WaveletConfig {
    /// Decomposition levels, 1..=8.
    pub levels: u8,
    /// Hard threshold on detail coefficients, 0..255 scale (the paper's 50).
    pub threshold: f32,
}

impl WaveletConfig {
    /// The paper's threshold 50 with one Haar level (the paper gives no level count). Two levels
    /// turn the 64-row map into visible 4 x 4 blocks and remove real edges with the speckle
    /// (`eepnet inspect --levels 2` shows it); one level removes the speckle and keeps structure.
    pub const PAPER: Self = Self {
        levels: 1,
        threshold: 50.0,
    };
}

impl Default for WaveletConfig {
    fn default() -> Self {
        Self::PAPER
    }
}

/// What the filter did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WaveletStats {
    /// Detail coefficients set to zero.
    pub zeroed: usize,
    /// Detail coefficients kept.
    pub kept: usize,
}

/// Denoises `map` in place: `levels` forward Haar steps, hard thresholding of every detail
/// coefficient, inverse steps, clamp to 0..255. `scratch` needs `H x W` values.
pub fn wavelet_denoise(
    map: &mut ReflectanceMap<'_>,
    cfg: &WaveletConfig,
    scratch: &mut [f32],
) -> Result<WaveletStats, FrontendError> {
    let (h, w) = (map.height(), map.width());
    let ok = (1..=8).contains(&cfg.levels) && cfg.threshold.is_finite() && cfg.threshold >= 0.0;
    let block = 1usize << cfg.levels;
    if !ok || h % block != 0 || w % block != 0 {
        return Err(FrontendError::InvalidConfig);
    }
    if scratch.len() < h * w {
        return Err(FrontendError::BufferTooSmall {
            needed: h * w,
            got: scratch.len(),
        });
    }
    let px = map.pixels_mut();
    let s = &mut scratch[..h * w];
    let mut stats = WaveletStats { zeroed: 0, kept: 0 };
    for level in 0..cfg.levels {
        forward(px, s, w, h >> level, w >> level, cfg.threshold, &mut stats);
    }
    for level in (0..cfg.levels).rev() {
        inverse(px, s, w, h >> level, w >> level);
    }
    px.iter_mut().for_each(|v| *v = v.clamp(0.0, 255.0));
    Ok(stats)
}

#[inline]
fn hard(c: f32, t: f32, stats: &mut WaveletStats) -> f32 {
    if libm::fabsf(c) < t {
        stats.zeroed += 1;
        0.0
    } else {
        stats.kept += 1;
        c
    }
}

/// One forward step on the top-left `h x w` region of a buffer with row stride `stride`:
/// LL to the top-left quadrant, HL top-right, LH bottom-left, HH bottom-right (thresholded).
fn forward(
    px: &mut [f32],
    s: &mut [f32],
    stride: usize,
    h: usize,
    w: usize,
    t: f32,
    st: &mut WaveletStats,
) {
    let (hh_, hw) = (h / 2, w / 2);
    for y in 0..hh_ {
        let top = &px[2 * y * stride..][..w];
        let bot = &px[(2 * y + 1) * stride..][..w];
        let (upper, lower) = s.split_at_mut((y + hh_) * stride);
        let (ll, hl) = upper[y * stride..][..w].split_at_mut(hw);
        let (lh, hh) = lower[..w].split_at_mut(hw);
        let rows = top.chunks_exact(2).zip(bot.chunks_exact(2));
        for (x, (ab, cd)) in rows.enumerate() {
            let (a, b, c, d) = (ab[0], ab[1], cd[0], cd[1]);
            ll[x] = (a + b + c + d) * 0.5;
            hl[x] = hard((a - b + c - d) * 0.5, t, st);
            lh[x] = hard((a + b - c - d) * 0.5, t, st);
            hh[x] = hard((a - b - c + d) * 0.5, t, st);
        }
    }
    copy_region(s, px, stride, h, w);
}

/// The inverse of [`forward`] on the top-left `h x w` region.
fn inverse(px: &mut [f32], s: &mut [f32], stride: usize, h: usize, w: usize) {
    let (hh_, hw) = (h / 2, w / 2);
    for y in 0..hh_ {
        let (ll, hl) = px[y * stride..][..w].split_at(hw);
        let (lh, hh) = px[(y + hh_) * stride..][..w].split_at(hw);
        let (upper, lower) = s.split_at_mut((2 * y + 1) * stride);
        let top = &mut upper[2 * y * stride..][..w];
        let bot = &mut lower[..w];
        let out = top.chunks_exact_mut(2).zip(bot.chunks_exact_mut(2));
        for (x, (ab, cd)) in out.enumerate() {
            let (l, a, b, d) = (ll[x], hl[x], lh[x], hh[x]);
            ab[0] = (l + a + b + d) * 0.5;
            ab[1] = (l - a + b - d) * 0.5;
            cd[0] = (l + a - b - d) * 0.5;
            cd[1] = (l - a - b + d) * 0.5;
        }
    }
    copy_region(s, px, stride, h, w);
}

fn copy_region(from: &[f32], to: &mut [f32], stride: usize, h: usize, w: usize) {
    for y in 0..h {
        to[y * stride..][..w].copy_from_slice(&from[y * stride..][..w]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(px: &mut [f32], h: usize, w: usize, cfg: WaveletConfig) -> WaveletStats {
        let mut scratch = [0.0f32; 64];
        let mut map = ReflectanceMap::new(px, h, w).unwrap();
        wavelet_denoise(&mut map, &cfg, &mut scratch).unwrap()
    }

    #[test]
    fn zero_threshold_is_the_identity() {
        let mut px = [0.0f32; 32];
        px.iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = ((i * 37) % 251) as f32);
        let orig = px;
        let cfg = WaveletConfig {
            levels: 2,
            threshold: 0.0,
        };
        run(&mut px, 4, 8, cfg);
        for (a, b) in px.iter().zip(&orig) {
            assert!((a - b).abs() < 1e-3);
        }
    }

    #[test]
    fn one_block_by_hand() {
        // [100 110; 100 110]: HL = (100-110+100-110)/2 = -10, below 50: zeroed -> all 105.
        let mut px = [100.0, 110.0, 100.0, 110.0];
        let st = run(
            &mut px,
            2,
            2,
            WaveletConfig {
                levels: 1,
                threshold: 50.0,
            },
        );
        assert_eq!(px, [105.0; 4]);
        assert_eq!(st, WaveletStats { zeroed: 3, kept: 0 });
        // [0 200; 0 200]: HL = -200, kept: the edge survives untouched.
        let mut px = [0.0, 200.0, 0.0, 200.0];
        let st = run(
            &mut px,
            2,
            2,
            WaveletConfig {
                levels: 1,
                threshold: 50.0,
            },
        );
        assert_eq!(px, [0.0, 200.0, 0.0, 200.0]);
        assert_eq!(st, WaveletStats { zeroed: 2, kept: 1 });
    }

    #[test]
    fn bad_sizes_are_typed() {
        let mut px = [0.0f32; 12];
        let mut map = ReflectanceMap::new(&mut px, 2, 6).unwrap();
        let mut scratch = [0.0f32; 12];
        let cfg = WaveletConfig {
            levels: 2,
            threshold: 50.0,
        };
        let e = wavelet_denoise(&mut map, &cfg, &mut scratch);
        assert_eq!(e, Err(FrontendError::InvalidConfig));
        let cfg1 = WaveletConfig {
            levels: 1,
            threshold: 50.0,
        };
        let e = wavelet_denoise(&mut map, &cfg1, &mut scratch[..4]);
        assert_eq!(e, Err(FrontendError::BufferTooSmall { needed: 12, got: 4 }));
    }
}
