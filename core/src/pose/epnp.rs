//! EPnP: the non-iterative perspective-n-point solver of Lepetit, Moreno-Noguer and Fua,
//! "EPnP: An Accurate O(n) Solution to the PnP Problem", IJCV 81(2), 2009.
//!
//! Every 3D point is written as an affine combination of four *control points*
//! `p_i = sum_j alpha_ij c_j` (Eq. 1-2 of the EPnP paper; here `c_0` is the centroid and
//! `c_1..c_3` lie along the principal axes, one standard deviation out). The projection
//! constraints give two linear equations per point in the 12 unknown camera-frame control point
//! coordinates, `M x = 0` (Eq. 7). The solution lies in the null space of `M^T M`:
//! `x = sum_k beta_k v_k` (Eq. 8), and the betas follow from preserving the distances between
//! control points (Eq. 10-13).
//!
//! What this implementation does, and why:
//! - `M^T M` (12 x 12) is accumulated point by point from the Kronecker structure
//!   `A_i (x) B_i` (alpha outer product times a 3 x 3 block of normalised image coordinates), so
//!   nothing of size `2n x 12` is ever stored and the cost is O(n) with no heap.
//! - Null-space dimensions N = 1, 2, 3 plus OpenCV's four-beta linearisation, each followed by
//!   five Gauss-Newton steps on the betas (Eq. 15), as OpenCV does; the candidate with the least
//!   reprojection error over the input wins, trying both signs of the betas. With four points
//!   (a four-dimensional null space) Gauss-Newton also starts from each null vector alone:
//!   on noise-free 4-point sets that lifts exact recoveries from 12/40 to 25/40 (and to 29/30
//!   after LM refinement).
//! - Planar (and near-planar) point sets, a known weak spot of OpenCV's EPnP, use three control
//!   points: the fourth block of `M^T M` is pinned by a large diagonal so the null vectors live in
//!   the first nine coordinates, and only the three in-plane distances constrain the betas.
//! - The pose follows from the reconstructed camera-frame points by orthogonal Procrustes
//!   (Horn / Umeyama without scale), with the sign of the betas chosen so points lie in front.
//! - Coincident or collinear points are a typed [`PoseError::Degenerate`], never a NaN pose.
//! - [`solve_minimal`], RANSAC's hypothesis solver: on five points in general position `M` is
//!   10 x 12, so its null space is exactly two-dimensional whatever the noise; Gauss-Jordan
//!   elimination of `M` (no 12 x 12 eigendecomposition) gives it, and the N = 2 betas (the only
//!   case whose null vectors are all in that kernel) give a pose, which two LM steps on the five
//!   points and two on the four that then fit best refine (so a sample with one outlier yields
//!   its four inliers' pose, a good start for local optimisation). About a quarter of
//!   [`solve`]'s instructions; exact on noise-free data. Other counts and planar sets go to
//!   [`solve`].

use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen, Vector3, SVD};

use crate::geometry::{Correspondence, Intrinsics, Pose, Subset};
use crate::pose::refine;
use crate::pose::PoseError;

/// Fewest correspondences EPnP accepts.
pub const MIN_POINTS: usize = 4;

/// Relative smallest-to-largest principal variance below which the set is treated as planar.
pub const PLANAR_RATIO: f64 = 1e-6;
/// Relative second-to-largest principal variance below which the set is collinear.
const COLLINEAR_RATIO: f64 = 1e-10;
/// Gauss-Newton steps on the betas, as in OpenCV.
const GAUSS_NEWTON_STEPS: usize = 5;

type Mat12 = SMatrix<f64, 12, 12>;
type Vec12 = SVector<f64, 12>;

/// A solved pose and how well it explains its input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpnpSolution {
    /// The LiDAR-to-camera pose.
    pub pose: Pose,
    /// Mean squared reprojection error over the input, pixels^2.
    pub mean_sq_error_px2: f64,
}

/// Control points in the LiDAR frame and the map from a point to its barycentric alphas.
#[derive(Debug, Clone, Copy)]
struct ControlFrame {
    /// `c_0` (centroid), metres.
    centroid: Vector3<f64>,
    /// Principal axes scaled by one over their standard deviation (rows), so
    /// `alpha_j = axes_row_j . (p - c_0)` for j = 1..3.
    scaled_axes: Matrix3<f64>,
    /// World control points `c_0..c_3`, metres.
    control: [Vector3<f64>; 4],
    /// 3 for planar sets, 4 otherwise.
    count: usize,
    /// Number of points.
    points: usize,
}

impl ControlFrame {
    /// Alphas `[a_0, a_1, a_2, a_3]` with `sum a_j = 1` (a_3 = 0 for planar sets).
    #[inline]
    fn alphas(&self, p: &Vector3<f64>) -> [f64; 4] {
        let d = self.scaled_axes * (p - self.centroid);
        if self.count == 3 {
            [1.0 - d.x - d.y, d.x, d.y, 0.0]
        } else {
            [1.0 - d.x - d.y - d.z, d.x, d.y, d.z]
        }
    }
}

