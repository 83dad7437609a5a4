//! Many frames, one extrinsic: the engine behind `eepnet calibrate`.
//!
//! The LiDAR -> camera extrinsic is the same in every frame of a recording, so a weak per-frame
//! matcher can still give a good calibration when the frames' evidence is pooled:
//!
//! 1. **Per frame** ([`run_frame`]): the whole pipeline on the frame as recorded (no
//!    perturbation), keeping its 3D-2D correspondences (each point in that frame's own sweep
//!    coordinates, pixels at full resolution) with their match scores, and the frame's own
//!    estimate, if any.
//! 2. **Pooled** ([`pool`]): all frames' correspondences in one LO-RANSAC (EPnP hypotheses,
//!    PROSAC order by match score across frames, inliers by reprojection error), whose best
//!    consensus is refit and refined by Levenberg-Marquardt on all its inliers (the core's
//!    [`eepnet_core::pose::ransac::estimate`]). A point and its pixel only need the same extrinsic,
//!    not the same sweep, so frames need no alignment to each other. Frames whose camera matrix
//!    differs from the first frame's have their pixels mapped exactly into it (`K_0 K_i^-1`).
//! 3. **Quality** ([`Quality`]): pooled inliers and their RMS reprojection error; per frame, the
//!    geodesic angle and translation between its own estimate and the pooled one (the spread is
//!    their median); a frame **agrees** when its own estimate is within [`AGREE_DEG`] and
//!    [`AGREE_M`] of the pooled one, and **supports** the pooled estimate when at least
//!    [`SUPPORT_MIN_INLIERS`] of its correspondences are pooled inliers. The [`Verdict`]:
//!    - `failed`: no pooled estimate, or fewer pooled inliers than twice
//!      `RansacConfig::min_inliers` (a consensus a single frame's RANSAC would barely accept, the
//!      size a wrong pose reaches by chance among many frames' outliers), or fewer frames support
//!      it than `min(2, frames)` (the consensus is one frame's, unconfirmed by any other);
//!    - `good`: at least [`GOOD_MIN_AGREEING`] frames agree, they are at least
//!      [`GOOD_MIN_AGREE_SHARE`] of the frames (a frame with no estimate of its own counts as
//!      disagreeing), and the pooled RMS is at most [`GOOD_MAX_RMS_SHARE`] of the RANSAC inlier
//!      threshold;
//!    - `doubtful`: everything else. Check the overlay pictures before using it.
//!
//! [`Outputs`] turns the result into the formats users paste: a 4 x 4 matrix in JSON, a URDF
//! joint, Autoware's `x y z roll pitch yaw`, a tf `x y z qx qy qz qw` line and KITTI's
//! `Tr_velo_to_cam`.

use anyhow::Result;
use eepnet_core::pipeline::Config;
use eepnet_core::pose::ransac::{self, RansacConfig, RansacOutcome};
use eepnet_core::protocol::metrics::{euler_xyz, geodesic_deg, RegistrationError};
use eepnet_core::{Correspondence, Intrinsics, Pose, PoseError};
use nalgebra::UnitQuaternion;
use serde::Serialize;

use crate::run::register::{run_sample, FrameOutcome, RunOptions};
use crate::run::workspace::HostWorkspace;
use eepnet_io::dataset::Sample;

/// A frame supports the pooled estimate with at least this many pooled inliers.
pub const SUPPORT_MIN_INLIERS: usize = 3;
/// A frame agrees with the pooled estimate when its own is within this geodesic angle, degrees...
pub const AGREE_DEG: f64 = 2.0;
/// ... and this translation, metres.
pub const AGREE_M: f64 = 0.2;
/// `good` needs at least this many agreeing frames...
pub const GOOD_MIN_AGREEING: usize = 3;
/// ... making at least this share of the frames...
pub const GOOD_MIN_AGREE_SHARE: f64 = 0.5;
/// ... and a pooled reprojection RMS of at most this share of the RANSAC inlier threshold (4 px
/// at the default 6 px; the recorded extrinsic itself gives about 3.2 px on the validation drive
/// with oracle features, the pixel quantisation of the 1/4-scale descriptors).
pub const GOOD_MAX_RMS_SHARE: f64 = 2.0 / 3.0;

