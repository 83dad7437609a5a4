//! Camera preprocessing as the authors did it (paper sections 3.2.2 and 4.1, NOTES.md): the red
//! channel, a x0.5 bilinear resize, a centre crop to 160 x 512, intrinsics to match, and the map
//! from a crop pixel back to the full-resolution image.
//!
//! The resize follows `cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=INTER_LINEAR)`: the
//! resized size is `round_half_even(0.5 * side)`, and resized pixel `x` samples the source at
//! `2x + 0.5` (pixel centres), i.e. the mean of source pixels `2x` and `2x + 1` (the last one
//! clamped to the border on odd sides). Only the crop is computed. Values stay `f32` (OpenCV
//! rounds to `u8`; we do not, a difference of at most 0.5).
//!
//! With pixel centres at integer coordinates, full-resolution `u_f` and crop `u_c` are related by
//! `u_f = 2 (u_c + x0) + 0.5`, so the intrinsics become `fx' = fx / 2`,
//! `cx' = (cx - 0.5) / 2 - x0` (likewise for y). The authors' `cx / 2 - x0` is 0.25 px off.

use super::error::FrontendError;
use super::image::CameraImage;
use crate::geometry::Intrinsics;

/// Size of the camera crop the CNN sees, pixels after the x0.5 resize (a field of
/// [`crate::pipeline::Config`], which sizes the workspace's crop buffer from it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CropConfig {
    /// Crop height, pixels.
    pub height: usize,
    /// Crop width, pixels.
    pub width: usize,
}

impl CropConfig {
    /// The paper's crop, 160 x 512 (section 4.1), the shipped model's camera input.
    pub const PAPER: Self = Self {
        height: 160,
        width: 512,
    };

    /// Pixels of the crop, `height x width`.
    pub const fn pixels(&self) -> usize {
        self.height * self.width
    }
}

/// Where the crop sits in the half-resolution image, and the maps that follow from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CameraCrop {
    /// Left edge of the crop in the half-resolution image, pixels.
    pub x0: usize,
    /// Top edge of the crop in the half-resolution image, pixels.
    pub y0: usize,
    /// Crop width, pixels.
    pub width: usize,
    /// Crop height, pixels.
    pub height: usize,
}

/// `round(0.5 * n)` with ties to even, as OpenCV sizes the resized image.
const fn half_size(n: usize) -> usize {
    let k = n / 2;
    if n % 2 == 1 && k % 2 == 1 {
        k + 1
    } else {
        k
    }
}

impl CameraCrop {
    /// The centred `width x height` crop of a `full_width x full_height` image halved:
    /// `x0 = (round(W/2) - width) / 2` (floor), likewise `y0`.
    pub fn centred(
        full_width: usize,
        full_height: usize,
        width: usize,
        height: usize,
    ) -> Result<Self, FrontendError> {
        let (hw, hh) = (half_size(full_width), half_size(full_height));
        if width == 0 || height == 0 {
            return Err(FrontendError::InvalidConfig);
        }
        if hw < width || hh < height {
            return Err(FrontendError::ImageTooSmall {
                width: full_width,
                height: full_height,
            });
        }
        Ok(Self {
            x0: (hw - width) / 2,
            y0: (hh - height) / 2,
            width,
            height,
        })
    }

    /// Intrinsics of the crop: `fx / 2`, `fy / 2`, `(cx - 0.5) / 2 - x0`, `(cy - 0.5) / 2 - y0`.
    pub fn intrinsics(&self, full: &Intrinsics) -> Intrinsics {
        Intrinsics::new(
            full.fx * 0.5,
            full.fy * 0.5,
            (full.cx - 0.5) * 0.5 - self.x0 as f64,
            (full.cy - 0.5) * 0.5 - self.y0 as f64,
        )
    }

    /// Full-resolution pixel of a crop pixel: `(2 (u + x0) + 0.5, 2 (v + y0) + 0.5)`.
    pub fn to_full(&self, crop: [f64; 2]) -> [f64; 2] {
        [
            2.0 * (crop[0] + self.x0 as f64) + 0.5,
            2.0 * (crop[1] + self.y0 as f64) + 0.5,
        ]
    }

    /// Crop pixel of a full-resolution pixel (the inverse of [`CameraCrop::to_full`]).
    pub fn from_full(&self, full: [f64; 2]) -> [f64; 2] {
        [
            (full[0] - 0.5) * 0.5 - self.x0 as f64,
            (full[1] - 0.5) * 0.5 - self.y0 as f64,
        ]
    }
}

