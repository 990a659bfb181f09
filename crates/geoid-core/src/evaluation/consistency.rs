//! Cross-view consistency (section 4.1, "Metrics"): for each scored voxel and the views where it
//! is visible (eq. 2, at least two), `C_v = median_i |Y_i(u) - median_i Y_i(u)|` per channel
//! (plain MAD, no 1.4826; Y read bilinearly at the projected centre), averaged over the
//! modality's channels, then over voxels. Works on ANY predictions: visibility is evaluated on
//! the depth grids kept in the consensus file and mapped through the original image, so
//! baselines at other resolutions are scored on the same correspondences.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::consensus::visibility::DepthView;
use crate::consensus::{on_grid, Consensus};
use crate::error::{Error, Result};
use crate::grid::ViewGrid;
use crate::predictions::{Modality, Predictions};
use crate::stats::mad;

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
    /// Voxels scored for this modality: those with finite values in at least two views (holes
    /// in a prediction are not values).
    pub voxels_scored: usize,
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
    /// Per modality present in the predictions.
    #[serde(flatten)]
    pub modalities: BTreeMap<String, ModalityScore>,
}

/// Where a world point visible in `view` (eq. 2) lands on a prediction grid `grid` of
/// `size` (width, height), mapped through the original image; `None` when it is not visible or
/// falls off that grid (a prediction grid may be a crop: off it, the view has no value there).
pub fn project_visible(
    view: &DepthView,
    grid: &ViewGrid,
    size: (usize, usize),
    point: [f64; 3],
    eps: f64,
) -> Option<(f64, f64)> {
    let (u, v) = view.visible(point, eps)?;
    let (iu, iv) = view.grid.to_image(u, v);
    let (pu, pv) = grid.from_image(iu, iv);
    on_grid(size.0, size.1, pu, pv).then_some((pu, pv))
}

/// Scores `predictions` (already matched to `consensus.views` by name) on the chosen voxels.
pub fn consistency(
    consensus: &Consensus,
    predictions: &Predictions,
    set: VoxelSet,
) -> Result<ConsistencyReport> {
    let s = consensus.views.len();
    if predictions.views.len() != s {
        return Err(Error::input(format!(
            "the predictions hold {} views, the consensus {s}",
            predictions.views.len()
        )));
    }
    let candidates: Vec<usize> = (0..consensus.len())
        .filter(|&v| set == VoxelSet::All || consensus.heldout[v])
        .collect();
    let present: Vec<Modality> = predictions.modalities();
    let maps: Vec<&[crate::map::Map]> = present
        .iter()
        .map(|&m| predictions.get(m).expect("present"))
        .collect();
    let chans: Vec<usize> = present.iter().map(|m| m.channels()).collect();
    let total: usize = chans.iter().sum();
    let eps = consensus.config.eps;
    let vis = &consensus.visibility;
    let views: Vec<_> = (0..s).map(|i| vis.view(i)).collect();
    // Per candidate voxel: its visible views' count and C_v per modality (None when < 2 views;
    // a modality's entry None when some channel has fewer than 2 finite values).
    let per_voxel: Vec<(usize, Option<Vec<Option<f64>>>)> = candidates
        .par_iter()
        .map_init(
            || (Vec::new(), Vec::new(), Vec::new()),
            |(vals, col, scratch): &mut (Vec<f32>, Vec<f32>, Vec<f32>), &v| {
                vals.clear();
                let centre = consensus.centre(v);
                let mut seen = 0;
                let mut buf = [0f32; 3];
                for (i, dv) in views.iter().enumerate() {
                    let first = &maps[0][i];
                    let Some((pu, pv)) = project_visible(
                        dv,
                        &predictions.views[i],
                        (first.width, first.height),
                        centre,
                        eps,
                    ) else {
                        continue;
                    };
                    seen += 1;
                    for (k, m) in maps.iter().enumerate() {
                        m[i].bilinear(pu, pv, &mut buf);
                        vals.extend_from_slice(&buf[..chans[k]]);
                    }
                }
                if seen < 2 {
                    return (seen, None);
                }
                let mut scores = Vec::with_capacity(present.len());
                let mut first = 0;
                for &c in &chans {
                    let mut sum = Some(0.0);
                    for ch in first..first + c {
                        col.clear();
                        col.extend(
                            vals.chunks_exact(total)
                                .map(|row| row[ch])
                                .filter(|y| y.is_finite()),
                        );
                        sum = match (sum, col.len() >= 2) {
                            (Some(acc), true) => mad(col, scratch).map(|m| acc + m as f64),
                            _ => None,
                        };
                    }
                    scores.push(sum.map(|s| s / c as f64));
                    first += c;
                }
                (seen, Some(scores))
            },
        )
        .collect();
    let scored: Vec<(usize, &Vec<Option<f64>>)> = per_voxel
        .iter()
        .filter_map(|(n, s)| s.as_ref().map(|s| (*n, s)))
        .collect();
    let mut report = ConsistencyReport {
        voxels: set,
        voxels_scored: scored.len(),
        voxels_skipped: candidates.len() - scored.len(),
        mean_views_per_scored_voxel: if scored.is_empty() {
            0.0
        } else {
            scored.iter().map(|(n, _)| *n as f64).sum::<f64>() / scored.len() as f64
        },
        modalities: BTreeMap::new(),
    };
    if scored.is_empty() {
        tracing::warn!("no {set:?} voxel is visible in two or more views: nothing to score");
        return Ok(report);
    }
    for (k, m) in present.iter().enumerate() {
        let per: Vec<f64> = scored.iter().filter_map(|(_, s)| s[k]).collect();
        if per.is_empty() {
            tracing::warn!("{}: no voxel has finite values in two views", m.name());
            continue;
        }
        let n = per.len() as f64;
        let mean = per.iter().sum::<f64>() / n;
        let var = per.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let mut sorted: Vec<f32> = per.iter().map(|&x| x as f32).collect();
        let median = crate::stats::median(&mut sorted).unwrap_or(0.0) as f64;
        report.modalities.insert(
            m.name().to_string(),
            ModalityScore {
                mad: mean,
                mad_std: var.sqrt(),
                mad_median: median,
                voxels_scored: per.len(),
            },
        );
    }
    Ok(report)
}
