//! Pose-estimation benchmarks: EPnP on a minimal sample and on 1000 points, and RANSAC on 3000
//! candidate matches at 50 % inliers (default settings and OpenCV's 100-iteration cap).
//! Run: `cargo bench -p eepnet-core --bench pose`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use eepnet_core::geometry::{Correspondence, Intrinsics, Pose, Subset};
use eepnet_core::pose::epnp;
use eepnet_core::pose::ransac::{columns_len, estimate, RansacConfig};
use eepnet_core::rng::SplitMix64;
use nalgebra::Vector3;

/// `n` matches, a share `inliers` of them true with +-1 px uniform noise, over a KITTI image.
fn matches(n: usize, inliers: f64, seed: u64) -> (Intrinsics, Vec<Correspondence>) {
    let k = Intrinsics::new(721.5377, 721.5377, 609.5593, 172.854);
    let mut rng = SplitMix64::new(seed);
    let gt = Pose::from_axis_angle(Vector3::new(0.1, 2.0, -0.05), Vector3::new(3.0, -0.5, 6.0));
    let to_lidar = gt.inverse();
    let corr = (0..n)
        .map(|_| {
            let px = [rng.uniform(0.0, 1242.0), rng.uniform(0.0, 375.0)];
            let depth = rng.uniform(2.0, 80.0);
            let [xn, yn] = k.normalise(px);
            let p = to_lidar.transform(&Vector3::new(xn * depth, yn * depth, depth));
            let seen = if rng.next_f64() < inliers {
                [
                    px[0] + rng.uniform(-1.0, 1.0),
                    px[1] + rng.uniform(-1.0, 1.0),
                ]
            } else {
                [rng.uniform(0.0, 1242.0), rng.uniform(0.0, 375.0)]
            };
            Correspondence::new([p.x, p.y, p.z], seen)
        })
        .collect();
    (k, corr)
}

fn bench(c: &mut Criterion) {
    let (k, clean) = matches(1000, 1.0, 1);
    let sample = [3usize, 141, 592, 653, 589];
    c.bench_function("epnp/5_points", |b| {
        b.iter(|| epnp::solve(black_box(&clean), Subset::Indices(&sample), &k))
    });
    c.bench_function("epnp/1000_points", |b| {
        b.iter(|| epnp::solve(black_box(&clean), Subset::All, &k))
    });
    let (k, noisy) = matches(3000, 0.5, 2);
    let mut mask = vec![false; noisy.len()];
    let mut columns = vec![0.0; columns_len(noisy.len())];
    let default = RansacConfig::default();
    c.bench_function("ransac/3000_matches_50pct/default", |b| {
        b.iter(|| estimate(black_box(&noisy), &k, &default, &mut mask, &mut columns))
    });
    let capped = RansacConfig {
        max_iterations: 100,
        threshold_px: 6.5,
        ..RansacConfig::default()
    };
    c.bench_function("ransac/3000_matches_50pct/cap_100", |b| {
        b.iter(|| estimate(black_box(&noisy), &k, &capped, &mut mask, &mut columns))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
