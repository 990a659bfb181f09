//! Phase 2 of the paper: voxel consensus (section 3.3, eq. 1-2) and the per-view guidance
//! targets, as `docs/method.md` reads it.
//!
//! confidence filter -> voxel size (median NN distance) -> voxels (n_min, held-out split) ->
//! weighted median and MAD per voxel -> visibility of every voxel in every view -> targets
//! (outlier rejection, weights) per view and modality.

pub mod confidence;
mod config;
mod estimate;
pub mod file;
mod filter;
mod result;
pub mod robust;
pub mod sort;
pub mod spacing;
mod summary;
pub mod target_pass;
pub mod targets;
pub mod visibility;
pub mod voxels;

pub use config::{check_config, ConsensusConfig, Estimator, ALPHA, NN_SAMPLES};
pub use result::{centre_of, on_grid, Consensus, ModalityConsensus, TargetList, Targets};
pub use summary::{StageSeconds, Summary, TargetCounts};

use std::time::Instant;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::predictions::Predictions;
use estimate::voxel_consensus;
use filter::filter_points;
use spacing::nn_queries;
use target_pass::{build_targets, VoxelCells};
use visibility::VisibilityMaps;
use voxels::{split_heldout, voxelize};

/// Runs phase 2. `predictions` must already be matched to the geometry's views
/// ([`Predictions::matched_to`]). The geometry is consumed: its points are dropped (or, when
/// lent, released to their lender) once the observations are drawn from them, which keeps peak
/// memory down at 100+ views; its depth maps stay in the result for eq. 2 at evaluation.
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
