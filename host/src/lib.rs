//! # eepnet-host
//!
//! Everything of EEPNet-rs that needs an operating system: file formats, generated scenes,
//! evaluation, pictures and the `eepnet` command line. The per-frame algorithms live in
//! `eepnet-core`; this crate only feeds them and reports on them.

pub mod frontend_run;
pub mod kitti;
pub mod oracle;
pub mod picture;
pub mod pnp_scene;
pub mod register;
pub mod report;
pub mod synth;
pub mod workspace;