/// Solves the pose from the selected correspondences.
///
/// Errors: [`PoseError::TooFewPoints`] under four points, [`PoseError::NonFinite`] for a
/// non-finite input or intrinsics, [`PoseError::Degenerate`] for coincident or collinear points
/// or when no candidate yields a finite pose.
pub fn solve(
    corr: &[Correspondence],
    subset: Subset<'_>,
    k: &Intrinsics,
) -> Result<EpnpSolution, PoseError> {
    if !k.is_valid() {
        return Err(PoseError::NonFinite);
    }
    let frame = control_frame(corr, subset)?;
    let mtm = accumulate_mtm(corr, subset, k, &frame);
    let null = null_space(&mtm);
    let (l, rho) = distance_system(&null, &frame);
    let mut best: Option<EpnpSolution> = None;
    for init in initial_betas(&l, &rho, &null, &frame) {
        let betas = gauss_newton(&l, &rho, init, frame.count);
        // The distance constraints fix the betas only up to sign: keep the sign that puts the
        // reconstructed points in front of the camera, or try both when that is ambiguous.
        for &sign in signs_to_try(corr, subset, &frame, &null, &betas) {
            let signed = betas.map(|b| b * sign);
            let Some(pose) = pose_from_betas(corr, subset, &frame, &null, &signed) else {
                continue;
            };
            let err = mean_sq_error(corr, subset, k, &pose);
            if err.is_finite() && best.is_none_or(|b| err < b.mean_sq_error_px2) {
                best = Some(EpnpSolution {
                    pose,
                    mean_sq_error_px2: err,
                });
            }
        }
    }
    best.ok_or(PoseError::Degenerate)
}

/// Points a sample must have for [`solve_minimal`]'s kernel path.
pub const KERNEL_POINTS: usize = 5;

/// Solves a minimal sample, as RANSAC's hypothesis step: five non-planar points by the
/// two-dimensional null space of `M` (found by Gauss-Jordan elimination, see the module doc) and
/// the N = 2 betas, then LM on the five points and LM on the four that fit best; any other
/// count, a planar set, or an ill-conditioned `M` by [`solve`]. Same errors as [`solve`].
pub fn solve_minimal(
    corr: &[Correspondence],
    subset: Subset<'_>,
    k: &Intrinsics,
) -> Result<EpnpSolution, PoseError> {
    if !k.is_valid() {
        return Err(PoseError::NonFinite);
    }
    let frame = control_frame(corr, subset)?;
    if frame.count != 4 || frame.points != KERNEL_POINTS {
        return solve(corr, subset, k);
    }
    // The sample, copied: the steps below select within it.
    let mut pts = [Correspondence::default(); KERNEL_POINTS];
    for (p, c) in pts.iter_mut().zip(subset.iter(corr)) {
        *p = *c;
    }
    let Some(pose) = kernel_pose(&pts, k, &frame) else {
        return solve(corr, subset, k);
    };
    // The N = 2 pose projects its sample exactly only before Procrustes makes it rigid (mean
    // squared errors of 10-300 px^2 at 1 px noise): LM brings it to the sample's least-squares
    // fit, then refits on the four points that fit best (`refine::fit_sample`).
    let pose = refine::fit_sample(&pts, k, &pose);
    Ok(EpnpSolution {
        pose,
        mean_sq_error_px2: mean_sq_error(&pts, Subset::All, k, &pose),
    })
}

/// The N = 2 pose of five points from the kernel of `M`, with the sign of the betas that puts
/// most of the reconstructed points in front of the camera (LM refines it; the other sign of
/// a sample that straddles the image plane is not worth a second Procrustes).
fn kernel_pose(pts: &[Correspondence], k: &Intrinsics, frame: &ControlFrame) -> Option<Pose> {
    let null = kernel_of_m(pts, Subset::All, k, frame)?;
    let (l, rho) = distance_system(&null, frame);
    let b = solve_columns(&l, &rho, [0, 1, 2])?;
    let (b1, b2) = two_betas(b[0], b[1], b[2]);
    // No Gauss-Newton on the betas: the LM steps refine the pose itself.
    let x: Vec12 = null[0] * b1 + null[1] * b2;
    let mut front = 0i32;
    for c in pts {
        let a = frame.alphas(&c.point_vec());
        let z = a[0] * x[2] + a[1] * x[5] + a[2] * x[8] + a[3] * x[11];
        front += if z > 0.0 { 1 } else { -1 };
    }
    let sign = if front >= 0 { 1.0 } else { -1.0 };
    pose_from_betas(
        pts,
        Subset::All,
        frame,
        &null,
        &[sign * b1, sign * b2, 0.0, 0.0],
    )
}

