//! CDR (OMG XCDR1, the ROS 2 wire format) and the handful of ROS 2 messages a calibration needs:
//! `sensor_msgs/PointCloud2`, `Image`, `CompressedImage`, `CameraInfo` and `tf2_msgs/TFMessage`.
//!
//! A serialized message is a 4-byte encapsulation header (`00 01`: little-endian CDR, what ROS 2
//! writes; `00 00`: big-endian CDR; the other two bytes are options) and the fields in order, each
//! primitive aligned to its own size (at most 8) counted from the end of the header. Strings are a
//! `u32` length that includes the terminating NUL, then the bytes; sequences a `u32` count, then
//! the elements; fixed arrays just the elements. Every read is bounds-checked and every count is
//! checked against the bytes left before anything is allocated, so hostile data gives an error
//! naming the field, never a panic or a huge allocation. XCDR2 (`00 06`/`00 07`, not written by
//! ROS 2's default middleware) is refused.
//!
//! The messages are decoded into what the pipeline takes ([`crate::dataset::Sample`]'s parts):
//!
//! - **PointCloud2**: `x`, `y`, `z` (any numeric type; float32 as drivers write), the intensity
//!   as the first of `intensity`, `reflectivity`, `reflectance`, `i` (any numeric type), brought
//!   to KITTI's 0..1 as the PCD reader does (divided by 255 when its maximum is above 1 and at
//!   most 255, by its maximum when above 255, as is otherwise), and the ring as `ring` or
//!   `laser_id` (integral values 0..65535). Points are read at `row * row_step + col *
//!   point_step` with each field at its `offset` and the cloud's `is_bigendian`; points with a
//!   non-finite coordinate are dropped and counted. Points keep their order (the laser-id
//!   recovery of a cloud without a ring field depends on it). The fields pass
//!   [`crate::checks`]: none with count 0, no name twice, an intensity field unless
//!   `--no-intensity`.
//! - **Image**: `rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8`, honouring `step`; Bayer and 16-bit
//!   encodings are refused with a message saying what to do.
//! - **CompressedImage**: JPEG or PNG (recognised by content), decoded by the `image` crate; a
//!   JPEG without its end-of-image marker (cut off) is refused.
//! - **CameraInfo**: size, `distortion_model`, `D`, `K`, `P`, binning.
//! - **TFMessage**: parent frame, child frame, translation, rotation quaternion per transform.

use anyhow::{bail, ensure, Context, Result};

use crate::rgb::RgbImage;

/// Most pixels of an image accepted (a 16k x 16k picture): bounds allocations on hostile sizes.
pub const MAX_PIXELS: usize = 1 << 28;

