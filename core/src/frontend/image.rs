//! Typed views over caller-owned pixel buffers, checked once at construction (the smoltcp habit).
//!
//! Row-major, row 0 at the top, `pixel(row, col) = data[row * width + col]`. Grey values are
//! `f32` on the 0..255 scale everywhere in the front end, so the paper's thresholds (50 and 80)
//! apply as written.

use super::error::FrontendError;

/// Checks `len >= height * width` with both sides non-zero; returns `height * width`.
pub(crate) fn check_shape(len: usize, height: usize, width: usize) -> Result<usize, FrontendError> {
    let n = height
        .checked_mul(width)
        .ok_or(FrontendError::InvalidConfig)?;
    if n == 0 {
        return Err(FrontendError::InvalidConfig);
    }
    if len < n {
        return Err(FrontendError::BufferTooSmall {
            needed: n,
            got: len,
        });
    }
    Ok(n)
}

/// A read-only grey image, `height x width` pixels on the 0..255 scale.
#[derive(Debug, Clone, Copy)]
pub struct Grey<'a> {
    pixels: &'a [f32],
    height: usize,
    width: usize,
}

impl<'a> Grey<'a> {
    /// A view of the first `height * width` values of `pixels`.
    pub fn new(pixels: &'a [f32], height: usize, width: usize) -> Result<Self, FrontendError> {
        let n = check_shape(pixels.len(), height, width)?;
        Ok(Self {
            pixels: &pixels[..n],
            height,
            width,
        })
    }

    /// The pixels, row-major, exactly `height * width` of them.
    pub fn pixels(&self) -> &'a [f32] {
        self.pixels
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Pixel at `(row, col)`, or `None` outside the image.
    pub fn get(&self, row: usize, col: usize) -> Option<f32> {
        if col >= self.width {
            return None;
        }
        self.pixels.get(row * self.width + col).copied()
    }
}

macro_rules! grey_buffer {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Debug)]
        pub struct $name<'a> {
            pixels: &'a mut [f32],
            height: usize,
            width: usize,
        }

        impl<'a> $name<'a> {
            /// Wraps the first `height * width` values of `pixels`; errors when the buffer is
            /// short or a side is zero.
            pub fn new(
                pixels: &'a mut [f32],
                height: usize,
                width: usize,
            ) -> Result<Self, FrontendError> {
                let n = check_shape(pixels.len(), height, width)?;
                Ok(Self {
                    pixels: &mut pixels[..n],
                    height,
                    width,
                })
            }

            /// Rows.
            pub fn height(&self) -> usize {
                self.height
            }

            /// Columns.
            pub fn width(&self) -> usize {
                self.width
            }

            /// The pixels, row-major (0..255).
            pub fn pixels(&self) -> &[f32] {
                self.pixels
            }

            /// The pixels, mutable.
            pub fn pixels_mut(&mut self) -> &mut [f32] {
                self.pixels
            }

            /// Pixel at `(row, col)`, or `None` outside the image.
            pub fn get(&self, row: usize, col: usize) -> Option<f32> {
                self.grey().get(row, col)
            }

            /// A read-only view for the edge detector.
            pub fn grey(&self) -> Grey<'_> {
                Grey {
                    pixels: self.pixels,
                    height: self.height,
                    width: self.width,
                }
            }
        }
    };
}

grey_buffer!(
    /// The LaserID x azimuth projection map `I_r` of paper section 3.1 (`H x W`, 64 x 1024 by
    /// default): row = laser id band, column = azimuth bin, value on 0..255 (reflectance, or
    /// range in the depth-map ablation), 0 where no point fell.
    ReflectanceMap
);

grey_buffer!(
    /// The preprocessed camera image `I_c` (paper section 3.2.2): red channel, x0.5, centre crop,
    /// `160 x 512` by default, values 0..255.
    CameraImage
);

/// Pixel -> point index of the projection ("projection matrix" of paper section 3.1), over a
/// caller's `&mut [u32]`: [`IndexMap::EMPTY`] where no point fell.
#[derive(Debug)]
pub struct IndexMap<'a> {
    indices: &'a mut [u32],
    height: usize,
    width: usize,
}

impl<'a> IndexMap<'a> {
    /// Sentinel of an empty pixel.
    pub const EMPTY: u32 = u32::MAX;

    /// Wraps the first `height * width` values of `indices`.
    pub fn new(indices: &'a mut [u32], height: usize, width: usize) -> Result<Self, FrontendError> {
        let n = check_shape(indices.len(), height, width)?;
        Ok(Self {
            indices: &mut indices[..n],
            height,
            width,
        })
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The point index per pixel, row-major ([`IndexMap::EMPTY`] for none).
    pub fn indices(&self) -> &[u32] {
        self.indices
    }

    pub(crate) fn indices_mut(&mut self) -> &mut [u32] {
        self.indices
    }

    /// The index of the point at `(row, col)`, or `None` when empty or outside the map.
    pub fn point_at(&self, row: usize, col: usize) -> Option<usize> {
        if col >= self.width {
            return None;
        }
        match self.indices.get(row * self.width + col) {
            Some(&i) if i != Self::EMPTY => Some(i as usize),
            _ => None,
        }
    }

    /// Number of pixels that hold a point.
    pub fn filled(&self) -> usize {
        self.indices.iter().filter(|&&i| i != Self::EMPTY).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_check_their_buffers_once() {
        let mut buf = [0.0f32; 6];
        assert_eq!(
            ReflectanceMap::new(&mut buf, 2, 4).unwrap_err(),
            FrontendError::BufferTooSmall { needed: 8, got: 6 }
        );
        assert_eq!(
            ReflectanceMap::new(&mut buf, 0, 4).unwrap_err(),
            FrontendError::InvalidConfig
        );
        let mut m = ReflectanceMap::new(&mut buf, 2, 3).unwrap();
        m.pixels_mut()[4] = 7.0;
        assert_eq!(m.get(1, 1), Some(7.0));
        assert_eq!(m.get(1, 3), None);
        assert_eq!(m.get(2, 0), None);
        let mut idx = [IndexMap::EMPTY, 3, IndexMap::EMPTY, 0];
        let im = IndexMap::new(&mut idx, 2, 2).unwrap();
        assert_eq!(im.point_at(0, 1), Some(3));
        assert_eq!(im.point_at(0, 0), None);
        assert_eq!(im.filled(), 2);
    }
}
