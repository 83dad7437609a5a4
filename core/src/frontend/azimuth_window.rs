//! [`AzimuthWindow`]: a run of map columns, wrapping at the seam; the window stage finds the
//! one the camera sees ([`super::window`]) and the front end selects edge pixels inside it
//! ([`super::edges::edge_pixels_in_window`]).

use super::error::FrontendError;

/// `width` consecutive columns of a `map_width`-column map starting at `start`, wrapping at
/// the seam (`start + width` may pass `map_width`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct AzimuthWindow {
    /// First column.
    pub start: usize,
    /// Columns in the window (`1..=map_width`).
    pub width: usize,
    /// Columns of the map.
    pub map_width: usize,
}

impl AzimuthWindow {
    /// The window of `width` columns from `start` (both reduced to the map), or
    /// `InvalidConfig` for an empty map or window.
    pub fn new(start: usize, width: usize, map_width: usize) -> Result<Self, FrontendError> {
        if map_width == 0 || width == 0 {
            return Err(FrontendError::InvalidConfig);
        }
        Ok(Self {
            start: start % map_width,
            width: width.min(map_width),
            map_width,
        })
    }

    /// Whether column `u` lies in the window. Total over any field values (the fields are
    /// public): `start` is taken mod `W`, and a window of a zero-column map contains nothing.
    #[inline]
    pub fn contains(&self, u: usize) -> bool {
        let w = self.map_width;
        if w == 0 {
            return false;
        }
        let (a, s) = (u % w, self.start % w);
        let offset = if a >= s { a - s } else { a + (w - s) };
        offset < self.width
    }

    /// The window's centre column, `start + (width - 1) / 2` (mod `W`).
    pub fn centre(&self) -> f32 {
        let c = self.start as f32 + (self.width as f32 - 1.0) * 0.5;
        c % self.map_width as f32
    }
}
