//! `eepnet match-bench`: run the core matching layer on one input set and time it inside the
//! process (used by `bench/matching_vs_numpy.py`).
//!
//! Inputs come from `--input FILE` (the format of `eepnet_io::matching_input`, which
//! `--write-input` and `eepnet register --dump-matching` write) or are generated from `--seed`.
//! Prints one JSON object on stdout.

use eepnet_core::pipeline::Config;
use eepnet_io::outln;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::Args;
use eepnet_core::matching::{
    scratch_f32_len, scratch_u32_len, weights_len, Match, MatchingLayer, PortableKernel, TILE_COLS,
    TILE_ROWS,
};
use serde_json::json;

/// The most descriptors `--n-r` and `--n-c` generate (a score matrix of 256 MiB).
const MAX_DESCRIPTORS: u64 = 8192;

/// Arguments of `eepnet match-bench`.
#[derive(Args, Debug)]
pub struct MatchBenchArgs {
    /// Input file (format in the module doc); without it, inputs are generated from `--seed`.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Write the generated inputs to this file (same format) and still run.
    #[arg(long)]
    pub write_input: Option<PathBuf>,
    /// Seed for generated inputs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Reflectance descriptors to generate, 1 to 8192.
    #[arg(long, default_value_t = Config::KITTI.max_reflectance_edges(),
          value_parser = crate::common::count::<1, MAX_DESCRIPTORS>)]
    pub n_r: usize,
    /// Camera descriptors to generate, 1 to 8192.
    #[arg(long, default_value_t = Config::KITTI.max_camera_edges(),
          value_parser = crate::common::count::<1, MAX_DESCRIPTORS>)]
    pub n_c: usize,
    /// Descriptor width C, 1 to 256.
    #[arg(long, default_value_t = Config::KITTI.descriptor_dim,
          value_parser = crate::common::count::<1, 256>)]
    pub dim: usize,
    /// Gain of the generated weights (uniform with standard deviation gain / sqrt(C)).
    #[arg(long, default_value_t = 3.0)]
    pub gain: f32,
    /// Share of generated camera descriptors that are noisy copies of reflectance ones.
    #[arg(long, default_value_t = 0.5)]
    pub matched_share: f64,
    /// Match threshold on exp(log P) (0 = the authors', 0.1 = LightGlue's).
    #[arg(long, default_value_t = 0.0)]
    pub threshold: f32,
    /// Timed repetitions (after one warm-up run), 1 to 100; the minimum and median are reported.
    /// The worst case (8192 x 8192 descriptors of width 256, 100 repeats) takes minutes.
    #[arg(long, default_value_t = 10, value_parser = crate::common::count::<1, 100>)]
    pub repeats: usize,
    /// Include every match `[r, c, score]` in the JSON.
    #[arg(long)]
    pub emit_matches: bool,
    /// Score kernel: `best` (the fastest this CPU runs: AVX-512 FMA where it has it) or
    /// `portable` (the core's, as on an ECU).
    #[arg(long, value_enum, default_value_t = KernelChoice::Best)]
    pub kernel: KernelChoice,
    /// Also measure this core's FMA peak (about 0.3 s) and report the share of it reached.
    #[arg(long)]
    pub peak: bool,
}

/// Which score kernel `match-bench` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum KernelChoice {
    /// The fastest kernel this CPU runs (`eepnet_kernels::best`).
    Best,
    /// The core's portable kernel.
    Portable,
}

use eepnet_io::matching_input::MatchingInput as Inputs;

type Rng = eepnet_core::rng::SplitMix64;

fn normalise(d: &mut [f32], c: usize) {
    for row in d.chunks_exact_mut(c) {
        let n = row.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
        row.iter_mut().for_each(|v| *v /= n);
    }
}

