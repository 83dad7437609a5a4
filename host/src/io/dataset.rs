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
//!   [`crate::io::kitti`]).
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
//! Beyond those: every calibration is checked once, on load ([`crate::io::kitti`]'s module doc:
//! rotations orthonormal with determinant +1 within [`kitti::ROTATION_TOL`], projections and
//! `K` pinhole-shaped with positive focal lengths, a 4 x 4's bottom row `0 0 0 1`, an image
//! size a positive integer of at most [`files::MAX_IMAGE_SIDE`], the principal point inside the
//! image); every file is read only when regular and below its cap ([`crate::io::files`]), so a FIFO
//! or a link to `/dev/zero` is refused, and a dangling link or a directory in place of a frame's
//! file is reported as such, not as a missing frame; a frame id is checked once
//! ([`files::check_frame_id`]); `--camera 3` is refused on PCD data (one camera).

use anyhow::{bail, ensure, Context, Result};
use eepnet_core::{Intrinsics, Pose};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

use crate::io::files::{self, read_capped, read_text_capped, MAX_TEXT_BYTES};
use crate::io::kitti::{
    self, check_projection, check_rigid_3x4, check_rotation, KittiCalib, RgbImage,
};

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

fn name_of(p: &Path) -> String {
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

fn kitti_sample(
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

fn check_image_size(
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
fn check_principal_point(k: &Intrinsics, size: (usize, usize), calib_path: &Path) -> Result<()> {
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

/// Reads an odometry `calib.txt` (`P0..P3`, `Tr`) as an object-format calibration with
/// `R0_rect = I`.
/// `Tr`, `P2` and `P3` are checked ([`crate::io::kitti`]).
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
/// ([`crate::io::kitti`], [`image_size`]).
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
/// `[fx 0 cx; 0 fy cy; 0 0 1]` with `fx, fy > 0` (within [`kitti::PROJECTION_TOL`]); the
/// distortion finite; the size, when given, whole numbers (both or neither) with the principal
/// point inside it.
pub fn parse_camera_model(text: &str, path: &Path) -> Result<CameraModel> {
    camera_model_of(&parse_json(text, path)?, path)
}

fn camera_model_of(j: &serde_json::Value, path: &Path) -> Result<CameraModel> {
    let kv = json_find(j, &["cam_K", "K", "camera_matrix", "intrinsic"])
        .and_then(json_numbers)
        .with_context(|| format!("{}: no camera matrix (cam_K or K)", path.display()))?;
    ensure!(
        kv.len() == 9,
        "{}: camera matrix has {} values, expected 9",
        path.display(),
        kv.len()
    );
    let k = Intrinsics::new(kv[0], kv[4], kv[2], kv[5]);
    let tol = kitti::PROJECTION_TOL;
    ensure!(
        k.is_valid()
            && [kv[3], kv[6], kv[7]].iter().all(|v| v.abs() <= tol)
            && (kv[8] - 1.0).abs() <= tol
            && kv[1].abs() <= tol * kv[0],
        "{}: camera matrix is not a valid pinhole [fx 0 cx; 0 fy cy; 0 0 1] with fx, fy > 0: {kv:?}",
        path.display()
    );
    let mut dist = [0.0; 5];
    if let Some(d) = json_find(j, &["cam_dist", "dist", "D", "distortion"]).and_then(json_numbers) {
        ensure!(
            (4..=5).contains(&d.len()) || d.is_empty(),
            "{}: {} distortion coefficients, expected 4 or 5 (k1 k2 p1 p2 [k3])",
            path.display(),
            d.len()
        );
        ensure!(
            d.iter().all(|x| x.is_finite()),
            "{}: non-finite distortion",
            path.display()
        );
        dist[..d.len()].copy_from_slice(&d);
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
/// ([`kitti::check_rotation`]), a finite translation, a 4 x 4's bottom row `0 0 0 1` (within
/// [`kitti::PROJECTION_TOL`]).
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
        let tol = kitti::PROJECTION_TOL;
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

fn pcd_sample(id: &str, dir: &Path, stem: &str, sweep_path: &Path) -> Result<Sample> {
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
    let sweep = crate::io::pcd::read_pcd(sweep_path)?;
    let raw = read_image(&image_path)?;
    check_image_size(&raw, &image_path, &model.k, model.size, &intr)?;
    let mut warnings = Vec::new();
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
