//! Guided matching in corridors (geometry first, the issue "Geometry first").
//!
//! Once a prior pose `T0` predicts where each LiDAR edge pixel lands in the camera crop, its
//! partner can only be near that pixel. The layer then scores each reflectance descriptor
//! against the camera edge pixels inside a disc of radius `r` around its predicted pixel (its
//! *corridor*), not against all `N_c`: the same learned scores as the dense layer (Eq. 6),
//!
//! ```text
//! m_k   = (W_k d_k + b_k) / C^(1/4)                      (row-major here, not packed)
//! S_ij  = m_r,i . m_c,j                                  j in corridor(i)
//!       = q_i . d_c,j + s_i,   q_i = (A d_r,i + W_c^T b_r) / C^(1/2),   A = W_c^T W_r,
//!                              s_i = (W_r^T b_c . d_r,i + b_r . b_c) / C^(1/2)
//! lse_r,i = log sum_{j in corridor(i)} exp(S_ij)         lse_c,j = log sum_{i: j in corridor(i)} exp(S_ij)
//! log P_ij = 2 S_ij - lse_r,i - lse_c,j + logsigmoid(z_r,i) + logsigmoid(z_c,j)
//! match (i, j)  iff  j = argmax over corridor(i) of log P_i.  and  i = argmax over the rows
//!               whose corridor holds j of log P_.j, and exp(log P_ij) > threshold
//! ```
//!
//! which is the dense layer's dual softmax and mutual check restricted to the pairs the prior
//! allows (every other `S_ij` taken as `-inf`). The two projections are folded into one
//! (`A`, made once per frame from the weights, `C^3` multiply-adds): each row that has a
//! candidate becomes `q_i` and `s_i`, and the camera descriptors are read raw, so no column
//! is ever projected. Work: `C^3 + C^2 N_r` for the fold, plus `C` per candidate pair, at most
//! [`MAX_CANDIDATES`] a row: `N_r x 64 x C` in the worst case (12 M multiply-adds at 3000 x
//! 64), against `2 N_r N_c C` (1152 M) for the dense layer.
//!
//! The camera edge pixels must be sorted by row, then column ([`SortedEdges`]); a table of
//! column bands ([`RowIndex`], in the `N_c + 1` indices of the `u32` scratch when it fits, else
//! a binary search over all of them) finds each corridor row: no memory beyond the statistics
//! ([`corridor_f32_len`], [`corridor_u32_len`]).

use super::error::{MatchError, Side};
use super::projection::matchability;
use super::{check_finite, dot8, exp_approx, Match, MatchingLayer};
use crate::frontend::EdgePixel;

/// Most candidates scored per reflectance edge pixel: the corridor's rows are visited from its
/// centre outwards and the scan stops at this many (the nearest rows win). At the default
/// radius (12 crop pixels, about 450 pixels of area) the KITTI validation frames put 19.3
/// candidates in a corridor on average (`eepnet eval --data ../shared/data/kitti_raw
/// --perturbations 10 --seed 0 --features model --window model --json F`: `corridors`), and
/// no row reaches 64. A run's pairs are bounded by [`Corridors::max_pairs`] too, which is what
/// the firmware budget rests on.
pub const MAX_CANDIDATES: usize = 64;

/// Largest descriptor width the row-major projection supports (one stack row).
pub const MAX_DIM: usize = 256;

/// `f32` of statistics [`MatchingLayer::match_in_corridors`] needs for descriptors of `C`
/// values: `4 N_r + 4 N_c + C^2 + 2 C + 1` (of them `N_r + N_c` matchabilities, the rows'
/// `s_i` and the fold, `C^2 + 2 C + 1`, kept across [`Descriptors::Reused`] calls).
pub const fn corridor_f32_len(n_r: usize, n_c: usize, c: usize) -> usize {
    4 * n_r + 4 * n_c + fold_len(c)
}

/// `f32` of the fold of the two projections: `A` (`C x C`), `W_c^T b_r`, `W_r^T b_c` (both
/// already scaled by `C^(-1/2)`) and `b_r . b_c / C^(1/2)`.
const fn fold_len(c: usize) -> usize {
    c * c + 2 * c + 1
}

/// `u32` of statistics [`MatchingLayer::match_in_corridors`] needs: `2 N_r + 2 N_c + 1` (of
/// them `N_r` marks of the rows folded, kept across [`Descriptors::Reused`] calls, and
/// `N_c + 1` for the index of the camera edge pixels' rows, [`RowIndex`]).
pub const fn corridor_u32_len(n_r: usize, n_c: usize) -> usize {
    2 * n_r + 2 * n_c + 1
}

/// `u32` of the per-row and per-column statistics before the row index.
const fn stats_u32_len(n_r: usize, n_c: usize) -> usize {
    2 * n_r + n_c
}

/// What the descriptor buffers hold when [`MatchingLayer::match_in_corridors`] is called.
///
/// Nothing checks [`Descriptors::Reused`]: the caller promises the same `n_r`, the same camera
/// edge pixels in the same order, the same layer (weights) and the same buffers and scratch as
/// the previous call, and that the previous call succeeded. Broken, the matches are silently
/// wrong (never a panic).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Descriptors {
    /// Freshly sampled descriptors `d_k`: every row and column is raw.
    Raw,
    /// What the previous call left in the same descriptor buffers and scratch, for the same
    /// edge pixels: the rows it folded hold `q_i` (marked in the `u32` scratch, their `s_i` in
    /// the `f32` scratch), and the matchabilities and the fold are in the `f32` scratch.
    /// Another corridor run on the same descriptors (an azimuth hypothesis, a later round) then
    /// folds each row at most once per frame, not once per run.
    Reused,
}

/// Camera edge pixels sorted by row `v`, then column `u` (the order the corridor search needs);
/// only [`SortedEdges::sort`] and [`SortedEdges::new`] make one.
#[derive(Debug, Clone, Copy)]
pub struct SortedEdges<'a>(&'a [EdgePixel]);

impl<'a> SortedEdges<'a> {
    /// Sorts `edges` in place by `(v, u)` and borrows them. The caller's descriptors must be
    /// sampled after this, in this order.
    pub fn sort(edges: &'a mut [EdgePixel]) -> Self {
        edges.sort_unstable_by_key(|e| (e.v, e.u));
        Self(edges)
    }

    /// `edges` when they are already sorted by `(v, u)`, else `None`.
    pub fn new(edges: &'a [EdgePixel]) -> Option<Self> {
        edges
            .windows(2)
            .all(|w| (w[0].v, w[0].u) <= (w[1].v, w[1].u))
            .then_some(Self(edges))
    }

