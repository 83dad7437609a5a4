//! The tile kernel and the two passes over `S = m_r m_c^T` that never store it (see the module
//! doc of [`crate::matching`] for the passes and the memory bound).
//!
//! [`kernel`] computes one `TILE_ROWS x TILE_COLS` block of `S` in registers, each `S_ij` the
//! sequential sum over `k`; [`Grid`] walks the packed projections block by block for pass 1
//! (row and column log-sum-exp, direct or online) and pass 2 (the argmaxes); [`Stats`] holds
//! the per-row and per-column statistics both passes share, carved from the caller's scratch.

use super::{MR, NR};

/// The per-row and per-column statistics of both passes, carved from the `f32` scratch.
pub(super) struct Stats<'s> {
    pub(super) lse_r: &'s mut [f32],
    pub(super) ls_r: &'s mut [f32],
    pub(super) h_r: &'s mut [f32],
    pub(super) cmax: &'s mut [f32],
    pub(super) csum: &'s mut [f32],
    pub(super) ccomp: &'s mut [f32],
    pub(super) ls_c: &'s mut [f32],
    pub(super) g_c: &'s mut [f32],
    pub(super) cbest: &'s mut [f32],
}

impl<'s> Stats<'s> {
    /// `3 nrp + 6 ncp` values from the front of `rest` (the caller checked the length).
    pub(super) fn split(rest: &'s mut [f32], nrp: usize, ncp: usize) -> Self {
        let (lse_r, rest) = rest.split_at_mut(nrp);
        let (ls_r, rest) = rest.split_at_mut(nrp);
        let (h_r, rest) = rest.split_at_mut(nrp);
        let (cmax, rest) = rest.split_at_mut(ncp);
        let (csum, rest) = rest.split_at_mut(ncp);
        let (ccomp, rest) = rest.split_at_mut(ncp);
        let (ls_c, rest) = rest.split_at_mut(ncp);
        let (g_c, rest) = rest.split_at_mut(ncp);
        let (cbest, _) = rest.split_at_mut(ncp);
        Self {
            lse_r,
            ls_r,
            h_r,
            cmax,
            csum,
            ccomp,
            ls_c,
            g_c,
            cbest,
        }
    }
}

