//! A heap-backed [`Workspace`] for the host: the same checked view firmware builds over
//! `static` storage, over `Vec`s sized from the [`Config`].

use eepnet_core::matching::Match;
use eepnet_core::pipeline::{Config, RegisterError, Workspace};
use eepnet_core::Correspondence;

/// Expands the core's table of the workspace's buffers into [`HostWorkspace`], one `Vec` per
/// buffer, sized from the [`Config`].
macro_rules! heap_workspace {
    ([] $( $(#[$doc:meta])* $name:ident / $cap:ident : $ty:ty = $zero:expr, |$c:ident| $len:expr; )*) => {
        /// Owned buffers of a [`Workspace`], one `Vec` per row of `eepnet_core::workspace_table!`
        /// (the view borrows them with `eepnet_core::workspace_parts!`).
        #[derive(Debug)]
        pub struct HostWorkspace {
            config: Config,
            $( $name: Vec<$ty>, )*
        }

        impl HostWorkspace {
            /// Buffers for `config`, zeroed.
            pub fn new(config: &Config) -> Self {
                let n = config.workspace_lengths();
                Self {
                    config: *config,
                    $( $name: vec![$zero; n.$name], )*
                }
            }
        }
    };
}

eepnet_core::workspace_table!(heap_workspace);

impl HostWorkspace {
    /// The first `n` correspondences the last run left (`n` is its
    /// `FrameOutcome::correspondences`; a fresh [`HostWorkspace::view`] starts with none), in the
    /// order RANSAC got them (best match score first), each with the index of the match behind
    /// it into [`HostWorkspace::last_matches`].
    pub fn last_correspondences(&self, n: usize) -> (&[Correspondence], &[u32]) {
        let n = n.min(self.correspondences.len());
        (&self.correspondences[..n], &self.origin[..n])
    }

    /// The first `m` matches the last run left (`m` is its `FrameOutcome::matches`).
    pub fn last_matches(&self, m: usize) -> &[Match] {
        &self.matches[..m.min(self.matches.len())]
    }

    /// The checked view.
    pub fn view(&mut self) -> Result<Workspace<'_>, RegisterError> {
        let config = self.config;
        Workspace::from_parts(&config, eepnet_core::workspace_parts!(self))
    }
}