/// An orthonormal basis of the null space of the `10 x 12` matrix `M` of five points (EPnP
/// Eq. 7, two rows per point), by Gauss-Jordan elimination with full pivoting; the last two
/// entries are zero. `None` when `M` has rank below 10 (then [`solve`] decides).
fn kernel_of_m(
    corr: &[Correspondence],
    subset: Subset<'_>,
    k: &Intrinsics,
    frame: &ControlFrame,
) -> Option<[Vec12; 4]> {
    const ROWS: usize = 2 * KERNEL_POINTS;
    let mut m = [[0.0f64; 12]; ROWS];
    let mut scale = 0.0f64;
    for (i, c) in subset.iter(corr).take(KERNEL_POINTS).enumerate() {
        let a = frame.alphas(&c.point_vec());
        let [u, v] = k.normalise(c.pixel);
        for j in 0..4 {
            m[2 * i][3 * j] = a[j];
            m[2 * i][3 * j + 2] = -a[j] * u;
            m[2 * i + 1][3 * j + 1] = a[j];
            m[2 * i + 1][3 * j + 2] = -a[j] * v;
        }
    }
    for row in &m {
        for x in row {
            scale = scale.max(x.abs());
        }
    }
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let mut pivot_col = [0usize; ROWS];
    let mut is_pivot = [false; 12];
    for r in 0..ROWS {
        let (mut pi, mut pj, mut pv) = (r, 0usize, 0.0f64);
        for (i, row) in m.iter().enumerate().skip(r) {
            for (j, x) in row.iter().enumerate() {
                if !is_pivot[j] && x.abs() > pv {
                    (pi, pj, pv) = (i, j, x.abs());
                }
            }
        }
        if pv.is_nan() || pv <= 1e-9 * scale {
            return None;
        }
        m.swap(r, pi);
        pivot_col[r] = pj;
        is_pivot[pj] = true;
        let inv = 1.0 / m[r][pj];
        for x in m[r].iter_mut() {
            *x *= inv;
        }
        let pivot_row = m[r];
        for (i, row) in m.iter_mut().enumerate() {
            let f = row[pj];
            if i != r && f != 0.0 {
                for (x, p) in row.iter_mut().zip(&pivot_row) {
                    *x -= f * p;
                }
            }
        }
    }
    let mut null = [Vec12::zeros(); 4];
    let mut found = 0;
    for f in 0..12 {
        if is_pivot[f] || found == 2 {
            continue;
        }
        let v = &mut null[found];
        v[f] = 1.0;
        for r in 0..ROWS {
            v[pivot_col[r]] = -m[r][f];
        }
        found += 1;
    }
    // Gram-Schmidt, so the basis is conditioned like the eigenvectors `solve` uses.
    let n0 = null[0].norm();
    null[0] /= n0;
    let d = null[1].dot(&null[0]);
    null[1] -= null[0] * d;
    let n1 = null[1].norm();
    if !(n1.is_finite() && n1 > 1e-12) {
        return None;
    }
    null[1] /= n1;
    Some(null)
}

/// Mean squared reprojection error of `pose` over the selection, pixels^2; a point behind the
/// camera costs `1e12`.
pub fn mean_sq_error(
    corr: &[Correspondence],
    subset: Subset<'_>,
    k: &Intrinsics,
    pose: &Pose,
) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for c in subset.iter(corr) {
        sum += c.squared_error(pose, k).unwrap_or(1e12);
        n += 1;
    }
    if n == 0 {
        f64::INFINITY
    } else {
        sum / n as f64
    }
}

/// Centroid and principal axes of the selected points; classifies degenerate and planar sets.
fn control_frame(corr: &[Correspondence], subset: Subset<'_>) -> Result<ControlFrame, PoseError> {
    let mut n = 0usize;
    let mut sum = Vector3::zeros();
    for c in subset.iter(corr) {
        if !c.is_finite() {
            return Err(PoseError::NonFinite);
        }
        sum += c.point_vec();
        n += 1;
    }
    if n < MIN_POINTS {
        return Err(PoseError::TooFewPoints {
            needed: MIN_POINTS,
            got: n,
        });
    }
    let centroid = sum / n as f64;
    let mut cov = Matrix3::zeros();
    for c in subset.iter(corr) {
        let d = c.point_vec() - centroid;
        cov += d * d.transpose();
    }
    cov /= n as f64;
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_unstable_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let lam = [
        eig.eigenvalues[order[0]],
        eig.eigenvalues[order[1]],
        eig.eigenvalues[order[2]],
    ];
    let scale2 = centroid.norm_squared().max(1.0);
    // Written so that NaN variances count as degenerate too.
    let at_most = |x: f64, floor: f64| x.is_nan() || x <= floor;
    if at_most(lam[0], 1e-18 * scale2) || at_most(lam[1], COLLINEAR_RATIO * lam[0]) {
        return Err(PoseError::Degenerate);
    }
    let count = if lam[2] > PLANAR_RATIO * lam[0] { 4 } else { 3 };
    let mut scaled_axes = Matrix3::zeros();
    let mut control = [centroid; 4];
    for j in 0..3 {
        let axis = eig.eigenvectors.column(order[j]).into_owned();
        let sd = libm::sqrt(lam[j].max(0.0));
        if j < count - 1 {
            scaled_axes.set_row(j, &(axis / sd).transpose());
            control[j + 1] = centroid + axis * sd;
        }
    }
    Ok(ControlFrame {
        centroid,
        scaled_axes,
        control,
        count,
        points: n,
    })
}

