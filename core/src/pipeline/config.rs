//! The whole-frame configuration, and the buffer sizes it implies.
//!
//! Every buffer of the pipeline has a length that is a `const fn` of [`Config`], so firmware can
//! size a `static` workspace at compile time and assert it against a budget:
//!
//! ```
//! use eepnet_core::pipeline::Config;
//! const CFG: Config = Config::KITTI;
//! const _: () = assert!(CFG.workspace_bytes() <= 4 * 1024 * 1024);
//! ```

use super::buffers::{WorkspaceBuffers, WorkspaceLengths};
use super::{ConfigField, RegisterError};
use crate::frontend::{
    CropConfig, EdgeConfig, LaserIdConfig, ProjectionConfig, WaveletConfig, WindowConfig,
};
use crate::matching::{self, DEFAULT_THRESHOLD};
use crate::pose::ransac::RansacConfig;
use crate::prior::{level_points, PriorConfig};

/// Everything that decides what the pipeline does and how much memory it needs.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Config {
    /// Most points a sweep may hold (KITTI sweeps hold about 120 k).
    pub max_points: usize,
    /// Laser-id source and sensor ring count.
    pub laser_ids: LaserIdConfig,
    /// Map size and content (64 x 1024 reflectance by default).
    pub projection: ProjectionConfig,
    /// The wavelet filter on the map.
    pub wavelet: WaveletConfig,
    /// The camera crop the CNN sees (160 x 512 in the paper).
    pub crop: CropConfig,
    /// Edge pixels of the reflectance map (`T = 50`, `N_r = 3000`).
    pub reflectance_edges: EdgeConfig,
    /// Edge pixels of the camera crop (`T = 80`, `N_c = 3000`).
    pub camera_edges: EdgeConfig,
    /// The azimuth window of the map the camera sees (used by callers that run the window
    /// stage, [`super::Registrar::window`]).
    pub window: WindowConfig,
    /// Descriptor width `C` (64).
    pub descriptor_dim: usize,
    /// Threshold on `exp(log P)` for a match (0, the authors' choice).
    pub match_threshold: f32,
    /// Pose estimation.
    pub ransac: RansacConfig,
    /// The rig prior: azimuth search, prior pose, and the choice between it and the matching
    /// pose ([`PriorConfig::OFF`]: the paper's pipeline).
    pub prior: PriorConfig,
}

impl Config {
    /// The paper's configuration for KITTI (HDL-64E, 64 x 1024 map, 3000 + 3000 edge pixels,
    /// 160 x 512 camera crop, C = 64, 6 px RANSAC threshold), with room for 150 000 points, and
    /// the rig prior off: the paper's pipeline ([`Config::KITTI_GEOMETRY`] turns the
    /// geometry-first stages on).
    pub const KITTI: Self = Self {
        max_points: 150_000,
        laser_ids: LaserIdConfig::HDL64,
        projection: ProjectionConfig::KITTI,
        wavelet: WaveletConfig::PAPER,
        crop: CropConfig::PAPER,
        reflectance_edges: EdgeConfig::REFLECTANCE,
        camera_edges: EdgeConfig::CAMERA,
        window: WindowConfig::KITTI,
        descriptor_dim: 64,
        match_threshold: DEFAULT_THRESHOLD,
        ransac: RansacConfig::PAPER,
        prior: PriorConfig::OFF,
    };

    /// [`Config::KITTI`] with the geometry-first stages on ([`PriorConfig::LEVEL`]: azimuth
    /// search, prior pose, guided matching in corridors, dense matching too when the azimuth is
    /// unsure, selection) and RANSAC capped at 500 iterations ([`RansacConfig::GUIDED`]): what
    /// the `eepnet` commands run by default.
    pub const KITTI_GEOMETRY: Self = Self {
        prior: PriorConfig::LEVEL,
        ransac: RansacConfig::GUIDED,
        ..Self::KITTI
    };

