//! The rendered scenes of `data/scenes` as ground truth: the loader, the true geometry with the
//! true maps, and the simulated predictor against the truth.

use std::path::{Path, PathBuf};

use geoid_core::consensus::{self, Consensus, ConsensusConfig};
use geoid_core::evaluation::consistency::{consistency, project_visible, VoxelSet};
use geoid_core::evaluation::truth::consensus_error;
use geoid_core::map::Map;
use geoid_core::predictions::{Modality, Predictions};
use geoid_core::scene::simulated::SimulatedConfig;
use geoid_core::scene::{self, select_predictions, view_files, Scene};
use geoid_core::stats::{mad, median};

fn scene_dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/scenes")
        .join(name)
}

/// The first `n` views (name order) of a committed scene, so the tests stay quick.
fn subset(s: &Scene, idx: &[usize]) -> (geoid_core::geometry::Geometry, Predictions) {
    (s.geometry().select(idx), select_predictions(&s.truth, idx))
}

/// A copy of `views` views of the tabletop scene in a temp folder.
fn copy_scene(views: usize) -> (tempfile::TempDir, Vec<String>) {
    let src = scene_dir("tabletop");
    let dir = tempfile::tempdir().unwrap();
    let cams: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(src.join("cameras.json")).unwrap()).unwrap();
    let kept: serde_json::Map<String, serde_json::Value> = cams.into_iter().take(views).collect();
    std::fs::write(
        dir.path().join("cameras.json"),
        serde_json::to_string(&kept).unwrap(),
    )
    .unwrap();
    std::fs::copy(src.join("scene.json"), dir.path().join("scene.json")).unwrap();
    for name in kept.keys() {
        for f in view_files(name) {
            let to = dir.path().join(&f);
            std::fs::create_dir_all(to.parent().unwrap()).unwrap();
            std::fs::copy(src.join(&f), to).unwrap();
        }
    }
    (dir, kept.keys().cloned().collect())
}

#[test]
fn loader_reads_a_scene_and_rejects_a_missing_file_by_name() {
    let (dir, names) = copy_scene(2);
    let s = scene::read(dir.path()).unwrap();
    assert_eq!(s.num_views(), 2);
    assert_eq!((s.width, s.height), (384, 288));
    assert_eq!(s.views[0].name, names[0]);
    // Depth in metres: the tabletop camera stands ~1 m from the objects.
    let valid: Vec<f32> = s.depth[..s.width * s.height]
        .iter()
        .copied()
        .filter(|z| *z > 0.0)
        .collect();
    let mut v = valid.clone();
    let med = median(&mut v).unwrap();
    assert!((0.5..2.0).contains(&med), "median depth {med}");
    for f in view_files(&names[1]) {
        let (dir, _) = copy_scene(2);
        let missing = dir.path().join(&f);
        std::fs::remove_file(&missing).unwrap();
        let err = scene::read(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains(&missing.display().to_string()) && err.contains("missing"),
            "{err}"
        );
    }
    std::fs::remove_file(dir.path().join("scene.json")).unwrap();
    let err = scene::read(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("scene.json") && err.contains("missing"),
        "{err}"
    );
}

/// (MAD over views, consensus value, median of the reads, texture range in the footprint).
type Row = (f32, f32, f32, f32);

/// Per voxel visible in >= 2 views: (plain MAD over views of the reads at the projected centre,
/// consensus value, the reads' median, the largest spread of the true map within `radius` px
/// of the projection in any view), channel 0 of `m`.
fn per_voxel(c: &Consensus, truth: &Predictions, m: Modality) -> Vec<Row> {
    let maps = truth.get(m).unwrap();
    let mc = c.modalities.iter().find(|x| x.modality == m).unwrap();
    let ch = m.channels();
    let vis = &c.visibility;
    let mut out = Vec::new();
    let mut scratch = Vec::new();
    for v in (0..c.len()).filter(|&v| c.heldout[v]) {
        let centre = c.centre(v);
        let mut reads = Vec::new();
        let mut spread = 0f32;
        for (i, map) in maps.iter().enumerate() {
            let dv = vis.view(i);
            let Some((u, vv)) = project_visible(
                &dv,
                &truth.views[i],
                (map.width, map.height),
                centre,
                c.config.eps,
            ) else {
                continue;
            };
            let mut buf = [0f32; 3];
            map.bilinear(u, vv, &mut buf);
            reads.push(buf[0]);
            // The voxel's footprint: half its diagonal projected at the centre's depth.
            let cam = &vis.cameras[i];
            let (_, _, z) = cam.project(centre);
            let radius = (cam.intrinsic[0][0] * c.voxel_size * 0.87 / z).ceil() as i64 + 1;
            spread = spread.max(window_range(map, u, vv, radius));
        }
        if reads.len() < 2 {
            continue;
        }
        let mut r = reads.clone();
        let med = median(&mut r).unwrap();
        out.push((
            mad(&reads, &mut scratch).unwrap(),
            mc.value[v * ch],
            med,
            spread,
        ));
    }
    out
}