/// Accumulates `M^T M` (EPnP Eq. 7) without storing `M`. Each point adds `A (x) B` with
/// `A = alpha alpha^T` and `B = [[1, 0, -u], [0, 1, -v], [-u, -v, u^2 + v^2]]` in normalised
/// image coordinates `(u, v)`.
fn accumulate_mtm(
    corr: &[Correspondence],
    subset: Subset<'_>,
    k: &Intrinsics,
    frame: &ControlFrame,
) -> Mat12 {
    // Per control-point pair (j <= l): sums of a_j a_l * {1, u, v, u^2 + v^2}.
    let mut sums = [[0.0f64; 4]; 10];
    for c in subset.iter(corr) {
        let a = frame.alphas(&c.point_vec());
        let [u, v] = k.normalise(c.pixel);
        let w = u * u + v * v;
        let mut p = 0;
        for j in 0..4 {
            for l in j..4 {
                let aa = a[j] * a[l];
                let s = &mut sums[p];
                s[0] += aa;
                s[1] += aa * u;
                s[2] += aa * v;
                s[3] += aa * w;
                p += 1;
            }
        }
    }
    let mut m = Mat12::zeros();
    let mut p = 0;
    for j in 0..4 {
        for l in j..4 {
            let [s1, su, sv, sw] = sums[p];
            let block = Matrix3::new(s1, 0.0, -su, 0.0, s1, -sv, -su, -sv, sw);
            m.fixed_view_mut::<3, 3>(3 * j, 3 * l).copy_from(&block);
            if j != l {
                m.fixed_view_mut::<3, 3>(3 * l, 3 * j)
                    .copy_from(&block.transpose());
            }
            p += 1;
        }
    }
    if frame.count == 3 {
        // Pin the unused fourth control point far from the null space.
        let pin = 1e3 * (m.trace().abs() + 1.0);
        for i in 9..12 {
            for j in 0..12 {
                m[(i, j)] = 0.0;
                m[(j, i)] = 0.0;
            }
            m[(i, i)] = pin;
        }
    }
    m
}

/// The four eigenvectors of `M^T M` with the smallest eigenvalues, smallest first.
fn null_space(mtm: &Mat12) -> [Vec12; 4] {
    let eig = SymmetricEigen::new(*mtm);
    let mut order = [0usize; 12];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i;
    }
    order.sort_unstable_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let col = |i: usize| eig.eigenvectors.column(order[i]).into_owned();
    [col(0), col(1), col(2), col(3)]
}

/// Control-point pairs whose distances constrain the betas.
const PAIRS4: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
const PAIRS3: [(usize, usize); 3] = [(0, 1), (0, 2), (1, 2)];

fn pairs(count: usize) -> &'static [(usize, usize)] {
    if count == 3 {
        &PAIRS3
    } else {
        &PAIRS4
    }
}

/// The 6 x 10 system `L beta_bar = rho` of EPnP Eq. 13, with the columns ordered
/// `b11 b12 b22 b13 b23 b33 b14 b24 b34 b44` (OpenCV's order). Unused rows are zero.
fn distance_system(null: &[Vec12; 4], frame: &ControlFrame) -> ([[f64; 10]; 6], [f64; 6]) {
    let mut l = [[0.0; 10]; 6];
    let mut rho = [0.0; 6];
    for (row, &(a, b)) in pairs(frame.count).iter().enumerate() {
        let dv: [Vector3<f64>; 4] = core::array::from_fn(|k| {
            Vector3::new(
                null[k][3 * a] - null[k][3 * b],
                null[k][3 * a + 1] - null[k][3 * b + 1],
                null[k][3 * a + 2] - null[k][3 * b + 2],
            )
        });
        let d = |i: usize, j: usize| dv[i].dot(&dv[j]);
        l[row] = [
            d(0, 0),
            2.0 * d(0, 1),
            d(1, 1),
            2.0 * d(0, 2),
            2.0 * d(1, 2),
            d(2, 2),
            2.0 * d(0, 3),
            2.0 * d(1, 3),
            2.0 * d(2, 3),
            d(3, 3),
        ];
        rho[row] = (frame.control[a] - frame.control[b]).norm_squared();
    }
    (l, rho)
}

