//! The KITTI layouts' frames: the velodyne sweep, and the calibrations of the odometry and raw
//! layouts read as an object-layout [`KittiCalib`] (the object layout's own is
//! [`KittiCalib::read`]).

use anyhow::{ensure, Context, Result};
use eepnet_core::Pose;
use std::path::{Path, PathBuf};

use crate::files::{read_text_capped, MAX_TEXT_BYTES};
use crate::kitti::{self, check_projection, check_rigid_3x4, check_rotation, KittiCalib};

use super::camera_image::{check_image_size, image_size};
use super::Sample;
use crate::rgb::read_image;

fn read_sweep(path: &Path) -> Result<(Vec<[f32; 4]>, usize)> {
    let pts = kitti::read_velodyne(path)?;
    let n = pts.len();
    let kept: Vec<[f32; 4]> = pts
        .into_iter()
        .filter(|p| p[..3].iter().all(|v| v.is_finite()))
        .map(|p| [p[0], p[1], p[2], if p[3].is_finite() { p[3] } else { 0.0 }])
        .collect();
    let dropped = n - kept.len();
    Ok((kept, dropped))
}

pub(super) fn kitti_sample(
    id: &str,
    sweep: &Path,
    image_path: &Path,
    calib_path: &Path,
    calib: &KittiCalib,
    cam: usize,
    size: Option<(usize, usize)>,
) -> Result<Sample> {
    let (points, dropped) = read_sweep(sweep)?;
    let intrinsics = calib
        .intrinsics(cam)
        .with_context(|| calib_path.display().to_string())?;
    let pose = calib
        .velo_to_cam(cam)
        .with_context(|| calib_path.display().to_string())?;
    let image = read_image(image_path)?;
    check_image_size(&image, image_path, &intrinsics, size, calib_path)?;
    let mut warnings = Vec::new();
    if dropped > 0 {
        warnings.push(format!(
            "{}: dropped {dropped} points with a non-finite coordinate",
            sweep.display()
        ));
    }
    Ok(Sample {
        id: id.to_string(),
        points,
        rings: None,
        image,
        intrinsics,
        calib: Some(pose),
        sweep_path: sweep.to_path_buf(),
        image_path: image_path.to_path_buf(),
        warnings,
    })
}

/// Reads an odometry `calib.txt` (`P0..P3`, `Tr`) as an object-format calibration with
/// `R0_rect = I`.
/// `Tr`, `P2` and `P3` are checked ([`crate::kitti`]).
pub fn read_odometry_calib(path: &Path) -> Result<KittiCalib> {
    let text = read_text_capped(path, MAX_TEXT_BYTES, "calibration")?;
    let c = KittiCalib {
        p: [
            find_row(&text, "P0", path)?,
            find_row(&text, "P1", path)?,
            find_row(&text, "P2", path)?,
            find_row(&text, "P3", path)?,
        ],
        r0_rect: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        tr_velo_to_cam: find_row(&text, "Tr", path)?,
    };
    let named = |e: anyhow::Error| anyhow::anyhow!("{}: {e}", path.display());
    check_rigid_3x4(&c.tr_velo_to_cam, "Tr").map_err(named)?;
    check_projection(&c.p[2], "P2").map_err(named)?;
    check_projection(&c.p[3], "P3").map_err(named)?;
    Ok(c)
}

fn find_row<const N: usize>(text: &str, key: &str, path: &Path) -> Result<[f64; N]> {
    let line = text
        .lines()
        .find_map(|l| l.trim().strip_prefix(key).and_then(|r| r.strip_prefix(':')))
        .with_context(|| format!("{}: no {key}", path.display()))?;
    let v: Vec<f64> = line
        .split_whitespace()
        .map(|t| t.parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("{}: {key}: not a list of numbers", path.display()))?;
    ensure!(
        v.iter().all(|x| x.is_finite()),
        "{}: {key}: non-finite value",
        path.display()
    );
    let n = v.len();
    v.try_into()
        .map_err(|_| anyhow::anyhow!("{}: {key}: {n} values, expected {N}", path.display()))
}

/// Reads a raw drive's calibration for camera `cam` from the folder above `drive`: returns the
/// path named in messages, an object-format calibration whose `P_cam` is `P_rect_0cam`, and
/// `S_rect_0cam` (width, height). `P_rect_0cam`, `R_rect_00`, `R` and `S_rect_0cam` are checked
/// ([`crate::kitti`], [`image_size`]).
pub fn read_raw_calib(drive: &Path, cam: usize) -> Result<(PathBuf, KittiCalib, (usize, usize))> {
    let date = drive.parent().unwrap_or(Path::new("."));
    let c2c = date.join("calib_cam_to_cam.txt");
    let v2c = date.join("calib_velo_to_cam.txt");
    let t = read_text_capped(&c2c, MAX_TEXT_BYTES, "calibration")?;
    let p: [f64; 12] = find_row(&t, &format!("P_rect_0{cam}"), &c2c)?;
    let r0: [f64; 9] = find_row(&t, "R_rect_00", &c2c)?;
    let s: [f64; 2] = find_row(&t, &format!("S_rect_0{cam}"), &c2c)?;
    let in_c2c = |e: anyhow::Error| anyhow::anyhow!("{}: {e}", c2c.display());
    check_projection(&p, &format!("P_rect_0{cam}")).map_err(in_c2c)?;
    check_rotation(&r0, "R_rect_00").map_err(in_c2c)?;
    let size = image_size(s[0], s[1])
        .map_err(|e| anyhow::anyhow!("{}: S_rect_0{cam}: {e}", c2c.display()))?;
    let tv = read_text_capped(&v2c, MAX_TEXT_BYTES, "calibration")?;
    let r: [f64; 9] = find_row(&tv, "R", &v2c)?;
    let tr: [f64; 3] = find_row(&tv, "T", &v2c)?;
    check_rotation(&r, "R").map_err(|e| anyhow::anyhow!("{}: {e}", v2c.display()))?;
    let tr_velo_to_cam = [
        r[0], r[1], r[2], tr[0], r[3], r[4], r[5], tr[1], r[6], r[7], r[8], tr[2],
    ];
    let mut ps = [[0.0; 12]; 4];
    ps[cam] = p;
    let calib = KittiCalib {
        p: ps,
        r0_rect: r0,
        tr_velo_to_cam,
    };
    ensure!(
        Pose::from_row_major_3x4(&tr_velo_to_cam).is_some(),
        "{}: R, T is not a rigid transform",
        v2c.display()
    );
    Ok((c2c, calib, size))
}
