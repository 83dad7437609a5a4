//! What the commands that run the pipeline share: the feature source, loading a frame with its
//! warnings, and the "no pose" outcome (exit status 2).

use std::path::Path;

use anyhow::{bail, Result};
use clap::ValueEnum;
use eepnet_host::register::FeatureSource;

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

/// The feature source for `features`; `model` is the `--model` path, if given. Loading the
/// network (and refusing a file that is not ONNX or has the wrong shapes) happens here once the
/// network runner is part of the build.
pub fn feature_source(features: Features, model: Option<&Path>) -> Result<FeatureSource> {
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
        Features::Model => bail!(
            "model features are not available in this build (no network runner yet); use --features oracle"
        ),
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
