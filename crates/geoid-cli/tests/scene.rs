//! `geoid scene` and `geoid bench consistency` on the committed rendered scenes.

mod common;

use common::{err, ok, tabletop_subset};

#[test]
fn scene_exports_geometry_and_simulated_predictions_and_names_a_missing_file() {
    let dir = tempfile::tempdir().unwrap();
    let scene = tabletop_subset(dir.path(), 3);
    let s = scene.to_str().unwrap();
    let out = dir.path().join("out");
    let o = out.to_str().unwrap();
    ok(&[
        "-q",
        "scene",
        "--scene",
        s,
        "--out",
        o,
        "--geometry",
        "perturbed",
        "--simulate",
    ]);
    assert!(out.join("geometry.safetensors").is_file());
    // The simulated maps and a scene folder as geometry feed the consensus.
    let c = dir.path().join("c.safetensors");
    let sim = out.join("simulated");
    ok(&[
        "-q",
        "consensus",
        "--geometry",
        s,
        "--predictions",
        sim.to_str().unwrap(),
        "--out",
        c.to_str().unwrap(),
    ]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("c.json")).unwrap()).unwrap();
    // True geometry: every surface pixel of 3 views of 384x288 is a point.
    assert_eq!(summary["points_in"], 3 * 384 * 288);
    let cams: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(scene.join("cameras.json")).unwrap())
            .unwrap();
    let view = cams.keys().nth(1).unwrap();
    let missing = scene.join("gt").join(view).join("metallic.png");
    std::fs::remove_file(&missing).unwrap();
    let e = err(&["scene", "--scene", s, "--out", o]);
    assert!(
        e.contains(&missing.display().to_string()) && e.contains("missing"),
        "{e}"
    );
}

#[test]
fn bench_consistency_scores_the_truth_as_consistent() {
    let dir = tempfile::tempdir().unwrap();
    let scene = tabletop_subset(dir.path(), 4);
    let s = scene.to_str().unwrap();
    let out = dir.path().join("bench");
    let gt = scene.join("gt");
    ok(&[
        "-q",
        "bench",
        "consistency",
        "--scene",
        s,
        "--views",
        "3,4",
        "--subsets",
        "2",
        "--predictions",
        gt.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for ext in ["md", "json", "svg", "png"] {
        assert!(out.join(format!("consistency.{ext}")).is_file(), "{ext}");
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("consistency.json")).unwrap())
            .unwrap();
    let rows = r["rows"].as_array().unwrap();
    // 2 geometries x 2 view counts x 3 modalities; 4 of 4 views is a single subset.
    assert_eq!(rows.len(), 12);
    assert_eq!(rows[3]["views"], 4);
    assert_eq!(rows[3]["subsets"], 1);
    assert_eq!(rows[0]["subsets"], 2);
    for row in rows.iter().filter(|r| r["geometry"] == "true") {
        let m = row["modality"].as_str().unwrap();
        let input = row["input_mad"]["mean"].as_f64().unwrap();
        let err = row["consensus_error"]["mean"].as_f64().unwrap();
        // The truth agrees with itself up to texture inside a voxel (measured <= 0.005).
        assert!(input < 0.01 && err < 0.01, "{m}: MAD {input}, error {err}");
        // Writing the consensus at its targets moves the true maps by that texture too: off
        // the truth (albedo PSNR below the 100 dB that a perfect map is capped at, RMSE above
        // 0), but close to it (measured 38.6-39.8 dB, RMSE 0.0016-0.0046).
        let written = row["written_quality"]["mean"].as_f64().unwrap();
        if m == "albedo" {
            assert!(
                (30.0..99.0).contains(&written),
                "albedo written PSNR {written}"
            );
            let ssim = row["written_ssim"]["mean"].as_f64().unwrap();
            assert!((0.95..1.0).contains(&ssim), "albedo written SSIM {ssim}");
        } else {
            assert!(
                written > 0.0 && written < 0.01,
                "{m}: written RMSE {written}"
            );
            assert!(row["written_ssim"].is_null(), "{m}");
        }
    }
}