/// A CDR reader over one serialized message.
#[derive(Debug, Clone)]
pub struct Cdr<'a> {
    body: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl<'a> Cdr<'a> {
    /// Checks the encapsulation header of `data` and positions the reader after it.
    pub fn new(data: &'a [u8]) -> Result<Self> {
        ensure!(
            data.len() >= 4,
            "message is {} bytes, shorter than the 4-byte CDR header",
            data.len()
        );
        let big_endian = match [data[0], data[1]] {
            [0, 0] => true,
            [0, 1] => false,
            [a, b] => bail!(
                "CDR representation {a:02x}{b:02x} is not plain XCDR1 (00 00 or 00 01), which is what ROS 2 writes"
            ),
        };
        Ok(Self {
            body: &data[4..],
            pos: 0,
            big_endian,
        })
    }

    fn take(&mut self, n: usize, align: usize, what: &str) -> Result<&'a [u8]> {
        let start = self.pos.next_multiple_of(align);
        let end = start
            .checked_add(n)
            .filter(|&e| e <= self.body.len())
            .with_context(|| {
                format!(
                    "message truncated reading {what} ({n} bytes at {start}, {} in the message)",
                    self.body.len()
                )
            })?;
        self.pos = end;
        Ok(&self.body[start..end])
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let b = self.take(N, N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(b);
        if self.big_endian {
            a.reverse();
        }
        Ok(a)
    }

    /// An `uint8` (or `char`, `byte`).
    pub fn u8(&mut self, what: &str) -> Result<u8> {
        Ok(self.take(1, 1, what)?[0])
    }

    /// A `bool` (one byte, nonzero is true).
    pub fn bool(&mut self, what: &str) -> Result<bool> {
        Ok(self.u8(what)? != 0)
    }

    /// A `uint32`.
    pub fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    /// An `int32`.
    pub fn i32(&mut self, what: &str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    /// A `float64`.
    pub fn f64(&mut self, what: &str) -> Result<f64> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    /// A `string` (UTF-8; invalid bytes are replaced).
    pub fn string(&mut self, what: &str) -> Result<String> {
        let n = self.u32(what)? as usize;
        if n == 0 {
            return Ok(String::new());
        }
        let b = self.take(n, 1, what)?;
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        Ok(String::from_utf8_lossy(b).into_owned())
    }

    /// The count of a sequence whose elements take at least `min_size` bytes each, checked
    /// against the bytes left.
    pub fn count(&mut self, min_size: usize, what: &str) -> Result<usize> {
        let n = self.u32(what)? as usize;
        let left = self.body.len().saturating_sub(self.pos);
        ensure!(
            n.saturating_mul(min_size.max(1)) <= left,
            "message truncated: {what} claims {n} elements, {left} bytes are left"
        );
        Ok(n)
    }

    /// A `uint8[]` sequence, borrowed.
    pub fn bytes(&mut self, what: &str) -> Result<&'a [u8]> {
        let n = self.count(1, what)?;
        self.take(n, 1, what)
    }

    /// A `float64[N]` fixed array.
    pub fn f64s<const N: usize>(&mut self, what: &str) -> Result<[f64; N]> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(what)?;
        }
        Ok(out)
    }

    /// A `float64[]` sequence.
    pub fn f64_seq(&mut self, what: &str) -> Result<Vec<f64>> {
        let n = self.count(8, what)?;
        (0..n).map(|_| self.f64(what)).collect()
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// `stamp` as nanoseconds since the epoch (`sec * 1e9 + nanosec`).
    pub stamp_ns: i64,
    /// `frame_id`.
    pub frame_id: String,
}

impl Header {
    /// Reads a header.
    pub fn read(c: &mut Cdr<'_>) -> Result<Self> {
        let sec = c.i32("header.stamp.sec")?;
        let nsec = c.u32("header.stamp.nanosec")?;
        let frame_id = c.string("header.frame_id")?;
        Ok(Self {
            stamp_ns: i64::from(sec) * 1_000_000_000 + i64::from(nsec),
            frame_id,
        })
    }
}

/// The header of any message that starts with one (all the sensor messages here).
pub fn read_header(data: &[u8]) -> Result<Header> {
    Header::read(&mut Cdr::new(data)?)
}

/// A decoded `sensor_msgs/PointCloud2`.
#[derive(Debug, Clone)]
pub struct PointCloud {
    /// The header.
    pub header: Header,
    /// `[x, y, z, intensity]` per kept point, metres and 0..1, in the cloud's order.
    pub points: Vec<[f32; 4]>,
    /// Ring per kept point, when the cloud has a ring field.
    pub rings: Option<Vec<u16>>,
    /// The field the intensity came from, if any.
    pub intensity_field: Option<String>,
    /// Points dropped for a non-finite coordinate.
    pub dropped_non_finite: usize,
    /// Set when the cloud has no intensity field and `--no-intensity` lets it through
    /// ([`crate::checks::intensity`]): what that costs, for a warning.
    pub no_intensity: Option<String>,
}

/// `sensor_msgs/PointField` datatypes: byte size of `INT8 = 1` .. `FLOAT64 = 8`.
fn datatype_size(t: u8) -> Option<usize> {
    match t {
        1 | 2 => Some(1),
        3 | 4 => Some(2),
        5..=7 => Some(4),
        8 => Some(8),
        _ => None,
    }
}

