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
//! compiled for (AVX2 / AVX-512 or the SSE2 baseline). The results do not depend on it beyond
//! f32 rounding of the sums.
//!
//! ## Vectorisation, target features and speed
//!
//! No `unsafe`, no intrinsics: the kernel is written over fixed-size arrays so that LLVM
//! autovectorises it for whatever the build enables. The default `x86_64` target is SSE2 only
//! (4 lanes, no FMA; tile 4 x 8); with AVX2 (`-C target-cpu=x86-64-v3`) or AVX-512
//! (`x86-64-v4`, `native`) the tile is 4 x 16. Rust never contracts `a * b + c` into an FMA
//! and `core` has no vectorisable `mul_add`, so the kernel issues separate multiplies and adds on
//! every target, which halves the attainable peak. Measured at 3000 x 3000 x 64 on one core of
//! a 2.4 GHz Xeon (Emerald Rapids), see `benches/matching.rs`: about 200 ms with the default
//! SSE2 target (about 11 GFLOP/s of a 19 GFLOP/s no-FMA SSE2 peak) and about 82 ms with AVX2 or
//! AVX-512 enabled (about 28 GFLOP/s of a 38 GFLOP/s no-FMA 256-bit peak; LLVM prefers 256-bit
//! vectors on this core). The remaining gap to the kernel peak is the per-entry exponential of
//! pass 1 and the compare-and-select of pass 2.

// Index loops over fixed-size arrays are the shape LLVM's SLP vectoriser turns into lanes.
#![allow(clippy::needless_range_loop)]

use core::fmt;

/// Match threshold of the EEPNet authors: keep every mutual nearest neighbour (`exp(log P) > 0`).
pub const DEFAULT_THRESHOLD: f32 = 0.0;

/// LightGlue's default match threshold on `exp(log P)`, the documented alternative.
pub const LIGHTGLUE_THRESHOLD: f32 = 0.1;

/// Bound on `max |S_ij|` under which pass 1 uses one exponential per entry without a running
/// maximum: `exp(+-40)` stays within `[4e-18, 3e17]`, so sums of up to `2^32` entries neither
/// overflow f32 nor drop the row or column maximum into subnormals.
pub const DIRECT_EXP_BOUND: f32 = 40.0;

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

const fn side_len(dim: usize) -> usize {
    dim * dim + 2 * dim + 1
}

const fn round_up(n: usize, m: usize) -> usize {
    n.div_ceil(m) * m
}

