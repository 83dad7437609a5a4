//! `eepnet calibrate`'s pooled dense refinement (issue 25): it recovers a known perturbation on
//! synthetic frames whose rig is not level, its curvature report flags the axes a degenerate
//! scene does not constrain, and `--prior` narrows the search and is reported, never copied.

mod common;

use common::{eepnet, read_json as json, TempDir};
use eepnet_core::protocol::metrics::RegistrationError;
use eepnet_core::{Intrinsics, Pose};
use eepnet_host::run::refine::{
    self, apply, profile, EdgePoint, FrameEdges, Level, Objective, RefineConfig,
};
use eepnet_io::rgb::RgbImage;
use eepnet_synth::{render_frame, Rig, SynthOptions};
use nalgebra::Vector3;
use serde_json::Value;

fn rig_frames(seed: u64, n: u32, rig: Rig) -> (Vec<FrameEdges>, Pose) {
    let opts = SynthOptions {
        rig,
        ..SynthOptions::default()
    };
    let mut truth = None;
    let frames = (0..n)
        .map(|i| {
            let f = render_frame(seed, i, &opts).unwrap();
            let t = f.calib.velo_to_cam(2).unwrap();
            truth = Some(t);
            let k = f.calib.intrinsics(2).unwrap();
            FrameEdges::new(
                &i.to_string(),
                &f.points,
                Some(&f.rings),
                &f.image,
                &k,
                false,
            )
        })
        .collect();
    (frames, truth.unwrap())
}

#[test]
fn refinement_recovers_a_known_perturbation_on_a_pitched_rolled_lever_armed_rig() {
    let rig = Rig {
        azimuth_deg: 0.0,
        pitch_deg: 4.0,
        roll_deg: -2.0,
        lever_m: [0.3, -0.4, 0.2],
    };
    let (mut frames, truth) = rig_frames(7, 3, rig);
    // Start 1 deg and 0.12 m off (about the coarse stage's error), all six axes.
    let start = apply(
        &truth,
        &[
            0.6f64.to_radians(),
            -0.5f64.to_radians(),
            0.6f64.to_radians(),
            0.07,
            -0.06,
            0.08,
        ],
    );
    let before = RegistrationError::between(&truth, &start);
    assert!(
        before.geodesic_deg > 0.9 && before.rte_m > 0.1,
        "{before:?}"
    );
    let cfg = RefineConfig {
        scan_azimuth_step_deg: None,
        tilt_offsets_deg: vec![0.0],
        pan_offsets_deg: vec![0.0],
        roll_offsets_deg: vec![0.0],
        ..RefineConfig::default()
    };
    for f in &mut frames {
        f.restrict(&[start], cfg.max_points);
    }
    let mut lines = Vec::new();
    let r = refine::refine(&frames, &[start], &cfg, None, &mut |l| lines.push(l)).unwrap();
    let e = RegistrationError::between(&truth, &r.pose);
    assert!(
        e.geodesic_deg < 0.3 && e.rte_m < 0.05,
        "{e:?}\n{}",
        lines.join("\n")
    );
    // Progress: one line per level and hypothesis.
    assert!(lines.iter().filter(|l| l.contains("level ")).count() >= cfg.sigmas.len());
    // The verdict: a clear optimum on a scene that constrains every axis.
    let a = refine::assess(&frames, &r, &cfg, None, &mut |_| {});
    assert!(a.quality.unconstrained_axes.is_empty(), "{:?}", a.quality);
    assert!(a.quality.score_ratio > 2.0, "{:?}", a.quality);
    assert_eq!(a.quality.uncertainty.len(), 6);
    assert!(a
        .quality
        .uncertainty
        .iter()
        .all(|u| u.sigma.is_finite() && u.sigma > 0.0));
}

