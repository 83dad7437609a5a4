//! The simulator's harness (std): everything around the frame that an ECU would not have.
//!
//! - [`alloc`]: the counting global allocator.
//! - [`stack`]: stack painting and high-water marks.
//! - [`recording`]: reading `eepnet record` files into the input statics.
//! - [`scenarios`]: the worst-case suite; [`guided`]: its scenarios of the geometry-first
//!   stages; [`fill`]: their building blocks.
//! - [`measure`]: one frame through the frame loop with simulated pins, measured.

pub mod alloc;
pub mod fill;
pub mod guided;
pub mod measure;
pub mod recording;
pub mod scenarios;
pub mod stack;
