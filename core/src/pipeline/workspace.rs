//! [`Workspace`]: every buffer of every per-frame stage, borrowed from the caller.
//!
//! The caller owns the memory. Firmware declares a [`WorkspaceStorage`] whose capacities are
//! const generics computed from its [`Config`] (heapless style: capacity in the type) and asks it
//! for a [`Workspace`] view; a host may build the same view over `Vec`s with
//! [`Workspace::from_parts`]. Both borrow their fields with one macro,
//! [`workspace_parts!`](crate::workspace_parts), so the list of buffers is spelled once for every
//! owned storage. Either way every length is checked once, at construction, against the
//! `Config`, and nothing grows afterwards.

use crate::frontend::EdgePixel;
use crate::matching::Match;
use crate::Correspondence;

use super::config::Config;
use super::error::RegisterError;
use super::registrar::{FrontEnd, PriorOutcome, WindowOutcome};

/// The buffers of a [`Workspace`], each at least as long as its `Config` length
/// ([`Config::workspace_lengths`]); the fields are those of [`WorkspaceBuffers`], documented there.
#[derive(Debug)]
pub struct WorkspaceParts<'a> {
    /// [`WorkspaceBuffers::laser_ids`].
    pub laser_ids: &'a mut [u16],
    /// [`WorkspaceBuffers::map`].
    pub map: &'a mut [f32],
    /// [`WorkspaceBuffers::index`].
    pub index: &'a mut [u32],
    /// [`WorkspaceBuffers::scratch`].
    pub scratch: &'a mut [f32],
    /// [`WorkspaceBuffers::crop`].
    pub crop: &'a mut [f32],
    /// [`WorkspaceBuffers::edges_r`].
    pub edges_r: &'a mut [EdgePixel],
    /// [`WorkspaceBuffers::edges_c`].
    pub edges_c: &'a mut [EdgePixel],
    /// [`WorkspaceBuffers::desc_r`].
    pub desc_r: &'a mut [f32],
    /// [`WorkspaceBuffers::desc_c`].
    pub desc_c: &'a mut [f32],
    /// [`WorkspaceBuffers::match_scratch`].
    pub match_scratch: &'a mut [f32],
    /// [`WorkspaceBuffers::match_index`].
    pub match_index: &'a mut [u32],
    /// [`WorkspaceBuffers::matches`].
    pub matches: &'a mut [Match],
    /// [`WorkspaceBuffers::correspondences`].
    pub correspondences: &'a mut [Correspondence],
    /// [`WorkspaceBuffers::origin`].
    pub origin: &'a mut [u32],
    /// [`WorkspaceBuffers::inliers`].
    pub inliers: &'a mut [bool],
}

/// Buffers of a [`Workspace`]: one value of `T` per buffer, by name. This is the one list of the
/// workspace's buffers: [`Config::workspace_lengths`] fills it with their lengths in elements
/// ([`WorkspaceLengths`]), [`WorkspaceLengths::bytes`] sums their sizes
/// ([`Config::workspace_bytes`]) and [`WorkspaceLengths::arena`] lays them out, aligned, in one
/// byte arena (the C API's workspace). The order of the fields is the arena's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WorkspaceBuffers<T> {
    /// Laser id per point, `max_points`.
    pub laser_ids: T,
    /// Reflectance (or depth) map, `H x W`; after the front end, the filtered map (CNN input).
    pub map: T,
    /// Index map, pixel -> point, `H x W`.
    pub index: T,
    /// Scratch of the wavelet filter and both Sobel passes, [`Config::scratch_len`].
    pub scratch: T,
    /// Camera crop (red channel, [`Config::crop`]; CNN input).
    pub crop: T,
    /// Reflectance edge pixels `O_r`, `N_r`.
    pub edges_r: T,
    /// Camera edge pixels `O_c`, `N_c`.
    pub edges_c: T,
    /// Descriptors `d_r`, [`Config::desc_r_len`] (`N_r x C` plus tile padding; the matching layer
    /// packs its projections into it in place).
    pub desc_r: T,
    /// Descriptors `d_c`, [`Config::desc_c_len`] (`N_c x C` plus tile padding, packed in place like
    /// `d_r`).
    pub desc_c: T,
    /// Matching-layer scratch, [`Config::match_scratch_len`].
    pub match_scratch: T,
    /// Matching-layer index scratch, [`Config::match_index_len`].
    pub match_index: T,
    /// Matches, `min(N_r, N_c)`.
    pub matches: T,
    /// 3D-2D correspondences, `min(N_r, N_c)`.
    pub correspondences: T,
    /// Which match each correspondence came from, `min(N_r, N_c)`.
    pub origin: T,
    /// RANSAC inlier mask over the correspondences, `min(N_r, N_c)`.
    pub inliers: T,
}

