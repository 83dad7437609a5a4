//! The camera edge field: how close each crop pixel is to a camera edge pixel.
//!
//! `d(x)` is the chamfer distance (weights 1 and sqrt 2, two raster passes) from pixel `x` to
//! the nearest pixel of `O_c`, and the field is `f(x) = max(0, 1 - d(x) / radius)`: 1 on an
//! edge, falling linearly to 0 at `radius` crop pixels. A truncated, linear basin: smooth
//! enough for a coarse search to land in it, sharp at the bottom.

use crate::frontend::{EdgePixel, FrontendError};

/// A field over a `width x height` crop, borrowed from caller storage.
#[derive(Debug)]
pub struct EdgeField<'a> {
    values: &'a [f32],
    width: usize,
    height: usize,
}

impl<'a> EdgeField<'a> {
    /// Builds the field of `edges` (crop coordinates) in `storage` (at least `width x height`
    /// floats) with truncation `radius` (crop pixels, > 0).
    pub fn build(
        storage: &'a mut [f32],
        width: usize,
        height: usize,
        edges: &[EdgePixel],
        radius: f32,
    ) -> Result<Self, FrontendError> {
        let n = width
            .checked_mul(height)
            .ok_or(FrontendError::InvalidConfig)?;
        if n == 0 || !(radius.is_finite() && radius > 0.0) {
            return Err(FrontendError::InvalidConfig);
        }
        if storage.len() < n {
            return Err(FrontendError::BufferTooSmall {
                needed: n,
                got: storage.len(),
            });
        }
        let values = &mut storage[..n];
        Self::fill(values, width, height, edges, radius);
        Ok(Self {
            values,
            width,
            height,
        })
    }

    /// The field that [`EdgeField::build`] left in `storage`, viewed again (`None` when
    /// `storage` is shorter than `width x height`).
    pub fn view(storage: &'a [f32], width: usize, height: usize) -> Option<Self> {
        let n = width.checked_mul(height)?;
        Some(Self {
            values: storage.get(..n)?,
            width,
            height,
        })
    }

    fn fill(values: &mut [f32], width: usize, height: usize, edges: &[EdgePixel], radius: f32) {
        values.fill(radius);
        for e in edges {
            let (u, v) = (usize::from(e.u), usize::from(e.v));
            if u < width && v < height {
                values[v * width + u] = 0.0;
            }
        }
        chamfer(values, width, height);
        for d in values.iter_mut() {
            *d = (1.0 - *d / radius).max(0.0);
        }
    }

    /// The field at crop pixel `(u, v)` (nearest pixel), 0 outside the crop.
    #[inline]
    pub fn at(&self, u: f64, v: f64) -> f32 {
        let (x, y) = (u + 0.5, v + 0.5);
        // NaN fails both; for x, y >= 0 truncation is the floor (no libm call per point).
        if !(x >= 0.0 && y >= 0.0) {
            return 0.0;
        }
        // Through `u32` (saturating, like `usize`, for the huge ones): a third of the
        // instructions of the `f64 -> usize` conversion on x86-64.
        let (x, y) = (x as u32 as usize, y as u32 as usize);
        if x >= self.width || y >= self.height {
            return 0.0;
        }
        self.values[y * self.width + x]
    }

    /// [`EdgeField::at`] for a pixel the caller has already found inside the crop
    /// (`-0.5 <= u < width - 0.5`, the same for `v`, which NaN fails: test it in that form): the
    /// same value with fewer tests (the column's, as `u + 0.5` may round up to the width, and
    /// the slice's own). Never out of bounds; a finite pixel outside reads 0, as `at`.
    #[inline]
    pub fn at_inside(&self, u: f64, v: f64) -> f32 {
        let (x, y) = ((u + 0.5) as u32 as usize, (v + 0.5) as u32 as usize);
        if x >= self.width {
            return 0.0;
        }
        self.values.get(y * self.width + x).copied().unwrap_or(0.0)
    }

