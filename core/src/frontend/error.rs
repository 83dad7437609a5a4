//! The front end's typed error: one small `Copy` enum shared by every front-end stage, because
//! their failure modes (bad input, bad buffer, bad configuration) are the same few kinds.

use core::fmt;

/// Why a front-end stage (laser ids, projection, wavelet, edges, camera, sampling) refused its
/// input. Every variant carries plain numbers only, so the enum stays `Copy` and loggable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FrontendError {
    /// The input holds no points (or no pixels).
    EmptyInput,
    /// A caller buffer is shorter than the stage needs.
    BufferTooSmall {
        /// Elements needed.
        needed: usize,
        /// Elements given.
        got: usize,
    },
    /// Point `index` has a NaN or infinite coordinate or reflectance.
    NonFinite {
        /// Index of the first offending point.
        index: usize,
    },
    /// Recovery from point order found more rings than the sensor has: the sweep is not
    /// stored ring by ring (shuffled or motion-compensated).
    TooManyRings {
        /// Rings found so far when recovery gave up.
        found: usize,
        /// The sensor's ring count.
        max: usize,
    },
    /// Recovery from point order found fewer than half the sensor's rings (for example a sweep
    /// sorted by azimuth).
    TooFewRings {
        /// Rings found.
        found: usize,
        /// The sensor's ring count.
        max: usize,
    },
    /// The mean elevation of the rows is not monotone (row 0 must be the top beam).
    RingOrder {
        /// First row whose mean elevation breaks the order.
        row: usize,
    },
    /// A laser id (given or recovered) is not below the ring count.
    RingOutOfRange {
        /// Index of the point.
        index: usize,
        /// Its laser id.
        ring: usize,
    },
    /// A size or threshold in the configuration is out of range (zero size, image side not
    /// divisible by `2^levels`, cell too large, ...).
    InvalidConfig,
    /// Two views that must have the same shape do not.
    ShapeMismatch,
    /// The camera image is smaller than the crop after the x0.5 resize.
    ImageTooSmall {
        /// Image width, pixels.
        width: usize,
        /// Image height, pixels.
        height: usize,
    },
    /// A pixel lies outside the image it claims to belong to.
    PixelOutOfBounds {
        /// Index of the pixel in its list.
        index: usize,
    },
    /// No point of the sweep lies in the camera's (cropped) field of view under the given pose.
    NothingInView,
}

impl fmt::Display for FrontendError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FrontendError::EmptyInput => f.write_str("empty input"),
            FrontendError::BufferTooSmall { needed, got } => {
                write!(f, "buffer too small: need {needed}, got {got}")
            }
            FrontendError::NonFinite { index } => write!(f, "point {index} is not finite"),
            FrontendError::TooManyRings { found, max } => write!(
                f,
                "point order gives more than {max} rings ({found} so far): sweep not ring-ordered"
            ),
            FrontendError::TooFewRings { found, max } => write!(
                f,
                "point order gives {found} rings, under half of {max}: sweep not ring-ordered"
            ),
            FrontendError::RingOrder { row } => {
                write!(f, "mean elevation not monotone across rows at row {row}")
            }
            FrontendError::RingOutOfRange { index, ring } => {
                write!(
                    f,
                    "point {index} has laser id {ring}, not below the ring count"
                )
            }
            FrontendError::InvalidConfig => f.write_str("invalid front-end configuration"),
            FrontendError::ShapeMismatch => f.write_str("image shapes do not match"),
            FrontendError::ImageTooSmall { width, height } => {
                write!(f, "camera image {width}x{height} is smaller than the crop")
            }
            FrontendError::PixelOutOfBounds { index } => {
                write!(f, "pixel {index} lies outside its image")
            }
            FrontendError::NothingInView => f.write_str("no point lies in the camera view"),
        }
    }
}

impl core::error::Error for FrontendError {}
