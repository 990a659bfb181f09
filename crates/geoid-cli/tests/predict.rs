//! `geoid predict` end to end on the tiny random Marigold model of geoid-models' fixtures:
//! outputs in both predictions forms, reproducible noise keyed by view name (so batching does
//! not change a view's result), noise from a file, and the errors users see.

mod common;

use std::path::{Path, PathBuf};

use common::{err, ok, tiny_model as model_copy};

use geoid_core::io::image::{write_png, PngBits};
use geoid_core::io::safetensors::{SafetensorsWriter, TensorData};
use geoid_core::map::Map;
use geoid_core::predictions::{folder, Modality};
use geoid_models::noise::seeded;

/// Three smooth colour images, 30 x 22 (`mixed`: the second 22 x 30).
fn images(dir: &Path, mixed: bool) -> PathBuf {
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    let (bw, bh) = if mixed { (22, 30) } else { (30, 22) };
    for (name, w, h, phase) in [
        ("a", 30, 22, 0.0f32),
        ("b", bw, bh, 1.0),
        ("c", 30, 22, 2.0),
    ] {
        let data = (0..w * h * 3)
            .map(|i| {
                let (p, c) = (i / 3, i % 3);
                let (x, y) = ((p % w) as f32, (p / w) as f32);
                0.5 + 0.4 * (0.3 * x + 0.2 * y + phase + c as f32).sin()
            })
            .collect();
        let map = Map {
            width: w,
            height: h,
            channels: 3,
            data,
        };
        write_png(
            &images.join(format!("{name}.png")),
            &map,
            PngBits::Eight,
            false,
        )
        .unwrap();
    }
    images
}

fn predict_args<'a>(
    model: &'a str,
    images: &'a str,
    out: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        "predict",
        "--weights",
        model,
        "--images",
        images,
        "--out",
        out,
        "--resolution",
        "32",
        "--steps",
        "2",
        "--device",
        "cpu",
    ];
    args.extend_from_slice(extra);
    args
}

fn albedo(out: &Path) -> Vec<Vec<f32>> {
    let p = folder::read_any(out).unwrap();
    p.get(Modality::Albedo)
        .unwrap()
        .iter()
        .map(|m| m.data.to_vec())
        .collect()
}

#[test]
fn predict_writes_both_forms_and_is_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = model_copy(d);
    let images = images(d, false);
    let (m, i) = (model.to_str().unwrap(), images.to_str().unwrap());
    let out1 = d.join("out1");
    ok(&predict_args(
        m,
        i,
        out1.to_str().unwrap(),
        &["--seed", "3"],
    ));

    let from_folder = folder::read_any(&out1).unwrap();
    let from_file = folder::read_any(&out1.join("predictions.safetensors")).unwrap();
    assert_eq!(from_folder.views, from_file.views);
    let names: Vec<&str> = from_file.views.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["a", "b", "c"]);
    for (k, (w, h)) in [(30, 22); 3].into_iter().enumerate() {
        for m in Modality::ALL {
            let map = &from_file.get(m).unwrap()[k];
            assert_eq!((map.width, map.height, map.channels), (w, h, m.channels()));
            assert!(
                map.data.iter().all(|v| (0.0..=1.0).contains(v)),
                "{m:?} out of [0, 1]"
            );
        }
        // EXR is lossless: the folder's maps are the file's.
        let a = &from_folder.get(Modality::Roughness).unwrap()[k];
        assert_eq!(a.data, from_file.get(Modality::Roughness).unwrap()[k].data);
    }
    assert!(out1.join("a").join("albedo.png").is_file());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out1.join("predict.json")).unwrap()).unwrap();
    assert_eq!(summary["views"], 3);
    assert_eq!(summary["steps"], 2);
    assert_eq!(summary["processing_resolution"], 32);

    // Same seed, batched two at a time: the same numbers (noise is keyed by view name).
    let out2 = d.join("out2");
    ok(&predict_args(
        m,
        i,
        out2.to_str().unwrap(),
        &["--seed", "3", "--batch-size", "2"],
    ));
    let (a1, a2) = (albedo(&out1), albedo(&out2));
    for (x, y) in a1.iter().zip(&a2) {
        let diff = x
            .iter()
            .zip(y)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(diff < 1e-5, "batching changed a view by {diff}");
    }
    // Another seed: other numbers.
    let out3 = d.join("out3");
    ok(&predict_args(
        m,
        i,
        out3.to_str().unwrap(),
        &["--seed", "4"],
    ));
    assert_ne!(albedo(&out3)[0], a1[0]);
}