/// A side camera with the LiDAR 0.94 m behind it along its axis (synthetic drive `side43`'s
/// rig), and a start looking the opposite way: only the full-circle scan can find it, and at the
/// coarse blur the true rotation with the camera at the LiDAR's origin scores below a wrong
/// direction; the scan's forward offsets (`RefineConfig::scan_forward_m`) land a hypothesis in
/// its basin.
#[test]
fn the_scan_finds_a_side_camera_ahead_of_the_lidar_from_a_start_looking_the_other_way() {
    let rig = Rig {
        azimuth_deg: 90.0,
        pitch_deg: 3.0,
        roll_deg: 0.0,
        lever_m: [0.2, 0.6, -0.1],
    };
    let (mut frames, truth) = rig_frames(43, 20, rig);
    assert!(truth.translation.z < -0.8, "{truth:?}");
    let wrong = Pose::new(
        eepnet_core::prior::level_rotation(-90f64.to_radians(), 0.0, 0.0),
        Vector3::zeros(),
    );
    let cfg = RefineConfig::default();
    assert_eq!(cfg.scan_forward_m, vec![0.0, -0.5, -1.0]);
    for f in &mut frames {
        // As `calibrate` does with the scan on: every direction.
        f.restrict(&[], cfg.max_points);
    }
    let mut lines = Vec::new();
    let r = refine::refine(&frames, &[wrong], &cfg, None, &mut |l| lines.push(l)).unwrap();
    let e = RegistrationError::between(&truth, &r.pose);
    assert!(
        e.geodesic_deg < 0.3 && e.rte_m < 0.05,
        "{e:?}\n{}",
        lines.join("\n")
    );
    assert!(
        lines.iter().any(|l| l.contains("16200 poses")),
        "{}",
        lines.join("\n")
    );
}

/// A wall 10 m ahead of the camera painted with horizontal stripes: LiDAR edge points along the
/// stripes, image edges on the stripes' rows. Sliding along the stripes (pan, and the camera's
/// own x) changes nothing.
fn striped_wall() -> (FrameEdges, Pose) {
    let (w, h) = (640usize, 240usize);
    let k = Intrinsics::new(500.0, 500.0, 320.0, 120.0);
    let truth = Pose::new(
        eepnet_core::prior::level_rotation(0.0, 0.0, 0.0),
        Vector3::new(0.0, -0.1, -0.2),
    );
    let inv = truth.inverse();
    let mut points = Vec::new();
    let mut edges = vec![0.0f32; w * h];
    for row in [30usize, 70, 110, 150, 190] {
        for u in 0..w {
            edges[row * w + u] = 1.0;
        }
        let y = (row as f64 - k.cy) / k.fy * 10.0;
        // Points near the image's centre column (within 50 px), so that sliding neither takes
        // them out of the image nor, through the depth a pan changes, off their rows.
        for i in 0..200 {
            let x = -1.0 + 2.0 * i as f64 / 200.0;
            let p = inv.transform(&Vector3::new(x, y, 10.0));
            points.push(EdgePoint {
                p: [p.x as f32, p.y as f32, p.z as f32],
                w: 1.0,
                refl: 0.5,
            });
        }
    }
    let image = RgbImage {
        width: w,
        height: h,
        data: vec![0; 3 * w * h],
    };
    let mut f = FrameEdges::new("wall", &[], None, &image, &k, false);
    f.points = points;
    f.edges = edges;
    f.depth = 10.0;
    (f, truth)
}

#[test]
fn the_curvature_report_flags_the_axes_a_striped_wall_does_not_constrain() {
    let (f, truth) = striped_wall();
    let frames = vec![f];
    let level = Level::build(&frames, 1.0, Objective::Edges);
    let p = profile(&frames, &level, &truth, Objective::Edges);
    let by = |a: &str| p.iter().find(|x| x.axis == a).unwrap();
    // Tilt moves every point across the stripes: constrained, sharply.
    assert!(by("rx").constrained, "{:?}", by("rx"));
    assert!(by("ty").constrained, "{:?}", by("ty"));
    // Pan and the sideways translation slide the points along the stripes: flat.
    for a in ["ry", "tx"] {
        assert!(!by(a).constrained, "{a}: {:?}", by(a));
        assert!(
            by(a).outer_drop < refine::MIN_OUTER_DROP,
            "{a}: {:?}",
            by(a)
        );
        assert!(
            by(a).curvature.abs() < 0.05 * by("rx").curvature,
            "{a}: {} against rx {}",
            by(a).curvature,
            by("rx").curvature
        );
    }
}

