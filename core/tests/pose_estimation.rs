//! Pose estimation end to end: EPnP, RANSAC and LM refinement on generated correspondence sets
//! with a known pose, under noise, outliers, planar scenes and degenerate input.

use eepnet_core::geometry::{Correspondence, Intrinsics, Pose, Subset};
use eepnet_core::pose::epnp;
use eepnet_core::pose::ransac::{columns_len, estimate, RansacConfig};
use eepnet_core::pose::refine::{refine_lm, LmConfig};
use eepnet_core::protocol::metrics::{geodesic_deg, rte, RegistrationError};
use eepnet_core::rng::SplitMix64;
use eepnet_core::PoseError;
use nalgebra::Vector3;
use proptest::prelude::*;

const W: f64 = 1242.0;
const H: f64 = 375.0;

fn kitti_k() -> Intrinsics {
    Intrinsics::new(721.5377, 721.5377, 609.5593, 172.854)
}

/// How a generated set looks.
#[derive(Clone, Copy)]
struct Spec {
    n: usize,
    outlier_ratio: f64,
    noise_px: f64,
    planar: bool,
    seed: u64,
}

fn random_pose(rng: &mut SplitMix64) -> Pose {
    // A LiDAR-like extrinsic: any yaw, modest roll/pitch, metre-scale offsets.
    Pose::from_axis_angle(
        Vector3::new(
            rng.uniform(-0.3, 0.3),
            rng.uniform(-0.3, 0.3),
            rng.uniform(-3.1, 3.1),
        ),
        Vector3::new(
            rng.uniform(-10.0, 10.0),
            rng.uniform(-2.0, 2.0),
            rng.uniform(-10.0, 10.0),
        ),
    )
}