#[derive(Debug, Clone)]
struct Field {
    name: String,
    offset: usize,
    datatype: u8,
    count: u32,
}

impl Field {
    fn value(&self, point: &[u8], big: bool) -> f64 {
        let n = datatype_size(self.datatype).unwrap_or(1);
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(&point[self.offset..self.offset + n]);
        if big {
            b[..n].reverse();
        }
        match self.datatype {
            1 => f64::from(b[0] as i8),
            2 => f64::from(b[0]),
            3 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            4 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            5 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            6 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            7 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            _ => f64::from_le_bytes(b),
        }
    }
}

/// Decodes a `sensor_msgs/PointCloud2` (module doc).
pub fn read_point_cloud(data: &[u8]) -> Result<PointCloud> {
    let mut c = Cdr::new(data)?;
    let header = Header::read(&mut c)?;
    let height = c.u32("height")? as usize;
    let width = c.u32("width")? as usize;
    // A PointField is at least a 4-byte name length, 4-byte offset, 1-byte type, 4-byte count.
    let nf = c.count(13, "fields")?;
    let mut fields = Vec::with_capacity(nf);
    for _ in 0..nf {
        let name = c.string("fields[].name")?;
        let offset = c.u32("fields[].offset")? as usize;
        let datatype = c.u8("fields[].datatype")?;
        let count = c.u32("fields[].count")?;
        fields.push(Field {
            name,
            offset,
            datatype,
            count,
        });
    }
    crate::checks::point_fields(
        fields.iter().map(|f| (f.name.as_str(), f.count as usize)),
        "PointCloud2",
    )?;
    let big = c.bool("is_bigendian")?;
    let point_step = c.u32("point_step")? as usize;
    let row_step = c.u32("row_step")? as usize;
    let bytes = c.bytes("data")?;
    let names = || {
        fields
            .iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let find = |cands: &[&str]| {
        cands
            .iter()
            .find_map(|n| fields.iter().find(|f| f.name == *n))
    };
    let field = |n: &str| {
        find(&[n]).with_context(|| format!("PointCloud2 has no `{n}` field (fields: {})", names()))
    };
    let (fx, fy, fz) = (field("x")?, field("y")?, field("z")?);
    let fi = find(&["intensity", "reflectivity", "reflectance", "i"]);
    let no_intensity =
        crate::checks::intensity(fi.map(|f| f.name.as_str()), &names(), "PointCloud2")?;
    let fr = find(&["ring", "laser_id"]);
    for f in [Some(fx), Some(fy), Some(fz), fi, fr].into_iter().flatten() {
        let size = datatype_size(f.datatype).with_context(|| {
            format!(
                "PointCloud2 field `{}` has datatype {}, not one of sensor_msgs/PointField's 1..8",
                f.name, f.datatype
            )
        })?;
        ensure!(
            f.offset.checked_add(size).is_some_and(|e| e <= point_step),
            "PointCloud2 field `{}` ({size} bytes at offset {}) does not fit in point_step {point_step}",
            f.name,
            f.offset
        );
    }
    let n = height
        .checked_mul(width)
        .context("PointCloud2 height x width overflows")?;
    if n > 0 {
        ensure!(
            width
                .checked_mul(point_step)
                .is_some_and(|w| w <= row_step || height == 1),
            "PointCloud2 row_step {row_step} is shorter than width {width} x point_step {point_step}"
        );
        let need = (height - 1)
            .checked_mul(row_step)
            .and_then(|a| a.checked_add(width.checked_mul(point_step)?))
            .context("PointCloud2 size overflows")?;
        ensure!(
            bytes.len() >= need,
            "PointCloud2 data is {} bytes, {height} x {width} points of {point_step} bytes need {need} (truncated?)",
            bytes.len()
        );
    }
    let point = |r: usize, col: usize| {
        let s = r * row_step + col * point_step;
        &bytes[s..s + point_step]
    };
    let at = || (0..height).flat_map(|r| (0..width).map(move |col| (r, col)));
    let max_i = fi.map_or(0.0, |f| {
        at().map(|(r, col)| f.value(point(r, col), big))
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max)
    });
    let scale = if max_i > 255.0 {
        1.0 / max_i
    } else if max_i > 1.0 {
        1.0 / 255.0
    } else {
        1.0
    };
    let mut points = Vec::with_capacity(n);
    let mut rings = fr.map(|_| Vec::with_capacity(n));
    let mut dropped = 0;
    for (r, col) in at() {
        let p = point(r, col);
        let [x, y, z] = [fx, fy, fz].map(|f| f.value(p, big) as f32);
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            dropped += 1;
            continue;
        }
        let i = fi.map_or(0.0, |f| f.value(p, big) * scale);
        let i = if i.is_finite() {
            i.clamp(0.0, 1.0)
        } else {
            0.0
        };
        points.push([x, y, z, i as f32]);
        if let (Some(rs), Some(f)) = (rings.as_mut(), fr) {
            let v = f.value(p, big);
            ensure!(
                v.fract() == 0.0 && (0.0..=65535.0).contains(&v),
                "PointCloud2 point ({r}, {col}) has ring {v}, not an integer 0..65535"
            );
            rs.push(v as u16);
        }
    }
    Ok(PointCloud {
        header,
        points,
        rings,
        intensity_field: fi.map(|f| f.name.clone()),
        no_intensity,
        dropped_non_finite: dropped,
    })
}

