//! Tests of the matching layer against a direct O(N_r N_c) reference, LightGlue's order of
//! operations, and the scratch-size contracts.

extern crate std;
use super::*;
use std::vec;
use std::vec::Vec;

type Rng = crate::rng::SplitMix64;

fn weights(rng: &mut Rng, c: usize, gain: f32) -> Vec<f32> {
    let a = gain * libm::sqrtf(3.0 / c as f32);
    (0..weights_len(c))
        .map(|_| a * rng.symmetric_f32())
        .collect()
}

fn normalise(d: &mut [f32], c: usize) {
    for row in d.chunks_exact_mut(c) {
        let n = libm::sqrtf(row.iter().map(|v| v * v).sum::<f32>()).max(1e-12);
        row.iter_mut().for_each(|v| *v /= n);
    }
}

/// `n_r` random unit descriptors and `n_c` camera descriptors, the first half of which are
/// noisy copies of reflectance descriptors (so there are true matches).
fn descriptors(rng: &mut Rng, n_r: usize, n_c: usize, c: usize) -> (Vec<f32>, Vec<f32>) {
    let mut d_r: Vec<f32> = (0..n_r * c).map(|_| rng.symmetric_f32()).collect();
    normalise(&mut d_r, c);
    let mut d_c: Vec<f32> = (0..n_c * c).map(|_| rng.symmetric_f32()).collect();
    for j in 0..n_c.min(n_r) / 2 {
        let i = (j * 7 + 3) % n_r;
        for k in 0..c {
            d_c[j * c + k] = d_r[i * c + k] + 0.2 * rng.symmetric_f32();
        }
    }
    normalise(&mut d_c, c);
    (d_r, d_c)
}

/// The full-matrix reference, in f64, written straight from LightGlue.
fn reference(w: &[f32], c: usize, d_r: &[f32], d_c: &[f32], th: f32) -> Vec<(u32, u32, f64)> {
    let n_r = d_r.len() / c;
    let n_c = d_c.len() / c;
    if n_r == 0 || n_c == 0 {
        return Vec::new();
    }
    let side = |off: usize, d: &[f32]| {
        let wm = &w[off..off + c * c];
        let b = &w[off + c * c..off + c * c + c];
        let wz = &w[off + c * c + c..off + c * c + 2 * c];
        let bz = w[off + c * c + 2 * c] as f64;
        let scale = (c as f64).powf(-0.25);
        let mut m = Vec::new();
        let mut ls = Vec::new();
        for di in d.chunks_exact(c) {
            for o in 0..c {
                let s: f64 = (0..c).map(|k| wm[o * c + k] as f64 * di[k] as f64).sum();
                m.push((s + b[o] as f64) * scale);
            }
            let z: f64 = (0..c).map(|k| wz[k] as f64 * di[k] as f64).sum::<f64>() + bz;
            ls.push(-(1.0 + (-z).exp()).ln());
        }
        (m, ls)
    };
    let (m_r, ls_r) = side(0, d_r);
    let (m_c, ls_c) = side(side_len(c), d_c);
    let s: Vec<f64> = (0..n_r * n_c)
        .map(|ij| {
            let (i, j) = (ij / n_c, ij % n_c);
            (0..c).map(|k| m_r[i * c + k] * m_c[j * c + k]).sum()
        })
        .collect();
    let lse = |vals: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = vals.collect();
        let mx = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        mx + v.iter().map(|x| (x - mx).exp()).sum::<f64>().ln()
    };
    let lr: Vec<f64> = (0..n_r)
        .map(|i| lse(&mut (0..n_c).map(|j| s[i * n_c + j])))
        .collect();
    let lc: Vec<f64> = (0..n_c)
        .map(|j| lse(&mut (0..n_r).map(|i| s[i * n_c + j])))
        .collect();
    let logp = |i: usize, j: usize| {
        (s[i * n_c + j] - lr[i]) + (s[i * n_c + j] - lc[j]) + ls_r[i] + ls_c[j]
    };
    let argmax = |n: usize, f: &dyn Fn(usize) -> f64| {
        let mut best = 0;
        for k in 1..n {
            if f(k) > f(best) {
                best = k;
            }
        }
        best
    };
    let mut out = Vec::new();
    for i in 0..n_r {
        let j = argmax(n_c, &|j| logp(i, j));
        let i2 = argmax(n_r, &|i| logp(i, j));
        let score = logp(i, j).exp();
        if i2 == i && score > th as f64 {
            out.push((i as u32, j as u32, score));
        }
    }
    out
}

