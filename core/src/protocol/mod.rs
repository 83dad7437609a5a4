//! The evaluation protocol (paper section 4.1): how a frame is perturbed, which points count as
//! seen, and how a result is scored. None of it runs in the car; it is here, in the core, so that
//! the host's evaluation, the dataset builder and the tests draw and score frames one way.
//!
//! 1. [`perturbation`]: rotate the sweep about z by `yaw ~ U[0, 2 pi)`, project, translate by
//!    `tx, ty ~ U[-10, 10] m`; the ground truth `T_gt = T_calib P^-1`, seeded.
//! 2. [`visibility`]: the points in front of the camera and inside the cropped image under a pose
//!    (Eq. 1, `lambda [u v 1]^T = K T [x y z 1]^T`).
//! 3. [`metrics`]: RTE `||t_gt - t_est||` (m), RRE (sum of |Euler angles| of `R_gt^-1 R_est`,
//!    deg), the geodesic angle, and the Acc / bad-rate predicates.

pub mod metrics;
pub mod perturbation;
pub mod visibility;

pub use perturbation::{perturb_and_project, Perturbation, PerturbedFrame};
pub use visibility::points_in_view;
