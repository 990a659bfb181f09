//! Phase 2 of the paper: voxel consensus (section 3.3, eq. 1-2) and the per-view guidance
//! targets, as `shared/notes/method.md` reads it.
//!
//! confidence filter -> voxel size (median NN distance) -> voxels (n_min, held-out split) ->
//! weighted median and MAD per voxel -> visibility of every voxel in every view -> targets
//! (outlier rejection, weights) per view and modality.

pub mod confidence;
pub mod file;
pub mod robust;
pub mod spacing;
pub mod targets;
pub mod visibility;
pub mod voxels;

use std::collections::BTreeMap;
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::grid::ViewGrid;
use crate::predictions::{Modality, Predictions};
use crate::rng::{hash_str, mix64};
use confidence::{ConfMode, TAU_C};
use robust::{scaled_mad, weighted_median};
use targets::{is_outlier, observation_weight, target_weight, OUTLIER_K, SIGMA_FLOOR};
use visibility::{DepthView, EPS_VISIBILITY};
use voxels::{split_heldout, voxelize, Observations, HOLDOUT, N_MIN};

/// Default voxel multiple alpha: delta = alpha * median NN distance (section 3.3).
pub const ALPHA: f64 = 2.5;
/// Default number of query points for the median NN estimate.
pub const NN_SAMPLES: usize = 50_000;

/// Settings of phase 2; the defaults are the paper's (section 3.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConsensusConfig {
    /// How `tau_c` applies to the confidences.
    pub conf_mode: ConfMode,
    /// Confidence threshold tau_c.
    pub tau_c: f64,
    /// Voxel multiple alpha.
    pub alpha: f64,
    /// Fixed voxel side, overriding alpha.
    pub voxel_size: Option<f64>,
    /// Minimum distinct views per voxel.
    pub n_min: usize,
    /// Share of voxels held out for evaluation.
    pub holdout: f64,
    /// Seed of the held-out split and of the NN query sample.
    pub seed: u64,
    /// Relative depth tolerance of eq. 2.
    pub eps: f64,
    /// Outlier multiple k.
    pub outlier_k: f64,
    /// Floor on sigma.
    pub sigma_floor: f64,
    /// Query points for the median NN distance.
    pub nn_samples: usize,
}

impl Default for ConsensusConfig {
    fn default() -> Self {
        ConsensusConfig {
            conf_mode: ConfMode::Quantile,
            tau_c: TAU_C,
            alpha: ALPHA,
            voxel_size: None,
            n_min: N_MIN,
            holdout: HOLDOUT,
            seed: 0,
            eps: EPS_VISIBILITY,
            outlier_k: OUTLIER_K,
            sigma_floor: SIGMA_FLOOR,
            nn_samples: NN_SAMPLES,
        }
    }
}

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

/// Every (voxel, view) pair where the voxel is visible (eq. 2), grouped by voxel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Visibility {
    /// Voxel of the pair.
    pub voxel: Vec<u32>,
    /// View of the pair.
    pub view: Vec<u32>,
    /// Projected voxel centre in ORIGINAL-image coordinates, so any prediction grid can be read.
    pub image_uv: Vec<[f32; 2]>,
}

/// Guidance targets of one modality, grouped by view.
#[derive(Clone, Debug, PartialEq)]
pub struct Targets {
    /// The modality.
    pub modality: Modality,
    /// Targets of view i: `offsets[i]..offsets[i + 1]`.
    pub offsets: Vec<u32>,
    /// Voxel of each target.
    pub voxel: Vec<u32>,
    /// Pixel on the view's prediction grid.
    pub pixel: Vec<[f32; 2]>,
    /// Consensus value s_v, `[T, channels]`.
    pub value: Vec<f32>,
    /// Weight w_v^i.
    pub weight: Vec<f32>,
}

impl Targets {
    /// Number of targets of view `i`.
    pub fn count(&self, i: usize) -> usize {
        (self.offsets[i + 1] - self.offsets[i]) as usize
    }
}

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
    /// Eq. 2 for every voxel in every view.
    pub visibility: f64,
    /// Outlier rejection and weights.
    pub targets: f64,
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
            + self.visibility
            + self.targets
    }
}

