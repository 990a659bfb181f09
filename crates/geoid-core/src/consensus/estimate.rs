//! Eq. 1: the consensus value and spread of every voxel, for every modality at once.

use rayon::prelude::*;

use super::robust::{median_and_mad, weighted_mean_std};
use super::targets::{observation_weight, view_term};
use super::voxels::{self, Observations};
use super::{on_grid, Estimator, ModalityConsensus};
use crate::grid::ViewGrid;
use crate::map::Tap;
use crate::predictions::{Modality, Predictions};

/// Per-thread buffers of [`voxel_consensus`]: the members' records, their observation
/// weights, one channel's (value, weight) pairs, MAD scratch.
type Scratch = (Vec<Record>, Vec<f32>, Vec<(f32, f32)>, Vec<f32>);

/// The initial prediction at every observation, all modalities' channels interleaved and the
/// observation's confidence after them (a [`Record`] each), read bilinearly at the observation's pixel mapped from the geometry grid to the
/// prediction grid through the original image. An observation off a cropped prediction grid has
/// no prediction: all its channels are NaN, which drops it from every channel's statistics.
///
/// Read in observation order (view by view, row by row) rather than voxel by voxel: each view's
/// maps are then read front to back instead of at random, which at 100+ views is the difference
/// between streaming and a cache miss per map per observation; the confidence rides along so
/// that the voxel pass reads one record per member.
fn sample_observations(
    geo_views: &[ViewGrid],
    geo_width: usize,
    maps: &[&[crate::map::Map]],
    chans: &[usize],
    p: &Predictions,
    obs: &Observations,
) -> Vec<Record> {
    let to_pred: Vec<_> = geo_views
        .iter()
        .zip(&p.views)
        .map(|(g, pv)| g.affine_to(pv))
        .collect();
    let mut samples = vec![[0f32; RECORD]; obs.len()];
    samples
        .par_iter_mut()
        .enumerate()
        .with_min_len(4096)
        .for_each(|(j, record)| {
            // Two floats of room past the channels: each map's read below writes three.
            let mut out = [f32::NAN; RECORD + 2];
            let view = obs.view[j] as usize;
            let px = obs.pixel[j] as usize;
            let (u, vv) = to_pred[view].apply((px % geo_width) as f64, (px / geo_width) as f64);
            let first = &maps[0][view];
            // A prediction grid may be a crop: what lies off it has no prediction.
            if on_grid(first.width, first.height, u, vv) {
                let tap = Tap::new(first.width, first.height, u, vv);
                let mut at = 0;
                for (k, m) in maps.iter().enumerate() {
                    let buf: &mut [f32; 3] = out[at..].first_chunk_mut().expect("room for 3");
                    m[view].read(&tap, buf);
                    at += chans[k];
                }
                out[at..].fill(f32::NAN);
            }
            out[CONF] = obs.conf[j];
            *record = *out.first_chunk().expect("a record's floats");
        });
    samples
}

/// An observation's sample: up to five channels (the modalities present, in order; NaN after
/// them) and its confidence, fixed-size so that every copy of one is a few moves, not a call.
type Record = [f32; RECORD];
const RECORD: usize = 6;
/// Where a record keeps the confidence.
const CONF: usize = RECORD - 1;

/// Eq. 1 for every modality at once: weighted median and scaled MAD per channel over each
/// voxel's observations (their samples from [`sample_observations`]), or with
/// [`Estimator::Mean`] the weighted mean and std.
pub(super) fn voxel_consensus(
    geo_views: &[ViewGrid],
    geo_width: usize,
    p: &Predictions,
    obs: &Observations,
    vox: &voxels::Voxels,
    modalities: &[Modality],
    estimator: Estimator,
) -> Vec<ModalityConsensus> {
    let maps: Vec<&[crate::map::Map]> = modalities
        .iter()
        .map(|&m| p.get(m).expect("modality present"))
        .collect();
    let chans: Vec<usize> = modalities.iter().map(|m| m.channels()).collect();
    let total: usize = chans.iter().sum();
    let samples = sample_observations(geo_views, geo_width, &maps, &chans, p, obs);
    let n = vox.len();
    let mut value = vec![0f32; n * total];
    let mut sigma = vec![0f32; n * total];
    value
        .par_chunks_mut(total)
        .zip(sigma.par_chunks_mut(total))
        .enumerate()
        .for_each_init(
            || (Vec::new(), Vec::new(), Vec::new(), Vec::new()),
            |(vals, weights, pairs, scratch): &mut Scratch, (v, (value, sigma))| {
                let members = vox.members_of(v);
                let term = view_term(vox.n_views[v]);
                vals.clear();
                weights.clear();
                for &j in members {
                    let record = samples[j as usize];
                    vals.push(record);
                    weights.push(observation_weight(record[CONF], term));
                }
                for ch in 0..total {
                    pairs.clear();
                    // Non-finite samples (holes in a prediction, points off a cropped grid) are
                    // not observations.
                    for (record, &w) in vals.iter().zip(weights.iter()) {
                        let y = record[ch];
                        if y.is_finite() {
                            pairs.push((y, w));
                        }
                    }
                    let (s, spread) = match estimator {
                        Estimator::Median => median_and_mad(pairs, scratch),
                        Estimator::Mean => weighted_mean_std(pairs).unwrap_or((f32::NAN, 0.0)),
                    };
                    value[ch] = s;
                    sigma[ch] = spread;
                }
            },
        );
    drop(samples);
    let mut out = Vec::with_capacity(modalities.len());
    let mut first = 0;
    for (k, &m) in modalities.iter().enumerate() {
        let c = chans[k];
        let pick = |a: &[f32]| -> Vec<f32> {
            a.chunks_exact(total)
                .flat_map(|row| row[first..first + c].iter().copied())
                .collect()
        };
        out.push(ModalityConsensus {
            modality: m,
            value: pick(&value),
            sigma: pick(&sigma),
        });
        first += c;
    }
    out
}
