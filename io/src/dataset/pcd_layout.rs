//! The PCD layout's frames: the camera intrinsics JSON (`K`, distortion, image size), the
//! LiDAR -> camera extrinsic JSON, and the undistortion of the image to a pinhole one.

use anyhow::{bail, ensure, Context, Result};
use eepnet_core::{Intrinsics, Pose};
use std::path::{Path, PathBuf};

use crate::files::{self, read_text_capped, MAX_TEXT_BYTES};
use crate::kitti::check_rigid_3x4;
use crate::rgb::{read_image, RgbImage};

use super::camera_image::{check_image_size, check_principal_point, image_size};
use super::{name_of, Sample};

/// Pinhole intrinsics, distortion and image size from a camera intrinsics JSON.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    /// Pinhole part, pixels.
    pub k: Intrinsics,
    /// OpenCV `k1 k2 p1 p2 k3` (missing ones zero).
    pub dist: [f64; 5],
    /// Image size the calibration is for, if given.
    pub size: Option<(usize, usize)>,
}

fn json_find<'a>(v: &'a serde_json::Value, keys: &[&str]) -> Option<&'a serde_json::Value> {
    match v {
        serde_json::Value::Object(m) => {
            for k in keys {
                if let Some(x) = m.get(*k) {
                    return Some(x);
                }
            }
            m.values().find_map(|x| json_find(x, keys))
        }
        serde_json::Value::Array(a) => a.iter().find_map(|x| json_find(x, keys)),
        _ => None,
    }
}

/// Numbers of a matrix given as nested rows, a flat list, or `{ "data": ... }`.
fn json_numbers(v: &serde_json::Value) -> Option<Vec<f64>> {
    match v {
        serde_json::Value::Number(n) => n.as_f64().map(|x| vec![x]),
        serde_json::Value::Array(a) => {
            let mut out = Vec::new();
            for x in a {
                out.extend(json_numbers(x)?);
            }
            Some(out)
        }
        serde_json::Value::Object(m) => m.get("data").and_then(json_numbers),
        _ => None,
    }
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text = read_text_capped(path, MAX_TEXT_BYTES, "JSON")?;
    parse_json(&text, path)
}

fn parse_json(text: &str, path: &Path) -> Result<serde_json::Value> {
    serde_json::from_str(text).map_err(|e| anyhow::anyhow!("{}: not JSON ({e})", path.display()))
}

/// Reads a camera intrinsics JSON (module doc).
pub fn read_camera_model(path: &Path) -> Result<CameraModel> {
    camera_model_of(&read_json(path)?, path)
}

/// Parses a camera intrinsics JSON's text; `path` names it in errors. Checks: `K` is
/// `[fx 0 cx; 0 fy cy; 0 0 1]` with `fx, fy > 0` (within [`crate::checks::PROJECTION_TOL`]); the
/// distortion finite; the size, when given, whole numbers (both or neither) with the principal
/// point inside it.
pub fn parse_camera_model(text: &str, path: &Path) -> Result<CameraModel> {
    camera_model_of(&parse_json(text, path)?, path)
}

fn camera_model_of(j: &serde_json::Value, path: &Path) -> Result<CameraModel> {
    let kv = json_find(j, &["cam_K", "K", "camera_matrix", "intrinsic"])
        .and_then(json_numbers)
        .with_context(|| format!("{}: no camera matrix (cam_K or K)", path.display()))?;
    let kv: [f64; 9] = kv.try_into().map_err(|kv: Vec<f64>| {
        anyhow::anyhow!(
            "{}: camera matrix has {} values, expected 9",
            path.display(),
            kv.len()
        )
    })?;
    let what = format!("{}: camera matrix", path.display());
    let k = crate::checks::pinhole(&kv, &what)?;
    let mut dist = [0.0; 5];
    if let Some(d) = json_find(j, &["cam_dist", "dist", "D", "distortion"]).and_then(json_numbers) {
        ensure!(
            d.len() <= 5,
            "{}: {} distortion coefficients, expected 0, 4 or 5 (k1 k2 p1 p2 [k3])",
            path.display(),
            d.len()
        );
        dist = crate::checks::distortion(&d, &format!("{}", path.display()))?;
    }
    let dim = |keys: &[&str]| json_find(j, keys).map(|v| v.as_f64().unwrap_or(f64::NAN));
    let size = match (
        dim(&["img_dist_w", "width", "image_width"]),
        dim(&["img_dist_h", "height", "image_height"]),
    ) {
        (Some(w), Some(h)) => {
            Some(image_size(w, h).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?)
        }
        (None, None) => None,
        _ => bail!(
            "{}: gives one of the image width and height, not both",
            path.display()
        ),
    };
    if let Some(size) = size {
        check_principal_point(&k, size, path)?;
    }
    Ok(CameraModel { k, dist, size })
}