/// Target counts of one modality.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TargetCounts {
    /// All targets.
    pub total: usize,
    /// Targets per view, in view order.
    pub per_view: BTreeMap<String, usize>,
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
    /// Targets per modality.
    pub targets: BTreeMap<String, TargetCounts>,
    /// Wall time per stage.
    pub seconds: StageSeconds,
    /// Peak resident memory of the process that computed it (filled in by the caller, Linux).
    pub peak_rss_bytes: Option<u64>,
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
    /// Visible pairs of every voxel.
    pub visibility: Visibility,
    /// Targets per modality.
    pub targets: Vec<Targets>,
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
        self.voxel_index[v].map(|i| (i as f64 + 0.5) * self.voxel_size)
    }

    /// The consensus of a modality, if computed.
    pub fn modality(&self, m: Modality) -> Option<&ModalityConsensus> {
        self.modalities.iter().find(|c| c.modality == m)
    }

    /// The targets of a modality, if computed.
    pub fn targets_of(&self, m: Modality) -> Option<&Targets> {
        self.targets.iter().find(|t| t.modality == m)
    }
}

fn check_config(c: &ConsensusConfig) -> Result<()> {
    let bad = |what: &str| Err(Error::input(what.to_string()));
    if !(c.alpha.is_finite() && c.alpha > 0.0) {
        return bad("--alpha must be a positive number");
    }
    if let Some(s) = c.voxel_size {
        if !(s.is_finite() && s > 0.0) {
            return bad("--voxel-size must be a positive number");
        }
    }
    if !(0.0..1.0).contains(&c.holdout) {
        return bad("--holdout must lie in [0, 1)");
    }
    if !(c.eps.is_finite() && c.eps > 0.0) {
        return bad("--eps must be a positive number");
    }
    if !(c.outlier_k.is_finite() && c.outlier_k > 0.0) {
        return bad("--outlier-k must be a positive number");
    }
    if !(c.sigma_floor.is_finite() && c.sigma_floor > 0.0) {
        return bad("--sigma-floor must be a positive number");
    }
    if c.n_min < 1 || c.nn_samples < 1 {
        return bad("--n-min and the NN sample size must be at least 1");
    }
    Ok(())
}

