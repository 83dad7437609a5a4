//! # eepnet-io
//!
//! Frames in, files out: the dataset layouts behind one [`dataset::Dataset`], the file formats
//! (KITTI, PCD, ROS 2 MCAP with CDR messages), and the bounded, atomic file access under them.
//! It needs the core only for its types (`Pose`, the camera model); no CNN, no CLI.
//!
//! - [`dataset`]: KITTI object, odometry and raw, PCD folders, ROS 2 recordings, one `Dataset`.
//! - [`kitti`], [`pcd`], [`ros`]: the formats; [`rgb`]: camera images and the PNG reader.
//! - [`files`]: bounded reads and atomic writes; [`output`]: outputs that never destroy what
//!   they land on (one of the run's inputs, a device, a symlink); [`checks`]: shared checks of
//!   camera models and point fields.
//! - [`matching_input`]: the matching benchmark's recorded descriptors.
//! - [`console`]: `outln!` and `errln!`, which survive a closed stdout.

pub mod checks;
pub mod console;
pub mod dataset;
pub mod files;
pub mod kitti;
pub mod matching_input;
pub mod output;
pub mod pcd;
pub mod rgb;
pub mod ros;
