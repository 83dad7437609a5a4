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

/// A dense descriptor map, channel-major (`C x Hf x Wf`, as an ONNX `NCHW` output with N = 1),
/// at `stride` input pixels per feature cell.
#[derive(Debug, Clone, Copy)]
pub struct DenseDescriptors<'a> {
    data: &'a [f32],
    channels: usize,
    height: usize,
    width: usize,
    stride: usize,
}

impl<'a> DenseDescriptors<'a> {
    /// Wraps the first `channels * height * width` values of `data`.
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
        })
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
        let plane = self.height * self.width;
        let mut norm2 = 0.0f32;
        for (c, o) in out.iter_mut().enumerate() {
            let ch = &self.data[c * plane..][..plane];
            let d: f32 = w.iter().zip(&at).map(|(w, &i)| w * ch[i]).sum();
            *o = d;
            norm2 += d * d;
        }
        if norm2 > 0.0 {
            let inv = 1.0 / libm::sqrtf(norm2);
            out.iter_mut().for_each(|o| *o *= inv);
        }
    }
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
}
