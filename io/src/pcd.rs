//! PCD point clouds (the Point Cloud Library's format, v0.6 / v0.7): `DATA ascii`, `binary` and
//! `binary_compressed` (LZF, decoded by [`lzf_decompress`]).
//!
//! - Header: `FIELDS`, `SIZE`, `TYPE` (`F` float, `U` unsigned, `I` signed), `COUNT`, `WIDTH`,
//!   `HEIGHT`, `POINTS`, `DATA`. Fields `x y z` are required; the intensity is the first of
//!   `intensity`, `reflectance`, `i` present (a file with none is refused unless
//!   `--no-intensity`, then 0: [`crate::checks`], which also refuses a field twice or with
//!   `COUNT 0`); the ring is `ring`, `laser_id` or `line` when present.
//! - `binary` stores the points one after the other (row-major); `binary_compressed` stores the
//!   LZF-compressed data field by field (column-major), preceded by two little-endian `u32`:
//!   compressed and uncompressed size.
//! - Intensity is brought to KITTI's 0..1 range: divided by 255 when its maximum is above 1 and
//!   at most 255 (8-bit drivers), by its maximum when above 255, left as is otherwise.
//! - Points with a non-finite coordinate (organised clouds mark no-returns with NaN) are dropped;
//!   how many is returned so the caller can say so.
//!
//! **Bounds**, checked on the header before anything is allocated, with checked arithmetic: at
//! most [`MAX_POINTS`] points; `POINTS` must equal `WIDTH x HEIGHT` when all three are given (a
//! file that says fewer is not cut short silently); `COUNT` at most [`MAX_COUNT`] and a point
//! record at most [`MAX_RECORD_BYTES`]; `POINTS x record` must fit the data (binary) or equal
//! the decompressed size (binary_compressed), itself at most [`MAX_FILE_BYTES`]. The file is
//! read only when it is a regular file of at most [`MAX_FILE_BYTES`] ([`crate::files`]).

use anyhow::{bail, ensure, Context, Result};
use std::path::Path;

/// Most points a PCD file may declare (2 Mi: 14 times the pipeline's 150 k, room for organised
/// clouds whose no-returns are dropped).
pub const MAX_POINTS: usize = 1 << 21;
/// Largest `COUNT` of one field.
pub const MAX_COUNT: usize = 4096;
/// Largest point record (the sum of `SIZE x COUNT` over the fields), bytes.
pub const MAX_RECORD_BYTES: usize = 1 << 16;
/// Largest PCD file read, and largest decompressed data, bytes (256 MiB).
pub const MAX_FILE_BYTES: usize = 256 << 20;

/// A sweep read from a PCD file.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdSweep {
    /// `[x, y, z, intensity]` per kept point, metres and 0..1.
    pub points: Vec<[f32; 4]>,
    /// Ring per kept point, when the file has a ring field.
    pub rings: Option<Vec<u16>>,
    /// Points dropped for a non-finite coordinate.
    pub dropped_non_finite: usize,
    /// Set when the file has no intensity field and `--no-intensity` lets it through
    /// ([`crate::checks::intensity`]): what that costs, for a warning.
    pub no_intensity: Option<String>,
}

