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
//!
//! **Checks on load** (every reader of a calibration in this crate uses them, naming the file
//! and the matrix): every value finite; a rotation (`R0_rect`, the left 3 x 3 of
//! `Tr_velo_to_cam`, raw `R` and `R_rect_00`, a PCD extrinsic) is orthonormal with determinant
//! +1 within [`ROTATION_TOL`](crate::checks::ROTATION_TOL) (largest entry of `|R^T R - I|` and `|det R - 1|`), so an all-zero,
//! rank-deficient, reflecting, scaled or sheared matrix is refused instead of being replaced by a
//! nearby rotation; a projection `P_k` is `[fx 0 cx tx; 0 fy cy ty; 0 0 1 tz]` with `fx, fy > 0`
//! (the zeros and the one within [`PROJECTION_TOL`](crate::checks::PROJECTION_TOL)). Files are read only when regular, a
//! calibration up to [`crate::files::MAX_TEXT_BYTES`], a sweep up to [`MAX_VELODYNE_BYTES`]
//! (the pipeline's `max_points` x 16: a larger sweep is refused before it is read).

use anyhow::{bail, ensure, Context, Result};
use eepnet_core::pipeline::Config;
use eepnet_core::{Intrinsics, Pose};
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::path::{Path, PathBuf};

use crate::checks::ROTATION_TOL;
use crate::files::{self, read_capped, read_text_capped, MAX_TEXT_BYTES};
use crate::rgb::RgbImage;

/// Largest velodyne file read: `Config::KITTI.max_points` points of 16 bytes.
pub const MAX_VELODYNE_BYTES: u64 = Config::KITTI.max_points as u64 * 16;

/// Checks that the row-major 3 x 3 `r` is a rotation (module doc); `name` names it in the error.
pub fn check_rotation(r: &[f64], name: &str) -> Result<()> {
    ensure!(r.len() == 9, "{name}: {} values, expected 9", r.len());
    ensure!(r.iter().all(|v| v.is_finite()), "{name}: non-finite value");
    let m = Matrix3::from_row_slice(r);
    let off = (m.transpose() * m - Matrix3::identity()).abs().max();
    let det = m.determinant();
    if det < 0.0 {
        bail!("{name} is not a rotation: determinant {det:.6} (a reflection)");
    }
    ensure!(
        off <= ROTATION_TOL && (det - 1.0).abs() <= ROTATION_TOL,
        "{name} is not a rotation: R^T R differs from I by {off:.3e}, determinant {det:.6} \
         (tolerance {ROTATION_TOL:e}; an all-zero, scaled or sheared matrix?)"
    );
    Ok(())
}

/// Checks that the row-major 3 x 4 `[R | t]` has a rotation `R` and a finite `t`.
pub fn check_rigid_3x4(m: &[f64; 12], name: &str) -> Result<()> {
    ensure!(m.iter().all(|v| v.is_finite()), "{name}: non-finite value");
    check_rotation(
        &[m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]],
        name,
    )
}

/// Checks that the row-major 3 x 4 projection `p` is `K [I | b]`-shaped (module doc).
pub fn check_projection(p: &[f64; 12], name: &str) -> Result<()> {
    ensure!(p.iter().all(|v| v.is_finite()), "{name}: non-finite value");
    // The camera matrix of [K | t]: the pinhole rule every reader shares (`io::checks`).
    crate::checks::pinhole(
        &[p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]],
        &format!("{name}: not a pinhole projection [fx 0 cx tx; 0 fy cy ty; 0 0 1 tz]"),
    )
    .map(drop)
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

/// Reads a velodyne `.bin` (a regular file of at most [`MAX_VELODYNE_BYTES`]).
pub fn read_velodyne(path: &Path) -> Result<Vec<[f32; 4]>> {
    let bytes = read_capped(path, MAX_VELODYNE_BYTES, "velodyne sweep")?;
    parse_velodyne(&bytes).with_context(|| format!("parsing {}", path.display()))
}

/// Reads a PNG as RGB8 (the checks of [`crate::rgb::read_image`]).
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    crate::rgb::read_image(path)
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
    /// Parses an object-format calibration file's text and checks `R0_rect`, `Tr_velo_to_cam`,
    /// `P2` and `P3` (module doc).
    pub fn parse(text: &str) -> Result<Self> {
        let c = Self {
            p: [
                parse_row(text, "P0")?,
                parse_row(text, "P1")?,
                parse_row(text, "P2")?,
                parse_row(text, "P3")?,
            ],
            r0_rect: parse_row(text, "R0_rect")?,
            tr_velo_to_cam: parse_row(text, "Tr_velo_to_cam")?,
        };
        check_rotation(&c.r0_rect, "R0_rect")?;
        check_rigid_3x4(&c.tr_velo_to_cam, "Tr_velo_to_cam")?;
        check_projection(&c.p[2], "P2")?;
        check_projection(&c.p[3], "P3")?;
        Ok(c)
    }

    /// Reads and parses `calib/ID.txt`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = read_text_capped(path, MAX_TEXT_BYTES, "calibration")?;
        Self::parse(&text).with_context(|| format!("parsing {}", path.display()))
    }

    /// Intrinsics of camera `cam` (0..=3) from `P_cam`, full resolution.
    pub fn intrinsics(&self, cam: usize) -> Result<Intrinsics> {
        let p = self.p.get(cam).context("camera index above 3")?;
        check_projection(p, &format!("P{cam}"))?;
        let k = Intrinsics::new(p[0], p[5], p[2], p[6]);
        ensure!(k.is_valid(), "P{cam} has invalid intrinsics");
        Ok(k)
    }

    /// LiDAR -> rectified camera `cam` extrinsic (module doc). The fields are public, so the
    /// matrices it uses are checked here too (a calibration built in code, or `P0`/`P1`, which
    /// [`KittiCalib::parse`] does not check); the pose must come out finite.
    pub fn velo_to_cam(&self, cam: usize) -> Result<Pose> {
        let p = self.p.get(cam).context("camera index above 3")?;
        check_projection(p, &format!("P{cam}"))?;
        check_rotation(&self.r0_rect, "R0_rect")?;
        check_rigid_3x4(&self.tr_velo_to_cam, "Tr_velo_to_cam")?;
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
        let pose = baseline.compose(&rect.compose(&tr));
        ensure!(
            pose.to_row_major_4x4().iter().all(|v| v.is_finite()),
            "P{cam} and Tr_velo_to_cam give a non-finite extrinsic (values near the f64 limit?)"
        );
        Ok(pose)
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

/// Loads frame `id` of an object-layout directory (`id` is a file name:
/// [`files::check_frame_id`]).
pub fn load_frame(dir: &Path, id: &str) -> Result<KittiFrame> {
    files::check_frame_id(id, 1)?;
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
        // Found by tests/tests/fuzz_readers.rs: an unchecked P0 with tz = -1e308 made
        // velo_to_cam(0) return an infinite translation.
        let mut bad = c.clone();
        bad.p[0][11] = -1e308;
        let e = bad.velo_to_cam(0).unwrap_err().to_string();
        assert!(e.contains("non-finite extrinsic"), "{e}");
        bad.p[0][0] = 0.0;
        assert!(bad.velo_to_cam(0).is_err() && bad.intrinsics(0).is_err());
    }
}
