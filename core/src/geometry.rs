//! Camera and pose geometry: pinhole intrinsics, SE(3) poses, 3D-2D correspondences.
//!
//! A [`Pose`] maps LiDAR points into the camera frame, `p_cam = R p_lidar + t` (metres), and
//! [`Intrinsics::project`] maps a camera-frame point to a pixel with the pinhole model
//! `u = fx x / z + cx`, `v = fy y / z + cy`, rejecting points at or behind the image plane.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Smallest depth, in metres, at which a point counts as in front of the camera.
pub const MIN_DEPTH_M: f64 = 1e-6;

/// Pinhole intrinsics in pixels (no distortion; undistort before the core).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Intrinsics {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// Intrinsics from focal lengths and principal point, all in pixels.
    pub const fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { fx, fy, cx, cy }
    }

    /// True when every value is finite and both focal lengths are positive.
    pub fn is_valid(&self) -> bool {
        self.fx.is_finite()
            && self.fy.is_finite()
            && self.cx.is_finite()
            && self.cy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
    }

    /// Pixel `(u, v)` of a camera-frame point, or `None` when `z <= MIN_DEPTH_M` (behind the
    /// camera) or the point is not finite.
    #[inline]
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<[f64; 2]> {
        if p_cam.z.is_nan()
            || p_cam.z <= MIN_DEPTH_M
            || !p_cam.x.is_finite()
            || !p_cam.y.is_finite()
        {
            return None;
        }
        let iz = 1.0 / p_cam.z;
        Some([
            self.fx * p_cam.x * iz + self.cx,
            self.fy * p_cam.y * iz + self.cy,
        ])
    }

    /// Normalised image coordinates `((u - cx) / fx, (v - cy) / fy)` of a pixel.
    #[inline]
    pub fn normalise(&self, px: [f64; 2]) -> [f64; 2] {
        [(px[0] - self.cx) / self.fx, (px[1] - self.cy) / self.fy]
    }
}

/// A rigid transform in SE(3): `p_out = rotation * p_in + translation` (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation part, a proper orthonormal matrix.
    pub rotation: Rotation3<f64>,
    /// Translation part, metres.
    pub translation: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            rotation: Rotation3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// A pose from a rotation and a translation in metres.
    pub fn new(rotation: Rotation3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// A pose from a rotation vector (axis times angle, radians) and a translation (metres).
    pub fn from_axis_angle(rotvec: Vector3<f64>, translation: Vector3<f64>) -> Self {
        Self::new(Rotation3::new(rotvec), translation)
    }

    /// A pose from a row-major 3 x 4 matrix `[R | t]`. The rotation block is re-orthonormalised
    /// (nearest rotation), so matrices read from calibration files with rounding are accepted.
    /// Returns `None` if any entry is not finite or the block is far from a rotation.
    pub fn from_row_major_3x4(m: &[f64; 12]) -> Option<Self> {
        if m.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
        let det = r.determinant();
        if !(det > 0.5 && det < 1.5) {
            return None;
        }
        let q = UnitQuaternion::from_matrix_eps(&r, 1e-12, 100, UnitQuaternion::identity());
        Some(Self::new(
            q.to_rotation_matrix(),
            Vector3::new(m[3], m[7], m[11]),
        ))
    }

    /// The pose as a row-major 4 x 4 homogeneous matrix.
    pub fn to_row_major_4x4(&self) -> [f64; 16] {
        let r = self.rotation.matrix();
        let t = &self.translation;
        [
            r[(0, 0)],
            r[(0, 1)],
            r[(0, 2)],
            t.x,
            r[(1, 0)],
            r[(1, 1)],
            r[(1, 2)],
            t.y,
            r[(2, 0)],
            r[(2, 1)],
            r[(2, 2)],
            t.z,
            0.0,
            0.0,
            0.0,
            1.0,
        ]
    }

    /// Applies the transform to a point.
    #[inline]
    pub fn transform(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Self {
        let r_inv = self.rotation.inverse();
        Self::new(r_inv, -(r_inv * self.translation))
    }

    /// Composition `self * other`: apply `other` first, then `self`.
    pub fn compose(&self, other: &Pose) -> Self {
        Self::new(
            self.rotation * other.rotation,
            self.rotation * other.translation + self.translation,
        )
    }

    /// True when every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.rotation.matrix().iter().all(|v| v.is_finite())
            && self.translation.iter().all(|v| v.is_finite())
    }
}

