//! Phase 2 of the paper: voxel consensus (section 3.3, eq. 1-2) and the per-view guidance
//! targets, as `shared/notes/method.md` reads it.
//!
//! confidence filter -> voxel size (median NN distance) -> voxels (n_min, held-out split) ->
//! weighted median and MAD per voxel -> visibility of every voxel in every view -> targets
//! (outlier rejection, weights) per view and modality.

pub mod confidence;
pub mod file;
pub mod robust;
pub mod sort;
pub mod spacing;
pub mod target_pass;
pub mod targets;
pub mod visibility;
pub mod voxels;

use std::collections::BTreeMap;
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::grid::ViewGrid;
use crate::map::Tap;
use crate::predictions::{Modality, Predictions};
use crate::rng::{hash_str, mix64};
use confidence::{ConfMode, TAU_C};
use robust::{scaled_mad, weighted_mean_std, weighted_median};
use target_pass::{build_targets, VoxelCells};
use targets::{observation_weight, TargetForm, OUTLIER_K, SIGMA_FLOOR};
use visibility::{VisibilityMaps, EPS_VISIBILITY};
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
    /// Target representation.
    pub targets: TargetForm,
    /// Estimator of a voxel's consensus and spread.
    pub estimator: Estimator,
}

/// How a voxel's observations become its consensus value and spread.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// Eq. 1: weighted median and 1.4826 x MAD (the paper's).
    #[default]
    Median,
    /// Weighted mean and weighted standard deviation (the paper's table 3 ablation).
    Mean,
}

impl std::str::FromStr for Estimator {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "median" => Ok(Estimator::Median),
            "mean" => Ok(Estimator::Mean),
            _ => Err(format!("unknown estimator `{s}` (median, mean)")),
        }
    }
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
            targets: TargetForm::Pixel,
            estimator: Estimator::Median,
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