    /// The edge pixels.
    pub fn pixels(&self) -> &'a [EdgePixel] {
        self.0
    }

    /// Index range of the pixels on row `v` with `u` in `u0..=u1`.
    fn row_span(&self, v: u16, u0: u16, u1: u16) -> core::ops::Range<usize> {
        let lo = self.0.partition_point(|e| (e.v, e.u) < (v, u0));
        let hi = self.0.partition_point(|e| (e.v, e.u) <= (v, u1));
        lo..hi.max(lo)
    }
}

/// The sorted camera edge pixels with, where it fits the caller's scratch, a table of cells:
/// for each row `v` and each band of `2^shift` columns, the first index of the row's pixels at
/// or right of the band's first column (the last entry of a row: its end). A corridor row is
/// then found by a table lookup and a search among the pixels of one band, not by a binary search
/// among the row's pixels (about 60 of the 100 instructions a corridor row took in the
/// firmware's `worst-prior`). The same spans as searching all `N_c` pixels, whatever fits.
#[derive(Debug, Clone, Copy)]
pub struct RowIndex<'a> {
    edges: SortedEdges<'a>,
    cells: Option<Cells<'a>>,
}

/// [`RowIndex`]'s table: `first[v * per_row + b]`, rows `0..rows`.
#[derive(Debug, Clone, Copy)]
struct Cells<'a> {
    first: &'a [u32],
    shift: u32,
    per_row: usize,
    rows: usize,
}

impl<'a> RowIndex<'a> {
    /// Indexes `edges` in `scratch` with the narrowest bands whose table fits (`rows x
    /// (max u / 2^shift + 2)` entries), else searches them whole.
    pub fn new(edges: SortedEdges<'a>, scratch: &'a mut [u32]) -> Self {
        let px = edges.pixels();
        let rows = px.last().map_or(0, |e| usize::from(e.v) + 1);
        let max_u = px.iter().map(|e| e.u).max().unwrap_or(0);
        let fits = (0..16u32).find_map(|shift| {
            let per_row = usize::from(max_u >> shift) + 2;
            scratch
                .len()
                .checked_div(per_row)
                .filter(|&r| r >= rows)
                .map(|_| (shift, per_row))
        });
        let cells = fits.map(|(shift, per_row)| {
            let first = &mut scratch[..rows * per_row];
            let mut j = 0;
            for (k, f) in first.iter_mut().enumerate() {
                let (v, b) = (k / per_row, k % per_row);
                let starts_at = |e: &EdgePixel| {
                    let before = usize::from(e.v) < v;
                    let row = usize::from(e.v) == v;
                    before || (row && (b + 1 == per_row || usize::from(e.u) >> shift < b))
                };
                while j < px.len() && starts_at(&px[j]) {
                    j += 1;
                }
                *f = j as u32;
            }
            Cells {
                first: &*first,
                shift,
                per_row,
                rows,
            }
        });
        Self { edges, cells }
    }

    /// Index range of the pixels on row `v` with `u` in `u0..=u1`.
    fn span(&self, v: u16, u0: u16, u1: u16) -> core::ops::Range<usize> {
        let Some(t) = self.cells else {
            return self.edges.row_span(v, u0, u1);
        };
        let v = usize::from(v);
        if v >= t.rows {
            return 0..0;
        }
        let row = &t.first[v * t.per_row..(v + 1) * t.per_row];
        let b = (usize::from(u0) >> t.shift).min(t.per_row - 1);
        let end = row[t.per_row - 1] as usize;
        let (band, band_end) = (row[b] as usize, row[(b + 1).min(t.per_row - 1)] as usize);
        let px = self.edges.pixels();
        // A band holds a pixel or two on a full crop, but a whole row when the scratch is short:
        // searched, so that no band costs more than its logarithm.
        let lo = band + px[band..band_end].partition_point(|e| e.u < u0);
        // The span itself holds at most one pixel a column of the corridor's line: walked.
        let mut hi = lo;
        while hi < end && px[hi].u <= u1 {
            hi += 1;
        }
        lo..hi
    }
}

/// What a corridor run did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CorridorStats {
    /// Reflectance edge pixels with a predicted pixel and at least one candidate.
    pub rows: usize,
    /// Candidate pairs scored.
    pub candidates: usize,
    /// Rows whose scan stopped at their cap ([`Corridors::max_pairs`], [`MAX_CANDIDATES`]).
    pub capped: usize,
    /// Mutual matches above the threshold (written to the output).
    pub matches: usize,
}

/// The corridor geometry: the predicted pixel of each reflectance edge pixel (crop pixels, or
/// `None` when its point is behind the camera or has none) and the radius.
pub struct Corridors<'p> {
    /// Radius of each corridor, crop pixels (> 0).
    pub radius_px: f32,
    /// Weight `lambda` of the distance to the predicted pixel: each candidate's score is
    /// `S_ij - lambda (d_ij / radius)^2` (0: the descriptors alone; large: the nearest edge
    /// pixel wins, chamfer matching). The log of a Gaussian prior on where the partner is.
    pub distance_weight: f32,
    /// Pair budget of one run, over all rows (at least 1): each matched row ([`Corridors::plan`])
    /// may take `max_pairs / matched rows` of them (at most [`MAX_CANDIDATES`], at least 1), the
    /// nearest rows of its corridor first. A run then scores at most `max(max_pairs, rows)`
    /// pairs (`C` multiply-adds each) whatever the frame.
    pub max_pairs: usize,
    /// Most rows one run matches (at least 1): when more can have candidates, every `k`-th
    /// of them, `k` the least that leaves at most this many ([`Corridors::plan`]).
    pub max_rows: usize,
    /// Predicted crop pixel `[u, v]` of reflectance edge pixel `i`.
    pub predict: &'p dyn Fn(usize) -> Option<[f32; 2]>,
}

impl Corridors<'_> {
    /// How a run over `n_r` rows shares its budgets: the rows that can have a candidate
    /// (predicted within the radius of the camera edge pixels' bounding box) are counted;
    /// when there are more than [`Corridors::max_rows`], every `stride`-th of them is matched;
    /// the matched rows share [`Corridors::max_pairs`] (at most [`MAX_CANDIDATES`] a row, at
    /// least 1).
    pub fn plan(&self, n_r: usize, edges: SortedEdges<'_>) -> RowPlan {
        let Some(reach) = Reach::of(edges, self.radius_px) else {
            return RowPlan {
                per_row: 1,
                stride: 1,
                reach: None,
            };
        };
        let rows = (0..n_r)
            .filter_map(|i| (self.predict)(i))
            .filter(|&p| reach.contains(p))
            .count();
        let max_rows = self.max_rows.max(1);
        let stride = rows.div_ceil(max_rows).max(1);
        let matched = rows.div_ceil(stride);
        RowPlan {
            per_row: (self.max_pairs / matched.max(1)).clamp(1, MAX_CANDIDATES),
            stride,
            reach: Some(reach),
        }
    }

    /// Candidates each matched row may take ([`Corridors::plan`]).
    pub fn row_cap(&self, n_r: usize, edges: SortedEdges<'_>) -> usize {
        self.plan(n_r, edges).per_row
    }
}