    /// Most points a configuration may hold (4 Mi; a 128-beam sweep holds about 2.6 M).
    pub const MAX_POINTS: usize = 1 << 22;
    /// Longest side of the map or the crop, pixels (4096).
    pub const MAX_SIDE: usize = 1 << 12;
    /// Most edge pixels a side (65536; pixel coordinates are `u16`).
    pub const MAX_EDGES: usize = 1 << 16;
    /// Widest descriptor `C` (256; the paper's is 64).
    pub const MAX_DESCRIPTOR_DIM: usize = 256;

    /// Checks every setting a stage would otherwise refuse only when it runs, and names the
    /// first one out of range ([`RegisterError::InvalidConfig`] with its [`ConfigField`]):
    /// every size from 1 to its ceiling ([`Config::MAX_POINTS`], [`Config::MAX_SIDE`],
    /// [`Config::MAX_EDGES`], [`Config::MAX_DESCRIPTOR_DIM`]: then no buffer length overflows
    /// `usize` even on a 32-bit target), the window (width within the map, edge budget within
    /// `N_r`, confidence 0 to 1), a finite match threshold, the rig prior
    /// ([`crate::prior::PriorConfig::is_valid`]), and the pose stage's settings
    /// ([`RansacConfig::first_invalid`]). [`super::Registrar::new`]
    /// calls it, so C and firmware callers get the same checks as the CLI.
    pub fn validate(&self) -> Result<(), RegisterError> {
        use ConfigField as F;
        let sizes = [
            (self.max_points, Self::MAX_POINTS, F::MaxPoints),
            (self.projection.height, Self::MAX_SIDE, F::MapHeight),
            (self.projection.width, Self::MAX_SIDE, F::MapWidth),
            (self.crop.height, Self::MAX_SIDE, F::CropHeight),
            (self.crop.width, Self::MAX_SIDE, F::CropWidth),
            (
                self.reflectance_edges.max_pixels,
                Self::MAX_EDGES,
                F::ReflectanceEdges,
            ),
            (
                self.camera_edges.max_pixels,
                Self::MAX_EDGES,
                F::CameraEdges,
            ),
            (
                self.descriptor_dim,
                Self::MAX_DESCRIPTOR_DIM,
                F::DescriptorDim,
            ),
            (self.window.width, self.projection.width, F::WindowWidth),
            (
                self.window.max_edges,
                self.reflectance_edges.max_pixels,
                F::WindowEdges,
            ),
        ];
        // In order: the window's bounds are other sizes, checked before them.
        for (v, max, field) in sizes {
            if v == 0 || v > max {
                return Err(RegisterError::InvalidConfig(field));
            }
        }
        if !(0.0..=1.0).contains(&self.window.min_confidence) {
            return Err(RegisterError::InvalidConfig(F::WindowMinConfidence));
        }
        if !self.match_threshold.is_finite() {
            return Err(RegisterError::InvalidConfig(F::MatchThreshold));
        }
        if let Some(s) = self.ransac.first_invalid() {
            return Err(RegisterError::InvalidConfig(F::Ransac(s)));
        }
        match self.prior.first_invalid() {
            Some(s) => Err(RegisterError::InvalidConfig(F::Prior(s))),
            None => Ok(()),
        }
    }

    /// Pixels of the reflectance map, `H x W`.
    pub const fn map_len(&self) -> usize {
        self.projection.height * self.projection.width
    }

    /// Pixels of the camera crop, `height x width` (`160 x 512`).
    pub const fn crop_len(&self) -> usize {
        self.crop.pixels()
    }

    /// Shared scratch of the wavelet filter and both Sobel passes: `max(H x W, crop pixels)`.
    pub const fn scratch_len(&self) -> usize {
        let (m, c) = (self.map_len(), self.crop_len());
        if m > c {
            m
        } else {
            c
        }
    }

    /// `N_r`, the most reflectance edge pixels.
    pub const fn max_reflectance_edges(&self) -> usize {
        self.reflectance_edges.max_pixels
    }

    /// `N_c`, the most camera edge pixels.
    pub const fn max_camera_edges(&self) -> usize {
        self.camera_edges.max_pixels
    }

    /// The most matches: `min(N_r, N_c)`.
    pub const fn max_matches(&self) -> usize {
        let (r, c) = (self.max_reflectance_edges(), self.max_camera_edges());
        if r < c {
            r
        } else {
            c
        }
    }

