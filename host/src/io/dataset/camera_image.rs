//! The camera image of a frame: the PNG reader, and the image's size and principal point
//! against its calibration.

use anyhow::{bail, ensure, Context, Result};
use eepnet_core::Intrinsics;
use std::path::Path;

use crate::io::files::{self, read_capped};
use crate::io::kitti::RgbImage;

/// Decodes a PNG (recognised by its content, not its name) as RGB8; errors name the file. The
/// file must be regular and at most [`files::MAX_IMAGE_BYTES`]; each side at most
/// [`files::MAX_IMAGE_SIDE`] (refused from the header, before decoding).
pub fn read_image(path: &Path) -> Result<RgbImage> {
    if let Some(why) = files::describe_path(path) {
        bail!("cannot open the image {why}");
    }
    let bytes = read_capped(path, files::MAX_IMAGE_BYTES, "image")?;
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .with_context(|| format!("{}: cannot read the image", path.display()))?;
    ensure!(
        reader.format() == Some(image::ImageFormat::Png),
        "{}: not a PNG image",
        path.display()
    );
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(files::MAX_IMAGE_SIDE);
    limits.max_image_height = Some(files::MAX_IMAGE_SIDE);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| anyhow::anyhow!("{}: cannot decode the image ({e})", path.display()))?
        .to_rgb8();
    Ok(RgbImage {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.into_raw(),
    })
}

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