fn ours(
    layer: &MatchingLayer,
    d_r: &[f32],
    d_c: &[f32],
    normaliser: Normaliser,
) -> Result<Vec<Match>, MatchError> {
    let c = layer.dim();
    let (n_r, n_c) = (d_r.len() / c, d_c.len() / c);
    let mut s = vec![f32::NAN; scratch_f32_len(n_r, n_c, c)];
    let mut u = vec![7u32; scratch_u32_len(n_r, n_c)];
    let mut out = vec![Match::default(); n_r.min(n_c)];
    let n = layer.run(d_r, d_c, &mut s, &mut u, &mut out, normaliser)?;
    out.truncate(n);
    Ok(out)
}

fn assert_same(layer: &MatchingLayer, w: &[f32], d_r: &[f32], d_c: &[f32]) -> usize {
    let want = reference(w, layer.dim(), d_r, d_c, layer.threshold());
    for normaliser in [Normaliser::Auto, Normaliser::Online] {
        let got = ours(layer, d_r, d_c, normaliser).unwrap();
        let got_ij: Vec<(u32, u32)> = got.iter().map(|m| (m.r, m.c)).collect();
        let want_ij: Vec<(u32, u32)> = want.iter().map(|m| (m.0, m.1)).collect();
        assert_eq!(got_ij, want_ij, "{normaliser:?}");
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (g.score as f64 - w.2).abs() < 1e-5,
                "{normaliser:?}: score {} vs {}",
                g.score,
                w.2
            );
        }
    }
    want.len()
}

fn in_place(layer: &MatchingLayer, d_r: &[f32], d_c: &[f32]) -> Result<Vec<Match>, MatchError> {
    let c = layer.dim();
    let (n_r, n_c) = (d_r.len() / c, d_c.len() / c);
    let mut pr = vec![f32::NAN; packed_rows_len(n_r, c)];
    let mut pc = vec![f32::NAN; packed_cols_len(n_c, c)];
    pr[..d_r.len()].copy_from_slice(d_r);
    pc[..d_c.len()].copy_from_slice(d_c);
    let mut s = vec![f32::NAN; scratch_f32_len_in_place(n_r, n_c, c)];
    let mut u = vec![7u32; scratch_u32_len(n_r, n_c)];
    let mut out = vec![Match::default(); n_r.min(n_c)];
    let n = layer.match_in_place(&mut pr, n_r, &mut pc, n_c, &mut s, &mut u, &mut out)?;
    out.truncate(n);
    Ok(out)
}

#[test]
fn in_place_is_bit_identical_to_match_into() {
    let mut rng = Rng::new(11);
    let mut total = 0;
    for &(n_r, n_c, c, gain) in &[
        (37, 53, 16, 3.0),
        (130, 97, 64, 3.0),
        (9, 300, 5, 3.0),
        (3, 2, 3, 3.0),
        (1, 1, 8, 3.0),
        (70, 45, 32, 40.0), // large scores: the online normaliser
    ] {
        let w = weights(&mut rng, c, gain);
        let layer = MatchingLayer::new(c, &w).unwrap();
        let (d_r, d_c) = descriptors(&mut rng, n_r, n_c, c);
        let a = ours(&layer, &d_r, &d_c, Normaliser::Auto).unwrap();
        let b = in_place(&layer, &d_r, &d_c).unwrap();
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!((x.r, x.c, x.score.to_bits()), (y.r, y.c, y.score.to_bits()));
        }
        total += a.len();
    }
    assert!(total > 20, "too few matches to mean anything: {total}");
    // Short buffers are typed errors.
    let w = weights(&mut rng, 4, 1.0);
    let layer = MatchingLayer::new(4, &w).unwrap();
    let mut pr = vec![0.0; 4 * 5];
    let mut pc = vec![0.0; 4 * 5];
    let mut s = vec![0.0; scratch_f32_len_in_place(5, 5, 4)];
    let mut u = vec![0; scratch_u32_len(5, 5)];
    let mut out = vec![Match::default(); 5];
    assert!(matches!(
        layer.match_in_place(&mut pr, 5, &mut pc, 5, &mut s, &mut u, &mut out),
        Err(MatchError::PackedTooSmall { .. })
    ));
    let mut pr = vec![f32::NAN; packed_rows_len(5, 4)];
    let mut pc = vec![0.0; packed_cols_len(5, 4)];
    assert!(matches!(
        layer.match_in_place(&mut pr, 5, &mut pc, 5, &mut s, &mut u, &mut out),
        Err(MatchError::NonFiniteDescriptor { .. })
    ));
}

