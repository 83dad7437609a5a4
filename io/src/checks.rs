//! One set of checks for what every reader hands the pipeline, so that the KITTI, PCD, JSON and
//! ROS 2 bag readers accept and refuse the same things:
//!
//! - **Camera models** ([`pinhole`], [`distortion`]): a pinhole matrix `[fx s cx; 0 fy cy; 0 0
//!   1]` with `fx, fy > 0`, no skew (`|s| <= PROJECTION_TOL * fx`) and the lower row exactly
//!   `0 0 1` (within [`PROJECTION_TOL`]); `plumb_bob` distortion of 0, 4 or 5 finite
//!   coefficients (`k1 k2 p1 p2 [k3]`; further ones only when zero).
//! - **Point fields** ([`point_fields`], [`intensity`]): no field with count 0, no name twice
//!   (compared case-insensitively, as the readers look names up), and an intensity field unless
//!   the user said `--no-intensity`: without one the reflectance map is flat and the
//!   registration silently goes tens of degrees and metres wrong.
//! - **Images** ([`jpeg_complete`]): a JPEG must end with its end-of-image marker; a decoder
//!   fills a cut-off one with grey and says nothing.

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{bail, ensure, Result};
use eepnet_core::Intrinsics;

static NO_INTENSITY: AtomicBool = AtomicBool::new(false);

/// Tolerance of the rotation check: largest entry of `|R^T R - I|`, and `|det R - 1|`.
pub const ROTATION_TOL: f64 = 1e-3;

/// Tolerance of the fixed entries of a projection matrix (`P[1,0]`, `P[2,0..3]`) and of a 4 x 4
/// extrinsic's bottom row `0 0 0 1`; the skew `P[0,1]` may be at most this times `fx`.
pub const PROJECTION_TOL: f64 = 1e-6;

/// `--no-intensity`: a sweep without an intensity field is read with intensity 0 (and a warning
/// saying what that costs) instead of being refused.
pub fn set_no_intensity(allow: bool) {
    NO_INTENSITY.store(allow, Ordering::Relaxed);
}

/// Whether `--no-intensity` was given.
pub fn no_intensity() -> bool {
    NO_INTENSITY.load(Ordering::Relaxed)
}

/// What registering without intensity costs, for the warning.
pub const NO_INTENSITY_COST: &str = "the reflectance map is flat (all 0), so the LiDAR edges come \
     from range alone and the matching has little to go on: expect far fewer correct matches and \
     a pose that may be tens of degrees off; record the intensity if the sensor gives one";

/// The pinhole intrinsics of the row-major 3 x 3 camera matrix `k` (module doc); `what` names
/// the source in the error ("CameraInfo K", "calib.json: cam_K", ...).
pub fn pinhole(k: &[f64; 9], what: &str) -> Result<Intrinsics> {
    ensure!(
        k.iter().all(|v| v.is_finite()),
        "{what}: non-finite value in {k:?}"
    );
    let (fx, fy) = (k[0], k[4]);
    ensure!(
        fx > 0.0 && fy > 0.0,
        "{what}: focal lengths fx {fx}, fy {fy}, expected both positive (an uncalibrated camera?)"
    );
    ensure!(
        k[1].abs() <= PROJECTION_TOL * fx,
        "{what}: skew {} is not 0; the pipeline models a pinhole camera without skew",
        k[1]
    );
    ensure!(
        [k[3], k[6], k[7]].iter().all(|v| v.abs() <= PROJECTION_TOL)
            && (k[8] - 1.0).abs() <= PROJECTION_TOL,
        "{what}: the matrix is not [fx 0 cx; 0 fy cy; 0 0 1] (K[1][0], K[2][0], K[2][1], K[2][2] \
         = {}, {}, {}, {}; tolerance {PROJECTION_TOL:e})",
        k[3],
        k[6],
        k[7],
        k[8]
    );
    let i = Intrinsics::new(fx, fy, k[2], k[5]);
    ensure!(i.is_valid(), "{what}: not a valid pinhole camera: {k:?}");
    Ok(i)
}

/// `plumb_bob` coefficients `k1 k2 p1 p2 k3` of `d` (module doc).
pub fn distortion(d: &[f64], what: &str) -> Result<[f64; 5]> {
    ensure!(
        d.iter().all(|x| x.is_finite()),
        "{what}: non-finite distortion coefficient in {d:?}"
    );
    let n = d.len();
    let extra_zero = n > 5 && d[5..].iter().all(|&x| x == 0.0);
    ensure!(
        matches!(n, 0 | 4 | 5) || extra_zero,
        "{what}: {n} distortion coefficients, expected 0, 4 or 5 (plumb_bob: k1 k2 p1 p2 [k3])"
    );
    let mut out = [0.0; 5];
    for (o, v) in out.iter_mut().zip(d) {
        *o = *v;
    }
    Ok(out)
}

