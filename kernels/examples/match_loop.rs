//! Runs the matching layer `ITERS` times on one of the benchmark's inputs with one kernel, for
//! `perf stat` / `perf record` (CPU time, not wall time, on a shared machine), with the inputs
//! `direct`, `online` (weights x 30: the running-maximum path) or `matched` (half the camera
//! descriptors near a reflectance one), or `file:PATH` (a file in `eepnet match-bench`'s input
//! format, for example a real frame's from `eepnet register --dump-matching PATH`):
//! `cargo run --release -p eepnet-kernels --example match_loop -- avx512 direct 20 [N_R [N_C]]`
//! (`N_R = N_C = 3000` by default).

use eepnet_core::matching::{scratch_f32_len, scratch_u32_len, weights_len, Match, MatchingLayer};

const N: usize = 3000;
const C: usize = 64;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kernel = args.get(1).map_or("avx512", String::as_str);
    let input = args.get(2).map_or("direct", String::as_str);
    let iters: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20);
    let n_r: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(N);
    let n_c: usize = args.get(5).and_then(|s| s.parse().ok()).unwrap_or(n_r);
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
    let d_r = unit(n_r);
    let mut d_c = unit(n_c);
    if input == "matched" {
        // Half the camera descriptors near a reflectance one (as the core bench's third input).
        for j in 0..n_c / 2 {
            for k in 0..C {
                d_c[j * C + k] = d_r[((j * 7) % n_r) * C + k] + 0.1 * rng.symmetric_f32();
            }
        }
    }
    let k = eepnet_kernels::available()
        .into_iter()
        .find(|k| k.name() == kernel)
        .expect("kernel not available on this CPU");
    let (w, d_r, d_c, n_r, n_c) = match input.strip_prefix("file:") {
        Some(path) => read_input(path),
        None => (w, d_r, d_c, n_r, n_c),
    };
    let layer = MatchingLayer::new(C, &w).expect("weights").with_kernel(k);
    let mut scratch = vec![0.0f32; scratch_f32_len(n_r, n_c, C)];
    let mut idx = vec![0u32; scratch_u32_len(n_r, n_c)];
    let mut out = vec![Match::default(); n_r.min(n_c)];
    let mut n = 0;
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = std::time::Instant::now();
        n = layer
            .match_into(&d_r, &d_c, &mut scratch, &mut idx, &mut out)
            .expect("match");
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    // The pairs, hashed (FNV-1a over r, c), so that two builds' matches can be compared.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for m in &out[..n] {
        for v in [m.r, m.c] {
            h = (h ^ u64::from(v)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    println!(
        "{kernel} {input} {n_r} x {n_c}: {n} matches (pairs {h:016x}), min {:.2} ms, median {:.2} ms",
        times.first().copied().unwrap_or(f64::NAN),
        times.get(times.len() / 2).copied().unwrap_or(f64::NAN)
    );
}

/// `u32 n_r, n_c, dim` then `f32` weights, `d_r`, `d_c`, little endian (`dim` must be `C`).
fn read_input(path: &str) -> (Vec<f32>, Vec<f32>, Vec<f32>, usize, usize) {
    let bytes = std::fs::read(path).expect("input file");
    let word = |i: usize| u32::from_le_bytes(bytes[4 * i..4 * i + 4].try_into().unwrap()) as usize;
    let (n_r, n_c, dim) = (word(0), word(1), word(2));
    assert_eq!(dim, C, "this example runs C = {C}");
    let f: Vec<f32> = bytes[12..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let nw = weights_len(C);
    assert_eq!(f.len(), nw + (n_r + n_c) * C, "input length");
    let d_c = f[nw + n_r * C..].to_vec();
    let d_r = f[nw..nw + n_r * C].to_vec();
    (f[..nw].to_vec(), d_r, d_c, n_r, n_c)
}
