//! The learned projections and matchability of the matching layer (its first two lines):
//!
//! ```text
//! m_k = (W_k d_k + b_k) / C^(1/4)          packed k-major in blocks of the kernel's width
//! z_k = logsigmoid(w_zk . d_k + b_zk)      per descriptor
//! ```
//!
//! [`project`] writes into separate scratch; [`project_in_place`] packs over the descriptors'
//! own buffers with the same operations in the same order, so the two are bit-identical.

use super::{dot8, NR};

/// Lanes of one projection group: [`NR`] descriptors at a time (a whole number of packed
/// blocks on both sides, since `NR` is a multiple of `MR`).
const G: usize = NR;

/// Projects the `rows <= G` descriptors of `dblk` (`rows x C`, row-major) into the packed
/// blocks `pgrp` (`G / width` blocks of `width` lanes, `k`-major), writing zeros for the missing
/// lanes; returns the largest squared norm (NaN if any). `dt` (`C x G` scratch) receives the
/// group transposed, so that each output component is one `G`-lane multiply-add chain:
/// `m_k = (b_k + sum_kk W_k,kk d_kk) * scale`, summed over `kk` in order (the same operations
/// in the same order for every lane, packed or in place).
#[inline(always)]
#[allow(clippy::too_many_arguments)] // one group, its weights, its scratch and its output
fn project_group(
    dblk: &[f32],
    rows: usize,
    w: &[f32],
    b: &[f32],
    scale: f32,
    width: usize,
    dt: &mut [f32],
    pgrp: &mut [f32],
) -> f32 {
    let c = b.len();
    dt.fill(0.0);
    for (lane, di) in dblk.chunks_exact(c).take(rows).enumerate() {
        for (kk, &x) in di.iter().enumerate() {
            if let Some(t) = dt.get_mut(kk * G + lane) {
                *t = x;
            }
        }
    }
    let mut n2 = [0.0f32; G];
    // `KB` output components at a time: independent multiply-add chains keep the vector units
    // busy (one chain waits on its add's latency); each component's sum is still over `kk` in
    // order, so the result does not depend on `KB`.
    let mut k = 0;
    while k + KB <= c {
        let acc = project_components::<KB>(w, b, k, dt);
        for (q, a) in acc.iter().enumerate() {
            store_component(a, k + q, rows, scale, width, c, &mut n2, pgrp);
        }
        k += KB;
    }
    while k < c {
        let acc = project_components::<1>(w, b, k, dt);
        store_component(&acc[0], k, rows, scale, width, c, &mut n2, pgrp);
        k += 1;
    }
    let mut max2 = 0.0f32;
    for &v in &n2[..rows] {
        if v.is_nan() || v > max2 {
            max2 = v; // also propagates a non-finite norm
        }
    }
    max2
}

/// Output components projected together by [`project_group`].
const KB: usize = 8;

/// `b_k + sum_kk W_k,kk d_kk` for the `Q` components `k0 .. k0 + Q` of a transposed group
/// `dt` (`C x G`), each summed over `kk` in order.
#[inline(always)]
fn project_components<const Q: usize>(
    w: &[f32],
    b: &[f32],
    k0: usize,
    dt: &[f32],
) -> [[f32; G]; Q] {
    let c = b.len();
    let mut acc = [[0.0f32; G]; Q];
    let mut wq = [&[][..]; Q];
    for q in 0..Q {
        acc[q] = [b[k0 + q]; G];
        wq[q] = &w[(k0 + q) * c..(k0 + q + 1) * c];
    }
    for (kk, dkk) in dt.chunks_exact(G).enumerate().take(c) {
        let Ok(dkk) = <&[f32; G]>::try_from(dkk) else {
            break;
        };
        for q in 0..Q {
            let wkk = wq[q][kk];
            for l in 0..G {
                acc[q][l] += dkk[l] * wkk;
            }
        }
    }
    acc
}

