//! A minimal `.npz` writer: a zip archive of `.npy` arrays (NumPy format version 1.0,
//! little-endian, C order), deflate-compressed, readable with `numpy.load` and nothing else.
//!
//! The archive is written to `PATH.partial` and renamed into place only once complete, so an
//! interrupted run never leaves a half-written shard under the final name.

use anyhow::Result;
use std::io::Write;
use std::path::Path;

/// One array: NumPy dtype string, shape and little-endian bytes.
#[derive(Debug, Clone)]
pub struct NpyArray {
    /// NumPy `descr`, e.g. `<f4`, `<i4`, `<u2`, `|u1`, `<f8`.
    pub descr: &'static str,
    /// Shape, C order.
    pub shape: Vec<usize>,
    /// `product(shape) * itemsize` bytes, little-endian.
    pub data: Vec<u8>,
}

/// Element types the writer knows.
pub trait NpyElement: Copy {
    /// NumPy `descr`.
    const DESCR: &'static str;
    /// Appends the little-endian bytes of `self`.
    fn put(self, out: &mut Vec<u8>);
}

macro_rules! npy_element {
    ($t:ty, $d:expr) => {
        impl NpyElement for $t {
            const DESCR: &'static str = $d;
            fn put(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    };
}
npy_element!(f32, "<f4");
npy_element!(f64, "<f8");
npy_element!(i32, "<i4");
npy_element!(u16, "<u2");
npy_element!(u8, "|u1");
npy_element!(u64, "<u8");

impl NpyArray {
    /// An array of `shape` from its elements in C order.
    pub fn new<T: NpyElement>(shape: &[usize], values: impl IntoIterator<Item = T>) -> Self {
        let n: usize = shape.iter().product();
        let mut data = Vec::with_capacity(n * std::mem::size_of::<T>());
        values.into_iter().for_each(|v| v.put(&mut data));
        debug_assert_eq!(data.len(), n * std::mem::size_of::<T>());
        Self {
            descr: T::DESCR,
            shape: shape.to_vec(),
            data,
        }
    }

    /// The `.npy` header (magic, version 1.0, padded dict) for this array.
    fn header(&self) -> Vec<u8> {
        let shape = match self.shape.len() {
            1 => format!("({},)", self.shape[0]),
            _ => format!(
                "({})",
                self.shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut dict = format!(
            "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
            self.descr, shape
        );
        // magic (6) + version (2) + length (2) + dict + '\n' is a multiple of 64.
        while (10 + dict.len() + 1) % 64 != 0 {
            dict.push(' ');
        }
        dict.push('\n');
        let mut h = b"\x93NUMPY\x01\x00".to_vec();
        h.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        h.extend_from_slice(dict.as_bytes());
        h
    }
}

/// Writes `arrays` (name, array) as `path` (an `.npz`), atomically.
pub fn write_npz(path: &Path, arrays: &[(&str, NpyArray)]) -> Result<()> {
    // Registered with the output writer: removed on any error, and on SIGINT / SIGTERM.
    let guard = eepnet_io::output::TempGuard::new(path.with_extension("npz.partial"));
    let partial = guard.path().to_path_buf();
    let r = (|| -> Result<()> {
        let file = std::fs::File::create(&partial)?;
        let mut zip = zip::ZipWriter::new(std::io::BufWriter::new(file));
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            .compression_level(Some(3))
            .large_file(true)
            .last_modified_time(zip::DateTime::default());
        for (name, a) in arrays {
            zip.start_file(format!("{name}.npy"), opts)?;
            zip.write_all(&a.header())?;
            zip.write_all(&a.data)?;
        }
        let mut w = zip.finish()?;
        w.flush()?;
        w.get_ref().sync_data()?;
        drop(w);
        guard.rename_to(path)?;
        Ok(())
    })();
    // Complete or absent: on an error the guard has removed the partial shard.
    r.map_err(|e| e.context(format!("writing {}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_padded_to_64_and_parses_back() {
        let a = NpyArray::new(&[2, 3], [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let h = a.header();
        assert_eq!(h.len() % 64, 0);
        assert_eq!(&h[..8], b"\x93NUMPY\x01\x00");
        let text = std::str::from_utf8(&h[10..]).unwrap();
        assert!(text.contains("'shape': (2, 3)"), "{text}");
        assert!(text.ends_with('\n'));
        assert_eq!(a.data.len(), 24);
        let v = NpyArray::new(&[4], [7i32, 8, 9, 10]);
        assert!(std::str::from_utf8(&v.header()[10..])
            .unwrap()
            .contains("(4,)"));
    }

    #[test]
    fn archive_holds_every_array() {
        let dir = std::env::temp_dir().join(format!("eepnet-npz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.npz");
        write_npz(
            &p,
            &[
                ("a", NpyArray::new(&[3], [1u8, 2, 3])),
                ("b", NpyArray::new(&[1, 2], [0.5f64, -1.0])),
            ],
        )
        .unwrap();
        let mut z = zip::ZipArchive::new(std::fs::File::open(&p).unwrap()).unwrap();
        let names: Vec<String> = z.file_names().map(|n| n.unwrap().to_string()).collect();
        assert_eq!(names, ["a.npy", "b.npy"]);
        let mut buf = Vec::new();
        std::io::Read::read_to_end(&mut z.by_name("a.npy").unwrap(), &mut buf).unwrap();
        assert_eq!(&buf[buf.len() - 3..], &[1, 2, 3]);
        assert!(!dir.join("t.npz.partial").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
