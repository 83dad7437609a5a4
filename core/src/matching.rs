//! The matching optimization layer (paper section 3.3, Eq. 6), with LightGlue's assignment.
//!
//! Given `N_r` reflectance-map descriptors `d_r` and `N_c` camera descriptors `d_c` (each `C`
//! wide, the CNN's L2-normalised outputs), the layer computes, exactly as LightGlue's
//! `MatchAssignment` + `filter_matches` (cvg/LightGlue, `lightglue/lightglue.py`):
//!
//! ```text
//! m_k   = (W_k d_k + b_k) / C^(1/4)                      k in {r, c}   (learned C -> C linear)
//! S_ij  = m_r,i . m_c,j                                  (Eq. 6, N_r x N_c, never stored)
//! z_k   = w_zk . d_k + b_zk                              (matchability, from the raw descriptor)
//! log P_ij = log_softmax_j(S_i.) + log_softmax_i(S_.j) + logsigmoid(z_r,i) + logsigmoid(z_c,j)
//!          = 2 S_ij - lse_r,i - lse_c,j + logsigmoid(z_r,i) + logsigmoid(z_c,j)
//! match (i, j)  iff  j = argmax_j' log P_ij'  and  i = argmax_i' log P_i'j
//!               and  exp(log P_ij) > threshold
//! ```
//!
//! with `lse_r,i = log sum_j exp(S_ij)` and `lse_c,j = log sum_i exp(S_ij)`. LightGlue shares one
//! projection between both sides; EEPNet's text describes separate layers, so the contract has
//! one per side (a shared-weight export writes the same block twice). The argmaxes are those of
//! the full `log P` inner block, not of `S`: along a row the terms `-lse_c,j + logsigmoid(z_c,j)`
//! still vary with `j`, so the row argmax is that of `S_ij + g_j` with
//! `g_j = (logsigmoid(z_c,j) - lse_c,j) / 2`, and the column argmax that of `S_ij + h_i` with
//! `h_i = (logsigmoid(z_r,i) - lse_r,i) / 2` (the dropped terms are constant along the reduced
//! axis; halving is exact in binary floating point). That is the same argmax as LightGlue's up to
//! f32 rounding of near-ties.
//!
//! ## Threshold
//!
//! [`DEFAULT_THRESHOLD`] is `0.0`, the EEPNet authors' choice: every mutual nearest neighbour
//! whose `exp(log P)` does not underflow is kept. [`LIGHTGLUE_THRESHOLD`] (`0.1`) is LightGlue's
//! default, the alternative for a precision-leaning pose stage.
//!
//! ## Ties
//!
//! Deterministic: when several entries share the maximum of a row (column), the lowest column
//! (row) index wins, as `torch.max` does. The mutual check then uses those indices.
//!
//! ## Memory: O(N_r + N_c), two passes over tiles
//!
//! The `N_r x N_c` matrix is never stored. Scratch holds the projected descriptors packed for the
//! tile kernel (`m_r` in blocks of [`TILE_ROWS`] rows, `m_c` in panels of [`TILE_COLS`]
//! columns, each `k`-major), and per-row and per-column statistics. The kernel computes one
//! `TILE_ROWS x TILE_COLS` block of `S` in registers (every `S_ij` is the sequential sum over
//! `k`, so it is bit-identical to a plain dot product and across targets).
//!
//! * Pass 1 accumulates the row and column sums of `exp(S_ij)`. When a Cauchy-Schwarz bound
//!   shows `|S_ij| <= max_i |m_r,i| max_j |m_c,j| <= `[`DIRECT_EXP_BOUND`], `exp(S_ij)` cannot
//!   overflow or lose the row maximum, so one exponential per entry serves both the row and the
//!   column sum (column sums use Kahan compensation). Otherwise the sums are kept online with a
//!   running maximum per row lane and per column (`z <- z exp(m - m') + exp(s - m')`), which is
//!   exact in range for any finite scores but costs about two exponentials per entry.
//! * Pass 2 recomputes each block and keeps, per row lane and per column, the best
//!   `S_ij + g_j` / `S_ij + h_i` and its index. A final O(N) sweep does the mutual check and
//!   evaluates `log P` of each match in LightGlue's order of operations.
//!
//! Exponentials inside the tiles use [`exp_approx`], a branch-free Cephes-style polynomial that
//! LLVM vectorises (relative error below 4 ulp, see its doc); the per-row/column logarithms and
//! the match scores use `libm`.
//!
//! Sizes: [`scratch_f32_len`] and [`scratch_u32_len`] give the caller-owned scratch for
//! `(N_r, N_c, C)`; they depend on the tile shape, which follows the target features the core is
//! compiled for (AVX-512, AVX2 or the SSE2 baseline). The results do not depend on it beyond
//! f32 rounding of the sums.
//!
//! ## Vectorisation and target features
//!
//! No `unsafe`, no intrinsics: the kernel is written over fixed-size arrays so that LLVM
//! autovectorises it for whatever the build enables. The default `x86_64` target is SSE2 only
//! (4 lanes, no FMA); `-C target-cpu=x86-64-v3` (AVX2) or `x86-64-v4` / `native` (AVX-512)
//! widen it. Rust never contracts `a * b + c` into an FMA, and `core` has no vectorisable
//! `mul_add`, so the kernel issues separate multiplies and adds on every target.

