//! The learned projections and matchability of the matching layer (its first two lines):
//!
//! ```text
//! m_k = (W_k d_k + b_k) / C^(1/4)          packed k-major in blocks of the kernel's width
//! z_k = logsigmoid(w_zk . d_k + b_zk)      per descriptor
//! ```
//!
//! [`project`] writes into separate scratch; [`project_in_place`] packs over the descriptors'
//! own buffers with the same operations in the same order, so the two are bit-identical.

use super::dot8;

/// `W^T` of a `C x C` row-major `w` into `wt`.
pub(super) fn transpose_into(w: &[f32], c: usize, wt: &mut [f32]) {
    for (o, wo) in w.chunks_exact(c).enumerate() {
        for (k, &v) in wo.iter().enumerate() {
            if let Some(t) = wt.get_mut(k * c + o) {
                *t = v;
            }
        }
    }
}

/// Projects one descriptor `di` into lane `lane` of the packed block `pblk` (`width` lanes,
/// `k`-major); returns its squared norm.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // one descriptor, its weights, its scratch and its slot
pub(super) fn project_one(
    di: &[f32],
    b: &[f32],
    scale: f32,
    wt: &[f32],
    row: &mut [f32],
    pblk: &mut [f32],
    lane: usize,
    width: usize,
) -> f32 {
    let c = b.len();
    row.copy_from_slice(b);
    for (&x, wk) in di.iter().zip(wt.chunks_exact(c)) {
        axpy(row, x, wk);
    }
    let mut n2 = 0.0f32;
    for (k, &m) in row.iter().enumerate() {
        let m = m * scale;
        n2 += m * m;
        if let Some(p) = pblk.get_mut(k * width + lane) {
            *p = m;
        }
    }
    n2
}

/// [`project`] with the packed output over the input: `d` holds `n` descriptors in its first
/// `n C` values and is `round_up(n, width) C` long. Each block of `width` descriptors occupies
/// the same range before and after packing, so it is staged in `block` (`width x C`) and
/// written back packed. Same operations in the same order as [`project`], so bit-identical.
#[allow(clippy::too_many_arguments)] // one side's weights, its scratch and its buffer
pub(super) fn project_in_place(
    d: &mut [f32],
    n: usize,
    w: &[f32],
    b: &[f32],
    scale: f32,
    width: usize,
    wt: &mut [f32],
    row: &mut [f32],
    block: &mut [f32],
) -> f32 {
    let c = b.len();
    transpose_into(w, c, wt);
    let mut max2 = 0.0f32;
    for (bi, pblk) in d.chunks_exact_mut(width * c).enumerate() {
        let rows = n.saturating_sub(bi * width).min(width);
        let staged = &mut block[..rows * c];
        staged.copy_from_slice(&pblk[..rows * c]);
        pblk.fill(0.0);
        for (lane, di) in staged.chunks_exact(c).enumerate() {
            let n2 = project_one(di, b, scale, wt, row, pblk, lane, width);
            if n2.is_nan() || n2 > max2 {
                max2 = n2; // also propagates a non-finite norm
            }
        }
    }
    max2
}

/// `m = (W d + b) * scale` for every descriptor, written `k`-major in blocks of `width`
/// descriptors (`packed[(n / width) * width * C + k * width + n % width]`), padding zero.
/// `wt` (`C x C` scratch) receives `W^T` so that each output row is a sum of scaled rows
/// (`m = b + sum_k d_k W^T_k`, vectorised over the outputs). Returns the largest squared norm
/// of a projected descriptor (non-finite if any projection overflowed).
#[allow(clippy::too_many_arguments)] // one side's weights, its scratch and its output
pub(super) fn project(
    d: &[f32],
    w: &[f32],
    b: &[f32],
    scale: f32,
    width: usize,
    wt: &mut [f32],
    row: &mut [f32],
    packed: &mut [f32],
) -> f32 {
    let c = b.len();
    transpose_into(w, c, wt);
    packed.fill(0.0);
    let mut max2 = 0.0f32;
    for (dblk, pblk) in d.chunks(width * c).zip(packed.chunks_exact_mut(width * c)) {
        for (lane, di) in dblk.chunks_exact(c).enumerate() {
            let n2 = project_one(di, b, scale, wt, row, pblk, lane, width);
            if n2.is_nan() || n2 > max2 {
                max2 = n2; // also propagates a non-finite norm
            }
        }
    }
    max2
}

/// `y += x a`, in 16-lane chunks so that it vectorises.
#[inline(always)]
pub(super) fn axpy(y: &mut [f32], x: f32, a: &[f32]) {
    let mut yc = y.chunks_exact_mut(16);
    let mut ac = a.chunks_exact(16);
    for (yv, av) in (&mut yc).zip(&mut ac) {
        for (p, q) in yv.iter_mut().zip(av) {
            *p += x * q;
        }
    }
    for (p, q) in yc.into_remainder().iter_mut().zip(ac.remainder()) {
        *p += x * q;
    }
}

/// `logsigmoid(w_z . d + b_z)` per descriptor, written to `out[..n]`.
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