/// Reads a 4 x 4 (or 3 x 4) LiDAR -> camera extrinsic JSON.
pub fn read_extrinsic(path: &Path) -> Result<Pose> {
    extrinsic_of(&read_json(path)?, path)
}

/// Parses an extrinsic JSON's text; `path` names it in errors. Checks: the rotation
/// ([`crate::kitti::check_rotation`]), a finite translation, a 4 x 4's bottom row `0 0 0 1` (within
/// [`crate::checks::PROJECTION_TOL`]).
pub fn parse_extrinsic(text: &str, path: &Path) -> Result<Pose> {
    extrinsic_of(&parse_json(text, path)?, path)
}

fn extrinsic_of(j: &serde_json::Value, path: &Path) -> Result<Pose> {
    let m = json_find(
        j,
        &["sensor_calib", "T", "extrinsic", "transform", "matrix"],
    )
    .and_then(json_numbers)
    .with_context(|| format!("{}: no 4 x 4 matrix (sensor_calib or T)", path.display()))?;
    ensure!(
        m.len() == 16 || m.len() == 12,
        "{}: extrinsic has {} values, expected 16 (4 x 4) or 12 (3 x 4)",
        path.display(),
        m.len()
    );
    let m12: [f64; 12] = m[..12].try_into().unwrap_or([0.0; 12]);
    if m.len() == 16 {
        let tol = crate::checks::PROJECTION_TOL;
        ensure!(
            m[12..]
                .iter()
                .zip([0.0, 0.0, 0.0, 1.0])
                .all(|(v, w)| (v - w).abs() <= tol),
            "{}: extrinsic bottom row {:?}, expected 0 0 0 1 (tolerance {tol:e})",
            path.display(),
            &m[12..]
        );
    }
    check_rigid_3x4(&m12, "extrinsic")
        .map_err(|e| anyhow::anyhow!("{}: not a rigid transform: {e}", path.display()))?;
    Pose::from_row_major_3x4(&m12)
        .with_context(|| format!("{}: not a rigid transform", path.display()))
}

/// Undistorts `img` (OpenCV's radial-tangential model, `dist = k1 k2 p1 p2 k3`) to a pinhole
/// image of the same size and the same `K`: each output pixel `(u, v)` is normalised, distorted,
/// and sampled bilinearly from the source; outside the source it is black.
pub fn undistort(img: &RgbImage, k: &Intrinsics, dist: &[f64; 5]) -> RgbImage {
    let (w, h) = (img.width, img.height);
    let [k1, k2, p1, p2, k3] = *dist;
    let mut out = vec![0u8; 3 * w * h];
    for v in 0..h {
        for u in 0..w {
            let x = (u as f64 - k.cx) / k.fx;
            let y = (v as f64 - k.cy) / k.fy;
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            let (su, sv) = (k.fx * xd + k.cx, k.fy * yd + k.cy);
            if !(su >= 0.0 && sv >= 0.0 && su <= (w - 1) as f64 && sv <= (h - 1) as f64) {
                continue;
            }
            let (u0, v0) = (su.floor() as usize, sv.floor() as usize);
            let (u1, v1) = ((u0 + 1).min(w - 1), (v0 + 1).min(h - 1));
            let (fu, fv) = (su - u0 as f64, sv - v0 as f64);
            for c in 0..3 {
                let p = |uu: usize, vv: usize| f64::from(img.data[3 * (vv * w + uu) + c]);
                let top = p(u0, v0) * (1.0 - fu) + p(u1, v0) * fu;
                let bot = p(u0, v1) * (1.0 - fu) + p(u1, v1) * fu;
                out[3 * (v * w + u) + c] = (top * (1.0 - fv) + bot * fv).round() as u8;
            }
        }
    }
    RgbImage {
        width: w,
        height: h,
        data: out,
    }
}

