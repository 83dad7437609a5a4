//! Levenberg-Marquardt refinement of a pose on its inliers.
//!
//! Minimises the sum of squared reprojection errors `sum_i ||pi(K (R X_i + t)) - x_i||^2`
//! (pixels^2) over SE(3). The update is a left perturbation `T <- exp(xi) T` with
//! `xi = (omega, rho)`; at the current camera-frame point `p = (x, y, z)` the Jacobian of the
//! pixel is `J = dpi/dp [ -[p]_x | I ]`, `dpi/dp = [[fx/z, 0, -fx x/z^2], [0, fy/z, -fy y/z^2]]`.
//! The normal equations `(J^T J + lambda diag(J^T J)) xi = -J^T r` are accumulated point by point
//! (6 x 6, no storage per point). Points that fall behind the camera during the iteration are
//! left out of that iteration's sums.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

use crate::geometry::{Correspondence, Intrinsics, Pose, Subset, MIN_DEPTH_M};
use crate::pose::PoseError;

/// Settings of the Levenberg-Marquardt refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct LmConfig {
    /// Iteration cap.
    pub max_iterations: u32,
    /// Stop when the relative cost decrease of an accepted step falls below this.
    pub relative_tolerance: f64,
    /// Initial damping `lambda`.
    pub initial_lambda: f64,
}

impl LmConfig {
    /// 30 iterations, relative tolerance 1e-10, initial damping 1e-3.
    pub const DEFAULT: Self = Self {
        max_iterations: 30,
        relative_tolerance: 1e-10,
        initial_lambda: 1e-3,
    };
}

impl Default for LmConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Result of a refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    /// The refined pose.
    pub pose: Pose,
    /// Root mean square reprojection error over the points in front of the camera, pixels.
    pub rms_px: f64,
    /// Iterations run.
    pub iterations: u32,
}

type Mat6 = SMatrix<f64, 6, 6>;
type Vec6 = SVector<f64, 6>;

