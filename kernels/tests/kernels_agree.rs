//! Every kernel this CPU runs against a plain dot product and against the portable kernel, on
//! strips of every edge shape (one to four row blocks, one to seven column panels: whole and
//! partial register tiles), and the whole
//! layer's matches with each kernel. On a CPU without AVX-512 only the portable kernel is
//! checked (and the test says so).

use eepnet_core::matching::{
    scratch_f32_len, scratch_u32_len, weights_len, Match, MatchingLayer, PortableKernel,
    ScoreKernel, STRIP_ROWS, TILE_COLS, TILE_ROWS,
};
use eepnet_core::rng::SplitMix64;

/// `n` random rows of width `c`, packed as the layer packs them (`width`-lane blocks, `k`-major),
/// and unpacked (row-major).
fn packed(rng: &mut SplitMix64, n: usize, c: usize, width: usize) -> (Vec<f32>, Vec<f32>) {
    let plain: Vec<f32> = (0..n * c).map(|_| rng.symmetric_f32()).collect();
    let np = n.div_ceil(width) * width;
    let mut p = vec![0.0f32; np * c];
    for i in 0..n {
        for k in 0..c {
            p[(i / width) * width * c + k * width + i % width] = plain[i * c + k];
        }
    }
    (p, plain)
}

#[test]
fn every_kernel_scores_every_strip_shape() {
    let kernels = eepnet_kernels::available();
    if kernels.len() == 1 {
        println!("this CPU runs the portable kernel only; checking it alone");
    }
    let mut rng = SplitMix64::new(7);
    for c in [1usize, 3, 16, 64] {
        for rows in [1, TILE_ROWS, TILE_ROWS + 1, 3 * TILE_ROWS, STRIP_ROWS] {
            for panels in 1..=7 {
                let n = panels * TILE_COLS;
                let (a, ap) = packed(&mut rng, rows, c, TILE_ROWS);
                let (b, bp) = packed(&mut rng, n, c, TILE_COLS);
                let nrp = rows.div_ceil(TILE_ROWS) * TILE_ROWS;
                let mut want = vec![0.0f32; nrp * n];
                PortableKernel.scores(&a, &b, c, &mut want);
                for i in 0..rows {
                    for j in 0..n {
                        let mut s = 0.0f32;
                        for k in 0..c {
                            s += ap[i * c + k] * bp[j * c + k];
                        }
                        assert_eq!(want[i * n + j], s, "portable ({i}, {j}), C {c}");
                    }
                }
                for k in &kernels {
                    let mut got = vec![f32::NAN; nrp * n];
                    k.scores(&a, &b, c, &mut got);
                    for (x, (g, w)) in got.iter().zip(&want).enumerate() {
                        let tol = 1e-5 * (c as f32);
                        assert!(
                            (g - w).abs() <= tol,
                            "{} at {x}: {g} vs {w} (rows {rows}, panels {panels}, C {c})",
                            k.name()
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn a_kernel_given_short_buffers_writes_what_fits() {
    let mut rng = SplitMix64::new(8);
    let c = 8;
    let n = 3 * TILE_COLS;
    let (a, _) = packed(&mut rng, STRIP_ROWS, c, TILE_ROWS);
    let (b, _) = packed(&mut rng, n, c, TILE_COLS);
    let mut full = vec![0.0f32; STRIP_ROWS * n];
    PortableKernel.scores(&a, &b, c, &mut full);
    for k in eepnet_kernels::available() {
        // Room for one row block of the two: that block is written, nothing past it.
        let mut out = vec![f32::NAN; TILE_ROWS * n + 5];
        k.scores(&a, &b, c, &mut out);
        for (x, (g, w)) in out.iter().zip(&full).take(TILE_ROWS * n).enumerate() {
            assert!(
                (g - w).abs() <= 1e-5 * c as f32,
                "{} at {x}: {g} vs {w}",
                k.name()
            );
        }
        assert!(
            out[TILE_ROWS * n..].iter().all(|v| v.is_nan()),
            "{}",
            k.name()
        );
        // Nothing fits, or the rows or `C` make no whole block: nothing written, no panic.
        let mut untouched = vec![f32::NAN; TILE_ROWS * n];
        k.scores(&a, &b, c, &mut []);
        k.scores(&a[..3], &b, c, &mut untouched);
        k.scores(&a, &b, 0, &mut untouched);
        assert!(untouched.iter().all(|v| v.is_nan()), "{}", k.name());
    }
}

#[test]
fn the_layer_matches_alike_with_every_kernel() {
    // Gain 3: the direct sums; gain 90: scores in the hundreds, the direct attempt refused and
    // pass 1 run again online (each kernel's `assign` with its own exponential).
    for gain in [3.0f32, 90.0] {
        layer_matches_alike(gain);
    }
}

fn layer_matches_alike(gain: f32) {
    let c = 32;
    let mut rng = SplitMix64::new(9);
    let gain = gain * (3.0 / c as f32).sqrt();
    let w: Vec<f32> = (0..weights_len(c))
        .map(|_| gain * rng.symmetric_f32())
        .collect();
    for (n_r, n_c) in [(1, 1), (5, 17), (37, 41), (300, 250)] {
        let mut unit = |n: usize| {
            let mut d: Vec<f32> = (0..n * c).map(|_| rng.symmetric_f32()).collect();
            for row in d.chunks_exact_mut(c) {
                let s = row.iter().map(|v| v * v).sum::<f32>().sqrt();
                row.iter_mut().for_each(|v| *v /= s);
            }
            d
        };
        let d_r = unit(n_r);
        let mut d_c = unit(n_c);
        // Half the camera side are noisy copies, so that there are mutual matches.
        for j in 0..n_c / 2 {
            for k in 0..c {
                d_c[j * c + k] = d_r[(j * 3 % n_r) * c + k] + 0.05 * rng.symmetric_f32();
            }
        }
        let mut scratch = vec![0.0f32; scratch_f32_len(n_r, n_c, c)];
        let mut idx = vec![0u32; scratch_u32_len(n_r, n_c)];
        let run = |layer: &MatchingLayer, scratch: &mut [f32], idx: &mut [u32]| {
            let mut out = vec![Match::default(); n_r.min(n_c)];
            let n = layer
                .match_into(&d_r, &d_c, scratch, idx, &mut out)
                .expect("match");
            out.truncate(n);
            out
        };
        let portable = MatchingLayer::new(c, &w).expect("weights");
        let want = run(&portable, &mut scratch, &mut idx);
        assert!(n_r < 5 || !want.is_empty(), "no matches at {n_r} x {n_c}");
        for k in eepnet_kernels::available() {
            let got = run(&portable.with_kernel(k), &mut scratch, &mut idx);
            let pairs = |m: &[Match]| m.iter().map(|m| (m.r, m.c)).collect::<Vec<_>>();
            assert_eq!(pairs(&got), pairs(&want), "{} at {n_r} x {n_c}", k.name());
            for (g, w) in got.iter().zip(&want) {
                assert!((g.score - w.score).abs() < 1e-4, "{} score", k.name());
            }
        }
    }
}