/// A correspondence with the score of the match behind it.
#[derive(Debug, Clone, Copy)]
pub struct Scored {
    /// Point (its frame's sweep coordinates, metres) and pixel (full resolution).
    pub corr: Correspondence,
    /// The match's partial-assignment probability, `[0, 1]`.
    pub score: f32,
}

/// One frame run for the calibration.
#[derive(Debug, Clone)]
pub struct FrameRun {
    /// Frame id (its dataset id, or the pair index in a recording).
    pub id: String,
    /// The pipeline's outcome on the frame alone.
    pub outcome: FrameOutcome,
    /// The frame's camera matrix.
    pub intrinsics: Intrinsics,
    /// Its correspondences, best score first.
    pub correspondences: Vec<Scored>,
}

/// Runs `sample` as recorded (no perturbation) and keeps its correspondences. The workspace is
/// rebuilt when a sweep has more points than `config.max_points`.
pub fn run_frame(
    sample: &Sample,
    config: &mut Config,
    ws: &mut HostWorkspace,
    opts: &RunOptions,
) -> Result<FrameRun> {
    if sample.points.len() > config.max_points {
        config.max_points = sample.points.len();
        *ws = HostWorkspace::new(config);
    }
    let opts = RunOptions {
        perturb_seed: None,
        corrupt: None,
        ..opts.clone()
    };
    let outcome = run_sample(sample, config, ws, &opts)?;
    let (corr, origin) = ws.last_correspondences(outcome.correspondences);
    let matches = ws.last_matches(outcome.matches);
    let correspondences = corr
        .iter()
        .zip(origin)
        .map(|(c, &o)| Scored {
            corr: *c,
            score: matches.get(o as usize).map_or(0.0, |m| m.score),
        })
        .collect();
    Ok(FrameRun {
        id: sample.id.clone(),
        outcome,
        intrinsics: sample.intrinsics,
        correspondences,
    })
}

/// The pooled estimate.
#[derive(Debug, Clone)]
pub struct Pooled {
    /// RANSAC's result over all frames.
    pub outcome: RansacOutcome,
    /// Correspondences pooled.
    pub correspondences: usize,
    /// Pooled inliers per frame (in the order of the frames given).
    pub inliers_per_frame: Vec<usize>,
}

/// `px` of camera `from` as the pixel of camera `to` along the same ray.
fn remap(px: [f64; 2], from: &Intrinsics, to: &Intrinsics) -> [f64; 2] {
    let [x, y] = from.normalise(px);
    [to.fx * x + to.cx, to.fy * y + to.cy]
}

/// One RANSAC over every frame's correspondences (module doc), with pixels in camera `k`.
pub fn pool(frames: &[FrameRun], k: &Intrinsics, cfg: &RansacConfig) -> Result<Pooled, PoseError> {
    let mut all: Vec<(f32, usize, Correspondence)> = Vec::new();
    for (fi, f) in frames.iter().enumerate() {
        for s in &f.correspondences {
            let mut c = s.corr;
            if f.intrinsics != *k {
                c.pixel = remap(c.pixel, &f.intrinsics, k);
            }
            all.push((s.score, fi, c));
        }
    }
    // Best score first across frames (PROSAC's order); stable, so ties keep frame order.
    all.sort_by(|a, b| b.0.total_cmp(&a.0));
    let corr: Vec<Correspondence> = all.iter().map(|a| a.2).collect();
    let mut mask = vec![false; corr.len()];
    let mut columns = vec![0.0; ransac::columns_len(corr.len())];
    let outcome = ransac::estimate(&corr, k, cfg, &mut mask, &mut columns)?;
    let mut inliers_per_frame = vec![0; frames.len()];
    for (a, &m) in all.iter().zip(&mask) {
        if m {
            inliers_per_frame[a.1] += 1;
        }
    }
    Ok(Pooled {
        outcome,
        correspondences: corr.len(),
        inliers_per_frame,
    })
}

/// The verdict on a calibration (module doc for the rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// Frames agree, reprojection is tight: use it.
    Good,
    /// A pooled estimate the frames do not clearly confirm: check the overlays.
    Doubtful,
    /// No usable estimate.
    Failed,
}

impl Verdict {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Good => "good",
            Self::Doubtful => "doubtful",
            Self::Failed => "failed",
        }
    }
}

