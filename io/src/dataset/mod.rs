//! Datasets as people have them on disk, behind one `--data DIR`: the layout is detected, and every
//! frame comes out as a [`Sample`] (sweep, optional rings, pinhole image, intrinsics and, where
//! known, the recorded LiDAR -> camera extrinsic).
//!
//! | layout | what `DIR` holds | frame ids |
//! |---|---|---|
//! | KITTI object | `velodyne/ID.bin`, `image_2/ID.png` (`image_3`), `calib/ID.txt` | `000000` |
//! | KITTI odometry sequence | `velodyne/`, `image_2/` (`image_3/`), `calib.txt` (P0..P3, Tr) | `000000` |
//! | KITTI odometry root | `sequences/XX/...` | `XX/000000` |
//! | KITTI raw drive | `velodyne_points/data/`, `image_02/data/` (`image_03`), calibration in `..` | `0000000000` |
//! | KITTI raw date or root | one or more drives below (`calib_cam_to_cam.txt` beside them) | `DRIVE/0000000000` (or `0000000000` when there is one drive) |
//! | PCD | `ID.pcd`, `ID.png`, a `*intrinsic*.json`, optionally a `*extrinsic*.json` | `ID` |
//!
//! Calibrations:
//! - Object: `[R0_rect | 0] Tr_velo_to_cam`, then camera k's baseline from `P_k` (NOTES.md; see
//!   [`crate::kitti`]).
//! - Odometry: `Tr` already maps into rectified camera 0, so `R0_rect = I`, then the baseline of
//!   `P_k`.
//! - Raw: `calib_velo_to_cam.txt` (`R`, `T`), `R_rect_00` and `P_rect_0k` from
//!   `calib_cam_to_cam.txt`; `S_rect_0k` must equal the image size.
//! - PCD: the intrinsics JSON holds `K` (3 x 3), distortion (OpenCV's `k1 k2 p1 p2 [k3]`) and the
//!   image size; the extrinsic JSON a 4 x 4 LiDAR -> camera matrix (SensorsCalibration's
//!   `cam_K` / `cam_dist` / `img_dist_w` / `img_dist_h` / `sensor_calib`, or plain `K`, `dist`,
//!   `width`, `height`, `T`).
//!
//! **Lens distortion.** The pipeline is pinhole throughout (crop intrinsics, EPnP, the oracle),
//! so a distorted image is undistorted on load to a pinhole image of the same size with the same
//! `K` ([`undistort`]: inverse mapping through OpenCV's radial-tangential model, bilinear). Pixels
//! that map outside the source are black (none do for the example's coefficients: its corners
//! move inwards by about 2 %). The estimate is then the extrinsic of the pinhole camera `K`, which is the original
//! camera's extrinsic (undistortion does not move the optical centre).
//!
//! **Checks on load**, each a one-line error naming the file: a velodyne file whose size is not a
//! multiple of 16; an empty sweep (also after dropping non-finite points, which are dropped with
//! a count in [`Sample::warnings`]); no point in front of the camera under the calibration; an
//! image that is not a decodable PNG; an image whose size differs from the calibration's (raw,
//! PCD) or whose principal point is outside the middle half of the image (object, odometry: their
//! calibrations carry no size); a calibration missing a matrix; a frame id that does not exist.
//! Beyond those: every calibration is checked once, on load ([`crate::kitti`]'s module doc:
//! rotations orthonormal with determinant +1 within [`crate::checks::ROTATION_TOL`], projections and
//! `K` pinhole-shaped with positive focal lengths, a 4 x 4's bottom row `0 0 0 1`, an image
//! size a positive integer of at most [`files::MAX_IMAGE_SIDE`], the principal point inside the
//! image); every file is read only when regular and below its cap ([`crate::files`]), so a FIFO
//! or a link to `/dev/zero` is refused, and a dangling link or a directory in place of a frame's
//! file is reported as such, not as a missing frame; a frame id is checked once
//! ([`files::check_frame_id`]); `--camera 3` is refused on PCD data (one camera).
//!
//! The module's parts: this file holds [`Dataset`] (layout detection, frame ids, loading) and
//! [`Sample`]; `kitti_layouts` the KITTI object, odometry and raw readers and their
//! calibrations; `pcd_layout` the PCD layout's intrinsics and extrinsic JSONs and the
//! undistortion; `camera_image` the image's checks against its calibration (the PNG reader is
//! [`crate::rgb`]).