fn pose16(v: &Value) -> Pose {
    let m: Vec<f64> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    Pose::from_row_major_3x4(&m[..12].try_into().unwrap()).unwrap()
}

#[test]
fn a_prior_narrows_the_search_and_is_reported_not_copied() {
    let t = TempDir::new("refine-prior");
    let data = t.0.join("synth");
    let o = eepnet(&[
        "synth",
        "--out",
        data.to_str().unwrap(),
        "--frames",
        "3",
        "--seed",
        "11",
        "--rig-pitch-deg",
        "3",
        "--rig-lever-m",
        "0.2,-0.3,0.1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let truth = eepnet_io::kitti::KittiCalib::read(&data.join("calib/000000.txt"))
        .unwrap()
        .velo_to_cam(2)
        .unwrap();
    // A prior 1.2 deg and 0.1 m off, as a 3 x 4 matrix.
    let prior = apply(&truth, &[0.015, -0.012, 0.008, 0.06, -0.05, 0.06]);
    let pe = RegistrationError::between(&truth, &prior);
    let m = prior.to_row_major_4x4();
    let file = t.0.join("prior.txt");
    std::fs::write(
        &file,
        m[..12]
            .iter()
            .map(|v| format!("{v:.12}"))
            .collect::<Vec<_>>()
            .join(" "),
    )
    .unwrap();
    let out = t.0.join("out");
    let o = eepnet(&[
        "calibrate",
        "--data",
        data.to_str().unwrap(),
        "--prior",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{text}\n{err}");
    assert!(text.contains("against the prior (--prior "), "{text}");
    assert!(
        err.contains("refine: level 5/5"),
        "progress on stderr:\n{err}"
    );
    let cal = json(&out.join("calibration.json"));
    let est = pose16(&cal["T_lidar_to_camera"]);
    let e = RegistrationError::between(&truth, &est);
    // Better than the prior, and not the prior.
    assert!(
        e.geodesic_deg < 0.3 && e.rte_m < 0.05,
        "{e:?} (prior {pe:?})"
    );
    let d = &cal["prior"]["result_minus_prior"];
    assert!(d["geodesic_deg"].as_f64().unwrap() > 0.8, "{d}");
    assert!(d["translation_m"].as_f64().unwrap() > 0.05, "{d}");
    assert_eq!(cal["prior"]["uncertainty_deg"], 2.0);
    // Per-axis one sigma in the JSON, in degrees and metres.
    for a in ["rx", "ry", "rz", "tx", "ty", "tz"] {
        let s = &cal["uncertainty"][a];
        assert!(s["sigma"].as_f64().unwrap() > 0.0, "{a}: {s}");
        let unit = if a.starts_with('r') { "deg" } else { "m" };
        assert_eq!(s["unit"], unit);
    }
    assert_eq!(
        cal["refinement"]["profiles"].as_array().unwrap().len(),
        6,
        "{}",
        cal["refinement"]
    );
    // A prior far off (20 deg of pan) cannot be pulled back inside its 2 deg: not `good`.
    let far = apply(&truth, &[0.0, 20f64.to_radians(), 0.0, 0.0, 0.0, 0.0]);
    let m = far.to_row_major_4x4();
    std::fs::write(
        &file,
        m.iter()
            .map(|v| format!("{v:.12}"))
            .collect::<Vec<_>>()
            .join(" "),
    )
    .unwrap();
    let out2 = t.0.join("out2");
    let o = eepnet(&[
        "calibrate",
        "--data",
        data.to_str().unwrap(),
        "--prior",
        file.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
    ]);
    let cal = json(&out2.join("calibration.json"));
    assert_ne!(
        cal["verdict"],
        "good",
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        cal["quality"]
    );
}