/// One frame's part in the calibration.
#[derive(Debug, Clone, Serialize)]
pub struct FrameReport {
    /// Frame id.
    pub id: String,
    /// Correspondences it gave.
    pub correspondences: usize,
    /// Why it has no estimate of its own, if it has none.
    pub failure: Option<String>,
    /// Of its correspondences, those within the inlier threshold of their projection under the
    /// recorded extrinsic, when known: the most a perfect pooled estimate could take from it (a
    /// diagnostic of the features; the estimate never sees the recorded extrinsic).
    pub true_correspondences: Option<usize>,
    /// Its own estimate's inliers and RMS, pixels.
    pub own_inliers: Option<usize>,
    /// See `own_inliers`.
    pub own_rms_px: Option<f64>,
    /// Geodesic angle between its own estimate and the pooled one, degrees.
    pub to_pooled_deg: Option<f64>,
    /// Translation between its own estimate and the pooled one, metres.
    pub to_pooled_m: Option<f64>,
    /// Its own estimate against the recorded extrinsic, when known.
    pub own_error: Option<ErrorReport>,
    /// Its correspondences that are pooled inliers.
    pub pooled_inliers: usize,
    /// Own estimate within `AGREE_DEG` and `AGREE_M` of the pooled one.
    pub agrees: bool,
    /// At least [`SUPPORT_MIN_INLIERS`] pooled inliers.
    pub supports: bool,
    /// Pipeline milliseconds.
    pub total_ms: f64,
}

/// A [`RegistrationError`] for JSON.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ErrorReport {
    /// Geodesic rotation angle, degrees.
    pub geodesic_deg: f64,
    /// Translation error, metres.
    pub translation_m: f64,
    /// Sum of absolute x-y-z Euler angles (the paper's RRE), degrees.
    pub rre_deg: f64,
}

impl From<RegistrationError> for ErrorReport {
    fn from(e: RegistrationError) -> Self {
        Self {
            geodesic_deg: e.geodesic_deg,
            translation_m: e.rte_m,
            rre_deg: e.rre_deg,
        }
    }
}

