//! A heap-backed [`Workspace`] for the host: the same checked view firmware builds over
//! `static` storage, over `Vec`s sized from the [`Config`].

use eepnet_core::frontend::EdgePixel;
use eepnet_core::matching::Match;
use eepnet_core::pipeline::{Config, RegisterError, Workspace};
use eepnet_core::Correspondence;

/// Owned buffers of a [`Workspace`], named as `eepnet_core::pipeline::WorkspaceBuffers` (the
/// view borrows them with `eepnet_core::workspace_parts!`).
#[derive(Debug)]
pub struct HostWorkspace {
    config: Config,
    laser_ids: Vec<u16>,
    map: Vec<f32>,
    index: Vec<u32>,
    scratch: Vec<f32>,
    crop: Vec<f32>,
    edges_r: Vec<EdgePixel>,
    edges_c: Vec<EdgePixel>,
    desc_r: Vec<f32>,
    desc_c: Vec<f32>,
    match_scratch: Vec<f32>,
    match_index: Vec<u32>,
    matches: Vec<Match>,
    correspondences: Vec<Correspondence>,
    origin: Vec<u32>,
    inliers: Vec<bool>,
}

impl HostWorkspace {
    /// Buffers for `config`, zeroed.
    pub fn new(config: &Config) -> Self {
        let n = config.workspace_lengths();
        Self {
            config: *config,
            laser_ids: vec![0; n.laser_ids],
            map: vec![0.0; n.map],
            index: vec![0; n.index],
            scratch: vec![0.0; n.scratch],
            crop: vec![0.0; n.crop],
            edges_r: vec![EdgePixel::default(); n.edges_r],
            edges_c: vec![EdgePixel::default(); n.edges_c],
            desc_r: vec![0.0; n.desc_r],
            desc_c: vec![0.0; n.desc_c],
            match_scratch: vec![0.0; n.match_scratch],
            match_index: vec![0; n.match_index],
            matches: vec![Match::default(); n.matches],
            correspondences: vec![Correspondence::default(); n.correspondences],
            origin: vec![0; n.origin],
            inliers: vec![false; n.inliers],
        }
    }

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
