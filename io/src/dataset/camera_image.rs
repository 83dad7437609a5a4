//! The camera image of a frame against its calibration: its size and principal point.

use anyhow::{ensure, Result};
use eepnet_core::Intrinsics;
use std::path::Path;

use crate::files;
use crate::rgb::RgbImage;

pub(super) fn check_image_size(
    image: &RgbImage,
    image_path: &Path,
    k: &Intrinsics,
    size: Option<(usize, usize)>,
    calib_path: &Path,
) -> Result<()> {
    let (w, h) = (image.width, image.height);
    if let Some((cw, ch)) = size {
        ensure!(
            (w, h) == (cw, ch),
            "{}: image is {w} x {h}, {} gives {cw} x {ch}",
            image_path.display(),
            calib_path.display()
        );
        check_principal_point(k, (w, h), calib_path)?;
    } else {
        let inside = |c: f64, n: usize| c > 0.25 * n as f64 && c < 0.75 * n as f64;
        ensure!(
            inside(k.cx, w) && inside(k.cy, h),
            "{}: image is {w} x {h}, but the principal point ({:.1}, {:.1}) of {} is not in its middle half (an image of another camera?)",
            image_path.display(),
            k.cx,
            k.cy,
            calib_path.display()
        );
    }
    Ok(())
}

/// The principal point must lie inside the `size` (width, height) image.
pub(super) fn check_principal_point(
    k: &Intrinsics,
    size: (usize, usize),
    calib_path: &Path,
) -> Result<()> {
    let (w, h) = (size.0 as f64, size.1 as f64);
    ensure!(
        k.cx > 0.0 && k.cx < w && k.cy > 0.0 && k.cy < h,
        "{}: principal point ({}, {}) is outside the {} x {} image",
        calib_path.display(),
        k.cx,
        k.cy,
        size.0,
        size.1
    );
    Ok(())
}

/// An image size from a calibration: positive whole numbers of at most
/// [`files::MAX_IMAGE_SIDE`] pixels.
pub fn image_size(w: f64, h: f64) -> Result<(usize, usize)> {
    let side = |v: f64| {
        v.is_finite() && v >= 1.0 && v <= f64::from(files::MAX_IMAGE_SIDE) && v.fract() == 0.0
    };
    ensure!(
        side(w) && side(h),
        "image size {w} x {h}: expected whole numbers from 1 to {}",
        files::MAX_IMAGE_SIDE
    );
    Ok((w as usize, h as usize))
}
