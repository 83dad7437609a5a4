//! KITTI readers (object layout): `velodyne/ID.bin`, `image_2/ID.png`, `calib/ID.txt`.
//!
//! - A velodyne file is little-endian `f32` quadruples `x, y, z, reflectance` (metres, 0..1), in
//!   the sensor's ring-by-ring order; a length that is not a multiple of 16 bytes is an error.
//! - An image is read as interleaved RGB8.
//! - The object-format calibration holds `P0..P3` (3 x 4), `R0_rect` (3 x 3) and
//!   `Tr_velo_to_cam` (3 x 4), row-major. The LiDAR -> camera-k extrinsic is
//!   `[R0_rect | 0] Tr_velo_to_cam` followed by camera k's baseline
//!   `tx = (P[0,3] - cx tz) / fx`, `ty = (P[1,3] - cy tz) / fy`, `tz = P[2,3]` (NOTES.md), so that
//!   `K_k (R p + t) = P_k R0_rect Tr_velo_to_cam p`.

use anyhow::{bail, ensure, Context, Result};
use eepnet_core::{Intrinsics, Pose};
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::path::{Path, PathBuf};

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

/// Object-format calibration of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct KittiCalib {
    /// Projection matrices `P0..P3`, 3 x 4 row-major.
    pub p: [[f64; 12]; 4],
    /// Rectifying rotation, 3 x 3 row-major.
    pub r0_rect: [f64; 9],
    /// LiDAR -> reference camera, 3 x 4 row-major.
    pub tr_velo_to_cam: [f64; 12],
}

/// A frame: sweep, left colour image, calibration.
#[derive(Debug, Clone)]
pub struct KittiFrame {
    /// The frame id (file stem).
    pub id: String,
    /// Points `[x, y, z, reflectance]` in file order.
    pub points: Vec<[f32; 4]>,
    /// `image_2`.
    pub image: RgbImage,
    /// Calibration.
    pub calib: KittiCalib,
}

/// Parses a velodyne `.bin` (see the module doc).
pub fn parse_velodyne(bytes: &[u8]) -> Result<Vec<[f32; 4]>> {
    ensure!(
        bytes.len().is_multiple_of(16),
        "velodyne data is {} bytes, not a multiple of 16 (truncated?)",
        bytes.len()
    );
    let f = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    Ok(bytes
        .chunks_exact(16)
        .map(|c| [f(&c[0..4]), f(&c[4..8]), f(&c[8..12]), f(&c[12..16])])
        .collect())
}

/// Reads a velodyne `.bin`.
pub fn read_velodyne(path: &Path) -> Result<Vec<[f32; 4]>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse_velodyne(&bytes).with_context(|| format!("parsing {}", path.display()))
}

/// Reads a PNG as RGB8.
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    let img = image::open(path)
        .with_context(|| format!("reading {}", path.display()))?
        .to_rgb8();
    Ok(RgbImage {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.into_raw(),
    })
}

fn parse_row<const N: usize>(text: &str, key: &str) -> Result<[f64; N]> {
    let line = text
        .lines()
        .find_map(|l| l.trim().strip_prefix(key).and_then(|r| r.strip_prefix(':')))
        .with_context(|| format!("calibration has no {key}"))?;
    let vals: Vec<f64> = line
        .split_whitespace()
        .map(|v| {
            v.parse::<f64>()
                .with_context(|| format!("{key}: bad number {v}"))
        })
        .collect::<Result<_>>()?;
    ensure!(
        vals.iter().all(|v| v.is_finite()),
        "{key}: non-finite value"
    );
    vals.try_into()
        .map_err(|v: Vec<f64>| anyhow::anyhow!("{key}: {} values, expected {N}", v.len()))
}

impl KittiCalib {
    /// Parses an object-format calibration file's text.
    pub fn parse(text: &str) -> Result<Self> {
        Ok(Self {
            p: [
                parse_row(text, "P0")?,
                parse_row(text, "P1")?,
                parse_row(text, "P2")?,
                parse_row(text, "P3")?,
            ],
            r0_rect: parse_row(text, "R0_rect")?,
            tr_velo_to_cam: parse_row(text, "Tr_velo_to_cam")?,
        })
    }

