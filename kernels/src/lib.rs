//! Score kernels for the matching layer ([`eepnet_core::matching::ScoreKernel`]) that use the
//! host CPU's vector units, chosen at run time.
//!
//! The core stays portable and free of `unsafe`: its [`PortableKernel`] is safe Rust that LLVM
//! vectorises for the build's target features, with separate multiplies and adds (Rust never
//! fuses them). This crate holds the code that a host, and only a host, links: an AVX-512 FMA
//! kernel ([`avx512`]) for `x86_64` CPUs that have it, picked by [`best`] after asking the CPU.
//! The kernel computes the same strips of `S` in the same order over `k`; with one rounding per
//! multiply-add instead of two its scores differ from the portable kernel's in the last bits, so
//! matches can differ only at near-ties (`benches/score_kernels.rs` counts them).
//!
//! [`fma_peak_gflops`] measures the core's fused multiply-add peak, so that reports can state a
//! kernel's throughput as a share of it.

#![warn(missing_docs)]

use eepnet_core::matching::{PortableKernel, ScoreKernel};

#[cfg(target_arch = "x86_64")]
pub mod avx512;
#[cfg(target_arch = "x86_64")]
mod fma_exp;
mod peak;

pub use peak::fma_peak_gflops;

/// The fastest kernel this CPU runs: [`avx512::Avx512Kernel`] when the CPU has AVX-512F (and
/// the core was built with its 16-column tile, as every AVX2 or AVX-512 build is), else the
/// core's [`PortableKernel`]. `EEPNET_KERNEL=portable` in the environment forces the portable
/// one (for comparisons).
pub fn best() -> &'static (dyn ScoreKernel + Sync) {
    if std::env::var("EEPNET_KERNEL").is_ok_and(|v| v == "portable") {
        return &PortableKernel;
    }
    #[cfg(target_arch = "x86_64")]
    if let Some(k) = avx512::Avx512Kernel::detect() {
        return k;
    }
    &PortableKernel
}

/// Every kernel this CPU can run, portable first (for benchmarks and tests).
pub fn available() -> Vec<&'static dyn ScoreKernel> {
    let mut all: Vec<&'static dyn ScoreKernel> = vec![&PortableKernel];
    #[cfg(target_arch = "x86_64")]
    if let Some(k) = avx512::Avx512Kernel::detect() {
        all.push(k);
    }
    all
}