/// `e^x` for `x` in `[-87, 88]` (clamped outside), branch-free so that LLVM vectorises it.
///
/// Cephes `expf`: `n = round(x log2 e)` by the `1.5 * 2^23` rounding trick, `r = x - n ln 2`
/// with `ln 2` split in two, `e^r ~ 1 + r + r^2 p(r)` with Cephes' degree-5 minimax `p` on
/// `|r| <= ln 2 / 2`, and `2^n` assembled in the exponent bits. Measured relative error against
/// correctly rounded `expf` over `[-87, 88]`: below `2.4e-7` (2 ulp; the unit test checks
/// `< 4e-7`). Results stay normal: the clamp keeps `2^n` within `[2^-126, 2^127]`.
#[inline(always)]
pub fn exp_approx(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    let x = if x < -87.0 { -87.0 } else { x };
    let x = if x > 88.0 { 88.0 } else { x };
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    let r = (x - n * C1) - n * C2;
    let r2 = r * r;
    let p = ((((1.987_569_2e-4 * r + 1.398_2e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let y = p * r2 + r + 1.0;
    let scale = f32::from_bits(t.to_bits().wrapping_add(127) << 23);
    y * scale
}

/// The packed projections and the tile loops over them.
pub(super) struct Grid<'s> {
    pub(super) mr: &'s [f32],
    pub(super) mc: &'s [f32],
    pub(super) dim: usize,
    pub(super) n_r: usize,
    pub(super) n_c: usize,
}

/// One `MR x NR` block of `S`: `acc[r][l] = sum_k a[k][r] b[k][l]`, `k` in order.
///
/// The `k` loop has an exit on a (never failing) length check: that keeps LLVM's loop
/// vectoriser from vectorising across `k` with gathers (which it does on AVX-512 otherwise) and
/// leaves the `r x l` body to the SLP vectoriser, which turns each row into `NR`-lane
/// multiplies and adds on register-resident accumulators.
#[inline(always)]
fn kernel(a: &[f32], b: &[f32]) -> [[f32; NR]; MR] {
    let mut acc = [[0.0f32; NR]; MR];
    for (ak, bk) in a.chunks_exact(MR).zip(b.chunks_exact(NR)) {
        let (Ok(ak), Ok(bk)) = (<&[f32; MR]>::try_from(ak), <&[f32; NR]>::try_from(bk)) else {
            break;
        };
        for r in 0..MR {
            let x = ak[r];
            for l in 0..NR {
                acc[r][l] += x * bk[l];
            }
        }
    }
    acc
}

/// 1.0 for the valid lanes of a panel starting at column `j0`, 0.0 for padding.
#[inline(always)]
fn lane_mask(j0: usize, n_c: usize) -> [f32; NR] {
    let mut m = [0.0f32; NR];
    for (l, v) in m.iter_mut().enumerate() {
        if j0 + l < n_c {
            *v = 1.0;
        }
    }
    m
}

const NEG_BIG: f32 = -1.0e30;

impl Grid<'_> {
    /// Pass 1, direct: `lse_r = log sum_j e^S`, `csum = sum_i e^S` (Kahan), one exponential per
    /// entry. Valid when `|S| <= DIRECT_EXP_BOUND`.
    pub(super) fn lse_direct(&self, lse_r: &mut [f32], csum: &mut [f32], ccomp: &mut [f32]) {
        csum.fill(0.0);
        ccomp.fill(0.0);
        let (c, n_r, n_c) = (self.dim, self.n_r, self.n_c);
        for (ib, (a, lse)) in self
            .mr
            .chunks_exact(MR * c)
            .zip(lse_r.chunks_exact_mut(MR))
            .enumerate()
        {
            let rows = (n_r - ib * MR).min(MR);
            let mut rsum = [[0.0f32; NR]; MR];
            for (jp, (b, (cs, cc))) in self
                .mc
                .chunks_exact(NR * c)
                .zip(csum.chunks_exact_mut(NR).zip(ccomp.chunks_exact_mut(NR)))
                .enumerate()
            {
                let acc = kernel(a, b);
                let mask = lane_mask(jp * NR, n_c);
                let mut col = [0.0f32; NR];
                for r in 0..MR {
                    if r < rows {
                        for l in 0..NR {
                            let e = exp_approx(acc[r][l]) * mask[l];
                            rsum[r][l] += e;
                            col[l] += e;
                        }
                    }
                }
                for l in 0..NR {
                    let y = col[l] - cc[l];
                    let t = cs[l] + y;
                    cc[l] = (t - cs[l]) - y;
                    cs[l] = t;
                }
            }
            for (r, out) in lse.iter_mut().enumerate() {
                let s: f32 = rsum[r].iter().sum();
                *out = libm::logf(s);
            }
        }
    }

    /// Pass 1, online: per row lane and per column a running maximum `m` and sum `z` of
    /// `e^(S - m)`. On return `cmax` and `csum` hold the columns' `m` and `z`; `lse_r` the
    /// rows' log-sum-exp.
    pub(super) fn lse_online(&self, lse_r: &mut [f32], cmax: &mut [f32], csum: &mut [f32]) {
        cmax.fill(NEG_BIG);
        csum.fill(0.0);
        let (c, n_r, n_c) = (self.dim, self.n_r, self.n_c);
        for (ib, (a, lse)) in self
            .mr
            .chunks_exact(MR * c)
            .zip(lse_r.chunks_exact_mut(MR))
            .enumerate()
        {
            let rows = (n_r - ib * MR).min(MR);
            let mut rmax = [[NEG_BIG; NR]; MR];
            let mut rsum = [[0.0f32; NR]; MR];
            for (jp, (b, (cm, cs))) in self
                .mc
                .chunks_exact(NR * c)
                .zip(cmax.chunks_exact_mut(NR).zip(csum.chunks_exact_mut(NR)))
                .enumerate()
            {
                let mut acc = kernel(a, b);
                let mask = lane_mask(jp * NR, n_c);
                for row in acc.iter_mut() {
                    for l in 0..NR {
                        if mask[l] == 0.0 {
                            row[l] = NEG_BIG;
                        }
                    }
                }
                let mut bm = [NEG_BIG; NR];
                for r in 0..MR {
                    if r < rows {
                        for l in 0..NR {
                            let s = acc[r][l];
                            let m = if s > rmax[r][l] { s } else { rmax[r][l] };
                            rsum[r][l] =
                                rsum[r][l] * exp_approx(rmax[r][l] - m) + exp_approx(s - m);
                            rmax[r][l] = m;
                            if s > bm[l] {
                                bm[l] = s;
                            }
                        }
                    }
                }
                let mut m = [0.0f32; NR];
                for l in 0..NR {
                    m[l] = if bm[l] > cm[l] { bm[l] } else { cm[l] };
                }
                let mut add = [0.0f32; NR];
                for r in 0..MR {
                    if r < rows {
                        for l in 0..NR {
                            add[l] += exp_approx(acc[r][l] - m[l]);
                        }
                    }
                }
                for l in 0..NR {
                    cs[l] = cs[l] * exp_approx(cm[l] - m[l]) + add[l];
                    cm[l] = m[l];
                }
            }
            for (r, out) in lse.iter_mut().enumerate() {
                let mut m = NEG_BIG;
                for &v in rmax[r].iter() {
                    if v > m {
                        m = v;
                    }
                }
                let mut z = 0.0f32;
                for (&v, &s) in rmax[r].iter().zip(rsum[r].iter()) {
                    z += s * libm::expf(v - m);
                }
                *out = m + libm::logf(z);
            }
        }
    }

    /// Pass 2: per row the column maximising `S_ij + g_j` into `row_best`, per column the row
    /// maximising `S_ij + h_i` into `col_best` (values in `cbest`). Lowest index wins ties.
    pub(super) fn argmax(
        &self,
        h_r: &[f32],
        g_c: &[f32],
        row_best: &mut [u32],
        cbest: &mut [f32],
        col_best: &mut [u32],
    ) {
        cbest.fill(f32::NEG_INFINITY);
        col_best.fill(u32::MAX);
        let (c, n_r) = (self.dim, self.n_r);
        for (ib, (a, h)) in self
            .mr
            .chunks_exact(MR * c)
            .zip(h_r.chunks_exact(MR))
            .enumerate()
        {
            let i0 = ib * MR;
            let rows = (n_r - i0).min(MR);
            let mut rv = [[f32::NEG_INFINITY; NR]; MR];
            let mut ri = [[u32::MAX; NR]; MR];
            for (jp, (b, (g, (cv, ci)))) in self
                .mc
                .chunks_exact(NR * c)
                .zip(
                    g_c.chunks_exact(NR).zip(
                        cbest
                            .chunks_exact_mut(NR)
                            .zip(col_best.chunks_exact_mut(NR)),
                    ),
                )
                .enumerate()
            {
                let acc = kernel(a, b);
                let j0 = (jp * NR) as u32;
                for r in 0..MR {
                    if r < rows {
                        let hr = h[r];
                        let i = (i0 + r) as u32;
                        for l in 0..NR {
                            let s = acc[r][l];
                            let vr = s + g[l];
                            if vr > rv[r][l] {
                                rv[r][l] = vr;
                                ri[r][l] = j0 + l as u32;
                            }
                            let vc = s + hr;
                            if vc > cv[l] {
                                cv[l] = vc;
                                ci[l] = i;
                            }
                        }
                    }
                }
            }
            for r in 0..rows {
                let mut bv = f32::NEG_INFINITY;
                let mut bi = u32::MAX;
                for (&v, &j) in rv[r].iter().zip(ri[r].iter()) {
                    if v > bv || (v == bv && j < bi) {
                        bv = v;
                        bi = j;
                    }
                }
                if let Some(o) = row_best.get_mut(i0 + r) {
                    *o = bi;
                }
            }
        }
    }

    /// `S_ij` recomputed with the kernel's order of operations (sequential over `k`).
    pub(super) fn score(&self, i: usize, j: usize) -> f32 {
        let c = self.dim;
        let a = self.mr.get((i / MR) * MR * c..).unwrap_or(&[]);
        let b = self.mc.get((j / NR) * NR * c..).unwrap_or(&[]);
        let mut s = 0.0f32;
        for k in 0..c {
            let x = a.get(k * MR + i % MR).copied().unwrap_or(0.0);
            let y = b.get(k * NR + j % NR).copied().unwrap_or(0.0);
            s += x * y;
        }
        s
    }
}
