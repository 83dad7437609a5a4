//! The score kernel and the two passes over `S = m_r m_c^T` that never store it (see the module
//! doc of [`crate::matching`] for the passes and the memory bound).
//!
//! A [`ScoreKernel`] computes a strip of `S`: up to [`STRIP_ROWS`] rows against every column,
//! into a caller-owned buffer. [`PortableKernel`] does it with the register tile [`kernel`]
//! (each `S_ij` the sequential sum over `k`, written in safe Rust for LLVM to vectorise); a host
//! may hand the layer a faster one for its CPU (`eepnet-kernels` has AVX-512 FMA). [`Grid`]
//! walks the packed projections strip by strip for pass 1 (row and column log-sum-exp, direct or
//! online, and the column argmax) and pass 2 (the row argmax, only for the rows some column
//! chose); [`Stats`] holds the per-row and per-column statistics both passes share, carved from
//! the caller's scratch.

use super::{Assignment, MatchError, MR, NR};

/// Row blocks of [`super::TILE_ROWS`] rows per strip.
pub(super) const STRIP_BLOCKS: usize = 4;

/// Rows of `S` per strip, the unit in which the layer asks a [`ScoreKernel`] for scores:
/// `4 x `[`super::TILE_ROWS`]. Sixteen rows let a kernel reuse each column panel it loads for
/// four row blocks (the AVX-512 kernel measured 70 GFLOP/s on 16-row strips against 62 on
/// 8-row ones, `kernels/examples/strip_loop.rs`); the strip is 192 kB at `N_c` = 3000.
pub const STRIP_ROWS: usize = STRIP_BLOCKS * MR;

/// Computes strips of the score matrix `S = m_r m_c^T` from the packed projections.
///
/// Layouts (the ones [`MatchingLayer`](super::MatchingLayer) packs): `rows` holds whole row
/// blocks of [`TILE_ROWS`](super::TILE_ROWS) rows, each `k`-major (`rows[b * TILE_ROWS * dim +
/// k * TILE_ROWS + r]` is `m_r` of row `b * TILE_ROWS + r`, component `k`); `cols` holds whole
/// column panels of [`TILE_COLS`](super::TILE_COLS) columns, each `k`-major likewise. The kernel
/// writes `out[r * n + j] = sum_k rows[.., k, r] cols[.., k, j]` for every row `r` of `rows` and
/// every column `j` of `cols`, with `n` the number of columns (`cols.len() / dim`).
///
/// Contract: each `S_ij` is accumulated over `k = 0 .. dim` in order, starting from zero, each
/// step a multiply then an add (rounded twice) or a fused multiply-add (rounded once); nothing
/// else (no reassociation), so scores differ between kernels by that rounding only. A kernel
/// must not panic: given lengths that do not fit this layout, it writes what fits and leaves the
/// rest of `out`.
pub trait ScoreKernel {
    /// Writes the strip of `S` (layout above).
    fn scores(&self, rows: &[f32], cols: &[f32], dim: usize, out: &mut [f32]);

    /// A short name for reports (`"portable"`, `"avx512"`).
    fn name(&self) -> &'static str;

    /// Runs the layer's passes over `S` ([`Assignment::run`]), which call [`Self::scores`].
    /// The default runs them as the core was compiled; a host kernel overrides it to call
    /// `job.run()` from a function compiled for its CPU's vector units, which recompiles the
    /// passes (exponentials, sums, argmaxes) for them too.
    fn assign(&self, job: Assignment<'_>) -> Result<usize, MatchError> {
        job.run()
    }
}

/// The kernel in safe, portable Rust: one [`TILE_ROWS`](super::TILE_ROWS) x
/// [`TILE_COLS`](super::TILE_COLS) register tile at a time, separate multiplies and adds
/// (Rust never fuses them), vectorised by LLVM for the target's features. Its scores are
/// bit-identical across targets and to a plain sequential dot product.
#[derive(Debug, Clone, Copy, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PortableKernel;

impl ScoreKernel for PortableKernel {
    fn scores(&self, rows: &[f32], cols: &[f32], dim: usize, out: &mut [f32]) {
        if dim == 0 {
            return;
        }
        let n = cols.len() / dim;
        if n == 0 {
            return;
        }
        for (a, strip) in rows.chunks_exact(MR * dim).zip(out.chunks_mut(MR * n)) {
            for (jp, b) in cols.chunks_exact(NR * dim).enumerate() {
                let acc = kernel(a, b);
                for (r, acc_r) in acc.iter().enumerate() {
                    let at = r * n + jp * NR;
                    if let Some(dst) = strip.get_mut(at..at + NR) {
                        dst.copy_from_slice(acc_r);
                    }
                }
            }
        }
    }