use core::fmt;

/// Match threshold of the EEPNet authors: keep every mutual nearest neighbour (`exp(log P) > 0`).
pub const DEFAULT_THRESHOLD: f32 = 0.0;

/// LightGlue's default match threshold on `exp(log P)`, the documented alternative.
pub const LIGHTGLUE_THRESHOLD: f32 = 0.1;

/// Bound on `max |S_ij|` under which pass 1 uses one exponential per entry without a running
/// maximum: `exp(+-40)` stays within `[4e-18, 3e17]`, so sums of up to `2^32` entries neither
/// overflow f32 nor drop the row or column maximum into subnormals.
pub const DIRECT_EXP_BOUND: f32 = 40.0;

/// Rows of `S` per register tile (the kernel's `M_R`), chosen from the target's vector width.
#[cfg(target_feature = "avx512f")]
pub const TILE_ROWS: usize = 8;
/// Rows of `S` per register tile (the kernel's `M_R`), chosen from the target's vector width.
#[cfg(not(target_feature = "avx512f"))]
pub const TILE_ROWS: usize = 4;

/// Columns of `S` per register tile (the kernel's `N_R`, the vector lanes), chosen from the
/// target's vector width.
#[cfg(any(target_feature = "avx2", target_feature = "avx512f"))]
pub const TILE_COLS: usize = 16;
/// Columns of `S` per register tile (the kernel's `N_R`, the vector lanes), chosen from the
/// target's vector width.
#[cfg(not(any(target_feature = "avx2", target_feature = "avx512f")))]
pub const TILE_COLS: usize = 8;

const MR: usize = TILE_ROWS;
const NR: usize = TILE_COLS;

/// Number of `f32` weights of a [`MatchingLayer`] of descriptor width `dim` (= `C`):
/// `2 (C^2 + 2 C + 1)`.
///
/// The layout, one flat slice shared with training and ONNX export (PyTorch `nn.Linear`
/// conventions, weight matrices row-major `out x in`):
///
/// | offset | length | tensor |
/// |---|---|---|
/// | `0` | `C*C` | `W_r`, reflectance projection (`final_proj.weight`) |
/// | `C*C` | `C` | `b_r` (`final_proj.bias`) |
/// | `C*C + C` | `C` | `w_zr`, reflectance matchability (`matchability.weight`, `1 x C`) |
/// | `C*C + 2C` | `1` | `b_zr` (`matchability.bias`) |
/// | `C*C + 2C + 1` | `C*C + 2C + 1` | the same four for the camera side: `W_c, b_c, w_zc, b_zc` |
pub const fn weights_len(dim: usize) -> usize {
    2 * side_len(dim)
}

const fn side_len(dim: usize) -> usize {
    dim * dim + 2 * dim + 1
}

const fn round_up(n: usize, m: usize) -> usize {
    n.div_ceil(m) * m
}

/// Number of `f32` of scratch [`MatchingLayer::match_into`] needs for `n_r` reflectance and
/// `n_c` camera descriptors of width `dim`:
/// `(N_r' + N_c') C + 3 N_r' + 6 N_c'`, where `N_r'` and `N_c'` are `n_r` and `n_c` rounded up to
/// [`TILE_ROWS`] and [`TILE_COLS`]. Linear in `N_r + N_c`; about 1.6 MB at 3000 x 3000 x 64.
pub const fn scratch_f32_len(n_r: usize, n_c: usize, dim: usize) -> usize {
    let nrp = round_up(n_r, MR);
    let ncp = round_up(n_c, NR);
    (nrp + ncp) * dim + 3 * nrp + 6 * ncp
}

