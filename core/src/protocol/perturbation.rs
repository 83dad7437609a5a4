//! The paper's perturbation protocol (section 4.1; order from the authors' code, NOTES.md).
//!
//! 1. rotate the sweep about z by `yaw ~ U[0, 2 pi)`;
//! 2. project (the map shows the sensor-centred, rotated sweep);
//! 3. translate the points by `tx, ty ~ U[-10, 10] m` (the index map then points at rotated and
//!    translated xyz, which is what PnP sees).
//!
//! With `P = T(tx, ty, 0) Rz(yaw)` the perturbed points are `p' = P p`, so the ground truth that
//! maps them into the camera is `T_gt = T_calib P^-1`. Every draw comes from a caller-seeded
//! [`SplitMix64`], so a run is repeatable from its seed.

use crate::frontend::image::{IndexMap, ReflectanceMap};
use crate::frontend::projection::{project, ProjectionConfig, ProjectionStats};
use crate::frontend::FrontendError;
use crate::geometry::Pose;
use crate::rng::SplitMix64;
use core::f64::consts::TAU;
use nalgebra::{Rotation3, Vector3};

/// One draw of the perturbation: a yaw about the LiDAR z axis, then a planar translation.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Perturbation {
    /// Rotation about z, radians, in `[0, 2 pi)`.
    pub yaw_rad: f64,
    /// Translation along x, metres.
    pub tx_m: f64,
    /// Translation along y, metres.
    pub ty_m: f64,
}

impl Perturbation {
    /// The paper's range for `tx` and `ty`: +-10 m.
    pub const PAPER_MAX_TRANSLATION_M: f64 = 10.0;

    /// Draws `yaw ~ U[0, 2 pi)`, then `tx`, `ty ~ U[-max, max]` metres, in that order.
    pub fn draw(rng: &mut SplitMix64, max_translation_m: f64) -> Self {
        let yaw_rad = rng.uniform(0.0, TAU);
        let tx_m = rng.uniform(-max_translation_m, max_translation_m);
        let ty_m = rng.uniform(-max_translation_m, max_translation_m);
        Self {
            yaw_rad,
            tx_m,
            ty_m,
        }
    }

    /// Step 1: rotates every point about z by `yaw_rad` in place (`x' = c x - s y`,
    /// `y' = s x + c y`); reflectance is kept.
    pub fn rotate(&self, points: &mut [[f32; 4]]) {
        let (s, c) = libm::sincos(self.yaw_rad);
        for p in points.iter_mut() {
            let (x, y) = (f64::from(p[0]), f64::from(p[1]));
            p[0] = (c * x - s * y) as f32;
            p[1] = (s * x + c * y) as f32;
        }
    }

    /// Step 3: adds `(tx, ty, 0)` to every point in place.
    pub fn translate(&self, points: &mut [[f32; 4]]) {
        for p in points.iter_mut() {
            p[0] = (f64::from(p[0]) + self.tx_m) as f32;
            p[1] = (f64::from(p[1]) + self.ty_m) as f32;
        }
    }

    /// The whole perturbation as a pose, `P = T(tx, ty, 0) Rz(yaw)`: `p' = P p`.
    pub fn as_pose(&self) -> Pose {
        Pose::new(
            Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw_rad),
            Vector3::new(self.tx_m, self.ty_m, 0.0),
        )
    }

    /// The ground-truth extrinsic of the perturbed sweep, `T_calib P^-1`.
    pub fn ground_truth(&self, calib: &Pose) -> Pose {
        calib.compose(&self.as_pose().inverse())
    }
}

/// A perturbed, projected frame: the draw and its ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerturbedFrame {
    /// The draw.
    pub perturbation: Perturbation,
    /// LiDAR (perturbed) -> camera, `T_calib P^-1`.
    pub ground_truth: Pose,
    /// What the projection did.
    pub stats: ProjectionStats,
}

/// Runs the protocol on `points` in place with a draw from [`Perturbation::draw`]: rotate,
/// project into `map` and `index`, translate. `calib` is the true LiDAR -> camera extrinsic of
/// the unperturbed sweep. On a projection error the points are left rotated and untranslated.
pub fn perturb_and_project(
    points: &mut [[f32; 4]],
    laser_ids: &[u16],
    cfg: &ProjectionConfig,
    map: &mut ReflectanceMap<'_>,
    index: &mut IndexMap<'_>,
    perturbation: Perturbation,
    calib: &Pose,
) -> Result<PerturbedFrame, FrontendError> {
    if !(perturbation.yaw_rad.is_finite()
        && perturbation.tx_m.is_finite()
        && perturbation.ty_m.is_finite())
    {
        return Err(FrontendError::InvalidConfig);
    }
    perturbation.rotate(points);
    let stats = project(points, laser_ids, cfg, map, index)?;
    perturbation.translate(points);
    Ok(PerturbedFrame {
        perturbation,
        ground_truth: perturbation.ground_truth(calib),
        stats,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_truth_undoes_the_perturbation() {
        let calib =
            Pose::from_axis_angle(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.5, 0.1, -0.3));
        let mut rng = SplitMix64::new(7);
        let p = Perturbation::draw(&mut rng, 10.0);
        assert!((0.0..TAU).contains(&p.yaw_rad));
        assert!(p.tx_m.abs() <= 10.0 && p.ty_m.abs() <= 10.0);
        let mut pts = [[3.0f32, -4.0, 1.5, 0.2], [20.0, 7.0, -1.0, 0.9]];
        let orig = pts;
        p.rotate(&mut pts);
        p.translate(&mut pts);
        let gt = p.ground_truth(&calib);
        for (a, b) in orig.iter().zip(&pts) {
            let want = calib.transform(&Vector3::new(a[0].into(), a[1].into(), a[2].into()));
            let got = gt.transform(&Vector3::new(b[0].into(), b[1].into(), b[2].into()));
            assert!((want - got).norm() < 1e-5, "{want} vs {got}");
        }
        assert_eq!(pts[0][3], 0.2);
    }

    #[test]
    fn same_seed_same_draw() {
        let a = Perturbation::draw(&mut SplitMix64::new(42), 10.0);
        let b = Perturbation::draw(&mut SplitMix64::new(42), 10.0);
        let c = Perturbation::draw(&mut SplitMix64::new(43), 10.0);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