/// Runs phase 2. `predictions` must already be matched to the geometry's views
/// ([`Predictions::matched_to`]).
pub fn run(
    geometry: &Geometry,
    predictions: &Predictions,
    config: &ConsensusConfig,
) -> Result<Consensus> {
    check_config(config)?;
    geometry.validate()?;
    let s = geometry.num_views();
    if s < 2 {
        return Err(Error::input(format!(
            "consensus needs at least 2 views to compare, the geometry has {s}; pass more images"
        )));
    }
    if predictions.views.len() != s {
        return Err(Error::input(format!(
            "the predictions hold {} views but the geometry {s}",
            predictions.views.len()
        )));
    }
    let modalities = predictions.modalities();
    if modalities.is_empty() {
        return Err(Error::input(
            "the predictions hold no albedo, roughness or metallic maps",
        ));
    }
    let mut summary = Summary {
        views: s,
        points_in: s * geometry.pixels_per_view(),
        ..Default::default()
    };

    let t = Instant::now();
    let obs = filter_points(geometry, config, &mut summary)?;
    summary.seconds.filter = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let voxel_size =
        match config.voxel_size {
            Some(size) => size,
            None => {
                let queries = nn_queries(geometry, &obs, config);
                summary.nn_queries = queries.len();
                match spacing::median_nn_distance(&obs.pos, &queries) {
                    Some(d) if d > 0.0 => {
                        summary.median_nn_distance = Some(d);
                        config.alpha * d
                    }
                    Some(_) => return Err(Error::input(
                        "the median nearest-neighbour distance is 0 (most points are duplicates); \
                         pass --voxel-size",
                    )),
                    None => 1.0,
                }
            }
        };
    summary.voxel_size = voxel_size;
    summary.seconds.voxel_size = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let vox = voxelize(&obs, voxel_size, config.n_min);
    let heldout = split_heldout(&vox.index, config.holdout, config.seed);
    summary.voxels = vox.len();
    summary.voxels_dropped_sparse = vox.dropped_sparse;
    summary.points_out_of_range = vox.out_of_range;
    summary.heldout_voxels = heldout.iter().filter(|&&h| h).count();
    if !vox.is_empty() {
        summary.mean_observations_per_voxel = vox.members.len() as f64 / vox.len() as f64;
        summary.mean_views_per_voxel =
            vox.n_views.iter().map(|&n| n as f64).sum::<f64>() / vox.len() as f64;
    }
    summary.seconds.voxels = t.elapsed().as_secs_f64();
    if vox.is_empty() {
        tracing::warn!(
            "no voxel is seen by {} or more views: the views do not overlap (or the confidence filter \
             removed the overlap); the consensus is empty",
            config.n_min
        );
    }

    let t = Instant::now();
    let modality_consensus: Vec<ModalityConsensus> = modalities
        .iter()
        .map(|&m| voxel_consensus(geometry, predictions, &obs, &vox, m))
        .collect();
    summary.seconds.consensus = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let visibility = visibility_pairs(geometry, &vox, config.eps);
    summary.visible_pairs = visibility.voxel.len();
    summary.seconds.visibility = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let targets: Vec<Targets> = modality_consensus
        .iter()
        .map(|mc| {
            let (tg, outliers) =
                build_targets(predictions, &vox, &heldout, &visibility, mc, config);
            let counts = TargetCounts {
                total: tg.voxel.len(),
                per_view: predictions
                    .views
                    .iter()
                    .enumerate()
                    .map(|(i, v)| (v.name.clone(), tg.count(i)))
                    .collect(),
                outliers,
            };
            summary
                .targets
                .insert(mc.modality.name().to_string(), counts);
            tg
        })
        .collect();
    summary.seconds.targets = t.elapsed().as_secs_f64();

    let n_points = (0..vox.len())
        .map(|v| vox.members_of(v).len() as u32)
        .collect();
    Ok(Consensus {
        config: config.clone(),
        views: predictions.views.clone(),
        voxel_size,
        voxel_index: vox.index,
        n_views: vox.n_views,
        n_points,
        heldout,
        modalities: modality_consensus,
        visibility,
        targets,
        summary,
    })
}

/// Step 1: drop non-finite points and points on padding, then apply the confidence filter.
fn filter_points(
    g: &Geometry,
    config: &ConsensusConfig,
    summary: &mut Summary,
) -> Result<Observations> {
    let n = g.pixels_per_view();
    let w = g.width;
    struct Part {
        obs: Observations,
        nonfinite: usize,
        outside: usize,
    }
    let parts: Vec<Part> = (0..g.num_views())
        .into_par_iter()
        .map(|view| {
            let grid = &g.views[view];
            let mut part = Part {
                obs: Observations::default(),
                nonfinite: 0,
                outside: 0,
            };
            for px in 0..n {
                let i = view * n + px;
                let p = [
                    g.world_points[3 * i],
                    g.world_points[3 * i + 1],
                    g.world_points[3 * i + 2],
                ];
                let c = g.world_points_conf[i];
                if !(p.iter().all(|x| x.is_finite()) && c.is_finite()) {
                    part.nonfinite += 1;
                    continue;
                }
                let (iu, iv) = grid.to_image((px % w) as f64, (px / w) as f64);
                if !grid.image_contains(iu, iv) {
                    part.outside += 1;
                    continue;
                }
                part.obs.pos.push(p);
                part.obs.view.push(view as u32);
                part.obs.pixel.push(px as u32);
                part.obs.conf.push(c);
            }
            part
        })
        .collect();
    let mut obs = Observations::default();
    for p in parts {
        summary.points_nonfinite += p.nonfinite;
        summary.points_outside_image += p.outside;
        obs.pos.extend(p.obs.pos);
        obs.view.extend(p.obs.view);
        obs.pixel.extend(p.obs.pixel);
        obs.conf.extend(p.obs.conf);
    }
    if summary.points_nonfinite > 0 {
        tracing::warn!(
            "{} points with NaN or infinite values were dropped",
            summary.points_nonfinite
        );
    }
    let thr = confidence::threshold(config.conf_mode, config.tau_c, &obs.conf)?;
    summary.confidence_threshold = thr as f64;
    let mut k = 0;
    for i in 0..obs.len() {
        if obs.conf[i] >= thr {
            obs.pos[k] = obs.pos[i];
            obs.view[k] = obs.view[i];
            obs.pixel[k] = obs.pixel[i];
            obs.conf[k] = obs.conf[i];
            k += 1;
        }
    }
    obs.pos.truncate(k);
    obs.view.truncate(k);
    obs.pixel.truncate(k);
    obs.conf.truncate(k);
    summary.points_kept = k;
    Ok(obs)
}