/// The quality figures of a calibration.
#[derive(Debug, Clone, Serialize)]
pub struct Quality {
    /// The verdict.
    pub verdict: Verdict,
    /// The rule it follows, in words.
    pub rule: String,
    /// Frames run.
    pub frames: usize,
    /// Frames with an estimate of their own.
    pub frames_with_estimate: usize,
    /// Frames that agree with the pooled estimate.
    pub frames_agreeing: usize,
    /// `frames_agreeing / frames`.
    pub agree_share: f64,
    /// Frames that support the pooled estimate.
    pub frames_supporting: usize,
    /// Correspondences pooled.
    pub correspondences: usize,
    /// Pooled inliers.
    pub inliers: usize,
    /// RMS reprojection error over them, pixels.
    pub rms_px: Option<f64>,
    /// Median geodesic angle between the frames' own estimates and the pooled one, degrees.
    pub spread_median_deg: Option<f64>,
    /// Median translation between them, metres.
    pub spread_median_m: Option<f64>,
    /// Why there is no pooled estimate, if there is none.
    pub failure: Option<String>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// The rule of [`Verdict`], in words, for an inlier threshold of `threshold_px` and RANSAC's
/// `min_inliers`.
pub fn verdict_rule(threshold_px: f64, min_inliers: usize) -> String {
    format!(
        "failed: no pooled estimate, fewer than {} pooled inliers (2 x min_inliers), or fewer than min(2, frames) frames support it (>= {SUPPORT_MIN_INLIERS} pooled inliers each); \
         good: >= {GOOD_MIN_AGREEING} frames agree (own estimate within {AGREE_DEG} deg geodesic and {AGREE_M} m of the pooled one), \
         >= {:.0} % of the frames agree, and pooled RMS <= {:.1} px (2/3 of the inlier threshold); doubtful: otherwise",
        2 * min_inliers,
        GOOD_MIN_AGREE_SHARE * 100.0,
        GOOD_MAX_RMS_SHARE * threshold_px
    )
}

/// Per-frame reports and the quality figures of `pooled` (module doc) under the pooled RANSAC's
/// `min_inliers` and `threshold_px`; `recorded` is the reference extrinsic, when known.
pub fn assess(
    frames: &[FrameRun],
    pooled: &Result<Pooled, PoseError>,
    cfg: &RansacConfig,
    recorded: Option<&Pose>,
) -> (Vec<FrameReport>, Quality) {
    let min_inliers = cfg.min_inliers;
    let pose = pooled.as_ref().ok().map(|p| p.outcome.pose);
    let reports: Vec<FrameReport> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let own = f.outcome.result.as_ref().ok();
            let d = own.zip(pose.as_ref()).map(|(o, p)| {
                (
                    geodesic_deg(p, &o.pose),
                    (p.translation - o.pose.translation).norm(),
                )
            });
            let pooled_inliers = pooled.as_ref().map_or(0, |p| p.inliers_per_frame[i]);
            FrameReport {
                id: f.id.clone(),
                correspondences: f.correspondences.len(),
                true_correspondences: f.outcome.true_correspondences,
                failure: f.outcome.result.as_ref().err().map(|e| e.to_string()),
                own_inliers: own.map(|o| o.inliers),
                own_rms_px: own.map(|o| o.rms_px),
                to_pooled_deg: d.map(|d| d.0),
                to_pooled_m: d.map(|d| d.1),
                own_error: own
                    .zip(recorded)
                    .map(|(o, r)| RegistrationError::between(r, &o.pose).into()),
                pooled_inliers,
                agrees: d.is_some_and(|(a, t)| a <= AGREE_DEG && t <= AGREE_M),
                supports: pose.is_some() && pooled_inliers >= SUPPORT_MIN_INLIERS,
                total_ms: f.outcome.timings_ms.total,
            }
        })
        .collect();
    let n = frames.len();
    let agreeing = reports.iter().filter(|r| r.agrees).count();
    let supporting = reports.iter().filter(|r| r.supports).count();
    let share = if n > 0 {
        agreeing as f64 / n as f64
    } else {
        0.0
    };
    let rms = pooled.as_ref().ok().map(|p| p.outcome.rms_px);
    let verdict = match pooled {
        Err(_) => Verdict::Failed,
        Ok(p) if p.outcome.inliers < 2 * min_inliers || supporting < n.min(2) => Verdict::Failed,
        Ok(p)
            if agreeing >= GOOD_MIN_AGREEING
                && share >= GOOD_MIN_AGREE_SHARE
                && p.outcome.rms_px <= GOOD_MAX_RMS_SHARE * cfg.threshold_px =>
        {
            Verdict::Good
        }
        Ok(_) => Verdict::Doubtful,
    };
    let quality = Quality {
        verdict,
        rule: verdict_rule(cfg.threshold_px, min_inliers),
        frames: n,
        frames_with_estimate: reports.iter().filter(|r| r.own_inliers.is_some()).count(),
        frames_agreeing: agreeing,
        agree_share: share,
        frames_supporting: supporting,
        correspondences: pooled.as_ref().map_or_else(
            |_| frames.iter().map(|f| f.correspondences.len()).sum(),
            |p| p.correspondences,
        ),
        inliers: pooled.as_ref().map_or(0, |p| p.outcome.inliers),
        rms_px: rms,
        spread_median_deg: median(reports.iter().filter_map(|r| r.to_pooled_deg).collect()),
        spread_median_m: median(reports.iter().filter_map(|r| r.to_pooled_m).collect()),
        failure: pooled.as_ref().err().map(|e| e.to_string()),
    };
    (reports, quality)
}

/// Checks a frame id the deployable files name: ROS's rule, one or more of `[A-Za-z0-9_/]`.
/// `what` says where it came from (`--lidar-frame`, "the sweeps' header.frame_id", ...), and the
/// error names the id and the flag that overrides it.
pub fn check_frame_name(name: &str, what: &str, flag: &str) -> Result<()> {
    if name.is_empty() {
        anyhow::bail!("{what}: an empty frame id; name the frame with {flag}");
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '/'))
    {
        anyhow::bail!(
            "{what}: frame id {name:?} holds {c:?}; ROS frame ids are letters, digits, '_' and \
             '/' only; name the frame with {flag}"
        );
    }
    Ok(())
}

/// The calibration in the formats users paste (module doc). `lidar_frame` and `camera_frame`
/// name the frames (checked with [`check_frame_name`] before they get here; the XML and YAML
/// writers escape whatever they are given all the same); the camera frame is the optical one
/// (x right, y down, z forward).
#[derive(Debug, Clone)]
pub struct Outputs {
    /// `p_cam = T p_lidar`.
    pub t_lidar_to_camera: Pose,
    /// LiDAR frame name.
    pub lidar_frame: String,
    /// Camera frame name.
    pub camera_frame: String,
    /// A line every file carries as a comment: the verdict when it is not `good` (one line;
    /// newlines become spaces).
    pub note: Option<String>,
}

