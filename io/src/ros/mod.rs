//! ROS 2 recordings (MCAP, rosbag2's default storage since Iron) as frames for the pipeline.
//!
//! [`Bag::open`] reads the file once from start to end with the `mcap` crate's streaming reader
//! (memory bounded by the largest chunk, not the file; zstd and lz4 chunks, and unchunked
//! files): it lists the topics, keeps the header stamp of every LiDAR and image message, the first
//! `CameraInfo` of the camera topic and every `/tf_static` transform. Then:
//!
//! - **Topics.** The LiDAR topic is the one `sensor_msgs/msg/PointCloud2` topic, the image topic
//!   the one `Image` or `CompressedImage` topic, the camera-info topic the one `CameraInfo` topic
//!   (or, among several, the one beside the image topic: `ns/image_raw` -> `ns/camera_info`); when
//!   a type appears on several topics and nothing decides, the error lists them. `--lidar-topic`
//!   and friends override, and a topic of the wrong type is refused naming its type. Only
//!   CDR-encoded channels are read.
//! - **Pairs.** Each sweep is paired with the image whose `header.stamp` is nearest, when they are
//!   at most `max_dt_ns` apart; an image nearest to two sweeps goes to the nearer. A topic whose
//!   stamps are all zero is paired by log time instead (with a warning).
//! - **Camera.** `K` and `D` of the `CameraInfo` (ROS's convention for a raw image); an image
//!   topic whose name contains `rect` is taken as rectified: the 3 x 3 part of `P`, no
//!   distortion. Only `plumb_bob` (OpenCV's `k1 k2 p1 p2 k3`) is supported, applied by
//!   undistorting the image to a pinhole one with the same `K` ([`crate::dataset::undistort`]);
//!   another model is refused by name unless the recording says `plumb_bob`, or none with all
//!   coefficients zero. Binning is refused. The image size must equal the `CameraInfo`'s. `K`
//!   (or `P`'s 3 x 3 part) and `D` pass the checks every reader shares ([`crate::checks`]):
//!   no skew, `K[2][2] = 1`, 0, 4 or 5 coefficients.
//! - **Recorded extrinsic.** When `/tf_static` links the image's `frame_id` and the cloud's (in
//!   one or more hops, either direction), that chain is the recorded LiDAR -> camera transform,
//!   used as the reference the result is compared with (never as an initial guess).
//!
//! [`Bag::for_each_pair`] then reads the file again and hands over the chosen pairs as
//! [`Sample`]s, one at a time, in recording order.

pub mod cdr;

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use anyhow::{bail, ensure, Context, Result};
use eepnet_core::{Intrinsics, Pose};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::dataset::{undistort, Sample};
use cdr::{CameraInfo, TfEdge};

/// ROS 2 type names as they appear in MCAP schemas.
pub const POINT_CLOUD2: &str = "sensor_msgs/msg/PointCloud2";
/// See [`POINT_CLOUD2`].
pub const IMAGE: &str = "sensor_msgs/msg/Image";
/// See [`POINT_CLOUD2`].
pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
/// See [`POINT_CLOUD2`].
pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
/// See [`POINT_CLOUD2`].
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";

/// How to read a bag.
#[derive(Debug, Clone, Default)]
pub struct BagOptions {
    /// The PointCloud2 topic (default: the only one).
    pub lidar_topic: Option<String>,
    /// The Image or CompressedImage topic (default: the only one).
    pub image_topic: Option<String>,
    /// The CameraInfo topic (default: the only one, or the one beside the image topic).
    pub camera_info_topic: Option<String>,
    /// Largest stamp difference of a sweep and its image, nanoseconds.
    pub max_dt_ns: i64,
}

/// One topic of the recording.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct TopicSummary {
    /// Topic name.
    pub topic: String,
    /// Schema (message type) name, `ros2msg` form (`sensor_msgs/msg/Image`).
    pub schema: String,
    /// Message encoding (`cdr`).
    pub encoding: String,
    /// Messages on it.
    pub messages: usize,
}

