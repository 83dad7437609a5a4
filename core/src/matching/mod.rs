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
//! ## Memory: O(N_r + N_c), two passes over strips
//!
//! The `N_r x N_c` matrix is never stored. Scratch holds the projected descriptors packed for the
//! kernel (`m_r` in blocks of [`TILE_ROWS`] rows, `m_c` in panels of [`TILE_COLS`] columns, each
//! `k`-major), per-row and per-column statistics, and one strip of [`STRIP_ROWS`] rows of `S`
//! (192 kB at `N_c = 3000`). A [`ScoreKernel`] fills the strip; the [`PortableKernel`] computes
//! each `TILE_ROWS x TILE_COLS` block in registers (every `S_ij` the sequential sum over `k`, so
//! bit-identical to a plain dot product and across targets).
//!
//! * Pass 1 scores every strip once. It accumulates the row and column sums of `exp(S_ij)`
//!   directly, one exponential per entry serving both the row and the column sum (column sums
//!   use Kahan compensation, once per row block). That is exact while each row's and column's
//!   `lse` lies in [`DIRECT_LSE_RANGE`] (no overflow, nothing lost to the exponential's clamp).
//!   A Cauchy-Schwarz bound `|S_ij| <= max|m_r| max|m_c| <= 40` would guarantee it; the pass does
//!   not rely on it but checks, always: every row block's `lse` as the block completes, and every
//!   column's at the end. When one is outside, pass 1 runs again online, with a running
//!   maximum per row and per column (`z <- z exp(m - m') + exp(s - m')`), exact in range for any
//!   finite scores at about two exponentials per entry. A row outside stops the direct attempt
//!   at its block, so scores in the hundreds from the first rows on cost about one strip more; a
//!   row outside only near the end, or a column outside, costs a whole direct pass more. A row's
//!   `lse_r,i` is complete when its strip is, so the same pass also keeps, per column, the best
//!   `S_ij + h_i` and its row.
//! * Pass 2 needs `g_j`, hence every column's `lse_c,j`, so it comes after pass 1; but a row can
//!   be in a mutual match only if some column chose it, so it scores only those rows (gathered
//!   [`STRIP_ROWS`] at a time; all rows at worst, and `1 - 1/e`, about 63 %, if the columns chose
//!   rows at random), and keeps each one's best `S_ij + g_j`. A final O(N)
//!   sweep does the mutual check and evaluates `log P` of each match in LightGlue's order of
//!   operations.
//!
//! The passes are [`Assignment::run`], which a kernel receives in [`ScoreKernel::assign`]; it
//! is `#[inline(always)]` to the innermost loop so that a host kernel can compile it for the
//! CPU it runs on (`eepnet-kernels` does, for AVX-512).
//!
//! Exponentials inside the tiles use [`exp_approx`], a branch-free Cephes-style polynomial that
//! LLVM vectorises (relative error below 4 ulp, see its doc); the per-row/column logarithms and
//! the match scores use `libm`.
//!
//! Sizes: [`scratch_f32_len`] and [`scratch_u32_len`] give the caller-owned scratch for
//! `(N_r, N_c, C)`; they depend on the tile shape, which follows the target features the core is
//! compiled for (AVX2 / AVX-512 or the SSE2 baseline). The results do not depend on it beyond
//! f32 rounding of the sums.
//!
//! ## Vectorisation, target features and speed
//!
//! No `unsafe`, no intrinsics: the portable kernel and the passes are written over fixed-size
//! arrays and flat loops so that LLVM autovectorises them for whatever the build enables. The
//! default `x86_64` target is SSE2 only (4 lanes, no FMA; tile 4 x 8); with AVX2 (`-C
//! target-cpu=x86-64-v3`, the host's build) or AVX-512 the tile is 4 x 16. Rust never contracts
//! `a * b + c` into an FMA and `core` has no vectorisable `mul_add`, so the portable kernel
//! issues separate multiplies and adds on every target, which halves the attainable peak. The
//! host's AVX-512 FMA kernel (`eepnet-kernels`) is chosen at run time; measured figures for
//! both are in `docs/matching.md` with `kernels/benches/score_kernels.rs`.