/// The single file in `dir` whose name contains `part` and ends in `.json`.
fn json_beside(dir: &Path, part: &str) -> Result<Option<PathBuf>> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|e| e == "json")
                && name_of(p).to_ascii_lowercase().contains(part)
        })
        .collect();
    found.sort();
    ensure!(
        found.len() <= 1,
        "{}: {} files named *{part}*.json, expected one",
        dir.display(),
        found.len()
    );
    Ok(found.pop())
}

pub(super) fn pcd_sample(id: &str, dir: &Path, stem: &str, sweep_path: &Path) -> Result<Sample> {
    let intr = json_beside(dir, "intrinsic")?.with_context(|| {
        format!(
            "{}: no camera intrinsics file (*intrinsic*.json) beside it",
            sweep_path.display()
        )
    })?;
    let model = read_camera_model(&intr)?;
    let calib = json_beside(dir, "extrinsic")?
        .map(|p| read_extrinsic(&p))
        .transpose()?;
    let image_path = dir.join(format!("{stem}.png"));
    ensure!(
        !files::is_absent(&image_path),
        "{}: no image {stem}.png beside it",
        sweep_path.display()
    );
    let sweep = crate::pcd::read_pcd(sweep_path)?;
    let raw = read_image(&image_path)?;
    check_image_size(&raw, &image_path, &model.k, model.size, &intr)?;
    let mut warnings = Vec::new();
    if let Some(w) = &sweep.no_intensity {
        warnings.push(format!("{}: {w}", sweep_path.display()));
    }
    if sweep.dropped_non_finite > 0 {
        warnings.push(format!(
            "{}: dropped {} points with a non-finite coordinate",
            sweep_path.display(),
            sweep.dropped_non_finite
        ));
    }
    let image = if model.dist.iter().any(|&d| d != 0.0) {
        warnings.push(format!(
            "{}: undistorted to a pinhole image with the same K",
            image_path.display()
        ));
        undistort(&raw, &model.k, &model.dist)
    } else {
        raw
    };
    Ok(Sample {
        id: id.to_string(),
        points: sweep.points,
        rings: sweep.rings,
        image,
        intrinsics: model.k,
        calib,
        sweep_path: sweep_path.to_path_buf(),
        image_path,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: usize, h: usize) -> RgbImage {
        let mut data = Vec::with_capacity(3 * w * h);
        for v in 0..h {
            for u in 0..w {
                data.extend_from_slice(&[(u % 256) as u8, (v % 256) as u8, 7]);
            }
        }
        RgbImage {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn undistort_is_identity_without_distortion_and_keeps_the_principal_point() {
        let img = gradient(200, 100);
        let k = Intrinsics::new(150.0, 150.0, 100.0, 50.0);
        assert_eq!(undistort(&img, &k, &[0.0; 5]).data, img.data);
        let out = undistort(&img, &k, &[-0.3, 0.1, 0.0, 0.0, 0.0]);
        let px = |i: &RgbImage, u: usize, v: usize| i.data[3 * (v * i.width + u)];
        assert_eq!(px(&out, 100, 50), px(&img, 100, 50));
        // Barrel (k1 < 0): an output pixel away from the centre samples the source nearer it.
        let (u, src) = (190, px(&out, 190, 50));
        assert!(src < u as u8 && src > 150, "{src}");
    }
}
