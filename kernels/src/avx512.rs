//! The AVX-512 FMA score kernel.
//!
//! One register tile is two row blocks by three column panels of the core's packing: 8 rows x
//! 48 columns, 24 `zmm` accumulators. Per step of `k` it loads the three 16-column panels'
//! values, broadcasts each of the 8 rows' values and issues 24 fused multiply-adds: enough
//! independent chains for both FMA ports of a Skylake-SP or later core (latency 4, two ports: at
//! least 8 in flight), and fewer loads per multiply-add than the 8 x 32 tile (measured on this
//! project's 2.0 GHz Skylake-SP machine with `examples/strip_loop.rs`, 16-row strips, `N_c` =
//! 3008: 70 GFLOP/s against 52 for 8 x 32). The tiles go column panels outer and row blocks
//! inner, so that a tile's panels stay in L1 while every row block of the strip passes over
//! them. Edges of the strip use the smaller shapes of the same loop.

// Index loops over fixed-size register arrays are the shape that keeps them in registers.
#![allow(clippy::needless_range_loop)]

use core::arch::x86_64::{
    __m512, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps, _mm512_setzero_ps, _mm512_storeu_ps,
};

use eepnet_core::matching::{Assignment, MatchError, ScoreKernel, TILE_COLS, TILE_ROWS};

const MR: usize = TILE_ROWS;
const NR: usize = 16;
/// Row blocks and column panels of the largest register tile: 8 x 48, 24 accumulators.
const RB_MAX: usize = 2;
const PB_MAX: usize = 3;

/// The AVX-512F kernel. Only [`Avx512Kernel::detect`] makes one, after the CPU said it has
/// AVX-512F, VL, BW and DQ (and AVX2, FMA), so its `unsafe` calls of `#[target_feature]` code
/// are sound.
#[derive(Debug)]
pub struct Avx512Kernel {
    _private: (),
}

static KERNEL: Avx512Kernel = Avx512Kernel { _private: () };

impl Avx512Kernel {
    /// The kernel, if this CPU has AVX-512F and the core packs 4-row blocks and 16-column
    /// panels (every build with AVX2 or AVX-512 enabled; the SSE2 baseline packs 8 columns).
    pub fn detect() -> Option<&'static Self> {
        // Every feature `assign` is compiled with (a CPU with AVX-512F alone, as Knights Landing,
        // lacks VL/BW/DQ).
        let cpu = std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512dq")
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma");
        (TILE_COLS == NR && TILE_ROWS == 4 && cpu).then_some(&KERNEL)
    }
}

impl ScoreKernel for Avx512Kernel {
    fn scores(&self, rows: &[f32], cols: &[f32], dim: usize, out: &mut [f32]) {
        // SAFETY: an `Avx512Kernel` exists only after `detect` saw every feature the called
        // functions enable on this CPU.
        unsafe { scores(rows, cols, dim, out) }
    }

    fn name(&self) -> &'static str {
        "avx512"
    }

    fn assign(&self, job: Assignment<'_>) -> Result<usize, MatchError> {
        // SAFETY: as above.
        unsafe { assign(job) }
    }
}

/// The layer's projections and passes, compiled here for AVX-512 (`Assignment::run_with` is
/// inlined down to its innermost loops, so its projections, exponentials, sums and argmaxes use
/// 16-lane registers), with the exponential's multiply-adds fused.
#[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
fn assign(job: Assignment<'_>) -> Result<usize, MatchError> {
    job.run_with::<crate::fma_exp::FmaExp>()
}

/// The strip `out[r * n + j] = S_rj` (layout of [`ScoreKernel`]); writes only what fits.
#[target_feature(enable = "avx512f")]
fn scores(rows: &[f32], cols: &[f32], dim: usize, out: &mut [f32]) {
    if dim == 0 {
        return;
    }
    let n = cols.len() / dim;
    let panels = n / NR;
    let blocks = (rows.len() / (MR * dim)).min(out.len() / (MR * n).max(1));
    if panels == 0 || blocks == 0 || !n.is_multiple_of(NR) {
        return;
    }
    let a = &rows[..blocks * MR * dim];
    let b = &cols[..panels * NR * dim];
    let out = &mut out[..blocks * MR * n];
    // Column panels outer, row blocks inner: a tile's three panels (12 kB at C = 64) stay in L1
    // while every row block of the strip passes over it.
    let mut pb = 0;
    while pb < panels {
        let pbs = (panels - pb).min(PB_MAX);
        let mut rb = 0;
        while rb < blocks {
            let rbs = (blocks - rb).min(RB_MAX);
            let t = Tile { rb, pb, dim, n };
            match (rbs, pbs) {
                (2, 3) => t.run::<2, 3>(a, b, out),
                (2, 2) => t.run::<2, 2>(a, b, out),
                (2, _) => t.run::<2, 1>(a, b, out),
                (_, 3) => t.run::<1, 3>(a, b, out),
                (_, 2) => t.run::<1, 2>(a, b, out),
                _ => t.run::<1, 1>(a, b, out),
            }
            rb += rbs;
        }
        pb += pbs;
    }
}

/// Where a tile sits: first row block, first column panel, `C`, strip width.
struct Tile {
    rb: usize,
    pb: usize,
    dim: usize,
    n: usize,
}

impl Tile {
    /// `RB` row blocks x `PB` panels: `4 RB x 16 PB` scores, accumulated over `k` with FMA.
    /// The caller checked that the blocks, panels and the strip are in bounds.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn run<const RB: usize, const PB: usize>(&self, a: &[f32], b: &[f32], out: &mut [f32]) {
        let (c, n) = (self.dim, self.n);
        let ablk: [&[f32]; RB] =
            core::array::from_fn(|q| &a[(self.rb + q) * MR * c..(self.rb + q + 1) * MR * c]);
        let bpnl: [&[f32]; PB] =
            core::array::from_fn(|p| &b[(self.pb + p) * NR * c..(self.pb + p + 1) * NR * c]);
        let mut acc = [[[_mm512_setzero_ps(); PB]; MR]; RB];
        for k in 0..c {
            let mut vb = [_mm512_setzero_ps(); PB];
            for p in 0..PB {
                let src = &bpnl[p][k * NR..k * NR + NR];
                // SAFETY: `src` holds exactly 16 floats.
                vb[p] = unsafe { _mm512_loadu_ps(src.as_ptr()) };
            }
            for q in 0..RB {
                let ak = &ablk[q][k * MR..k * MR + MR];
                for r in 0..MR {
                    let va = _mm512_set1_ps(ak[r]);
                    for p in 0..PB {
                        acc[q][r][p] = _mm512_fmadd_ps(va, vb[p], acc[q][r][p]);
                    }
                }
            }
        }
        for q in 0..RB {
            for r in 0..MR {
                let row = (self.rb + q) * MR + r;
                for p in 0..PB {
                    let at = row * n + (self.pb + p) * NR;
                    let dst = &mut out[at..at + NR];
                    store(dst, acc[q][r][p]);
                }
            }
        }
    }
}

/// Stores 16 lanes into `dst` (16 floats long).
#[target_feature(enable = "avx512f")]
#[inline]
fn store(dst: &mut [f32], v: __m512) {
    if dst.len() >= NR {
        // SAFETY: `dst` holds at least 16 floats.
        unsafe { _mm512_storeu_ps(dst.as_mut_ptr(), v) }
    }
}