// Index loops over fixed-size arrays are the shape LLVM's SLP vectoriser turns into lanes.
#![allow(clippy::needless_range_loop)]

mod corridor;
mod error;
mod kernel;
mod projection;
#[cfg(test)]
mod tests;

pub use corridor::{
    corridor_f32_len, corridor_u32_len, CorridorStats, Corridors, Descriptors, Reach, RowIndex,
    RowPlan, SortedEdges, MAX_CANDIDATES,
};
pub use error::{MatchError, Side};
pub use kernel::{exp_approx, ExpApprox, PortableExp, PortableKernel, ScoreKernel, STRIP_ROWS};

use kernel::{in_direct_range, stats_len, Columns, Grid, Stats};
use projection::{matchability, project, project_in_place};

/// Match threshold of the EEPNet authors: keep every mutual nearest neighbour (`exp(log P) > 0`).
pub const DEFAULT_THRESHOLD: f32 = 0.0;

/// LightGlue's default match threshold on `exp(log P)`, the documented alternative.
pub const LIGHTGLUE_THRESHOLD: f32 = 0.1;

/// Range of `lse` (natural log of a sum of `exp(S_ij)`) inside which pass 1's direct sums, one
/// clamped exponential per entry (`exp_approx` clamps its argument to `[-87, 88]`), are exact to
/// f32 rounding: a sum of at most `e^87` has no entry at the upper clamp (one alone would give
/// `e^88`) and no partial sum (each at most the total, the terms being positive) near f32's
/// `3.4e38 = e^88.7`; a sum of at least `e^-40` changes by less than `N 4e-21` relative from
/// entries clamped at `e^-87` (each at most `1.7e-38` too large). A row or column outside it
/// sends pass 1 to the online normaliser (running maxima), exact for any finite scores. The
/// shipped model's features on a real frame reach `lse` 85 (`S` up to 81).
pub const DIRECT_LSE_RANGE: (f32, f32) = (-40.0, 87.0);

/// Rows of `S` per register tile (the kernel's `M_R`). With [`TILE_COLS`] it keeps the tile at
/// no more than 64 accumulators, beyond which LLVM stops keeping them in registers (measured:
/// 8 x 16 on AVX-512 runs 10x slower than 4 x 16).
pub const TILE_ROWS: usize = 4;

/// Columns of `S` per register tile (the kernel's `N_R`, the vector lanes): 16 when the build
/// enables AVX2 or AVX-512, 8 on the SSE2 baseline.
#[cfg(any(target_feature = "avx2", target_feature = "avx512f"))]
pub const TILE_COLS: usize = 16;
/// Columns of `S` per register tile (the kernel's `N_R`, the vector lanes): 16 when the build
/// enables AVX2 or AVX-512, 8 on the SSE2 baseline.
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

/// [`weights_len`], or `None` when `dim` is so large that the length overflows `usize` (no
/// weight slice can have it).
pub const fn checked_weights_len(dim: usize) -> Option<usize> {
    let Some(sq) = dim.checked_mul(dim) else {
        return None;
    };
    let Some(two_c) = dim.checked_mul(2) else {
        return None;
    };
    let Some(side) = sq.checked_add(two_c) else {
        return None;
    };
    let Some(side) = side.checked_add(1) else {
        return None;
    };
    side.checked_mul(2)
}

const fn side_len(dim: usize) -> usize {
    dim * dim + 2 * dim + 1
}

const fn round_up(n: usize, m: usize) -> usize {
    n.div_ceil(m) * m
}

/// Number of `f32` of scratch [`MatchingLayer::match_into`] needs for `n_r` reflectance and
/// `n_c` camera descriptors of width `dim`:
/// `(N_r' + N_c' + TILE_COLS) C + 2 N_r' + (7 + STRIP_ROWS) N_c' + STRIP_ROWS C`, where `N_r'` and
/// `N_c'` are `n_r` and `n_c` rounded up to [`TILE_ROWS`] and [`TILE_COLS`] (zero when a side
/// is empty): the packed projections, the projection's transposed group, the per-row and
/// per-column statistics, one strip of [`STRIP_ROWS`] rows of `S` and pass 2's gathered rows.
/// Linear in `N_r + N_c`; 1.85 MB at 3000 x 3000 x 64.
pub const fn scratch_f32_len(n_r: usize, n_c: usize, dim: usize) -> usize {
    if n_r == 0 || n_c == 0 {
        return 0;
    }
    let nrp = round_up(n_r, MR);
    let ncp = round_up(n_c, NR);
    (nrp + ncp + NR) * dim + stats_len(nrp, ncp, dim)
}