/// The crop region a predicted pixel must lie in for its corridor to hold a camera edge pixel:
/// their bounding box grown by the radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reach {
    u: (f32, f32),
    v: (f32, f32),
}

impl Reach {
    /// `None` without camera edge pixels.
    fn of(edges: SortedEdges<'_>, radius: f32) -> Option<Self> {
        let px = edges.pixels();
        let (first, last) = (px.first()?, px.last()?);
        let (u0, u1) = px
            .iter()
            .fold((u16::MAX, 0), |(a, b), e| (a.min(e.u), b.max(e.u)));
        Some(Self {
            u: (f32::from(u0) - radius, f32::from(u1) + radius),
            v: (f32::from(first.v) - radius, f32::from(last.v) + radius),
        })
    }

    /// Whether `p` lies inside (NaN does not).
    fn contains(&self, p: [f32; 2]) -> bool {
        (self.u.0..=self.u.1).contains(&p[0]) && (self.v.0..=self.v.1).contains(&p[1])
    }
}

/// How one guided run shares its budgets among its rows ([`Corridors::plan`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowPlan {
    /// Candidates each matched row may take.
    pub per_row: usize,
    /// Every `stride`-th row that can have a candidate is matched (1: every one).
    pub stride: usize,
    /// Where a row's prediction must lie to have a candidate (`None`: no camera edge pixels).
    pub reach: Option<Reach>,
}

/// Per-row and per-column statistics, split from the caller's scratch.
struct Stats<'s> {
    /// `logsigmoid(z_r,i)` on entry; then `logsigmoid(z_r,i) - lse_r,i` (NaN: no candidate).
    row_a: &'s mut [f32],
    /// Best `S_ij` per row.
    row_s: &'s mut [f32],
    /// Best column per row (`u32::MAX`: none).
    row_j: &'s mut [u32],
    /// `logsigmoid(z_c,j)` per column.
    ls_c: &'s mut [f32],
    /// `logsigmoid(z_r,i)` per row, kept across calls.
    ls_r: &'s mut [f32],
    /// `s_i` of each folded row, kept across calls.
    row_b: &'s mut [f32],
    /// The fold ([`fold_len`]), kept across calls.
    fold: &'s mut [f32],
    /// Whether row `i` holds its `q_i` (nonzero), kept across calls.
    done_r: &'s mut [u32],
    /// Running maximum of `S_ij` per column (for its `lse`).
    col_m: &'s mut [f32],
    /// Running `sum exp(S_ij - col_m)` per column.
    col_z: &'s mut [f32],
    /// Best `S_ij + a_i` per column (the part of `log P_ij` that varies with `i`).
    col_v: &'s mut [f32],
    /// Its row (`u32::MAX`: none).
    col_i: &'s mut [u32],
}

fn split_stats<'s>(
    f: &'s mut [f32],
    u: &'s mut [u32],
    (n_r, n_c, c): (usize, usize, usize),
) -> Stats<'s> {
    let (row_a, f) = f.split_at_mut(n_r);
    let (row_s, f) = f.split_at_mut(n_r);
    let (ls_c, f) = f.split_at_mut(n_c);
    let (col_m, f) = f.split_at_mut(n_c);
    let (col_z, f) = f.split_at_mut(n_c);
    let (col_v, f) = f.split_at_mut(n_c);
    let (ls_r, f) = f.split_at_mut(n_r);
    let (row_b, f) = f.split_at_mut(n_r);
    let (fold, _) = f.split_at_mut(fold_len(c));
    let (row_j, u) = u.split_at_mut(n_r);
    let (col_i, u) = u.split_at_mut(n_c);
    let (done_r, _) = u.split_at_mut(n_r);
    Stats {
        row_a,
        row_s,
        row_j,
        ls_c,
        ls_r,
        row_b,
        fold,
        done_r,
        col_m,
        col_z,
        col_v,
        col_i,
    }
}

impl MatchingLayer<'_> {
    /// Matches `n_r` reflectance descriptors (`d_r`, row-major `n_r x C`) against the camera
    /// descriptors of `edges` (`d_c`, `N_c x C` in `edges`' order) inside `corridors`, writes
    /// the mutual matches above the threshold into `out` in increasing `r`, and returns what it
    /// did. The rows that have candidates are overwritten with their folds `q_i` (row-major),
    /// once; the camera descriptors are only read. `descriptors` says whether the buffers are
    /// fresh or what the previous call on the same edge pixels left ([`Descriptors`]).
    ///
    /// `f32s` needs [`corridor_f32_len`]`(n_r, N_c, C)` values, `u32s`
    /// [`corridor_u32_len`]`(n_r, N_c)`, `out` `min(n_r, N_c)` entries; `C` at most
    /// [`MAX_DIM`], the radius positive and finite and the weight finite and `>= 0` (else
    /// [`MatchError::InvalidCorridor`]).
    #[allow(clippy::too_many_arguments)] // two sides, the corridors, the scratch, the output
    pub fn match_in_corridors(
        &self,
        d_r: &mut [f32],
        n_r: usize,
        edges: SortedEdges<'_>,
        d_c: &[f32],
        corridors: &Corridors<'_>,
        descriptors: Descriptors,
        f32s: &mut [f32],
        u32s: &mut [u32],
        out: &mut [Match],
    ) -> Result<CorridorStats, MatchError> {
        let c = self.dim;
        let n_c = edges.pixels().len();
        self.check_corridor_buffers((d_r.len(), n_r), (d_c.len(), n_c), f32s, u32s, out)?;
        let radius_ok = corridors.radius_px > 0.0 && corridors.radius_px.is_finite();
        let weight_ok = corridors.distance_weight >= 0.0 && corridors.distance_weight.is_finite();
        if c > MAX_DIM || !radius_ok || !weight_ok || corridors.max_pairs == 0 {
            return Err(MatchError::InvalidCorridor);
        }
        let (d_r, d_c) = (&mut d_r[..n_r * c], &d_c[..n_c * c]);
        let (u32s, index) = u32s.split_at_mut(stats_u32_len(n_r, n_c));
        let rows = RowIndex::new(edges, &mut index[..n_c + 1]);
        let mut st = split_stats(f32s, u32s, (n_r, n_c, c));
        if descriptors == Descriptors::Raw {
            let (r, cam) = (self.side(Side::Reflectance), self.side(Side::Camera));
            check_finite(d_r, c, Side::Reflectance)?;
            check_finite(d_c, c, Side::Camera)?;
            // Matchabilities from the raw descriptors; the rows are folded over them later.
            matchability(d_r, r.2, r.3, st.ls_r);
            matchability(d_c, cam.2, cam.3, st.ls_c);
            fold_weights((r.0, r.1), (cam.0, cam.1), st.fold);
            st.done_r.fill(0);
        }
        st.row_a.copy_from_slice(st.ls_r);
        let mut stats = CorridorStats::default();
        score_rows((d_r, d_c), rows, corridors, &mut st, &mut stats);
        stats.matches = mutual(self.threshold, &st, out);
        Ok(stats)
    }

    fn check_corridor_buffers(
        &self,
        (len_r, n_r): (usize, usize),
        (len_c, n_c): (usize, usize),
        f32s: &[f32],
        u32s: &[u32],
        out: &[Match],
    ) -> Result<(), MatchError> {
        let c = self.dim;
        for (side, n, len) in [(Side::Reflectance, n_r, len_r), (Side::Camera, n_c, len_c)] {
            if n >= u32::MAX as usize {
                return Err(MatchError::TooManyDescriptors { side });
            }
            let needed = n.saturating_mul(c);
            if len < needed {
                return Err(MatchError::PackedTooSmall {
                    side,
                    needed,
                    got: len,
                });
            }
        }
        let needed = corridor_f32_len(n_r, n_c, c);
        if f32s.len() < needed {
            return Err(MatchError::ScratchTooSmall {
                needed,
                got: f32s.len(),
            });
        }
        let needed = corridor_u32_len(n_r, n_c);
        if u32s.len() < needed {
            return Err(MatchError::IndexScratchTooSmall {
                needed,
                got: u32s.len(),
            });
        }
        let needed = n_r.min(n_c);
        if out.len() < needed {
            return Err(MatchError::OutputTooSmall {
                needed,
                got: out.len(),
            });
        }
        Ok(())
    }
}