/// Decompresses LZF (liblzf's format, as PCL writes it) into exactly `expected` bytes.
///
/// A control byte `c < 32` starts a literal run of `c + 1` bytes; otherwise the top three bits
/// are a length `l` (7 means: add the next byte) and the low five bits with the next byte an
/// offset `o`: copy `l + 2` bytes starting `o + 1` bytes back in the output (overlap allowed).
pub fn lzf_decompress(input: &[u8], expected: usize) -> Result<Vec<u8>> {
    // A 3-byte back-reference yields at most 264 bytes: reserve no more than the input can make.
    let mut out = Vec::with_capacity(expected.min(input.len().saturating_mul(90)));
    let mut ip = 0usize;
    while ip < input.len() {
        let ctrl = usize::from(input[ip]);
        ip += 1;
        if ctrl < 32 {
            let n = ctrl + 1;
            ensure!(
                n <= input.len() - ip,
                "LZF literal run past the end of the data"
            );
            ensure!(
                n <= expected - out.len(),
                "LZF data decompresses to more than the {expected} bytes the header gives"
            );
            out.extend_from_slice(&input[ip..ip + n]);
            ip += n;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                ensure!(
                    ip < input.len(),
                    "LZF back-reference past the end of the data"
                );
                len += usize::from(input[ip]);
                ip += 1;
            }
            ensure!(
                ip < input.len(),
                "LZF back-reference past the end of the data"
            );
            let back = ((ctrl & 0x1f) << 8) + usize::from(input[ip]) + 1;
            ip += 1;
            ensure!(
                back <= out.len(),
                "LZF back-reference before the start of the output"
            );
            let n = len + 2;
            ensure!(
                n <= expected - out.len(),
                "LZF data decompresses to more than the {expected} bytes the header gives"
            );
            let start = out.len() - back;
            for k in 0..n {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    ensure!(
        out.len() == expected,
        "LZF data decompresses to {} bytes, the header gives {expected}",
        out.len()
    );
    Ok(out)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    F,
    U,
    I,
}

#[derive(Debug, Clone)]
struct Field {
    name: String,
    size: usize,
    kind: Kind,
    count: usize,
}

impl Field {
    /// `SIZE x COUNT`; at most `8 x MAX_COUNT` (checked in `parse_header`).
    fn bytes(&self) -> usize {
        self.size * self.count
    }

    /// The first element of this field at `b` (little-endian).
    fn value(&self, b: &[u8]) -> f64 {
        let a = |n: usize| -> [u8; 8] {
            let mut x = [0u8; 8];
            x[..n].copy_from_slice(&b[..n]);
            x
        };
        match (self.kind, self.size) {
            (Kind::F, 4) => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            (Kind::F, _) => f64::from_le_bytes(a(8)),
            (Kind::U, n) => u64::from_le_bytes(a(n)) as f64,
            (Kind::I, n) => {
                let v = u64::from_le_bytes(a(n));
                let shift = 64 - 8 * n as u32;
                (((v << shift) as i64) >> shift) as f64
            }
        }
    }
}

#[derive(Debug)]
struct Header {
    fields: Vec<Field>,
    points: usize,
    data: String,
}

fn parse_header(bytes: &[u8]) -> Result<(Header, usize)> {
    let mut pos = 0usize;
    let mut kv: Vec<(String, Vec<String>)> = Vec::new();
    loop {
        ensure!(pos < bytes.len(), "header ends before its DATA line");
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |e| pos + e);
        let line = std::str::from_utf8(&bytes[pos..end])
            .map_err(|_| anyhow::anyhow!("header line is not text (not a PCD file?)"))?
            .trim();
        pos = (end + 1).min(bytes.len());
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let key = it.next().unwrap_or_default().to_ascii_uppercase();
        let vals: Vec<String> = it.map(String::from).collect();
        let done = key == "DATA";
        kv.push((key, vals));
        if done {
            break;
        }
        ensure!(
            kv.len() < 64,
            "no DATA line in the header (not a PCD file?)"
        );
    }
    let get = |k: &str| -> Result<&Vec<String>> {
        kv.iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v)
            .with_context(|| format!("header has no {k} line"))
    };
    let names = get("FIELDS")?;
    let sizes = get("SIZE")?;
    let types = get("TYPE")?;
    let counts = match get("COUNT") {
        Ok(c) => c.clone(),
        Err(_) => vec!["1".into(); names.len()],
    };
    ensure!(
        sizes.len() == names.len() && types.len() == names.len() && counts.len() == names.len(),
        "FIELDS, SIZE, TYPE and COUNT have different lengths"
    );
    crate::checks::point_fields(
        names
            .iter()
            .zip(&counts)
            .map(|(n, c)| (n.as_str(), c.parse().unwrap_or(1))),
        "PCD header",
    )?;
    let mut fields = Vec::new();
    for i in 0..names.len() {
        let size: usize = sizes[i]
            .parse()
            .with_context(|| format!("SIZE {}: not a number", sizes[i]))?;
        let count: usize = counts[i]
            .parse()
            .with_context(|| format!("COUNT {}: not a number", counts[i]))?;
        let kind = match types[i].as_str() {
            "F" if size == 4 || size == 8 => Kind::F,
            "U" if matches!(size, 1 | 2 | 4 | 8) => Kind::U,
            "I" if matches!(size, 1 | 2 | 4 | 8) => Kind::I,
            t => bail!("field {}: unsupported TYPE {t} with SIZE {size}", names[i]),
        };
        ensure!(count >= 1, "field {}: COUNT 0", names[i]);
        ensure!(
            count <= MAX_COUNT,
            "field {}: COUNT {count}, more than the {MAX_COUNT} this reader takes",
            names[i]
        );
        fields.push(Field {
            name: names[i].to_ascii_lowercase(),
            size,
            kind,
            count,
        });
    }
    let num = |k: &str| -> Result<usize> {
        get(k)?
            .first()
            .with_context(|| format!("{k} has no value"))?
            .parse()
            .with_context(|| format!("{k}: not a number"))
    };
    let present = |k: &str| kv.iter().any(|(key, _)| key == k);
    let grid = if present("WIDTH") || present("HEIGHT") {
        let (w, h) = (num("WIDTH")?, num("HEIGHT")?);
        Some(
            w.checked_mul(h)
                .with_context(|| format!("WIDTH {w} x HEIGHT {h} overflows"))?,
        )
    } else {
        None
    };
    let points = match (present("POINTS"), grid) {
        (true, g) => {
            let p = num("POINTS")?;
            if let Some(g) = g {
                ensure!(
                    p == g,
                    "POINTS {p} differs from WIDTH x HEIGHT = {g} (a truncated or inconsistent header)"
                );
            }
            p
        }
        (false, Some(g)) => g,
        (false, None) => bail!("header has no POINTS line and no WIDTH and HEIGHT"),
    };
    ensure!(
        points <= MAX_POINTS,
        "POINTS {points}, more than the {MAX_POINTS} this reader takes"
    );
    let record = fields
        .iter()
        .try_fold(0usize, |acc, f| acc.checked_add(f.bytes()))
        .filter(|&r| r <= MAX_RECORD_BYTES)
        .with_context(|| {
            format!("a point record over {MAX_RECORD_BYTES} bytes (SIZE x COUNT summed)")
        })?;
    ensure!(
        points
            .checked_mul(record)
            .is_some_and(|b| b <= MAX_FILE_BYTES),
        "{points} points of {record} bytes exceed the {MAX_FILE_BYTES} bytes this reader takes"
    );
    let data = get("DATA")?
        .first()
        .context("DATA has no value")?
        .to_ascii_lowercase();
    Ok((
        Header {
            fields,
            points,
            data,
        },
        pos,
    ))
}