/// Number of `u32` of index scratch [`MatchingLayer::match_into`] needs: `N_r + N_c'`
/// (`n_c` rounded up to [`TILE_COLS`]).
pub const fn scratch_u32_len(n_r: usize, n_c: usize) -> usize {
    n_r + round_up(n_c, NR)
}

/// One side of the matcher, named in errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Side {
    /// The reflectance-map (LiDAR) side, `d_r`.
    Reflectance,
    /// The camera-image side, `d_c`.
    Camera,
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::Reflectance => "reflectance",
            Side::Camera => "camera",
        })
    }
}

/// Why the matching layer could not be built or run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MatchError {
    /// The descriptor width `C` is zero.
    ZeroDim,
    /// The weight slice is not [`weights_len`]`(C)` long.
    WeightsLength {
        /// Length the layout needs.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A weight is NaN or infinite; `index` is its offset in the flat layout.
    NonFiniteWeight {
        /// Offset of the first bad weight.
        index: usize,
    },
    /// The threshold is NaN or infinite.
    InvalidThreshold,
    /// A descriptor slice's length is not a multiple of `C`.
    DescriptorLength {
        /// Which side.
        side: Side,
        /// Length given, in `f32`.
        len: usize,
        /// Descriptor width `C`.
        dim: usize,
    },
    /// More descriptors on one side than a `u32` index can name.
    TooManyDescriptors {
        /// Which side.
        side: Side,
    },
    /// A descriptor value is NaN or infinite.
    NonFiniteDescriptor {
        /// Which side.
        side: Side,
        /// Index of the first bad descriptor (row).
        index: usize,
    },
    /// The `f32` scratch is shorter than [`scratch_f32_len`].
    ScratchTooSmall {
        /// Length needed.
        needed: usize,
        /// Length given.
        got: usize,
    },
    /// The `u32` scratch is shorter than [`scratch_u32_len`].
    IndexScratchTooSmall {
        /// Length needed.
        needed: usize,
        /// Length given.
        got: usize,
    },
    /// The output buffer is shorter than `min(N_r, N_c)`, the most matches there can be.
    OutputTooSmall {
        /// Length needed.
        needed: usize,
        /// Length given.
        got: usize,
    },
    /// The scores overflowed f32 (projected descriptors so large that `S` or its log-sum-exp
    /// is not finite).
    ScoreOverflow,
}

impl fmt::Display for MatchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            MatchError::ZeroDim => f.write_str("descriptor width is zero"),
            MatchError::WeightsLength { expected, got } => {
                write!(f, "matching weights: expected {expected} f32, got {got}")
            }
            MatchError::NonFiniteWeight { index } => {
                write!(f, "matching weight {index} is not finite")
            }
            MatchError::InvalidThreshold => f.write_str("match threshold is not finite"),
            MatchError::DescriptorLength { side, len, dim } => {
                write!(f, "{side} descriptors: length {len} is not a multiple of {dim}")
            }
            MatchError::TooManyDescriptors { side } => {
                write!(f, "{side} descriptors: more than u32::MAX")
            }
            MatchError::NonFiniteDescriptor { side, index } => {
                write!(f, "{side} descriptor {index} is not finite")
            }
            MatchError::ScratchTooSmall { needed, got } => {
                write!(f, "matching scratch too small: need {needed} f32, got {got}")
            }
            MatchError::IndexScratchTooSmall { needed, got } => {
                write!(f, "matching index scratch too small: need {needed} u32, got {got}")
            }
            MatchError::OutputTooSmall { needed, got } => {
                write!(f, "match buffer too small: need {needed}, got {got}")
            }
            MatchError::ScoreOverflow => f.write_str("matching scores overflow f32"),
        }
    }
}

impl core::error::Error for MatchError {}

