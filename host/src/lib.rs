//! # eepnet-host
//!
//! Everything of EEPNet-rs that needs an operating system: file formats, generated scenes,
//! evaluation, pictures and the `eepnet` command line. The per-frame algorithms live in
//! `eepnet-core`; this crate only feeds them and reports on them.

pub mod calibrate;
pub mod cdf_plot;
pub mod console;
pub mod dataset;
pub mod eval;
pub mod figure;
pub mod files;
pub mod font;
pub mod frontend_run;
pub mod kitti;
pub mod network;
pub mod npz;
pub mod oracle;
pub mod pcd;
pub mod picture;
pub mod pnp_scene;
pub mod record;
pub mod register;
pub mod report;
pub mod ros;
pub mod synth;
pub mod trainset;
pub mod workspace;