    /// The field at the row-major cell `cell` (`v * width + u`), 0 past the crop.
    #[inline(always)]
    pub fn at_cell(&self, cell: usize) -> f32 {
        self.values.get(cell).copied().unwrap_or(0.0)
    }

    /// Mean and standard deviation of the field over the crop: the score a point scattered at
    /// random would get, and its spread (for the tilt search's standardised score).
    pub fn moments(&self) -> (f64, f64) {
        let n = self.values.len().max(1) as f64;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for &v in self.values {
            let v = f64::from(v);
            s += v;
            s2 += v * v;
        }
        let mean = s / n;
        (mean, libm::sqrt((s2 / n - mean * mean).max(0.0)))
    }

    /// Width and height, crop pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
}

/// Two-pass chamfer distance transform in place (forward: left, up-left, up, up-right;
/// backward: the mirror), weights 1 and sqrt 2.
fn chamfer(d: &mut [f32], w: usize, h: usize) {
    if w == 0 || h == 0 || d.len() < w * h {
        return;
    }
    let d = &mut d[..w * h];
    // Each pass: the terms from the row before (independent across the row, so the loop
    // vectorises), then the one from the pixel before in the row (a running minimum). The
    // minimum of the same candidates as the one-pixel-at-a-time form, in another order: the
    // same value (`min` of non-NaN floats is one of them).
    for y in 0..h {
        let (done, rest) = d.split_at_mut(y * w);
        let row = &mut rest[..w];
        if y > 0 {
            from_row(row, &done[(y - 1) * w..]);
        }
        for x in 1..w {
            row[x] = row[x].min(row[x - 1] + 1.0);
        }
    }
    for y in (0..h).rev() {
        let (head, done) = d.split_at_mut((y + 1) * w);
        let row = &mut head[y * w..];
        if let Some(down) = done.get(..w) {
            from_row(row, down);
        }
        for x in (0..w - 1).rev() {
            row[x] = row[x].min(row[x + 1] + 1.0);
        }
    }
}