/// One 2D-2D match: reflectance edge pixel `r`, camera edge pixel `c` (indices into the
/// descriptor sets) and its assignment probability `score = exp(log P_rc)` in `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Match {
    /// Index of the reflectance-map descriptor (row of `S`).
    pub r: u32,
    /// Index of the camera descriptor (column of `S`).
    pub c: u32,
    /// `exp(log P_rc)`, the partial-assignment probability (dimensionless, `[0, 1]`).
    pub score: f32,
}

/// The matching optimization layer over weights borrowed from the caller (layout in
/// [`weights_len`]).
#[derive(Debug, Clone, Copy)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MatchingLayer<'a> {
    dim: usize,
    weights: &'a [f32],
    threshold: f32,
}

/// How pass 1 normalises (chosen automatically; forced in tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Normaliser {
    Auto,
    Online,
}

impl<'a> MatchingLayer<'a> {
    /// Checks the weights (length [`weights_len`]`(dim)`, all finite) and builds the layer with
    /// the [`DEFAULT_THRESHOLD`].
    pub fn new(dim: usize, weights: &'a [f32]) -> Result<Self, MatchError> {
        if dim == 0 {
            return Err(MatchError::ZeroDim);
        }
        let expected = weights_len(dim);
        if weights.len() != expected {
            return Err(MatchError::WeightsLength {
                expected,
                got: weights.len(),
            });
        }
        if let Some(index) = weights.iter().position(|w| !w.is_finite()) {
            return Err(MatchError::NonFiniteWeight { index });
        }
        Ok(Self {
            dim,
            weights,
            threshold: DEFAULT_THRESHOLD,
        })
    }

    /// The same layer keeping matches with `exp(log P) > threshold` (for example
    /// [`LIGHTGLUE_THRESHOLD`]). The threshold must be finite.
    pub fn with_threshold(self, threshold: f32) -> Result<Self, MatchError> {
        if !threshold.is_finite() {
            return Err(MatchError::InvalidThreshold);
        }
        Ok(Self { threshold, ..self })
    }

    /// Descriptor width `C`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Threshold on `exp(log P)`.
    pub fn threshold(&self) -> f32 {
        self.threshold
    }

    /// `(W, b, w_z, b_z)` of one side.
    fn side(&self, side: Side) -> (&'a [f32], &'a [f32], &'a [f32], f32) {
        let c = self.dim;
        let all: &'a [f32] = self.weights;
        let (r, cam) = all.split_at(side_len(c));
        let s = match side {
            Side::Reflectance => r,
            Side::Camera => cam,
        };
        let (w, rest) = s.split_at(c * c);
        let (b, rest) = rest.split_at(c);
        let (wz, rest) = rest.split_at(c);
        (w, b, wz, rest.first().copied().unwrap_or(0.0))
    }

    /// Matches `d_r` (`N_r x C`, row-major) against `d_c` (`N_c x C`), writes the mutual
    /// matches above the threshold into `out` in increasing `r`, and returns their number.
    ///
    /// `scratch` needs [`scratch_f32_len`]`(N_r, N_c, C)` values and `index_scratch`
    /// [`scratch_u32_len`]`(N_r, N_c)`; `out` needs `min(N_r, N_c)` entries. Memory and
    /// work: O(N_r + N_c) memory, `2 N_r N_c C` multiply-adds (see the module doc). An empty
    /// side gives zero matches.
    pub fn match_into(
        &self,
        d_r: &[f32],
        d_c: &[f32],
        scratch: &mut [f32],
        index_scratch: &mut [u32],
        out: &mut [Match],
    ) -> Result<usize, MatchError> {
        self.run(d_r, d_c, scratch, index_scratch, out, Normaliser::Auto)
    }