/// `[x, y, z]`, `[roll, pitch, yaw]` (radians, `R = Rz(yaw) Ry(pitch) Rx(roll)`, URDF's and
/// Autoware's convention) and the quaternion `[qx, qy, qz, qw]` of `p`.
pub fn xyz_rpy_quat(p: &Pose) -> ([f64; 3], [f64; 3], [f64; 4]) {
    let t = p.translation;
    let rpy = euler_xyz(p.rotation.matrix());
    let q = UnitQuaternion::from_rotation_matrix(&p.rotation);
    ([t.x, t.y, t.z], rpy, [q.i, q.j, q.k, q.w])
}

impl Outputs {
    /// The camera's pose in the LiDAR frame, `p_lidar = T p_cam`: what a URDF joint with the
    /// LiDAR as parent, Autoware's YAML and a tf publisher from the LiDAR frame to the camera
    /// frame hold.
    pub fn camera_in_lidar(&self) -> Pose {
        self.t_lidar_to_camera.inverse()
    }

    /// The note as one comment-safe line.
    fn note_line(&self) -> Option<String> {
        self.note
            .as_ref()
            .map(|n| n.replace(['\n', '\r'], " ").replace("--", "- -"))
    }

    /// A URDF joint from the LiDAR link to the camera's optical frame, written by an XML writer
    /// (quick-xml: attribute values escaped).
    pub fn urdf(&self) -> Result<String> {
        use quick_xml::events::{BytesEnd, BytesStart, BytesText, Event};
        let ([x, y, z], [r, p, yw], _) = xyz_rpy_quat(&self.camera_in_lidar());
        let mut w = quick_xml::Writer::new_with_indent(Vec::new(), b' ', 2);
        let comment = |w: &mut quick_xml::Writer<Vec<u8>>, text: &str| {
            w.write_event(Event::Comment(BytesText::from_escaped(format!(" {text} "))))
        };
        comment(
            &mut w,
            "eepnet calibrate: the camera's optical frame (x right, y down, z forward) in the LiDAR frame.",
        )?;
        if let Some(n) = self.note_line() {
            comment(&mut w, &n)?;
        }
        let name = format!("{}_to_{}", self.lidar_frame, self.camera_frame);
        let mut joint = BytesStart::new("joint");
        joint.push_attribute(("name", name.as_str()));
        joint.push_attribute(("type", "fixed"));
        w.write_event(Event::Start(joint))?;
        let mut parent = BytesStart::new("parent");
        parent.push_attribute(("link", self.lidar_frame.as_str()));
        w.write_event(Event::Empty(parent))?;
        let mut child = BytesStart::new("child");
        child.push_attribute(("link", self.camera_frame.as_str()));
        w.write_event(Event::Empty(child))?;
        let xyz = format!("{x:.9} {y:.9} {z:.9}");
        let rpy = format!("{r:.9} {p:.9} {yw:.9}");
        let mut origin = BytesStart::new("origin");
        origin.push_attribute(("xyz", xyz.as_str()));
        origin.push_attribute(("rpy", rpy.as_str()));
        w.write_event(Event::Empty(origin))?;
        w.write_event(Event::End(BytesEnd::new("joint")))?;
        let mut s = String::from_utf8(w.into_inner())?;
        s.push('\n');
        Ok(s)
    }