/// Length of every buffer of a [`Workspace`], in elements of its type.
pub type WorkspaceLengths = WorkspaceBuffers<usize>;

/// Number of buffers of a [`Workspace`] (fields of [`WorkspaceBuffers`]).
pub const BUFFERS: usize = 15;

/// `(size, alignment)` of `T`, bytes.
const fn element<T>() -> (usize, usize) {
    (core::mem::size_of::<T>(), core::mem::align_of::<T>())
}

/// Places `n` elements of `(size, align)` at the first aligned offset from `at`: `(offset, end)`.
const fn place(at: usize, n: usize, (size, align): (usize, usize)) -> (usize, usize) {
    let offset = at.div_ceil(align) * align;
    (offset, offset + n * size)
}

impl WorkspaceLengths {
    /// `(size, alignment)` in bytes of each buffer's element type.
    pub const ELEMENTS: WorkspaceBuffers<(usize, usize)> = WorkspaceBuffers {
        laser_ids: element::<u16>(),
        map: element::<f32>(),
        index: element::<u32>(),
        scratch: element::<f32>(),
        crop: element::<f32>(),
        edges_r: element::<EdgePixel>(),
        edges_c: element::<EdgePixel>(),
        desc_r: element::<f32>(),
        desc_c: element::<f32>(),
        match_scratch: element::<f32>(),
        match_index: element::<u32>(),
        matches: element::<Match>(),
        correspondences: element::<Correspondence>(),
        origin: element::<u32>(),
        inliers: element::<bool>(),
    };

    /// Bytes of every buffer together, without padding between them: `sum n_i size_i`.
    pub const fn bytes(&self) -> usize {
        let e = Self::ELEMENTS;
        self.laser_ids * e.laser_ids.0
            + self.map * e.map.0
            + self.index * e.index.0
            + self.scratch * e.scratch.0
            + self.crop * e.crop.0
            + self.edges_r * e.edges_r.0
            + self.edges_c * e.edges_c.0
            + self.desc_r * e.desc_r.0
            + self.desc_c * e.desc_c.0
            + self.match_scratch * e.match_scratch.0
            + self.match_index * e.match_index.0
            + self.matches * e.matches.0
            + self.correspondences * e.correspondences.0
            + self.origin * e.origin.0
            + self.inliers * e.inliers.0
    }