/// A sweep and the image taken with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Pair {
    /// Index of the sweep among the LiDAR topic's messages.
    pub lidar_index: usize,
    /// Index of the image among the image topic's messages.
    pub image_index: usize,
    /// The sweep's stamp, nanoseconds.
    pub lidar_stamp_ns: i64,
    /// The image's stamp, nanoseconds.
    pub image_stamp_ns: i64,
}

impl Pair {
    /// Image stamp minus sweep stamp, milliseconds.
    pub fn dt_ms(&self) -> f64 {
        (self.image_stamp_ns - self.lidar_stamp_ns) as f64 * 1e-6
    }
}

/// A recording, scanned.
#[derive(Debug, Clone)]
pub struct Bag {
    /// The file.
    pub path: PathBuf,
    /// Every topic, sorted by name.
    pub topics: Vec<TopicSummary>,
    /// The PointCloud2 topic used.
    pub lidar_topic: String,
    /// The image topic used.
    pub image_topic: String,
    /// Whether it carries CompressedImage.
    pub compressed: bool,
    /// The CameraInfo topic used.
    pub camera_info_topic: String,
    /// Its first message.
    pub camera_info: CameraInfo,
    /// Pinhole intrinsics of the images as handed over.
    pub intrinsics: Intrinsics,
    /// `plumb_bob` coefficients the images are undistorted with (all zero: none).
    pub distortion: [f64; 5],
    /// `header.frame_id` of the first sweep.
    pub lidar_frame: String,
    /// `header.frame_id` of the first image.
    pub camera_frame: String,
    /// The recorded LiDAR -> camera transform from `/tf_static`, when it links the two frames.
    pub recorded: Option<Pose>,
    /// Sweeps and images paired, in recording order.
    pub pairs: Vec<Pair>,
    /// Sweeps with no image within the tolerance.
    pub unpaired_sweeps: usize,
    /// Messages on the LiDAR and image topics.
    pub sweeps: usize,
    /// See `sweeps`.
    pub images: usize,
    /// Things worth telling the user.
    pub warnings: Vec<String>,
}

fn normalise_type(name: &str) -> String {
    // ROS 1 style `sensor_msgs/Image` -> `sensor_msgs/msg/Image`.
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => name.to_string(),
    }
}

/// Longest MCAP record read, bytes (256 MiB: a 4096 x 3000 bgr8 image is 37 MB, rosbag2's
/// chunks are a few MB).
pub const MAX_RECORD_BYTES: usize = 256 << 20;

/// The bytes every MCAP file starts with.
const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

fn reader(path: &Path) -> Result<mcap::io::MessageReader<BufReader<File>>> {
    use std::io::{Read, Seek, SeekFrom};
    if let Some(why) = crate::files::describe_path(path) {
        bail!("{why}");
    }
    let mut f = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    crate::output::note_input(path);
    let mut head = [0u8; 8];
    if f.read_exact(&mut head).is_err() || head != *MCAP_MAGIC {
        bail!(
            "{}: not an MCAP file (it does not start with MCAP's magic bytes){}",
            path.display(),
            if head.starts_with(b"SQLite f") {
                ": a rosbag2 sqlite3 bag; convert it to MCAP with `ros2 bag convert`"
            } else {
                ""
            }
        );
    }
    f.seek(SeekFrom::Start(0))
        .with_context(|| format!("reading {}", path.display()))?;
    // A record (or a chunk's decompressed content) longer than this is refused before any
    // buffer is sized for it: a corrupt length field must not ask for hundreds of GB.
    let options =
        mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(MAX_RECORD_BYTES);
    Ok(mcap::io::MessageReader::new_with_options(
        BufReader::with_capacity(1 << 20, f),
        options,
    ))
}

fn mcap_error(path: &Path, e: mcap::McapError) -> anyhow::Error {
    let hint = match e {
        mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc => {
            " (the file is truncated: was the recording stopped before rosbag2 closed it? `mcap recover` can repair it)"
        }
        mcap::McapError::BadMagic => " (not an MCAP file: rosbag2's sqlite3 .db3 bags are not read; convert with `ros2 bag convert`)",
        _ => "",
    };
    anyhow::anyhow!("{}: {e}{hint}", path.display())
}