#[test]
fn matches_reference_on_random_inputs() {
    let mut rng = Rng::new(1);
    let mut total = 0;
    for &(n_r, n_c, c) in &[
        (37, 53, 16),
        (53, 37, 16),
        (130, 97, 64),
        (9, 300, 5),
        (64, 64, 64),
        (3, 2, 3),
    ] {
        let w = weights(&mut rng, c, 3.0);
        let layer = MatchingLayer::new(c, &w).unwrap();
        let (d_r, d_c) = descriptors(&mut rng, n_r, n_c, c);
        total += assert_same(&layer, &w, &d_r, &d_c);
    }
    assert!(total > 20, "too few matches to mean anything: {total}");
}

#[test]
fn matches_reference_with_large_scores_online_path() {
    // Gain 40 makes |S| reach hundreds: the direct attempt stops at its first strip and the
    // online normaliser runs for Auto too.
    let mut rng = Rng::new(2);
    let c = 32;
    let w = weights(&mut rng, c, 40.0);
    let layer = MatchingLayer::new(c, &w).unwrap();
    let (d_r, d_c) = descriptors(&mut rng, 45, 70, c);
    assert!(assert_same(&layer, &w, &d_r, &d_c) > 5);
    let direct = ours(&layer, &d_r, &d_c, Normaliser::DirectOrFail);
    assert_eq!(direct, Err(MatchError::ScoreOverflow));
}

/// `C = 2`, identity projections, zero biases and matchability logits: `S = d_r . d_c / sqrt 2`
/// (each side scaled by `C^(-1/4)`).
fn identity_layer_weights() -> Vec<f32> {
    let side = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    side.iter().chain(side.iter()).copied().collect()
}

#[test]
fn direct_sums_are_used_past_the_bound_when_the_scores_allow_and_checked_per_column() {
    let w = identity_layer_weights();
    let layer = MatchingLayer::new(2, &w).unwrap();
    let mut rng = Rng::new(11);
    let mut small = |n: usize| -> Vec<f32> { (0..2 * n).map(|_| rng.symmetric_f32()).collect() };
    // Cauchy-Schwarz bound 10 x 10 / sqrt 2 = 70.7 > 40 (what the direct path once needed), but the two long
    // descriptors are orthogonal, so every |S| stays below 7.1: the direct sums are exact and must
    // agree, and must be the ones used.
    let mut d_r = small(20);
    let mut d_c = small(30);
    d_r[..2].copy_from_slice(&[10.0, 0.0]);
    d_c[..2].copy_from_slice(&[0.0, 10.0]);
    let n = assert_same(&layer, &w, &d_r, &d_c);
    assert!(n > 0, "no matches: nothing compared");
    let direct = ours(&layer, &d_r, &d_c, Normaliser::DirectOrFail);
    assert!(direct.is_ok(), "the direct sums were refused: {direct:?}");
    // Every row's lse stays in range, but camera descriptor 0 scores between -64 and -106 against
    // every row: only its column is outside DIRECT_LSE_RANGE, so pass 1 runs again online and the
    // results must still agree.
    let mut d_r = small(20);
    d_r.iter_mut().step_by(2).for_each(|x| *x = 2.0 + 0.5 * *x);
    let mut d_c = small(30);
    d_c[..2].copy_from_slice(&[-60.0, 0.0]);
    assert!(assert_same(&layer, &w, &d_r, &d_c) > 0);
    let direct = ours(&layer, &d_r, &d_c, Normaliser::DirectOrFail);
    assert_eq!(
        direct,
        Err(MatchError::ScoreOverflow),
        "the column check let it through"
    );
    // A row out of range only in the last, partial strip (row 36 of 37 scores about 99 against
    // camera descriptor 0): the direct attempt stops there, after earlier strips updated the
    // columns, and the online pass must start clean.
    let mut d_r = small(37);
    let mut d_c = small(30);
    d_r[72..74].copy_from_slice(&[14.0, 0.0]);
    d_c[..2].copy_from_slice(&[10.0, 0.0]);
    assert!(assert_same(&layer, &w, &d_r, &d_c) > 0);
    let direct = ours(&layer, &d_r, &d_c, Normaliser::DirectOrFail);
    assert_eq!(
        direct,
        Err(MatchError::ScoreOverflow),
        "the row check let it through"
    );
}