/// A decoded image message.
#[derive(Debug, Clone)]
pub struct Image {
    /// The header.
    pub header: Header,
    /// The picture as RGB8.
    pub image: RgbImage,
}

/// Decodes a `sensor_msgs/Image` (module doc).
pub fn read_image(data: &[u8]) -> Result<Image> {
    let mut c = Cdr::new(data)?;
    let header = Header::read(&mut c)?;
    let height = c.u32("height")? as usize;
    let width = c.u32("width")? as usize;
    let encoding = c.string("encoding")?;
    let _big = c.u8("is_bigendian")?;
    let step = c.u32("step")? as usize;
    let bytes = c.bytes("data")?;
    let channels = match encoding.as_str() {
        "rgb8" | "bgr8" | "8UC3" => 3,
        "rgba8" | "bgra8" | "8UC4" => 4,
        "mono8" | "8UC1" => 1,
        e if e.starts_with("bayer") => bail!(
            "Image encoding {e} is a raw Bayer mosaic: record the debayered topic (image_proc's image_color or image_rect_color), or republish it as rgb8"
        ),
        e => bail!("Image encoding {e} is not supported (rgb8, bgr8, rgba8, bgra8, mono8)"),
    };
    ensure!(
        width > 0 && height > 0 && width.saturating_mul(height) <= MAX_PIXELS,
        "Image is {width} x {height} pixels"
    );
    ensure!(
        step >= width * channels,
        "Image step {step} is shorter than width {width} x {channels} bytes"
    );
    let need = (height - 1)
        .checked_mul(step)
        .and_then(|a| a.checked_add(width * channels))
        .context("Image size overflows")?;
    ensure!(
        bytes.len() >= need,
        "Image data is {} bytes, {width} x {height} {encoding} with step {step} needs {need} (truncated?)",
        bytes.len()
    );
    let bgr = encoding.starts_with("bgr");
    let mut out = Vec::with_capacity(3 * width * height);
    for v in 0..height {
        let row = &bytes[v * step..v * step + width * channels];
        for px in row.chunks_exact(channels) {
            match (channels, bgr) {
                (1, _) => out.extend_from_slice(&[px[0]; 3]),
                (_, true) => out.extend_from_slice(&[px[2], px[1], px[0]]),
                _ => out.extend_from_slice(&px[..3]),
            }
        }
    }
    Ok(Image {
        header,
        image: RgbImage {
            width,
            height,
            data: out,
        },
    })
}

