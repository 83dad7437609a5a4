//! `defmt::Format` for the public types that hold nalgebra values (nalgebra has no `defmt`
//! feature), written by hand in one place, as heapless does.

use defmt::{write, Format, Formatter};

use crate::geometry::Pose;
use crate::pose::epnp::EpnpSolution;
use crate::pose::ransac::RansacOutcome;
use crate::pose::refine::Refined;

impl Format for Pose {
    fn format(&self, f: Formatter<'_>) {
        let m = self.to_row_major_4x4();
        write!(
            f,
            "Pose {{ R: [[{}, {}, {}], [{}, {}, {}], [{}, {}, {}]], t: [{}, {}, {}] }}",
            m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10], m[3], m[7], m[11]
        )
    }
}

impl Format for EpnpSolution {
    fn format(&self, f: Formatter<'_>) {
        write!(
            f,
            "EpnpSolution {{ pose: {}, mean_sq_error_px2: {} }}",
            self.pose, self.mean_sq_error_px2
        )
    }
}

impl Format for RansacOutcome {
    fn format(&self, f: Formatter<'_>) {
        write!(
            f,
            "RansacOutcome {{ pose: {}, inliers: {}, rms_px: {}, iterations: {} }}",
            self.pose, self.inliers, self.rms_px, self.iterations
        )
    }
}

impl Format for Refined {
    fn format(&self, f: Formatter<'_>) {
        write!(
            f,
            "Refined {{ pose: {}, rms_px: {}, iterations: {} }}",
            self.pose, self.rms_px, self.iterations
        )
    }
}
