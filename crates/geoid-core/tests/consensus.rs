//! Phase 2 end to end on the synthetic scene: invariances, bad input, the file round trip.

use geoid_core::consensus::{self, file, Consensus, ConsensusConfig, Summary};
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

/// The consensus of `scene` at the paper's default settings.
fn default_consensus(scene: &SyntheticScene) -> consensus::Consensus {
    consensus::run(
        scene.geometry.clone(),
        &scene.predictions,
        &ConsensusConfig::default(),
    )
    .unwrap()
}

#[test]
fn synthetic_scene_gives_plausible_consensus() {
    let scene = small(6);
    let c = default_consensus(&scene);
    let s = &c.summary;
    assert_eq!(s.points_in, 6 * 98 * 70);
    assert!(s.points_kept > 0 && s.voxels > 100, "{s:?}");
    assert_eq!(s.heldout_voxels, (0.2 * s.voxels as f64).round() as usize);
    // Unperturbed truth is more consistent than the perturbed predictions.
    let pred = consistency(&c, &scene.predictions, VoxelSet::Heldout).unwrap();
    let truth = consistency(&c, &scene.truth, VoxelSet::Heldout).unwrap();
    for m in ["albedo", "roughness"] {
        assert!(truth.modalities[m].mad < pred.modalities[m].mad, "{m}");
    }
}

#[test]
fn view_permutation_gives_identical_consensus() {
    let scene = small(5);
    let config = ConsensusConfig::default();
    let a = consensus::run(scene.geometry.clone(), &scene.predictions, &config).unwrap();
    let order = [3, 0, 4, 2, 1];
    let g: Geometry = scene.geometry.select(&order);
    let p = permute_predictions(&scene.predictions, &order);
    let b = consensus::run(g, &p, &config).unwrap();
    assert_eq!(a.voxel_size, b.voxel_size);
    assert_eq!(a.voxel_index, b.voxel_index);
    assert_eq!(a.n_views, b.n_views);
    assert_eq!(a.heldout, b.heldout);
    assert_eq!(a.modalities, b.modalities);
    for m in Modality::ALL {
        let (ta, tb) = (a.targets_of(m).unwrap(), b.targets_of(m).unwrap());
        let rows = |t: &consensus::Targets, i: usize| {
            let (l, c) = (&t.views[i], m.channels());
            let mut r: Vec<_> = (0..l.len())
                .map(|k| {
                    let value: Vec<u32> = l.value[k * c..(k + 1) * c]
                        .iter()
                        .map(|x| x.to_bits())
                        .collect();
                    (
                        l.pixel[k].map(f32::to_bits),
                        value,
                        l.weight[k].to_bits(),
                        l.voxels[k],
                    )
                })
                .collect();
            r.sort();
            r
        };
        for (new, &old) in order.iter().enumerate() {
            assert!(ta.count(old) > 0);
            assert_eq!(
                rows(ta, old),
                rows(tb, new),
                "targets of view {old} -> {new}"
            );
        }
    }
}

#[test]
fn consensus_file_round_trips_with_summary() {
    let scene = small(4);
    let mut c = default_consensus(&scene);
    c.summary.peak_rss_bytes = Some(123);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.safetensors");
    file::write(&path, &c).unwrap();
    file::write_summary(&path, &c.summary).unwrap();
    let back = file::read(&path).unwrap();
    // All but the run's measurements, which only the JSON beside the file keeps.
    assert!(c.summary.seconds.consensus > 0.0);
    let counts = Summary {
        seconds: Default::default(),
        peak_rss_bytes: None,
        ..c.summary.clone()
    };
    assert_eq!(
        back,
        Consensus {
            summary: counts,
            ..c.clone()
        }
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("c.json")).unwrap()).unwrap();
    assert_eq!(json["voxels"].as_u64().unwrap() as usize, c.len());
    assert_eq!(json["points_in"].as_u64().unwrap(), 4 * 98 * 70);
    assert_eq!(json["peak_rss_bytes"].as_u64(), Some(123));
    assert!(json["seconds"]["consensus"].as_f64().unwrap() > 0.0);
    // A second run writes the same bytes: the file depends on the inputs and settings only.
    let again = dir.path().join("again.safetensors");
    file::write(&again, &default_consensus(&scene)).unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(&again).unwrap()
    );
}

