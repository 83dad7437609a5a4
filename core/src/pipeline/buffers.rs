//! The one table of a [`super::Workspace`]'s buffers, and every list generated from it.
//!
//! [`workspace_table!`](crate::workspace_table) holds, per buffer, its name, the name of its
//! capacity parameter in [`super::WorkspaceStorage`], its element type, the element's zero, and
//! its length for a [`super::Config`]. Like smoltcp's `enum_with_unknown!`, which spells an
//! enum's table once for many expansions, each list of the workspace is an expansion of it:
//!
//! - here: [`WorkspaceBuffers`] (one value per buffer, by name), [`WorkspaceParts`] (the
//!   borrowed view's slices), [`BUFFERS`], [`WorkspaceBuffers::NAMES`],
//!   [`WorkspaceLengths::ELEMENTS`], [`WorkspaceLengths::bytes`], [`WorkspaceLengths::arena`]
//!   (the C API's byte layout) and [`WorkspaceParts::check`];
//! - [`super::Config::workspace_lengths`] (the length column);
//! - [`super::WorkspaceStorage`] (owned arrays, one capacity parameter each),
//!   [`workspace_storage!`](crate::workspace_storage) and
//!   [`workspace_parts!`](crate::workspace_parts);
//! - outside the core, any other owned storage: the host's heap workspace and the C API's
//!   arena view call the table with a macro of their own.
//!
//! Adding a buffer is one row of the table.

use super::error::RegisterError;

/// The workspace's buffers, in the arena's order: calls `$callback! { [ARGS] ROWS }`, one row a
/// buffer, each
///
/// ```text
/// /// doc
/// name / CAPACITY: ElementType = zero, |config| length;
/// ```
///
/// where `length` is the buffer's length in elements for `config: &Config`, and `CAPACITY` the
/// name of its const parameter in [`super::WorkspaceStorage`]. `ARGS` are the tokens after the
/// callback's path, passed through. A callback from another crate is named by its path
/// (`workspace_table!(my_macro)` or `workspace_table!($crate::helper, arg)`).
#[macro_export]
macro_rules! workspace_table {
    ($($callback:ident)::+ $(, $arg:tt)*) => {
        $($callback)::+ ! {
            [$($arg)*]
            /// Laser id per point, `max_points`.
            laser_ids / LASER_IDS: u16 = 0, |c| c.max_points;
            /// Reflectance (or depth) map, `H x W`; after the front end, the filtered map (CNN
            /// input).
            map / MAP: f32 = 0.0, |c| c.map_len();
            /// Index map, pixel -> point, `H x W`.
            index / INDEX: u32 = 0, |c| c.map_len();
            /// Scratch of the wavelet filter and both Sobel passes, [`Config::scratch_len`].
            scratch / SCRATCH: f32 = 0.0, |c| c.scratch_len();
            /// Camera crop (red channel, [`Config::crop`]; CNN input).
            crop / CROP: f32 = 0.0, |c| c.crop_len();
            /// Reflectance edge pixels `O_r`, `N_r`.
            edges_r / EDGES_R: $crate::frontend::EdgePixel = $crate::frontend::EdgePixel::ZERO,
                |c| c.max_reflectance_edges();
            /// Camera edge pixels `O_c`, `N_c`.
            edges_c / EDGES_C: $crate::frontend::EdgePixel = $crate::frontend::EdgePixel::ZERO,
                |c| c.max_camera_edges();
            /// Descriptors `d_r`, [`Config::desc_r_len`] (`N_r x C` plus tile padding; the
            /// matching layer packs its projections into it in place).
            desc_r / DESC_R: f32 = 0.0, |c| c.desc_r_len();
            /// Descriptors `d_c`, [`Config::desc_c_len`] (`N_c x C` plus tile padding, packed in
            /// place like `d_r`).
            desc_c / DESC_C: f32 = 0.0, |c| c.desc_c_len();
            /// Matching-layer scratch, [`Config::match_scratch_len`].
            match_scratch / MATCH_SCRATCH: f32 = 0.0, |c| c.match_scratch_len();
            /// Matching-layer index scratch, [`Config::match_index_len`].
            match_index / MATCH_INDEX: u32 = 0, |c| c.match_index_len();
            /// Matches, `min(N_r, N_c)`.
            matches / MATCHES: $crate::matching::Match = $crate::matching::Match::ZERO,
                |c| c.max_matches();
            /// 3D-2D correspondences, `min(N_r, N_c)`.
            correspondences / CORRESPONDENCES: $crate::Correspondence =
                $crate::Correspondence::ZERO, |c| c.max_matches();
            /// Which match each correspondence came from, `min(N_r, N_c)`.
            origin / ORIGIN: u32 = 0, |c| c.max_matches();
            /// RANSAC inlier mask over the correspondences, `min(N_r, N_c)`.
            inliers / INLIERS: bool = false, |c| c.max_matches();
            /// RANSAC's scoring columns (the correspondences' coordinates column by column),
            /// `5 min(N_r, N_c)` ([`ransac::columns_len`](crate::pose::ransac::columns_len)).
            ransac_columns / RANSAC_COLUMNS: f64 = 0.0,
                |c| $crate::pose::ransac::columns_len(c.max_matches());
            /// The leading hypothesis's matches, kept while the next one runs,
            /// [`Config::kept_len`].
            kept_matches / KEPT_MATCHES: $crate::matching::Match = $crate::matching::Match::ZERO,
                |c| c.kept_len();
            /// Its correspondences, [`Config::kept_len`].
            kept_correspondences / KEPT_CORRESPONDENCES: $crate::Correspondence =
                $crate::Correspondence::ZERO, |c| c.kept_len();
            /// Their match indices, [`Config::kept_len`].
            kept_origin / KEPT_ORIGIN: u32 = 0, |c| c.kept_len();
            /// Its inlier mask, [`Config::kept_len`].
            kept_inliers / KEPT_INLIERS: bool = false, |c| c.kept_len();
        }
    };
}