    /// Autoware's sensor-kit calibration form: `parent: child: {x, y, z, roll, pitch, yaw}`,
    /// written by a YAML emitter (yaml-rust2: keys quoted where they need it).
    pub fn autoware_yaml(&self) -> Result<String> {
        use yaml_rust2::yaml::{Hash, Yaml};
        let ([x, y, z], [r, p, yw], _) = xyz_rpy_quat(&self.camera_in_lidar());
        let mut pose = Hash::new();
        for (k, v) in [
            ("x", x),
            ("y", y),
            ("z", z),
            ("roll", r),
            ("pitch", p),
            ("yaw", yw),
        ] {
            pose.insert(Yaml::String(k.into()), Yaml::Real(format!("{v:.9}")));
        }
        let mut child = Hash::new();
        child.insert(Yaml::String(self.camera_frame.clone()), Yaml::Hash(pose));
        let mut root = Hash::new();
        root.insert(Yaml::String(self.lidar_frame.clone()), Yaml::Hash(child));
        let mut body = String::new();
        yaml_rust2::YamlEmitter::new(&mut body)
            .dump(&Yaml::Hash(root))
            .map_err(|e| anyhow::anyhow!("writing YAML: {e:?}"))?;
        let mut s = String::from(
            "# eepnet calibrate: pose of the camera optical frame in the LiDAR frame; metres, radians,\n\
             # R = Rz(yaw) Ry(pitch) Rx(roll) (Autoware's sensor_kit_calibration.yaml form).\n",
        );
        if let Some(n) = self.note_line() {
            s += &format!("# {n}\n");
        }
        s += &body;
        s.push('\n');
        Ok(s)
    }

    /// `x y z qx qy qz qw parent child`, the positional arguments of tf2's
    /// `static_transform_publisher`, with the command as a comment. The frame ids must pass
    /// [`check_frame_name`] (a plain text line has no escape).
    pub fn tf_line(&self) -> Result<String> {
        check_frame_name(&self.lidar_frame, "LiDAR frame", "--lidar-frame")?;
        check_frame_name(&self.camera_frame, "camera frame", "--camera-frame")?;
        let ([x, y, z], _, [qx, qy, qz, qw]) = xyz_rpy_quat(&self.camera_in_lidar());
        let (l, c) = (&self.lidar_frame, &self.camera_frame);
        let mut s = String::new();
        if let Some(n) = self.note_line() {
            s += &format!("# {n}\n");
        }
        s += &format!(
            "# x y z qx qy qz qw frame_id child_frame_id: {c} in {l} (p_{l} = T p_{c}); e.g.\n\
             # ros2 run tf2_ros static_transform_publisher --x {x:.9} --y {y:.9} --z {z:.9} --qx {qx:.9} --qy {qy:.9} --qz {qz:.9} --qw {qw:.9} --frame-id {l} --child-frame-id {c}\n\
             {x:.9} {y:.9} {z:.9} {qx:.9} {qy:.9} {qz:.9} {qw:.9} {l} {c}\n"
        );
        Ok(s)
    }

    /// A KITTI object-format calibration: `P0`..`P3` as `[K | 0]`, `R0_rect = I` and
    /// `Tr_velo_to_cam` (LiDAR -> camera, 3 x 4 row-major), so that `P2 R0_rect Tr_velo_to_cam`
    /// projects a LiDAR point into the image; `Tr_imu_to_velo` is a placeholder identity. The
    /// note, if any, is a first `#` line (KITTI readers look lines up by their key).
    pub fn kitti(&self, k: &Intrinsics) -> String {
        let m = self.t_lidar_to_camera.to_row_major_4x4();
        let row = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.12e}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let p = [
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ];
        let id3 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let id34 = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let mut s = String::new();
        if let Some(n) = self.note_line() {
            s += &format!("# {n}\n");
        }
        for i in 0..4 {
            s += &format!("P{i}: {}\n", row(&p));
        }
        s += &format!("R0_rect: {}\n", row(&id3));
        s += &format!("Tr_velo_to_cam: {}\n", row(&m[..12]));
        s += &format!("Tr_imu_to_velo: {}\n", row(&id34));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn scene(pose: &Pose, k: &Intrinsics, n: usize, offset: f64) -> Vec<Scored> {
        (0..n)
            .map(|i| {
                let f = i as f64;
                let p = Vector3::new(
                    8.0 + (f * 0.37 + offset).sin() * 4.0,
                    (f * 0.91).cos() * 5.0,
                    (f * 0.13).sin() * 1.5,
                );
                let px = k.project(&pose.transform(&p)).unwrap();
                Scored {
                    corr: Correspondence::new([p.x, p.y, p.z], px),
                    score: 1.0 - f as f32 / n as f32,
                }
            })
            .collect()
    }

    fn frame(id: &str, corr: Vec<Scored>, k: Intrinsics) -> FrameRun {
        FrameRun {
            id: id.into(),
            outcome: FrameOutcome {
                gt: None,
                input: None,
                perturbation: None,
                front: None,
                matches: corr.len(),
                correspondences: corr.len(),
                true_correspondences: None,
                edges_in_view: None,
                result: Err(eepnet_core::pipeline::RegisterError::Pose(
                    PoseError::NoConsensus,
                )),
                error: None,
                prior: None,
                window: None,
                timings_ms: Default::default(),
                matching_input: None,
            },
            intrinsics: k,
            correspondences: corr,
        }
    }

