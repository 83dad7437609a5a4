//! The registration figure (the paper's appendix figure): the sweep projected on the camera image
//! under several extrinsics (typically the input, the estimate and the ground truth), one panel
//! each, stacked vertically, points coloured by depth, each panel titled with its errors in the
//! embedded bitmap font ([`crate::report::font`]).

use eepnet_core::protocol::metrics::RegistrationError;
use eepnet_core::{Intrinsics, Pose};
use image::{Rgb, RgbImage};
use nalgebra::Vector3;

use crate::report::font::{draw_text, GLYPH_H};
use crate::report::picture::stack;
use crate::run::register::FrameOutcome;

/// Nearest and farthest depth of the colour ramp, metres (near red, far blue).
pub const DEPTH_RANGE_M: (f64, f64) = (3.0, 40.0);

/// One panel of [`registration_figure`].
#[derive(Debug, Clone)]
pub struct Panel {
    /// Title, e.g. `"estimate"`.
    pub title: String,
    /// The LiDAR -> camera extrinsic to project with; `None` draws the bare image with the title
    /// (e.g. "estimate: no pose").
    pub pose: Option<Pose>,
    /// Errors of `pose` against the ground truth, written after the title when known.
    pub error: Option<RegistrationError>,
}

/// A jet-like ramp for depth: red (near) - yellow - green - cyan - blue (far).
pub fn depth_colour(depth_m: f64) -> [u8; 3] {
    let (lo, hi) = DEPTH_RANGE_M;
    let t = ((depth_m - lo) / (hi - lo)).clamp(0.0, 1.0);
    let h = t * 4.0;
    let f = |x: f64| (x.clamp(0.0, 1.0) * 255.0) as u8;
    match h as u32 {
        0 => [255, f(h), 0],
        1 => [f(2.0 - h), 255, 0],
        2 => [0, 255, f(h - 2.0)],
        _ => [0, f(4.0 - h), 255],
    }
}

/// Text of a panel's title line.
pub fn panel_title(p: &Panel) -> String {
    match (&p.pose, &p.error) {
        (None, _) => format!("{}: no pose", p.title),
        (Some(_), Some(e)) => format!(
            "{}: RRE {:.2} deg  RTE {:.3} m  (geodesic {:.2} deg)",
            p.title, e.rre_deg, e.rte_m, e.geodesic_deg
        ),
        (Some(_), None) => p.title.clone(),
    }
}

/// The usual panels for a pipeline outcome: the input extrinsic (the recorded calibration, off
/// by the perturbation when there is one), the estimate ("no pose" when there is none) and, when
/// known, the ground truth; each titled with its errors against the ground truth. Draw them
/// with the sweep as the pose saw it ([`crate::run::register::posed_points`]).
pub fn outcome_panels(o: &FrameOutcome) -> Vec<Panel> {
    let err = |p: &Option<Pose>| match (p, &o.gt) {
        (Some(p), Some(gt)) => Some(RegistrationError::between(gt, p)),
        _ => None,
    };
    let est = o.result.as_ref().ok().map(|r| r.pose);
    let mut panels = vec![
        Panel {
            title: "input".into(),
            pose: o.input,
            error: err(&o.input),
        },
        Panel {
            title: "estimate".into(),
            pose: est,
            error: err(&est),
        },
    ];
    if o.gt.is_some() {
        panels.push(Panel {
            title: "ground truth".into(),
            pose: o.gt,
            error: None,
        });
    }
    panels
}

/// Draws `points` (`[x, y, z, _]`, LiDAR frame, metres) projected through each panel's pose and
/// `k` on a dimmed copy of `image`, and stacks the panels vertically. Points are 2 x 2 pixels
/// (3 x 3 above 1600 px width), drawn far to near so near points stay on top.
pub fn registration_figure(
    image: &eepnet_io::rgb::RgbImage,
    k: &Intrinsics,
    points: &[[f32; 4]],
    panels: &[Panel],
) -> RgbImage {
    let (w, h) = (image.width as u32, image.height as u32);
    let base = RgbImage::from_fn(w, h, |x, y| {
        let i = 3 * (y as usize * image.width + x as usize);
        let px = |c: usize| (f32::from(image.data.get(i + c).copied().unwrap_or(0)) * 0.55) as u8;
        Rgb([px(0), px(1), px(2)])
    });
    let dot = if w > 1600 { 3 } else { 2 };
    let scale = if w > 1600 { 3 } else { 2 };
    let band = (GLYPH_H + 4) * scale;
    let drawn: Vec<RgbImage> = panels
        .iter()
        .map(|p| {
            let mut img = base.clone();
            if let Some(pose) = &p.pose {
                let mut proj: Vec<(f64, f64, f64)> = points
                    .iter()
                    .filter_map(|q| {
                        let pc = pose.transform(&Vector3::new(
                            f64::from(q[0]),
                            f64::from(q[1]),
                            f64::from(q[2]),
                        ));
                        if pc.z < 0.5 {
                            return None;
                        }
                        let uv = k.project(&pc)?;
                        (uv[0] >= 0.0
                            && uv[1] >= 0.0
                            && uv[0] < f64::from(w)
                            && uv[1] < f64::from(h))
                        .then_some((uv[0], uv[1], pc.z))
                    })
                    .collect();
                proj.sort_by(|a, b| b.2.total_cmp(&a.2));
                for (u, v, z) in proj {
                    let c = Rgb(depth_colour(z));
                    for dy in 0..dot {
                        for dx in 0..dot {
                            let (x, y) = (u as u32 + dx, v as u32 + dy);
                            if x < w && y < h {
                                img.put_pixel(x, y, c);
                            }
                        }
                    }
                }
            }
            for y in 0..band.min(h) {
                for x in 0..w {
                    img.put_pixel(x, y, Rgb([0, 0, 0]));
                }
            }
            draw_text(
                &mut img,
                &panel_title(p),
                2 * scale,
                2 * scale,
                scale,
                [255, 255, 255],
            );
            img
        })
        .collect();
    let refs: Vec<&RgbImage> = drawn.iter().collect();
    stack(&refs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_lands_where_the_pose_puts_it() {
        let image = eepnet_io::rgb::RgbImage {
            width: 200,
            height: 100,
            data: vec![100; 200 * 100 * 3],
        };
        let k = Intrinsics::new(100.0, 100.0, 100.0, 50.0);
        // LiDAR x forward -> camera z.
        let r = nalgebra::Rotation3::from_matrix(&nalgebra::Matrix3::new(
            0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0,
        ));
        let pose = Pose::new(r, Vector3::zeros());
        let pts = [[10.0f32, 0.0, -2.0, 0.5]];
        let fig = registration_figure(
            &image,
            &k,
            &pts,
            &[Panel {
                title: "t".into(),
                pose: Some(pose),
                error: None,
            }],
        );
        // (0, 2, 10) in the camera -> (100, 70).
        assert_eq!(fig.get_pixel(100, 70).0, depth_colour(10.0));
        assert_eq!(fig.get_pixel(150, 70).0, [55, 55, 55]);
        assert_eq!(fig.height(), 100 + 6);
    }
}
