//! The pose stage on the benchmark's kind of input (host generator -> core RANSAC): the
//! success target of the pose-estimation issue, at least 99 % Acc at 50 % outliers, and the
//! correct handling of a set with no true matches at all.

use eepnet_core::pose::ransac::{columns_len, estimate, RansacConfig};
use eepnet_core::protocol::metrics::RegistrationError;
use eepnet_core::PoseError;
use eepnet_synth::pnp_scene::{generate, SceneSpec};

#[test]
fn ninety_nine_percent_at_half_outliers() {
    let cases = 100;
    let mut accurate = 0;
    for seed in 0..cases {
        let set = generate(&SceneSpec {
            n: 3000,
            inlier_ratio: 0.5,
            noise_px: 1.0,
            seed: 10_000 + seed,
        });
        let mut mask = vec![false; set.corr.len()];
        let mut columns = vec![0.0; columns_len(set.corr.len())];
        if let Ok(out) = estimate(
            &set.corr,
            &set.intrinsics,
            &RansacConfig::default(),
            &mut mask,
            &mut columns,
        ) {
            let e = RegistrationError::between(&set.gt, &out.pose);
            accurate += usize::from(e.is_accurate());
            // Every reported inlier really reprojects within the threshold.
            for (c, m) in set.corr.iter().zip(&mask) {
                if *m {
                    let e2 = c.squared_error(&out.pose, &set.intrinsics).unwrap();
                    assert!(e2 < 36.0);
                }
            }
        }
    }
    assert!(accurate >= 99, "{accurate}/{cases} accurate");
}

#[test]
fn pure_outliers_give_no_accurate_pose() {
    let set = generate(&SceneSpec {
        n: 3000,
        inlier_ratio: 0.0,
        noise_px: 1.0,
        seed: 5,
    });
    let mut mask = vec![false; set.corr.len()];
    let mut columns = vec![0.0; columns_len(set.corr.len())];
    let cfg = RansacConfig {
        max_iterations: 300,
        min_inliers: 50,
        ..RansacConfig::default()
    };
    match estimate(&set.corr, &set.intrinsics, &cfg, &mut mask, &mut columns) {
        Err(e) => assert_eq!(e, PoseError::NoConsensus),
        Ok(out) => {
            // Random pixels can line up by chance; such a pose must not look like the truth.
            let e = RegistrationError::between(&set.gt, &out.pose);
            assert!(!e.is_accurate(), "{e:?}");
        }
    }
}