    fn run(
        &self,
        d_r: &[f32],
        d_c: &[f32],
        scratch: &mut [f32],
        index_scratch: &mut [u32],
        out: &mut [Match],
        normaliser: Normaliser,
    ) -> Result<usize, MatchError> {
        let c = self.dim;
        let n_r = count(d_r, c, Side::Reflectance)?;
        let n_c = count(d_c, c, Side::Camera)?;
        let needed = scratch_f32_len(n_r, n_c, c);
        if scratch.len() < needed {
            return Err(MatchError::ScratchTooSmall {
                needed,
                got: scratch.len(),
            });
        }
        let needed = scratch_u32_len(n_r, n_c);
        if index_scratch.len() < needed {
            return Err(MatchError::IndexScratchTooSmall {
                needed,
                got: index_scratch.len(),
            });
        }
        let needed = n_r.min(n_c);
        if out.len() < needed {
            return Err(MatchError::OutputTooSmall {
                needed,
                got: out.len(),
            });
        }
        check_finite(d_r, c, Side::Reflectance)?;
        check_finite(d_c, c, Side::Camera)?;
        if n_r == 0 || n_c == 0 {
            return Ok(0);
        }

        let nrp = round_up(n_r, MR);
        let ncp = round_up(n_c, NR);
        let (mr, rest) = scratch.split_at_mut(nrp * c);
        let (mc, rest) = rest.split_at_mut(ncp * c);
        let (lse_r, rest) = rest.split_at_mut(nrp);
        let (ls_r, rest) = rest.split_at_mut(nrp);
        let (h_r, rest) = rest.split_at_mut(nrp);
        let (cmax, rest) = rest.split_at_mut(ncp);
        let (csum, rest) = rest.split_at_mut(ncp);
        let (ccomp, rest) = rest.split_at_mut(ncp);
        let (ls_c, rest) = rest.split_at_mut(ncp);
        let (g_c, rest) = rest.split_at_mut(ncp);
        let (cbest, _) = rest.split_at_mut(ncp);
        let (row_best, rest) = index_scratch.split_at_mut(n_r);
        let (col_best, _) = rest.split_at_mut(ncp);

        // Projections (packed for the kernel) and matchabilities.
        let scale = 1.0 / libm::sqrtf(libm::sqrtf(c as f32));
        let (w, b, wz, bz) = self.side(Side::Reflectance);
        let max_r2 = project(d_r, w, b, scale, MR, mr);
        matchability(d_r, wz, bz, ls_r);
        let (w, b, wz, bz) = self.side(Side::Camera);
        let max_c2 = project(d_c, w, b, scale, NR, mc);
        matchability(d_c, wz, bz, ls_c);
        if !(max_r2.is_finite() && max_c2.is_finite()) {
            return Err(MatchError::ScoreOverflow);
        }

        // Pass 1: row and column log-sum-exp.
        let bound = libm::sqrtf(max_r2) * libm::sqrtf(max_c2);
        let direct = normaliser == Normaliser::Auto && bound <= DIRECT_EXP_BOUND;
        let grid = Grid {
            mr,
            mc,
            dim: c,
            n_r,
            n_c,
        };
        if direct {
            grid.lse_direct(lse_r, csum, ccomp);
            for (l, s) in cmax.iter_mut().zip(csum.iter()) {
                *l = libm::logf(*s);
            }
        } else {
            grid.lse_online(lse_r, cmax, csum);
            for (m, s) in cmax.iter_mut().zip(csum.iter()) {
                *m += libm::logf(*s);
            }
        }
        let lse_c: &[f32] = cmax;
        if lse_r[..n_r].iter().chain(&lse_c[..n_c]).any(|v| !v.is_finite()) {
            return Err(MatchError::ScoreOverflow);
        }

        // Pass 2: argmaxes of S + g (rows) and S + h (columns).
        for (i, h) in h_r.iter_mut().enumerate() {
            *h = if i < n_r {
                0.5 * (ls_r[i] - lse_r[i])
            } else {
                f32::NEG_INFINITY
            };
        }
        for (j, g) in g_c.iter_mut().enumerate() {
            *g = if j < n_c {
                0.5 * (ls_c[j] - lse_c[j])
            } else {
                f32::NEG_INFINITY
            };
        }
        grid.argmax(h_r, g_c, row_best, cbest, col_best);

        // Mutual check and scores, in LightGlue's order of operations.
        let mut n = 0;
        for (i, &j) in row_best.iter().enumerate() {
            let j = j as usize;
            if j >= n_c || col_best[j] as usize != i {
                continue;
            }
            let s = grid.score(i, j);
            let log_p = ((s - lse_r[i]) + (s - lse_c[j])) + (ls_r[i] + ls_c[j]);
            let score = libm::expf(log_p);
            if score > self.threshold {
                if let Some(slot) = out.get_mut(n) {
                    *slot = Match {
                        r: i as u32,
                        c: j as u32,
                        score,
                    };
                    n += 1;
                }
            }
        }
        Ok(n)
    }
}