/// Least squares on the chosen columns of `L` (normal equations with a tiny ridge).
fn solve_columns<const C: usize>(
    l: &[[f64; 10]; 6],
    rho: &[f64; 6],
    cols: [usize; C],
) -> Option<[f64; C]> {
    let mut ata = SMatrix::<f64, C, C>::zeros();
    let mut atb = SVector::<f64, C>::zeros();
    for r in 0..6 {
        for i in 0..C {
            atb[i] += l[r][cols[i]] * rho[r];
            for j in 0..C {
                ata[(i, j)] += l[r][cols[i]] * l[r][cols[j]];
            }
        }
    }
    let ridge = 1e-12 * (ata.trace().abs() + 1e-300);
    for i in 0..C {
        ata[(i, i)] += ridge;
    }
    let x = ata.cholesky()?.solve(&atb);
    x.iter()
        .all(|v| v.is_finite())
        .then(|| core::array::from_fn(|i| x[i]))
}

/// Initial betas: the closed form for N = 1 and the linearisations for N = 2, 3 and four betas.
fn initial_betas(
    l: &[[f64; 10]; 6],
    rho: &[f64; 6],
    null: &[Vec12; 4],
    frame: &ControlFrame,
) -> heapless::Vec<[f64; 4], 8> {
    let mut out = heapless::Vec::new();
    // N = 1: beta = sum ||dv|| ||dc|| / sum ||dv||^2 (EPnP section 3.3).
    if let Some(b) = single_beta(&null[0], frame) {
        let _ = out.push([b, 0.0, 0.0, 0.0]);
    }
    // N = 2: b11, b12, b22.
    if let Some(b) = solve_columns(l, rho, [0, 1, 2]) {
        let (b1, b2) = two_betas(b[0], b[1], b[2]);
        let _ = out.push([b1, b2, 0.0, 0.0]);
    }
    if frame.count == 4 {
        // N = 3: b11, b12, b22, b13, b23.
        if let Some(b) = solve_columns(l, rho, [0, 1, 2, 3, 4]) {
            let (b1, b2) = two_betas(b[0], b[1], b[2]);
            let b3 = if b1 != 0.0 { b[3] / b1 } else { 0.0 };
            let _ = out.push([b1, b2, b3, 0.0]);
        }
        // Four points leave a four-dimensional null space where the linearisations are poor
        // starts: also start Gauss-Newton from each remaining null vector alone.
        if frame.points < 5 {
            for (k, v) in null.iter().enumerate().skip(1) {
                if let Some(b) = single_beta(v, frame) {
                    let mut init = [0.0; 4];
                    init[k] = b;
                    let _ = out.push(init);
                }
            }
        }
        // Four betas, linearised through b11, b12, b13, b14 (OpenCV's approximation 1).
        if let Some(b) = solve_columns(l, rho, [0, 1, 3, 6]) {
            let b1 = libm::sqrt(b[0].abs());
            let s = if b[0] < 0.0 { -1.0 } else { 1.0 };
            if b1 > 0.0 {
                let _ = out.push([s * b1, s * b[1] / b1, s * b[2] / b1, s * b[3] / b1]);
            }
        }
    }
    out
}

/// The N = 1 closed form `beta = sum ||dv|| ||dc|| / sum ||dv||^2` for one null vector.
fn single_beta(v: &Vec12, frame: &ControlFrame) -> Option<f64> {
    let (mut num, mut den) = (0.0, 0.0);
    for &(a, b) in pairs(frame.count) {
        let dv = Vector3::new(
            v[3 * a] - v[3 * b],
            v[3 * a + 1] - v[3 * b + 1],
            v[3 * a + 2] - v[3 * b + 2],
        );
        num += dv.norm() * (frame.control[a] - frame.control[b]).norm();
        den += dv.norm_squared();
    }
    (den > 0.0).then(|| num / den)
}

/// Recovers `(beta_1, beta_2)` from `b11 = beta_1^2`, `b12 = beta_1 beta_2`, `b22 = beta_2^2`.
fn two_betas(b11: f64, b12: f64, b22: f64) -> (f64, f64) {
    let (mut b1, b2) = if b11 < 0.0 {
        (
            libm::sqrt(-b11),
            if b22 < 0.0 { libm::sqrt(-b22) } else { 0.0 },
        )
    } else {
        (
            libm::sqrt(b11),
            if b22 > 0.0 { libm::sqrt(b22) } else { 0.0 },
        )
    };
    if b12 < 0.0 {
        b1 = -b1;
    }
    (b1, b2)
}

