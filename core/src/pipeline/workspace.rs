//! [`Workspace`]: every buffer of every per-frame stage, borrowed from the caller.
//!
//! The caller owns the memory. Firmware declares a [`WorkspaceStorage`] whose capacities are
//! const generics computed from its [`Config`] (heapless style: capacity in the type) and asks it
//! for a [`Workspace`] view; a host may build the same view over `Vec`s with
//! [`Workspace::from_parts`]. The buffers are the rows of one table,
//! [`workspace_table!`](crate::workspace_table) ([`super::buffers`]); the storage, its capacity
//! parameters and [`workspace_parts!`](crate::workspace_parts) are expansions of it. Either way
//! every length is checked once, at construction, against the `Config`, and nothing grows
//! afterwards.

use crate::frontend::EdgePixel;
use crate::matching::Match;
use crate::Correspondence;

use super::buffers::WorkspaceParts;
use super::config::Config;
use super::error::RegisterError;
use super::outcome::{FrontEnd, PriorOutcome, WindowOutcome};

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
    /// Counts of the kept back-end run ([`Workspace::keep`]).
    pub(crate) kept: (usize, usize),
    /// Whether the descriptor buffers hold this frame's guided-matching descriptors, sampled
    /// and their rows partly folded ([`crate::matching::Descriptors::Reused`]): set by the first
    /// guided run of a frame; cleared when a frame starts, by the azimuth stage (which packs
    /// its points into the matching scratch) and by the dense layer (which packs them).
    pub(crate) guided_descriptors: bool,
    /// What the front end and the window stage of the last frame did.
    pub(crate) front: Option<FrontEnd>,
    pub(crate) window: Option<WindowOutcome>,
    pub(crate) prior: Option<PriorOutcome>,
}

impl<'a> Workspace<'a> {
    /// Checks every buffer against `config` and builds the view.
    pub fn from_parts(config: &Config, p: WorkspaceParts<'a>) -> Result<Self, RegisterError> {
        p.check(&config.workspace_lengths())?;
        Ok(Self {
            p,
            config: *config,
            n_edges_r: 0,
            n_edges_c: 0,
            n_matches: 0,
            n_corr: 0,
            kept: (0, 0),
            guided_descriptors: false,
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

    /// Copies the back end's matches, correspondences, their origins and the inlier mask
    /// aside (the `kept_*` buffers), so that another run may overwrite them;
    /// `WorkspaceMismatch` when the kept buffers are too short (a configuration that tests one
    /// hypothesis has none).
    pub(crate) fn keep(&mut self) -> Result<(), RegisterError> {
        let (m, c) = (self.n_matches, self.n_corr);
        let p = &mut self.p;
        if p.kept_matches.len() < m || p.kept_correspondences.len() < c {
            return Err(RegisterError::WorkspaceMismatch);
        }
        p.kept_matches[..m].copy_from_slice(&p.matches[..m]);
        p.kept_correspondences[..c].copy_from_slice(&p.correspondences[..c]);
        p.kept_origin[..c].copy_from_slice(&p.origin[..c]);
        p.kept_inliers[..c].copy_from_slice(&p.inliers[..c]);
        self.kept = (m, c);
        Ok(())
    }

    /// Puts the run [`Workspace::keep`] copied aside back.
    pub(crate) fn restore_kept(&mut self) {
        let (m, c) = self.kept;
        let p = &mut self.p;
        p.matches[..m].copy_from_slice(&p.kept_matches[..m]);
        p.correspondences[..c].copy_from_slice(&p.kept_correspondences[..c]);
        p.origin[..c].copy_from_slice(&p.kept_origin[..c]);
        p.inliers[..c].copy_from_slice(&p.kept_inliers[..c]);
        (self.n_matches, self.n_corr) = (m, c);
    }
}

/// Expands the table into [`WorkspaceStorage`] and its two macros.
macro_rules! storage {
    ([] $( $(#[$doc:meta])* $name:ident / $cap:ident : $ty:ty = $zero:expr, |$c:ident| $len:expr; )*) => {
        /// Owned storage for a [`Workspace`] with its capacities in the type, for `static`s.
        ///
        /// One capacity parameter per buffer, in the order of
        /// [`workspace_table!`](crate::workspace_table) (elements of each buffer's type);
        /// [`workspace_storage!`](crate::workspace_storage) spells them for a `Config` const.
        #[derive(Debug)]
        pub struct WorkspaceStorage<$(const $cap: usize),*> {
            $( $name: [$ty; $cap], )*
        }

        impl<$(const $cap: usize),*> WorkspaceStorage<$($cap),*> {
            /// Zeroed storage; `const`, so it can initialise a `static`.
            pub const fn new() -> Self {
                Self { $( $name: [$zero; $cap], )* }
            }

            /// A checked [`Workspace`] view of this storage for `config`.
            pub fn workspace(&mut self, config: &Config) -> Result<Workspace<'_>, RegisterError> {
                Workspace::from_parts(config, crate::workspace_parts!(self))
            }
        }

        impl<$(const $cap: usize),*> Default for WorkspaceStorage<$($cap),*> {
            fn default() -> Self {
                Self::new()
            }
        }
    };
}

crate::workspace_table!(storage);

/// The [`WorkspaceParts`] of owned storage whose fields are the workspace's buffers by the names
/// of [`WorkspaceBuffers`](super::WorkspaceBuffers) (each a `[T; N]`, a `Vec<T>`, or anything whose `&mut` coerces to
/// `&mut [T]`): `Workspace::from_parts(config, eepnet_core::workspace_parts!(storage))`, with
/// `storage` a `&mut` of the storage. [`WorkspaceStorage::workspace`] and the host's
/// heap-backed workspace both use it.
#[macro_export]
macro_rules! workspace_parts {
    ($storage:expr) => {
        $crate::workspace_table!($crate::__workspace_parts_of, $storage)
    };
}

#[doc(hidden)]
#[macro_export]
macro_rules! __workspace_parts_of {
    ([$storage:expr] $( $(#[$doc:meta])* $name:ident / $cap:ident : $ty:ty = $zero:expr, |$c:ident| $len:expr; )*) => {{
        let s = $storage;
        $crate::pipeline::WorkspaceParts { $( $name: &mut s.$name, )* }
    }};
}

/// The [`WorkspaceStorage`] type for a `Config` constant:
/// `type Storage = eepnet_core::workspace_storage!(CFG);`
#[macro_export]
macro_rules! workspace_storage {
    ($cfg:expr) => {
        $crate::workspace_table!($crate::__workspace_storage_of, $cfg)
    };
}

#[doc(hidden)]
#[macro_export]
macro_rules! __workspace_storage_of {
    ([$cfg:expr] $( $(#[$doc:meta])* $name:ident / $cap:ident : $ty:ty = $zero:expr, |$c:ident| $len:expr; )*) => {
        $crate::pipeline::WorkspaceStorage<$( { $cfg.workspace_lengths().$name } ),*>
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
