//! # eepnet-host
//!
//! Everything of EEPNet-rs that needs an operating system: file formats, generated scenes,
//! evaluation, pictures and the `eepnet` command line. The per-frame algorithms live in
//! `eepnet-core`; this crate only feeds them and reports on them.
//!
//! ## The library, by what it does with a frame
//!
//! 1. [`io`]: frames in and files out. Every dataset layout behind one [`io::dataset::Dataset`]
//!    (KITTI object, odometry and raw, PCD folders, ROS 2 recordings in [`io::ros`]), the KITTI
//!    and PCD formats, and [`io::files`], the bounded reads and atomic writes every reader and
//!    writer goes through.
//! 2. [`run`]: a frame through the core. The CNN ([`run::network`], tract), the heap-backed
//!    [`run::workspace`], one frame registered ([`run::register`]), many frames pooled into one
//!    extrinsic ([`run::calibrate`]), the ground-truth [`run::oracle`] features, and
//!    [`run::record`], which writes one frame's inputs for the firmware simulator.
//! 3. [`report`]: what people read. The paper's evaluation ([`report::eval`]), text and JSON
//!    accounts ([`report::text`]), the registration figure, front-end pictures and the CDF plot.
//! 4. [`training`]: the training set for `train/` (perturbed, preprocessed, labelled `.npz`
//!    shards).
//! 5. [`synth`]: the synthetic world (street scenes, a simulated HDL-64E and camera) and the
//!    generated correspondence sets of the pose benchmarks.
//!
//! [`console`] (the `outln!` / `errln!` that survive a closed stdout) serves them all. The
//! `eepnet` command line is the binary's (`src/cli/`), one module a command, over this library.

pub mod console;
pub mod io;
pub mod report;
pub mod run;
pub mod synth;
pub mod training;
