//! Pose estimation: 3D-2D correspondences in, the LiDAR -> camera extrinsic out (paper
//! section 3.5).
//!
//! The matches of [`crate::matching`], lifted to 3D through the index map
//! ([`crate::pipeline::build_correspondences`]), are [`Correspondence`]s `(X_i, x_i)`: a point
//! in the LiDAR frame, metres, and its pixel in the cropped camera image. This stage finds the
//! pose `T = [R | t]` minimising the reprojection error `||pi(K (R X_i + t)) - x_i||` of the
//! largest consistent subset, in `f64`, and allocates nothing. Its parts, in the order a frame
//! meets them:
//!
//! 1. [`sampler`]: the minimal samples RANSAC draws, uniform or PROSAC's progressive draws from
//!    the best-scored matches (Chum and Matas 2005), from a caller-seeded
//!    [`SplitMix64`](crate::rng::SplitMix64).
//! 2. [`epnp`]: EPnP (Lepetit, Moreno-Noguer and Fua 2009), `M x = 0` over four control points,
//!    the hypothesis solver on every sample ([`epnp::solve_minimal`], five points) and the refit
//!    on inliers ([`epnp::solve`]); at least [`epnp::MIN_POINTS`] correspondences.
//! 3. [`ransac`]: the consensus loop, [`ransac::estimate`]: inlier threshold `tau` (6 px in the
//!    paper), an adaptive iteration count `N = log(1 - p) / log(1 - w^s)` under a cap, SPRT early
//!    rejection and LO-RANSAC; it writes the inlier mask into caller storage.
//! 4. [`refine`]: Levenberg-Marquardt on SE(3) over the inliers,
//!    `(J^T J + lambda diag(J^T J)) xi = -J^T r`.
//!
//! Every failure is a [`PoseError`]: too few points, a degenerate configuration, no consensus,
//! non-finite input or an invalid setting. The geometry these share ([`Pose`], [`Intrinsics`],
//! [`Correspondence`]) lives in [`crate::geometry`], beside the other stages that use it.
//!
//! [`Pose`]: crate::geometry::Pose
//! [`Intrinsics`]: crate::geometry::Intrinsics
//! [`Correspondence`]: crate::geometry::Correspondence

pub mod epnp;
pub mod error;
pub mod ransac;
pub mod refine;
pub mod sampler;

pub use error::PoseError;
