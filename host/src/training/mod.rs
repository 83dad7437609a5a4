//! The training data that `train/` reads: frames under the paper's seeded perturbation, through
//! the core front end, into `.npz` shards ([`trainset`]), written by the minimal [`npz`] writer.

pub mod npz;
pub mod trainset;
