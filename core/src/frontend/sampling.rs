//! Descriptor sampling at the edge pixels (paper section 3.2.2): bilinear interpolation of the
//! dense `C x H/4 x W/4` descriptor map at each edge pixel, then L2 normalisation, giving
//! `d_r` (`N_r x C`) or `d_c` (`N_c x C`).
//!
//! **Geometry at the true stride.** Feature cell `j` covers input pixels `[s j, s j + s)` with
//! its centre at `s j + (s - 1) / 2`, so input pixel `u` reads the feature map at
//! `x = (u + 0.5) / s - 0.5` (and likewise `y` from `v`), clamped to the map. The authors passed
//! `s = 8` for a stride-4 map to SuperGlue's helper, so their samples sat about 2x off in
//! position (NOTES.md); here `s` is the map's real stride (4).

use super::edges::EdgePixel;
use super::error::FrontendError;

/// How a dense map's values are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum DescriptorLayout {
    /// `C x Hf x Wf`, as an ONNX `NCHW` output with N = 1: one plane per channel.
    ChannelMajor,
    /// `Hf x Wf x C`: each cell's `C` values side by side. Sampling reads four contiguous rows
    /// a pixel (vectorised); channel-major reads `4 C` values spread over `C` planes, which
    /// lie a multiple of 4 KiB apart at the shipped shapes.
    PixelMajor,
}

/// A dense descriptor map (`C` channels over `Hf x Wf` cells, [`DescriptorLayout`]), at `stride`
/// input pixels per feature cell.
#[derive(Debug, Clone, Copy)]
pub struct DenseDescriptors<'a> {
    data: &'a [f32],
    channels: usize,
    height: usize,
    width: usize,
    stride: usize,
    layout: DescriptorLayout,
}

impl<'a> DenseDescriptors<'a> {
    /// Wraps the first `channels * height * width` values of `data`, pixel-major
    /// ([`DescriptorLayout::PixelMajor`]).
    pub fn pixel_major(
        data: &'a [f32],
        channels: usize,
        height: usize,
        width: usize,
        stride: usize,
    ) -> Result<Self, FrontendError> {
        Self::new(data, channels, height, width, stride).map(|m| Self {
            layout: DescriptorLayout::PixelMajor,
            ..m
        })
    }

    /// Wraps the first `channels * height * width` values of `data`, channel-major
    /// ([`DescriptorLayout::ChannelMajor`]).
    pub fn new(
        data: &'a [f32],
        channels: usize,
        height: usize,
        width: usize,
        stride: usize,
    ) -> Result<Self, FrontendError> {
        let n = channels
            .checked_mul(height)
            .and_then(|n| n.checked_mul(width))
            .ok_or(FrontendError::InvalidConfig)?;
        if n == 0 || stride == 0 {
            return Err(FrontendError::InvalidConfig);
        }
        if data.len() < n {
            return Err(FrontendError::BufferTooSmall {
                needed: n,
                got: data.len(),
            });
        }
        Ok(Self {
            data: &data[..n],
            channels,
            height,
            width,
            stride,
            layout: DescriptorLayout::ChannelMajor,
        })
    }

    /// The map's layout.
    pub fn layout(&self) -> DescriptorLayout {
        self.layout
    }

    /// Descriptor length `C`.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Feature-map position `(x, y)` of input pixel `(u, v)`: `(u + 0.5) / s - 0.5`, clamped.
    pub fn position(&self, u: f32, v: f32) -> [f32; 2] {
        let s = self.stride as f32;
        let x = ((u + 0.5) / s - 0.5).clamp(0.0, (self.width - 1) as f32);
        let y = ((v + 0.5) / s - 0.5).clamp(0.0, (self.height - 1) as f32);
        [x, y]
    }

    /// Writes the bilinear, L2-normalised descriptor at input pixel `(u, v)` into `out[..C]`
    /// (left at zero when the interpolated vector is zero).
    fn sample_into(&self, u: f32, v: f32, out: &mut [f32]) {
        let [x, y] = self.position(u, v);
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let w = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ];
        let at = [
            y0 * self.width + x0,
            y0 * self.width + x1,
            y1 * self.width + x0,
            y1 * self.width + x1,
        ];
        match self.layout {
            DescriptorLayout::ChannelMajor => {
                let plane = self.height * self.width;
                // The four taps lie in the plane (their coordinates are clamped to the map);
                // with that said once, and the planes taken whole, the loop has no bounds
                // tests (they were about half of its instructions).
                if at.iter().any(|&i| i >= plane) {
                    out.fill(0.0);
                    return;
                }
                let planes = self.data.chunks_exact(plane);
                for (o, ch) in out.iter_mut().zip(planes) {
                    let ch = &ch[..plane];
                    // The pixel-major arm's expression: the same products in the same order.
                    *o = w[0] * ch[at[0]] + w[1] * ch[at[1]] + w[2] * ch[at[2]] + w[3] * ch[at[3]];
                }
            }
            DescriptorLayout::PixelMajor => {
                // The same products, summed in the same order, as the channel-major arm.
                let c = self.channels;
                let [r0, r1, r2, r3] = at.map(|i| &self.data[i * c..][..c]);
                let rows = r0.iter().zip(r1).zip(r2).zip(r3);
                for (o, (((a, b), d), e)) in out.iter_mut().zip(rows) {
                    *o = w[0] * a + w[1] * b + w[2] * d + w[3] * e;
                }
            }
        }
        let norm2 = sum_of_squares(out);
        if norm2 > 0.0 {
            let inv = 1.0 / libm::sqrtf(norm2);
            out.iter_mut().for_each(|o| *o *= inv);
        }
    }
}