mod camera_image;
mod kitti_layouts;
mod pcd_layout;

pub use camera_image::image_size;
pub use kitti_layouts::{read_odometry_calib, read_raw_calib};
pub use pcd_layout::{
    parse_camera_model, parse_extrinsic, read_camera_model, read_extrinsic, undistort, CameraModel,
};

use anyhow::{bail, ensure, Context, Result};
use eepnet_core::{Intrinsics, Pose};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

use crate::files;
use crate::kitti::{self, KittiCalib};
use crate::rgb::RgbImage;

use kitti_layouts::kitti_sample;
use pcd_layout::pcd_sample;

/// One frame, ready for the pipeline.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Frame id within its dataset.
    pub id: String,
    /// `[x, y, z, reflectance]`, metres and 0..1, finite.
    pub points: Vec<[f32; 4]>,
    /// Ring (laser id) per point, when the sweep has a ring field.
    pub rings: Option<Vec<u16>>,
    /// Pinhole (undistorted) RGB image.
    pub image: RgbImage,
    /// Pinhole intrinsics of `image`, full resolution, pixels.
    pub intrinsics: Intrinsics,
    /// The recorded LiDAR -> camera extrinsic, when known.
    pub calib: Option<Pose>,
    /// The sweep file (for messages).
    pub sweep_path: PathBuf,
    /// The image file (for messages).
    pub image_path: PathBuf,
    /// Things worth telling the user that are not errors (dropped points, undistortion).
    pub warnings: Vec<String>,
}

/// The layout detected under `--data`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Layout {
    /// KITTI object layout.
    KittiObject,
    /// One KITTI odometry sequence, or several under `sequences/` (ids `XX/ID`).
    KittiOdometry,
    /// One or more KITTI raw drives.
    KittiRaw,
    /// PCD sweeps with an intrinsics file.
    Pcd,
}

#[derive(Debug, Clone)]
struct Group {
    /// Id prefix (`XX/`, `DRIVE/` or empty).
    prefix: String,
    /// The directory of the group (object dir, sequence dir, drive dir, PCD dir).
    dir: PathBuf,
}

/// A dataset directory and the colour camera to use.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The directory given.
    pub root: PathBuf,
    /// What it holds.
    pub layout: Layout,
    /// Colour camera: 2 (left, P2 / image_2) or 3 (right, P3 / image_3).
    pub camera: usize,
    groups: Vec<Group>,
}

fn is_dir(p: &Path) -> bool {
    p.is_dir()
}

fn sorted_subdirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

pub(super) fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Stems of the files in `dir` with extension `ext`, sorted.
fn stems(dir: &Path, ext: &str) -> Result<Vec<String>> {
    let mut ids: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let p = e.path();
            (p.extension()? == ext).then(|| p.file_stem()?.to_str().map(String::from))?
        })
        .collect();
    ids.sort();
    Ok(ids)
}

fn has_pcd(dir: &Path) -> bool {
    stems(dir, "pcd").is_ok_and(|s| !s.is_empty())
}

