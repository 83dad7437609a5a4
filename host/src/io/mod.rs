//! Frames in, files out: the dataset layouts behind one [`dataset::Dataset`], the file formats
//! (KITTI, PCD, ROS 2 MCAP with CDR messages), and the bounded, atomic file access under them.

pub mod checks;
pub mod dataset;
pub mod files;
pub mod kitti;
pub mod matching_input;
pub mod output;
pub mod pcd;
pub mod ros;