/// The fold of the two projections into `fold` ([`fold_len`]; module doc): `A = W_c^T W_r`
/// column-major (`A^T` row-major, so that a row folds by one scaled column of `A` after
/// another), `u = W_c^T b_r / C^(1/2)`, `e = W_r^T b_c / C^(1/2)`, `b_r . b_c / C^(1/2)`, so
/// that `m_r . m_c = (A d_r / C^(1/2) + u) . d_c + e . d_r + b_r . b_c / C^(1/2)`.
fn fold_weights((w_r, b_r): (&[f32], &[f32]), (w_c, b_c): (&[f32], &[f32]), fold: &mut [f32]) {
    let c = b_r.len();
    let scale = 1.0 / libm::sqrtf(c as f32);
    let (a, rest) = fold.split_at_mut(c * c);
    let (u, rest) = rest.split_at_mut(c);
    let (e, beta) = rest.split_at_mut(c);
    a.fill(0.0);
    u.fill(0.0);
    e.fill(0.0);
    // A^T[q] += W_r[k][q] W_c[k]; u[p] += W_c[k][p] b_r[k]; e[q] += b_c[k] W_r[k][q].
    for k in 0..c {
        let (wr, wc) = (&w_r[k * c..(k + 1) * c], &w_c[k * c..(k + 1) * c]);
        for (q, &wr_kq) in wr.iter().enumerate() {
            for (x, &y) in a[q * c..(q + 1) * c].iter_mut().zip(wc) {
                *x += wr_kq * y;
            }
        }
        for (x, &y) in u.iter_mut().zip(wc) {
            *x += y * b_r[k];
        }
        for (x, &y) in e.iter_mut().zip(wr) {
            *x += b_c[k] * y;
        }
    }
    for v in a.iter_mut().chain(u.iter_mut()).chain(e.iter_mut()) {
        *v *= scale;
    }
    beta[0] = dot8(b_r, b_c) * scale;
}

/// `C` that a row's fold is compiled for with the length known (`Config::KITTI.descriptor_dim`):
/// the same sums in the same order, but `q` stays in registers (2.3 M fewer instructions in the
/// firmware's `worst`). Any other `C` takes the general loop. The candidates' dot products stay
/// general: at a known length LLVM lays [`dot8`]'s lanes out two to a vector (5 M more).
const FIXED_DIM: usize = 64;

/// Row `d` (`C` values) folded in place into `q = A d / C^(1/2) + u`; returns
/// `s = e . d + b_r . b_c / C^(1/2)`, so that `S = q . d_c + s` for every column.
fn fold_row(d: &mut [f32], fold: &[f32]) -> f32 {
    let c = d.len();
    let (a, rest) = fold.split_at(c * c);
    let (u, rest) = rest.split_at(c);
    let (e, beta) = rest.split_at(c);
    let s = dot8(e, d) + beta[0];
    if let (Ok(d), Ok(u)) = (
        <&mut [f32; FIXED_DIM]>::try_from(&mut *d),
        <&[f32; FIXED_DIM]>::try_from(u),
    ) {
        let mut q = *u;
        fold_columns(&mut q, d, a);
        *d = q;
    } else {
        let mut q = [0.0f32; MAX_DIM];
        let q = &mut q[..c];
        q.copy_from_slice(u);
        fold_columns(q, d, a);
        d.copy_from_slice(q);
    }
    s
}

/// `q += sum_k d_k A[:, k]`, column by column (`a` is `A^T` row-major): 8-wide multiply-adds
/// with no horizontal sums (one dot product per output costs `C/8` of them plus a reduction).
#[inline(always)]
fn fold_columns(q: &mut [f32], d: &[f32], a: &[f32]) {
    for (&dk, col) in d.iter().zip(a.chunks_exact(q.len())) {
        for (x, &y) in q.iter_mut().zip(col) {
            *x += dk * y;
        }
    }
}

/// `S_ij = q_i . d_c,j + s_i - lambda d^2` of each candidate `js` into `ss`, and the best
/// `(S, j)` (ties: the lower column). `q` is the row's fold; `at` its predicted pixel.
#[inline(always)]
fn score_candidates(
    (q, s_i): (&[f32], f32),
    (d_c, px): (&[f32], &[EdgePixel]),
    (at, lambda): ([f32; 2], f32),
    (js, ss): (&[u32], &mut [f32]),
) -> (f32, u32) {
    let c = q.len();
    let mut best = (f32::NEG_INFINITY, u32::MAX);
    for (s, &j) in ss.iter_mut().zip(js) {
        let dc = &d_c[j as usize * c..(j as usize + 1) * c];
        let e = px[j as usize];
        let (du, dv) = (f32::from(e.u) - at[0], f32::from(e.v) - at[1]);
        *s = dot8(q, dc) + s_i - lambda * (du * du + dv * dv);
        if *s > best.0 || (*s == best.0 && j < best.1) {
            best = (*s, j);
        }
    }
    best
}