#[test]
fn ties_go_to_the_lowest_index() {
    let mut rng = Rng::new(3);
    let c = 8;
    // One projection for both sides (LightGlue's sharing), so a copied descriptor scores
    // its own norm squared.
    let mut w = weights(&mut rng, c, 8.0);
    let half = side_len(c);
    w[c * c..c * c + c].fill(0.0); // no bias: S_ij is then the projections' dot product
    let (a, b) = w.split_at_mut(half);
    b.copy_from_slice(a);
    let layer = MatchingLayer::new(c, &w).unwrap();
    let (mut d_r, mut d_c) = descriptors(&mut rng, 20, 30, c);
    // Camera 5 and 17 are both copies of reflectance 2: row 2 ties between them.
    // Reflectance 9 and 19 are copies of reflectance 11, and camera 12 a copy of it too:
    // column 12 ties between rows 9, 11 and 19.
    let r2 = d_r[2 * c..3 * c].to_vec();
    let r11 = d_r[11 * c..12 * c].to_vec();
    d_c[5 * c..6 * c].copy_from_slice(&r2);
    d_c[17 * c..18 * c].copy_from_slice(&r2);
    d_r[9 * c..10 * c].copy_from_slice(&r11);
    d_r[19 * c..20 * c].copy_from_slice(&r11);
    d_c[12 * c..13 * c].copy_from_slice(&r11);
    assert_same(&layer, &w, &d_r, &d_c);
    let got = ours(&layer, &d_r, &d_c, Normaliser::Auto).unwrap();
    assert!(got.iter().any(|m| m.r == 2 && m.c == 5), "{got:?}");
    // (Camera 4 is a noisy copy of reflectance 11 as well; either way row 9 wins the tie.)
    assert!(got.iter().any(|m| m.r == 9), "{got:?}");
    assert!(!got.iter().any(|m| m.r == 11 || m.r == 19 || m.c == 17));
    // All-equal descriptors: every entry ties; only (0, 0) is mutual.
    let d_r = vec![0.5f32; 4 * c];
    let d_c = vec![0.5f32; 6 * c];
    let got = ours(&layer, &d_r, &d_c, Normaliser::Auto).unwrap();
    assert_eq!(got.len(), 1);
    assert_eq!((got[0].r, got[0].c), (0, 0));
    assert_same(&layer, &w, &d_r, &d_c);
}