    /// Byte offset of every buffer when they are laid out in field order from byte `start`,
    /// each aligned for its element type, and the end of the last one.
    pub const fn arena(&self, start: usize) -> (WorkspaceBuffers<usize>, usize) {
        let e = Self::ELEMENTS;
        let (laser_ids, at) = place(start, self.laser_ids, e.laser_ids);
        let (map, at) = place(at, self.map, e.map);
        let (index, at) = place(at, self.index, e.index);
        let (scratch, at) = place(at, self.scratch, e.scratch);
        let (crop, at) = place(at, self.crop, e.crop);
        let (edges_r, at) = place(at, self.edges_r, e.edges_r);
        let (edges_c, at) = place(at, self.edges_c, e.edges_c);
        let (desc_r, at) = place(at, self.desc_r, e.desc_r);
        let (desc_c, at) = place(at, self.desc_c, e.desc_c);
        let (match_scratch, at) = place(at, self.match_scratch, e.match_scratch);
        let (match_index, at) = place(at, self.match_index, e.match_index);
        let (matches, at) = place(at, self.matches, e.matches);
        let (correspondences, at) = place(at, self.correspondences, e.correspondences);
        let (origin, at) = place(at, self.origin, e.origin);
        let (inliers, at) = place(at, self.inliers, e.inliers);
        let offsets = WorkspaceBuffers {
            laser_ids,
            map,
            index,
            scratch,
            crop,
            edges_r,
            edges_c,
            desc_r,
            desc_c,
            match_scratch,
            match_index,
            matches,
            correspondences,
            origin,
            inliers,
        };
        (offsets, at)
    }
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
    /// What the front end and the window stage of the last frame did.
    pub(crate) front: Option<FrontEnd>,
    pub(crate) window: Option<WindowOutcome>,
    pub(crate) prior: Option<PriorOutcome>,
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
        let n = config.workspace_lengths();
        check(p.laser_ids, n.laser_ids)?;
        check(p.map, n.map)?;
        check(p.index, n.index)?;
        check(p.scratch, n.scratch)?;
        check(p.crop, n.crop)?;
        check(p.edges_r, n.edges_r)?;
        check(p.edges_c, n.edges_c)?;
        check(p.desc_r, n.desc_r)?;
        check(p.desc_c, n.desc_c)?;
        check(p.match_scratch, n.match_scratch)?;
        check(p.match_index, n.match_index)?;
        check(p.matches, n.matches)?;
        check(p.correspondences, n.correspondences)?;
        check(p.origin, n.origin)?;
        check(p.inliers, n.inliers)?;
        Ok(Self {
            p,
            config: *config,
            n_edges_r: 0,
            n_edges_c: 0,
            n_matches: 0,
            n_corr: 0,
            front: None,
            window: None,
            prior: None,
        })
    }

    /// The configuration the workspace was checked against.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// What the last frame's front end did; `None` before the first frame and when it failed.
    pub fn front_end(&self) -> Option<&FrontEnd> {
        self.front.as_ref()
    }

    /// What the last frame's window stage did; `None` when it did not run or failed.
    pub fn window(&self) -> Option<&WindowOutcome> {
        self.window.as_ref()
    }

    /// What the last frame's rig prior gave; `None` when it is off, found no direction, or a
    /// stage before it failed.
    pub fn prior(&self) -> Option<&PriorOutcome> {
        self.prior.as_ref()
    }

    /// The filtered reflectance map (`H x W`, row-major, 0..255): the CNN's LiDAR input.
    pub fn reflectance_map(&self) -> &[f32] {
        &self.p.map[..self.config.map_len()]
    }

    /// The index map (`H x W`): point index per pixel, `u32::MAX` where empty.
    pub fn index_map(&self) -> &[u32] {
        &self.p.index[..self.config.map_len()]
    }

    /// The camera crop ([`Config::crop`], row-major, red channel 0..255): the CNN's camera input.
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

    /// The correspondences, writable: only for [`super::StageProbe::on_correspondences`],
    /// the one place where a caller may alter them.
    pub(crate) fn correspondences_mut(&mut self) -> &mut [Correspondence] {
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
        Workspace::from_parts(config, crate::workspace_parts!(self))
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

/// The [`WorkspaceParts`] of owned storage whose fields are the workspace's buffers by the names
/// of [`WorkspaceBuffers`] (each a `[T; N]`, a `Vec<T>`, or anything whose `&mut` coerces to
/// `&mut [T]`): `Workspace::from_parts(config, eepnet_core::workspace_parts!(storage))`, with
/// `storage` a `&mut` of the storage. The one place where owned storage is borrowed buffer by
/// buffer: [`WorkspaceStorage::workspace`] and the host's heap-backed workspace both use it.
#[macro_export]
macro_rules! workspace_parts {
    ($storage:expr) => {{
        let s = $storage;
        $crate::pipeline::WorkspaceParts {
            laser_ids: &mut s.laser_ids,
            map: &mut s.map,
            index: &mut s.index,
            scratch: &mut s.scratch,
            crop: &mut s.crop,
            edges_r: &mut s.edges_r,
            edges_c: &mut s.edges_c,
            desc_r: &mut s.desc_r,
            desc_c: &mut s.desc_c,
            match_scratch: &mut s.match_scratch,
            match_index: &mut s.match_index,
            matches: &mut s.matches,
            correspondences: &mut s.correspondences,
            origin: &mut s.origin,
            inliers: &mut s.inliers,
        }
    }};
}

/// The [`WorkspaceStorage`] type for a `Config` constant:
/// `type Storage = eepnet_core::workspace_storage!(CFG);`
#[macro_export]
macro_rules! workspace_storage {
    ($cfg:expr) => {
        $crate::pipeline::WorkspaceStorage<
            { $cfg.workspace_lengths().laser_ids },
            { $cfg.workspace_lengths().map },
            { $cfg.workspace_lengths().scratch },
            { $cfg.workspace_lengths().crop },
            { $cfg.workspace_lengths().edges_r },
            { $cfg.workspace_lengths().edges_c },
            { $cfg.workspace_lengths().desc_r },
            { $cfg.workspace_lengths().desc_c },
            { $cfg.workspace_lengths().match_scratch },
            { $cfg.workspace_lengths().match_index },
            { $cfg.workspace_lengths().matches },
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
