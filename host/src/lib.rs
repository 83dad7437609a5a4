//! # eepnet-host
//!
//! Everything of EEPNet-rs that needs an operating system and the CNN: running frames through the
//! core, evaluation, calibration, pictures, training data and the `eepnet` command line. The
//! per-frame algorithms live in `eepnet-core`, the file formats in `eepnet-io` and the synthetic
//! world in `eepnet-synth`; this crate feeds the core from them and reports on it.
//!
//! ## The library, by what it does with a frame
//!
//! 1. `eepnet-io` (its own crate): frames in and files out. Every dataset layout behind one
//!    [`eepnet_io::dataset::Dataset`] (KITTI object, odometry and raw, PCD folders, ROS 2
//!    recordings), the KITTI and PCD formats, and the bounded reads and never-destroying writes
//!    every reader and writer goes through.
//! 2. [`run`]: a frame through the core. The CNN ([`run::network`], tract), the heap-backed
//!    [`run::workspace`], one frame registered ([`run::register`]), many frames pooled into one
//!    extrinsic ([`run::calibrate`]), the ground-truth [`run::oracle`] features, and
//!    [`run::record`], which writes one frame's inputs for the firmware simulator.
//! 3. [`report`]: what people read. The paper's evaluation ([`report::eval`]), text and JSON
//!    accounts ([`report::text`]), the registration figure, front-end pictures, the CDF plot and
//!    the statistics that compare synthetic frames with real ones ([`report::frame_stats`]).
//! 4. [`training`]: the training set for `train/` (perturbed, preprocessed, labelled `.npz`
//!    shards).
//! 5. `eepnet-synth` (its own crate): the synthetic world (street scenes, a simulated HDL-64E and
//!    camera) and the generated correspondence sets of the pose benchmarks.
//!
//! `eepnet_io::console` (the `outln!` / `errln!` that survive a closed stdout) serves them all.
//! The `eepnet` command line is the binary's (`src/cli/`), one module a command, over this
//! library.

pub mod report;
pub mod run;
pub mod training;