/// Number of `f32` of scratch [`MatchingLayer::match_into`] needs for `n_r` reflectance and
/// `n_c` camera descriptors of width `dim`:
/// `(N_r' + N_c') C + C^2 + C + 3 N_r' + 6 N_c'`, where `N_r'` and `N_c'` are `n_r` and `n_c` rounded up to
/// [`TILE_ROWS`] and [`TILE_COLS`] (zero when a side is empty). Linear in `N_r + N_c`; about
/// 1.6 MB at 3000 x 3000 x 64.
pub const fn scratch_f32_len(n_r: usize, n_c: usize, dim: usize) -> usize {
    if n_r == 0 || n_c == 0 {
        return 0;
    }
    let nrp = round_up(n_r, MR);
    let ncp = round_up(n_c, NR);
    (nrp + ncp) * dim + dim * dim + dim + 3 * nrp + 6 * ncp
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
/// `C^2 + C + TILE_COLS C + 3 N_r' + 6 N_c'` (zero when a side is empty). About 129 kB at
/// 3000 x 3000 x 64, against 1.66 MB for [`scratch_f32_len`].
pub const fn scratch_f32_len_in_place(n_r: usize, n_c: usize, dim: usize) -> usize {
    if n_r == 0 || n_c == 0 {
        return 0;
    }
    let nrp = round_up(n_r, MR);
    let ncp = round_up(n_c, NR);
    dim * dim + dim + NR * dim + 3 * nrp + 6 * ncp
}

/// Number of `u32` of index scratch [`MatchingLayer::match_into`] needs: `N_r + N_c'`
/// (`n_c` rounded up to [`TILE_COLS`]; zero when a side is empty).
pub const fn scratch_u32_len(n_r: usize, n_c: usize) -> usize {
    if n_r == 0 || n_c == 0 {
        return 0;
    }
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
    /// A descriptor buffer of [`MatchingLayer::match_in_place`] is shorter than its packed
    /// length ([`packed_rows_len`] or [`packed_cols_len`]).
    PackedTooSmall {
        /// Which side.
        side: Side,
        /// Length needed, in `f32`.
        needed: usize,
        /// Length given.
        got: usize,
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
                write!(
                    f,
                    "{side} descriptors: length {len} is not a multiple of {dim}"
                )
            }
            MatchError::TooManyDescriptors { side } => {
                write!(f, "{side} descriptors: more than u32::MAX")
            }
            MatchError::NonFiniteDescriptor { side, index } => {
                write!(f, "{side} descriptor {index} is not finite")
            }
            MatchError::PackedTooSmall { side, needed, got } => {
                write!(
                    f,
                    "{side} descriptor buffer too small to pack: need {needed} f32, got {got}"
                )
            }
            MatchError::ScratchTooSmall { needed, got } => {
                write!(
                    f,
                    "matching scratch too small: need {needed} f32, got {got}"
                )
            }
            MatchError::IndexScratchTooSmall { needed, got } => {
                write!(
                    f,
                    "matching index scratch too small: need {needed} u32, got {got}"
                )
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
#[cfg_attr(not(test), allow(dead_code))]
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
        let (wt, rest) = rest.split_at_mut(c * c);
        let (row, rest) = rest.split_at_mut(c);
        let mut st = Stats::split(rest, nrp, ncp);

        // Projections (packed for the kernel) and matchabilities.
        let scale = 1.0 / libm::sqrtf(libm::sqrtf(c as f32));
        let (w, b, wz, bz) = self.side(Side::Reflectance);
        let max_r2 = project(d_r, w, b, scale, MR, wt, row, mr);
        matchability(d_r, wz, bz, st.ls_r);
        let (w, b, wz, bz) = self.side(Side::Camera);
        let max_c2 = project(d_c, w, b, scale, NR, wt, row, mc);
        matchability(d_c, wz, bz, st.ls_c);
        let grid = Grid {
            mr,
            mc,
            dim: c,
            n_r,
            n_c,
        };
        self.assign(
            &grid,
            max_r2,
            max_c2,
            &mut st,
            index_scratch,
            out,
            normaliser,
        )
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
        let (wt, rest) = scratch.split_at_mut(c * c);
        let (row, rest) = rest.split_at_mut(c);
        let (block, rest) = rest.split_at_mut(NR * c);
        let mut st = Stats::split(rest, nrp, ncp);

        // Matchabilities first: they read the raw descriptors that packing overwrites.
        let scale = 1.0 / libm::sqrtf(libm::sqrtf(c as f32));
        let (w, b, wz, bz) = self.side(Side::Reflectance);
        matchability(&d_r[..n_r * c], wz, bz, st.ls_r);
        let mr = &mut d_r[..nrp * c];
        let max_r2 = project_in_place(mr, n_r, w, b, scale, MR, wt, row, block);
        let (w, b, wz, bz) = self.side(Side::Camera);
        matchability(&d_c[..n_c * c], wz, bz, st.ls_c);
        let mc = &mut d_c[..ncp * c];
        let max_c2 = project_in_place(mc, n_c, w, b, scale, NR, wt, row, block);
        let grid = Grid {
            mr,
            mc,
            dim: c,
            n_r,
            n_c,
        };
        self.assign(
            &grid,
            max_r2,
            max_c2,
            &mut st,
            index_scratch,
            out,
            Normaliser::Auto,
        )
    }

    /// Both passes over the packed projections, the mutual check and the scores.
    #[allow(clippy::too_many_arguments)] // the grid, its statistics and the outputs
    fn assign(
        &self,
        grid: &Grid<'_>,
        max_r2: f32,
        max_c2: f32,
        st: &mut Stats<'_>,
        index_scratch: &mut [u32],
        out: &mut [Match],
        normaliser: Normaliser,
    ) -> Result<usize, MatchError> {
        let (n_r, n_c) = (grid.n_r, grid.n_c);
        let ncp = round_up(n_c, NR);
        let Stats {
            lse_r,
            ls_r,
            h_r,
            cmax,
            csum,
            ccomp,
            ls_c,
            g_c,
            cbest,
        } = st;
        let (row_best, rest) = index_scratch.split_at_mut(n_r);
        let (col_best, _) = rest.split_at_mut(ncp);
        if !(max_r2.is_finite() && max_c2.is_finite()) {
            return Err(MatchError::ScoreOverflow);
        }

        // Pass 1: row and column log-sum-exp.
        let bound = libm::sqrtf(max_r2) * libm::sqrtf(max_c2);
        let direct = normaliser == Normaliser::Auto && bound <= DIRECT_EXP_BOUND;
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
        if lse_r[..n_r]
            .iter()
            .chain(&lse_c[..n_c])
            .any(|v| !v.is_finite())
        {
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
    #[allow(clippy::manual_is_multiple_of)] // is_multiple_of needs Rust 1.87; MSRV is 1.80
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
        Some(p) => Err(MatchError::NonFiniteDescriptor { side, index: p / c }),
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

/// The per-row and per-column statistics of both passes, carved from the `f32` scratch.
struct Stats<'s> {
    lse_r: &'s mut [f32],
    ls_r: &'s mut [f32],
    h_r: &'s mut [f32],
    cmax: &'s mut [f32],
    csum: &'s mut [f32],
    ccomp: &'s mut [f32],
    ls_c: &'s mut [f32],
    g_c: &'s mut [f32],
    cbest: &'s mut [f32],
}

impl<'s> Stats<'s> {
    /// `3 nrp + 6 ncp` values from the front of `rest` (the caller checked the length).
    fn split(rest: &'s mut [f32], nrp: usize, ncp: usize) -> Self {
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

/// `W^T` of a `C x C` row-major `w` into `wt`.
fn transpose_into(w: &[f32], c: usize, wt: &mut [f32]) {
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
fn project_one(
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
fn project_in_place(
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
fn project(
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
fn axpy(y: &mut [f32], x: f32, a: &[f32]) {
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
        + 0.5;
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

#[cfg(test)]
mod tests {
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
        // Gain 40 makes |S| reach hundreds: the direct path is not allowed and the online
        // normaliser runs for Auto too.
        let mut rng = Rng::new(2);
        let c = 32;
        let w = weights(&mut rng, c, 40.0);
        let layer = MatchingLayer::new(c, &w).unwrap();
        let (d_r, d_c) = descriptors(&mut rng, 45, 70, c);
        assert!(assert_same(&layer, &w, &d_r, &d_c) > 5);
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
}
