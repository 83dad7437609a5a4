//! Registration metrics, exactly as the paper and its baselines (DeepI2P, CorrI2P, VP2P-Match)
//! report them, so numbers compare.
//!
//! - RTE (relative translation error) `= ||t_gt - t_est||`, metres.
//! - RRE (relative rotation error) `= |alpha| + |beta| + |gamma|`, degrees, the Euler angles of
//!   `R_gt^-1 R_est` in the static (extrinsic) x-y-z order, `R = Rz(gamma) Ry(beta) Rx(alpha)`.
//!   This is scipy's `Rotation.as_euler("xyz")` and transforms3d's default `"sxyz"`, the
//!   convention of the baselines' evaluation code.
//! - The geodesic angle `acos((tr(R_gt^T R_est) - 1) / 2)`, degrees: convention-free, reported
//!   beside RRE.
//! - Acc: RRE < 5 deg and RTE < 2 m. Bad: RRE > 10 deg or RTE > 5 m. A failed registration counts
//!   as inaccurate and bad.

use nalgebra::Matrix3;

use crate::geometry::Pose;

/// RRE threshold of the Acc predicate, degrees.
pub const ACC_RRE_DEG: f64 = 5.0;
/// RTE threshold of the Acc predicate, metres.
pub const ACC_RTE_M: f64 = 2.0;
/// RRE above which a result is bad, degrees.
pub const BAD_RRE_DEG: f64 = 10.0;
/// RTE above which a result is bad, metres.
pub const BAD_RTE_M: f64 = 5.0;

/// The errors of one estimate against ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RegistrationError {
    /// Relative translation error, metres.
    pub rte_m: f64,
    /// Relative rotation error: sum of absolute static x-y-z Euler angles, degrees.
    pub rre_deg: f64,
    /// Geodesic rotation angle, degrees.
    pub geodesic_deg: f64,
}

impl RegistrationError {
    /// Errors of `est` against `gt`.
    pub fn between(gt: &Pose, est: &Pose) -> Self {
        Self {
            rte_m: rte(gt, est),
            rre_deg: rre_deg(gt, est),
            geodesic_deg: geodesic_deg(gt, est),
        }
    }

    /// The paper's Acc predicate: RRE < 5 deg and RTE < 2 m (false for NaN errors).
    pub fn is_accurate(&self) -> bool {
        self.rre_deg < ACC_RRE_DEG && self.rte_m < ACC_RTE_M
    }

    /// The bad-rate predicate: RRE > 10 deg or RTE > 5 m (true for NaN errors).
    pub fn is_bad(&self) -> bool {
        !(self.rre_deg <= BAD_RRE_DEG && self.rte_m <= BAD_RTE_M)
    }
}

/// RTE `||t_gt - t_est||`, metres.
pub fn rte(gt: &Pose, est: &Pose) -> f64 {
    (gt.translation - est.translation).norm()
}

/// Static x-y-z Euler angles `(alpha, beta, gamma)` in radians of a rotation matrix
/// `R = Rz(gamma) Ry(beta) Rx(alpha)`; `beta` in `[-pi/2, pi/2]`.
pub fn euler_xyz(r: &Matrix3<f64>) -> [f64; 3] {
    let sb = (-r[(2, 0)]).clamp(-1.0, 1.0);
    let beta = libm::asin(sb);
    if libm::fabs(sb) < 1.0 - 1e-12 {
        [
            libm::atan2(r[(2, 1)], r[(2, 2)]),
            beta,
            libm::atan2(r[(1, 0)], r[(0, 0)]),
        ]
    } else {
        // Gimbal lock: put everything in alpha.
        [libm::atan2(-r[(1, 2)], r[(1, 1)]), beta, 0.0]
    }
}

/// RRE: sum of absolute static x-y-z Euler angles of `R_gt^-1 R_est`, degrees.
pub fn rre_deg(gt: &Pose, est: &Pose) -> f64 {
    let d = gt.rotation.matrix().transpose() * est.rotation.matrix();
    let [a, b, c] = euler_xyz(&d);
    (libm::fabs(a) + libm::fabs(b) + libm::fabs(c)).to_degrees()
}