/// Parses a PCD file's bytes (see the module doc).
pub fn parse_pcd(bytes: &[u8]) -> Result<PcdSweep> {
    let (h, body_at) = parse_header(bytes)?;
    let find = |names: &[&str]| {
        names
            .iter()
            .find_map(|n| h.fields.iter().position(|f| f.name == *n))
    };
    let xi = find(&["x"]).context("no x field")?;
    let yi = find(&["y"]).context("no y field")?;
    let zi = find(&["z"]).context("no z field")?;
    let ii = find(&["intensity", "reflectance", "i"]);
    let field_names = || {
        h.fields
            .iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let no_intensity = crate::checks::intensity(
        ii.map(|i| h.fields[i].name.as_str()),
        &field_names(),
        "the PCD sweep",
    )?;
    let ri = find(&["ring", "laser_id", "line"]);
    let n = h.points;
    let body = &bytes[body_at..];
    // Bounded in parse_header: n * record <= MAX_FILE_BYTES, no overflow below.
    let record: usize = h.fields.iter().map(Field::bytes).sum();
    // values[f][p]: field f of point p, as f64.
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); h.fields.len()];
    let wanted: Vec<usize> = [Some(xi), Some(yi), Some(zi), ii, ri]
        .into_iter()
        .flatten()
        .collect();
    match h.data.as_str() {
        "ascii" => {
            let text = std::str::from_utf8(body).context("ascii data is not text")?;
            let mut lines = text.lines().filter(|l| !l.trim().is_empty());
            for p in 0..n {
                let line = lines.next().with_context(|| {
                    format!("ascii data ends after {p} of {n} points (truncated?)")
                })?;
                let tok: Vec<&str> = line.split_whitespace().collect();
                let mut col = 0usize;
                for (fi, f) in h.fields.iter().enumerate() {
                    let t = tok.get(col).with_context(|| {
                        format!("point {p}: {} values, expected more", tok.len())
                    })?;
                    if wanted.contains(&fi) {
                        let v: f64 = t.parse().with_context(|| {
                            format!("point {p}: field {} is not a number: {t}", f.name)
                        })?;
                        values[fi].push(v);
                    }
                    col += f.count;
                }
            }
        }
        "binary" => {
            ensure!(
                body.len() >= n * record,
                "binary data holds {} bytes, {n} points of {record} bytes need {} (truncated?)",
                body.len(),
                n * record
            );
            let mut off = 0usize;
            let offsets: Vec<usize> = h
                .fields
                .iter()
                .map(|f| {
                    let o = off;
                    off += f.bytes();
                    o
                })
                .collect();
            for p in 0..n {
                let rec = &body[p * record..(p + 1) * record];
                for &fi in &wanted {
                    values[fi].push(h.fields[fi].value(&rec[offsets[fi]..]));
                }
            }
        }
        "binary_compressed" => {
            ensure!(
                body.len() >= 8,
                "binary_compressed data has no size words (truncated?)"
            );
            let csize = u32::from_le_bytes([body[0], body[1], body[2], body[3]]) as usize;
            let usize_ = u32::from_le_bytes([body[4], body[5], body[6], body[7]]) as usize;
            ensure!(
                body.len() - 8 >= csize,
                "binary_compressed data holds {} bytes, the header gives {csize} (truncated?)",
                body.len() - 8
            );
            ensure!(
                usize_ == n * record,
                "binary_compressed data decompresses to {usize_} bytes, {n} points of {record} bytes need {}",
                n * record
            );
            let raw = lzf_decompress(&body[8..8 + csize], usize_)?;
            let mut off = 0usize;
            for (fi, f) in h.fields.iter().enumerate() {
                let col = &raw[off..off + n * f.bytes()];
                if wanted.contains(&fi) {
                    values[fi] = col.chunks_exact(f.bytes()).map(|c| f.value(c)).collect();
                }
                off += n * f.bytes();
            }
        }
        other => bail!("DATA {other}: expected ascii, binary or binary_compressed"),
    }
    let max_i = ii.map_or(0.0, |i| {
        values[i]
            .iter()
            .copied()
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
    let kept = values[xi].len();
    let mut points = Vec::with_capacity(kept);
    let mut rings = ri.map(|_| Vec::with_capacity(kept));
    let mut dropped = 0usize;
    let xyz = values[xi].iter().zip(&values[yi]).zip(&values[zi]);
    for (p, ((&x, &y), &z)) in xyz.enumerate() {
        let (x32, y32, z32) = (x as f32, y as f32, z as f32);
        if !(x32.is_finite() && y32.is_finite() && z32.is_finite()) {
            dropped += 1;
            continue;
        }
        let i = ii.map_or(0.0, |i| values[i][p] * scale);
        let i = if i.is_finite() {
            i.clamp(0.0, 1.0)
        } else {
            0.0
        };
        points.push([x32, y32, z32, i as f32]);
        if let (Some(r), Some(ri)) = (rings.as_mut(), ri) {
            let v = values[ri][p];
            ensure!(
                v.is_finite() && (0.0..=f64::from(u16::MAX)).contains(&v) && v.fract() == 0.0,
                "point {p}: ring {v} is not a laser number"
            );
            r.push(v as u16);
        }
    }
    Ok(PcdSweep {
        points,
        rings,
        dropped_non_finite: dropped,
        no_intensity,
    })
}

/// Reads and parses a PCD file (a regular file of at most [`MAX_FILE_BYTES`]); errors name the
/// file.
pub fn read_pcd(path: &Path) -> Result<PcdSweep> {
    let bytes = crate::files::read_capped(path, MAX_FILE_BYTES as u64, "PCD")?;
    parse_pcd(&bytes).with_context(|| format!("{}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "VERSION 0.7\nFIELDS x y z intensity ring\nSIZE 4 4 4 4 2\n\
        TYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n";

    fn pts() -> [([f32; 4], u16); 2] {
        [([1.0, 2.0, 3.0, 100.0], 5), ([-4.0, 0.5, -1.0, 200.0], 63)]
    }

    fn expect(s: &PcdSweep) {
        assert_eq!(s.points.len(), 2);
        assert_eq!(s.points[0][..3], [1.0, 2.0, 3.0]);
        assert!((s.points[1][3] - 200.0 / 255.0).abs() < 1e-6);
        assert_eq!(s.rings.as_deref(), Some(&[5u16, 63][..]));
    }

    #[test]
    fn ascii_and_binary() {
        let mut a = format!("{HEAD}DATA ascii\n");
        for (p, r) in pts() {
            a += &format!("{} {} {} {} {r}\n", p[0], p[1], p[2], p[3]);
        }
        expect(&parse_pcd(a.as_bytes()).unwrap());
        let mut b = format!("{HEAD}DATA binary\n").into_bytes();
        for (p, r) in pts() {
            p.iter().for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
            b.extend_from_slice(&r.to_le_bytes());
        }
        expect(&parse_pcd(&b).unwrap());
        assert!(parse_pcd(&b[..b.len() - 3]).is_err());
        assert!(parse_pcd(b"\x89PNG\r\n\x1a\n").is_err());
    }

    #[test]
    fn compressed_with_literals_and_back_references() {
        // Column-major body, LZF-coded as literals plus one overlapping back-reference.
        let mut raw = Vec::new();
        for f in 0..4 {
            for (p, _) in pts() {
                raw.extend_from_slice(&p[f].to_le_bytes());
            }
        }
        for (_, r) in pts() {
            raw.extend_from_slice(&r.to_le_bytes());
        }
        let mut lzf = Vec::new();
        for chunk in raw.chunks(32) {
            lzf.push((chunk.len() - 1) as u8);
            lzf.extend_from_slice(chunk);
        }
        assert_eq!(lzf_decompress(&lzf, raw.len()).unwrap(), raw);
        // "ab" then copy 6 bytes from 2 back: "abababab".
        let r = lzf_decompress(&[1, b'a', b'b', (4 << 5), 1], 8).unwrap();
        assert_eq!(r, b"abababab");
        assert!(lzf_decompress(&[1, b'a', b'b', (4 << 5), 9], 8).is_err());
        let mut f = format!("{HEAD}DATA binary_compressed\n").into_bytes();
        f.extend_from_slice(&(lzf.len() as u32).to_le_bytes());
        f.extend_from_slice(&(raw.len() as u32).to_le_bytes());
        f.extend_from_slice(&lzf);
        expect(&parse_pcd(&f).unwrap());
        assert!(parse_pcd(&f[..f.len() - 5]).is_err());
    }

    #[test]
    fn non_finite_points_are_dropped_and_counted() {
        let a = format!("{HEAD}DATA ascii\n1 2 3 0.5 1\nnan 0 0 0.5 2\n");
        let s = parse_pcd(a.as_bytes()).unwrap();
        assert_eq!((s.points.len(), s.dropped_non_finite), (1, 1));
    }
}