/// Scales component `k` of a group (`rows` valid lanes, zeros past them), adds it to the lanes'
/// squared norms and writes it into the packed blocks.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // one component, its group's shape and its outputs
fn store_component(
    acc: &[f32; G],
    k: usize,
    rows: usize,
    scale: f32,
    width: usize,
    c: usize,
    n2: &mut [f32; G],
    pgrp: &mut [f32],
) {
    let mut v = [0.0f32; G];
    for l in 0..G {
        v[l] = if l < rows { acc[l] * scale } else { 0.0 };
        n2[l] += v[l] * v[l];
    }
    for (q, pblk) in pgrp.chunks_exact_mut(width * c).enumerate() {
        if let Some(dst) = pblk.get_mut(k * width..(k + 1) * width) {
            dst.copy_from_slice(&v[q * width..(q + 1) * width]);
        }
    }
}

/// Folds a group's largest squared norm into the running one (NaN sticks).
#[inline(always)]
fn fold_max(max2: f32, n2: f32) -> f32 {
    if max2.is_nan() || n2.is_nan() || n2 > max2 {
        if max2.is_nan() {
            max2
        } else {
            n2
        }
    } else {
        max2
    }
}

/// [`project`] with the packed output over the input: `d` holds `n` descriptors in its first
/// `n C` values and is `round_up(n, width) C` long. Each group of `NR` descriptors occupies
/// the same range before and after packing (or the tail, fewer), so it is staged in `block`
/// (`NR x C`) and written back packed. Same operations in the same order as [`project`], so
/// bit-identical. `dt` is `C x NR` scratch.
#[allow(clippy::too_many_arguments)] // one side's weights, its scratch and its buffer
#[inline(always)]
pub(super) fn project_in_place(
    d: &mut [f32],
    n: usize,
    w: &[f32],
    b: &[f32],
    scale: f32,
    width: usize,
    dt: &mut [f32],
    block: &mut [f32],
) -> f32 {
    let c = b.len();
    let mut max2 = 0.0f32;
    for (gi, pgrp) in d.chunks_mut(G * c).enumerate() {
        let rows = n.saturating_sub(gi * G).min(G);
        let staged = &mut block[..rows * c];
        staged.copy_from_slice(&pgrp[..rows * c]);
        let n2 = project_group(staged, rows, w, b, scale, width, dt, pgrp);
        max2 = fold_max(max2, n2);
    }
    max2
}

/// `m = (W d + b) * scale` for every descriptor, written `k`-major in blocks of `width`
/// descriptors (`packed[(n / width) * width * C + k * width + n % width]`), padding zero,
/// [`NR`] descriptors at a time (`project_group`). `dt` is `C x NR` scratch. Returns the
/// largest squared norm of a projected descriptor (non-finite if any projection overflowed).
#[allow(clippy::too_many_arguments)] // one side's weights, its scratch and its output
#[inline(always)]
pub(super) fn project(
    d: &[f32],
    w: &[f32],
    b: &[f32],
    scale: f32,
    width: usize,
    dt: &mut [f32],
    packed: &mut [f32],
) -> f32 {
    let c = b.len();
    let mut max2 = 0.0f32;
    for (dgrp, pgrp) in d.chunks(G * c).zip(packed.chunks_mut(G * c)) {
        let rows = dgrp.len() / c;
        let n2 = project_group(dgrp, rows, w, b, scale, width, dt, pgrp);
        max2 = fold_max(max2, n2);
    }
    max2
}

/// `logsigmoid(w_z . d + b_z)` per descriptor, written to `out[..n]`.
#[inline(always)]
pub(super) fn matchability(d: &[f32], wz: &[f32], bz: f32, out: &mut [f32]) {
    let c = wz.len();
    for (o, di) in out.iter_mut().zip(d.chunks_exact(c)) {
        *o = log_sigmoid(dot8(wz, di) + bz);
    }
}

/// `log(1 / (1 + exp(-z))) = min(z, 0) - log1p(exp(-|z|))`, stable for all finite `z`.
pub(super) fn log_sigmoid(z: f32) -> f32 {
    let m = if z < 0.0 { z } else { 0.0 };
    m - libm::log1pf(libm::expf(-libm::fabsf(z)))
}