/// Decodes a `sensor_msgs/CompressedImage` holding a JPEG or a PNG.
pub fn read_compressed_image(data: &[u8]) -> Result<Image> {
    let mut c = Cdr::new(data)?;
    let header = Header::read(&mut c)?;
    let format = c.string("format")?;
    let bytes = c.bytes("data")?;
    ensure!(
        !format.contains("compressedDepth"),
        "CompressedImage format `{format}` is a depth image, not a camera picture"
    );
    let kind = image::guess_format(bytes)
        .ok()
        .filter(|f| matches!(f, image::ImageFormat::Jpeg | image::ImageFormat::Png))
        .with_context(|| {
            format!("CompressedImage (format `{format}`) holds neither a JPEG nor a PNG")
        })?;
    if kind == image::ImageFormat::Jpeg {
        crate::checks::jpeg_complete(bytes, "CompressedImage")?;
    }
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(bytes), kind);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(1 << 15);
    limits.max_image_height = Some(1 << 15);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| anyhow::anyhow!("CompressedImage: cannot decode the {kind:?} ({e})"))?
        .to_rgb8();
    Ok(Image {
        header,
        image: RgbImage {
            width: img.width() as usize,
            height: img.height() as usize,
            data: img.into_raw(),
        },
    })
}

/// A decoded `sensor_msgs/CameraInfo`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// The header.
    pub header: Header,
    /// Image width and height the calibration is for, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `distortion_model` (`plumb_bob`, `rational_polynomial`, `equidistant`, ...).
    pub distortion_model: String,
    /// `D`.
    pub d: Vec<f64>,
    /// `K`, 3 x 3 row-major.
    pub k: [f64; 9],
    /// `P`, 3 x 4 row-major.
    pub p: [f64; 12],
    /// `binning_x`, `binning_y`.
    pub binning: [u32; 2],
}

/// Decodes a `sensor_msgs/CameraInfo`.
pub fn read_camera_info(data: &[u8]) -> Result<CameraInfo> {
    let mut c = Cdr::new(data)?;
    let header = Header::read(&mut c)?;
    let height = c.u32("height")?;
    let width = c.u32("width")?;
    let distortion_model = c.string("distortion_model")?;
    let d = c.f64_seq("d")?;
    let k = c.f64s::<9>("k")?;
    let _r = c.f64s::<9>("r")?;
    let p = c.f64s::<12>("p")?;
    let binning = [c.u32("binning_x")?, c.u32("binning_y")?];
    Ok(CameraInfo {
        header,
        width,
        height,
        distortion_model,
        d,
        k,
        p,
        binning,
    })
}

/// One `geometry_msgs/TransformStamped` of a `tf2_msgs/TFMessage`: the child frame's pose in the
/// parent frame, `p_parent = R(q) p_child + t`.
#[derive(Debug, Clone, PartialEq)]
pub struct TfEdge {
    /// `header.frame_id`.
    pub parent: String,
    /// `child_frame_id`.
    pub child: String,
    /// Translation, metres.
    pub translation: [f64; 3],
    /// Rotation quaternion `x, y, z, w`.
    pub rotation: [f64; 4],
}

/// Decodes a `tf2_msgs/TFMessage`.
pub fn read_tf(data: &[u8]) -> Result<Vec<TfEdge>> {
    let mut c = Cdr::new(data)?;
    // A TransformStamped is at least 8 (stamp) + 4 + 4 (strings) + 56 (seven float64) bytes.
    let n = c.count(72, "transforms")?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let h = Header::read(&mut c)?;
        let child = c.string("child_frame_id")?;
        let translation = c.f64s::<3>("transform.translation")?;
        let rotation = c.f64s::<4>("transform.rotation")?;
        out.push(TfEdge {
            parent: h.frame_id,
            child,
            translation,
            rotation,
        });
    }
    Ok(out)
}