/// A consensus file of format 3 rewritten as format 2 would have held it: the voxel counts
/// behind the targets as u32.
fn as_format_2(bytes: &[u8]) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    let mut names: Vec<String> = header
        .keys()
        .filter(|k| *k != "__metadata__")
        .cloned()
        .collect();
    names.sort_by_key(|k| header[k]["data_offsets"][0].as_u64().unwrap());
    let mut out = Vec::new();
    let mut widened = 0;
    for name in names {
        let t = &mut header[&name];
        let [a, b] = [0, 1].map(|i| t["data_offsets"][i].as_u64().unwrap() as usize);
        let start = out.len();
        if name.ends_with("_target_voxels") && t["dtype"] == "U16" {
            for c in data[a..b].chunks_exact(2) {
                out.extend_from_slice(&(u16::from_le_bytes([c[0], c[1]]) as u32).to_le_bytes());
            }
            t["dtype"] = "U32".into();
            widened += 1;
        } else {
            out.extend_from_slice(&data[a..b]);
        }
        t["data_offsets"] = serde_json::json!([start, out.len()]);
    }
    assert_eq!(widened, 3, "the three modalities' counts were u16");
    header["__metadata__"]["format"] = "geoid-consensus-2".into();
    let mut h = serde_json::to_vec(&header).unwrap();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    [(h.len() as u64).to_le_bytes().to_vec(), h, out].concat()
}

#[test]
fn a_format_2_file_reads_as_the_same_consensus() {
    let scene = small(4);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.safetensors");
    file::write(&path, &default_consensus(&scene)).unwrap();
    let old = dir.path().join("old.safetensors");
    std::fs::write(&old, as_format_2(&std::fs::read(&path).unwrap())).unwrap();
    let (new, old) = (file::read(&path).unwrap(), file::read(&old).unwrap());
    assert!(new.targets.iter().all(|t| t.total() > 100));
    assert_eq!(new, old);
}

#[test]
fn consensus_files_with_targets_off_the_grid_or_not_numbers_are_refused() {
    let scene = small(4);
    let c = default_consensus(&scene);
    assert!(!c.targets[0].views[1].pixel.is_empty());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.safetensors");
    type Spoil = fn(&mut consensus::Consensus);
    let cases: [(Spoil, &str); 5] = [
        (
            |c| c.targets[0].views[1].pixel[0] = [f32::NAN, 1.0],
            "lies at pixel (NaN, 1), off its grid or not a number",
        ),
        (
            |c| c.targets[0].views[1].pixel[0] = [1e9, 1.0],
            "lies at pixel (1000000000, 1), off its grid",
        ),
        (
            |c| c.targets[0].views[1].weight[0] = -1.0,
            "weight that is negative or not a number",
        ),
        (
            |c| c.targets[0].views[1].voxels[0] = u32::MAX,
            "names a voxel beyond the",
        ),
        (
            |c| {
                c.visibility.cameras[2] =
                    geoid_core::camera::Camera::from_f32(&[f32::NAN; 12], &[1.0; 9])
            },
            "the camera of view `img_002` has non-finite entries",
        ),
    ];
    for (spoil, want) in cases {
        let mut bad = c.clone();
        spoil(&mut bad);
        file::write(&path, &bad).unwrap();
        let e = file::read(&path).unwrap_err().to_string();
        assert!(e.contains("c.safetensors") && e.contains(want), "{e}");
    }
}

#[test]
fn one_view_is_a_clear_error() {
    let scene = small(2);
    let g = scene.geometry.select(&[0]);
    let p = permute_predictions(&scene.predictions, &[0]);
    let err = consensus::run(g, &p, &ConsensusConfig::default())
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
    let c = default_consensus(&scene);
    assert_eq!(c.len(), 0);
    assert!(c.summary.voxels_dropped_sparse > 0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.safetensors");
    file::write(&path, &c).unwrap();
    let back = file::read(&path).unwrap();
    assert_eq!(back.len(), 0);
    assert_eq!(back.targets_of(Modality::Albedo).unwrap().total(), 0);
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
        small(3).geometry,
        &scene.predictions,
        &ConsensusConfig::default(),
    )
    .unwrap();
    let c = default_consensus(&scene);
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
    let c = consensus::run(scene.geometry.clone(), &scene.predictions, &config).unwrap();
    assert_eq!(c.voxel_size, 0.1);
    assert_eq!(c.summary.median_nn_distance, None);
    // Every synthetic confidence is > 1 > 0.35: the literal reading keeps every finite point.
    let finite = c.summary.points_in - c.summary.points_nonfinite - c.summary.points_outside_image;
    assert_eq!(c.summary.points_kept, finite);
}

