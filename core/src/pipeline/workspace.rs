//! [`Workspace`]: every buffer of every per-frame stage, borrowed from the caller.
//!
//! The caller owns the memory. Firmware declares a [`WorkspaceStorage`] whose capacities are
//! const generics computed from its [`Config`] (heapless style: capacity in the type) and asks it
//! for a [`Workspace`] view; a host may build the same view over `Vec`s with
//! [`Workspace::from_parts`]. Either way every length is checked once, at construction, against
//! the `Config`, and nothing grows afterwards.

use crate::frontend::EdgePixel;
use crate::matching::Match;
use crate::Correspondence;

use super::config::Config;
use super::error::RegisterError;

/// The buffers of a [`Workspace`], each at least as long as its `Config` length.
#[derive(Debug)]
pub struct WorkspaceParts<'a> {
    /// Laser id per point, `max_points`.
    pub laser_ids: &'a mut [u16],
    /// Reflectance (or depth) map, `H x W`; after the front end, the filtered map (CNN input).
    pub map: &'a mut [f32],
    /// Index map, pixel -> point, `H x W`.
    pub index: &'a mut [u32],
    /// Scratch of the wavelet filter and both Sobel passes, [`Config::scratch_len`].
    pub scratch: &'a mut [f32],
    /// Camera crop (red channel, 160 x 512; CNN input).
    pub crop: &'a mut [f32],
    /// Reflectance edge pixels `O_r`, `N_r`.
    pub edges_r: &'a mut [EdgePixel],
    /// Camera edge pixels `O_c`, `N_c`.
    pub edges_c: &'a mut [EdgePixel],
    /// Descriptors `d_r`, [`Config::desc_r_len`] (`N_r x C` plus tile padding; the matching
    /// layer packs its projections into it in place).
    pub desc_r: &'a mut [f32],
    /// Descriptors `d_c`, [`Config::desc_c_len`] (`N_c x C` plus tile padding, packed in
    /// place like `d_r`).
    pub desc_c: &'a mut [f32],
    /// Matching-layer scratch, [`Config::match_scratch_len`].
    pub match_scratch: &'a mut [f32],
    /// Matching-layer index scratch, [`Config::match_index_len`].
    pub match_index: &'a mut [u32],
    /// Matches, `min(N_r, N_c)`.
    pub matches: &'a mut [Match],
    /// 3D-2D correspondences, `min(N_r, N_c)`.
    pub correspondences: &'a mut [Correspondence],
    /// Which match each correspondence came from, `min(N_r, N_c)`.
    pub origin: &'a mut [u32],
    /// RANSAC inlier mask over the correspondences, `min(N_r, N_c)`.
    pub inliers: &'a mut [bool],
}

/// The per-frame working memory of a [`super::Registrar`], as views over caller storage.
#[derive(Debug)]
pub struct Workspace<'a> {
    pub(crate) p: WorkspaceParts<'a>,
    pub(crate) config: Config,
    /// Counts of the last frame, so accessors return only what was written.
    pub(crate) n_edges_r: usize,
    pub(crate) n_edges_c: usize,
    pub(crate) n_matches: usize,
    pub(crate) n_corr: usize,
}

fn check<T>(buf: &[T], needed: usize) -> Result<(), RegisterError> {
    if buf.len() < needed {
        Err(RegisterError::WorkspaceTooSmall {
            needed,
            got: buf.len(),
        })
    } else {
        Ok(())
    }
}

impl<'a> Workspace<'a> {
    /// Checks every buffer against `config` and builds the view.
    pub fn from_parts(config: &Config, p: WorkspaceParts<'a>) -> Result<Self, RegisterError> {
        let (map, crop) = (config.map_len(), config.crop_len());
        let (nr, nc, m) = (
            config.max_reflectance_edges(),
            config.max_camera_edges(),
            config.max_matches(),
        );
        check(p.laser_ids, config.max_points)?;
        check(p.map, map)?;
        check(p.index, map)?;
        check(p.scratch, config.scratch_len())?;
        check(p.crop, crop)?;
        check(p.edges_r, nr)?;
        check(p.edges_c, nc)?;
        check(p.desc_r, config.desc_r_len())?;
        check(p.desc_c, config.desc_c_len())?;
        check(p.match_scratch, config.match_scratch_len())?;
        check(p.match_index, config.match_index_len())?;
        check(p.matches, m)?;
        check(p.correspondences, m)?;
        check(p.origin, m)?;
        check(p.inliers, m)?;
        Ok(Self {
            p,
            config: *config,
            n_edges_r: 0,
            n_edges_c: 0,
            n_matches: 0,
            n_corr: 0,
        })
    }