impl Dataset {
    /// Opens `root`, detecting the layout (module doc). `camera` is 2 or 3.
    pub fn open(root: &Path, camera: usize) -> Result<Self> {
        ensure!(
            camera == 2 || camera == 3,
            "--camera must be 2 or 3, got {camera}"
        );
        ensure!(root.is_dir(), "{}: no such directory", root.display());
        let one = |layout, dir: &Path| Self {
            root: root.to_path_buf(),
            layout,
            camera,
            groups: vec![Group {
                prefix: String::new(),
                dir: dir.to_path_buf(),
            }],
        };
        if is_dir(&root.join("velodyne")) && is_dir(&root.join("calib")) {
            return Ok(one(Layout::KittiObject, root));
        }
        if is_dir(&root.join("velodyne")) && root.join("calib.txt").is_file() {
            return Ok(one(Layout::KittiOdometry, root));
        }
        if is_dir(&root.join("sequences")) {
            let groups: Vec<Group> = sorted_subdirs(&root.join("sequences"))?
                .into_iter()
                .filter(|d| is_dir(&d.join("velodyne")))
                .map(|d| Group {
                    prefix: format!("{}/", name_of(&d)),
                    dir: d,
                })
                .collect();
            ensure!(
                !groups.is_empty(),
                "{}: sequences/ holds no sequence with a velodyne/ folder",
                root.display()
            );
            return Ok(Self {
                root: root.to_path_buf(),
                layout: Layout::KittiOdometry,
                camera,
                groups,
            });
        }
        let is_drive = |d: &Path| is_dir(&d.join("velodyne_points").join("data"));
        if is_drive(root) {
            return Ok(one(Layout::KittiRaw, root));
        }
        // A date folder, or a root of date folders.
        let mut drives = Vec::new();
        for d in sorted_subdirs(root)? {
            if is_drive(&d) {
                drives.push(d);
            } else {
                drives.extend(sorted_subdirs(&d)?.into_iter().filter(|x| is_drive(x)));
            }
        }
        if !drives.is_empty() {
            let single = drives.len() == 1;
            let groups = drives
                .into_iter()
                .map(|d| Group {
                    prefix: if single {
                        String::new()
                    } else {
                        format!("{}/", name_of(&d))
                    },
                    dir: d,
                })
                .collect();
            return Ok(Self {
                root: root.to_path_buf(),
                layout: Layout::KittiRaw,
                camera,
                groups,
            });
        }
        if has_pcd(root) {
            ensure!(
                camera == 2,
                "{}: PCD data has one camera; --camera {camera} applies to KITTI layouts only",
                root.display()
            );
            return Ok(one(Layout::Pcd, root));
        }
        bail!(
            "{}: not a dataset this tool reads (expected a KITTI object, odometry or raw layout, or PCD files)",
            root.display()
        )
    }

    /// Every frame id, sorted within each group.
    pub fn frame_ids(&self) -> Result<Vec<String>> {
        let mut out = Vec::new();
        for g in &self.groups {
            let (dir, ext) = match self.layout {
                Layout::KittiObject | Layout::KittiOdometry => (g.dir.join("velodyne"), "bin"),
                Layout::KittiRaw => (g.dir.join("velodyne_points").join("data"), "bin"),
                Layout::Pcd => (g.dir.clone(), "pcd"),
            };
            out.extend(
                stems(&dir, ext)?
                    .into_iter()
                    .map(|s| format!("{}{s}", g.prefix)),
            );
        }
        Ok(out)
    }