#[test]
fn one_element_and_empty_sides() {
    let mut rng = Rng::new(4);
    let c = 12;
    let w = weights(&mut rng, c, 3.0);
    let layer = MatchingLayer::new(c, &w).unwrap();
    for &(n_r, n_c) in &[(1, 1), (1, 17), (17, 1), (0, 5), (5, 0), (0, 0)] {
        let (d_r, d_c) = descriptors(&mut rng, n_r, n_c, c);
        assert_same(&layer, &w, &d_r, &d_c);
        let got = ours(&layer, &d_r, &d_c, Normaliser::Auto).unwrap();
        if n_r == 0 || n_c == 0 {
            assert!(got.is_empty());
        } else {
            assert_eq!(got.len(), 1, "one side of one: its best is mutual");
        }
    }
    // Empty sides need no scratch and no output.
    let n = layer.match_into(&[], &[0.0; 12], &mut [], &mut [], &mut []);
    assert_eq!(n, Ok(0));
}

#[test]
fn hand_computed_two_by_two() {
    // C = 1, W = 1, b = 0, matchability logits 0 (logsigmoid = -ln 2) on both sides.
    // m = d (C^(1/4) = 1), S = [[2, -3], [-2, 3]] for d_r = [1, -1], d_c = [2, -3].
    let w = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let layer = MatchingLayer::new(1, &w).unwrap();
    let mut s = vec![0.0f32; scratch_f32_len(2, 2, 1)];
    let mut u = vec![0u32; scratch_u32_len(2, 2)];
    let mut out = [Match::default(); 2];
    let n = layer
        .match_into(&[1.0, -1.0], &[2.0, -3.0], &mut s, &mut u, &mut out)
        .unwrap();
    assert_eq!(n, 2);
    // log P_00 = (2 - ln(e^2 + e^-3)) + (2 - ln(e^2 + e^-2)) - 2 ln 2.
    let l = |a: f64, b: f64| (a.exp() + b.exp()).ln();
    let p00 = ((2.0 - l(2.0, -3.0)) + (2.0 - l(2.0, -2.0)) - 2.0 * 2f64.ln()).exp();
    let p11 = ((3.0 - l(-2.0, 3.0)) + (3.0 - l(-3.0, 3.0)) - 2.0 * 2f64.ln()).exp();
    assert_eq!((out[0].r, out[0].c, out[1].r, out[1].c), (0, 0, 1, 1));
    assert!((out[0].score as f64 - p00).abs() < 1e-6, "{}", out[0].score);
    assert!((out[1].score as f64 - p11).abs() < 1e-6, "{}", out[1].score);
    // p00 = 0.2439..., p11 = 0.2477...: a threshold of 0.245 keeps only (1, 1).
    let strict = layer.with_threshold(0.245).unwrap();
    let n = strict
        .match_into(&[1.0, -1.0], &[2.0, -3.0], &mut s, &mut u, &mut out)
        .unwrap();
    assert_eq!((n, out[0].r), (1, 1));
}

#[test]
fn lightglue_threshold_filters_like_the_reference() {
    let mut rng = Rng::new(5);
    let c = 16;
    let mut w = weights(&mut rng, c, 8.0);
    // Confident matchability on both sides (b_z = 4), so some scores pass 0.1.
    w[side_len(c) - 1] = 4.0;
    w[2 * side_len(c) - 1] = 4.0;
    let layer = MatchingLayer::new(c, &w)
        .unwrap()
        .with_threshold(LIGHTGLUE_THRESHOLD)
        .unwrap();
    let (d_r, d_c) = descriptors(&mut rng, 60, 80, c);
    let kept = assert_same(&layer, &w, &d_r, &d_c);
    let all = reference(&w, c, &d_r, &d_c, 0.0).len();
    assert!(kept < all && kept > 0, "kept {kept} of {all}");
}