    /// The configuration the workspace was checked against.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The filtered reflectance map (`H x W`, row-major, 0..255): the CNN's LiDAR input.
    pub fn reflectance_map(&self) -> &[f32] {
        &self.p.map[..self.config.map_len()]
    }

    /// The index map (`H x W`): point index per pixel, `u32::MAX` where empty.
    pub fn index_map(&self) -> &[u32] {
        &self.p.index[..self.config.map_len()]
    }

    /// The camera crop (160 x 512, row-major, red channel 0..255): the CNN's camera input.
    pub fn camera_crop(&self) -> &[f32] {
        &self.p.crop[..self.config.crop_len()]
    }

    /// Reflectance edge pixels `O_r` of the last frame.
    pub fn reflectance_edges(&self) -> &[EdgePixel] {
        &self.p.edges_r[..self.n_edges_r]
    }

    /// Camera edge pixels `O_c` (crop coordinates) of the last frame.
    pub fn camera_edges(&self) -> &[EdgePixel] {
        &self.p.edges_c[..self.n_edges_c]
    }

    /// Matches of the last frame.
    pub fn matches(&self) -> &[Match] {
        &self.p.matches[..self.n_matches]
    }

    /// 3D-2D correspondences of the last frame (LiDAR metres, full-resolution pixels).
    pub fn correspondences(&self) -> &[Correspondence] {
        &self.p.correspondences[..self.n_corr]
    }

    /// The correspondences, writable (to corrupt them in tests or to add external ones).
    pub fn correspondences_mut(&mut self) -> &mut [Correspondence] {
        &mut self.p.correspondences[..self.n_corr]
    }

    /// The match index behind each correspondence.
    pub fn correspondence_origin(&self) -> &[u32] {
        &self.p.origin[..self.n_corr]
    }

    /// RANSAC's inlier mask over [`Workspace::correspondences`].
    pub fn inliers(&self) -> &[bool] {
        &self.p.inliers[..self.n_corr]
    }
}

/// Owned storage for a [`Workspace`] with its capacities in the type, for `static`s.
///
/// The parameters are, in order: points, map pixels, scratch, crop pixels, `N_r`, `N_c`, descriptor
/// floats of each side ([`Config::desc_r_len`], [`Config::desc_c_len`]), matching `f32` scratch, matching `u32` scratch,
/// matches. [`workspace_storage!`](crate::workspace_storage) spells them for a `Config` const.
#[derive(Debug)]
pub struct WorkspaceStorage<
    const P: usize,
    const MAP: usize,
    const SCR: usize,
    const CROP: usize,
    const NR: usize,
    const NC: usize,
    const DR: usize,
    const DC: usize,
    const MSF: usize,
    const MSU: usize,
    const M: usize,
> {
    laser_ids: [u16; P],
    map: [f32; MAP],
    index: [u32; MAP],
    scratch: [f32; SCR],
    crop: [f32; CROP],
    edges_r: [EdgePixel; NR],
    edges_c: [EdgePixel; NC],
    desc_r: [f32; DR],
    desc_c: [f32; DC],
    match_scratch: [f32; MSF],
    match_index: [u32; MSU],
    matches: [Match; M],
    correspondences: [Correspondence; M],
    origin: [u32; M],
    inliers: [bool; M],
}

impl<
        const P: usize,
        const MAP: usize,
        const SCR: usize,
        const CROP: usize,
        const NR: usize,
        const NC: usize,
        const DR: usize,
        const DC: usize,
        const MSF: usize,
        const MSU: usize,
        const M: usize,
    > WorkspaceStorage<P, MAP, SCR, CROP, NR, NC, DR, DC, MSF, MSU, M>
{
    /// Zeroed storage; `const`, so it can initialise a `static`.
    pub const fn new() -> Self {
        const EDGE: EdgePixel = EdgePixel {
            u: 0,
            v: 0,
            response: 0.0,
        };
        const MATCH: Match = Match {
            r: 0,
            c: 0,
            score: 0.0,
        };
        Self {
            laser_ids: [0; P],
            map: [0.0; MAP],
            index: [0; MAP],
            scratch: [0.0; SCR],
            crop: [0.0; CROP],
            edges_r: [EDGE; NR],
            edges_c: [EDGE; NC],
            desc_r: [0.0; DR],
            desc_c: [0.0; DC],
            match_scratch: [0.0; MSF],
            match_index: [0; MSU],
            matches: [MATCH; M],
            correspondences: [Correspondence::new([0.0; 3], [0.0; 2]); M],
            origin: [0; M],
            inliers: [false; M],
        }
    }

    /// A checked [`Workspace`] view of this storage for `config`.
    pub fn workspace(&mut self, config: &Config) -> Result<Workspace<'_>, RegisterError> {
        Workspace::from_parts(
            config,
            WorkspaceParts {
                laser_ids: &mut self.laser_ids,
                map: &mut self.map,
                index: &mut self.index,
                scratch: &mut self.scratch,
                crop: &mut self.crop,
                edges_r: &mut self.edges_r,
                edges_c: &mut self.edges_c,
                desc_r: &mut self.desc_r,
                desc_c: &mut self.desc_c,
                match_scratch: &mut self.match_scratch,
                match_index: &mut self.match_index,
                matches: &mut self.matches,
                correspondences: &mut self.correspondences,
                origin: &mut self.origin,
                inliers: &mut self.inliers,
            },
        )
    }
}