#[test]
fn noise_from_a_file_reproduces_the_seeded_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = model_copy(d);
    let images = images(d, true);
    let (m, i) = (model.to_str().unwrap(), images.to_str().unwrap());
    // Latent grids at 32 px with the tiny VAE (factor 2): a 30 wide, 22 high image becomes
    // 32 x 23, padded to 32 x 24: latent 12 rows, 16 columns.
    let shapes = [
        ("a", [8i64, 12, 16]),
        ("b", [8, 16, 12]),
        ("c", [8, 12, 16]),
    ];
    let data: Vec<(String, Vec<usize>, Vec<f32>)> = shapes
        .iter()
        .map(|(n, s)| {
            let t = seeded(9, n, 0, s);
            (
                n.to_string(),
                s.iter().map(|&v| v as usize).collect(),
                Vec::<f32>::try_from(t.flatten(0, -1)).unwrap(),
            )
        })
        .collect();
    let write_noise = |name: &str, factor: f32| {
        let scaled: Vec<Vec<f32>> = data
            .iter()
            .map(|(_, _, v)| v.iter().map(|x| x * factor).collect())
            .collect();
        let mut w = SafetensorsWriter::new();
        for ((n, s, _), v) in data.iter().zip(&scaled) {
            w.add(n, s, TensorData::F32(v));
        }
        let path = d.join(name);
        w.write(&path).unwrap();
        path
    };
    let noise = write_noise("noise.safetensors", 1.0);
    let (seeded_out, file_out) = (d.join("seeded"), d.join("file"));
    ok(&predict_args(
        m,
        i,
        seeded_out.to_str().unwrap(),
        &["--seed", "9"],
    ));
    ok(&predict_args(
        m,
        i,
        file_out.to_str().unwrap(),
        &["--noise", noise.to_str().unwrap()],
    ));
    assert_eq!(albedo(&seeded_out), albedo(&file_out));
    // --noise-scale multiplies the drawn noise: the seeded run at 0.5 is the run from a file
    // of half the noise (x 0.5 is exact in floats), and not the unscaled run.
    let (half_out, half_file_out) = (d.join("half"), d.join("half-file"));
    ok(&predict_args(
        m,
        i,
        half_out.to_str().unwrap(),
        &["--seed", "9", "--noise-scale", "0.5"],
    ));
    let half = write_noise("half.safetensors", 0.5);
    ok(&predict_args(
        m,
        i,
        half_file_out.to_str().unwrap(),
        &["--noise", half.to_str().unwrap()],
    ));
    assert_eq!(albedo(&half_out), albedo(&half_file_out));
    assert_ne!(albedo(&half_out), albedo(&seeded_out));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(half_out.join("predict.json")).unwrap())
            .unwrap();
    assert_eq!(summary["noise_scale"], 0.5);
    for bad in ["--noise-scale=0", "--noise-scale=-1", "--noise-scale=nan"] {
        let msg = err(&predict_args(m, i, d.join("x").to_str().unwrap(), &[bad]));
        assert!(msg.contains("must be a positive number"), "{bad}: {msg}");
    }
    // Mixed sizes: the folder form only (predictions.safetensors holds one grid).
    assert!(!seeded_out.join("predictions.safetensors").exists());
    assert_eq!(
        folder::read_any(&seeded_out).unwrap().size_of(1),
        Some((22, 30))
    );

    // A tensor of the wrong shape is named, with both shapes.
    let mut w = SafetensorsWriter::new();
    let small = vec![0.0f32; 8 * 4 * 4];
    w.add("a", &[8, 4, 4], TensorData::F32(&small));
    for (n, s, v) in &data[1..] {
        w.add(n, s, TensorData::F32(v));
    }
    let bad = d.join("bad.safetensors");
    w.write(&bad).unwrap();
    let msg = err(&predict_args(
        m,
        i,
        d.join("x").to_str().unwrap(),
        &["--noise", bad.to_str().unwrap()],
    ));
    assert!(
        msg.contains("[8, 4, 4]") && msg.contains("[8, 12, 16]"),
        "{msg}"
    );
}

#[test]
fn predict_errors_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let images = images(d, false);
    let i = images.to_str().unwrap();
    let out = d.join("out");
    let o = out.to_str().unwrap();
    let msg = err(&predict_args("/no/such/model", i, o, &[]));
    assert!(
        msg.contains("/no/such/model") && msg.contains("no such folder"),
        "{msg}"
    );
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let model = model_copy(d);
    let msg = err(&predict_args(
        model.to_str().unwrap(),
        empty.to_str().unwrap(),
        o,
        &[],
    ));
    assert!(msg.contains("no images"), "{msg}");
    let msg = err(&predict_args(
        model.to_str().unwrap(),
        i,
        o,
        &["--precision", "f16"],
    ));
    assert!(msg.contains("CPU"), "{msg}");
    let msg = err(&predict_args(model.to_str().unwrap(), i, i, &[]));
    assert!(msg.contains("overwrite an input"), "{msg}");
}
