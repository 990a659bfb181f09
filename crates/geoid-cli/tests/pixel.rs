//! `geoid train`, `--model pixel`, `geoid demo` and `geoid bench consistency --model pixel`.

mod common;

use std::path::Path;

use common::{err, ok, tabletop_subset};
use geoid_core::io::image::{write_exr, write_png, PngBits};
use geoid_core::map::Map;

/// A render folder as `scripts/training/render_training.py` writes it: `scenes` scenes of
/// `views` views at `size` px, the last view of each seeing some sky (depth 0).
fn renders(dir: &Path, scenes: usize, views: usize, size: usize) {
    for s in 0..scenes {
        let d = dir.join(format!("s{s:05}"));
        std::fs::create_dir_all(&d).unwrap();
        for k in 0..views {
            let px = size * size;
            let ramp = |c: usize| -> Vec<f32> {
                (0..px)
                    .map(|i| ((i % size + c * 3 + s + k) % size) as f32 / size as f32)
                    .collect()
            };
            let rgb = |c: [Vec<f32>; 3]| Map {
                width: size,
                height: size,
                channels: 3,
                data: (0..px).flat_map(|i| [c[0][i], c[1][i], c[2][i]]).collect(),
            };
            let gray = |data: Vec<f32>| Map {
                width: size,
                height: size,
                channels: 1,
                data: data.into(),
            };
            write_png(
                &d.join(format!("{k}.png")),
                &rgb([ramp(0), ramp(1), ramp(2)]),
                PngBits::Eight,
                false,
            )
            .unwrap();
            write_exr(
                &d.join(format!("{k}_albedo.exr")),
                &rgb([ramp(1), ramp(2), ramp(0)]),
            )
            .unwrap();
            write_png(
                &d.join(format!("{k}_roughness.png")),
                &gray(ramp(0)),
                PngBits::Sixteen,
                false,
            )
            .unwrap();
            write_png(
                &d.join(format!("{k}_metallic.png")),
                &gray(vec![0.0; px]),
                PngBits::Sixteen,
                false,
            )
            .unwrap();
            let depth = (0..px)
                .map(|i| if k == views - 1 && i < size { 0.0 } else { 0.5 })
                .collect();
            write_png(
                &d.join(format!("{k}_depth.png")),
                &gray(depth),
                PngBits::Sixteen,
                false,
            )
            .unwrap();
        }
        std::fs::write(d.join("done.json"), format!("{{\"views\": {views}}}")).unwrap();
    }
}

#[test]
fn train_writes_a_model_that_predict_loads() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("renders");
    renders(&data, 2, 2, 16);
    let model = dir.path().join("model");
    let stdout = ok(&[
        "-q",
        "train",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--steps",
        "3",
        "--batch",
        "2",
        "--crop",
        "16",
        "--validate-every",
        "2",
        "--default-steps",
        "2",
        "--default-resolution",
        "16",
    ]);
    assert!(stdout.contains("3 steps"), "{stdout}");
    for f in [
        "model_index.json",
        "unet/config.json",
        "unet/diffusion_pytorch_model.safetensors",
        "scheduler/scheduler_config.json",
        "loss.png",
        "loss.svg",
    ] {
        assert!(model.join(f).is_file(), "{f} missing");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("training.json")).unwrap())
            .unwrap();
    assert_eq!(report["steps"], 3);
    assert_eq!(report["train_views"], 4);
    assert_eq!(report["log"].as_array().unwrap().len(), 3);
    // Validation at steps 2 and 3 (the last); no scene is held out with 2 scenes, so none.
    assert!(report["log"][1]["validation"].is_null());

    // The folder is a model for --model pixel.
    let images = dir.path().join("images");
    std::fs::create_dir_all(&images).unwrap();
    std::fs::copy(data.join("s00000/0.png"), images.join("a.png")).unwrap();
    let predict = |out: &str, extra: &[&str]| -> Vec<String> {
        let base = ["predict", "--images", images.to_str().unwrap(), "--out"];
        let mut args: Vec<String> = base.iter().map(|s| s.to_string()).collect();
        let out = dir.path().join(out);
        args.push(out.to_str().unwrap().to_string());
        args.extend(
            ["--model", "pixel"]
                .iter()
                .chain(extra)
                .map(|s| s.to_string()),
        );
        args
    };
    let run_ok = |args: Vec<String>| ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let run_err = |args: Vec<String>| err(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let trained = ["--weights", model.to_str().unwrap(), "--device", "cpu"];
    run_ok(predict("preds", &trained));
    let preds = dir.path().join("preds");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(preds.join("predict.json")).unwrap())
            .unwrap();
    assert_eq!(summary["steps"], 2);
    assert_eq!(summary["processing_resolution"], 16);
    // Untuned: it samples as trained.
    assert_eq!(summary["noise_scale"], 1.0);
    assert!(preds.join("a/albedo.exr").is_file());

    // A folder that names an impossible noise scale is refused, naming the file.
    let index = model.join("model_index.json");
    let mut fields: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&index).unwrap()).unwrap();
    fields["default_noise_scale"] = serde_json::json!(0.0);
    std::fs::write(&index, fields.to_string()).unwrap();
    let msg = run_err(predict("p0", &trained));
    assert!(
        msg.contains("model_index.json") && msg.contains("default_noise_scale 0"),
        "{msg}"
    );

    // Bad input is named.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let msg = err(&[
        "train",
        "--data",
        empty.to_str().unwrap(),
        "--out",
        dir.path().join("m2").to_str().unwrap(),
    ]);
    assert!(msg.contains("no finished scenes"), "{msg}");
    let msg = run_err(predict("p2", &["--modalities", "albedo"]));
    assert!(msg.contains("--modalities is RGB<->X's"), "{msg}");
}

