//! Cross-view consistency (section 4.1, "Metrics"): for each scored voxel and the views where it
//! is visible (eq. 2, at least two), `C_v = median_i |Y_i(u) - median_i Y_i(u)|` per channel
//! (plain MAD, no 1.4826; Y read bilinearly at the projected centre), averaged over the
//! modality's channels, then over voxels. Works on ANY predictions: the visible pairs are stored
//! in original-image coordinates, so baselines at other resolutions are scored on the same
//! correspondences.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::consensus::robust::mad;
use crate::consensus::Consensus;
use crate::error::{Error, Result};
use crate::predictions::{Modality, Predictions};

/// Which voxels to score.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VoxelSet {
    /// The held-out voxels, never used as guidance targets (the paper's protocol).
    Heldout,
    /// Every voxel.
    All,
}

impl std::str::FromStr for VoxelSet {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "heldout" => Ok(VoxelSet::Heldout),
            "all" => Ok(VoxelSet::All),
            _ => Err(format!("unknown voxel set `{s}` (heldout, all)")),
        }
    }
}

/// The score of one modality.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModalityScore {
    /// Mean C_v over scored voxels (lower is more consistent).
    pub mad: f64,
    /// Standard deviation of C_v over scored voxels.
    pub mad_std: f64,
    /// Median C_v.
    pub mad_median: f64,
}

/// Consistency of a set of predictions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConsistencyReport {
    /// Which voxels were candidates.
    pub voxels: VoxelSet,
    /// Voxels visible in >= 2 views, scored.
    pub voxels_scored: usize,
    /// Candidate voxels visible in fewer than 2 views, skipped.
    pub voxels_skipped: usize,
    /// Mean number of views per scored voxel.
    pub mean_views_per_scored_voxel: f64,
    /// Per modality present in both the predictions and the consensus file.
    #[serde(flatten)]
    pub modalities: BTreeMap<String, ModalityScore>,
}

/// Scores `predictions` (already matched to `consensus.views` by name) on the chosen voxels.
pub fn consistency(
    consensus: &Consensus,
    predictions: &Predictions,
    set: VoxelSet,
) -> Result<ConsistencyReport> {
    if predictions.views.len() != consensus.views.len() {
        return Err(Error::input(format!(
            "the predictions hold {} views, the consensus {}",
            predictions.views.len(),
            consensus.views.len()
        )));
    }
    let vis = &consensus.visibility;
    // Runs of the visibility list (grouped by voxel) for the chosen voxels.
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    for k in 1..=vis.voxel.len() {
        if k == vis.voxel.len() || vis.voxel[k] != vis.voxel[start] {
            let v = vis.voxel[start] as usize;
            if set == VoxelSet::All || consensus.heldout[v] {
                runs.push((start, k));
            }
            start = k;
        }
    }
    let candidates = match set {
        VoxelSet::All => consensus.len(),
        VoxelSet::Heldout => consensus.heldout.iter().filter(|&&h| h).count(),
    };
    let scored: Vec<(usize, usize)> = runs.into_iter().filter(|(a, b)| b - a >= 2).collect();
    let mut report = ConsistencyReport {
        voxels: set,
        voxels_scored: scored.len(),
        voxels_skipped: candidates - scored.len(),
        mean_views_per_scored_voxel: if scored.is_empty() {
            0.0
        } else {
            scored.iter().map(|(a, b)| (b - a) as f64).sum::<f64>() / scored.len() as f64
        },
        modalities: BTreeMap::new(),
    };
    for m in Modality::ALL {
        let Some(maps) = predictions.get(m) else {
            continue;
        };
        let c = m.channels();
        let per_voxel: Vec<f64> = scored
            .par_iter()
            .map_init(
                || (Vec::new(), Vec::new()),
                |(vals, scratch): &mut (Vec<f32>, Vec<f32>), &(a, b)| {
                    let mut buf = [0f32; 3];
                    let mut total = 0.0;
                    for ch in 0..c {
                        vals.clear();
                        for k in a..b {
                            let view = vis.view[k] as usize;
                            let [iu, iv] = vis.image_uv[k];
                            let (u, v) = predictions.views[view].from_image(iu as f64, iv as f64);
                            maps[view].bilinear(u, v, &mut buf);
                            vals.push(buf[ch]);
                        }
                        total += mad(vals, scratch).unwrap_or(0.0) as f64;
                    }
                    total / c as f64
                },
            )
            .collect();
        if per_voxel.is_empty() {
            continue;
        }
        let n = per_voxel.len() as f64;
        let mean = per_voxel.iter().sum::<f64>() / n;
        let var = per_voxel.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let mut sorted: Vec<f32> = per_voxel.iter().map(|&x| x as f32).collect();
        let median = crate::consensus::robust::median(&mut sorted).unwrap_or(0.0) as f64;
        report.modalities.insert(
            m.name().to_string(),
            ModalityScore {
                mad: mean,
                mad_std: var.sqrt(),
                mad_median: median,
            },
        );
    }
    Ok(report)
}
