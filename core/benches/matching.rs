//! The matching layer at the paper's size: N_r = N_c = 3000 edge pixels, C = 64, one core.
//!
//! `cargo bench -p eepnet-core --bench matching`. Work per call: two passes over the
//! 3000 x 3000 score matrix, `2 * 2 * N_r * N_c * C` = 2.30 GFLOP (plus the O(N C^2)
//! projections, 0.05 GFLOP, and about 2 N_r N_c exponentials and compares); the GFLOP/s printed
//! below counts the 2.30 GFLOP only.
//!
//! Three inputs: `direct` has unit descriptors and LightGlue-scale weights (|S| <= 40, the
//! one-exponential pass 1); `online` scales the weights so |S| reaches hundreds, which forces the
//! running-maximum normaliser; `matched` is `direct` with half the camera descriptors noisy
//! copies of reflectance ones (the realistic case: many mutual matches).

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use eepnet_core::matching::{scratch_f32_len, scratch_u32_len, weights_len, Match, MatchingLayer};

const N: usize = 3000;
const C: usize = 64;

type Rng = eepnet_core::rng::SplitMix64;

fn unit_rows(rng: &mut Rng, n: usize) -> Vec<f32> {
    let mut d: Vec<f32> = (0..n * C).map(|_| rng.symmetric_f32()).collect();
    for row in d.chunks_exact_mut(C) {
        let s = row.iter().map(|v| v * v).sum::<f32>().sqrt();
        row.iter_mut().for_each(|v| *v /= s);
    }
    d
}

fn bench(c: &mut Criterion) {
    let mut rng = Rng::new(42);
    let a = (3.0 / C as f32).sqrt();
    let w: Vec<f32> = (0..weights_len(C))
        .map(|_| 3.0 * a * rng.symmetric_f32())
        .collect();
    let w_big: Vec<f32> = w.iter().map(|v| v * 30.0).collect();
    let d_r = unit_rows(&mut rng, N);
    let d_c = unit_rows(&mut rng, N);
    let mut d_m = d_c.clone();
    for j in 0..N / 2 {
        for k in 0..C {
            d_m[j * C + k] = d_r[((j * 7) % N) * C + k] + 0.1 * rng.symmetric_f32();
        }
    }
    let mut scratch = vec![0.0f32; scratch_f32_len(N, N, C)];
    let mut idx = vec![0u32; scratch_u32_len(N, N)];
    let mut out = vec![Match::default(); N];
    let flops = (2 * 2 * N * N * C) as u64;

    let mut g = c.benchmark_group("matching_3000x3000x64");
    g.throughput(Throughput::Elements(flops));
    g.sample_size(20);
    for (name, weights, dc) in [
        ("direct", &w, &d_c),
        ("online", &w_big, &d_c),
        ("matched", &w, &d_m),
    ] {
        let layer = MatchingLayer::new(C, weights).expect("weights");
        g.bench_function(name, |b| {
            b.iter(|| {
                layer
                    .match_into(
                        black_box(&d_r),
                        black_box(dc),
                        &mut scratch,
                        &mut idx,
                        &mut out,
                    )
                    .expect("match")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
