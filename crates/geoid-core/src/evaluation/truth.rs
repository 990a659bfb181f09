//! What the consensus is worth when the truth is known (rendered scenes): the error of the
//! consensus values against the true maps, and the predictions with the consensus values
//! written at their targets - what a guided pass that met every target exactly would give,
//! the upper bound of phase 3 on the held-out score.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::consensus::Consensus;
use crate::error::{Error, Result};
use crate::evaluation::consistency::project_visible;
use crate::map::round_to_pixel;
use crate::predictions::{Modality, Predictions};
use crate::stats::median;

/// Mean and spread of a per-voxel error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorScore {
    /// Mean over voxels of the channel-averaged |s_v - truth|.
    pub mean: f64,
    /// Standard deviation over voxels.
    pub std: f64,
    /// Voxels scored (visible in at least one view).
    pub voxels: usize,
}

/// `predictions` (matched to `consensus.views`) with each view's target pixels set to the
/// target values. The held-out voxels are never targets, so their score changes only through
/// the bilinear reads that touch a target pixel.
pub fn with_targets(consensus: &Consensus, predictions: &Predictions) -> Result<Predictions> {
    if predictions.views.len() != consensus.views.len() {
        return Err(Error::input(format!(
            "the predictions hold {} views, the consensus {}",
            predictions.views.len(),
            consensus.views.len()
        )));
    }
    let mut out = predictions.clone();
    for t in &consensus.targets {
        let c = t.modality.channels();
        let Some(maps) = out.maps[t.modality.index()].as_mut() else {
            continue;
        };
        for (map, list) in maps.iter_mut().zip(&t.views) {
            for (k, px) in list.pixel.iter().enumerate() {
                if let Some(p) = round_to_pixel(map.width, map.height, px[0] as f64, px[1] as f64) {
                    map.data[p * c..(p + 1) * c].copy_from_slice(&list.value[k * c..(k + 1) * c]);
                }
            }
        }
    }
    Ok(out)
}

/// Per modality of the consensus, the error of every voxel's consensus value against the truth
/// (matched to `consensus.views`): the truth of a voxel is, per channel, the median of the true
/// maps read bilinearly at its projected centre in the views where it is visible (eq. 2).
pub fn consensus_error(
    consensus: &Consensus,
    truth: &Predictions,
) -> Result<BTreeMap<String, ErrorScore>> {
    if truth.views.len() != consensus.views.len() {
        return Err(Error::input(format!(
            "the true maps hold {} views, the consensus {}",
            truth.views.len(),
            consensus.views.len()
        )));
    }
    let vis = &consensus.visibility;
    let views: Vec<_> = (0..vis.len()).map(|i| vis.view(i)).collect();
    let eps = consensus.config.eps;
    let mut out = BTreeMap::new();
    for mc in &consensus.modalities {
        let m: Modality = mc.modality;
        let Some(maps) = truth.get(m) else {
            continue;
        };
        let c = m.channels();
        let per: Vec<f64> = (0..consensus.len())
            .into_par_iter()
            .filter_map(|v| {
                let centre = consensus.centre(v);
                let mut reads: Vec<[f32; 3]> = Vec::new();
                for (i, dv) in views.iter().enumerate() {
                    let map = &maps[i];
                    if let Some((u, vv)) =
                        project_visible(dv, &truth.views[i], (map.width, map.height), centre, eps)
                    {
                        let mut buf = [0f32; 3];
                        map.bilinear(u, vv, &mut buf);
                        reads.push(buf);
                    }
                }
                if reads.is_empty() {
                    return None;
                }
                let mut err = 0.0;
                let mut col = Vec::with_capacity(reads.len());
                for ch in 0..c {
                    col.clear();
                    col.extend(reads.iter().map(|r| r[ch]));
                    let t = median(&mut col)?;
                    err += (mc.value[v * c + ch] - t).abs() as f64;
                }
                Some(err / c as f64)
            })
            .collect();
        if per.is_empty() {
            continue;
        }
        let n = per.len() as f64;
        let mean = per.iter().sum::<f64>() / n;
        let var = per.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        out.insert(
            m.name().to_string(),
            ErrorScore {
                mean,
                std: var.sqrt(),
                voxels: per.len(),
            },
        );
    }
    Ok(out)
}
