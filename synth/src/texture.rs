//! Stateless, seeded noise: a hash of integer coordinates, value noise and fractal sums of it.
//! Everything the renderer draws at random per ray or per pixel goes through [`hash`], so rows
//! can be rendered in any order (in parallel) and still give byte-identical frames.

/// A 64-bit mix of `a` and `b` (SplitMix64's finaliser over their combination).
#[inline]
pub fn hash(a: u64, b: u64) -> u64 {
    let mut z = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b.wrapping_mul(0xD1B5_4A32_D192_ED03))
        .wrapping_add(0x632B_E59B_D9B4_E019);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform number in `[0, 1)` from a hash value.
#[inline]
pub fn unit(h: u64) -> f32 {
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

/// A standard normal number from a hash value (sum of four uniforms, scaled; enough for noise).
#[inline]
pub fn gauss(h: u64) -> f32 {
    let s = unit(h) + unit(h.rotate_left(16)) + unit(h.rotate_left(32)) + unit(h.rotate_left(48));
    (s - 2.0) * 1.732
}

#[inline]
fn lattice(seed: u64, i: i32, j: i32) -> f32 {
    unit(hash(seed, ((i as u32 as u64) << 32) | j as u32 as u64))
}

/// Smooth value noise in `[0, 1)` at `(x, y)` (lattice spacing 1).
#[inline]
pub fn value2(seed: u64, x: f32, y: f32) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (i, j) = (fx as i32, fy as i32);
    let (u, v) = (x - fx, y - fy);
    let (u, v) = (u * u * (3.0 - 2.0 * u), v * v * (3.0 - 2.0 * v));
    let a = lattice(seed, i, j);
    let b = lattice(seed, i + 1, j);
    let c = lattice(seed, i, j + 1);
    let d = lattice(seed, i + 1, j + 1);
    a + (b - a) * u + (c - a) * v + (a - b - c + d) * u * v
}

/// Fractal sum of `octaves` value-noise layers starting at `scale` metres, in `[0, 1)`.
pub fn fbm(seed: u64, x: f32, y: f32, scale: f32, octaves: u32) -> f32 {
    let (mut s, mut amp, mut f, mut norm) = (0.0, 1.0, 1.0 / scale, 0.0);
    for o in 0..octaves {
        s += amp * value2(seed.wrapping_add(o as u64), x * f, y * f);
        norm += amp;
        amp *= 0.5;
        f *= 2.03;
    }
    s / norm
}

/// Per-cell random value of an integer lattice of `size` (e.g. paving slabs, bricks).
#[inline]
pub fn cell(seed: u64, x: f32, y: f32, size: [f32; 2]) -> f32 {
    lattice(
        seed,
        (x / size[0]).floor() as i32,
        (y / size[1]).floor() as i32,
    )
}

/// Distance (in units of `x`) to the nearest multiple of `period`.
#[inline]
pub fn to_grid_line(x: f32, period: f32) -> f32 {
    let r = x.rem_euclid(period);
    r.min(period - r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_deterministic_and_varies() {
        let mut lo: f32 = 1.0;
        let mut hi: f32 = 0.0;
        for k in 0..1000 {
            let v = fbm(3, k as f32 * 0.37, k as f32 * 0.11, 2.0, 4);
            assert!((0.0..1.0).contains(&v));
            assert_eq!(v, fbm(3, k as f32 * 0.37, k as f32 * 0.11, 2.0, 4));
            lo = lo.min(v);
            hi = hi.max(v);
        }
        assert!(hi - lo > 0.3, "{lo} {hi}");
        let g: f32 = (0..10000).map(|k| gauss(hash(1, k))).sum::<f32>() / 10000.0;
        assert!(g.abs() < 0.05);
    }
}