/// Checks every setting, for a run and for a consensus file read back.
pub fn check_config(c: &ConsensusConfig) -> Result<()> {
    let bad = |what: &str| Err(Error::input(what.to_string()));
    if !c.tau_c.is_finite() {
        return bad("--tau-c must be a finite number");
    }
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
    // Infinity is allowed: no outlier rejection (the paper's ablation).
    if c.outlier_k.is_nan() || c.outlier_k <= 0.0 {
        return bad("--outlier-k must be a positive number (inf: no outlier rejection)");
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
/// ([`Predictions::matched_to`]). The geometry is consumed: its points are dropped once the
/// observations are drawn from them, which keeps peak memory down at 100+ views.
pub fn run(
    geometry: Geometry,
    predictions: &Predictions,
    config: &ConsensusConfig,
) -> Result<Consensus> {
    run_with_progress(geometry, predictions, config, &mut |_| {})
}

/// [`run`], naming each stage to `progress` as it starts (for a progress display: at 100+ views
/// the run takes tens of seconds).
pub fn run_with_progress(
    geometry: Geometry,
    predictions: &Predictions,
    config: &ConsensusConfig,
    progress: &mut dyn FnMut(&str),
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
        target_form: Some(config.targets),
        estimator: Some(config.estimator),
        ..Default::default()
    };

    progress("confidence filter");
    let t = Instant::now();
    let mut obs = filter_points(&geometry, config, &mut summary)?;
    // Only what eq. 2 needs stays; the points and confidences go now.
    let Geometry {
        views: geo_views,
        width: geo_width,
        height: geo_height,
        depth,
        cameras,
        world_points,
        world_points_conf,
        depth_conf,
    } = geometry;
    drop((world_points, world_points_conf, depth_conf));
    let visibility = VisibilityMaps {
        grids: geo_views.clone(),
        width: geo_width,
        height: geo_height,
        depth,
        // At the f32 precision the consensus file stores, so that eq. 2 evaluated later from the
        // file decides exactly as it did here.
        cameras: cameras
            .iter()
            .map(|c| Camera::from_f32(&c.extrinsic_f32(), &c.intrinsic_f32()))
            .collect(),
    };
    summary.seconds.filter = t.elapsed().as_secs_f64();

    progress("voxel size (median nearest-neighbour distance)");
    let t = Instant::now();
    let voxel_size =
        match config.voxel_size {
            Some(size) => size,
            None => {
                let queries = nn_queries(&geo_views, &obs, config);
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
                    None => {
                        tracing::warn!(
                            "fewer than two points survive the confidence filter: nothing to \
                             compare, the consensus is empty"
                        );
                        1.0
                    }
                }
            }
        };
    summary.voxel_size = voxel_size;
    summary.seconds.voxel_size = t.elapsed().as_secs_f64();

    progress("voxels");
    let t = Instant::now();
    let vox = voxelize(&obs, voxel_size, config.n_min);
    // Positions are done with; the consensus below needs the room for its samples.
    drop(std::mem::take(&mut obs.pos));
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
    let kept = obs.view.len();
    if vox.is_empty() && kept > 0 && vox.out_of_range * 2 >= kept {
        tracing::warn!(
            "{} of {kept} points fall outside the voxel grid at a voxel size of {voxel_size:e} \
             (their voxel indices would overflow): the voxel size is far too small for this scene; \
             leave --voxel-size unset (alpha x the median NN distance) or pass a larger one. The \
             consensus is empty",
            vox.out_of_range
        );
    } else if vox.is_empty() {
        tracing::warn!(
            "no voxel is seen by {} or more views: the views do not overlap (or the confidence filter \
             removed the overlap); the consensus is empty",
            config.n_min
        );
    }

    progress("weighted medians and MADs");
    let t = Instant::now();
    let modality_consensus = voxel_consensus(
        &geo_views,
        geo_width,
        predictions,
        &obs,
        &vox,
        &modalities,
        config.estimator,
    );
    drop(obs);
    summary.seconds.consensus = t.elapsed().as_secs_f64();

    progress("visibility and targets");
    let t = Instant::now();
    let n_points: Vec<u32> = (0..vox.len())
        .map(|v| vox.members_of(v).len() as u32)
        .collect();
    let voxels::Voxels {
        index,
        n_views,
        members,
        starts,
        ..
    } = vox;
    drop((members, starts));
    let cells = VoxelCells {
        index: &index,
        n_views: &n_views,
        heldout: &heldout,
        size: voxel_size,
    };
    let targets = build_targets(
        &visibility,
        predictions,
        &cells,
        &modality_consensus,
        config,
        &mut summary,
    );
    summary.seconds.visibility_targets = t.elapsed().as_secs_f64();
    if !index.is_empty() {
        for (m, counts) in summary.targets.iter().filter(|(_, c)| c.total == 0) {
            tracing::warn!(
                "no {m} targets although {} voxels were found: every {m} prediction on them is NaN, \
                 infinite or an outlier, or no voxel is visible in a view (depth NaN or behind the \
                 camera); the guided pass will leave {m} as it is ({} outliers)",
                index.len(),
                counts.outliers
            );
        }
    }

    Ok(Consensus {
        config: config.clone(),
        views: predictions.views.clone(),
        voxel_size,
        voxel_index: index,
        n_views,
        n_points,
        heldout,
        modalities: modality_consensus,
        targets,
        visibility,
        summary,
    })
}