#[derive(Debug, Default)]
struct TopicScan {
    schema: String,
    encoding: String,
    stamps: Vec<i64>,
    log_times: Vec<i64>,
    frame_id: Option<String>,
    first_info: Option<std::result::Result<CameraInfo, String>>,
    header_error: Option<String>,
}

fn is_sensor(schema: &str) -> bool {
    [POINT_CLOUD2, IMAGE, COMPRESSED_IMAGE, CAMERA_INFO].contains(&schema)
}

/// Picks the topic of `types` (message types) among `topics`: the `wanted` one if given (it must
/// exist and carry one of the types), else the only one; `prefer` breaks ties.
fn pick(
    scans: &BTreeMap<String, TopicScan>,
    types: &[&str],
    wanted: Option<&str>,
    what: &str,
    flag: &str,
    prefer: Option<&str>,
) -> Result<String> {
    if let Some(t) = wanted {
        let s = scans.get(t).with_context(|| {
            format!(
                "{flag} {t}: no such topic (topics: {})",
                scans.keys().cloned().collect::<Vec<_>>().join(", ")
            )
        })?;
        ensure!(
            types.contains(&s.schema.as_str()),
            "{flag} {t}: the topic carries {}, not {}",
            s.schema,
            types.join(" or ")
        );
        return Ok(t.to_string());
    }
    let cands: Vec<&String> = scans
        .iter()
        .filter(|(_, s)| types.contains(&s.schema.as_str()))
        .map(|(t, _)| t)
        .collect();
    match cands.as_slice() {
        [] => bail!(
            "no {what} topic ({}) in the recording (topics: {})",
            types.join(" or "),
            scans
                .iter()
                .map(|(t, s)| format!("{t} [{}]", s.schema))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        [one] => Ok((*one).clone()),
        many => {
            if let Some(p) = prefer.and_then(|p| many.iter().find(|t| t.as_str() == p)) {
                return Ok((*p).clone());
            }
            bail!(
                "{} {what} topics: {}; choose one with {flag}",
                many.len(),
                many.iter()
                    .map(|t| t.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    }
}

/// Pairs sweeps with images by nearest stamp within `tol` (module doc); both sorted ascending.
pub fn pair_by_stamp(sweeps: &[i64], images: &[i64], tol: i64) -> Vec<Pair> {
    let mut by_image: HashMap<usize, (i64, Pair)> = HashMap::new();
    let mut order: Vec<usize> = (0..images.len()).collect();
    order.sort_by_key(|&i| images[i]);
    let sorted: Vec<i64> = order.iter().map(|&i| images[i]).collect();
    for (li, &ls) in sweeps.iter().enumerate() {
        let at = sorted.partition_point(|&s| s < ls);
        let best = [at.checked_sub(1), Some(at)]
            .into_iter()
            .flatten()
            .filter(|&j| j < sorted.len())
            .min_by_key(|&j| (sorted[j] - ls).unsigned_abs());
        let Some(j) = best else { continue };
        let d = (sorted[j] - ls).abs();
        if d > tol {
            continue;
        }
        let p = Pair {
            lidar_index: li,
            image_index: order[j],
            lidar_stamp_ns: ls,
            image_stamp_ns: sorted[j],
        };
        match by_image.get(&order[j]) {
            Some((d0, _)) if *d0 <= d => {}
            _ => {
                by_image.insert(order[j], (d, p));
            }
        }
    }
    let mut pairs: Vec<Pair> = by_image.into_values().map(|(_, p)| p).collect();
    pairs.sort_by_key(|p| (p.lidar_stamp_ns, p.lidar_index));
    pairs
}

fn edge_pose(e: &TfEdge) -> Option<Pose> {
    let [x, y, z, w] = e.rotation;
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !(n.is_finite() && n > 1e-9) || e.translation.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let r = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    Some(Pose::new(r, Vector3::from(e.translation)))
}

/// The transform `p_to = T p_from` through the tf tree `edges` (each `p_parent = T p_child`), by
/// breadth-first search over the edges in both directions; `None` when the frames are not linked.
pub fn tf_chain(edges: &[TfEdge], from: &str, to: &str) -> Option<Pose> {
    let mut adj: HashMap<&str, Vec<(&str, Pose)>> = HashMap::new();
    for e in edges {
        let Some(p) = edge_pose(e) else { continue };
        // p maps child -> parent.
        adj.entry(e.child.as_str())
            .or_default()
            .push((e.parent.as_str(), p));
        adj.entry(e.parent.as_str())
            .or_default()
            .push((e.child.as_str(), p.inverse()));
    }
    let mut seen: HashMap<&str, Pose> = HashMap::new();
    seen.insert(from, Pose::identity());
    let mut queue = std::collections::VecDeque::from([from]);
    while let Some(f) = queue.pop_front() {
        let t = seen[f];
        if f == to {
            return Some(t);
        }
        for (n, p) in adj.get(f).into_iter().flatten() {
            if !seen.contains_key(n) {
                seen.insert(n, p.compose(&t));
                queue.push_back(n);
            }
        }
    }
    None
}

/// Pinhole intrinsics and `plumb_bob` coefficients of a `CameraInfo` (module doc).
pub fn camera_model(ci: &CameraInfo, rectified: bool) -> Result<(Intrinsics, [f64; 5])> {
    let zero = ci.d.iter().all(|&d| d == 0.0);
    let model = ci.distortion_model.as_str();
    ensure!(
        model == "plumb_bob" || (zero && matches!(model, "" | "none")),
        "CameraInfo distortion_model `{model}` is not supported: only plumb_bob (OpenCV's k1 k2 p1 p2 k3) is; rectify the images (image_proc) and record image_rect, or calibrate the camera with the plumb_bob model"
    );
    let dist = crate::checks::distortion(&ci.d, "CameraInfo D")?;
    ensure!(
        ci.binning.iter().all(|&b| b <= 1),
        "CameraInfo binning {} x {} is not supported",
        ci.binning[0],
        ci.binning[1]
    );
    // The same pinhole rule as every reader's (`io::checks`): no skew, K[2][2] = 1.
    let k = if rectified {
        let p = &ci.p;
        crate::checks::pinhole(
            &[p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]],
            "CameraInfo P",
        )?
    } else {
        crate::checks::pinhole(&ci.k, "CameraInfo K")?
    };
    ensure!(
        k.is_valid(),
        "CameraInfo {} (fx {}, fy {}, cx {}, cy {}) is not a valid pinhole camera (an uncalibrated camera?)",
        if rectified { "P" } else { "K" },
        k.fx,
        k.fy,
        k.cx,
        k.cy
    );
    Ok((k, if rectified { [0.0; 5] } else { dist }))
}

impl Bag {
    /// Scans `path` and picks topics, pairs and the camera (module doc).
    pub fn open(path: &Path, opts: &BagOptions) -> Result<Self> {
        let mut scans: BTreeMap<String, TopicScan> = BTreeMap::new();
        let mut tf: Vec<TfEdge> = Vec::new();
        let mut warnings = Vec::new();
        for m in reader(path)? {
            let m = m.map_err(|e| mcap_error(path, e))?;
            let ch = &m.channel;
            let s = scans.entry(ch.topic.clone()).or_insert_with(|| TopicScan {
                schema: ch
                    .schema
                    .as_ref()
                    .map(|s| normalise_type(&s.name))
                    .unwrap_or_default(),
                encoding: ch.message_encoding.clone(),
                ..TopicScan::default()
            });
            if s.encoding != "cdr" {
                s.stamps.push(0);
                continue;
            }
            if s.schema == TF_MESSAGE && ch.topic.trim_start_matches('/') == "tf_static" {
                match cdr::read_tf(&m.data) {
                    Ok(e) => tf.extend(e),
                    Err(e) => {
                        warnings.push(format!("{}: a /tf_static message: {e:#}", path.display()))
                    }
                }
            }
            if !is_sensor(&s.schema) {
                s.stamps.push(0);
                continue;
            }
            match cdr::read_header(&m.data) {
                Ok(h) => {
                    s.stamps.push(h.stamp_ns);
                    s.log_times.push(m.log_time as i64);
                    s.frame_id.get_or_insert(h.frame_id);
                }
                Err(e) => {
                    s.header_error.get_or_insert(format!("{e:#}"));
                    s.stamps.push(i64::MIN);
                    s.log_times.push(m.log_time as i64);
                }
            }
            if s.schema == CAMERA_INFO && s.first_info.is_none() {
                s.first_info = Some(cdr::read_camera_info(&m.data).map_err(|e| format!("{e:#}")));
            }
        }
        let topics: Vec<TopicSummary> = scans
            .iter()
            .map(|(t, s)| TopicSummary {
                topic: t.clone(),
                schema: s.schema.clone(),
                encoding: s.encoding.clone(),
                messages: s.stamps.len(),
            })
            .collect();
        for (t, s) in &scans {
            if s.encoding != "cdr" && is_sensor(&s.schema) {
                warnings.push(format!(
                    "{}: topic {t} is {}-encoded, only cdr is read",
                    path.display(),
                    s.encoding
                ));
            }
        }
        let cdr_scans: BTreeMap<String, TopicScan> = scans
            .into_iter()
            .filter(|(_, s)| s.encoding == "cdr")
            .collect();
        let ctx = |e: anyhow::Error| e.context(path.display().to_string());
        let lidar_topic = pick(
            &cdr_scans,
            &[POINT_CLOUD2],
            opts.lidar_topic.as_deref(),
            "LiDAR",
            "--lidar-topic",
            None,
        )
        .map_err(ctx)?;
        let image_topic = pick(
            &cdr_scans,
            &[IMAGE, COMPRESSED_IMAGE],
            opts.image_topic.as_deref(),
            "image",
            "--image-topic",
            None,
        )
        .map_err(ctx)?;
        let beside = image_topic
            .rsplit_once('/')
            .map(|(ns, _)| format!("{ns}/camera_info"));
        // `ns/image_raw/compressed` -> `ns/camera_info` too.
        let beside2 = image_topic
            .strip_suffix("/compressed")
            .and_then(|t| t.rsplit_once('/'))
            .map(|(ns, _)| format!("{ns}/camera_info"));
        let info_prefer = beside.filter(|t| cdr_scans.contains_key(t)).or(beside2);
        let camera_info_topic = pick(
            &cdr_scans,
            &[CAMERA_INFO],
            opts.camera_info_topic.as_deref(),
            "camera-info",
            "--camera-info-topic",
            info_prefer.as_deref(),
        )
        .map_err(ctx)?;
        let get = |t: &str| &cdr_scans[t];
        let (ls, is, cs) = (
            get(&lidar_topic),
            get(&image_topic),
            get(&camera_info_topic),
        );
        for (t, s) in [
            (&lidar_topic, ls),
            (&image_topic, is),
            (&camera_info_topic, cs),
        ] {
            if let Some(e) = &s.header_error {
                bail!("{}: topic {t}: {e}", path.display());
            }
        }
        let camera_info = match cs.first_info.clone() {
            Some(Ok(ci)) => ci,
            Some(Err(e)) => bail!("{}: topic {camera_info_topic}: {e}", path.display()),
            None => bail!("{}: topic {camera_info_topic} is empty", path.display()),
        };
        let rectified = image_topic.contains("rect");
        let (intrinsics, distortion) = camera_model(&camera_info, rectified)
            .with_context(|| format!("{}: topic {camera_info_topic}", path.display()))?;
        let stamps = |t: &str, s: &TopicScan, w: &mut Vec<String>| -> Vec<i64> {
            if !s.stamps.is_empty() && s.stamps.iter().all(|&x| x == 0) {
                w.push(format!(
                    "{}: topic {t} has zero header stamps: paired by log time",
                    path.display()
                ));
                s.log_times.clone()
            } else {
                s.stamps.clone()
            }
        };
        let l_st = stamps(&lidar_topic, ls, &mut warnings);
        let i_st = stamps(&image_topic, is, &mut warnings);
        let pairs = pair_by_stamp(&l_st, &i_st, opts.max_dt_ns);
        ensure!(
            !l_st.is_empty() && !i_st.is_empty(),
            "{}: {} sweeps on {lidar_topic}, {} images on {image_topic}: nothing to pair",
            path.display(),
            l_st.len(),
            i_st.len()
        );
        ensure!(
            !pairs.is_empty(),
            "{}: no sweep on {lidar_topic} has an image on {image_topic} within {} ms of its stamp (--max-dt-ms)",
            path.display(),
            opts.max_dt_ns as f64 * 1e-6
        );
        let lidar_frame = ls.frame_id.clone().unwrap_or_default();
        let camera_frame = is.frame_id.clone().unwrap_or_default();
        let recorded = tf_chain(&tf, &lidar_frame, &camera_frame);
        Ok(Self {
            path: path.to_path_buf(),
            topics,
            compressed: is.schema == COMPRESSED_IMAGE,
            unpaired_sweeps: l_st.len() - pairs.len(),
            sweeps: l_st.len(),
            images: i_st.len(),
            lidar_topic,
            image_topic,
            camera_info_topic,
            camera_info,
            intrinsics,
            distortion,
            lidar_frame,
            camera_frame,
            recorded,
            pairs,
            warnings,
        })
    }

    /// Reads the file again and calls `f(i, sample)` for each pair `self.pairs[i]`, `i` in
    /// `which`, in recording order. A message that does not decode is an error naming the topic
    /// and the message.
    pub fn for_each_pair(
        &self,
        which: &[usize],
        mut f: impl FnMut(usize, Sample) -> Result<()>,
    ) -> Result<()> {
        let want: BTreeSet<usize> = which
            .iter()
            .copied()
            .filter(|&i| i < self.pairs.len())
            .collect();
        let by_lidar: HashMap<usize, usize> = want
            .iter()
            .map(|&i| (self.pairs[i].lidar_index, i))
            .collect();
        let by_image: HashMap<usize, usize> = want
            .iter()
            .map(|&i| (self.pairs[i].image_index, i))
            .collect();
        let mut clouds: HashMap<usize, cdr::PointCloud> = HashMap::new();
        let mut images: HashMap<usize, cdr::Image> = HashMap::new();
        let (mut li, mut ii) = (0usize, 0usize);
        let mut done = 0;
        for m in reader(&self.path)? {
            if done == want.len() {
                break;
            }
            let m = m.map_err(|e| mcap_error(&self.path, e))?;
            let topic = &m.channel.topic;
            let pair = if *topic == self.lidar_topic {
                li += 1;
                let Some(&p) = by_lidar.get(&(li - 1)) else {
                    continue;
                };
                let c = cdr::read_point_cloud(&m.data).with_context(|| {
                    format!("{}: {topic} message {}", self.path.display(), li - 1)
                })?;
                clouds.insert(p, c);
                p
            } else if *topic == self.image_topic {
                ii += 1;
                let Some(&p) = by_image.get(&(ii - 1)) else {
                    continue;
                };
                let im = if self.compressed {
                    cdr::read_compressed_image(&m.data)
                } else {
                    cdr::read_image(&m.data)
                }
                .with_context(|| format!("{}: {topic} message {}", self.path.display(), ii - 1))?;
                images.insert(p, im);
                p
            } else {
                continue;
            };
            if clouds.contains_key(&pair) && images.contains_key(&pair) {
                let (c, im) = (clouds.remove(&pair), images.remove(&pair));
                if let (Some(c), Some(im)) = (c, im) {
                    f(pair, self.sample(pair, c, im)?)?;
                    done += 1;
                }
            }
        }
        ensure!(
            done == want.len(),
            "{}: the second read found {done} of {} pairs (the file changed?)",
            self.path.display(),
            want.len()
        );
        Ok(())
    }

    fn sample(&self, i: usize, c: cdr::PointCloud, im: cdr::Image) -> Result<Sample> {
        let p = &self.pairs[i];
        let sweep_path = PathBuf::from(format!(
            "{}:{}#{}",
            self.path.display(),
            self.lidar_topic,
            p.lidar_index
        ));
        let image_path = PathBuf::from(format!(
            "{}:{}#{}",
            self.path.display(),
            self.image_topic,
            p.image_index
        ));
        let ci = &self.camera_info;
        if ci.width > 0 && ci.height > 0 {
            ensure!(
                (im.image.width, im.image.height) == (ci.width as usize, ci.height as usize),
                "{}: image is {} x {}, {} says {} x {}",
                image_path.display(),
                im.image.width,
                im.image.height,
                self.camera_info_topic,
                ci.width,
                ci.height
            );
        }
        ensure!(
            !c.points.is_empty(),
            "{}: empty sweep (no point with finite coordinates)",
            sweep_path.display()
        );
        let mut warnings = Vec::new();
        if let Some(w) = &c.no_intensity {
            warnings.push(format!("{}: {w}", sweep_path.display()));
        }
        if c.dropped_non_finite > 0 {
            warnings.push(format!(
                "{}: dropped {} points with a non-finite coordinate",
                sweep_path.display(),
                c.dropped_non_finite
            ));
        }
        let image = if self.distortion.iter().any(|&d| d != 0.0) {
            undistort(&im.image, &self.intrinsics, &self.distortion)
        } else {
            im.image
        };
        Ok(Sample {
            id: format!("{i:06}"),
            points: c.points,
            rings: c.rings,
            image,
            intrinsics: self.intrinsics,
            calib: self.recorded,
            sweep_path,
            image_path,
            warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_by_nearest_stamp_within_the_tolerance() {
        let ms = 1_000_000;
        let sweeps = [0, 100 * ms, 200 * ms, 300 * ms];
        // Image 1 is nearest to both sweep 1 (10 ms) and sweep 2 (90 ms): sweep 1 keeps it.
        let images = [5 * ms, 110 * ms, 400 * ms, 290 * ms];
        let p = pair_by_stamp(&sweeps, &images, 50 * ms);
        let got: Vec<(usize, usize)> = p.iter().map(|p| (p.lidar_index, p.image_index)).collect();
        assert_eq!(got, vec![(0, 0), (1, 1), (3, 3)]);
        assert!((p[2].dt_ms() + 10.0).abs() < 1e-9);
        assert!(pair_by_stamp(&sweeps, &images, ms).is_empty());
    }

    #[test]
    fn tf_chains_compose_both_directions() {
        let e = |parent: &str, child: &str, t: [f64; 3], q: [f64; 4]| TfEdge {
            parent: parent.into(),
            child: child.into(),
            translation: t,
            rotation: q,
        };
        let s = std::f64::consts::FRAC_1_SQRT_2;
        // base -> velo: translation only; base -> cam: 90 deg about z.
        let edges = [
            e("base", "velo", [1.0, 0.0, 2.0], [0.0, 0.0, 0.0, 1.0]),
            e("base", "cam", [0.0, 1.0, 0.0], [0.0, 0.0, s, s]),
        ];
        let t = tf_chain(&edges, "velo", "cam").unwrap();
        // A point at the velo origin is at base (1, 0, 2), i.e. cam R^T ((1, 0, 2) - (0, 1, 0)).
        let p = t.transform(&Vector3::zeros());
        assert!((p - Vector3::new(-1.0, -1.0, 2.0)).norm() < 1e-12, "{p}");
        assert!(tf_chain(&edges, "velo", "nowhere").is_none());
        let back = tf_chain(&edges, "cam", "velo").unwrap();
        assert!((back.compose(&t).translation).norm() < 1e-12);
    }

    #[test]
    fn camera_models_other_than_plumb_bob_are_refused() {
        let mut ci = CameraInfo {
            header: cdr::Header::default(),
            width: 640,
            height: 480,
            distortion_model: "equidistant".into(),
            d: vec![0.1, 0.0, 0.0, 0.0],
            k: [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0],
            p: [
                400.0, 0.0, 300.0, 0.0, 0.0, 400.0, 200.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning: [0, 0],
        };
        let e = format!("{:#}", camera_model(&ci, false).unwrap_err());
        assert!(
            e.contains("`equidistant`") && e.contains("plumb_bob"),
            "{e}"
        );
        ci.distortion_model = "plumb_bob".into();
        let (k, d) = camera_model(&ci, false).unwrap();
        assert_eq!((k.fx, k.cx, d[0]), (500.0, 320.0, 0.1));
        let (k, d) = camera_model(&ci, true).unwrap();
        assert_eq!((k.fx, k.cy, d), (400.0, 200.0, [0.0; 5]));
        ci.distortion_model = "rational_polynomial".into();
        assert!(camera_model(&ci, false).is_err());
    }
}