    fn name(&self) -> &'static str {
        "portable"
    }
}

/// The per-row and per-column statistics of both passes, carved from the `f32` scratch.
pub(super) struct Stats<'s> {
    pub(super) lse_r: &'s mut [f32],
    pub(super) ls_r: &'s mut [f32],
    pub(super) cmax: &'s mut [f32],
    pub(super) csum: &'s mut [f32],
    pub(super) ccomp: &'s mut [f32],
    pub(super) ls_c: &'s mut [f32],
    pub(super) g_c: &'s mut [f32],
    pub(super) cbest: &'s mut [f32],
    /// One strip of `S`: [`STRIP_ROWS`] x `N_c'`.
    pub(super) strip: &'s mut [f32],
    /// The rows of pass 2, packed as [`STRIP_BLOCKS`] row blocks.
    pub(super) gather: &'s mut [f32],
    /// One row block's column sums (direct pass 1).
    pub(super) colbuf: &'s mut [f32],
}

/// `f32` values [`Stats::split`] takes: `2 N_r' + (7 + STRIP_ROWS) N_c' + STRIP_ROWS C`.
pub(super) const fn stats_len(nrp: usize, ncp: usize, dim: usize) -> usize {
    2 * nrp + (7 + STRIP_ROWS) * ncp + STRIP_ROWS * dim
}

