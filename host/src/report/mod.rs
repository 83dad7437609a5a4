//! What people read: the paper's evaluation over a dataset, one registration's account in text
//! and JSON, the registration figure, pictures of the front end, the error CDF plot, and the
//! bitmap font they are lettered with, and the statistics that compare synthetic frames with
//! real ones.

pub mod cdf_plot;
pub mod eval;
pub mod figure;
pub mod font;
pub mod frame_stats;
pub mod picture;
pub mod text;