/// Refines `initial` on the selected correspondences. Never worse than `initial`: a step is
/// kept only if it lowers the cost.
///
/// Errors: [`PoseError::TooFewPoints`] if fewer than 3 selected points are in front of the
/// camera, [`PoseError::NonFinite`] for non-finite input.
pub fn refine_lm(
    corr: &[Correspondence],
    subset: Subset<'_>,
    k: &Intrinsics,
    initial: &Pose,
    cfg: &LmConfig,
) -> Result<Refined, PoseError> {
    if !k.is_valid() || !initial.is_finite() {
        return Err(PoseError::NonFinite);
    }
    let (mut cost, mut n) = sum_sq_error(corr, subset, k, initial);
    if n < 3 {
        return Err(PoseError::TooFewPoints { needed: 3, got: n });
    }
    let mut pose = *initial;
    let mut lambda = cfg.initial_lambda;
    let mut iterations = 0;
    while iterations < cfg.max_iterations {
        iterations += 1;
        let (jtj, jtr) = normal_equations(corr, subset, k, &pose);
        let Some(step) = damped_step(&jtj, &jtr, lambda) else {
            break;
        };
        let candidate = apply(&pose, &step);
        let (c_new, n_new) = sum_sq_error(corr, subset, k, &candidate);
        if c_new < cost && n_new >= 3 && candidate.is_finite() {
            let decrease = (cost - c_new) / cost.max(f64::MIN_POSITIVE);
            pose = candidate;
            cost = c_new;
            n = n_new;
            lambda = (lambda * 0.1).max(1e-12);
            if decrease < cfg.relative_tolerance {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e12 {
                break;
            }
        }
    }
    Ok(Refined {
        pose,
        rms_px: libm::sqrt(cost / n as f64),
        iterations,
    })
}

/// Most points [`fit_sample`] trims: RANSAC's largest sample.
pub const MAX_SAMPLE_POINTS: usize = 8;

/// LM settings of [`fit_sample`]'s two fits, `steps` steps each, damping 1e-4 (two steps
/// tested in `epnp`'s `minimal_solver_fits_like_the_full_one_under_noise`).
const fn sample_lm(steps: u32) -> LmConfig {
    LmConfig {
        max_iterations: steps,
        relative_tolerance: 1e-6,
        initial_lambda: 1e-4,
    }
}

/// A minimal sample's hypothesis from `start`: two LM steps on the whole sample (its
/// least-squares fit), then two on all but the point that fits worst, so that one outlier among
/// them does not pull the pose off the others (that keeps the start local optimisation needs at
/// low inlier ratios). A fit that fails keeps the pose it started from. Samples of more than
/// [`MAX_SAMPLE_POINTS`] get the first fit only.
///
/// `start` is EPnP's kernel pose of the sample ([`crate::pose::epnp::solve_minimal`]) or, in
/// the guided pipeline, the prior pose the correspondences were matched around
/// ([`crate::pose::ransac::HypothesisSource::FromGuide`], which takes one step a fit:
/// [`fit_sample_steps`]): near the truth, so Gauss-Newton-like steps from it reach the
/// sample's fit without solving EPnP.
pub fn fit_sample(pts: &[Correspondence], k: &Intrinsics, start: &Pose) -> Pose {
    fit_sample_steps(pts, k, start, 2)
}

/// [`fit_sample`] with `steps` LM steps in each of its two fits (at least one is taken).
pub fn fit_sample_steps(pts: &[Correspondence], k: &Intrinsics, start: &Pose, steps: u32) -> Pose {
    let lm = sample_lm(steps.max(1));
    let pose = lm_or_keep(pts, Subset::All, k, *start, &lm);
    if pts.len() > MAX_SAMPLE_POINTS {
        return pose;
    }
    let mut worst = (0usize, f64::NEG_INFINITY);
    for (i, c) in pts.iter().enumerate() {
        let e = c.squared_error(&pose, k).unwrap_or(f64::INFINITY);
        if e > worst.1 {
            worst = (i, e);
        }
    }
    let mut rest = [0usize; MAX_SAMPLE_POINTS];
    let mut n = 0;
    for i in (0..pts.len()).filter(|&i| i != worst.0) {
        rest[n] = i;
        n += 1;
    }
    lm_or_keep(pts, Subset::Indices(&rest[..n]), k, pose, &lm)
}

/// `pose` refined by `lm` on the selection, or `pose` itself when LM fails.
fn lm_or_keep(
    pts: &[Correspondence],
    subset: Subset<'_>,
    k: &Intrinsics,
    pose: Pose,
    lm: &LmConfig,
) -> Pose {
    match refine_lm(pts, subset, k, &pose, lm) {
        Ok(r) if r.pose.is_finite() => r.pose,
        _ => pose,
    }
}

/// Sum of squared reprojection errors (pixels^2) and the number of points in front.
fn sum_sq_error(
    corr: &[Correspondence],
    subset: Subset<'_>,
    k: &Intrinsics,
    pose: &Pose,
) -> (f64, usize) {
    let mut sum = 0.0;
    let mut n = 0;
    for c in subset.iter(corr) {
        if let Some(e) = c.squared_error(pose, k) {
            sum += e;
            n += 1;
        }
    }
    (sum, n)
}

/// The two rows of the reprojection Jacobian of `c` under `pose` for the left-perturbation
/// parameters `(omega, rho)`, `dpi/dp * [ -[p]x | I ]` (`du/drho_y` and `dv/drho_x` are 0),
/// and its residual in pixels; `None` for a point behind the camera (or NaN depth).
#[inline(always)]
fn jacobian(
    c: &Correspondence,
    k: &Intrinsics,
    pose: &Pose,
) -> Option<([f64; 6], [f64; 6], [f64; 2])> {
    let p = pose.transform(&c.point_vec());
    if p.z.is_nan() || p.z <= MIN_DEPTH_M {
        return None;
    }
    let iz = 1.0 / p.z;
    let (x, y) = (p.x * iz, p.y * iz);
    let r = [k.fx * x + k.cx - c.pixel[0], k.fy * y + k.cy - c.pixel[1]];
    let ju = [
        -k.fx * x * y,
        k.fx * (1.0 + x * x),
        -k.fx * y,
        k.fx * iz,
        0.0,
        -k.fx * x * iz,
    ];
    let jv = [
        -k.fy * (1.0 + y * y),
        k.fy * x * y,
        k.fy * x,
        0.0,
        k.fy * iz,
        -k.fy * y * iz,
    ];
    Some((ju, jv, r))
}

/// `J^T J` and `J^T r` for the left-perturbation parameters `(omega, rho)`.
fn normal_equations(
    corr: &[Correspondence],
    subset: Subset<'_>,
    k: &Intrinsics,
    pose: &Pose,
) -> (Mat6, Vec6) {
    let mut jtj = Mat6::zeros();
    let mut jtr = Vec6::zeros();
    for c in subset.iter(corr) {
        let Some((ju, jv, r)) = jacobian(c, k, pose) else {
            continue;
        };
        // `ju[4]` and `jv[3]` are zero: their products are left out (for finite values the
        // same sums bit for bit, as `x + 0 = x` and a sum that starts at `+0` never turns
        // `-0`), 26 of the 69 multiplies and adds. The tests of `a` and `b` are constants once
        // the loops are unrolled.
        for a in 0..6 {
            jtr[a] += match a {
                3 => ju[3] * r[0],
                4 => jv[4] * r[1],
                _ => ju[a] * r[0] + jv[a] * r[1],
            };
            for b in a..6 {
                let (with_u, with_v) = (a != 4 && b != 4, a != 3 && b != 3);
                match (with_u, with_v) {
                    (true, true) => jtj[(a, b)] += ju[a] * ju[b] + jv[a] * jv[b],
                    (true, false) => jtj[(a, b)] += ju[a] * ju[b],
                    (false, true) => jtj[(a, b)] += jv[a] * jv[b],
                    (false, false) => {}
                }
            }
        }
    }
    for a in 0..6 {
        for b in 0..a {
            jtj[(a, b)] = jtj[(b, a)];
        }
    }
    (jtj, jtr)
}

/// Solves `(J^T J + lambda diag(J^T J)) xi = -J^T r`.
fn damped_step(jtj: &Mat6, jtr: &Vec6, lambda: f64) -> Option<Vec6> {
    let mut a = *jtj;
    for i in 0..6 {
        a[(i, i)] += lambda * jtj[(i, i)].max(1e-9);
    }
    let step = -a.cholesky()?.solve(jtr);
    step.iter().all(|v| v.is_finite()).then_some(step)
}

/// `exp(xi) T` with `xi = (omega, rho)`, first-order in `rho`.
fn apply(pose: &Pose, xi: &Vec6) -> Pose {
    let omega = Vector3::new(xi[0], xi[1], xi[2]);
    let rho = Vector3::new(xi[3], xi[4], xi[5]);
    let dr = Rotation3::new(omega);
    let rotation = renormalise(dr * pose.rotation);
    Pose::new(rotation, dr * pose.translation + rho)
}

/// `r` made orthonormal again after a product's rounding: its rows Gram-Schmidt'ed (the
/// third the cross product of the first two), so that drift cannot build up over many steps.
/// A product of two rotations is orthonormal to rounding (about 1e-16), so this moves it by
/// about that much; it replaces nalgebra's iterative `from_matrix_eps` (about 500
/// instructions a step, 1.6 M of the firmware's `worst-prior`).
fn renormalise(r: Rotation3<f64>) -> Rotation3<f64> {
    let m = r.matrix();
    let x = m.row(0).transpose();
    let y = m.row(1).transpose();
    let x = x / x.norm();
    let y = y - x * x.dot(&y);
    let y = y / y.norm();
    let z = x.cross(&y);
    let m = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    if m.iter().all(|v| v.is_finite()) {
        Rotation3::from_matrix_unchecked(m)
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// `N` exact correspondences under `gt`: camera points at depths `depth`, within `spread`
    /// (x, y) of the optical axis per metre of depth.
    fn exact<const N: usize>(
        k: &Intrinsics,
        gt: &Pose,
        seed: u64,
        depth: (f64, f64),
        spread: (f64, f64),
    ) -> [Correspondence; N] {
        let inv = gt.inverse();
        let mut rng = SplitMix64::new(seed);
        core::array::from_fn(|_| {
            let z = rng.uniform(depth.0, depth.1);
            let (sx, sy) = spread;
            let pc = Vector3::new(rng.uniform(-sx, sx) * z, rng.uniform(-sy, sy) * z, z);
            let pw = inv.transform(&pc);
            Correspondence::new([pw.x, pw.y, pw.z], k.project(&pc).unwrap())
        })
    }

    #[test]
    fn recovers_from_a_perturbed_start() {
        let k = Intrinsics::new(718.0, 718.0, 607.0, 185.0);
        let gt = Pose::from_axis_angle(Vector3::new(1.2, -0.3, 0.2), Vector3::new(0.3, -0.1, 0.8));
        let corr: [Correspondence; 30] = exact(&k, &gt, 3, (3.0, 50.0), (1.0, 0.3));
        let start = Pose::new(
            gt.rotation * Rotation3::new(Vector3::new(0.03, -0.02, 0.04)),
            gt.translation + Vector3::new(0.2, -0.1, 0.3),
        );
        let r = refine_lm(&corr, Subset::All, &k, &start, &LmConfig::default()).unwrap();
        assert!(r.rms_px < 1e-6, "rms {}", r.rms_px);
        assert!(crate::protocol::metrics::geodesic_deg(&gt, &r.pose) < 1e-7);
        assert!(crate::protocol::metrics::rte(&gt, &r.pose) < 1e-7);
    }

    #[test]
    fn a_sample_fit_from_a_near_start_reaches_the_samples_pose() {
        let k = Intrinsics::new(718.0, 718.0, 607.0, 185.0);
        let gt =
            Pose::from_axis_angle(Vector3::new(0.05, 1.5, -0.02), Vector3::new(0.3, -0.1, 0.8));
        let pts: [Correspondence; 5] = exact(&k, &gt, 11, (5.0, 40.0), (0.8, 0.2));
        // A prior's error: 1.2 deg and 0.3 m.
        let start = Pose::new(
            Rotation3::new(Vector3::new(0.012, -0.015, 0.008)) * gt.rotation,
            gt.translation + Vector3::new(0.2, -0.1, 0.2),
        );
        let fit = fit_sample(&pts, &k, &start);
        assert!(crate::protocol::metrics::geodesic_deg(&gt, &fit) < 1e-8);
        assert!(crate::protocol::metrics::rte(&gt, &fit) < 1e-8);
        // One step a fit (the guided hypotheses') from a start a degree and 0.3 m off.
        let one = fit_sample_steps(&pts, &k, &start, 1);
        let (deg, m) = (
            crate::protocol::metrics::geodesic_deg(&gt, &one),
            crate::protocol::metrics::rte(&gt, &one),
        );
        // (3.6e-5 deg and 1.7e-5 m; the start's error is 1.2 deg and 0.3 m.)
        assert!(deg < 1e-4 && m < 1e-4, "{deg} deg, {m} m");
        // A start that puts every point behind the camera gives LM nothing: the start comes
        // back, and RANSAC's scoring rejects it.
        let behind = Pose::new(
            Rotation3::new(Vector3::new(0.0, core::f64::consts::PI, 0.0)) * gt.rotation,
            gt.translation,
        );
        assert!(pts.iter().all(|c| c.squared_error(&behind, &k).is_none()));
        assert_eq!(fit_sample(&pts, &k, &behind), behind);
    }

    /// `renormalise` gives an orthonormal, proper matrix within rounding of its input: a
    /// thousand products of random small rotations drift no further than one product does.
    /// The normal equations without the zero products are the full sums, bit for bit.
    #[test]
    fn the_normal_equations_leave_out_only_zero_products() {
        let k = Intrinsics::new(718.0, 718.0, 607.0, 185.0);
        let gt = Pose::from_axis_angle(Vector3::new(0.4, -0.2, 0.1), Vector3::new(0.3, -0.1, 0.8));
        let corr: [Correspondence; 40] = exact(&k, &gt, 5, (0.5, 80.0), (1.5, 0.6));
        let mut rng = SplitMix64::new(6);
        let noisy = corr.map(|mut c| {
            c.pixel[0] += rng.uniform(-30.0, 30.0);
            c.pixel[1] += rng.uniform(-30.0, 30.0);
            c
        });
        let start = Pose::new(
            gt.rotation * Rotation3::new(Vector3::new(0.05, -0.03, 0.02)),
            gt.translation + Vector3::new(0.3, 0.1, -0.2),
        );
        // The sums with every product, as before the zeros were left out.
        let mut jtj = Mat6::zeros();
        let mut jtr = Vec6::zeros();
        for c in &noisy {
            let Some((ju, jv, r)) = jacobian(c, &k, &start) else {
                continue;
            };
            for a in 0..6 {
                jtr[a] += ju[a] * r[0] + jv[a] * r[1];
                for b in 0..6 {
                    jtj[(a, b)] += ju[a] * ju[b] + jv[a] * jv[b];
                }
            }
        }
        let (got_jtj, got_jtr) = normal_equations(&noisy, Subset::All, &k, &start);
        for (g, w) in got_jtj.iter().zip(jtj.iter()) {
            assert_eq!(g.to_bits(), w.to_bits(), "{g} {w}");
        }
        for (g, w) in got_jtr.iter().zip(jtr.iter()) {
            assert_eq!(g.to_bits(), w.to_bits(), "{g} {w}");
        }
        assert!(jtj[(0, 0)] > 0.0 && jtr.iter().all(|v| *v != 0.0));
    }

    #[test]
    fn renormalised_products_stay_rotations() {
        let mut rng = SplitMix64::new(4);
        let mut r = Rotation3::identity();
        for _ in 0..1000 {
            let w = Vector3::new(
                rng.uniform(-0.1, 0.1),
                rng.uniform(-0.1, 0.1),
                rng.uniform(-0.1, 0.1),
            );
            let product = Rotation3::new(w) * r;
            r = renormalise(product);
            let m = r.matrix();
            let off = (m.transpose() * m - Matrix3::identity()).abs().max();
            assert!(off < 1e-15, "{off}");
            assert!((m.determinant() - 1.0).abs() < 1e-15);
            assert!((m - product.matrix()).abs().max() < 1e-14);
        }
        assert_eq!(renormalise(Rotation3::identity()), Rotation3::identity());
    }

    #[test]
    fn errors_are_typed() {
        let k = Intrinsics::new(718.0, 718.0, 607.0, 185.0);
        let behind = [Correspondence::new([0.0, 0.0, -5.0], [600.0, 180.0]); 8];
        assert_eq!(
            refine_lm(
                &behind,
                Subset::All,
                &k,
                &Pose::identity(),
                &LmConfig::default()
            ),
            Err(PoseError::TooFewPoints { needed: 3, got: 0 })
        );
        let mut bad = Pose::identity();
        bad.translation.x = f64::NAN;
        assert_eq!(
            refine_lm(&behind, Subset::All, &k, &bad, &LmConfig::default()),
            Err(PoseError::NonFinite)
        );
    }
}