/// Geodesic angle between the rotations, degrees, in `[0, 180]`:
/// `atan2(||vee(D - D^T)|| / 2, (tr D - 1) / 2)` with `D = R_gt^T R_est`, which equals
/// `acos((tr D - 1) / 2)` but keeps full precision near zero.
pub fn geodesic_deg(gt: &Pose, est: &Pose) -> f64 {
    let d = gt.rotation.matrix().transpose() * est.rotation.matrix();
    let (a, b, c) = (
        d[(2, 1)] - d[(1, 2)],
        d[(0, 2)] - d[(2, 0)],
        d[(1, 0)] - d[(0, 1)],
    );
    let s = 0.5 * libm::sqrt(a * a + b * b + c * c);
    let c = (d.trace() - 1.0) * 0.5;
    libm::atan2(s, c).to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{Rotation3, Vector3};

    #[test]
    fn hand_computed_euler_case() {
        // R = Rz(30 deg) Ry(-20 deg) Rx(10 deg). Entries by hand:
        // R20 = -sin(b) = sin(20) = 0.342020; R21 = cos(b) sin(a) = 0.939693 * 0.173648 = 0.163176;
        // R22 = cos(b) cos(a) = 0.939693 * 0.984808 = 0.925417; R10 = sin(c) cos(b) = 0.469846;
        // R00 = cos(c) cos(b) = 0.813798.
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians())
            * Rotation3::from_axis_angle(&Vector3::y_axis(), (-20f64).to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 10f64.to_radians());
        let m = r.matrix();
        assert_relative_eq!(m[(2, 0)], 0.342020, epsilon = 1e-6);
        assert_relative_eq!(m[(2, 1)], 0.163176, epsilon = 1e-6);
        assert_relative_eq!(m[(2, 2)], 0.925417, epsilon = 1e-6);
        assert_relative_eq!(m[(1, 0)], 0.469846, epsilon = 1e-6);
        assert_relative_eq!(m[(0, 0)], 0.813798, epsilon = 1e-6);
        let gt = Pose::identity();
        let est = Pose::new(r, Vector3::new(3.0, 4.0, 0.0));
        assert_relative_eq!(rre_deg(&gt, &est), 60.0, epsilon = 1e-9);
        assert_relative_eq!(rte(&gt, &est), 5.0, epsilon = 1e-12);
        // Geodesic: acos((tr - 1) / 2) with tr = R00 + R11 + R22.
        let tr = m.trace();
        assert_relative_eq!(
            geodesic_deg(&gt, &est),
            libm::acos((tr - 1.0) / 2.0).to_degrees(),
            epsilon = 1e-12
        );
        let [a, b, c] = euler_xyz(m);
        assert_relative_eq!(a.to_degrees(), 10.0, epsilon = 1e-9);
        assert_relative_eq!(b.to_degrees(), -20.0, epsilon = 1e-9);
        assert_relative_eq!(c.to_degrees(), 30.0, epsilon = 1e-9);
    }

    #[test]
    fn relative_to_ground_truth() {
        let gt = Pose::from_axis_angle(Vector3::new(0.3, -1.0, 2.0), Vector3::new(1.0, 2.0, 3.0));
        let delta = Rotation3::from_axis_angle(&Vector3::x_axis(), 4f64.to_radians());
        let est = Pose::new(
            gt.rotation * delta,
            gt.translation + Vector3::new(0.0, 1.5, 0.0),
        );
        let e = RegistrationError::between(&gt, &est);
        assert_relative_eq!(e.rre_deg, 4.0, epsilon = 1e-9);
        assert_relative_eq!(e.geodesic_deg, 4.0, epsilon = 1e-9);
        assert_relative_eq!(e.rte_m, 1.5, epsilon = 1e-12);
        assert!(e.is_accurate());
        assert!(!e.is_bad());
    }

    #[test]
    fn predicates_at_the_edges() {
        let mk = |rre_deg, rte_m| RegistrationError {
            rte_m,
            rre_deg,
            geodesic_deg: rre_deg,
        };
        assert!(!mk(5.0, 1.0).is_accurate());
        assert!(!mk(1.0, 2.0).is_accurate());
        assert!(mk(4.99, 1.99).is_accurate());
        assert!(!mk(10.0, 5.0).is_bad());
        assert!(mk(10.01, 0.0).is_bad());
        assert!(mk(0.0, 5.01).is_bad());
        assert!(mk(f64::NAN, 0.0).is_bad());
        assert!(!mk(f64::NAN, 0.0).is_accurate());
    }

    #[test]
    fn gimbal_lock_is_finite() {
        let r = Rotation3::from_axis_angle(&Vector3::y_axis(), 90f64.to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.3);
        let e = euler_xyz(r.matrix());
        assert!(e.iter().all(|v| v.is_finite()));
        assert_relative_eq!(e[1].to_degrees(), 90.0, epsilon = 1e-6);
    }
}