    /// Room for one back-end run's matches, correspondences and inlier mask beside the
    /// workspace's own: `min(N_r, N_c)` when a frame can test more than one hypothesis (the
    /// prior on, with `prior.hypotheses` above 1 or dense matching beside the guided one), so
    /// that the leading one's results survive the next run; else 0.
    pub const fn kept_len(&self) -> usize {
        let p = &self.prior;
        if p.enabled && (p.hypotheses > 1 || p.dense_when_weak) {
            self.max_matches()
        } else {
            0
        }
    }

    /// `f32` of the reflectance descriptor buffer `d_r`: `N_r x C`, `N_r` rounded up to the
    /// matcher's tile rows, because the matching layer packs its projections into it in place.
    pub const fn desc_r_len(&self) -> usize {
        matching::packed_rows_len(self.max_reflectance_edges(), self.descriptor_dim)
    }

    /// `f32` of the camera descriptor buffer `d_c`: `N_c x C`, `N_c` rounded up to the
    /// matcher's tile columns (packed in place like `d_r`).
    pub const fn desc_c_len(&self) -> usize {
        matching::packed_cols_len(self.max_camera_edges(), self.descriptor_dim)
    }

    /// `f32` scratch the matching layer needs beside the descriptor buffers it packs in place
    /// ([`matching::scratch_f32_len_in_place`]), or the corridors' statistics
    /// ([`matching::corridor_f32_len`]), or the azimuth search's packed points
    /// ([`level_points::xyz_len`], before matching runs), the largest.
    pub const fn match_scratch_len(&self) -> usize {
        self.match_f32_len()
    }

    /// `u32` scratch the matching layer needs: the dense layer's or the corridors', or the
    /// azimuth search's column index ([`level_points::column_index_len`], before matching
    /// runs), the largest.
    pub const fn match_index_len(&self) -> usize {
        let (r, c) = (self.max_reflectance_edges(), self.max_camera_edges());
        let (dense, guided) = (
            matching::scratch_u32_len(r, c),
            matching::corridor_u32_len(r, c),
        );
        max3(
            dense,
            guided,
            level_points::column_index_len(self.projection.width),
        )
    }

    /// `f32` scratch of the matching layer: the dense layer's (in place) or the corridors',
    /// the larger.
    const fn match_f32_len(&self) -> usize {
        let (r, c) = (self.max_reflectance_edges(), self.max_camera_edges());
        let dense = matching::scratch_f32_len_in_place(r, c, self.descriptor_dim);
        let guided = matching::corridor_f32_len(r, c, self.descriptor_dim);
        max3(dense, guided, level_points::xyz_len(r))
    }

    /// Bytes of every buffer of a [`super::Workspace`] for this configuration (alignment
    /// padding between the buffers of a `static` storage not included; it is at most a few
    /// bytes per buffer): [`WorkspaceLengths::bytes`] of [`Config::workspace_lengths`].
    pub const fn workspace_bytes(&self) -> usize {
        self.workspace_lengths().bytes()
    }
}

