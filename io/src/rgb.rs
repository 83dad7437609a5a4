//! [`RgbImage`], one decoded RGB8 image, and [`read_image`], the bounded PNG reader every
//! dataset layout and format reads camera images with.

use anyhow::{bail, ensure, Context, Result};
use std::path::Path;

use crate::files::{self, read_capped};

/// One decoded RGB8 image.
#[derive(Debug, Clone)]
pub struct RgbImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Interleaved RGB, row-major, `3 * width * height` bytes.
    pub data: Vec<u8>,
}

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
