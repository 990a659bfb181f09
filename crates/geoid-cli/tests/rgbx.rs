//! `geoid predict --model rgbx` and `geoid run --model rgbx` end to end on a small synthetic
//! scene with the tiny random RGB<->X model of geoid-models' fixtures.

mod common;

use std::path::Path;

use common::{err, ok, small_scene, tiny_model, tiny_model_of};

/// A 4-view synthetic scene with 64 x 48 photos; returns the model folder.
fn scene(d: &Path) -> String {
    small_scene(d);
    tiny_model_of("rgbx-tiny", d).to_str().unwrap().to_string()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn predict_writes_each_asked_modality_and_run_guides_the_three() {
    let d = tempfile::tempdir().unwrap();
    let model = scene(d.path());
    let images = d.path().join("images");
    let out = d.path().join("pred");
    let common = [
        "--model",
        "rgbx",
        "--weights",
        &model,
        "--resolution",
        "32",
        "--steps",
        "2",
        "--device",
        "cpu",
    ];
    let mut args = vec!["-q", "predict", "--images", images.to_str().unwrap()];
    args.extend([
        "--out",
        out.to_str().unwrap(),
        "--modalities",
        "normal,albedo,roughness",
    ]);
    args.extend(common);
    ok(&args);
    let summary = json(&out.join("predict.json"));
    assert_eq!(summary["model"], "rgbx");
    assert_eq!(summary["steps"], 2);
    assert_eq!(
        summary["modalities"],
        serde_json::json!(["albedo", "roughness", "normal"])
    );
    let views: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok().filter(|e| e.path().is_dir()))
        .collect();
    assert_eq!(views.len(), 4);
    for v in &views {
        for f in [
            "albedo.exr",
            "albedo.png",
            "roughness.exr",
            "normal.exr",
            "normal.png",
        ] {
            assert!(v.path().join(f).is_file(), "{}/{f}", v.path().display());
        }
        assert!(!v.path().join("metallic.exr").exists());
    }
    assert!(out.join("predictions.safetensors").is_file());

    let run = d.path().join("run");
    let geometry = d.path().join("geometry.safetensors");
    let mut args = vec![
        "-q",
        "run",
        images.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ];
    args.extend(["--geometry", geometry.to_str().unwrap(), "--lr", "0.5"]);
    args.extend(common);
    ok(&args);
    let summary = json(&run.join("summary.json"));
    assert_eq!(summary["model"], "rgbx");
    let table = summary["consistency"].as_object().unwrap();
    assert_eq!(table.len(), 3, "{table:?}");
    for (m, row) in table {
        let (u, g) = (
            row["unguided_mad"].as_f64().unwrap(),
            row["guided_mad"].as_f64().unwrap(),
        );
        assert!(u.is_finite() && g.is_finite() && u != g, "{m}: {u} {g}");
    }
}

#[test]
fn model_mismatches_are_named() {
    let d = tempfile::tempdir().unwrap();
    scene(d.path());
    let marigold = tiny_model(&d.path().join("m"));
    let images = d.path().join("images");
    let out = d.path().join("o");
    let base = [
        "predict",
        "--images",
        images.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let mut args = base.to_vec();
    args.extend([
        "--model",
        "rgbx",
        "--weights",
        marigold.to_str().unwrap(),
        "--device",
        "cpu",
    ]);
    let msg = err(&args);
    assert!(
        msg.contains("is a Marigold model") && msg.contains("--model"),
        "{msg}"
    );
    let mut args = base.to_vec();
    args.extend([
        "--weights",
        marigold.to_str().unwrap(),
        "--modalities",
        "albedo",
    ]);
    let msg = err(&args);
    assert!(msg.contains("--modalities is RGB<->X's"), "{msg}");
    let mut args = base.to_vec();
    args.extend(["--model", "rgbx", "--modalities", "albedo,depth"]);
    let msg = err(&args);
    assert!(msg.contains("unknown modality 'depth'"), "{msg}");
}

#[test]
fn noise_from_a_file_holds_one_slice_per_modality() {
    use geoid_core::io::safetensors::{SafetensorsWriter, TensorData};
    use geoid_models::noise::seeded;
    let d = tempfile::tempdir().unwrap();
    let model = scene(d.path());
    let images = d.path().join("images");
    // 64 x 48 photos at 32 px: 32 x int(32 * 0.75) = 32 x 24, latent (factor 2) 12 x 16.
    let shape = [4i64, 12, 16];
    let names: Vec<String> = std::fs::read_dir(&images)
        .unwrap()
        .map(|e| {
            e.unwrap()
                .path()
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    // A file whose slice `m` per view is seed `seed_of(m)`'s draw for member m.
    let noise_file = |tag: &str, seed_of: &dyn Fn(usize) -> u64| {
        let mut w = SafetensorsWriter::new();
        let data: Vec<Vec<f32>> = names
            .iter()
            .map(|n| {
                (0..5)
                    .flat_map(|m| {
                        let t = seeded(seed_of(m), n, m, &shape);
                        Vec::<f32>::try_from(t.flatten(0, -1)).unwrap()
                    })
                    .collect()
            })
            .collect();
        for (n, v) in names.iter().zip(&data) {
            w.add(n, &[5, 4, 12, 16], TensorData::F32(v));
        }
        let path = d.path().join(format!("{tag}.safetensors"));
        w.write(&path).unwrap();
        path.to_str().unwrap().to_string()
    };
    // Metallic is slice 3: only that slice holds the seeded run's draw in `own`, and only that
    // one differs from it in `other`.
    let own = noise_file("own", &|m| if m == 3 { 9 } else { 77 });
    let other = noise_file("other", &|m| if m == 3 { 77 } else { 9 });
    let metallic = |tag: &str, extra: [&str; 2]| {
        let out = d.path().join(tag);
        let mut args = vec!["-q", "predict", "--images", images.to_str().unwrap()];
        args.extend([
            "--out",
            out.to_str().unwrap(),
            "--model",
            "rgbx",
            "--weights",
            &model,
        ]);
        args.extend(["--resolution", "32", "--steps", "2", "--device", "cpu"]);
        args.extend(["--modalities", "metallic"]);
        args.extend(extra);
        ok(&args);
        let p = geoid_core::predictions::folder::read_any(&out).unwrap();
        p.get(geoid_core::predictions::Modality::Metallic)
            .unwrap()
            .to_vec()
    };
    let seeded_run = metallic("seeded", ["--seed", "9"]);
    assert_eq!(metallic("own", ["--noise", &own]), seeded_run);
    assert_ne!(metallic("other", ["--noise", &other]), seeded_run);
}