/// Number of descriptors in `d` of width `c`.
fn count(d: &[f32], c: usize, side: Side) -> Result<usize, MatchError> {
    if d.len() % c != 0 {
        return Err(MatchError::DescriptorLength {
            side,
            len: d.len(),
            dim: c,
        });
    }
    let n = d.len() / c;
    if n > u32::MAX as usize - NR {
        return Err(MatchError::TooManyDescriptors { side });
    }
    Ok(n)
}

fn check_finite(d: &[f32], c: usize, side: Side) -> Result<(), MatchError> {
    match d.iter().position(|v| !v.is_finite()) {
        Some(p) => Err(MatchError::NonFiniteDescriptor {
            side,
            index: p / c,
        }),
        None => Ok(()),
    }
}

/// Dot product with 8 lane accumulators (vectorisable; order fixed).
#[inline]
fn dot8(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `m = (W d + b) * scale` for every descriptor, written `k`-major in blocks of `width`
/// descriptors (`packed[(n / width) * width * C + k * width + n % width]`), padding zero.
/// Returns the largest squared norm of a projected descriptor.
fn project(d: &[f32], w: &[f32], b: &[f32], scale: f32, width: usize, packed: &mut [f32]) -> f32 {
    let c = b.len();
    packed.fill(0.0);
    let mut max2 = 0.0f32;
    for (dblk, pblk) in d.chunks(width * c).zip(packed.chunks_exact_mut(width * c)) {
        for (lane, di) in dblk.chunks_exact(c).enumerate() {
            let mut n2 = 0.0f32;
            for (k, (wk, bk)) in w.chunks_exact(c).zip(b).enumerate() {
                let m = (dot8(wk, di) + bk) * scale;
                n2 += m * m;
                if let Some(p) = pblk.get_mut(k * width + lane) {
                    *p = m;
                }
            }
            if !(n2 <= max2) {
                max2 = n2; // also propagates a non-finite norm
            }
        }
    }
    max2
}

/// `logsigmoid(w_z . d + b_z)` per descriptor, written to `out[..n]`.
fn matchability(d: &[f32], wz: &[f32], bz: f32, out: &mut [f32]) {
    let c = wz.len();
    for (o, di) in out.iter_mut().zip(d.chunks_exact(c)) {
        *o = log_sigmoid(dot8(wz, di) + bz);
    }
}

/// `log(1 / (1 + exp(-z))) = min(z, 0) - log1p(exp(-|z|))`, stable for all finite `z`.
fn log_sigmoid(z: f32) -> f32 {
    let m = if z < 0.0 { z } else { 0.0 };
    m - libm::log1pf(libm::expf(-libm::fabsf(z)))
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
        + 5.000_000_1e-1;
    let y = p * r2 + r + 1.0;
    let scale = f32::from_bits(t.to_bits().wrapping_add(127) << 23);
    y * scale
}

/// The packed projections and the tile loops over them.
struct Grid<'s> {
    mr: &'s [f32],
    mc: &'s [f32],
    dim: usize,
    n_r: usize,
    n_c: usize,
}

/// One `MR x NR` block of `S`: `acc[r][l] = sum_k a[k][r] b[k][l]`, `k` in order.
#[inline(always)]
fn kernel(a: &[f32], b: &[f32]) -> [[f32; NR]; MR] {
    let mut acc = [[0.0f32; NR]; MR];
    for (ak, bk) in a.chunks_exact(MR).zip(b.chunks_exact(NR)) {
        if let (Ok(ak), Ok(bk)) = (<&[f32; MR]>::try_from(ak), <&[f32; NR]>::try_from(bk)) {
            for r in 0..MR {
                let x = ak[r];
                for l in 0..NR {
                    acc[r][l] += x * bk[l];
                }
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
    fn lse_direct(&self, lse_r: &mut [f32], csum: &mut [f32], ccomp: &mut [f32]) {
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
    fn lse_online(&self, lse_r: &mut [f32], cmax: &mut [f32], csum: &mut [f32]) {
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
                            rsum[r][l] = rsum[r][l] * exp_approx(rmax[r][l] - m) + exp_approx(s - m);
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
    fn argmax(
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
                    g_c.chunks_exact(NR)
                        .zip(cbest.chunks_exact_mut(NR).zip(col_best.chunks_exact_mut(NR))),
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
    fn score(&self, i: usize, j: usize) -> f32 {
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