/// Length in `f32` of a reflectance descriptor buffer that [`MatchingLayer::match_in_place`]
/// packs in place: `N_r' C`, with `N_r` rounded up to [`TILE_ROWS`].
pub const fn packed_rows_len(n_r: usize, dim: usize) -> usize {
    round_up(n_r, MR) * dim
}

/// Length in `f32` of a camera descriptor buffer that [`MatchingLayer::match_in_place`] packs in
/// place: `N_c' C`, with `N_c` rounded up to [`TILE_COLS`].
pub const fn packed_cols_len(n_c: usize, dim: usize) -> usize {
    round_up(n_c, NR) * dim
}

/// Number of `f32` of scratch [`MatchingLayer::match_in_place`] needs: everything
/// [`scratch_f32_len`] counts except the packed projections, which replace the descriptors in
/// their own buffers, plus one staging block of [`TILE_COLS`] descriptors:
/// `2 TILE_COLS C + 2 N_r' + (7 + STRIP_ROWS) N_c' + STRIP_ROWS C` (zero when a side is
/// empty). 313 kB at 3000 x 3000 x 64 (the strip of `S` is 192 kB of it), against 1.85 MB for
/// [`scratch_f32_len`].
pub const fn scratch_f32_len_in_place(n_r: usize, n_c: usize, dim: usize) -> usize {
    if n_r == 0 || n_c == 0 {
        return 0;
    }
    let nrp = round_up(n_r, MR);
    let ncp = round_up(n_c, NR);
    2 * NR * dim + stats_len(nrp, ncp, dim)
}

/// Number of `u32` of index scratch [`MatchingLayer::match_into`] needs: `N_r + N_c'`
/// (`n_c` rounded up to [`TILE_COLS`]; zero when a side is empty).
pub const fn scratch_u32_len(n_r: usize, n_c: usize) -> usize {
    if n_r == 0 || n_c == 0 {
        return 0;
    }
    n_r + round_up(n_c, NR)
}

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

impl Match {
    /// Descriptors 0 and 0 with score 0 (empty storage).
    pub const ZERO: Self = Self {
        r: 0,
        c: 0,
        score: 0.0,
    };
}

/// The matching optimization layer over weights borrowed from the caller (layout in
/// [`weights_len`]).
#[derive(Clone, Copy)]
pub struct MatchingLayer<'a> {
    dim: usize,
    weights: &'a [f32],
    threshold: f32,
    kernel: &'a dyn ScoreKernel,
}

impl core::fmt::Debug for MatchingLayer<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MatchingLayer")
            .field("dim", &self.dim)
            .field("weights", &self.weights.len())
            .field("threshold", &self.threshold)
            .field("kernel", &self.kernel.name())
            .finish()
    }
}

#[cfg(feature = "defmt")]
impl defmt::Format for MatchingLayer<'_> {
    fn format(&self, f: defmt::Formatter<'_>) {
        defmt::write!(
            f,
            "MatchingLayer {{ dim: {}, weights: {}, threshold: {}, kernel: {} }}",
            self.dim,
            self.weights.len(),
            self.threshold,
            self.kernel.name()
        )
    }
}

/// How pass 1 normalises (chosen automatically; forced in tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(test), allow(dead_code))]
enum Normaliser {
    Auto,
    Online,
    /// Tests only: the direct sums or `ScoreOverflow` where `Auto` would run pass 1 again
    /// online, so that a test can tell which pass produced its matches.
    #[cfg(test)]
    DirectOrFail,
}