/// Step 1: drop non-finite points and points on padding, then apply the confidence filter.
/// Two passes over the views (count, then fill in place) so that no per-view copy of the
/// observations is ever concatenated.
fn filter_points(
    g: &Geometry,
    config: &ConsensusConfig,
    summary: &mut Summary,
) -> Result<Observations> {
    let n = g.pixels_per_view();
    let w = g.width;
    let valid = |view: usize, px: usize| -> Option<usize> {
        let i = view * n + px;
        let p = &g.world_points[3 * i..3 * i + 3];
        if !(p.iter().all(|x| x.is_finite()) && g.world_points_conf[i].is_finite()) {
            return None;
        }
        Some(i)
    };
    // Whether a grid pixel lies on the original image is one test per column and one per row
    // (the grid map is per axis), so it is decided once per column and row of each view rather
    // than with two divisions per pixel; 0 lies inside on the other axis of any image.
    let on_image: Vec<(Vec<bool>, Vec<bool>)> = g
        .views
        .iter()
        .map(|grid| {
            let cols = (0..w)
                .map(|x| grid.image_contains(grid.to_image(x as f64, 0.0).0, 0.0))
                .collect();
            let rows = (0..g.height)
                .map(|y| grid.image_contains(0.0, grid.to_image(0.0, y as f64).1))
                .collect();
            (cols, rows)
        })
        .collect();
    let inside = |view: usize, px: usize| -> bool {
        let (cols, rows) = &on_image[view];
        cols[px % w] && rows[px / w]
    };
    // Pass 1: the candidate confidences (for the quantile) and the drop counts.
    let parts: Vec<(Vec<f32>, usize, usize)> = (0..g.num_views())
        .into_par_iter()
        .map(|view| {
            let mut conf = Vec::with_capacity(n);
            let (mut nonfinite, mut outside) = (0, 0);
            for px in 0..n {
                match valid(view, px) {
                    None => nonfinite += 1,
                    Some(_) if !inside(view, px) => outside += 1,
                    Some(i) => conf.push(g.world_points_conf[i]),
                }
            }
            (conf, nonfinite, outside)
        })
        .collect();
    summary.points_nonfinite = parts.iter().map(|p| p.1).sum();
    summary.points_outside_image = parts.iter().map(|p| p.2).sum();
    if summary.points_nonfinite > 0 {
        tracing::warn!(
            "{} points with NaN or infinite values were dropped",
            summary.points_nonfinite
        );
    }
    let thr = {
        let all: Vec<&[f32]> = parts.iter().map(|p| p.0.as_slice()).collect();
        confidence::threshold(config.conf_mode, config.tau_c, &all)?
    };
    summary.confidence_threshold = thr as f64;
    let counts: Vec<usize> = parts
        .par_iter()
        .map(|p| p.0.iter().filter(|&&c| c >= thr).count())
        .collect();
    drop(parts);
    let total: usize = counts.iter().sum();
    summary.points_kept = total;
    // Pass 2: fill each view's slice of the output in parallel.
    let mut obs = Observations {
        pos: vec![[0.0; 3]; total],
        view: vec![0; total],
        pixel: vec![0; total],
        conf: vec![0.0; total],
    };
    {
        let mut slices = Vec::with_capacity(counts.len());
        let (mut pos, mut view, mut pixel, mut conf) = (
            obs.pos.as_mut_slice(),
            obs.view.as_mut_slice(),
            obs.pixel.as_mut_slice(),
            obs.conf.as_mut_slice(),
        );
        for &c in &counts {
            let (a, b) = pos.split_at_mut(c);
            let (e, f) = view.split_at_mut(c);
            let (h, i) = pixel.split_at_mut(c);
            let (k, l) = conf.split_at_mut(c);
            slices.push((a, e, h, k));
            (pos, view, pixel, conf) = (b, f, i, l);
        }
        slices
            .into_par_iter()
            .enumerate()
            .for_each(|(v, (pos, view, pixel, conf))| {
                let mut k = 0;
                for px in 0..n {
                    let Some(i) = valid(v, px) else { continue };
                    let c = g.world_points_conf[i];
                    if c >= thr && inside(v, px) {
                        pos[k] = [
                            g.world_points[3 * i],
                            g.world_points[3 * i + 1],
                            g.world_points[3 * i + 2],
                        ];
                        view[k] = v as u32;
                        pixel[k] = px as u32;
                        conf[k] = c;
                        k += 1;
                    }
                }
            });
    }
    Ok(obs)
}