#[test]
fn pixel_targets_merge_the_voxel_targets() {
    use consensus::targets::TargetForm;
    let scene = small(4);
    let run = |form| {
        let config = ConsensusConfig {
            targets: form,
            ..Default::default()
        };
        consensus::run(scene.geometry.clone(), &scene.predictions, &config).unwrap()
    };
    let (px, vx) = (run(TargetForm::Pixel), run(TargetForm::Voxel));
    // Every visible pair is accounted for: held out, off the grid, an outlier, or a target.
    for c in [&px, &vx] {
        let s = &c.summary;
        for m in ["albedo", "roughness", "metallic"] {
            let t = &s.targets[m];
            assert_eq!(
                s.heldout_visible_pairs + s.off_grid_pairs + t.outliers + t.voxel_targets,
                s.visible_pairs,
                "{m}"
            );
        }
        assert!(s.heldout_visible_pairs > 0);
    }
    assert_eq!(
        vx.summary.targets["albedo"].voxel_targets,
        vx.targets_of(Modality::Albedo).unwrap().total()
    );
    for m in Modality::ALL {
        let (tp, tv) = (px.targets_of(m).unwrap(), vx.targets_of(m).unwrap());
        let c = m.channels();
        let (pw, _) = scene.predictions.size_of(0).unwrap();
        for i in 0..4 {
            let (lp, lv) = (&tp.views[i], &tv.views[i]);
            // Every voxel target lands in exactly one merged target.
            let merged: u32 = lp.voxels.iter().sum();
            assert_eq!(merged as usize, lv.len(), "{} view {i}", m.name());
            assert!(lp.len() < lv.len());
            // Recompute each merged target from the voxel targets of its pixel.
            let mut sums = std::collections::HashMap::<usize, (f64, Vec<f64>)>::new();
            for k in 0..lv.len() {
                let [u, v] = lv.pixel[k];
                let key = (v + 0.5) as usize * pw + (u + 0.5) as usize;
                let e = sums.entry(key).or_insert((0.0, vec![0.0; c]));
                e.0 += lv.weight[k] as f64;
                for ch in 0..c {
                    e.1[ch] += lv.weight[k] as f64 * lv.value[k * c + ch] as f64;
                }
            }
            for k in 0..lp.len() {
                let [u, v] = lp.pixel[k];
                let (w, ws) = &sums[&(v as usize * pw + u as usize)];
                assert!(
                    (lp.weight[k] as f64 - w).abs() <= 1e-4 * w,
                    "weight {} vs {w}",
                    lp.weight[k]
                );
                for (ch, s) in ws.iter().enumerate() {
                    assert!((lp.value[k * c + ch] as f64 - s / w).abs() < 1e-5);
                }
            }
        }
    }
    assert_eq!(
        px.summary.targets["albedo"].voxel_targets,
        vx.summary.targets["albedo"].total
    );
}

#[test]
fn eval_scores_predictions_at_any_resolution() {
    let make = |pw, ph| {
        generate(&SyntheticConfig {
            views: 4,
            image_width: 192,
            image_height: 144,
            width: 98,
            height: 70,
            pred_width: pw,
            pred_height: ph,
            ..Default::default()
        })
    };
    let (low, high) = (make(80, 60), make(192, 144));
    let c = consensus::run(
        low.geometry.clone(),
        &low.predictions,
        &ConsensusConfig::default(),
    )
    .unwrap();
    let a = consistency(&c, &low.truth, VoxelSet::Heldout).unwrap();
    let b = consistency(
        &c,
        &high
            .truth
            .clone()
            .matched_to(&c.views, std::path::Path::new("high"))
            .unwrap(),
        VoxelSet::Heldout,
    )
    .unwrap();
    assert_eq!(a.voxels_scored, b.voxels_scored);
    for m in ["albedo", "roughness", "metallic"] {
        let (x, y) = (a.modalities[m].mad, b.modalities[m].mad);
        // The truth at 2.4x the resolution scores the same correspondences nearly the same.
        assert!((x - y).abs() < 0.01, "{m}: {x} at 80x60 vs {y} at 192x144");
    }
    // Wrong view count is a clear error.
    let two = Predictions {
        views: low.truth.views[..2].to_vec(),
        grids_assumed: false,
        maps: low.truth.maps.clone().map(|m| m.map(|l| l[..2].to_vec())),
    };
    let err = consistency(&c, &two, VoxelSet::Heldout)
        .unwrap_err()
        .to_string();
    assert!(err.contains("2 views"), "{err}");
}

