//! Runs the matching layer `ITERS` times on one of the benchmark's inputs with one kernel, for
//! `perf stat` / `perf record` (CPU time, not wall time, on a shared machine):
//! `cargo run --release -p eepnet-kernels --example match_loop -- avx512 direct 20`.

use eepnet_core::matching::{scratch_f32_len, scratch_u32_len, weights_len, Match, MatchingLayer};

const N: usize = 3000;
const C: usize = 64;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kernel = args.get(1).map_or("avx512", String::as_str);
    let input = args.get(2).map_or("direct", String::as_str);
    let iters: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20);
    let mut rng = eepnet_core::rng::SplitMix64::new(42);
    let a = (3.0 / C as f32).sqrt();
    let mut w: Vec<f32> = (0..weights_len(C))
        .map(|_| 3.0 * a * rng.symmetric_f32())
        .collect();
    if input == "online" {
        w.iter_mut().for_each(|v| *v *= 30.0);
    }
    let mut unit = |n: usize| {
        let mut d: Vec<f32> = (0..n * C).map(|_| rng.symmetric_f32()).collect();
        for row in d.chunks_exact_mut(C) {
            let s = row.iter().map(|v| v * v).sum::<f32>().sqrt();
            row.iter_mut().for_each(|v| *v /= s);
        }
        d
    };
    let d_r = unit(N);
    let d_c = unit(N);
    let k = eepnet_kernels::available()
        .into_iter()
        .find(|k| k.name() == kernel)
        .expect("kernel not available on this CPU");
    let layer = MatchingLayer::new(C, &w).expect("weights").with_kernel(k);
    let mut scratch = vec![0.0f32; scratch_f32_len(N, N, C)];
    let mut idx = vec![0u32; scratch_u32_len(N, N)];
    let mut out = vec![Match::default(); N];
    let mut n = 0;
    for _ in 0..iters {
        n = layer
            .match_into(&d_r, &d_c, &mut scratch, &mut idx, &mut out)
            .expect("match");
    }
    println!("{kernel} {input}: {n} matches");
}
