//! The matching layer's inputs as one file: what `eepnet match-bench --input` reads and
//! `--write-input` / `eepnet register --dump-matching` write, so that the layer can be timed
//! and compared (`bench/matching_vs_numpy.py`) on a real frame's descriptors as well as on
//! generated ones.
//!
//! Little endian: `u32 n_r, u32 n_c, u32 dim`, then `f32` weights (`weights_len(dim)` of them,
//! in the layout documented at `eepnet_core::matching::weights_len`), then `d_r` (`n_r x dim`,
//! row-major), then `d_c` (`n_c x dim`).

use std::path::Path;

use anyhow::{bail, Context, Result};
use eepnet_core::matching::weights_len;

use super::files::{read_capped, write_atomic};

/// Widest descriptor a file may declare (the models' metadata allows the same).
pub const MAX_DIM: usize = 1024;

/// One input set of the matching layer.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchingInput {
    /// Reflectance descriptors.
    pub n_r: usize,
    /// Camera descriptors.
    pub n_c: usize,
    /// Descriptor width `C`.
    pub dim: usize,
    /// The layer's weights (`weights_len(dim)`).
    pub weights: Vec<f32>,
    /// `n_r x dim`, row-major.
    pub d_r: Vec<f32>,
    /// `n_c x dim`, row-major.
    pub d_c: Vec<f32>,
}

impl MatchingInput {
    /// Reads a file in the format above (regular files only, at most 1 GiB; 3000 x 3000 x 64
    /// inputs are about 1.6 MB), with an error naming the file when its length does not fit
    /// its header.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = read_capped(path, 1 << 30, "matching input")?;
        let word = |i: usize| -> Result<u32> {
            let b = bytes
                .get(4 * i..4 * i + 4)
                .with_context(|| format!("{}: truncated in its header", path.display()))?;
            Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        };
        let (n_r, n_c, dim) = (word(0)? as usize, word(1)? as usize, word(2)? as usize);
        if dim == 0 || dim > MAX_DIM {
            bail!(
                "{}: descriptor width {dim} in the header (1 to {MAX_DIM})",
                path.display()
            );
        }
        let nw = weights_len(dim);
        let total = n_r
            .checked_add(n_c)
            .and_then(|n| n.checked_mul(dim))
            .and_then(|d| d.checked_add(3 + nw))
            .and_then(|t| t.checked_mul(4));
        if total != Some(bytes.len()) {
            bail!(
                "{}: {} bytes, which does not fit n_r={n_r} n_c={n_c} dim={dim}",
                path.display(),
                bytes.len()
            );
        }
        let floats: Vec<f32> = bytes[12..]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let (weights, rest) = floats.split_at(nw);
        let (d_r, d_c) = rest.split_at(n_r * dim);
        Ok(Self {
            n_r,
            n_c,
            dim,
            weights: weights.to_vec(),
            d_r: d_r.to_vec(),
            d_c: d_c.to_vec(),
        })
    }

    /// Writes the file (whole or not at all: a temporary beside it, then renamed).
    pub fn write(&self, path: &Path) -> Result<()> {
        if self.weights.len() != weights_len(self.dim)
            || self.d_r.len() != self.n_r * self.dim
            || self.d_c.len() != self.n_c * self.dim
        {
            bail!("matching input: lengths do not fit n_r, n_c and dim");
        }
        let floats = self.weights.len() + self.d_r.len() + self.d_c.len();
        let mut bytes = Vec::with_capacity(4 * (3 + floats));
        for v in [self.n_r, self.n_c, self.dim] {
            bytes.extend_from_slice(&u32::try_from(v)?.to_le_bytes());
        }
        for v in self.weights.iter().chain(&self.d_r).chain(&self.d_c) {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        write_atomic(path, &bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_input_reads_back_and_a_cut_one_is_refused() {
        let dir = std::env::temp_dir().join(format!("eepnet-mi-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("in.bin");
        let x = MatchingInput {
            n_r: 3,
            n_c: 2,
            dim: 2,
            weights: (0..weights_len(2)).map(|i| i as f32 * 0.5).collect(),
            d_r: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            d_c: vec![-1.0, -2.0, -3.0, -4.0],
        };
        x.write(&path).unwrap();
        assert_eq!(MatchingInput::read(&path).unwrap(), x);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
        let e = MatchingInput::read(&path).unwrap_err().to_string();
        assert!(e.contains("does not fit"), "{e}");
        std::fs::write(&path, &bytes[..6]).unwrap();
        let e = MatchingInput::read(&path).unwrap_err().to_string();
        assert!(e.contains("header"), "{e}");
        let bad = MatchingInput {
            d_c: vec![0.0; 3],
            ..x
        };
        assert!(bad.write(&path).is_err());
        // Hostile headers: a zero or huge width, counts whose sizes overflow.
        for (n_r, n_c, dim) in [
            (0u32, 0u32, 0u32),
            (4, 4, u32::MAX),
            (u32::MAX, u32::MAX, 1024),
        ] {
            let mut h = Vec::new();
            for v in [n_r, n_c, dim] {
                h.extend_from_slice(&v.to_le_bytes());
            }
            h.extend_from_slice(&[0u8; 8]);
            std::fs::write(&path, &h).unwrap();
            assert!(MatchingInput::read(&path).is_err(), "{n_r} {n_c} {dim}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