#[test]
fn cropped_prediction_grids_and_holes_are_not_read_as_values() {
    let scene = small(4);
    let mut p = scene.predictions.clone();
    // Keep the left half of every prediction map (a crop: same scale, half the columns) and
    // punch a NaN hole into view 0's albedo.
    let (w, h) = p.size_of(0).unwrap();
    let half = w / 2;
    for list in p.maps.iter_mut().flatten() {
        for m in list.iter_mut() {
            let c = m.channels;
            let mut data = Vec::with_capacity(half * h * c);
            for y in 0..h {
                data.extend_from_slice(&m.data[(y * w) * c..(y * w + half) * c]);
            }
            *m = geoid_core::map::Map {
                width: half,
                height: h,
                channels: c,
                data: data.into(),
            };
        }
    }
    for y in 10..30 {
        for x in 5..25 {
            for k in 0..3 {
                p.maps[0].as_mut().unwrap()[0].data[(y * half + x) * 3 + k] = f32::NAN;
            }
        }
    }
    let c = consensus::run(scene.geometry.clone(), &p, &ConsensusConfig::default()).unwrap();
    for t in &c.targets {
        for l in &t.views {
            assert!(
                l.pixel.iter().all(|&[u, _]| u >= 0.0 && u < half as f32),
                "a target off the crop"
            );
            assert!(l.value.iter().chain(&l.weight).all(|x| x.is_finite()));
        }
    }
    // Fewer targets than with the whole maps, but some.
    let full = default_consensus(&scene);
    let (a, b) = (
        c.targets_of(Modality::Albedo).unwrap().total(),
        full.targets_of(Modality::Albedo).unwrap().total(),
    );
    assert!(a > 0 && a < b, "{a} vs {b}");
    let score = consistency(&c, &p, VoxelSet::Heldout).unwrap();
    assert!(score.modalities["albedo"].mad.is_finite());
    assert!(score.modalities["albedo"].voxels_scored <= score.voxels_scored);
}

#[test]
fn heldout_voxels_never_become_targets() {
    let scene = small(3);
    let config = ConsensusConfig {
        holdout: 0.999_999,
        targets: consensus::targets::TargetForm::Voxel,
        ..Default::default()
    };
    let c = consensus::run(scene.geometry.clone(), &scene.predictions, &config).unwrap();
    // round(0.999999 N) = N for N < 500000: every voxel is held out.
    assert_eq!(c.summary.heldout_voxels, c.len());
    assert!(c.summary.heldout_visible_pairs > 0);
    assert_eq!(c.summary.heldout_visible_pairs, c.summary.visible_pairs);
    for t in &c.targets {
        assert_eq!(t.total(), 0);
    }
}

#[test]
fn mean_estimator_and_no_outlier_rejection_are_the_ablations() {
    use consensus::Estimator;
    let scene = small(4);
    let run = |estimator, outlier_k| {
        let config = ConsensusConfig {
            estimator,
            outlier_k,
            ..Default::default()
        };
        consensus::run(scene.geometry.clone(), &scene.predictions, &config).unwrap()
    };
    let median = run(Estimator::Median, consensus::targets::OUTLIER_K);
    let mean = run(Estimator::Mean, consensus::targets::OUTLIER_K);
    let all = run(Estimator::Median, f64::INFINITY);
    // Same voxels; the estimates differ where the views disagree, the mean's spread (std) is
    // not the scaled MAD.
    assert_eq!(median.len(), mean.len());
    let (a, b) = (&median.modalities[0], &mean.modalities[0]);
    let differ = a.value.iter().zip(&b.value).filter(|(x, y)| x != y).count();
    assert!(differ > a.value.len() / 2, "{differ} of {}", a.value.len());
    assert_ne!(a.sigma, b.sigma);
    // With k = inf no visible pair is an outlier, and every non-held-out one is a target.
    let s = &all.summary;
    for m in ["albedo", "roughness", "metallic"] {
        assert!(median.summary.targets[m].outliers > 0, "{m}");
        assert_eq!(s.targets[m].outliers, 0, "{m}");
        assert_eq!(
            s.heldout_visible_pairs + s.off_grid_pairs + s.targets[m].voxel_targets,
            s.visible_pairs,
            "{m}"
        );
    }
}