impl<'a> MatchingLayer<'a> {
    /// Checks the weights (length [`weights_len`]`(dim)`, all finite) and builds the layer with
    /// the [`DEFAULT_THRESHOLD`].
    pub fn new(dim: usize, weights: &'a [f32]) -> Result<Self, MatchError> {
        if dim == 0 {
            return Err(MatchError::ZeroDim);
        }
        // A `C` whose layout length overflows has no valid weight slice.
        let expected = checked_weights_len(dim).unwrap_or(usize::MAX);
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
            kernel: &PortableKernel,
        })
    }

    /// The same layer computing its scores with `kernel` (for example a host's SIMD kernel
    /// for the CPU it runs on) instead of the [`PortableKernel`]. Matches can differ from the
    /// portable kernel's only where `S` rounds differently (fused multiply-adds) and a row or
    /// column maximum is that close to a tie.
    pub fn with_kernel(self, kernel: &'a dyn ScoreKernel) -> Self {
        Self { kernel, ..self }
    }

    /// The name of the kernel that computes the scores.
    pub fn kernel_name(&self) -> &'static str {
        self.kernel.name()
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
        let (dt, rest) = rest.split_at_mut(c * NR);
        let st = Stats::split(rest, nrp, ncp, c);
        let packing = Packing::Separate { d_r, d_c, mr, mc };
        self.assign(packing, (n_r, n_c), dt, st, index_scratch, out, normaliser)
    }

    /// Like [`MatchingLayer::match_into`], but the projected descriptors are packed for the
    /// kernel into the descriptor buffers themselves, which saves `(N_r' + N_c') C` floats of
    /// scratch (1.54 MB at 3000 x 3000 x 64). The results are bit-identical to `match_into`.
    ///
    /// `d_r` holds `n_r` descriptors (`n_r x C`, row-major) in its first `n_r C` values and must
    /// be at least [`packed_rows_len`]`(n_r, C)` long; `d_c` likewise with `n_c` and
    /// [`packed_cols_len`]. Both are overwritten (on return they hold the packed projections
    /// `m_k`, or, on an error, whatever was written before it). `scratch` needs
    /// [`scratch_f32_len_in_place`]`(n_r, n_c, C)` values; `index_scratch` and `out` as for
    /// `match_into`.
    #[allow(clippy::too_many_arguments)] // two sides, each a buffer and a count, and the scratch
    pub fn match_in_place(
        &self,
        d_r: &mut [f32],
        n_r: usize,
        d_c: &mut [f32],
        n_c: usize,
        scratch: &mut [f32],
        index_scratch: &mut [u32],
        out: &mut [Match],
    ) -> Result<usize, MatchError> {
        let c = self.dim;
        for (side, n, len, needed) in [
            (Side::Reflectance, n_r, d_r.len(), packed_rows_len(n_r, c)),
            (Side::Camera, n_c, d_c.len(), packed_cols_len(n_c, c)),
        ] {
            if n > u32::MAX as usize - NR {
                return Err(MatchError::TooManyDescriptors { side });
            }
            if len < needed {
                return Err(MatchError::PackedTooSmall {
                    side,
                    needed,
                    got: len,
                });
            }
        }
        let needed = scratch_f32_len_in_place(n_r, n_c, c);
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
        check_finite(&d_r[..n_r * c], c, Side::Reflectance)?;
        check_finite(&d_c[..n_c * c], c, Side::Camera)?;
        if n_r == 0 || n_c == 0 {
            return Ok(0);
        }

        let nrp = round_up(n_r, MR);
        let ncp = round_up(n_c, NR);
        let (dt, rest) = scratch.split_at_mut(c * NR);
        let (block, rest) = rest.split_at_mut(NR * c);
        let st = Stats::split(rest, nrp, ncp, c);
        let packing = Packing::InPlace {
            mr: &mut d_r[..nrp * c],
            mc: &mut d_c[..ncp * c],
            block,
        };
        let counts = (n_r, n_c);
        self.assign(
            packing,
            counts,
            dt,
            st,
            index_scratch,
            out,
            Normaliser::Auto,
        )
    }

    /// The projections, both passes over them, the mutual check and the scores, run by the
    /// kernel ([`ScoreKernel::assign`]).
    #[allow(clippy::too_many_arguments)] // the inputs, their counts, the scratch and the outputs
    fn assign<'s>(
        &'s self,
        packing: Packing<'s>,
        (n_r, n_c): (usize, usize),
        dt: &'s mut [f32],
        st: Stats<'s>,
        index_scratch: &'s mut [u32],
        out: &'s mut [Match],
        normaliser: Normaliser,
    ) -> Result<usize, MatchError> {
        self.kernel.assign(Assignment {
            threshold: self.threshold,
            kernel: self.kernel,
            sides: [self.side(Side::Reflectance), self.side(Side::Camera)],
            packing,
            dim: self.dim,
            n_r,
            n_c,
            dt,
            st,
            index_scratch,
            out,
            normaliser,
        })
    }
}