/// Gaussian sample by Box-Muller.
fn gauss(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.next_f64().max(1e-300);
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn scene(spec: Spec, k: &Intrinsics) -> (Pose, Vec<Correspondence>, Vec<bool>) {
    let mut rng = SplitMix64::new(spec.seed);
    let pose = random_pose(&mut rng);
    let inv = pose.inverse();
    let mut corr = Vec::with_capacity(spec.n);
    let mut truth = Vec::with_capacity(spec.n);
    for _ in 0..spec.n {
        let (u, v) = (rng.uniform(0.0, W), rng.uniform(0.0, H));
        let z = if spec.planar {
            // A ground plane 1.7 m below the camera, seen where it is in front.
            let yn = ((v - k.cy) / k.fy).max(0.02);
            1.7 / yn
        } else {
            rng.uniform(2.0, 80.0)
        };
        let pc = Vector3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
        let pw = inv.transform(&pc);
        let uv = k.project(&pc).unwrap();
        let outlier = rng.next_f64() < spec.outlier_ratio;
        let pixel = if outlier {
            [rng.uniform(0.0, W), rng.uniform(0.0, H)]
        } else {
            [
                uv[0] + spec.noise_px * gauss(&mut rng),
                uv[1] + spec.noise_px * gauss(&mut rng),
            ]
        };
        corr.push(Correspondence::new([pw.x, pw.y, pw.z], pixel));
        truth.push(!outlier);
    }
    (pose, corr, truth)
}

fn run(corr: &[Correspondence], k: &Intrinsics, cfg: &RansacConfig) -> Result<Pose, PoseError> {
    let mut mask = vec![false; corr.len()];
    let mut columns = vec![0.0; columns_len(corr.len())];
    estimate(corr, k, cfg, &mut mask, &mut columns).map(|o| o.pose)
}

#[test]
fn noise_free_to_1e6() {
    let k = kitti_k();
    for seed in 0..20 {
        let spec = Spec {
            n: 500,
            outlier_ratio: 0.0,
            noise_px: 0.0,
            planar: false,
            seed,
        };
        let (gt, corr, _) = scene(spec, &k);
        let mut mask = vec![false; corr.len()];
        let mut columns = vec![0.0; columns_len(corr.len())];
        let out = estimate(&corr, &k, &RansacConfig::default(), &mut mask, &mut columns).unwrap();
        assert_eq!(out.inliers, corr.len());
        assert!(geodesic_deg(&gt, &out.pose) < 1e-6, "seed {seed}");
        assert!(rte(&gt, &out.pose) < 1e-6, "seed {seed}");
        assert!(out.rms_px < 1e-6);
    }
}

#[test]
fn one_pixel_noise() {
    let k = kitti_k();
    for seed in 0..20 {
        let spec = Spec {
            n: 1000,
            outlier_ratio: 0.0,
            noise_px: 1.0,
            planar: false,
            seed: 100 + seed,
        };
        let (gt, corr, _) = scene(spec, &k);
        let mut mask = vec![false; corr.len()];
        let mut columns = vec![0.0; columns_len(corr.len())];
        let out = estimate(&corr, &k, &RansacConfig::default(), &mut mask, &mut columns).unwrap();
        let e = RegistrationError::between(&gt, &out.pose);
        assert!(e.rre_deg < 0.05 && e.rte_m < 0.05, "seed {seed}: {e:?}");
        // 1 px Gaussian noise per axis: RMS of the 2-D residual is about sqrt(2).
        assert!(
            (out.rms_px - 2f64.sqrt()).abs() < 0.15,
            "rms {}",
            out.rms_px
        );
        assert!(out.inliers > 990);
    }
}

#[test]
fn outliers_up_to_seventy_percent() {
    let k = kitti_k();
    for (ratio, n) in [(0.3, 1000), (0.5, 2000), (0.7, 3000)] {
        for seed in 0..5 {
            let spec = Spec {
                n,
                outlier_ratio: ratio,
                noise_px: 1.0,
                planar: false,
                seed: 1000 + seed,
            };
            let (gt, corr, truth) = scene(spec, &k);
            let cfg = RansacConfig {
                max_iterations: 10_000,
                seed,
                ..Default::default()
            };
            let mut mask = vec![false; corr.len()];
            let mut columns = vec![0.0; columns_len(corr.len())];
            let out = estimate(&corr, &k, &cfg, &mut mask, &mut columns).unwrap();
            let e = RegistrationError::between(&gt, &out.pose);
            assert!(
                e.geodesic_deg < 0.5 && e.rte_m < 0.05,
                "ratio {ratio} seed {seed}: {e:?}"
            );
            let true_inliers = truth.iter().filter(|t| **t).count();
            let recovered = mask.iter().zip(&truth).filter(|(m, t)| **m && **t).count();
            assert!(recovered as f64 > 0.95 * true_inliers as f64);
        }
    }
}

#[test]
fn eighty_percent_outliers_with_a_large_budget() {
    let k = kitti_k();
    let mut ok = 0;
    for seed in 0..5 {
        let spec = Spec {
            n: 3000,
            outlier_ratio: 0.8,
            noise_px: 1.0,
            planar: false,
            seed: 2000 + seed,
        };
        let (gt, corr, _) = scene(spec, &k);
        let cfg = RansacConfig {
            max_iterations: 20_000,
            seed,
            ..Default::default()
        };
        if let Ok(p) = run(&corr, &k, &cfg) {
            let e = RegistrationError::between(&gt, &p);
            if e.geodesic_deg < 1.0 && e.rte_m < 0.1 {
                ok += 1;
            }
        }
    }
    // 20 % inliers need about 14 k five-point draws at 99 %: most runs must succeed.
    assert!(ok >= 4, "{ok}/5");
}

#[test]
fn planar_ground_scene() {
    let k = kitti_k();
    for seed in 0..10 {
        let spec = Spec {
            n: 1000,
            outlier_ratio: 0.3,
            noise_px: 1.0,
            planar: true,
            seed: 3000 + seed,
        };
        let (gt, corr, _) = scene(spec, &k);
        let p = run(&corr, &k, &RansacConfig::default()).unwrap();
        let e = RegistrationError::between(&gt, &p);
        assert!(e.geodesic_deg < 0.5 && e.rte_m < 0.1, "seed {seed}: {e:?}");
    }
}

#[test]
fn four_to_six_points_exact_after_refinement() {
    let k = kitti_k();
    for n in 4..=6 {
        let mut exact = 0;
        for seed in 0..30 {
            let spec = Spec {
                n,
                outlier_ratio: 0.0,
                noise_px: 0.0,
                planar: false,
                seed: 4000 + seed,
            };
            let (gt, corr, _) = scene(spec, &k);
            let sol = epnp::solve(&corr, Subset::All, &k).unwrap();
            assert!(sol.pose.is_finite());
            // With four points EPnP may start so far off that points fall behind the camera;
            // that is a typed error from the refinement, counted as not exact.
            if let Ok(r) = refine_lm(&corr, Subset::All, &k, &sol.pose, &LmConfig::default()) {
                if geodesic_deg(&gt, &r.pose) < 1e-6 && rte(&gt, &r.pose) < 1e-6 {
                    exact += 1;
                }
            }
        }
        // Four points: EPnP's four-dimensional null space gives poor starts and LM can end in
        // another basin; measured 29/30 exact on these seeds. Five and six points: 30/30.
        let need = if n == 4 { 27 } else { 30 };
        println!("n = {n}: {exact}/30 exact after LM");
        assert!(exact >= need, "n = {n}: {exact}/30 exact");
    }
}

#[test]
fn degenerate_inputs_are_typed_errors() {
    let k = kitti_k();
    let cfg = RansacConfig::default();
    let coincident = vec![Correspondence::new([10.0, 1.0, 0.0], [600.0, 170.0]); 100];
    assert!(matches!(
        run(&coincident, &k, &cfg),
        Err(PoseError::NoConsensus) | Err(PoseError::Degenerate)
    ));
    let collinear: Vec<_> = (0..100)
        .map(|i| Correspondence::new([5.0 + i as f64, 2.0, -1.0], [300.0 + i as f64, 200.0]))
        .collect();
    assert!(matches!(
        run(&collinear, &k, &cfg),
        Err(PoseError::NoConsensus) | Err(PoseError::Degenerate)
    ));
    assert_eq!(
        run(&collinear[..5], &k, &cfg),
        Err(PoseError::TooFewPoints { needed: 8, got: 5 })
    );
    let mut nan = collinear.clone();
    nan[17].pixel[0] = f64::NAN;
    assert_eq!(run(&nan, &k, &cfg), Err(PoseError::NonFinite));
    assert_eq!(
        run(&[], &k, &cfg),
        Err(PoseError::TooFewPoints { needed: 8, got: 0 })
    );
}

#[test]
fn points_behind_the_camera_never_count() {
    let k = kitti_k();
    let spec = Spec {
        n: 600,
        outlier_ratio: 0.0,
        noise_px: 0.5,
        planar: false,
        seed: 77,
    };
    let (gt, mut corr, _) = scene(spec, &k);
    // Mirror a third of the points through the camera centre: they keep their pixel but now lie
    // behind the camera under the true pose, so they are outliers.
    let inv = gt.inverse();
    for c in corr.iter_mut().step_by(3) {
        let pc = gt.transform(&c.point_vec());
        let pw = inv.transform(&(-pc));
        c.point = [pw.x, pw.y, pw.z];
    }
    let mut mask = vec![false; corr.len()];
    let mut columns = vec![0.0; columns_len(corr.len())];
    let out = estimate(&corr, &k, &RansacConfig::default(), &mut mask, &mut columns).unwrap();
    assert!(geodesic_deg(&gt, &out.pose) < 0.1);
    for (i, c) in corr.iter().enumerate() {
        if mask[i] {
            assert!(out.pose.transform(&c.point_vec()).z > 0.0);
        }
    }
    assert!(mask.iter().step_by(3).all(|m| !m));
    // All behind: no consensus, and never a NaN pose.
    let behind: Vec<_> = corr
        .iter()
        .map(|c| {
            let pc = gt.transform(&c.point_vec());
            let pw = inv.transform(&Vector3::new(pc.x, pc.y, -pc.z.abs() - 1.0));
            Correspondence::new([pw.x, pw.y, pw.z], c.pixel)
        })
        .collect();
    match run(&behind, &k, &RansacConfig::default()) {
        Ok(p) => assert!(p.is_finite()),
        Err(e) => assert!(matches!(e, PoseError::NoConsensus | PoseError::Degenerate)),
    }
}

#[test]
fn deterministic_for_a_seed() {
    let k = kitti_k();
    let spec = Spec {
        n: 1500,
        outlier_ratio: 0.5,
        noise_px: 1.0,
        planar: false,
        seed: 5,
    };
    let (_, corr, _) = scene(spec, &k);
    let cfg = RansacConfig::default();
    let a = run(&corr, &k, &cfg).unwrap();
    let b = run(&corr, &k, &cfg).unwrap();
    assert_eq!(a.to_row_major_4x4(), b.to_row_major_4x4());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn random_poses_and_intrinsics(
        seed in any::<u64>(),
        f in 300.0f64..1500.0,
        aspect in 0.9f64..1.1,
        cx in 300.0f64..900.0,
        cy in 100.0f64..300.0,
        ratio in 0.0f64..0.5,
    ) {
        let k = Intrinsics::new(f, f * aspect, cx, cy);
        let spec = Spec { n: 800, outlier_ratio: ratio, noise_px: 0.5, planar: false, seed };
        let (gt, corr, _) = scene(spec, &k);
        let cfg = RansacConfig { max_iterations: 5000, ..Default::default() };
        let p = run(&corr, &k, &cfg).unwrap();
        let e = RegistrationError::between(&gt, &p);
        prop_assert!(e.geodesic_deg < 0.2, "{:?}", e);
        prop_assert!(e.rte_m < 0.05, "{:?}", e);
    }

    #[test]
    fn garbage_never_panics_or_gives_nan(
        pts in proptest::collection::vec((-1e3f64..1e3, -1e3f64..1e3, -1e3f64..1e3, -1e4f64..1e4, -1e4f64..1e4), 0..60)
    ) {
        let k = kitti_k();
        let corr: Vec<_> = pts.iter().map(|p| Correspondence::new([p.0, p.1, p.2], [p.3, p.4])).collect();
        let cfg = RansacConfig { max_iterations: 200, ..Default::default() };
        if let Ok(p) = run(&corr, &k, &cfg) {
            prop_assert!(p.is_finite());
        }
        if let Ok(s) = epnp::solve(&corr, Subset::All, &k) {
            prop_assert!(s.pose.is_finite());
        }
    }
}