/// `row[x] = min(row[x], other[x] + 1, other[x - 1] + sqrt 2, other[x + 1] + sqrt 2)`: the
/// chamfer terms from the row above (forward pass) or below (backward pass), which that row
/// holds already.
fn from_row(row: &mut [f32], other: &[f32]) {
    const DIAG: f32 = core::f32::consts::SQRT_2;
    let w = row.len().min(other.len());
    let (row, other) = (&mut row[..w], &other[..w]);
    for (r, &o) in row.iter_mut().zip(other) {
        *r = r.min(o + 1.0);
    }
    if w < 2 {
        return;
    }
    // Diagonals: from x - 1 (for x >= 1) and from x + 1 (for x + 1 < w).
    for (r, &o) in row[1..].iter_mut().zip(&other[..w - 1]) {
        *r = r.min(o + DIAG);
    }
    for (r, &o) in row[..w - 1].iter_mut().zip(&other[1..]) {
        *r = r.min(o + DIAG);
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    /// The chamfer transform one pixel at a time, as the passes are usually written.
    fn chamfer_by_pixel(d: &mut [f32], w: usize, h: usize) {
        const DIAG: f32 = core::f32::consts::SQRT_2;
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let mut m = d[i];
                if x > 0 {
                    m = m.min(d[i - 1] + 1.0);
                }
                if y > 0 {
                    m = m.min(d[i - w] + 1.0);
                    if x > 0 {
                        m = m.min(d[i - w - 1] + DIAG);
                    }
                    if x + 1 < w {
                        m = m.min(d[i - w + 1] + DIAG);
                    }
                }
                d[i] = m;
            }
        }
        for y in (0..h).rev() {
            for x in (0..w).rev() {
                let i = y * w + x;
                let mut m = d[i];
                if x + 1 < w {
                    m = m.min(d[i + 1] + 1.0);
                }
                if y + 1 < h {
                    m = m.min(d[i + w] + 1.0);
                    if x + 1 < w {
                        m = m.min(d[i + w + 1] + DIAG);
                    }
                    if x > 0 {
                        m = m.min(d[i + w - 1] + DIAG);
                    }
                }
                d[i] = m;
            }
        }
    }

    #[test]
    fn the_row_passes_are_the_pixel_passes_bit_for_bit() {
        let mut rng = crate::rng::SplitMix64::new(5);
        for (w, h) in [(1, 1), (1, 7), (9, 1), (2, 2), (37, 23), (64, 40)] {
            for density in [1u64, 5, 40] {
                let mut a = std::vec![8.0f32; w * h];
                for v in a.iter_mut() {
                    if rng.below(100) < density as usize {
                        *v = 0.0;
                    }
                }
                let mut b = a.clone();
                chamfer(&mut a, w, h);
                chamfer_by_pixel(&mut b, w, h);
                let (a, b): (std::vec::Vec<u32>, std::vec::Vec<u32>) = (
                    a.iter().map(|v| v.to_bits()).collect(),
                    b.iter().map(|v| v.to_bits()).collect(),
                );
                assert_eq!(a, b, "{w} x {h}, {density} %");
            }
        }
    }

    #[test]
    fn one_on_edges_falling_to_zero_at_the_radius() {
        let mut buf = [0.0f32; 20 * 10];
        let edges = [EdgePixel {
            u: 5,
            v: 5,
            response: 1.0,
        }];
        let f = EdgeField::build(&mut buf, 20, 10, &edges, 4.0).unwrap();
        assert_eq!(f.at(5.0, 5.0), 1.0);
        assert!((f.at(7.0, 5.0) - 0.5).abs() < 1e-6);
        assert!((f.at(6.0, 6.0) - (1.0 - core::f32::consts::SQRT_2 / 4.0)).abs() < 1e-6);
        assert_eq!(f.at(9.0, 5.0), 0.0);
        assert_eq!(f.at(15.0, 5.0), 0.0);
        assert_eq!(f.at(-3.0, 5.0), 0.0);
        assert_eq!(f.at(5.0, 10.0), 0.0);
    }

    /// Inside the crop (as the scorers test it) `at_inside` is `at`, up to the last pixel's
    /// rounding; a broken promise reads 0, never out of bounds.
    #[test]
    fn at_inside_is_at_inside_the_crop() {
        let mut buf = [0.0f32; 20 * 10];
        let edges = [
            EdgePixel {
                u: 19,
                v: 9,
                response: 1.0,
            },
            EdgePixel {
                u: 0,
                v: 0,
                response: 1.0,
            },
        ];
        let f = EdgeField::build(&mut buf, 20, 10, &edges, 6.0).unwrap();
        let below = |x: f64| x - x.abs().max(1.0) * f64::EPSILON;
        for u in [-0.5, 0.0, 3.3, 18.9, below(19.5), 19.4999999999] {
            for v in [-0.5, 0.2, 4.5, below(9.5), 9.49999] {
                assert_eq!(f.at_inside(u, v), f.at(u, v), "{u} {v}");
            }
        }
        assert_eq!(f.at_inside(19.5, 3.0), 0.0);
        assert_eq!(f.at_inside(3.0, 9.5), 0.0);
        assert_eq!(f.at_inside(1e30, 1e30), 0.0);
    }

    #[test]
    fn refuses_bad_sizes() {
        let mut buf = [0.0f32; 8];
        assert!(EdgeField::build(&mut buf, 3, 3, &[], 4.0).is_err());
        assert!(EdgeField::build(&mut buf, 2, 2, &[], 0.0).is_err());
        assert!(EdgeField::build(&mut buf, 0, 2, &[], 1.0).is_err());
        assert!(EdgeField::build(&mut buf, usize::MAX, 2, &[], 1.0).is_err());
    }
}
