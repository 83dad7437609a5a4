//! What the commands that run the pipeline share: the feature source, loading a frame with its
//! warnings, and the "no pose" outcome (exit status 2).

use std::path::Path;

use anyhow::{bail, Result};
use clap::ValueEnum;
use eepnet_core::pipeline::Config;
use eepnet_host::network::{default_model_path, Network};
use eepnet_host::register::FeatureSource;
use std::sync::Arc;

/// Where descriptors come from.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum Features {
    /// Ground-truth position codes: checks the pipeline and the calibration, not a network.
    Oracle,
    /// The shipped CNN (ONNX, run by tract), or the one given with `--model`.
    Model,
}

impl Features {
    /// Lower-case name, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Oracle => "oracle",
            Self::Model => "model",
        }
    }
}

/// The feature source for `features`; `model` is the `--model` path, if given; the CNN runs one
/// frame on `cnn_threads` threads (0: one per core). Loading the network (and refusing a file
/// that is not ONNX or has the wrong shapes) happens here, once.
pub fn feature_source(
    features: Features,
    model: Option<&Path>,
    cnn_threads: usize,
) -> Result<FeatureSource> {
    match features {
        Features::Oracle => {
            if let Some(m) = model {
                bail!(
                    "--model {} needs --features model (--features oracle uses no network)",
                    m.display()
                );
            }
            Ok(FeatureSource::Oracle)
        }
        Features::Model => {
            let path = model.map_or_else(default_model_path, Path::to_path_buf);
            let cfg = Config::KITTI;
            let net = Network::load(&path, cfg.projection.height, cfg.projection.width)?
                .with_threads(resolve_threads(cnn_threads));
            anyhow::ensure!(
                net.dim() == cfg.descriptor_dim,
                "{}: {}-d descriptors, the pipeline is built for {}",
                path.display(),
                net.dim(),
                cfg.descriptor_dim
            );
            Ok(FeatureSource::Model(Arc::new(net)))
        }
    }
}

/// `n`, or one per core when `n` is 0.
pub fn resolve_threads(n: usize) -> usize {
    if n > 0 {
        n
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// Registration ran and found no pose: a result, reported on stdout; `main` exits with status 2.
#[derive(Debug)]
pub struct NoPose(pub String);

impl std::fmt::Display for NoPose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "no pose: {}", self.0)
    }
}

impl std::error::Error for NoPose {}
