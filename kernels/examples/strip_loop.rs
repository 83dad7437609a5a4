//! The score kernel alone, on one strip, for its throughput against the strip's shape:
//! `cargo run --release -p eepnet-kernels --example strip_loop -- KERNEL N_C ROWS [REPS]`
//! (for example `avx512 3008 16`). `ROWS` is a multiple of the row block (`TILE_ROWS`) and
//! `N_C` of the column panel (`TILE_COLS`); `C` = 64. Prints GFLOP/s (`2 ROWS N_C C` per strip)
//! and this core's measured FMA peak.

use eepnet_core::matching::{TILE_COLS, TILE_ROWS};

const C: usize = 64;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kernel = args.get(1).map_or("avx512", String::as_str);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3008);
    let rows: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(16);
    if n == 0 || rows == 0 || !n.is_multiple_of(TILE_COLS) || !rows.is_multiple_of(TILE_ROWS) {
        eprintln!("N_C must be a positive multiple of {TILE_COLS}, ROWS of {TILE_ROWS}");
        std::process::exit(2);
    }
    let reps: usize = args
        .get(4)
        .and_then(|s| s.parse().ok())
        .unwrap_or(400_000_000 / (rows * n));
    let k = eepnet_kernels::available()
        .into_iter()
        .find(|k| k.name() == kernel)
        .expect("kernel not available on this CPU");
    let mut rng = eepnet_core::rng::SplitMix64::new(3);
    let a: Vec<f32> = (0..rows * C).map(|_| rng.symmetric_f32()).collect();
    let b: Vec<f32> = (0..n * C).map(|_| rng.symmetric_f32()).collect();
    let mut out = vec![0.0f32; rows * n];
    let start = std::time::Instant::now();
    for _ in 0..reps {
        k.scores(&a, &b, C, &mut out);
        std::hint::black_box(&mut out);
    }
    let secs = start.elapsed().as_secs_f64();
    let gflops = (2 * rows * n * C * reps) as f64 / secs / 1e9;
    let peak = eepnet_kernels::fma_peak_gflops(300).unwrap_or(f64::NAN);
    println!(
        "{kernel}: {rows} x {n} x {C} strip, {gflops:.1} GFLOP/s ({:.0} % of the measured {peak:.1} peak)",
        100.0 * gflops / peak
    );
}