    fn group_of<'a>(&'a self, id: &'a str) -> Option<(&'a Group, &'a str)> {
        self.groups.iter().find_map(|g| {
            if g.prefix.is_empty() {
                Some((g, id))
            } else {
                id.strip_prefix(&g.prefix).map(|rest| (g, rest))
            }
        })
    }

    /// Loads frame `id` (errors: module doc).
    pub fn load(&self, id: &str) -> Result<Sample> {
        let unknown = || -> anyhow::Error {
            let ids = self.frame_ids().unwrap_or_default();
            let range = match (ids.first(), ids.last()) {
                (Some(a), Some(b)) => format!("{} frames, {a} .. {b}", ids.len()),
                _ => "no frames".into(),
            };
            anyhow::anyhow!(
                "frame {id} does not exist in {} ({range})",
                self.root.display()
            )
        };
        let grouped = self.groups.iter().any(|g| !g.prefix.is_empty());
        files::check_frame_id(id, if grouped { 2 } else { 1 })?;
        let (g, stem) = self.group_of(id).ok_or_else(unknown)?;
        if stem.is_empty() || stem.contains(['/', '\\']) || stem == ".." {
            return Err(unknown());
        }
        // A frame is unknown only when its sweep names nothing; a dangling link, a directory or
        // a FIFO in its place is reported as what it is.
        let check_sweep = |sweep: &Path| -> Result<()> {
            if files::is_absent(sweep) {
                return Err(unknown());
            }
            if let Some(why) = files::describe_path(sweep) {
                bail!("frame {id}: {why}");
            }
            Ok(())
        };
        let cam = self.camera;
        let sample = match self.layout {
            Layout::KittiObject => {
                let sweep = g.dir.join("velodyne").join(format!("{stem}.bin"));
                check_sweep(&sweep)?;
                let image = g
                    .dir
                    .join(format!("image_{cam}"))
                    .join(format!("{stem}.png"));
                let calib_path = g.dir.join("calib").join(format!("{stem}.txt"));
                let calib = KittiCalib::read(&calib_path)?;
                kitti_sample(id, &sweep, &image, &calib_path, &calib, cam, None)?
            }
            Layout::KittiOdometry => {
                let sweep = g.dir.join("velodyne").join(format!("{stem}.bin"));
                check_sweep(&sweep)?;
                let image = g
                    .dir
                    .join(format!("image_{cam}"))
                    .join(format!("{stem}.png"));
                let calib_path = g.dir.join("calib.txt");
                let calib = read_odometry_calib(&calib_path)?;
                kitti_sample(id, &sweep, &image, &calib_path, &calib, cam, None)?
            }
            Layout::KittiRaw => {
                let sweep = g
                    .dir
                    .join("velodyne_points")
                    .join("data")
                    .join(format!("{stem}.bin"));
                check_sweep(&sweep)?;
                let image = g
                    .dir
                    .join(format!("image_0{cam}"))
                    .join("data")
                    .join(format!("{stem}.png"));
                let (calib_path, calib, size) = read_raw_calib(&g.dir, cam)?;
                kitti_sample(id, &sweep, &image, &calib_path, &calib, cam, Some(size))?
            }
            Layout::Pcd => {
                let sweep = g.dir.join(format!("{stem}.pcd"));
                check_sweep(&sweep)?;
                pcd_sample(id, &g.dir, stem, &sweep)?
            }
        };
        sample.validate()?;
        Ok(sample)
    }
}

impl Sample {
    /// Camera `cam` (2 or 3) of an already loaded object-layout frame (no checks beyond the
    /// calibration's).
    pub fn from_kitti(frame: &kitti::KittiFrame, cam: usize) -> Result<Self> {
        Ok(Self {
            id: frame.id.clone(),
            points: frame.points.clone(),
            rings: None,
            image: frame.image.clone(),
            intrinsics: frame.calib.intrinsics(cam)?,
            calib: Some(frame.calib.velo_to_cam(cam)?),
            sweep_path: PathBuf::from(format!("velodyne/{}.bin", frame.id)),
            image_path: PathBuf::from(format!("image_{cam}/{}.png", frame.id)),
            warnings: Vec::new(),
        })
    }

    /// Checks what the pipeline needs: a non-empty sweep with points in front of the camera.
    pub fn validate(&self) -> Result<()> {
        ensure!(
            !self.points.is_empty(),
            "{}: empty sweep (no point with finite coordinates)",
            self.sweep_path.display()
        );
        if let Some(pose) = &self.calib {
            let k = &self.intrinsics;
            let (w, h) = (self.image.width as f64, self.image.height as f64);
            let visible = self.points.iter().any(|p| {
                let pc = pose.transform(&Vector3::new(
                    f64::from(p[0]),
                    f64::from(p[1]),
                    f64::from(p[2]),
                ));
                pc.z > 0.1
                    && k.project(&pc)
                        .is_some_and(|q| q[0] >= 0.0 && q[1] >= 0.0 && q[0] < w && q[1] < h)
            });
            ensure!(
                visible,
                "{}: no point lies in front of the camera within {} under the calibration",
                self.sweep_path.display(),
                self.image_path.display()
            );
        }
        Ok(())
    }
}