/// Expands the length column of the workspace's table into [`Config::workspace_lengths`].
macro_rules! lengths {
    ([] $( $(#[$doc:meta])* $name:ident / $cap:ident : $ty:ty = $zero:expr, |$c:ident| $len:expr; )*) => {
        impl Config {
            /// Length in elements of every buffer of a [`super::Workspace`] for this
            /// configuration (the length column of [`workspace_table!`](crate::workspace_table)).
            pub const fn workspace_lengths(&self) -> WorkspaceLengths {
                WorkspaceBuffers { $( $name: { let $c = self; $len }, )* }
            }
        }
    };
}

crate::workspace_table!(lengths);

impl Default for Config {
    fn default() -> Self {
        Self::KITTI
    }
}

/// The largest of three lengths (`const`: the workspace's lengths are).
const fn max3(a: usize, b: usize, c: usize) -> usize {
    let ab = if a > b { a } else { b };
    if ab > c {
        ab
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::pose::ransac::RansacSetting;
    use crate::pose::sampler::Sampling;
    use crate::prior::PriorSetting;

    fn refused(f: impl FnOnce(&mut Config)) -> Option<ConfigField> {
        let mut c = Config::KITTI;
        f(&mut c);
        match c.validate() {
            Err(RegisterError::InvalidConfig(field)) => Some(field),
            _ => None,
        }
    }

    #[test]
    fn each_setting_out_of_range_is_named() {
        use ConfigField as F;
        assert_eq!(Config::KITTI.validate(), Ok(()));
        assert_eq!(refused(|c| c.max_points = 0), Some(F::MaxPoints));
        assert_eq!(refused(|c| c.projection.width = 5000), Some(F::MapWidth));
        assert_eq!(refused(|c| c.crop.height = 0), Some(F::CropHeight));
        assert_eq!(refused(|c| c.descriptor_dim = 257), Some(F::DescriptorDim));
        assert_eq!(refused(|c| c.window.width = 1025), Some(F::WindowWidth));
        assert_eq!(refused(|c| c.window.width = 0), Some(F::WindowWidth));
        assert_eq!(refused(|c| c.window.max_edges = 3001), Some(F::WindowEdges));
        assert_eq!(
            refused(|c| c.window.min_confidence = f32::NAN),
            Some(F::WindowMinConfidence)
        );
        assert_eq!(
            refused(|c| c.match_threshold = f32::INFINITY),
            Some(F::MatchThreshold)
        );
        assert_eq!(
            refused(|c| c.prior.corridor_px = 65.0),
            Some(F::Prior(PriorSetting::CorridorRadius))
        );
        assert_eq!(
            refused(|c| c.prior.fine_step_deg = 1.0),
            Some(F::Prior(PriorSetting::FineStep))
        );
        for pairs in [0, 1023, (1 << 20) + 1] {
            assert_eq!(
                refused(|c| c.prior.corridor_pairs = pairs),
                Some(F::Prior(PriorSetting::CorridorPairs)),
                "{pairs}"
            );
        }
        assert_eq!(refused(|c| c.prior.corridor_pairs = 1024), None);
        assert_eq!(refused(|c| c.prior.corridor_pairs = 1 << 20), None);
        // The per-frame bounds of issue 26.
        fn prior(f: impl FnOnce(&mut Config)) -> Option<&'static str> {
            refused(f).map(|field| field.path().1)
        }
        assert_eq!(prior(|c| c.prior.corridor_rows = 63), Some("corridor_rows"));
        assert_eq!(
            prior(|c| c.prior.alternative_iterations = 0),
            Some("alternative_iterations")
        );
        assert_eq!(
            prior(|c| c.prior.alternative_pairs = 1023),
            Some("alternative_pairs")
        );
        for step in [0.0, 10.5, f32::NAN] {
            assert_eq!(
                prior(|c| c.prior.full_circle_step_deg = step),
                Some("full_circle_step_deg"),
                "{step}"
            );
        }
        // Below the coarse step is allowed: the scan runs at the coarse step then.
        assert_eq!(refused(|c| c.prior.full_circle_step_deg = 0.1), None);
        assert_eq!(
            refused(|c| c.ransac.sample_size = 3),
            Some(F::Ransac(RansacSetting::SampleSize))
        );
        assert_eq!(
            refused(|c| c.ransac.sampling = Sampling::Prosac { growth_samples: 0 }),
            Some(F::Ransac(RansacSetting::Sampling))
        );
        // Every code is distinct.
        let mut codes: std::vec::Vec<u32> = PriorSetting::ALL
            .iter()
            .map(|&s| F::Prior(s).code())
            .chain(RansacSetting::ALL.iter().map(|&s| F::Ransac(s).code()))
            .chain((1..=12).map(|c| c as u32))
            .collect();
        let n = codes.len();
        codes.sort_unstable();
        codes.dedup();
        assert_eq!(codes.len(), n);
        // The window's bound follows the map it is a window of.
        assert_eq!(
            refused(|c| {
                c.projection.width = 2048;
                c.window.width = 1025;
            }),
            None
        );
    }
}