/// The NN query sample: each point is chosen by a seeded hash of its view's NAME and its pixel,
/// so the same points are chosen whatever order the views come in.
fn nn_queries(g: &Geometry, obs: &Observations, config: &ConsensusConfig) -> Vec<usize> {
    let n = obs.len();
    if n <= config.nn_samples {
        return (0..n).collect();
    }
    let p = config.nn_samples as f64 / n as f64;
    let limit = (p * u64::MAX as f64) as u64;
    let salt = mix64(config.seed ^ 0x6e6e_2d71_7565_7279);
    let view_hash: Vec<u64> = g.views.iter().map(|v| hash_str(&v.name)).collect();
    (0..n)
        .into_par_iter()
        .filter(|&i| {
            mix64(view_hash[obs.view[i] as usize] ^ mix64(obs.pixel[i] as u64 ^ salt)) < limit
        })
        .collect()
}

/// Per-thread buffers of [`voxel_consensus`]: values, (value, weight) pairs, one channel, MAD.
type Scratch = (Vec<f32>, Vec<(f32, f32)>, Vec<f32>, Vec<f32>);

/// A target candidate: (view, voxel or `u32::MAX` when rejected, pixel, weight).
type Candidate = (u32, u32, [f32; 2], f32);

/// Eq. 1 for one modality: weighted median and scaled MAD per channel over each voxel's
/// observations, the initial prediction read bilinearly at each observation's pixel.
fn voxel_consensus(
    g: &Geometry,
    p: &Predictions,
    obs: &Observations,
    vox: &voxels::Voxels,
    m: Modality,
) -> ModalityConsensus {
    let maps = p.get(m).expect("modality present");
    let c = m.channels();
    let w = g.width;
    let per_voxel: Vec<(Vec<f32>, Vec<f32>)> = (0..vox.len())
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new(), Vec::new(), Vec::new()),
            |(vals, pairs, col, scratch): &mut Scratch, v| {
                let members = vox.members_of(v);
                let nv = vox.n_views[v];
                vals.clear();
                let mut buf = [0f32; 3];
                for &j in members {
                    let j = j as usize;
                    let view = obs.view[j] as usize;
                    let px = obs.pixel[j] as usize;
                    let (u, vv) =
                        g.views[view].map_to(&p.views[view], (px % w) as f64, (px / w) as f64);
                    maps[view].bilinear(u, vv, &mut buf);
                    vals.extend_from_slice(&buf[..c]);
                }
                let mut value = vec![0f32; c];
                let mut sigma = vec![0f32; c];
                for ch in 0..c {
                    pairs.clear();
                    col.clear();
                    for (k, &j) in members.iter().enumerate() {
                        let y = vals[k * c + ch];
                        pairs.push((y, observation_weight(obs.conf[j as usize], nv)));
                        col.push(y);
                    }
                    let s = weighted_median(pairs).unwrap_or(f32::NAN);
                    value[ch] = s;
                    sigma[ch] = scaled_mad(col, s, scratch);
                }
                (value, sigma)
            },
        )
        .collect();
    let mut value = Vec::with_capacity(vox.len() * c);
    let mut sigma = Vec::with_capacity(vox.len() * c);
    for (v, s) in per_voxel {
        value.extend(v);
        sigma.extend(s);
    }
    ModalityConsensus {
        modality: m,
        value,
        sigma,
    }
}

