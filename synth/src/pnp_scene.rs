//! Generated 3D-2D correspondence sets with a known pose, and the binary file format that carries
//! identical sets between `bench/pnp_vs_opencv.py` and `eepnet pnp-bench`.
//!
//! A generated set looks like the matches EEPNet hands to RANSAC on KITTI: `n` candidate matches
//! over a 1242 x 375 image with KITTI's P2 intrinsics, depths uniform in 2 to 80 m, a share of
//! inliers with Gaussian pixel noise, the rest pixels uniform over the image, and a pose with any
//! yaw, modest roll and pitch and up to 10 m offsets (the paper's perturbation range).
//!
//! File format `EPNPSET1` (little-endian): magic `b"EPNPSET1"`, `u32` set count; per set:
//! `u32 n`, `f64 fx fy cx cy`, `f64[12]` ground-truth `[R | t]` row-major (LiDAR to camera),
//! then `n` records of `f64 x y z u v`.

use std::io::{self, Read, Write};

use anyhow::{bail, ensure, Context, Result};
use eepnet_core::rng::SplitMix64;
use eepnet_core::{Correspondence, Intrinsics, Pose};
use nalgebra::Vector3;

/// Image width of the generated camera, pixels (KITTI).
pub const IMAGE_W: f64 = 1242.0;
/// Image height of the generated camera, pixels (KITTI).
pub const IMAGE_H: f64 = 375.0;
const MAGIC: &[u8; 8] = b"EPNPSET1";
/// Largest set a file may declare (guards against a corrupt count).
const MAX_SET: u32 = 10_000_000;

/// KITTI's left colour camera (P2 of the object benchmark, sequence 00 calibration).
pub fn kitti_intrinsics() -> Intrinsics {
    Intrinsics::new(721.5377, 721.5377, 609.5593, 172.854)
}

/// One correspondence set with its ground truth.
#[derive(Debug, Clone)]
pub struct PnpSet {
    /// Camera intrinsics, pixels.
    pub intrinsics: Intrinsics,
    /// The true LiDAR-to-camera pose.
    pub gt: Pose,
    /// The candidate matches.
    pub corr: Vec<Correspondence>,
    /// Which matches are true (generator knowledge; not stored in files).
    pub is_inlier: Vec<bool>,
}

/// What to generate.
#[derive(Debug, Clone, Copy)]
pub struct SceneSpec {
    /// Number of candidate matches.
    pub n: usize,
    /// Share of true matches, 0..1.
    pub inlier_ratio: f64,
    /// Standard deviation of the pixel noise on true matches, pixels.
    pub noise_px: f64,
    /// Seed of the draw.
    pub seed: u64,
}