fn generate(a: &MatchBenchArgs) -> Result<Inputs> {
    let (n_r, n_c, c) = (a.n_r, a.n_c, a.dim);
    if c == 0 {
        bail!("--dim must be positive");
    }
    let mut rng = Rng::new(a.seed);
    let amp = a.gain * (3.0 / c as f32).sqrt();
    let weights = (0..weights_len(c))
        .map(|_| amp * rng.symmetric_f32())
        .collect();
    let mut d_r: Vec<f32> = (0..n_r * c).map(|_| rng.symmetric_f32()).collect();
    normalise(&mut d_r, c);
    let mut d_c: Vec<f32> = (0..n_c * c).map(|_| rng.symmetric_f32()).collect();
    let copies = ((n_c as f64 * a.matched_share.clamp(0.0, 1.0)) as usize).min(n_r);
    for j in 0..copies {
        let i = (j.wrapping_mul(7919) + 13) % n_r.max(1);
        for k in 0..c {
            d_c[j * c + k] = d_r[i * c + k] + 0.1 * rng.symmetric_f32();
        }
    }
    normalise(&mut d_c, c);
    Ok(Inputs {
        n_r,
        n_c,
        dim: c,
        weights,
        d_r,
        d_c,
    })
}

/// Runs `eepnet match-bench`.
pub fn match_bench(a: &MatchBenchArgs) -> Result<()> {
    let x = match &a.input {
        Some(p) => Inputs::read(p)?,
        None => generate(a)?,
    };
    if let Some(p) = &a.write_input {
        x.write(p)?;
    }
    let kernel = match a.kernel {
        KernelChoice::Best => eepnet_kernels::best(),
        KernelChoice::Portable => &PortableKernel,
    };
    let layer = MatchingLayer::new(x.dim, &x.weights)?
        .with_threshold(a.threshold)?
        .with_kernel(kernel);
    let mut scratch = vec![0.0f32; scratch_f32_len(x.n_r, x.n_c, x.dim)];
    let mut index = vec![0u32; scratch_u32_len(x.n_r, x.n_c)];
    let mut out = vec![Match::default(); x.n_r.min(x.n_c)];
    let mut n = layer.match_into(&x.d_r, &x.d_c, &mut scratch, &mut index, &mut out)?;
    let mut ms = Vec::with_capacity(a.repeats);
    for _ in 0..a.repeats.max(1) {
        let t = Instant::now();
        n = layer.match_into(&x.d_r, &x.d_c, &mut scratch, &mut index, &mut out)?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mut sorted = ms.clone();
    sorted.sort_by(f64::total_cmp);
    let min = sorted[0];
    let median = sorted[sorted.len() / 2];
    let flop = 4.0 * x.n_r as f64 * x.n_c as f64 * x.dim as f64;
    let mut j = json!({
        "n_r": x.n_r,
        "n_c": x.n_c,
        "dim": x.dim,
        "threshold": a.threshold,
        "matches": n,
        "repeats": ms.len(),
        "ms_min": min,
        "ms_median": median,
        "ms_all": ms,
        "gflops_at_min": flop / (min * 1e6),
        "tile": [TILE_ROWS, TILE_COLS],
        "scratch_bytes": 4 * (scratch.len() + index.len()),
        "target_features": target_features(),
        "kernel": layer.kernel_name(),
    });
    if a.peak {
        let peak = eepnet_kernels::fma_peak_gflops(300);
        j["fma_peak_gflops"] = json!(peak);
        j["share_of_peak"] = json!(peak.map(|p| flop / (min * 1e6) / p));
    }
    if a.emit_matches {
        j["pairs"] = out[..n]
            .iter()
            .map(|m| json!([m.r, m.c, m.score]))
            .collect::<Vec<_>>()
            .into();
    }
    outln!("{j}")?;
    Ok(())
}

/// The vector extensions this binary was compiled for (not what the CPU offers).
fn target_features() -> Vec<&'static str> {
    let mut f = vec!["sse2"];
    if cfg!(target_feature = "avx2") {
        f.push("avx2");
    }
    if cfg!(target_feature = "fma") {
        f.push("fma");
    }
    if cfg!(target_feature = "avx512f") {
        f.push("avx512f");
    }
    f
}