/// Pass 1: each row's candidates, its `lse`, its best column; each column's running `lse` and
/// best row. Only the rows with a candidate are folded, each once (its mark in `done_r`); the
/// camera descriptors are read raw. Out of line: inlined into its caller, LLVM laid the
/// exponentials' loops out in scalars (7 M more instructions in the firmware's `worst`).
#[inline(never)]
fn score_rows(
    (q_r, d_c): (&mut [f32], &[f32]),
    rows: RowIndex<'_>,
    corridors: &Corridors<'_>,
    st: &mut Stats<'_>,
    stats: &mut CorridorStats,
) {
    let c = q_r.len() / st.row_a.len().max(1);
    st.col_m.fill(f32::NEG_INFINITY);
    st.col_z.fill(0.0);
    st.col_v.fill(f32::NEG_INFINITY);
    st.col_i.fill(u32::MAX);
    let mut cand_j = [0u32; MAX_CANDIDATES];
    let mut cand_s = [0.0f32; MAX_CANDIDATES];
    let lambda = corridors.distance_weight / (corridors.radius_px * corridors.radius_px);
    let edges = rows.edges;
    let px = edges.pixels();
    let plan = corridors.plan(st.row_a.len(), edges);
    let (cap, reach) = (plan.per_row, plan.reach);
    // Ordinal of the next row that can have a candidate (only every `stride`-th is matched).
    let mut ordinal = 0usize;
    for i in 0..st.row_a.len() {
        st.row_j[i] = u32::MAX;
        let ls_r = st.row_a[i];
        st.row_a[i] = f32::NAN;
        let Some(p) = (corridors.predict)(i) else {
            continue;
        };
        // Over the row budget: only every `stride`-th row in reach (with it, every row; the
        // scan finds none for a row out of reach anyway).
        if plan.stride > 1 {
            if !reach.is_some_and(|r| r.contains(p)) {
                continue;
            }
            let matched = ordinal.is_multiple_of(plan.stride);
            ordinal += 1;
            if !matched {
                continue;
            }
        }
        let (n, capped) = candidates(&rows, p, corridors.radius_px, &mut cand_j[..cap]);
        if n == 0 {
            continue;
        }
        let qi = &mut q_r[i * c..(i + 1) * c];
        if st.done_r[i] == 0 {
            st.row_b[i] = fold_row(qi, st.fold);
            st.done_r[i] = 1;
        }
        let best = score_candidates(
            (qi, st.row_b[i]),
            (d_c, px),
            (p, lambda),
            (&cand_j[..n], &mut cand_s[..n]),
        );
        let mut e = [0.0f32; MAX_CANDIDATES];
        let a = ls_r - log_sum_exp(&cand_s[..n], best.0, &mut e[..n]);
        st.row_a[i] = a;
        st.row_s[i] = best.0;
        st.row_j[i] = best.1;
        add_to_columns(st, (&cand_j[..n], &cand_s[..n]), &mut e[..n], (i as u32, a));
        stats.rows += 1;
        stats.candidates += n;
        stats.capped += usize::from(capped);
    }
}

/// Adds each candidate's `S_ij` (`js`, `ss`) to its column's running `lse` and offers row `i`
/// (with `S_ij + a_i`) as the column's best (ties: the lower row, as the dense layer). `e` is
/// scratch of `js.len()`.
///
/// A row's candidates are distinct columns, so every column's running maximum is read before
/// any is updated and the exponentials, `exp(-|S_ij - m_j|)`, are taken a block at a time
/// (vectorised); the running sums are then updated in the candidates' order. Exactly the
/// values of updating one column after the other: `m - s` and `-(s - m)` are the same float.
#[inline(always)]
fn add_to_columns(
    st: &mut Stats<'_>,
    (js, ss): (&[u32], &[f32]),
    e: &mut [f32],
    (i, a): (u32, f32),
) {
    for (m, &j) in e.iter_mut().zip(js) {
        *m = st
            .col_m
            .get(j as usize)
            .copied()
            .unwrap_or(f32::NEG_INFINITY);
    }
    for (x, &s) in e.iter_mut().zip(ss) {
        *x = exp_approx(f32::from_bits((s - *x).to_bits() | 0x8000_0000));
    }
    for ((&j, &s), &f) in js.iter().zip(ss).zip(e.iter()) {
        let j = j as usize;
        let m = st.col_m[j];
        if s > m {
            st.col_z[j] = st.col_z[j] * f + 1.0;
            st.col_m[j] = s;
        } else {
            st.col_z[j] += f;
        }
        let v = s + a;
        if v > st.col_v[j] || (v == st.col_v[j] && i < st.col_i[j]) {
            st.col_v[j] = v;
            st.col_i[j] = i;
        }
    }
}

/// Pass 2: the mutual check and `exp(log P_ij)` of each row's best column.
fn mutual(threshold: f32, st: &Stats<'_>, out: &mut [Match]) -> usize {
    let mut n = 0;
    for (i, &j) in st.row_j.iter().enumerate() {
        if j == u32::MAX || st.col_i[j as usize] != i as u32 {
            continue;
        }
        let jj = j as usize;
        let lse_c = st.col_m[jj] + libm::logf(st.col_z[jj]);
        let log_p = 2.0 * st.row_s[i] - lse_c + st.row_a[i] + st.ls_c[jj];
        let score = libm::expf(log_p);
        if score > threshold && n < out.len() {
            out[n] = Match {
                r: i as u32,
                c: j,
                score,
            };
            n += 1;
        }
    }
    n
}

/// `log sum exp(s)` with its maximum `m` known. The exponentials here and in the columns'
/// running sums are [`exp_approx`] (the dense layer's, within 2 ulp of `expf`, inline: 1.7 M
/// fewer instructions than `libm::expf` in the firmware's `worst-prior`; the poses of the
/// validation drive and of the training drive at K = 4 the same to 1e-6).
/// `e` is scratch of `s.len()`: the exponentials are taken a block at a time (vectorised) and
/// summed in order afterwards, the same sum as one after the other.
fn log_sum_exp(s: &[f32], m: f32, e: &mut [f32]) -> f32 {
    for (x, &v) in e.iter_mut().zip(s) {
        *x = exp_approx(v - m);
    }
    let z: f32 = e.iter().sum();
    m + libm::logf(z)
}

/// `ceil(x)` of a finite `x`, saturated to `i32` (libm's `ceilf` is a call in the `x86-64-v3`
/// build the firmware's counts come from; this is a conversion, a compare and an add).
#[inline(always)]
fn ceil_i32(x: f32) -> i32 {
    let t = x as i32;
    if (t as f32) < x {
        t.saturating_add(1)
    } else {
        t
    }
}