fn gauss(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.next_f64().max(1e-300);
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Draws a set as the module doc describes.
pub fn generate(spec: &SceneSpec) -> PnpSet {
    let k = kitti_intrinsics();
    let mut rng = SplitMix64::new(spec.seed);
    let gt = Pose::from_axis_angle(
        Vector3::new(
            rng.uniform(-0.2, 0.2),
            rng.uniform(-std::f64::consts::PI, std::f64::consts::PI),
            rng.uniform(-0.2, 0.2),
        ),
        Vector3::new(
            rng.uniform(-10.0, 10.0),
            rng.uniform(-2.0, 2.0),
            rng.uniform(-10.0, 10.0),
        ),
    );
    let inv = gt.inverse();
    let mut corr = Vec::with_capacity(spec.n);
    let mut is_inlier = Vec::with_capacity(spec.n);
    for _ in 0..spec.n {
        let (u, v, z) = (
            rng.uniform(0.0, IMAGE_W),
            rng.uniform(0.0, IMAGE_H),
            rng.uniform(2.0, 80.0),
        );
        let pc = Vector3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
        let pw = inv.transform(&pc);
        let inlier = rng.next_f64() < spec.inlier_ratio;
        let pixel = if inlier {
            [
                u + spec.noise_px * gauss(&mut rng),
                v + spec.noise_px * gauss(&mut rng),
            ]
        } else {
            [rng.uniform(0.0, IMAGE_W), rng.uniform(0.0, IMAGE_H)]
        };
        corr.push(Correspondence::new([pw.x, pw.y, pw.z], pixel));
        is_inlier.push(inlier);
    }
    PnpSet {
        intrinsics: k,
        gt,
        corr,
        is_inlier,
    }
}

fn read_u32(r: &mut impl Read) -> io::Result<u32> {
    let mut b = [0u8; 4];
    r.read_exact(&mut b)?;
    Ok(u32::from_le_bytes(b))
}

fn read_f64s<const N: usize>(r: &mut impl Read) -> io::Result<[f64; N]> {
    let mut out = [0.0; N];
    let mut b = [0u8; 8];
    for v in out.iter_mut() {
        r.read_exact(&mut b)?;
        *v = f64::from_le_bytes(b);
    }
    Ok(out)
}

/// Reads every set of an `EPNPSET1` stream.
pub fn read_sets(r: &mut impl Read) -> Result<Vec<PnpSet>> {
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic).context("reading the header")?;
    ensure!(&magic == MAGIC, "not an EPNPSET1 file (bad magic)");
    let count = read_u32(r).context("reading the set count")?;
    let mut sets = Vec::new();
    for s in 0..count {
        let n = read_u32(r).with_context(|| format!("set {s}: truncated"))?;
        if n > MAX_SET {
            bail!("set {s}: implausible size {n}");
        }
        let [fx, fy, cx, cy] = read_f64s::<4>(r).with_context(|| format!("set {s}: truncated"))?;
        let intrinsics = Intrinsics::new(fx, fy, cx, cy);
        ensure!(intrinsics.is_valid(), "set {s}: invalid intrinsics");
        let m = read_f64s::<12>(r).with_context(|| format!("set {s}: truncated"))?;
        let gt = Pose::from_row_major_3x4(&m)
            .with_context(|| format!("set {s}: ground truth is not a rigid transform"))?;
        let mut corr = Vec::with_capacity(n as usize);
        for i in 0..n {
            let [x, y, z, u, v] =
                read_f64s::<5>(r).with_context(|| format!("set {s}: truncated at match {i}"))?;
            corr.push(Correspondence::new([x, y, z], [u, v]));
        }
        let is_inlier = vec![false; corr.len()];
        sets.push(PnpSet {
            intrinsics,
            gt,
            corr,
            is_inlier,
        });
    }
    Ok(sets)
}

/// Writes sets as an `EPNPSET1` stream.
pub fn write_sets(w: &mut impl Write, sets: &[PnpSet]) -> Result<()> {
    w.write_all(MAGIC)?;
    w.write_all(&u32::try_from(sets.len())?.to_le_bytes())?;
    for s in sets {
        w.write_all(&u32::try_from(s.corr.len())?.to_le_bytes())?;
        let k = &s.intrinsics;
        let m = s.gt.to_row_major_4x4();
        let head = [k.fx, k.fy, k.cx, k.cy];
        for v in head.iter().chain(&m[..12]) {
            w.write_all(&v.to_le_bytes())?;
        }
        for c in &s.corr {
            for v in c.point.iter().chain(&c.pixel) {
                w.write_all(&v.to_le_bytes())?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_inliers_reproject_within_noise() {
        let set = generate(&SceneSpec {
            n: 2000,
            inlier_ratio: 0.4,
            noise_px: 1.0,
            seed: 3,
        });
        let share = set.is_inlier.iter().filter(|b| **b).count() as f64 / 2000.0;
        assert!((share - 0.4).abs() < 0.05, "share {share}");
        for (c, inl) in set.corr.iter().zip(&set.is_inlier) {
            let e = c.squared_error(&set.gt, &set.intrinsics).unwrap().sqrt();
            if *inl {
                assert!(e < 6.0, "inlier off by {e}");
            }
        }
    }

    #[test]
    fn round_trip_and_corrupt_files() {
        let sets: Vec<_> = (0..3)
            .map(|i| {
                generate(&SceneSpec {
                    n: 10 + i,
                    inlier_ratio: 0.5,
                    noise_px: 1.0,
                    seed: i as u64,
                })
            })
            .collect();
        let mut buf = Vec::new();
        write_sets(&mut buf, &sets).unwrap();
        let back = read_sets(&mut buf.as_slice()).unwrap();
        assert_eq!(back.len(), 3);
        for (a, b) in sets.iter().zip(&back) {
            assert_eq!(a.corr, b.corr);
            assert_eq!(a.intrinsics, b.intrinsics);
            assert!(eepnet_core::protocol::metrics::geodesic_deg(&a.gt, &b.gt) < 1e-9);
        }
        let truncated = &buf[..buf.len() - 3];
        let err = read_sets(&mut &truncated[..]).unwrap_err();
        assert!(format!("{err:#}").contains("truncated"), "{err:#}");
        let mut bad = buf.clone();
        bad[0] = b'X';
        assert!(read_sets(&mut bad.as_slice()).is_err());
    }
}