/// Max - min of channel 0 over the pixels within `radius` of `(u, v)`.
fn window_range(map: &Map, u: f64, v: f64, radius: i64) -> f32 {
    let (cx, cy) = (u.round() as i64, v.round() as i64);
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for y in (cy - radius).max(0)..=(cy + radius).min(map.height as i64 - 1) {
        for x in (cx - radius).max(0)..=(cx + radius).min(map.width as i64 - 1) {
            let val = map.pixel(x as usize, y as usize)[0];
            lo = lo.min(val);
            hi = hi.max(val);
        }
    }
    hi - lo
}

#[test]
fn true_maps_on_true_geometry_agree_within_the_texture_of_a_voxel() {
    let s = scene::read(&scene_dir("tabletop")).unwrap();
    let idx: Vec<usize> = (0..6).collect();
    let (g, truth) = subset(&s, &idx);
    let c = consensus::run(g, &truth, &ConsensusConfig::default()).unwrap();
    assert!(c.len() > 10_000, "{} voxels", c.len());
    for m in Modality::ALL {
        let rows = per_voxel(&c, &truth, m);
        let (flat, textured): (Vec<&Row>, Vec<&Row>) = rows.iter().partition(|r| r.3 == 0.0);
        // Untextured: every view reads the same value, and the consensus is that value.
        assert!(
            flat.len() > 500,
            "{}: {} untextured voxels",
            m.name(),
            flat.len()
        );
        let exact = flat
            .iter()
            .filter(|r| r.0 == 0.0 && (r.1 - r.2).abs() < 1e-6)
            .count() as f64
            / flat.len() as f64;
        assert!(
            exact > 0.999,
            "{}: {exact} of untextured voxels exact",
            m.name()
        );
        // Textured: the spread over views (plain MAD) and |consensus - median of the reads|
        // stay within the texture's range (max - min of the true map) inside the voxel's
        // footprint, half its diagonal projected, in the views that see it. Measured on these
        // 6 views: 99.95 % (albedo, 20768 voxels), 100 % (roughness, 19698) and 100 %
        // (metallic, 2263, its edges); mean MAD 0.0050 against a mean range of 0.22 (albedo),
        // 0.0006 against 0.14 (roughness). Untextured: 100 % exact (1109, 2179, 19614 voxels).
        if textured.is_empty() {
            continue;
        }
        let within = textured
            .iter()
            .filter(|r| r.0 <= r.3 + 1e-6 && (r.1 - r.2).abs() <= r.3 + 1e-6)
            .count() as f64
            / textured.len() as f64;
        assert!(
            within > 0.99,
            "{}: {within} of textured voxels within bound",
            m.name()
        );
    }
    let report = consistency(&c, &truth, VoxelSet::Heldout).unwrap();
    for (m, score) in &report.modalities {
        assert!(
            score.mad < 0.01,
            "{m}: held-out MAD of the truth {}",
            score.mad
        );
    }
}

/// The view-dependent errors of the simulated predictor (per-view gain, cast and offset,
/// metallic flips, noise) average out as more views pool into a voxel. Measured at a fixed
/// voxel side, since at the paper's adaptive side (alpha x the NN distance of the pooled cloud)
/// a voxel holds ~6 points whatever the view count; and without the shading and highlight
/// leaks, which diffuse shading makes nearly the same in every view (no consensus removes them).
/// Measured: albedo 0.055 -> 0.043, roughness 0.043 -> 0.038, metallic 0.029 -> 0.015.
#[test]
fn simulated_predictor_consensus_improves_with_views() {
    let s = scene::read(&scene_dir("tabletop")).unwrap();
    let sim = SimulatedConfig {
        shading_leak: 0.0,
        highlight_leak: 0.0,
        ..Default::default()
    }
    .predict(&s)
    .unwrap();
    let zero = SimulatedConfig {
        gain_spread: 0.0,
        cast_spread: 0.0,
        shading_leak: 0.0,
        highlight_leak: 0.0,
        roughness_offset: 0.0,
        metal_flip: 0.0,
        noise: 0.0,
        ..Default::default()
    }
    .predict(&s)
    .unwrap();
    assert_eq!(
        zero.maps, s.truth.maps,
        "all knobs at 0 must give the truth"
    );
    // Mean over disjoint subsets, so that the test does not hang on one draw of per-view
    // offsets: four subsets of 3 views against two of 12.
    let err = |sets: &[Vec<usize>]| {
        let config = ConsensusConfig {
            voxel_size: Some(0.01),
            ..Default::default()
        };
        let mut sum = std::collections::BTreeMap::<String, f64>::new();
        for idx in sets {
            let g = s.geometry().select(idx);
            let p = select_predictions(&sim, idx);
            let c = consensus::run(g, &p, &config).unwrap();
            for (m, e) in consensus_error(&c, &select_predictions(&s.truth, idx)).unwrap() {
                *sum.entry(m).or_default() += e.mean / sets.len() as f64;
            }
        }
        sum
    };
    let few = err(&(0..4)
        .map(|k| (3 * k..3 * k + 3).collect())
        .collect::<Vec<_>>());
    let many = err(&(0..2)
        .map(|k| (12 * k..12 * k + 12).collect())
        .collect::<Vec<_>>());
    for m in ["albedo", "roughness", "metallic"] {
        let (a, b) = (few[m], many[m]);
        assert!(b < a, "{m}: consensus error {a} at 3 views, {b} at 12");
    }
}