/// One 3D-2D correspondence: a LiDAR point (metres, LiDAR frame) and the pixel it should land on.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Correspondence {
    /// Point in the LiDAR frame, metres.
    pub point: [f64; 3],
    /// Pixel `(u, v)` in the full-resolution image.
    pub pixel: [f64; 2],
}

impl Correspondence {
    /// The origin and pixel `(0, 0)` (empty storage).
    pub const ZERO: Self = Self::new([0.0; 3], [0.0; 2]);

    /// A correspondence from a point and a pixel.
    pub const fn new(point: [f64; 3], pixel: [f64; 2]) -> Self {
        Self { point, pixel }
    }

    /// The point as a vector.
    #[inline]
    pub fn point_vec(&self) -> Vector3<f64> {
        Vector3::new(self.point[0], self.point[1], self.point[2])
    }

    /// True when every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.point
            .iter()
            .chain(self.pixel.iter())
            .all(|v| v.is_finite())
    }

    /// Squared reprojection error in pixels^2 under `pose`, or `None` if the point projects
    /// behind the camera.
    #[inline]
    pub fn squared_error(&self, pose: &Pose, k: &Intrinsics) -> Option<f64> {
        let uv = k.project(&pose.transform(&self.point_vec()))?;
        let du = uv[0] - self.pixel[0];
        let dv = uv[1] - self.pixel[1];
        Some(du * du + dv * dv)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn project_rejects_behind_camera() {
        let k = Intrinsics::new(700.0, 700.0, 600.0, 180.0);
        assert!(k.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert!(k.project(&Vector3::new(0.0, 0.0, 0.0)).is_none());
        assert!(k.project(&Vector3::new(f64::NAN, 0.0, 1.0)).is_none());
        let uv = k.project(&Vector3::new(1.0, -0.5, 10.0)).unwrap();
        assert_relative_eq!(uv[0], 670.0);
        assert_relative_eq!(uv[1], 145.0);
    }

    #[test]
    fn inverse_and_compose() {
        let p = Pose::from_axis_angle(Vector3::new(0.1, -0.2, 0.3), Vector3::new(1.0, 2.0, 3.0));
        let id = p.compose(&p.inverse());
        assert_relative_eq!(id.translation.norm(), 0.0, epsilon = 1e-12);
        assert!(crate::protocol::metrics::geodesic_deg(&Pose::identity(), &id) < 1e-9);
        let m = p.to_row_major_4x4();
        let back = Pose::from_row_major_3x4(&[
            m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10], m[11],
        ])
        .unwrap();
        assert!(crate::protocol::metrics::geodesic_deg(&back, &p) < 1e-9);
        assert_relative_eq!((back.translation - p.translation).norm(), 0.0);
    }

    #[test]
    fn from_3x4_rejects_garbage() {
        assert!(Pose::from_row_major_3x4(&[f64::NAN; 12]).is_none());
        assert!(Pose::from_row_major_3x4(&[0.0; 12]).is_none());
    }
}

/// Which correspondences of a slice an estimator uses, without copying them.
#[derive(Debug, Clone, Copy)]
pub enum Subset<'a> {
    /// Every correspondence.
    All,
    /// The correspondences at these indices (out-of-range indices are skipped).
    Indices(&'a [usize]),
    /// The correspondences whose mask entry is `true` (the mask may be shorter than the slice;
    /// missing entries count as `false`).
    Mask(&'a [bool]),
}

impl<'a> Subset<'a> {
    /// Iterates over the selected correspondences of `corr`.
    pub fn iter<'c>(self, corr: &'c [Correspondence]) -> SubsetIter<'a, 'c> {
        SubsetIter {
            subset: self,
            corr,
            pos: 0,
        }
    }
}

/// Iterator over the correspondences a [`Subset`] selects.
#[derive(Debug, Clone)]
pub struct SubsetIter<'a, 'c> {
    subset: Subset<'a>,
    corr: &'c [Correspondence],
    pos: usize,
}

impl<'c> Iterator for SubsetIter<'_, 'c> {
    type Item = &'c Correspondence;

    fn next(&mut self) -> Option<Self::Item> {
        match self.subset {
            Subset::All => {
                let c = self.corr.get(self.pos)?;
                self.pos += 1;
                Some(c)
            }
            Subset::Indices(idx) => loop {
                let i = *idx.get(self.pos)?;
                self.pos += 1;
                if let Some(c) = self.corr.get(i) {
                    return Some(c);
                }
            },
            Subset::Mask(mask) => loop {
                let c = self.corr.get(self.pos)?;
                let keep = mask.get(self.pos).copied().unwrap_or(false);
                self.pos += 1;
                if keep {
                    return Some(c);
                }
            },
        }
    }
}
