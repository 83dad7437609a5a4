//! The matching layer at the paper's size (N_r = N_c = 3000, C = 64, one core) with every
//! kernel this CPU runs, on the core benchmark's three inputs (`core/benches/matching.rs`).
//!
//! `cargo bench -p eepnet-kernels --bench score_kernels`. Before timing, it prints for each
//! input and kernel the matches and how many differ from the portable kernel's, and the core's
//! measured FMA peak; criterion's throughput line counts the `2 * 2 * N_r * N_c * C` flops of
//! two full passes (pass 2 now scores only the rows some column chose, so the layer does less).

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use eepnet_core::matching::{scratch_f32_len, scratch_u32_len, weights_len, Match, MatchingLayer};
use std::collections::BTreeSet;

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

struct Inputs {
    name: &'static str,
    weights: Vec<f32>,
    d_r: Vec<f32>,
    d_c: Vec<f32>,
}

/// The three inputs of `core/benches/matching.rs`, drawn the same way.
fn inputs() -> Vec<Inputs> {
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
    vec![
        Inputs {
            name: "direct",
            weights: w.clone(),
            d_r: d_r.clone(),
            d_c: d_c.clone(),
        },
        Inputs {
            name: "online",
            weights: w_big,
            d_r: d_r.clone(),
            d_c,
        },
        Inputs {
            name: "matched",
            weights: w,
            d_r,
            d_c: d_m,
        },
    ]
}

fn run(layer: &MatchingLayer, x: &Inputs, scratch: &mut [f32], idx: &mut [u32]) -> Vec<Match> {
    let mut out = vec![Match::default(); N];
    let n = layer
        .match_into(&x.d_r, &x.d_c, scratch, idx, &mut out)
        .expect("match");
    out.truncate(n);
    out
}

fn bench(c: &mut Criterion) {
    let kernels = eepnet_kernels::available();
    let mut scratch = vec![0.0f32; scratch_f32_len(N, N, C)];
    let mut idx = vec![0u32; scratch_u32_len(N, N)];
    let flops = (2 * 2 * N * N * C) as u64;
    match eepnet_kernels::fma_peak_gflops(300) {
        Some(p) => println!("FMA peak of this core: {p:.1} GFLOP/s"),
        None => println!("FMA peak of this core: not measured (no AVX2+FMA)"),
    }
    let all = inputs();
    for x in &all {
        let portable = MatchingLayer::new(C, &x.weights).expect("weights");
        let want: BTreeSet<(u32, u32)> = run(&portable, x, &mut scratch, &mut idx)
            .iter()
            .map(|m| (m.r, m.c))
            .collect();
        for k in &kernels {
            let layer = portable.with_kernel(*k);
            let got: BTreeSet<(u32, u32)> = run(&layer, x, &mut scratch, &mut idx)
                .iter()
                .map(|m| (m.r, m.c))
                .collect();
            println!(
                "{:8} {:9} matches {:5}, differing from portable {}",
                x.name,
                k.name(),
                got.len(),
                got.symmetric_difference(&want).count()
            );
        }
    }
    let mut g = c.benchmark_group("matching_3000x3000x64");
    g.throughput(Throughput::Elements(flops));
    g.sample_size(20);
    for x in &all {
        for k in &kernels {
            let layer = MatchingLayer::new(C, &x.weights)
                .expect("weights")
                .with_kernel(*k);
            g.bench_function(format!("{}/{}", x.name, k.name()), |b| {
                let mut out = vec![Match::default(); N];
                b.iter(|| {
                    layer
                        .match_into(
                            black_box(&x.d_r),
                            black_box(&x.d_c),
                            &mut scratch,
                            &mut idx,
                            &mut out,
                        )
                        .expect("match")
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