/// Preprocesses an interleaved RGB8 image (`width x height`, row-major, 3 bytes a pixel) into
/// `out` (its shape is the crop size): red channel, x0.5 bilinear, centred crop. Returns the crop.
pub fn preprocess_camera(
    rgb: &[u8],
    width: usize,
    height: usize,
    out: &mut CameraImage<'_>,
) -> Result<CameraCrop, FrontendError> {
    let needed = width.checked_mul(height).and_then(|n| n.checked_mul(3));
    let needed = needed.ok_or(FrontendError::InvalidConfig)?;
    if needed == 0 {
        return Err(FrontendError::EmptyInput);
    }
    if rgb.len() < needed {
        return Err(FrontendError::BufferTooSmall {
            needed,
            got: rgb.len(),
        });
    }
    let crop = CameraCrop::centred(width, height, out.width(), out.height())?;
    let cw = crop.width;
    for (y, row) in out.pixels_mut().chunks_exact_mut(cw).enumerate() {
        let sy0 = 2 * (y + crop.y0);
        let sy1 = (sy0 + 1).min(height - 1);
        let r0 = &rgb[sy0 * width * 3..][..width * 3];
        let r1 = &rgb[sy1 * width * 3..][..width * 3];
        for (x, v) in row.iter_mut().enumerate() {
            let sx0 = 2 * (x + crop.x0);
            let sx1 = (sx0 + 1).min(width - 1);
            let sum = u16::from(r0[3 * sx0])
                + u16::from(r0[3 * sx1])
                + u16::from(r1[3 * sx0])
                + u16::from(r1[3 * sx1]);
            *v = f32::from(sum) * 0.25;
        }
    }
    Ok(crop)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_crop_geometry() {
        // 1242 x 375 -> 621 x 188 (187.5 rounds to even) -> x0 = 54, y0 = 14.
        let c = CameraCrop::centred(1242, 375, CropConfig::PAPER.width, CropConfig::PAPER.height)
            .unwrap();
        assert_eq!((c.x0, c.y0), (54, 14));
        // 1241 -> 620.5 -> 620 (ties to even).
        assert_eq!(CameraCrop::centred(1241, 375, 512, 160).unwrap().x0, 54);
        let k = Intrinsics::new(707.0, 707.0, 604.0, 180.5);
        let kc = c.intrinsics(&k);
        assert_eq!((kc.fx, kc.cx, kc.cy), (353.5, 301.75 - 54.0, 90.0 - 14.0));
        let back = c.from_full(c.to_full([10.0, 20.0]));
        assert_eq!(back, [10.0, 20.0]);
        // The principal point maps onto the crop's principal point.
        let p = c.from_full([k.cx, k.cy]);
        assert_eq!(p, [kc.cx, kc.cy]);
        assert_eq!(
            CameraCrop::centred(1000, 375, 512, 160),
            Err(FrontendError::ImageTooSmall {
                width: 1000,
                height: 375
            })
        );
    }

    #[test]
    fn red_channel_box_average_by_hand() {
        // 5 x 3 image, red = 10 * x + 100 * y, green/blue junk; crop 2 x 1 of the 3 x 2 half.
        let (w, h) = (5usize, 3usize);
        let mut rgb = [0u8; 45];
        for y in 0..h {
            for x in 0..w {
                rgb[3 * (y * w + x)] = (10 * x + 100 * y) as u8;
                rgb[3 * (y * w + x) + 1] = 255;
            }
        }
        let mut px = [0.0f32; 2];
        let mut out = CameraImage::new(&mut px, 1, 2).unwrap();
        let crop = preprocess_camera(&rgb, w, h, &mut out).unwrap();
        assert_eq!((crop.x0, crop.y0), (0, 0));
        // Half size: round_even(2.5) = 2 wide, round_even(1.5) = 2 high.
        // (0,0): mean of x 0,1 / y 0,1 = 5 + 50 = 55; (1,0): x 2,3 -> 25 + 50 = 75.
        assert_eq!(out.pixels(), &[55.0, 75.0]);
        let e = preprocess_camera(&rgb[..44], w, h, &mut out);
        assert_eq!(
            e,
            Err(FrontendError::BufferTooSmall {
                needed: 45,
                got: 44
            })
        );
        assert_eq!(
            preprocess_camera(&[], 0, 0, &mut out),
            Err(FrontendError::EmptyInput)
        );
    }
}