/// The ten products `b11 b12 b22 b13 b23 b33 b14 b24 b34 b44` of the betas.
fn beta_products(b: &[f64; 4]) -> [f64; 10] {
    [
        b[0] * b[0],
        b[0] * b[1],
        b[1] * b[1],
        b[0] * b[2],
        b[1] * b[2],
        b[2] * b[2],
        b[0] * b[3],
        b[1] * b[3],
        b[2] * b[3],
        b[3] * b[3],
    ]
}

/// Gauss-Newton on `sum (rho - L beta_bar(beta))^2` (EPnP Eq. 15), damped so rank-deficient
/// planar systems stay solvable. Uses 3 betas for planar sets, 4 otherwise.
fn gauss_newton(l: &[[f64; 10]; 6], rho: &[f64; 6], init: [f64; 4], count: usize) -> [f64; 4] {
    let nb = if count == 3 { 3 } else { 4 };
    let mut b = init;
    for _ in 0..GAUSS_NEWTON_STEPS {
        let mut jtj = SMatrix::<f64, 4, 4>::zeros();
        let mut jtr = SVector::<f64, 4>::zeros();
        for r in 0..pairs(count).len() {
            let li = &l[r];
            let j = [
                2.0 * li[0] * b[0] + li[1] * b[1] + li[3] * b[2] + li[6] * b[3],
                li[1] * b[0] + 2.0 * li[2] * b[1] + li[4] * b[2] + li[7] * b[3],
                li[3] * b[0] + li[4] * b[1] + 2.0 * li[5] * b[2] + li[8] * b[3],
                li[6] * b[0] + li[7] * b[1] + li[8] * b[2] + 2.0 * li[9] * b[3],
            ];
            let bp = beta_products(&b);
            let res = rho[r] - (0..10).map(|c| li[c] * bp[c]).sum::<f64>();
            for p in 0..nb {
                jtr[p] += j[p] * res;
                for q in 0..nb {
                    jtj[(p, q)] += j[p] * j[q];
                }
            }
        }
        for p in nb..4 {
            jtj[(p, p)] = 1.0;
        }
        let ridge = 1e-12 * (jtj.trace().abs() + 1e-300);
        for p in 0..4 {
            jtj[(p, p)] += ridge;
        }
        let Some(ch) = jtj.cholesky() else { break };
        let dx = ch.solve(&jtr);
        if !dx.iter().all(|v| v.is_finite()) {
            break;
        }
        for p in 0..nb {
            b[p] += dx[p];
        }
    }
    b
}

/// Signs of the betas worth trying: the one that puts every reconstructed point in front of the
/// camera, or both when the reconstruction straddles the image plane.
fn signs_to_try(
    corr: &[Correspondence],
    subset: Subset<'_>,
    frame: &ControlFrame,
    null: &[Vec12; 4],
    betas: &[f64; 4],
) -> &'static [f64] {
    let x: Vec12 =
        null[0] * betas[0] + null[1] * betas[1] + null[2] * betas[2] + null[3] * betas[3];
    let (mut front, mut behind) = (false, false);
    for c in subset.iter(corr) {
        let a = frame.alphas(&c.point_vec());
        let z = a[0] * x[2] + a[1] * x[5] + a[2] * x[8] + a[3] * x[11];
        front |= z > 0.0;
        behind |= z < 0.0;
    }
    match (front, behind) {
        (true, false) => &[1.0],
        (false, true) => &[-1.0],
        _ => &[1.0, -1.0],
    }
}

/// Camera-frame control points from betas, then the pose by orthogonal Procrustes between the
/// LiDAR points and their reconstructions `sum_j alpha_ij c_j^c`. The caller tries both signs.
fn pose_from_betas(
    corr: &[Correspondence],
    subset: Subset<'_>,
    frame: &ControlFrame,
    null: &[Vec12; 4],
    betas: &[f64; 4],
) -> Option<Pose> {
    let x: Vec12 =
        null[0] * betas[0] + null[1] * betas[1] + null[2] * betas[2] + null[3] * betas[3];
    let cc: [Vector3<f64>; 4] =
        core::array::from_fn(|j| Vector3::new(x[3 * j], x[3 * j + 1], x[3 * j + 2]));
    let mut n = 0usize;
    let mut sum_c = Vector3::zeros();
    let mut h = Matrix3::zeros();
    for c in subset.iter(corr) {
        let pw = c.point_vec();
        let a = frame.alphas(&pw);
        let pc = cc[0] * a[0] + cc[1] * a[1] + cc[2] * a[2] + cc[3] * a[3];
        sum_c += pc;
        h += pc * (pw - frame.centroid).transpose();
        n += 1;
    }
    let mean_c = sum_c / n as f64;
    procrustes(&h, &mean_c, &frame.centroid)
}