/// Eq. 2 for every voxel in every view.
fn visibility_pairs(g: &Geometry, vox: &voxels::Voxels, eps: f64) -> Visibility {
    let views: Vec<DepthView> = (0..g.num_views())
        .map(|i| DepthView {
            camera: &g.cameras[i],
            depth: g.depth_of(i),
            width: g.width,
            height: g.height,
            grid: &g.views[i],
        })
        .collect();
    let per_voxel: Vec<Vec<(u32, [f32; 2])>> = (0..vox.len())
        .into_par_iter()
        .map(|v| {
            let centre = vox.centre(v);
            views
                .iter()
                .enumerate()
                .filter_map(|(i, dv)| {
                    dv.visible(centre, eps).map(|(u, vv)| {
                        let (iu, iv) = dv.grid.to_image(u, vv);
                        (i as u32, [iu as f32, iv as f32])
                    })
                })
                .collect()
        })
        .collect();
    let mut out = Visibility::default();
    for (v, pairs) in per_voxel.into_iter().enumerate() {
        for (view, uv) in pairs {
            out.voxel.push(v as u32);
            out.view.push(view);
            out.image_uv.push(uv);
        }
    }
    out
}

/// Steps 7-9: for every visible pair of a guidance (not held-out) voxel, read the view's own
/// initial value at the projected centre, reject outliers, weight the rest; group by view.
fn build_targets(
    p: &Predictions,
    vox: &voxels::Voxels,
    heldout: &[bool],
    vis: &Visibility,
    mc: &ModalityConsensus,
    config: &ConsensusConfig,
) -> (Targets, usize) {
    let maps = p.get(mc.modality).expect("modality present");
    let c = mc.modality.channels();
    let s = p.views.len();
    let candidates: Vec<Option<Candidate>> = (0..vis.voxel.len())
        .into_par_iter()
        .map(|k| {
            let v = vis.voxel[k] as usize;
            if heldout[v] {
                return None;
            }
            let view = vis.view[k] as usize;
            let [iu, iv] = vis.image_uv[k];
            let (u, vv) = p.views[view].from_image(iu as f64, iv as f64);
            let mut buf = [0f32; 3];
            maps[view].bilinear(u, vv, &mut buf);
            let cons = &mc.value[v * c..(v + 1) * c];
            let sigma = &mc.sigma[v * c..(v + 1) * c];
            let rejected = is_outlier(&buf[..c], cons, sigma, config.outlier_k, config.sigma_floor)
                || cons.iter().any(|x| !x.is_finite());
            Some((
                view as u32,
                if rejected { u32::MAX } else { v as u32 },
                [u as f32, vv as f32],
                target_weight(vox.n_views[v], sigma, config.sigma_floor),
            ))
        })
        .collect();
    let mut outliers = 0;
    let mut counts = vec![0u32; s + 1];
    for t in candidates.iter().flatten() {
        if t.1 == u32::MAX {
            outliers += 1;
        } else {
            counts[t.0 as usize + 1] += 1;
        }
    }
    for i in 0..s {
        counts[i + 1] += counts[i];
    }
    let total = counts[s] as usize;
    let mut cursor = counts.clone();
    let mut tg = Targets {
        modality: mc.modality,
        offsets: counts,
        voxel: vec![0; total],
        pixel: vec![[0.0; 2]; total],
        value: vec![0.0; total * c],
        weight: vec![0.0; total],
    };
    for &(view, v, px, w) in candidates.iter().flatten() {
        if v == u32::MAX {
            continue;
        }
        let at = cursor[view as usize] as usize;
        cursor[view as usize] += 1;
        tg.voxel[at] = v;
        tg.pixel[at] = px;
        tg.value[at * c..(at + 1) * c]
            .copy_from_slice(&mc.value[v as usize * c..(v as usize + 1) * c]);
        tg.weight[at] = w;
    }
    (tg, outliers)
}