    /// Reads and parses `calib/ID.txt`.
    pub fn read(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("parsing {}", path.display()))
    }

    /// Intrinsics of camera `cam` (0..=3) from `P_cam`, full resolution.
    pub fn intrinsics(&self, cam: usize) -> Result<Intrinsics> {
        let p = self.p.get(cam).context("camera index above 3")?;
        let k = Intrinsics::new(p[0], p[5], p[2], p[6]);
        ensure!(k.is_valid(), "P{cam} has invalid intrinsics");
        Ok(k)
    }

    /// LiDAR -> rectified camera `cam` extrinsic (module doc).
    pub fn velo_to_cam(&self, cam: usize) -> Result<Pose> {
        let p = self.p.get(cam).context("camera index above 3")?;
        let tr = Pose::from_row_major_3x4(&self.tr_velo_to_cam)
            .context("Tr_velo_to_cam is not a rigid transform")?;
        let r0 = Matrix3::from_row_slice(&self.r0_rect);
        let r0 = Rotation3::from_matrix(&r0);
        let rect = Pose::new(r0, Vector3::zeros());
        let (fx, fy, cx, cy) = (p[0], p[5], p[2], p[6]);
        if fx == 0.0 || fy == 0.0 {
            bail!("P{cam} has a zero focal length");
        }
        let tz = p[11];
        let base = Vector3::new((p[3] - cx * tz) / fx, (p[7] - cy * tz) / fy, tz);
        let baseline = Pose::new(Rotation3::identity(), base);
        Ok(baseline.compose(&rect.compose(&tr)))
    }
}

/// Paths of one frame in the object layout.
pub fn frame_paths(dir: &Path, id: &str) -> [PathBuf; 3] {
    [
        dir.join("velodyne").join(format!("{id}.bin")),
        dir.join("image_2").join(format!("{id}.png")),
        dir.join("calib").join(format!("{id}.txt")),
    ]
}

/// Loads frame `id` of an object-layout directory.
pub fn load_frame(dir: &Path, id: &str) -> Result<KittiFrame> {
    let [velo, img, calib] = frame_paths(dir, id);
    Ok(KittiFrame {
        id: id.to_string(),
        points: read_velodyne(&velo)?,
        image: read_rgb(&img)?,
        calib: KittiCalib::read(&calib)?,
    })
}

/// The frame ids (stems of `velodyne/*.bin`) of an object-layout directory, sorted.
pub fn frame_ids(dir: &Path) -> Result<Vec<String>> {
    let velo = dir.join("velodyne");
    let mut ids: Vec<String> = std::fs::read_dir(&velo)
        .with_context(|| format!("listing {}", velo.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let p = e.path();
            (p.extension()? == "bin").then(|| p.file_stem()?.to_str().map(String::from))?
        })
        .collect();
    ids.sort();
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncated_velodyne_is_an_error() {
        let mut b = Vec::new();
        for v in [1.0f32, 2.0, 3.0, 0.5] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(parse_velodyne(&b).unwrap(), vec![[1.0, 2.0, 3.0, 0.5]]);
        assert!(parse_velodyne(&b[..15]).is_err());
    }

    #[test]
    fn baseline_reproduces_the_projection_matrix() {
        let text = "P0: 700 0 600 0 0 700 180 0 0 0 1 0\nP1: 700 0 600 0 0 700 180 0 0 0 1 0\n\
            P2: 700 0 600 45 0 700 180 -0.3 0 0 1 0.005\nP3: 700 0 600 -330 0 700 180 2 0 0 1 0.003\n\
            R0_rect: 1 0 0 0 1 0 0 0 1\nTr_velo_to_cam: 0 -1 0 0.1 0 0 -1 -0.2 1 0 0 -0.3\n";
        let c = KittiCalib::parse(text).unwrap();
        let pose = c.velo_to_cam(2).unwrap();
        let k = c.intrinsics(2).unwrap();
        let x = Vector3::new(12.0, 3.0, -1.0);
        let uv = k.project(&pose.transform(&x)).unwrap();
        // Direct: P2 * Tr * x.
        let cam = Vector3::new(-3.0 + 0.1, 1.0 - 0.2, 12.0 - 0.3);
        let p = c.p[2];
        let h = [
            p[0] * cam.x + p[1] * cam.y + p[2] * cam.z + p[3],
            p[4] * cam.x + p[5] * cam.y + p[6] * cam.z + p[7],
            p[8] * cam.x + p[9] * cam.y + p[10] * cam.z + p[11],
        ];
        assert!((uv[0] - h[0] / h[2]).abs() < 1e-9 && (uv[1] - h[1] / h[2]).abs() < 1e-9);
        assert!(KittiCalib::parse("P0: 1 2 3").is_err());
    }
}