/// Rotation maximising `tr(R^T H)` with `H = sum p_c (p_w - mean_w)^T`, and `t = mean_c - R mean_w`.
fn procrustes(h: &Matrix3<f64>, mean_c: &Vector3<f64>, mean_w: &Vector3<f64>) -> Option<Pose> {
    let svd = SVD::new(*h, true, true);
    let u = svd.u?;
    let vt = svd.v_t?;
    let d = (u * vt).determinant();
    let s = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, if d < 0.0 { -1.0 } else { 1.0 }));
    let r = u * s * vt;
    let t = mean_c - r * mean_w;
    let pose = Pose::new(nalgebra::Rotation3::from_matrix_unchecked(r), t);
    pose.is_finite().then_some(pose)
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use crate::rng::SplitMix64;

    fn kitti_k() -> Intrinsics {
        Intrinsics::new(721.5377, 721.5377, 609.5593, 172.854)
    }

    fn scene(n: usize, seed: u64, planar: bool, noise_px: f64) -> (Pose, [Correspondence; 64]) {
        let mut rng = SplitMix64::new(seed);
        let pose = Pose::from_axis_angle(
            Vector3::new(
                rng.uniform(-0.5, 0.5),
                rng.uniform(-0.5, 0.5),
                rng.uniform(-3.0, 3.0),
            ),
            Vector3::new(
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
            ),
        );
        let inv = pose.inverse();
        let k = kitti_k();
        let mut out = [Correspondence::default(); 64];
        for c in out.iter_mut().take(n) {
            let z = rng.uniform(4.0, 40.0);
            let pc = Vector3::new(
                (rng.uniform(0.0, 1242.0) - k.cx) / k.fx * z,
                if planar {
                    1.6
                } else {
                    (rng.uniform(0.0, 375.0) - k.cy) / k.fy * z
                },
                z,
            );
            let pw = inv.transform(&pc);
            let uv = k.project(&pc).unwrap();
            *c = Correspondence::new(
                [pw.x, pw.y, pw.z],
                [
                    uv[0] + rng.uniform(-noise_px, noise_px),
                    uv[1] + rng.uniform(-noise_px, noise_px),
                ],
            );
        }
        (pose, out)
    }

    fn pose_err(a: &Pose, b: &Pose) -> (f64, f64) {
        (
            crate::protocol::metrics::geodesic_deg(a, b),
            crate::protocol::metrics::rte(a, b),
        )
    }

    #[test]
    fn noise_free_general() {
        for seed in 0..50 {
            let (gt, c) = scene(50, seed, false, 0.0);
            let sol = solve(&c[..50], Subset::All, &kitti_k()).unwrap();
            let (r, t) = pose_err(&gt, &sol.pose);
            assert!(r < 1e-6 && t < 1e-6, "seed {seed}: {r} deg {t} m");
        }
    }

    #[test]
    fn noise_free_planar() {
        for seed in 0..50 {
            let (gt, c) = scene(40, seed, true, 0.0);
            let sol = solve(&c[..40], Subset::All, &kitti_k()).unwrap();
            let (r, t) = pose_err(&gt, &sol.pose);
            assert!(r < 1e-6 && t < 1e-6, "seed {seed}: {r} deg {t} m");
        }
    }

    #[test]
    fn minimal_counts_noise_free() {
        for n in 4..=6 {
            let mut ok = 0;
            for seed in 0..40 {
                let (gt, c) = scene(n, 100 + seed, false, 0.0);
                let sol = solve(&c[..n], Subset::All, &kitti_k()).unwrap();
                let (r, t) = pose_err(&gt, &sol.pose);
                assert!(sol.pose.is_finite());
                if r < 1e-3 && t < 1e-3 {
                    ok += 1;
                }
            }
            // Four points leave a four-dimensional null space that the linearised betas do not
            // always solve (measured 25/40 within 1e-3; LM on top fixes most, see
            // tests/pose_estimation.rs). Five and six points: 40/40.
            let need = if n == 4 { 22 } else { 40 };
            std::println!("n = {n}: {ok}/40");
            assert!(ok >= need, "n = {n}: {ok}/40 exact");
        }
    }

    #[test]
    fn minimal_solver_is_exact_on_five_noise_free_points() {
        for seed in 0..40 {
            let (gt, c) = scene(5, 300 + seed, false, 0.0);
            let sol = solve_minimal(&c[..5], Subset::All, &kitti_k()).unwrap();
            let (r, t) = pose_err(&gt, &sol.pose);
            assert!(r < 1e-6 && t < 1e-6, "seed {seed}: {r} deg {t} m");
            assert!(sol.mean_sq_error_px2 < 1e-9);
        }
    }

    #[test]
    fn minimal_solver_fits_like_the_full_one_under_noise() {
        // One pixel of noise on five points: the kernel path's pose is as close to the truth as
        // full EPnP's (measured when written: at most 0.17 deg worse, better on 27 of 40).
        let (mut worst, mut closer) = (0.0f64, 0);
        for seed in 0..40 {
            let (gt, c) = scene(5, 500 + seed, false, 1.0);
            let fast = solve_minimal(&c[..5], Subset::All, &kitti_k()).unwrap();
            let full = solve(&c[..5], Subset::All, &kitti_k()).unwrap();
            let d = pose_err(&gt, &fast.pose).0 - pose_err(&gt, &full.pose).0;
            worst = worst.max(d);
            closer += usize::from(d <= 0.0);
            assert!(
                fast.mean_sq_error_px2 < 10.0,
                "seed {seed}: {}",
                fast.mean_sq_error_px2
            );
        }
        std::println!("kernel path closer on {closer}/40, worst extra error {worst} deg");
        assert!(worst < 0.3, "{worst} deg");
        assert!(closer >= 15, "{closer}/40");
    }

    #[test]
    fn a_sample_with_one_outlier_often_gives_the_pose_of_its_four_inliers() {
        // Four noise-free inliers and one point 36 px off.
        let (mut fast_ok, mut full_ok) = (0, 0);
        for seed in 0..40 {
            let (gt, mut c) = scene(5, 900 + seed, false, 0.0);
            let o = (seed % 5) as usize;
            c[o].pixel = [c[o].pixel[0] + 30.0, c[o].pixel[1] - 20.0];
            let fast = solve_minimal(&c[..5], Subset::All, &kitti_k()).unwrap();
            let full = solve(&c[..5], Subset::All, &kitti_k()).unwrap();
            fast_ok += usize::from(pose_err(&gt, &fast.pose).0 < 0.05);
            full_ok += usize::from(pose_err(&gt, &full.pose).0 < 0.05);
        }
        std::println!("within 0.05 deg: kernel path {fast_ok}/40, full EPnP {full_ok}/40");
        // Measured when written: 18/40 against 0/40 (a grosser outlier defeats both mostly).
        assert!(fast_ok >= 15 && full_ok < 5, "{fast_ok} vs {full_ok}");
    }

    #[test]
    fn minimal_solver_hands_other_sets_to_solve() {
        for (n, planar) in [(6, false), (4, false), (5, true), (20, false)] {
            let (_, c) = scene(n, 77, planar, 0.5);
            assert_eq!(
                solve_minimal(&c[..n], Subset::All, &kitti_k()),
                solve(&c[..n], Subset::All, &kitti_k()),
                "n = {n}, planar {planar}"
            );
        }
        let same = [Correspondence::new([5.0, 1.0, 0.5], [600.0, 170.0]); 5];
        assert_eq!(
            solve_minimal(&same, Subset::All, &kitti_k()),
            Err(PoseError::Degenerate)
        );
    }

    #[test]
    fn degenerate_sets_are_typed_errors() {
        let k = kitti_k();
        let same = [Correspondence::new([5.0, 1.0, 0.5], [600.0, 170.0]); 10];
        assert_eq!(solve(&same, Subset::All, &k), Err(PoseError::Degenerate));
        let line: [Correspondence; 10] = core::array::from_fn(|i| {
            Correspondence::new([5.0 + i as f64, 1.0, 0.5], [600.0 + i as f64, 170.0])
        });
        assert_eq!(solve(&line, Subset::All, &k), Err(PoseError::Degenerate));
        assert_eq!(
            solve(&line[..3], Subset::All, &k),
            Err(PoseError::TooFewPoints { needed: 4, got: 3 })
        );
        let mut nan = line;
        nan[3].point[1] = f64::NAN;
        assert_eq!(solve(&nan, Subset::All, &k), Err(PoseError::NonFinite));
        let bad_k = Intrinsics::new(0.0, 700.0, 600.0, 180.0);
        assert_eq!(solve(&line, Subset::All, &bad_k), Err(PoseError::NonFinite));
    }

    #[test]
    fn subset_selects() {
        let (gt, mut c) = scene(30, 9, false, 0.0);
        // Corrupt the points the subset leaves out.
        let keep: [usize; 20] = core::array::from_fn(|i| i);
        for x in c[20..30].iter_mut() {
            x.pixel = [10.0, 10.0];
        }
        let sol = solve(&c[..30], Subset::Indices(&keep), &kitti_k()).unwrap();
        let (r, t) = pose_err(&gt, &sol.pose);
        assert!(r < 1e-6 && t < 1e-6);
        let mut mask = [false; 30];
        mask[..20].fill(true);
        let sol = solve(&c[..30], Subset::Mask(&mask), &kitti_k()).unwrap();
        assert!(pose_err(&gt, &sol.pose).0 < 1e-6);
    }
}