/// One side's `(W, b, w_z, b_z)`.
type SideWeights<'a> = (&'a [f32], &'a [f32], &'a [f32], f32);

/// Where the projections are packed: separate scratch, or over the descriptors themselves.
enum Packing<'s> {
    /// `d_r`, `d_c` row-major; `mr`, `mc` the packed outputs.
    Separate {
        d_r: &'s [f32],
        d_c: &'s [f32],
        mr: &'s mut [f32],
        mc: &'s mut [f32],
    },
    /// `mr`, `mc` hold the descriptors row-major in their first `n C` values and receive the
    /// packed projections; `block` stages one group (`TILE_COLS x C`).
    InPlace {
        mr: &'s mut [f32],
        mc: &'s mut [f32],
        block: &'s mut [f32],
    },
}

impl<'s> Packing<'s> {
    /// Writes the matchabilities into `ls_r`, `ls_c` and the packed projections; returns them
    /// with each side's largest squared norm.
    #[inline(always)]
    #[allow(clippy::type_complexity)] // two packed sides and their norms
    fn project(
        self,
        [r, cam]: [SideWeights<'_>; 2],
        (n_r, n_c, c): (usize, usize, usize),
        dt: &mut [f32],
        ls_r: &mut [f32],
        ls_c: &mut [f32],
    ) -> (&'s [f32], &'s [f32], f32, f32) {
        let scale = 1.0 / libm::sqrtf(libm::sqrtf(c as f32));
        match self {
            Packing::Separate { d_r, d_c, mr, mc } => {
                let max_r2 = project(d_r, r.0, r.1, scale, MR, dt, mr);
                matchability(d_r, r.2, r.3, ls_r);
                let max_c2 = project(d_c, cam.0, cam.1, scale, NR, dt, mc);
                matchability(d_c, cam.2, cam.3, ls_c);
                (mr, mc, max_r2, max_c2)
            }
            Packing::InPlace { mr, mc, block } => {
                // Matchabilities first: they read the raw descriptors that packing overwrites.
                matchability(&mr[..n_r * c], r.2, r.3, ls_r);
                let max_r2 = project_in_place(mr, n_r, r.0, r.1, scale, MR, dt, block);
                matchability(&mc[..n_c * c], cam.2, cam.3, ls_c);
                let max_c2 = project_in_place(mc, n_c, cam.0, cam.1, scale, NR, dt, block);
                (mr, mc, max_r2, max_c2)
            }
        }
    }
}

/// The matching layer's work: the projections, both passes over `S`, the mutual check and the
/// scores, ready to run. A [`ScoreKernel`] receives it in [`ScoreKernel::assign`] and calls
/// [`Assignment::run`], which is `#[inline(always)]` down to the innermost loop, so that a
/// kernel that calls it from code compiled for wider vectors (a host's `#[target_feature]`
/// function) gets every step compiled for them. Opaque: only the layer makes one.
pub struct Assignment<'s> {
    threshold: f32,
    kernel: &'s dyn ScoreKernel,
    sides: [SideWeights<'s>; 2],
    packing: Packing<'s>,
    dim: usize,
    n_r: usize,
    n_c: usize,
    dt: &'s mut [f32],
    st: Stats<'s>,
    index_scratch: &'s mut [u32],
    out: &'s mut [Match],
    normaliser: Normaliser,
}

impl Assignment<'_> {
    /// Runs the projections, both passes, the mutual check and the scores; returns the number
    /// of matches written.
    #[inline(always)]
    pub fn run(self) -> Result<usize, MatchError> {
        self.run_with::<PortableExp>()
    }