/// Refuses a field list (name, count) with a count of 0 or a name twice (module doc).
pub fn point_fields<'a>(
    fields: impl IntoIterator<Item = (&'a str, usize)>,
    what: &str,
) -> Result<()> {
    let mut seen: Vec<String> = Vec::new();
    for (name, count) in fields {
        ensure!(!name.is_empty(), "{what}: a field without a name");
        ensure!(count >= 1, "{what}: field `{name}` has count 0");
        let low = name.to_ascii_lowercase();
        if seen.contains(&low) {
            bail!("{what}: field `{name}` appears twice; which one holds the values is ambiguous");
        }
        seen.push(low);
    }
    Ok(())
}

/// The intensity rule (module doc): `found` is the intensity field the reader picked, `names`
/// the cloud's field names (for the error). `Ok(Some(warning))` when there is none and
/// `--no-intensity` was given.
pub fn intensity(found: Option<&str>, names: &str, what: &str) -> Result<Option<String>> {
    match found {
        Some(_) => Ok(None),
        None if no_intensity() => Ok(Some(format!(
            "{what} has no intensity field (fields: {names}); --no-intensity: {NO_INTENSITY_COST}"
        ))),
        None => bail!(
            "{what} has no intensity field (fields: {names}; looked for intensity, \
             reflectivity, reflectance, i); pass --no-intensity to register on range alone"
        ),
    }
}

/// Refuses a JPEG that does not end with its end-of-image marker `FF D9` (trailing zero
/// padding aside): a cut-off file (module doc).
pub fn jpeg_complete(bytes: &[u8], what: &str) -> Result<()> {
    let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    ensure!(
        end >= 4 && bytes[end - 2..end] == [0xFF, 0xD9],
        "{what}: the JPEG is cut off (no end-of-image marker; {} bytes)",
        bytes.len()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_matrices_and_distortion() {
        let k = [700.0, 0.0, 600.0, 0.0, 710.0, 180.0, 0.0, 0.0, 1.0];
        let i = pinhole(&k, "K").unwrap();
        assert_eq!((i.fx, i.fy, i.cx, i.cy), (700.0, 710.0, 600.0, 180.0));
        let mut skew = k;
        skew[1] = 0.5;
        assert!(pinhole(&skew, "K")
            .unwrap_err()
            .to_string()
            .contains("skew"));
        let mut k22 = k;
        k22[8] = 2.0;
        assert!(pinhole(&k22, "K")
            .unwrap_err()
            .to_string()
            .contains("K[2][2]"));
        let mut zero = k;
        zero[0] = 0.0;
        assert!(pinhole(&zero, "K").is_err());
        assert_eq!(distortion(&[], "D").unwrap(), [0.0; 5]);
        assert_eq!(
            distortion(&[0.1, 0.2, 0.3, 0.4], "D").unwrap(),
            [0.1, 0.2, 0.3, 0.4, 0.0]
        );
        assert!(distortion(&[0.1, 0.2, 0.3, 0.4, 0.5, 0.0, 0.0, 0.0], "D").is_ok());
        let e = distortion(&[0.1, 0.2, 0.3], "D").unwrap_err().to_string();
        assert!(e.contains("3 distortion coefficients"), "{e}");
        assert!(distortion(&[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], "D").is_err());
        assert!(distortion(&[f64::NAN, 0.0, 0.0, 0.0], "D").is_err());
    }

    #[test]
    fn fields_intensity_and_jpeg() {
        assert!(point_fields([("x", 1), ("y", 1), ("z", 1)], "c").is_ok());
        let e = point_fields([("x", 1), ("y", 0)], "c")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`y` has count 0"), "{e}");
        let e = point_fields([("x", 1), ("X", 1)], "c")
            .unwrap_err()
            .to_string();
        assert!(e.contains("appears twice"), "{e}");
        assert!(intensity(Some("i"), "x, y, z, i", "c").unwrap().is_none());
        let e = intensity(None, "x, y, z", "c").unwrap_err().to_string();
        assert!(e.contains("--no-intensity"), "{e}");
        assert!(jpeg_complete(&[0xFF, 0xD8, 1, 2, 0xFF, 0xD9, 0, 0], "j").is_ok());
        assert!(jpeg_complete(&[0xFF, 0xD8, 1, 2, 3], "j").is_err());
    }
}