/// Expands the table into this module's items.
macro_rules! buffer_lists {
    ([] $( $(#[$doc:meta])* $name:ident / $cap:ident : $ty:ty = $zero:expr, |$c:ident| $len:expr; )*) => {
        /// Buffers of a [`super::Workspace`]: one value of `T` per buffer, by name, in the
        /// arena's order (the fields are the rows of [`workspace_table!`](crate::workspace_table)).
        /// [`super::Config::workspace_lengths`] fills it with their lengths in elements
        /// ([`WorkspaceLengths`]).
        ///
        /// [`Config::scratch_len`]: super::Config::scratch_len
        /// [`Config::crop`]: super::Config::crop
        /// [`Config::desc_r_len`]: super::Config::desc_r_len
        /// [`Config::desc_c_len`]: super::Config::desc_c_len
        /// [`Config::match_scratch_len`]: super::Config::match_scratch_len
        /// [`Config::match_index_len`]: super::Config::match_index_len
        /// [`Config::kept_len`]: super::Config::kept_len
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
        pub struct WorkspaceBuffers<T> {
            $( $(#[$doc])* pub $name: T, )*
        }

        /// The buffers of a [`super::Workspace`], borrowed from the caller, each at least as
        /// long as its [`super::Config::workspace_lengths`] entry (fields: [`WorkspaceBuffers`]).
        #[derive(Debug)]
        pub struct WorkspaceParts<'a> {
            $(
                #[doc = concat!("[`WorkspaceBuffers::", stringify!($name), "`].")]
                pub $name: &'a mut [$ty],
            )*
        }

        /// Number of buffers of a [`super::Workspace`] (rows of the table).
        pub const BUFFERS: usize = [$(stringify!($name)),*].len();

        impl<T> WorkspaceBuffers<T> {
            /// The buffers' names, in the arena's order.
            pub const NAMES: [&'static str; BUFFERS] = [$(stringify!($name)),*];

            /// The values in the arena's order (the order of [`WorkspaceBuffers::NAMES`]).
            pub fn into_array(self) -> [T; BUFFERS] {
                [$(self.$name),*]
            }
        }

        impl WorkspaceLengths {
            /// `(size, alignment)` in bytes of each buffer's element type.
            pub const ELEMENTS: WorkspaceBuffers<(usize, usize)> =
                WorkspaceBuffers { $($name: element::<$ty>(),)* };

            /// Bytes of every buffer together, without padding between them: `sum n_i size_i`.
            pub const fn bytes(&self) -> usize {
                let e = Self::ELEMENTS;
                0 $(+ self.$name * e.$name.0)*
            }

            /// Byte offset of every buffer when they are laid out in the table's order from byte
            /// `start`, each aligned for its element type, and the end of the last one.
            pub const fn arena(&self, start: usize) -> (WorkspaceBuffers<usize>, usize) {
                let e = Self::ELEMENTS;
                let at = start;
                $( let ($name, at) = place(at, self.$name, e.$name); )*
                (WorkspaceBuffers { $($name,)* }, at)
            }
        }

        impl WorkspaceParts<'_> {
            /// Every buffer against its length in `needed` (the first that is shorter is the
            /// error).
            pub fn check(&self, needed: &WorkspaceLengths) -> Result<(), RegisterError> {
                $( at_least(self.$name.len(), needed.$name)?; )*
                Ok(())
            }
        }
    };
}

crate::workspace_table!(buffer_lists);

/// Length of every buffer of a [`super::Workspace`], in elements of its type.
pub type WorkspaceLengths = WorkspaceBuffers<usize>;

/// `(size, alignment)` of `T`, bytes.
const fn element<T>() -> (usize, usize) {
    (core::mem::size_of::<T>(), core::mem::align_of::<T>())
}

/// Places `n` elements of `(size, align)` at the first aligned offset from `at`: `(offset, end)`.
const fn place(at: usize, n: usize, (size, align): (usize, usize)) -> (usize, usize) {
    let offset = at.div_ceil(align) * align;
    (offset, offset + n * size)
}

fn at_least(got: usize, needed: usize) -> Result<(), RegisterError> {
    if got < needed {
        Err(RegisterError::WorkspaceTooSmall { needed, got })
    } else {
        Ok(())
    }
}
