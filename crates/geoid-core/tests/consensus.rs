//! Phase 2 end to end on the synthetic scene: invariances, bad input, the file round trip.

use geoid_core::consensus::{self, file, ConsensusConfig};
use geoid_core::evaluation::consistency::{consistency, VoxelSet};
use geoid_core::geometry::Geometry;
use geoid_core::predictions::{Modality, Predictions};
use geoid_core::synthetic::{generate, SyntheticConfig, SyntheticScene};

fn small(views: usize) -> SyntheticScene {
    generate(&SyntheticConfig {
        views,
        image_width: 192,
        image_height: 144,
        width: 98,
        height: 70,
        pred_width: 80,
        pred_height: 60,
        ..Default::default()
    })
}

fn permute_predictions(p: &Predictions, order: &[usize]) -> Predictions {
    Predictions {
        views: order.iter().map(|&i| p.views[i].clone()).collect(),
        grids_assumed: p.grids_assumed,
        maps: p
            .maps
            .clone()
            .map(|m| m.map(|list| order.iter().map(|&i| list[i].clone()).collect())),
    }
}

#[test]
fn synthetic_scene_gives_plausible_consensus() {
    let scene = small(6);
    let c = consensus::run(
        &scene.geometry,
        &scene.predictions,
        &ConsensusConfig::default(),
    )
    .unwrap();
    let s = &c.summary;
    eprintln!("{}", serde_json::to_string_pretty(s).unwrap());
    assert_eq!(s.points_in, 6 * 98 * 70);
    assert!(s.points_kept > 0 && s.voxels > 100, "{s:?}");
    assert_eq!(s.heldout_voxels, (0.2 * s.voxels as f64).round() as usize);
    // Unperturbed truth is more consistent than the perturbed predictions.
    let pred = consistency(&c, &scene.predictions, VoxelSet::Heldout).unwrap();
    let truth = consistency(&c, &scene.truth, VoxelSet::Heldout).unwrap();
    eprintln!("{pred:?}\n{truth:?}");
    for m in ["albedo", "roughness"] {
        assert!(truth.modalities[m].mad < pred.modalities[m].mad, "{m}");
    }
}

#[test]
fn view_permutation_gives_identical_consensus() {
    let scene = small(5);
    let config = ConsensusConfig::default();
    let a = consensus::run(&scene.geometry, &scene.predictions, &config).unwrap();
    let order = [3, 0, 4, 2, 1];
    let g: Geometry = scene.geometry.select(&order);
    let p = permute_predictions(&scene.predictions, &order);
    let b = consensus::run(&g, &p, &config).unwrap();
    assert_eq!(a.voxel_size, b.voxel_size);
    assert_eq!(a.voxel_index, b.voxel_index);
    assert_eq!(a.n_views, b.n_views);
    assert_eq!(a.heldout, b.heldout);
    assert_eq!(a.modalities, b.modalities);
    for m in Modality::ALL {
        let (ta, tb) = (a.targets_of(m).unwrap(), b.targets_of(m).unwrap());
        for (new, &old) in order.iter().enumerate() {
            let mut ra: Vec<_> = (ta.offsets[old]..ta.offsets[old + 1])
                .map(|k| (ta.voxel[k as usize], ta.weight[k as usize].to_bits()))
                .collect();
            let mut rb: Vec<_> = (tb.offsets[new]..tb.offsets[new + 1])
                .map(|k| (tb.voxel[k as usize], tb.weight[k as usize].to_bits()))
                .collect();
            ra.sort();
            rb.sort();
            assert_eq!(ra, rb, "targets of view {old} -> {new}");
        }
    }
}

#[test]
fn consensus_file_round_trips_with_summary() {
    let scene = small(4);
    let c = consensus::run(
        &scene.geometry,
        &scene.predictions,
        &ConsensusConfig::default(),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.safetensors");
    file::write(&path, &c).unwrap();
    file::write_summary(&path, &c.summary).unwrap();
    let back = file::read(&path).unwrap();
    assert_eq!(back, c);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("c.json")).unwrap()).unwrap();
    assert_eq!(json["voxels"].as_u64().unwrap() as usize, c.len());
    assert_eq!(json["points_in"].as_u64().unwrap(), 4 * 98 * 70);
}

#[test]
fn one_view_is_a_clear_error() {
    let scene = small(2);
    let g = scene.geometry.select(&[0]);
    let p = permute_predictions(&scene.predictions, &[0]);
    let err = consensus::run(&g, &p, &ConsensusConfig::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("at least 2 views"), "{err}");
}

#[test]
fn no_overlap_gives_an_empty_valid_file() {
    let mut scene = small(2);
    // Move view 1's points far away: no voxel is shared.
    let n = scene.geometry.pixels_per_view();
    for v in &mut scene.geometry.world_points[n * 3..] {
        *v += 1000.0;
    }
    let c = consensus::run(
        &scene.geometry,
        &scene.predictions,
        &ConsensusConfig::default(),
    )
    .unwrap();
    assert_eq!(c.len(), 0);
    assert!(c.summary.voxels_dropped_sparse > 0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.safetensors");
    file::write(&path, &c).unwrap();
    let back = file::read(&path).unwrap();
    assert_eq!(back.len(), 0);
    assert_eq!(
        back.targets_of(Modality::Albedo).unwrap().offsets,
        vec![0, 0, 0]
    );
    let score = consistency(&back, &scene.predictions, VoxelSet::Heldout).unwrap();
    assert_eq!((score.voxels_scored, score.voxels_skipped), (0, 0));
}

#[test]
fn non_finite_points_are_dropped_and_counted() {
    let mut scene = small(3);
    scene.geometry.world_points[0] = f32::NAN;
    scene.geometry.world_points[4] = f32::INFINITY;
    scene.geometry.world_points_conf[7] = f32::NAN;
    let base = consensus::run(
        &small(3).geometry,
        &scene.predictions,
        &ConsensusConfig::default(),
    )
    .unwrap();
    let c = consensus::run(
        &scene.geometry,
        &scene.predictions,
        &ConsensusConfig::default(),
    )
    .unwrap();
    assert_eq!(
        c.summary.points_nonfinite,
        base.summary.points_nonfinite + 3
    );
    assert!(c.modalities[0].value.iter().all(|v| v.is_finite()));
}

#[test]
fn fixed_voxel_size_and_absolute_filter_are_honoured() {
    let scene = small(3);
    let config = ConsensusConfig {
        voxel_size: Some(0.1),
        conf_mode: consensus::confidence::ConfMode::Absolute,
        tau_c: 0.35,
        ..Default::default()
    };
    let c = consensus::run(&scene.geometry, &scene.predictions, &config).unwrap();
    assert_eq!(c.voxel_size, 0.1);
    assert_eq!(c.summary.median_nn_distance, None);
    // Every synthetic confidence is > 1 > 0.35: the literal reading keeps every finite point.
    let finite = c.summary.points_in - c.summary.points_nonfinite - c.summary.points_outside_image;
    assert_eq!(c.summary.points_kept, finite);
}