    #[test]
    fn pooling_recovers_the_extrinsic_from_frames_none_of_which_suffices_alone() {
        let r = nalgebra::Rotation3::from_matrix(&nalgebra::Matrix3::new(
            0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0,
        ));
        let truth = Pose::new(r, Vector3::new(0.05, -0.08, -0.3));
        let k = Intrinsics::new(700.0, 700.0, 600.0, 180.0);
        // A second camera matrix: its pixels must be remapped into the first's.
        let k2 = Intrinsics::new(500.0, 520.0, 400.0, 150.0);
        // Each frame: 4 true correspondences (fewer than min_inliers) among outliers.
        let mut frames = Vec::new();
        for f in 0..6 {
            let kf = if f % 2 == 0 { k } else { k2 };
            let mut c = scene(&truth, &kf, 4, f as f64);
            // Outliers: points whose pixels are at least 40 px off their true projection.
            for (j, o) in scene(&truth, &kf, 12, 10.0 + f as f64)
                .into_iter()
                .enumerate()
            {
                let mut o = o;
                o.corr.pixel[0] += 40.0 + 7.0 * j as f64;
                o.corr.pixel[1] -= 30.0 + 3.0 * f as f64;
                o.score = 0.5;
                c.push(o);
            }
            frames.push(frame(&f.to_string(), c, kf));
        }
        let cfg = RansacConfig {
            max_iterations: 5000,
            ..RansacConfig::PAPER
        };
        let p = pool(&frames, &k, &cfg).unwrap();
        let e = RegistrationError::between(&truth, &p.outcome.pose);
        assert!(e.geodesic_deg < 1e-3 && e.rte_m < 1e-3, "{e:?}");
        assert_eq!(p.outcome.inliers, 24);
        assert_eq!(p.inliers_per_frame, vec![4; 6]);
        let four = RansacConfig {
            min_inliers: 4,
            ..cfg
        };
        let (reports, q) = assess(&frames, &Ok(p), &four, Some(&truth));
        // No frame has an estimate of its own: all support, none agrees: doubtful.
        assert_eq!(q.frames_supporting, 6);
        assert_eq!(q.frames_agreeing, 0);
        assert_eq!(q.verdict, Verdict::Doubtful);
        assert!(reports.iter().all(|r| r.supports && !r.agrees));
        let (_, q) = assess(&frames, &Err(PoseError::NoConsensus), &four, None);
        assert_eq!(q.verdict, Verdict::Failed);
    }

    #[test]
    fn outputs_agree_with_each_other() {
        let truth = Pose::from_axis_angle(
            Vector3::new(1.2, -1.1, 1.3),
            Vector3::new(0.27, -0.08, -0.31),
        );
        let o = Outputs {
            t_lidar_to_camera: truth,
            lidar_frame: "velo".into(),
            camera_frame: "cam".into(),
            note: None,
        };
        let ([x, y, z], [r, p, yw], [qx, qy, qz, qw]) = xyz_rpy_quat(&o.camera_in_lidar());
        let from_rpy = nalgebra::Rotation3::from_euler_angles(r, p, yw);
        let from_q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz))
            .to_rotation_matrix();
        let inv = o.camera_in_lidar();
        assert!((from_rpy.matrix() - inv.rotation.matrix()).norm() < 1e-12);
        assert!((from_q.matrix() - inv.rotation.matrix()).norm() < 1e-12);
        assert!((Vector3::new(x, y, z) - inv.translation).norm() < 1e-12);
        assert!(o
            .tf_line()
            .unwrap()
            .lines()
            .last()
            .unwrap()
            .ends_with(" velo cam"));
        let kitti = o.kitti(&Intrinsics::new(700.0, 700.0, 600.0, 180.0));
        let c = eepnet_io::kitti::KittiCalib::parse(&kitti).unwrap();
        let back = c.velo_to_cam(2).unwrap();
        assert!(RegistrationError::between(&truth, &back).geodesic_deg < 1e-9);
        assert!((truth.translation - back.translation).norm() < 1e-9);
    }
}