    /// [`Assignment::run`] with the passes' exponentials from `E` (for example one evaluated
    /// with fused multiply-adds, for a kernel compiled for a CPU that has them).
    #[inline(always)]
    pub fn run_with<E: ExpApprox>(self) -> Result<usize, MatchError> {
        let Assignment {
            threshold,
            kernel,
            sides,
            packing,
            dim,
            n_r,
            n_c,
            dt,
            mut st,
            index_scratch,
            out,
            normaliser,
        } = self;
        let ncp = round_up(n_c, NR);
        let (mr, mc, max_r2, max_c2) =
            packing.project(sides, (n_r, n_c, dim), dt, st.ls_r, st.ls_c);
        let grid = Grid {
            mr,
            mc,
            dim,
            n_r,
            n_c,
        };
        let Stats {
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
        } = &mut st;
        let (row_best, rest) = index_scratch.split_at_mut(n_r);
        let (col_best, _) = rest.split_at_mut(ncp);
        if !(max_r2.is_finite() && max_c2.is_finite()) {
            return Err(MatchError::ScoreOverflow);
        }

        // Pass 1: row and column log-sum-exp, and the column argmax of S + h. Direct first
        // (one exponential per entry), online when a row or column says direct was not exact.
        let mut cols = Columns {
            cmax,
            csum,
            ccomp,
            cbest,
            col_best,
            colbuf,
        };
        let mut direct = normaliser != Normaliser::Online
            && grid.pass1::<E>(kernel, true, lse_r, ls_r, strip, &mut cols);
        if direct {
            for (l, s) in cols.cmax.iter_mut().zip(cols.csum.iter()) {
                *l = libm::logf(*s);
            }
            direct = cols.cmax[..n_c].iter().all(|&v| in_direct_range(v));
        }
        #[cfg(test)]
        if normaliser == Normaliser::DirectOrFail && !direct {
            return Err(MatchError::ScoreOverflow);
        }
        if !direct {
            grid.pass1::<E>(kernel, false, lse_r, ls_r, strip, &mut cols);
            for (m, s) in cols.cmax.iter_mut().zip(cols.csum.iter()) {
                *m += libm::logf(*s);
            }
        }
        let Columns { cmax, col_best, .. } = cols;
        let lse_c: &[f32] = cmax;
        if lse_r[..n_r]
            .iter()
            .chain(&lse_c[..n_c])
            .any(|v| !v.is_finite())
        {
            return Err(MatchError::ScoreOverflow);
        }

        // Pass 2: argmaxes of S + g for the rows some column chose.
        for (j, g) in g_c.iter_mut().enumerate() {
            *g = if j < n_c {
                0.5 * (ls_c[j] - lse_c[j])
            } else {
                f32::NEG_INFINITY
            };
        }
        grid.pass2(kernel, g_c, col_best, row_best, strip, gather);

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
            if score > threshold {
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
    if !d.len().is_multiple_of(c) {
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

/// The first non-finite value of `d` as the row (`C` values each) it lies in. Blocks of 64
/// are tested whole (a branch-free fold, vectorised) and only a failing block is searched:
/// the same first index as a search value by value, at a ninth of the instructions (1.34 ->
/// 0.15 M in the firmware's `worst-prior`).
fn check_finite(d: &[f32], c: usize, side: Side) -> Result<(), MatchError> {
    const BLOCK: usize = 64;
    for (b, block) in d.chunks(BLOCK).enumerate() {
        if !block.iter().fold(false, |bad, v| bad | !v.is_finite()) {
            continue;
        }
        if let Some(p) = block.iter().position(|v| !v.is_finite()) {
            let index = (b * BLOCK + p) / c.max(1);
            return Err(MatchError::NonFiniteDescriptor { side, index });
        }
    }
    Ok(())
}

/// Dot product with 8 lane accumulators (vectorised by the compiler; order fixed).
#[inline(always)]
pub(super) fn dot8(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    // Summed lane by lane, in order: a pairwise tree here makes LLVM lay the lanes out two
    // to a vector, with shuffles in the loop (twice the instructions on x86-64-v3); in order,
    // the loop is one 8-wide multiply and add per chunk.
    let mut s = 0.0;
    for v in acc {
        s += v;
    }
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}
