//! What phase 2 hands on: the voxels, their consensus per modality, and every view's targets.

use super::visibility::VisibilityMaps;
use super::{ConsensusConfig, Summary};
use crate::grid::ViewGrid;
use crate::predictions::Modality;

/// Consensus value and dispersion of one modality, `[N, channels]` each.
#[derive(Clone, Debug, PartialEq)]
pub struct ModalityConsensus {
    /// The modality.
    pub modality: Modality,
    /// s_v per channel.
    pub value: Vec<f32>,
    /// sigma_v per channel.
    pub sigma: Vec<f32>,
}

/// Guidance targets of one modality in one view.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TargetList {
    /// (u, v) on the view's prediction grid.
    pub pixel: Vec<[f32; 2]>,
    /// Target value, `[T, channels]`: s_v, or the weighted mean of the merged s_v.
    pub value: Vec<f32>,
    /// Weight w_v^i, or the sum of the merged weights.
    pub weight: Vec<f32>,
    /// Voxels behind each target (1 in the voxel form).
    pub voxels: Vec<u32>,
}

impl TargetList {
    /// Number of targets.
    pub fn len(&self) -> usize {
        self.weight.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.weight.is_empty()
    }
}

/// Guidance targets of one modality, one list per view (in view order). Kept per view, as the
/// guided sampler reads them, and never concatenated: at 100+ views they are the largest thing
/// in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Targets {
    /// The modality.
    pub modality: Modality,
    /// One list per view.
    pub views: Vec<TargetList>,
}

impl Targets {
    /// Number of targets of view `i`.
    pub fn count(&self, i: usize) -> usize {
        self.views[i].len()
    }

    /// Number of targets over all views.
    pub fn total(&self) -> usize {
        self.views.iter().map(|v| v.len()).sum()
    }
}

/// The result of phase 2.
#[derive(Clone, Debug, PartialEq)]
pub struct Consensus {
    /// Settings used.
    pub config: ConsensusConfig,
    /// Prediction grids of the views, in geometry order (targets live on these).
    pub views: Vec<ViewGrid>,
    /// Voxel side delta.
    pub voxel_size: f64,
    /// Integer voxel index `floor(x / delta)`.
    pub voxel_index: Vec<[i32; 3]>,
    /// Distinct views |V(v)|.
    pub n_views: Vec<u32>,
    /// Points per voxel.
    pub n_points: Vec<u32>,
    /// Held-out flag.
    pub heldout: Vec<bool>,
    /// Consensus per modality present in the predictions.
    pub modalities: Vec<ModalityConsensus>,
    /// Targets per modality.
    pub targets: Vec<Targets>,
    /// Cameras and depth maps, for eq. 2 at evaluation.
    pub visibility: VisibilityMaps,
    /// Counts and timings.
    pub summary: Summary,
}

impl Consensus {
    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.voxel_index.len()
    }

    /// Whether there are no voxels.
    pub fn is_empty(&self) -> bool {
        self.voxel_index.is_empty()
    }

    /// World position of voxel `v`'s centre.
    pub fn centre(&self, v: usize) -> [f64; 3] {
        centre_of(self.voxel_index[v], self.voxel_size)
    }

    /// The targets of a modality, if computed.
    pub fn targets_of(&self, m: Modality) -> Option<&Targets> {
        self.targets.iter().find(|t| t.modality == m)
    }
}

/// Whether grid point `(u, v)` lies on a `width x height` grid (within its outer pixel edges).
pub fn on_grid(width: usize, height: usize, u: f64, v: f64) -> bool {
    u > -0.5 && v > -0.5 && u < width as f64 - 0.5 && v < height as f64 - 0.5
}

/// Centre of the voxel with integer index `index` and side `size`.
pub fn centre_of(index: [i32; 3], size: f64) -> [f64; 3] {
    index.map(|i| (i as f64 + 0.5) * size)
}