impl<
        const P: usize,
        const MAP: usize,
        const SCR: usize,
        const CROP: usize,
        const NR: usize,
        const NC: usize,
        const DR: usize,
        const DC: usize,
        const MSF: usize,
        const MSU: usize,
        const M: usize,
    > Default for WorkspaceStorage<P, MAP, SCR, CROP, NR, NC, DR, DC, MSF, MSU, M>
{
    fn default() -> Self {
        Self::new()
    }
}

/// The [`WorkspaceStorage`] type for a `Config` constant:
/// `type Storage = eepnet_core::workspace_storage!(CFG);`
#[macro_export]
macro_rules! workspace_storage {
    ($cfg:expr) => {
        $crate::pipeline::WorkspaceStorage<
            { $cfg.max_points },
            { $cfg.map_len() },
            { $cfg.scratch_len() },
            { $cfg.crop_len() },
            { $cfg.max_reflectance_edges() },
            { $cfg.max_camera_edges() },
            { $cfg.desc_r_len() },
            { $cfg.desc_c_len() },
            { $cfg.match_scratch_len() },
            { $cfg.match_index_len() },
            { $cfg.max_matches() },
        >
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frontend::{EdgeConfig, ProjectionConfig};

    const SMALL: Config = Config {
        max_points: 100,
        projection: ProjectionConfig {
            height: 8,
            width: 32,
            rings: 8,
            mode: crate::frontend::MapMode::Reflectance,
        },
        reflectance_edges: EdgeConfig {
            max_pixels: 20,
            ..EdgeConfig::REFLECTANCE
        },
        camera_edges: EdgeConfig {
            max_pixels: 30,
            ..EdgeConfig::CAMERA
        },
        descriptor_dim: 4,
        ..Config::KITTI
    };
    type Small = crate::workspace_storage!(SMALL);
    const _: () = assert!(SMALL.workspace_bytes() < 2 * 1024 * 1024);

    #[test]
    fn storage_sized_by_the_config_builds_a_workspace() {
        extern crate std;
        let mut storage = std::boxed::Box::new(Small::new());
        let ws = storage.workspace(&SMALL).unwrap();
        assert_eq!(ws.reflectance_map().len(), 8 * 32);
        assert_eq!(ws.camera_crop().len(), 160 * 512);
        assert!(ws.matches().is_empty());
        // The same storage is too small for the full KITTI configuration.
        assert!(matches!(
            storage.workspace(&Config::KITTI),
            Err(RegisterError::WorkspaceTooSmall { .. })
        ));
    }

    #[test]
    fn workspace_bytes_match_the_storage_type() {
        // The storage holds exactly the buffers the const fn counts, plus alignment padding
        // between fields.
        const EVEN: Config = Config {
            camera_edges: EdgeConfig {
                max_pixels: 20,
                ..EdgeConfig::CAMERA
            },
            ..SMALL
        };
        type Even = crate::workspace_storage!(EVEN);
        let real = core::mem::size_of::<Even>();
        let counted = EVEN.workspace_bytes();
        assert!(
            real >= counted && real <= counted + 16 * 8,
            "{real} vs {counted}"
        );
        // The production configuration: about 3.4 MB, within the 4 MiB firmware budget (the
        // matcher's tile padding depends slightly on the tile width the build's target
        // features pick).
        let kitti = Config::KITTI.workspace_bytes();
        assert!((3_300_000..=4 * 1024 * 1024).contains(&kitti), "{kitti}");
        assert!(core::mem::size_of::<crate::workspace_storage!(Config::KITTI)>() <= 4 << 20);
    }
}