/// `floor(x)` of a finite `x`, saturated to `i32`.
#[inline(always)]
fn floor_i32(x: f32) -> i32 {
    let t = x as i32;
    if (t as f32) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// The camera edge pixels within `radius` of `p` (crop pixels), rows visited from `p`'s
/// outwards, at most `out.len()`; returns their number and whether the scan stopped early.
fn candidates(rows: &RowIndex<'_>, p: [f32; 2], radius: f32, out: &mut [u32]) -> (usize, bool) {
    let (pu, pv) = (p[0], p[1]);
    if !(pu.is_finite() && pv.is_finite() && radius.is_finite()) {
        return (0, false);
    }
    let r2 = radius * radius;
    let reach = libm::floorf(radius) as i32;
    let v0 = libm::roundf(pv) as i32;
    let mut n = 0;
    for k in 0..=2 * reach {
        // 0, -1, +1, -2, +2, ...
        let dv = if k % 2 == 0 { k / 2 } else { -(k + 1) / 2 };
        let v = v0 + dv;
        if !(0..=i32::from(u16::MAX)).contains(&v) {
            continue;
        }
        let dy = v as f32 - pv;
        let rem = r2 - dy * dy;
        if rem < 0.0 {
            continue;
        }
        let half = libm::sqrtf(rem);
        let (u0, u1) = (ceil_i32(pu - half), floor_i32(pu + half));
        if u1 < 0 || u0 > i32::from(u16::MAX) || u0 > u1 {
            continue;
        }
        let (u0, u1) = (u0.max(0) as u16, u1.min(i32::from(u16::MAX)) as u16);
        for j in rows.span(v as u16, u0, u1) {
            if n == out.len() {
                return (n, true);
            }
            out[n] = j as u32;
            n += 1;
        }
    }
    (n, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn px(u: u16, v: u16) -> EdgePixel {
        EdgePixel {
            u,
            v,
            response: 1.0,
        }
    }

    #[test]
    fn integer_ceil_and_floor_are_libms() {
        let xs = [
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            1.25,
            -1.75,
            2.999_999_8,
            -2.999_999_8,
            65535.5,
            -12.0,
            1e-30,
            -1e-30,
            16_777_215.0,
            3e9,
            -3e9,
            1e30,
            -1e30,
        ];
        let sat = |v: f32| v.clamp(i32::MIN as f32, i32::MAX as f32) as i32;
        for x in xs {
            assert_eq!(ceil_i32(x), sat(libm::ceilf(x)), "ceil {x}");
            assert_eq!(floor_i32(x), sat(libm::floorf(x)), "floor {x}");
        }
    }

    #[test]
    fn indexed_spans_are_the_whole_search_s_at_every_band_width() {
        let mut rng = crate::rng::SplitMix64::new(11);
        let mut e = [px(0, 0); 300];
        for p in &mut e {
            *p = px(rng.below(400) as u16, rng.below(50) as u16);
        }
        let sorted = SortedEdges::sort(&mut e);
        let whole = RowIndex::new(sorted, &mut []);
        let mut shifts = [false; 16];
        for len in [0, 40, 60, 120, 500, 2000, 30_000] {
            let mut scratch = [0u32; 30_000];
            let indexed = RowIndex::new(sorted, &mut scratch[..len]);
            if let Some(t) = indexed.cells {
                shifts[t.shift as usize] = true;
                // Each entry is the first pixel of its row at or right of its band (the row's
                // last entry: the row's end), not merely a place the search starts from.
                let px = sorted.pixels();
                for (k, &f) in t.first.iter().enumerate() {
                    let (v, b) = (k / t.per_row, k % t.per_row);
                    let want = if b + 1 == t.per_row {
                        px.partition_point(|e| usize::from(e.v) <= v)
                    } else {
                        let key = |e: &EdgePixel| (usize::from(e.v), usize::from(e.u) >> t.shift);
                        px.partition_point(|e| key(e) < (v, b))
                    };
                    assert_eq!(f as usize, want, "{len}: row {v}, band {b}");
                }
            }
            for _ in 0..2000 {
                let v = rng.below(60) as u16;
                let u0 = rng.below(450) as u16;
                let u1 = u0.saturating_add(rng.below(30) as u16);
                // Empty spans may sit anywhere.
                let same = |r: core::ops::Range<usize>| if r.is_empty() { 0..0 } else { r };
                let (a, b) = (same(indexed.span(v, u0, u1)), same(whole.span(v, u0, u1)));
                assert_eq!(a, b, "{len} {v} {u0} {u1}");
            }
        }
        // From no table (0, 40, 60 entries) to bands of 1 px (30 000) and of a whole row (120).
        assert!(
            shifts[0] && shifts.iter().filter(|&&s| s).count() >= 3,
            "{shifts:?}"
        );
    }

    #[test]
    fn candidates_are_the_pixels_inside_the_disc() {
        let mut e = [px(5, 5), px(9, 5), px(5, 9), px(6, 6), px(0, 0), px(5, 2)];
        let sorted = SortedEdges::sort(&mut e);
        let mut out = [0u32; 8];
        // Indexed (the rows fit 64 entries) and searched whole (no scratch): the same.
        let mut index = [0u32; 64];
        let indexed = RowIndex::new(sorted, &mut index);
        assert!(indexed.cells.is_some());
        let whole = RowIndex::new(sorted, &mut []);
        assert!(whole.cells.is_none());
        for p in [[5.0, 5.0], [0.0, 0.0], [9.5, 4.6], [3.0, 11.0], [5.0, 40.0]] {
            let (mut a, mut b) = ([0u32; 8], [0u32; 8]);
            let na = candidates(&indexed, p, 3.0, &mut a);
            let nb = candidates(&whole, p, 3.0, &mut b);
            assert_eq!((na, a), (nb, b), "{p:?}");
        }
        let sorted = &indexed;
        let (n, capped) = candidates(sorted, [5.0, 5.0], 3.0, &mut out);
        assert!(!capped);
        let mut got: [(u16, u16); 8] = [(0, 0); 8];
        for (g, &j) in got.iter_mut().zip(&out[..n]) {
            let p = sorted.edges.pixels()[j as usize];
            *g = (p.u, p.v);
        }
        let got = &mut got[..n];
        got.sort();
        // (5,5) d=0, (6,6) d=1.4, (5,2) d=3: inside; (9,5) d=4, (5,9) d=4, (0,0): outside.
        assert_eq!(got, &[(5, 2), (5, 5), (6, 6)]);
        let (n, capped) = candidates(sorted, [5.0, 5.0], 3.0, &mut out[..1]);
        assert_eq!((n, capped), (1, true));
        // The nearest row comes first.
        assert_eq!(sorted.edges.pixels()[out[0] as usize].v, 5);
        // A prediction far outside the image has none, and does not panic.
        assert_eq!(candidates(sorted, [-1e9, 1e9], 3.0, &mut out).0, 0);
        assert_eq!(candidates(sorted, [f32::NAN, 3.0], 3.0, &mut out).0, 0);
    }

    /// Identity projections (`W = I`, `b = 0`) and a matchability of about 1 on both sides.
    fn identity_weights(c: usize) -> [f32; 2 * (4 * 4 + 2 * 4 + 1)] {
        assert_eq!(c, 4);
        let mut w = [0.0f32; 2 * (4 * 4 + 2 * 4 + 1)];
        for side in 0..2 {
            let o = side * (c * c + 2 * c + 1);
            for k in 0..c {
                w[o + k * c + k] = 1.0;
            }
            w[o + c * c + 2 * c] = 20.0; // b_z: logsigmoid(20) = -2e-9
        }
        w
    }

    fn unit(k: usize) -> [f32; 4] {
        let mut d = [0.0; 4];
        d[k] = 10.0;
        d
    }

    fn run(distance_weight: f32) -> ([Match; 4], usize, CorridorStats) {
        let r = run_with(distance_weight, 1 << 16);
        (r[0].0, r[0].1.matches, r[0].1)
    }

    /// Three corridor runs on the same buffers (the first on raw descriptors, the others
    /// reusing them) with pair budget `max_pairs`; each run's matches and statistics.
    fn run_with(distance_weight: f32, max_pairs: usize) -> [([Match; 4], CorridorStats); 3] {
        run_rows(distance_weight, max_pairs, 1 << 16)
    }

    /// [`run_with`] with at most `max_rows` rows matched a run.
    fn run_rows(
        distance_weight: f32,
        max_pairs: usize,
        max_rows: usize,
    ) -> [([Match; 4], CorridorStats); 3] {
        // Camera edge pixels (sorted by row): A (10, 10) and B (14, 10) near row 0's prediction,
        // C (41, 40) near row 1's, D (100, 100) far from every prediction.
        let mut cam = [px(10, 10), px(14, 10), px(41, 40), px(100, 100)];
        let edges = SortedEdges::sort(&mut cam);
        let mut d_c: [f32; 16] = [0.0; 16];
        for (j, k) in [1, 0, 2, 2].iter().enumerate() {
            d_c[j * 4..j * 4 + 4].copy_from_slice(&unit(*k));
        }
        // Row 0 looks like B; row 1 like C and D (D outside its corridor); row 2 has no
        // prediction; row 3 is predicted where no camera edge pixel is.
        let mut d_r: [f32; 16] = [0.0; 16];
        for (i, k) in [0, 2, 0, 0].iter().enumerate() {
            d_r[i * 4..i * 4 + 4].copy_from_slice(&unit(*k));
        }
        let predict = |i: usize| match i {
            0 => Some([11.0, 10.0]),
            1 => Some([40.0, 40.0]),
            3 => Some([200.0, 200.0]),
            _ => None,
        };
        let corridors = Corridors {
            radius_px: 5.0,
            distance_weight,
            max_pairs,
            max_rows,
            predict: &predict,
        };
        let w = identity_weights(4);
        let layer = MatchingLayer::new(4, &w).unwrap();
        let (mut f, mut u) = ([0.0f32; 57], [0u32; 17]);
        core::array::from_fn(|k| {
            let mut out = [Match::default(); 4];
            let descriptors = if k == 0 {
                Descriptors::Raw
            } else {
                Descriptors::Reused
            };
            let st = layer
                .match_in_corridors(
                    &mut d_r,
                    4,
                    edges,
                    &d_c,
                    &corridors,
                    descriptors,
                    &mut f,
                    &mut u,
                    &mut out,
                )
                .unwrap();
            (out, st)
        })
    }

    #[test]
    fn a_reused_run_in_other_corridors_matches_as_a_fresh_one() {
        // The second hypothesis' corridors: other predictions and radius on the descriptors a
        // first run left folded, against the same corridors on fresh descriptors.
        let mut cam = [px(10, 10), px(14, 10), px(41, 40), px(100, 100)];
        let edges = SortedEdges::sort(&mut cam);
        let fresh = |d: &mut [f32; 16], which: [usize; 4]| {
            for (j, k) in which.iter().enumerate() {
                d[j * 4..j * 4 + 4].copy_from_slice(&unit(*k));
            }
        };
        let (first, second) = (
            |i: usize| [Some([11.0, 10.0]), Some([40.0, 40.0]), None, None][i],
            |i: usize| {
                [
                    Some([99.0, 99.0]),
                    Some([13.0, 11.0]),
                    Some([42.0, 39.0]),
                    None,
                ][i]
            },
        );
        let w = identity_weights(4);
        let layer = MatchingLayer::new(4, &w).unwrap();
        let run = |d_r: &mut [f32; 16],
                   d_c: &mut [f32; 16],
                   f: &mut [f32; 57],
                   u: &mut [u32; 17],
                   predict: &dyn Fn(usize) -> Option<[f32; 2]>,
                   radius_px: f32,
                   descriptors| {
            let corridors = Corridors {
                radius_px,
                distance_weight: 1.0,
                max_pairs: 2,
                max_rows: 1 << 16,
                predict,
            };
            let mut out = [Match::default(); 4];
            let st = layer
                .match_in_corridors(d_r, 4, edges, d_c, &corridors, descriptors, f, u, &mut out)
                .unwrap();
            (out, st)
        };
        let (mut d_r, mut d_c) = ([0.0f32; 16], [0.0f32; 16]);
        let (mut f, mut u) = ([0.0f32; 57], [0u32; 17]);
        fresh(&mut d_r, [0, 2, 1, 0]);
        fresh(&mut d_c, [1, 0, 2, 2]);
        run(
            &mut d_r,
            &mut d_c,
            &mut f,
            &mut u,
            &first,
            5.0,
            Descriptors::Raw,
        );
        let reused = run(
            &mut d_r,
            &mut d_c,
            &mut f,
            &mut u,
            &second,
            6.0,
            Descriptors::Reused,
        );
        let (mut d_r, mut d_c) = ([0.0f32; 16], [0.0f32; 16]);
        let (mut f, mut u) = ([0.0f32; 57], [0u32; 17]);
        fresh(&mut d_r, [0, 2, 1, 0]);
        fresh(&mut d_c, [1, 0, 2, 2]);
        let raw = run(
            &mut d_r,
            &mut d_c,
            &mut f,
            &mut u,
            &second,
            6.0,
            Descriptors::Raw,
        );
        assert_eq!(reused, raw);
        assert!(raw.1.matches >= 1, "{raw:?}");
    }

    #[test]
    fn a_run_on_reused_descriptors_projects_nothing_twice() {
        // A second fold of the same row would scale it by C^(-1/2) once more and change every
        // score; reused, the runs agree exactly.
        let r = run_with(0.0, 1 << 16);
        assert_eq!(r[0], r[1]);
        assert_eq!(r[0], r[2]);
        assert_eq!(r[0].1.matches, 2);
    }

    #[test]
    fn the_pair_budget_is_shared_among_the_rows_that_can_have_candidates() {
        // Rows 0 and 1 can have candidates (row 3 is predicted far outside the camera edges'
        // box, row 2 nowhere): a budget of 2 gives each one, the nearest row of its corridor
        // first and in it the leftmost, so row 0 takes A (index 0) where it took B.
        let (out, st) = run_with(0.0, 2)[0];
        assert_eq!((st.rows, st.candidates, st.capped), (2, 2, 1), "{st:?}");
        assert_eq!((out[0].r, out[0].c), (0, 0), "{out:?}");
        assert_eq!((out[1].r, out[1].c), (1, 2), "{out:?}");
        // A budget of 1 still gives each row one candidate (the share is at least 1).
        let (_, st) = run_with(0.0, 1)[0];
        assert_eq!((st.rows, st.candidates), (2, 2), "{st:?}");
    }

    #[test]
    fn beyond_the_row_budget_every_kth_row_that_can_have_candidates_is_matched() {
        // Rows 0 and 1 can have candidates: with room for one, every second is matched (row
        // 0), and it takes the whole pair budget; row 1 matches nothing.
        let (out, st) = run_rows(0.0, 2, 1)[0];
        assert_eq!((st.rows, st.candidates, st.capped), (1, 2, 0), "{st:?}");
        assert_eq!((st.matches, out[0].r, out[0].c), (1, 0, 1), "{out:?}");
        // Room for both: the same as no row budget.
        assert_eq!(run_rows(0.0, 2, 2), run_with(0.0, 2));
    }

    #[test]
    fn each_row_matches_its_best_partner_inside_its_corridor_only() {
        let (out, n, st) = run(0.0);
        assert_eq!(st.rows, 2, "rows 2 and 3 have no candidate: {st:?}");
        assert_eq!(st.candidates, 3, "A and B for row 0, C for row 1: {st:?}");
        assert_eq!(n, 2, "{out:?}");
        // B is sorted to index 1, C to 2: row 0 takes B (its descriptor) over the nearer A, row 1
        // takes C, never the equally similar D outside its corridor.
        assert_eq!((out[0].r, out[0].c), (0, 1));
        assert_eq!((out[1].r, out[1].c), (1, 2));
        assert!(out[0].score > 0.99 && out[1].score > 0.99, "{out:?}");
    }

    #[test]
    fn a_heavy_distance_weight_takes_the_nearest_edge_pixel() {
        // lambda = 1000: A is 1 px away, B 3 px, so A wins despite its descriptor.
        let (out, n, _) = run(1000.0);
        assert_eq!(n, 2);
        assert_eq!((out[0].r, out[0].c), (0, 0));
    }

    #[test]
    fn short_buffers_and_bad_radii_are_errors() {
        let w = identity_weights(4);
        let layer = MatchingLayer::new(4, &w).unwrap();
        let mut cam = [px(1, 1)];
        let edges = SortedEdges::sort(&mut cam);
        let predict = |_| Some([1.0, 1.0]);
        let mut c = Corridors {
            radius_px: 3.0,
            distance_weight: 0.0,
            max_pairs: 1 << 16,
            max_rows: 1 << 16,
            predict: &predict,
        };
        let (mut d_r, d_c) = ([1.0f32; 4], [1.0f32; 4]);
        let (mut f, mut u, mut out) = ([0.0f32; 33], [0u32; 5], [Match::default(); 1]);
        let mut call = |c: &Corridors<'_>, f_len: usize| {
            layer.match_in_corridors(
                &mut d_r,
                1,
                edges,
                &d_c,
                c,
                Descriptors::Raw,
                &mut f[..f_len],
                &mut u,
                &mut out,
            )
        };
        assert!(matches!(
            call(&c, 32),
            Err(MatchError::ScratchTooSmall {
                needed: 33,
                got: 32
            })
        ));
        c.radius_px = f32::NAN;
        assert_eq!(call(&c, 33), Err(MatchError::InvalidCorridor));
        c.radius_px = 3.0;
        c.distance_weight = -1.0;
        assert_eq!(call(&c, 33), Err(MatchError::InvalidCorridor));
        c.distance_weight = 0.0;
        c.max_pairs = 0;
        assert_eq!(call(&c, 33), Err(MatchError::InvalidCorridor));
        c.max_pairs = 1;
        assert!(call(&c, 33).is_ok());
    }

    /// The fold gives the score of the two projections, `m_r . m_c`, for any weights.
    #[test]
    fn the_folded_score_is_the_projected_one() {
        const C: usize = 8;
        let mut rng = crate::rng::SplitMix64::new(3);
        let mut v = |n: usize| -> [f32; 64] {
            let mut a = [0.0f32; 64];
            for x in &mut a[..n] {
                *x = rng.uniform(-1.0, 1.0) as f32;
            }
            a
        };
        let (w_r, w_c) = (v(C * C), v(C * C));
        let (b_r, b_c) = (v(C), v(C));
        let mut fold = [0.0f32; C * C + 2 * C + 1];
        fold_weights((&w_r, &b_r[..C]), (&w_c, &b_c[..C]), &mut fold);
        let project = |w: &[f32], b: &[f32], d: &[f32]| -> [f32; C] {
            core::array::from_fn(|k| {
                (b[k] + (0..C).map(|q| w[k * C + q] * d[q]).sum::<f32>())
                    / libm::sqrtf(libm::sqrtf(C as f32))
            })
        };
        for _ in 0..20 {
            let (d_r, d_c) = (v(C), v(C));
            let (m_r, m_c) = (project(&w_r, &b_r, &d_r), project(&w_c, &b_c, &d_c));
            let want: f32 = m_r.iter().zip(&m_c).map(|(a, b)| a * b).sum();
            let mut q = [0.0f32; C];
            q.copy_from_slice(&d_r[..C]);
            let s = fold_row(&mut q, &fold);
            let got = dot8(&q, &d_c[..C]) + s;
            assert!(
                (got - want).abs() < 1e-4 * want.abs().max(1.0),
                "{got} {want}"
            );
        }
    }

    #[test]
    fn unsorted_edges_are_refused() {
        assert!(SortedEdges::new(&[px(1, 2), px(0, 1)]).is_none());
        assert!(SortedEdges::new(&[px(3, 1), px(0, 2)]).is_some());
    }
}
