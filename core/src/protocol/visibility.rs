//! Which points of a sweep the camera sees: in front of it and inside the (cropped) image under
//! a LiDAR -> camera pose (Eq. 1, `lambda [u v 1]^T = K T [x y z 1]^T`). A frame with no such
//! point cannot be registered (there is nothing to match), so that is a typed error here rather
//! than a silent failure later in PnP.

use crate::frontend::FrontendError;
use crate::geometry::{Intrinsics, Pose};
use nalgebra::Vector3;

/// Counts the points that project into `[0, width) x [0, height)` pixels (pixel centres at
/// integers, so the image spans `-0.5 .. width - 0.5`) with positive depth under `pose`, and
/// writes their indices into `visible` (as many as fit). Errors: empty sweep, non-finite point,
/// invalid intrinsics, no point in view.
pub fn points_in_view(
    points: &[[f32; 4]],
    pose: &Pose,
    k: &Intrinsics,
    width: usize,
    height: usize,
    visible: &mut [u32],
) -> Result<usize, FrontendError> {
    if points.is_empty() {
        return Err(FrontendError::EmptyInput);
    }
    if !k.is_valid() || !pose.is_finite() || width == 0 || height == 0 {
        return Err(FrontendError::InvalidConfig);
    }
    let (w, h) = (width as f64 - 0.5, height as f64 - 0.5);
    let mut n = 0usize;
    for (i, p) in points.iter().enumerate() {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(FrontendError::NonFinite { index: i });
        }
        let x = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let Some([u, v]) = k.project(&pose.transform(&x)) else {
            continue;
        };
        if u >= -0.5 && u < w && v >= -0.5 && v < h {
            if let Some(slot) = visible.get_mut(n) {
                *slot = i as u32;
            }
            n += 1;
        }
    }
    if n == 0 {
        return Err(FrontendError::NothingInView);
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// LiDAR x forward -> camera z forward, y left -> camera -x, z up -> camera -y.
    fn lidar_to_cam() -> Pose {
        let r = Rotation3::from_matrix(&nalgebra::Matrix3::new(
            0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0,
        ));
        Pose::new(r, Vector3::zeros())
    }

    #[test]
    fn front_points_are_seen_and_behind_ones_are_not() {
        let k = Intrinsics::new(100.0, 100.0, 50.0, 25.0);
        let pts = [
            [10.0, 0.0, 0.0, 0.1],
            [-10.0, 0.0, 0.0, 0.1],
            [10.0, 50.0, 0.0, 0.1],
        ];
        let mut vis = [0u32; 3];
        let n = points_in_view(&pts, &lidar_to_cam(), &k, 100, 50, &mut vis).unwrap();
        assert_eq!((n, vis[0]), (1, 0));
        let behind = [[-10.0, 0.0, 0.0, 0.1], [-3.0, 1.0, 0.5, 0.2]];
        let e = points_in_view(&behind, &lidar_to_cam(), &k, 100, 50, &mut vis);
        assert_eq!(e, Err(FrontendError::NothingInView));
        let e = points_in_view(&[], &lidar_to_cam(), &k, 100, 50, &mut vis);
        assert_eq!(e, Err(FrontendError::EmptyInput));
    }
}