impl<'s> Stats<'s> {
    /// [`stats_len`] values from the front of `rest` (the caller checked the length).
    pub(super) fn split(rest: &'s mut [f32], nrp: usize, ncp: usize, dim: usize) -> Self {
        let (lse_r, rest) = rest.split_at_mut(nrp);
        let (ls_r, rest) = rest.split_at_mut(nrp);
        let (cmax, rest) = rest.split_at_mut(ncp);
        let (csum, rest) = rest.split_at_mut(ncp);
        let (ccomp, rest) = rest.split_at_mut(ncp);
        let (ls_c, rest) = rest.split_at_mut(ncp);
        let (g_c, rest) = rest.split_at_mut(ncp);
        let (cbest, rest) = rest.split_at_mut(ncp);
        let (strip, rest) = rest.split_at_mut(STRIP_ROWS * ncp);
        let (gather, rest) = rest.split_at_mut(STRIP_ROWS * dim);
        let (colbuf, _) = rest.split_at_mut(ncp);
        Self {
            lse_r,
            ls_r,
            cmax,
            csum,
            ccomp,
            ls_c,
            g_c,
            cbest,
            strip,
            gather,
            colbuf,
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

/// The exponential the passes use: `e^x` for `x` in `[-87, 88]` (clamped outside), normal
/// results, relative error below `4e-7`. [`PortableExp`] is [`exp_approx`]; a host kernel whose
/// CPU fuses multiply-adds may supply the same polynomial evaluated with them
/// ([`Assignment::run_with`]), which changes results by rounding only.
pub trait ExpApprox {
    /// `e^x`.
    fn exp(x: f32) -> f32;
}

/// [`exp_approx`], separate multiplies and adds (bit-identical on every target).
#[derive(Debug, Clone, Copy, Default)]
pub struct PortableExp;

impl ExpApprox for PortableExp {
    #[inline(always)]
    fn exp(x: f32) -> f32 {
        exp_approx(x)
    }
}

/// The packed projections and the strip loops over them.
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

/// `e = e^v * w` per lane, added to the row's lane sums and to the column sums.
#[inline(always)]
fn exp_accumulate<E: ExpApprox>(
    v: &[f32; NR],
    w: &[f32; NR],
    rsum: &mut [f32; NR],
    col: &mut [f32; NR],
) {
    for l in 0..NR {
        let e = E::exp(v[l]) * w[l];
        rsum[l] += e;
        col[l] += e;
    }
}

/// `max + log sum e^(v - max)` of one strip row's valid scores: the exact maximum, then one
/// exponential per entry (lane sums, then across lanes).
#[inline(always)]
fn row_lse<E: ExpApprox>(v: &[f32]) -> f32 {
    let mut mx = [NEG_BIG; NR];
    let chunks = v.chunks_exact(NR);
    let tail = chunks.remainder();
    for c in chunks.clone() {
        for l in 0..NR {
            mx[l] = if c[l] > mx[l] { c[l] } else { mx[l] };
        }
    }
    let mut m = NEG_BIG;
    for &x in mx.iter().chain(tail) {
        m = if x > m { x } else { m };
    }
    let mut z = [0.0f32; NR];
    for c in chunks {
        for l in 0..NR {
            z[l] += E::exp(c[l] - m);
        }
    }
    let mut total: f32 = z.iter().sum();
    for &x in tail {
        total += E::exp(x - m);
    }
    m + libm::logf(total)
}

/// One `NR`-lane panel of a strip row (zeros past the end, which only padding lanes read).
#[inline(always)]
fn panel(row: &[f32], jp: usize) -> [f32; NR] {
    let mut v = [0.0f32; NR];
    if let Some(src) = row.get(jp * NR..jp * NR + NR) {
        v.copy_from_slice(src);
    }
    v
}

const NEG_BIG: f32 = -1.0e30;

/// Whether a direct `lse` (the log of a sum of clamped exponentials) is exact: inside
/// [`DIRECT_LSE_RANGE`](super::DIRECT_LSE_RANGE), which also refuses NaN.
#[inline(always)]
pub(super) fn in_direct_range(v: f32) -> bool {
    let (lo, hi) = super::DIRECT_LSE_RANGE;
    v >= lo && v <= hi
}

/// Marks a row that some column chose, for pass 2 (never a valid column index: `N_c` is below
/// `u32::MAX - TILE_COLS`).
const CANDIDATE: u32 = u32::MAX - 1;

/// The column side of pass 1, updated block by block.
pub(super) struct Columns<'a> {
    /// Direct: unused during the pass (the caller writes `log csum` here after it). Online:
    /// running maxima.
    pub(super) cmax: &'a mut [f32],
    /// Direct: Kahan sums of `e^S`. Online: running sums of `e^(S - m)`.
    pub(super) csum: &'a mut [f32],
    /// Direct: Kahan compensations.
    pub(super) ccomp: &'a mut [f32],
    /// Best `S_ij + h_i` per column so far.
    pub(super) cbest: &'a mut [f32],
    /// Its row.
    pub(super) col_best: &'a mut [u32],
    /// Direct: one block's column sums.
    pub(super) colbuf: &'a mut [f32],
}

impl Grid<'_> {
    /// Pass 1: per row `lse_r`; per column the sums of `e^S` (direct: Kahan sums in `csum`;
    /// online: maximum in `cmax` and sum of `e^(S - m)` in `csum`); and, once a row block's
    /// `lse_r` is known, the column argmax of `S_ij + h_i` with `h_i = (ls_r,i - lse_r,i) / 2`
    /// into `col_best` (values in `cbest`; lowest row wins ties).
    ///
    /// Direct is exact while every row's and column's `lse` lies in
    /// [`DIRECT_LSE_RANGE`](super::DIRECT_LSE_RANGE); it returns `false` at the first row block
    /// with an `lse_r` outside it (the caller then runs the online pass; the columns are the
    /// caller's to check). Online always returns `true`.
    #[inline(always)]
    pub(super) fn pass1<E: ExpApprox>(
        &self,
        kern: &dyn ScoreKernel,
        direct: bool,
        lse_r: &mut [f32],
        ls_r: &[f32],
        strip: &mut [f32],
        cols: &mut Columns<'_>,
    ) -> bool {
        if direct {
            cols.csum.fill(0.0);
            cols.ccomp.fill(0.0);
        } else {
            cols.cmax.fill(NEG_BIG);
            cols.csum.fill(0.0);
        }
        cols.cbest.fill(f32::NEG_INFINITY);
        cols.col_best.fill(u32::MAX);
        let c = self.dim;
        let ncp = self.mc.len() / c;
        for (ig, (a, lse)) in self
            .mr
            .chunks(STRIP_ROWS * c)
            .zip(lse_r.chunks_mut(STRIP_ROWS))
            .enumerate()
        {
            let strip = &mut strip[..(a.len() / c) * ncp];
            kern.scores(a, self.mc, c, strip);
            for (b, (rows_s, lse)) in strip
                .chunks_exact(MR * ncp)
                .zip(lse.chunks_exact_mut(MR))
                .enumerate()
            {
                let i0 = ig * STRIP_ROWS + b * MR;
                if i0 >= self.n_r {
                    break;
                }
                let rows = (self.n_r - i0).min(MR);
                if direct {
                    self.block_direct::<E>(rows_s, rows, lse, cols);
                    if !lse[..rows].iter().all(|&v| in_direct_range(v)) {
                        return false;
                    }
                } else {
                    self.block_online::<E>(rows_s, rows, lse, cols);
                }
                let mut h = [f32::NEG_INFINITY; MR];
                for r in 0..rows {
                    h[r] = 0.5 * (ls_r[i0 + r] - lse[r]);
                }
                self.block_column_argmax(rows_s, i0, rows, &h, cols);
            }
        }
        true
    }

    /// Direct sums for one row block (`rows` valid rows of the strip `s`, `MR x N_c'`), one row
    /// at a time so that each loop streams one strip row: the row's lane sums of `e^S`, then the
    /// block's column sums `col_j = ((e_0j + e_1j) + e_2j) + e_3j` in `colbuf`, added to the
    /// Kahan sums once per block.
    #[inline(always)]
    fn block_direct<E: ExpApprox>(
        &self,
        s: &[f32],
        rows: usize,
        lse: &mut [f32],
        cols: &mut Columns<'_>,
    ) {
        let ncp = s.len() / MR;
        let n_c = self.n_c;
        let full = n_c / NR * NR;
        cols.colbuf.fill(0.0);
        for (r, (row, out)) in s.chunks_exact(ncp).zip(lse.iter_mut()).enumerate() {
            if r >= rows {
                break;
            }
            let mut rsum = [0.0f32; NR];
            let (body, tail) = row.split_at(full);
            let (cb_body, cb_tail) = cols.colbuf.split_at_mut(full);
            for (v, cb) in body.chunks_exact(NR).zip(cb_body.chunks_exact_mut(NR)) {
                let (Ok(v), Ok(cb)) = (<&[f32; NR]>::try_from(v), <&mut [f32; NR]>::try_from(cb))
                else {
                    break;
                };
                exp_accumulate::<E>(v, &[1.0; NR], &mut rsum, cb);
            }
            // The last, partial panel: padding lanes weigh zero (adding exact zeros).
            if let (Ok(v), Ok(cb)) = (
                <&[f32; NR]>::try_from(&tail[..tail.len().min(NR)]),
                <&mut [f32; NR]>::try_from(&mut cb_tail[..tail.len().min(NR)]),
            ) {
                exp_accumulate::<E>(v, &lane_mask(full, n_c), &mut rsum, cb);
            }
            let total: f32 = rsum.iter().sum();
            *out = libm::logf(total);
        }
        for ((cs, cc), col) in cols
            .csum
            .iter_mut()
            .zip(cols.ccomp.iter_mut())
            .zip(cols.colbuf.iter())
        {
            let y = col - *cc;
            let t = *cs + y;
            *cc = (t - *cs) - y;
            *cs = t;
        }
    }

    /// Online sums for one row block (any finite scores). Each row's strip is whole, so its
    /// `lse` takes two sweeps, the exact maximum `m` then `z = sum_j e^(S - m)`
    /// (one exponential per entry); the columns keep a running maximum and sum over the row
    /// blocks, `z <- z e^(m - m') + sum_r e^(S_rj - m')` (one exponential per entry and one per
    /// column per block).
    #[inline(always)]
    fn block_online<E: ExpApprox>(
        &self,
        s: &[f32],
        rows: usize,
        lse: &mut [f32],
        cols: &mut Columns<'_>,
    ) {
        let ncp = s.len() / MR;
        let n_c = self.n_c;
        for (row, out) in s.chunks_exact(ncp).zip(lse.iter_mut()).take(rows) {
            *out = row_lse::<E>(&row[..n_c]);
        }
        for (jp, (cm, cs)) in cols
            .cmax
            .chunks_exact_mut(NR)
            .zip(cols.csum.chunks_exact_mut(NR))
            .enumerate()
        {
            let mask = lane_mask(jp * NR, n_c);
            let mut acc = [[NEG_BIG; NR]; MR];
            for (r, a) in acc.iter_mut().enumerate().take(rows) {
                let v = panel(&s[r * ncp..], jp);
                for l in 0..NR {
                    a[l] = if mask[l] == 0.0 { NEG_BIG } else { v[l] };
                }
            }
            let mut m = [0.0f32; NR];
            for l in 0..NR {
                let mut bm = cm[l];
                for a in acc.iter().take(rows) {
                    bm = if a[l] > bm { a[l] } else { bm };
                }
                m[l] = bm;
            }
            let mut add = [0.0f32; NR];
            for a in acc.iter().take(rows) {
                for l in 0..NR {
                    add[l] += E::exp(a[l] - m[l]);
                }
            }
            for l in 0..NR {
                cs[l] = cs[l] * E::exp(cm[l] - m[l]) + add[l];
                cm[l] = m[l];
            }
        }
    }

    /// The column argmax of `S_ij + h_i` over the `rows` valid rows of a row block (rows
    /// `i0 ..`, in order, so the lowest row wins ties), one streamed strip row at a time.
    #[inline(always)]
    fn block_column_argmax(
        &self,
        s: &[f32],
        i0: usize,
        rows: usize,
        h: &[f32; MR],
        cols: &mut Columns<'_>,
    ) {
        let ncp = s.len() / MR;
        let cv = &mut cols.cbest[..ncp];
        let ci = &mut cols.col_best[..ncp];
        for (r, row) in s.chunks_exact(ncp).enumerate().take(rows) {
            let (hr, i) = (h[r], (i0 + r) as u32);
            // Unconditional stores of selects over one flat loop: what LLVM's loop vectoriser
            // turns into vector compares and blends.
            for ((v, cv), ci) in row.iter().zip(cv.iter_mut()).zip(ci.iter_mut()) {
                let vc = v + hr;
                let better = vc > *cv;
                *cv = if better { vc } else { *cv };
                *ci = if better { i } else { *ci };
            }
        }
    }

    /// Pass 2: for every row that is some column's best (the only rows that can be in a mutual
    /// match), the column maximising `S_ij + g_j` into `row_best` (lowest column wins ties);
    /// every other row gets `u32::MAX`. Rows are gathered [`STRIP_ROWS`] at a time into
    /// `gather` and scored by `kern`.
    #[allow(clippy::too_many_arguments)] // the kernel, the statistics and two buffers
    #[inline(always)]
    pub(super) fn pass2(
        &self,
        kern: &dyn ScoreKernel,
        g_c: &[f32],
        col_best: &[u32],
        row_best: &mut [u32],
        strip: &mut [f32],
        gather: &mut [f32],
    ) {
        row_best.fill(u32::MAX);
        for &i in &col_best[..self.n_c] {
            if let Some(slot) = row_best.get_mut(i as usize) {
                *slot = CANDIDATE;
            }
        }
        let mut rows = [0usize; STRIP_ROWS];
        let mut n = 0;
        for i in 0..self.n_r {
            if row_best[i] != CANDIDATE {
                continue;
            }
            rows[n] = i;
            n += 1;
            if n == STRIP_ROWS {
                self.row_argmax(kern, &rows[..n], g_c, row_best, strip, gather);
                n = 0;
            }
        }
        if n > 0 {
            self.row_argmax(kern, &rows[..n], g_c, row_best, strip, gather);
        }
    }

    /// Packs `rows` (at most [`STRIP_ROWS`]) into `gather`, scores them, and writes each one's
    /// argmax of `S_ij + g_j`.
    #[inline(always)]
    fn row_argmax(
        &self,
        kern: &dyn ScoreKernel,
        rows: &[usize],
        g_c: &[f32],
        row_best: &mut [u32],
        strip: &mut [f32],
        gather: &mut [f32],
    ) {
        let c = self.dim;
        let blocks = rows.len().div_ceil(MR);
        let gather = &mut gather[..blocks * MR * c];
        gather.fill(0.0);
        for (slot, &i) in rows.iter().enumerate() {
            let src = &self.mr[(i / MR) * MR * c..];
            let dst = &mut gather[(slot / MR) * MR * c..];
            for k in 0..c {
                dst[k * MR + slot % MR] = src[k * MR + i % MR];
            }
        }
        let ncp = self.mc.len() / c;
        let strip = &mut strip[..blocks * MR * ncp];
        kern.scores(gather, self.mc, c, strip);
        for (slot, &i) in rows.iter().enumerate() {
            let row = &strip[slot * ncp..(slot + 1) * ncp];
            let mut rv = [f32::NEG_INFINITY; NR];
            let mut ri = [u32::MAX; NR];
            for (jp, g) in g_c.chunks_exact(NR).enumerate() {
                let v = panel(row, jp);
                let j0 = (jp * NR) as u32;
                for l in 0..NR {
                    let vr = v[l] + g[l];
                    if vr > rv[l] {
                        rv[l] = vr;
                        ri[l] = j0 + l as u32;
                    }
                }
            }
            let mut bv = f32::NEG_INFINITY;
            let mut bi = u32::MAX;
            for (&v, &j) in rv.iter().zip(ri.iter()) {
                if v > bv || (v == bv && j < bi) {
                    bv = v;
                    bi = j;
                }
            }
            row_best[i] = bi;
        }
    }

    /// `S_ij` recomputed with the portable kernel's order of operations (sequential over `k`).
    #[inline(always)]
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