#[test]
fn demo_and_bench_run_the_embedded_model_on_a_scene() {
    let dir = tempfile::tempdir().unwrap();
    let scene = tabletop_subset(dir.path(), 3);
    let out = dir.path().join("demo");
    let stdout = ok(&[
        "-q",
        "demo",
        "--scene",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--views",
        "3",
        "--device",
        "cpu",
    ]);
    assert!(stdout.contains("| 3 |"), "{stdout}");
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("demo.json")).unwrap()).unwrap();
    let row = &rows[0];
    for m in ["albedo", "roughness", "metallic"] {
        let (u, g) = (
            row["unguided_mad"][m].as_f64().unwrap(),
            row["guided_mad"][m].as_f64().unwrap(),
        );
        assert!(u > 0.0 && u < 0.5 && g > 0.0 && g < 0.5, "{m}: {u} {g}");
        assert_ne!(u, g, "{m}: guidance changed nothing");
    }
    let psnr = row["guided_quality"]["albedo_psnr"].as_f64().unwrap();
    assert!(psnr > 5.0 && psnr < 60.0, "{psnr}");
    for f in [
        "demo.md",
        "demo.png",
        "demo.svg",
        "v3/report.html",
        "geometry.safetensors",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }

    // Two views, one subset, 2 steps at 48 px; `extra` before --out.
    let bench = |name: &str, extra: &[&str]| -> serde_json::Value {
        let out = dir.path().join(name);
        let mut args = vec![
            "-q",
            "bench",
            "consistency",
            "--scene",
            scene.to_str().unwrap(),
            "--model",
            "pixel",
            "--views",
            "2",
            "--subsets",
            "1",
            "--steps",
            "2",
            "--resolution",
            "48",
            "--device",
            "cpu",
        ];
        args.extend_from_slice(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        ok(&args);
        serde_json::from_str(&std::fs::read_to_string(out.join("consistency.json")).unwrap())
            .unwrap()
    };
    let report = bench("bench", &[]);
    assert_eq!(report["model"]["steps"], 2);
    assert_eq!(report["model"]["guided_views"], 4); // 2 views x (true, perturbed)
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6);
    for r in rows {
        assert!(r["guided_mad"]["mean"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["guided_quality"]["mean"].as_f64().unwrap() > 0.0, "{r}");
    }

    // --align-gain guides the same views to other albedo targets.
    let with = bench("bench-aligned", &["--align-gain"]);
    assert_eq!(with["model"]["align_gain"], true);
    assert_eq!(report["model"]["align_gain"], false);
    let albedo = |r: &serde_json::Value| r["rows"][0]["guided_mad"]["mean"].as_f64().unwrap();
    assert_eq!(with["rows"][0]["modality"], "albedo");
    assert_ne!(albedo(&with), albedo(&report));

    // --ensemble 3: both passes take the median of three samples per view, so the unguided
    // maps and with them the consensus differ.
    let ens = bench("bench-ensemble", &["--ensemble", "3"]);
    assert_eq!(ens["model"]["ensemble"], 3);
    assert_eq!(report["model"]["ensemble"], 1);
    let unguided = |r: &serde_json::Value| r["rows"][0]["input_mad"]["mean"].as_f64().unwrap();
    assert_ne!(unguided(&ens), unguided(&report));
    assert_ne!(albedo(&ens), albedo(&report));

    // The embedded model samples at its folder's noise scale; --noise-scale 1 samples as it
    // was trained, from other starting points in both passes.
    assert_eq!(report["model"]["noise_scale"], 0.9);
    let full = bench("bench-full-noise", &["--noise-scale", "1"]);
    assert_eq!(full["model"]["noise_scale"], 1.0);
    assert_ne!(unguided(&full), unguided(&report));
    assert_ne!(albedo(&full), albedo(&report));
}