#[test]
fn errors_are_typed() {
    let c = 4;
    let w = vec![0.1f32; weights_len(c)];
    assert_eq!(weights_len(4), 2 * (16 + 8 + 1));
    assert_eq!(MatchingLayer::new(0, &[]).unwrap_err(), MatchError::ZeroDim);
    assert_eq!(
        MatchingLayer::new(c, &w[1..]).unwrap_err(),
        MatchError::WeightsLength {
            expected: 50,
            got: 49
        }
    );
    let mut bad = w.clone();
    bad[30] = f32::INFINITY;
    assert_eq!(
        MatchingLayer::new(c, &bad).unwrap_err(),
        MatchError::NonFiniteWeight { index: 30 }
    );
    let layer = MatchingLayer::new(c, &w).unwrap();
    assert_eq!(
        layer.with_threshold(f32::NAN).unwrap_err(),
        MatchError::InvalidThreshold
    );
    let d_r = vec![0.5f32; 3 * c];
    let d_c = vec![0.5f32; 5 * c];
    let mut s = vec![0.0f32; scratch_f32_len(3, 5, c)];
    let mut u = vec![0u32; scratch_u32_len(3, 5)];
    let mut out = [Match::default(); 3];
    assert_eq!(
        layer.match_into(&d_r[1..], &d_c, &mut s, &mut u, &mut out),
        Err(MatchError::DescriptorLength {
            side: Side::Reflectance,
            len: 11,
            dim: 4
        })
    );
    let mut nan = d_c.clone();
    nan[13] = f32::NAN;
    assert_eq!(
        layer.match_into(&d_r, &nan, &mut s, &mut u, &mut out),
        Err(MatchError::NonFiniteDescriptor {
            side: Side::Camera,
            index: 3
        })
    );
    let short = s.len() - 1;
    assert_eq!(
        layer.match_into(&d_r, &d_c, &mut s[..short], &mut u, &mut out),
        Err(MatchError::ScratchTooSmall {
            needed: short + 1,
            got: short
        })
    );
    let short = u.len() - 1;
    assert!(matches!(
        layer.match_into(&d_r, &d_c, &mut s, &mut u[..short], &mut out),
        Err(MatchError::IndexScratchTooSmall { .. })
    ));
    assert_eq!(
        layer.match_into(&d_r, &d_c, &mut s, &mut u, &mut out[..2]),
        Err(MatchError::OutputTooSmall { needed: 3, got: 2 })
    );
    // Finite but huge weights overflow the projection.
    let huge = vec![1.0e30f32; weights_len(c)];
    let layer = MatchingLayer::new(c, &huge).unwrap();
    assert_eq!(
        layer.match_into(&d_r, &d_c, &mut s, &mut u, &mut out),
        Err(MatchError::ScoreOverflow)
    );
    // Every error prints something.
    let text = std::format!("{}", MatchError::ScoreOverflow);
    assert!(!text.is_empty());
}

#[test]
fn exp_approx_error_bound() {
    let mut worst = 0.0f64;
    let n = 200_000;
    for k in 0..=n {
        let x = -87.0 + 175.0 * k as f32 / n as f32;
        let want = (x as f64).exp();
        let got = exp_approx(x) as f64;
        worst = worst.max(((got - want) / want).abs());
    }
    assert!(worst < 4e-7, "worst relative error {worst:e}");
    assert_eq!(exp_approx(0.0), 1.0);
    assert!(exp_approx(-1.0e30) > 0.0 && exp_approx(-1.0e30) < 2e-38);
    assert!(exp_approx(1.0e30).is_finite());
}

/// `check_finite`'s blocks name the same first bad row as a search value by value: NaN and
/// both infinities at a block's first and last value, mid-block, in the short last block, and
/// a second bad value after the first.
#[test]
fn the_block_finiteness_test_names_the_first_bad_row() {
    let c = 24;
    let n = 64 * 5 + 17;
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        for at in [0, 1, 63, 64, 65, 127, 200, 64 * 5, n - 1] {
            let mut d = vec![0.5f32; n];
            d[at] = bad;
            if at + 70 < n {
                d[at + 70] = f32::NAN;
            }
            let want = d.iter().position(|v| !v.is_finite()).map(|p| p / c);
            match check_finite(&d, c, Side::Camera) {
                Err(MatchError::NonFiniteDescriptor { side, index }) => {
                    assert_eq!(side, Side::Camera);
                    assert_eq!(Some(index), want, "bad {bad} at {at}");
                }
                other => panic!("bad {bad} at {at}: {other:?}"),
            }
        }
    }
    assert!(check_finite(&vec![1.0f32; n], c, Side::Reflectance).is_ok());
    assert!(check_finite(&[], c, Side::Reflectance).is_ok());
}