/// A little-endian CDR writer (ROS 2's serialisation, encapsulation `00 01 00 00`), the
/// inverse of [`Cdr`] for the primitives the readers here take: for building messages in tests
/// and tools. Alignment is relative to the end of the encapsulation header, as in [`Cdr`].
#[derive(Debug, Clone)]
pub struct CdrWriter(pub Vec<u8>);

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// An empty little-endian message (the 4-byte encapsulation header only).
    pub fn new() -> Self {
        Self(vec![0, 1, 0, 0])
    }
    fn pad(&mut self, a: usize) {
        while !(self.0.len() - 4).is_multiple_of(a) {
            self.0.push(0);
        }
    }
    /// A `uint8`.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    /// A `uint32`, aligned to 4.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.pad(4);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A `float64`, aligned to 8.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.pad(8);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// A `string`: length with the terminating NUL, the bytes, NUL.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
        self
    }
    /// A `std_msgs/Header`: stamp (seconds, nanoseconds) and frame id.
    pub fn header(&mut self, sec: u32, nsec: u32, frame: &str) -> &mut Self {
        self.u32(sec).u32(nsec).string(frame)
    }
    /// A `uint8[]`: its length, then the bytes.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.0.extend_from_slice(b);
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 x 2 organised cloud: float32 x y z at 0, 4, 8, uint16 reflectivity at 16, uint16 ring
    /// at 18, point_step 24, row_step 52 (4 bytes of row padding); one point is NaN.
    fn cloud(big: bool) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.header(12, 500, "os_sensor").u32(2).u32(2).u32(5);
        for (name, off, dt) in [
            ("x", 0, 7),
            ("y", 4, 7),
            ("z", 8, 7),
            ("reflectivity", 16, 4),
            ("ring", 18, 4),
        ] {
            w.string(name).u32(off).u8(dt).u32(1);
        }
        w.u8(u8::from(big)).u32(24).u32(52);
        let mut data = vec![0u8; 52 * 2];
        let put = |data: &mut Vec<u8>, at: usize, b: &[u8]| {
            let mut b = b.to_vec();
            if big {
                b.reverse();
            }
            data[at..at + b.len()].copy_from_slice(&b);
        };
        for (i, (r, c)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
            let s = r * 52 + c * 24;
            let x = if i == 2 { f32::NAN } else { i as f32 + 0.5 };
            put(&mut data, s, &x.to_le_bytes());
            put(&mut data, s + 4, &(-(i as f32)).to_le_bytes());
            put(&mut data, s + 8, &2.0f32.to_le_bytes());
            put(&mut data, s + 16, &(1000 * i as u16 + 10).to_le_bytes());
            put(&mut data, s + 18, &(i as u16 * 3).to_le_bytes());
        }
        w.bytes(&data).u8(1);
        w.0
    }

    #[test]
    fn point_cloud_with_offsets_row_padding_and_both_byte_orders() {
        for big in [false, true] {
            let pc = read_point_cloud(&cloud(big)).unwrap();
            assert_eq!(pc.header.stamp_ns, 12_000_000_500);
            assert_eq!(pc.header.frame_id, "os_sensor");
            assert_eq!(pc.dropped_non_finite, 1);
            assert_eq!(pc.points.len(), 3);
            assert_eq!(pc.points[1][..3], [1.5, -1.0, 2.0]);
            assert_eq!(pc.points[2][..3], [3.5, -3.0, 2.0]);
            // uint16 reflectivity, maximum 3010 > 255: divided by the maximum.
            assert!((pc.points[2][3] - 1.0).abs() < 1e-6);
            assert!((pc.points[0][3] - 10.0 / 3010.0).abs() < 1e-6);
            assert_eq!(pc.rings, Some(vec![0, 3, 9]));
            assert_eq!(pc.intensity_field.as_deref(), Some("reflectivity"));
        }
    }

    #[test]
    fn point_cloud_errors_name_what_is_wrong() {
        let good = cloud(false);
        let err = |b: &[u8]| format!("{:#}", read_point_cloud(b).unwrap_err());
        // Cut inside the point data.
        assert!(err(&good[..good.len() - 20]).contains("truncated"));
        // No z field: rename "z" to "q".
        let mut b = good.clone();
        let at = b.windows(2).position(|w| w == b"z\0").unwrap();
        b[at] = b'q';
        assert!(err(&b).contains("no `z` field"), "{}", err(&b));
        // point_step 12 cannot hold the reflectivity at 16.
        let mut b = good.clone();
        let ps = b
            .windows(8)
            .position(|w| w == [24, 0, 0, 0, 52, 0, 0, 0])
            .unwrap();
        b[ps] = 12;
        assert!(
            err(&b).contains("does not fit in point_step"),
            "{}",
            err(&b)
        );
        assert!(err(&[0, 2, 0, 0, 1, 2, 3, 4]).contains("XCDR1"));
        assert!(err(&[0, 1]).contains("shorter"));
    }

    #[test]
    fn every_prefix_and_flipped_byte_is_an_error_or_a_cloud_never_a_panic() {
        let good = cloud(false);
        for n in 0..good.len() {
            let _ = read_point_cloud(&good[..n]);
        }
        let mut rng = eepnet_core::rng::SplitMix64::new(7);
        for _ in 0..3000 {
            let mut b = good.clone();
            for _ in 0..1 + rng.next_u64() % 4 {
                let i = (rng.next_u64() % b.len() as u64) as usize;
                b[i] = rng.next_u64() as u8;
            }
            let _ = read_point_cloud(&b);
            let _ = read_image(&b);
            let _ = read_camera_info(&b);
            let _ = read_tf(&b);
            let _ = read_compressed_image(&b);
        }
    }

    #[test]
    fn images_bgr_mono_and_step_padding() {
        let mut w = CdrWriter::new();
        w.header(1, 2, "cam")
            .u32(2)
            .u32(2)
            .string("bgr8")
            .u8(0)
            .u32(8);
        w.bytes(&[1, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9, 10, 11, 12, 0, 0]);
        let im = read_image(&w.0).unwrap();
        assert_eq!(
            im.image.data,
            [3, 2, 1, 6, 5, 4, 9, 8, 7, 12, 11, 10].to_vec()
        );
        let mut w = CdrWriter::new();
        w.header(1, 2, "cam")
            .u32(1)
            .u32(2)
            .string("mono8")
            .u8(0)
            .u32(2);
        w.bytes(&[9, 200]);
        assert_eq!(
            read_image(&w.0).unwrap().image.data,
            vec![9, 9, 9, 200, 200, 200]
        );
        let mut w = CdrWriter::new();
        w.header(1, 2, "cam")
            .u32(2)
            .u32(2)
            .string("bayer_rggb8")
            .u8(0)
            .u32(2);
        w.bytes(&[0; 4]);
        assert!(format!("{:#}", read_image(&w.0).unwrap_err()).contains("debayered"));
    }

    #[test]
    fn camera_info_and_tf() {
        let mut w = CdrWriter::new();
        w.header(3, 0, "cam").u32(480).u32(640).string("plumb_bob");
        w.u32(5);
        for d in [-0.1, 0.01, 0.0, 0.0, 0.0] {
            w.f64(d);
        }
        for v in [500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, 0.0, 1.0] {
            w.f64(v);
        }
        for _ in 0..9 {
            w.f64(0.0);
        }
        for _ in 0..12 {
            w.f64(1.0);
        }
        w.u32(1).u32(1);
        for _ in 0..4 {
            w.u32(0);
        }
        w.u8(0);
        let ci = read_camera_info(&w.0).unwrap();
        assert_eq!((ci.width, ci.height), (640, 480));
        assert_eq!(ci.distortion_model, "plumb_bob");
        assert_eq!(ci.d, vec![-0.1, 0.01, 0.0, 0.0, 0.0]);
        assert_eq!(ci.k[4], 510.0);
        let mut w = CdrWriter::new();
        w.u32(1).header(0, 0, "base").string("velo");
        for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
            w.f64(v);
        }
        let tf = read_tf(&w.0).unwrap();
        assert_eq!(tf[0].parent, "base");
        assert_eq!(tf[0].child, "velo");
        assert_eq!(tf[0].translation, [1.0, 2.0, 3.0]);
        assert_eq!(tf[0].rotation[3], 1.0);
    }
}