/// The NN query sample: each point is chosen by a seeded hash of its view's NAME and its pixel,
/// so the same points are chosen whatever order the views come in.
fn nn_queries(views: &[ViewGrid], obs: &Observations, config: &ConsensusConfig) -> Vec<usize> {
    let n = obs.len();
    if n <= config.nn_samples {
        return (0..n).collect();
    }
    let p = config.nn_samples as f64 / n as f64;
    let limit = (p * u64::MAX as f64) as u64;
    let salt = mix64(config.seed ^ 0x6e6e_2d71_7565_7279);
    let view_hash: Vec<u64> = views.iter().map(|v| hash_str(&v.name)).collect();
    (0..n)
        .into_par_iter()
        .filter(|&i| {
            mix64(view_hash[obs.view[i] as usize] ^ mix64(obs.pixel[i] as u64 ^ salt)) < limit
        })
        .collect()
}

/// Per-thread buffers of [`voxel_consensus`]: sampled values, observation weights, (value,
/// weight) pairs, one channel, MAD scratch.
type Scratch = (Vec<f32>, Vec<f32>, Vec<(f32, f32)>, Vec<f32>, Vec<f32>);

/// The initial prediction at every observation, all modalities' channels interleaved and the
/// observation's confidence after them, `[N, channels + 1]`, read bilinearly at the observation's pixel mapped from the geometry grid to the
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
) -> Vec<f32> {
    let total: usize = chans.iter().sum();
    let to_pred: Vec<_> = geo_views
        .iter()
        .zip(&p.views)
        .map(|(g, pv)| g.affine_to(pv))
        .collect();
    let mut samples = vec![0f32; obs.len() * (total + 1)];
    samples
        .par_chunks_mut(total + 1)
        .enumerate()
        .with_min_len(4096)
        .for_each(|(j, record)| {
            let (out, conf) = record.split_at_mut(total);
            conf[0] = obs.conf[j];
            let view = obs.view[j] as usize;
            let px = obs.pixel[j] as usize;
            let (u, vv) = to_pred[view].apply((px % geo_width) as f64, (px / geo_width) as f64);
            let first = &maps[0][view];
            // A prediction grid may be a crop: what lies off it has no prediction.
            if !on_grid(first.width, first.height, u, vv) {
                out.fill(f32::NAN);
                return;
            }
            let tap = Tap::new(first.width, first.height, u, vv);
            let mut at = 0;
            for (k, m) in maps.iter().enumerate() {
                let mut buf = [0f32; 3];
                m[view].read(&tap, &mut buf);
                out[at..at + chans[k]].copy_from_slice(&buf[..chans[k]]);
                at += chans[k];
            }
        });
    samples
}

/// Eq. 1 for every modality at once: weighted median and scaled MAD per channel over each
/// voxel's observations (their samples from [`sample_observations`]), or with
/// [`Estimator::Mean`] the weighted mean and std.
fn voxel_consensus(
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
            || (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new()),
            |(vals, weights, pairs, col, scratch): &mut Scratch, (v, (value, sigma))| {
                let members = vox.members_of(v);
                let nv = vox.n_views[v];
                vals.clear();
                weights.clear();
                for &j in members {
                    let record = &samples[j as usize * (total + 1)..][..total + 1];
                    vals.extend_from_slice(&record[..total]);
                    weights.push(observation_weight(record[total], nv));
                }
                for ch in 0..total {
                    pairs.clear();
                    col.clear();
                    // Non-finite samples (holes in a prediction, points off a cropped grid) are
                    // not observations.
                    for (k, &w) in weights.iter().enumerate() {
                        let y = vals[k * total + ch];
                        if y.is_finite() {
                            pairs.push((y, w));
                            col.push(y);
                        }
                    }
                    let (s, spread) = match estimator {
                        Estimator::Median => {
                            let s = weighted_median(pairs).unwrap_or(f32::NAN);
                            (s, scaled_mad(col, s, scratch))
                        }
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
