//! The counts and timings of a consensus run (the `.json` summary).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::targets::TargetForm;
use super::Estimator;

/// Per-stage wall time in seconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageSeconds {
    /// Reading the inputs (filled in by the caller).
    pub load: f64,
    /// Confidence filter.
    pub filter: f64,
    /// Median NN distance.
    pub voxel_size: f64,
    /// Voxel grouping and held-out split.
    pub voxels: f64,
    /// Weighted medians and MADs.
    pub consensus: f64,
    /// Eq. 2 for every voxel in every view, outlier rejection and weights.
    pub visibility_targets: f64,
    /// Writing the consensus file (filled in by the caller).
    pub write: f64,
}

impl StageSeconds {
    /// Load through targets: the end-to-end time of phase 2 without the output write.
    pub fn total(&self) -> f64 {
        self.load
            + self.filter
            + self.voxel_size
            + self.voxels
            + self.consensus
            + self.visibility_targets
    }
}

/// Target counts of one modality.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TargetCounts {
    /// All targets.
    pub total: usize,
    /// Targets per view.
    pub per_view: BTreeMap<String, usize>,
    /// Visible (voxel, view) pairs of guidance voxels that became targets (before merging).
    pub voxel_targets: usize,
    /// Visible pairs of guidance voxels excluded as outliers.
    pub outliers: usize,
}

/// The JSON summary written next to a consensus file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Views.
    pub views: usize,
    /// Every pixel of every view.
    pub points_in: usize,
    /// Points with a NaN or infinite coordinate or confidence, dropped.
    pub points_nonfinite: usize,
    /// Points on grid padding outside the original image, dropped.
    pub points_outside_image: usize,
    /// Points that passed the confidence filter.
    pub points_kept: usize,
    /// The raw-confidence threshold the filter applied.
    pub confidence_threshold: f64,
    /// Median nearest-neighbour distance d~ (absent with a fixed voxel size).
    pub median_nn_distance: Option<f64>,
    /// Query points behind d~.
    pub nn_queries: usize,
    /// Voxel side delta.
    pub voxel_size: f64,
    /// Voxels seen by >= n_min views.
    pub voxels: usize,
    /// Voxels dropped by n_min.
    pub voxels_dropped_sparse: usize,
    /// Points whose voxel index does not fit the grid.
    pub points_out_of_range: usize,
    /// Held-out voxels.
    pub heldout_voxels: usize,
    /// Points per voxel (the paper reports 6.2 at alpha 2.5).
    pub mean_observations_per_voxel: f64,
    /// Distinct views per voxel.
    pub mean_views_per_voxel: f64,
    /// (voxel, view) pairs passing eq. 2.
    pub visible_pairs: usize,
    /// Of those, pairs of held-out voxels.
    pub heldout_visible_pairs: usize,
    /// Of those, pairs whose projection misses the view's prediction grid (a cropped grid).
    pub off_grid_pairs: usize,
    /// Target form.
    pub target_form: Option<TargetForm>,
    /// Voxel estimator (absent in files written before it was an option: the median).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<Estimator>,
    /// Targets per modality.
    pub targets: BTreeMap<String, TargetCounts>,
    /// Wall time per stage.
    pub seconds: StageSeconds,
    /// Peak resident memory of the process that computed it (filled in by the caller, Linux).
    pub peak_rss_bytes: Option<u64>,
}