/// `sum v_k^2` in eight running sums (`k mod 8`, over the whole chunks in order), added in
/// order, then the remainder: vectorised (one multiply and add per eight values), where a
/// sum in channel order is a chain of `C` scalar adds. Both layouts' descriptors go through it,
/// so they stay equal bit for bit.
fn sum_of_squares(v: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = v.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &x) in acc.iter_mut().zip(c) {
            *a += x * x;
        }
    }
    let mut s = 0.0;
    for a in acc {
        s += a;
    }
    for &x in rest {
        s += x * x;
    }
    s
}

/// Samples one L2-normalised descriptor per edge pixel into `out` (row-major `N x C`).
/// Every pixel must lie inside the input image the map was computed from
/// (`u < Wf * stride`, `v < Hf * stride`). Returns `N`.
pub fn sample_descriptors(
    map: &DenseDescriptors<'_>,
    pixels: &[EdgePixel],
    out: &mut [f32],
) -> Result<usize, FrontendError> {
    let c = map.channels;
    let needed = pixels.len() * c;
    if out.len() < needed {
        return Err(FrontendError::BufferTooSmall {
            needed,
            got: out.len(),
        });
    }
    let (wi, hi) = (map.width * map.stride, map.height * map.stride);
    if let Some(index) = pixels
        .iter()
        .position(|p| usize::from(p.u) >= wi || usize::from(p.v) >= hi)
    {
        return Err(FrontendError::PixelOutOfBounds { index });
    }
    for (p, o) in pixels.iter().zip(out.chunks_exact_mut(c)) {
        map.sample_into(f32::from(p.u), f32::from(p.v), o);
    }
    Ok(pixels.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn px(u: u16, v: u16) -> EdgePixel {
        EdgePixel {
            u,
            v,
            response: 0.0,
        }
    }

    #[test]
    fn true_stride_geometry_by_hand() {
        // 2 channels, 1 x 3 map at stride 4: channel 0 = [0, 4, 8] (= 4 x), channel 1 = 1.
        let data = [0.0, 4.0, 8.0, 1.0, 1.0, 1.0];
        let m = DenseDescriptors::new(&data, 2, 1, 3, 4).unwrap();
        // Pixel 1.5 is the centre of cell 0; pixel 5.5 of cell 1; pixel 7 is x = 1.375.
        assert_eq!(m.position(1.5, 1.5), [0.0, 0.0]);
        assert_eq!(m.position(5.5, 0.0), [1.0, 0.0]);
        let mut out = [0.0f32; 6];
        sample_descriptors(&m, &[px(7, 0), px(0, 0), px(11, 3)], &mut out).unwrap();
        // u = 7: x = 1.375 -> channel 0 = 5.5, channel 1 = 1, then normalised.
        let n = libm::sqrtf(5.5 * 5.5 + 1.0);
        assert!((out[0] - 5.5 / n).abs() < 1e-6 && (out[1] - 1.0 / n).abs() < 1e-6);
        // u = 0 clamps to x = 0: [0, 1]; u = 11 clamps to x = 2: [8, 1] normalised.
        assert_eq!(&out[2..4], &[0.0, 1.0]);
        let n = libm::sqrtf(65.0);
        assert!((out[4] - 8.0 / n).abs() < 1e-6);
        let e = sample_descriptors(&m, &[px(12, 0)], &mut out);
        assert_eq!(e, Err(FrontendError::PixelOutOfBounds { index: 0 }));
        let e = sample_descriptors(&m, &[px(0, 0); 4], &mut out);
        assert_eq!(e, Err(FrontendError::BufferTooSmall { needed: 8, got: 6 }));
    }

    /// The lane-wise sum of squares is the sum, to rounding, on lengths with and without a
    /// remainder.
    #[test]
    fn the_sum_of_squares_is_the_sum() {
        let mut rng = crate::rng::SplitMix64::new(2);
        for n in [0usize, 1, 7, 8, 9, 64, 67] {
            let v: [f32; 67] = core::array::from_fn(|_| rng.uniform(-2.0, 2.0) as f32);
            let want: f64 = v[..n].iter().map(|&x| f64::from(x) * f64::from(x)).sum();
            let got = f64::from(sum_of_squares(&v[..n]));
            assert!(
                (got - want).abs() <= 1e-6 * want.max(1.0),
                "{n}: {got} {want}"
            );
        }
    }

    #[test]
    fn both_layouts_sample_the_same_bits() {
        // 16 channels over 5 x 7 cells at stride 4, values from a fixed LCG; the pixel-major
        // copy is the same map transposed.
        const C: usize = 16;
        const H: usize = 5;
        const W: usize = 7;
        let mut state = 12345u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        let cm: [f32; C * H * W] = core::array::from_fn(|_| next());
        let mut pm = [0.0f32; C * H * W];
        for c in 0..C {
            for p in 0..H * W {
                pm[p * C + c] = cm[c * H * W + p];
            }
        }
        let a = DenseDescriptors::new(&cm, C, H, W, 4).unwrap();
        let b = DenseDescriptors::pixel_major(&pm, C, H, W, 4).unwrap();
        assert_eq!(b.layout(), DescriptorLayout::PixelMajor);
        let pixels: [EdgePixel; 40] =
            core::array::from_fn(|k| px((k * 5 % 28) as u16, (k * 3 % 20) as u16));
        let (mut da, mut db) = ([0.0f32; 40 * C], [1.0f32; 40 * C]);
        sample_descriptors(&a, &pixels, &mut da).unwrap();
        sample_descriptors(&b, &pixels, &mut db).unwrap();
        assert!(da.iter().zip(&db).all(|(x, y)| x.to_bits() == y.to_bits()));
        let n: f32 = da[..C].iter().map(|d| d * d).sum();
        assert!((n - 1.0).abs() < 1e-5, "samples are unit vectors");
    }
}
