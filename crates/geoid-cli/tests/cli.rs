//! The `geoid` binary end to end: synth -> consensus -> eval, and the messages users see on bad
//! input.

mod common;

use std::path::Path;

use common::{err, ok, strs};

/// A small synthetic scene in `dir`; `extra` adds options.
fn synth(dir: &Path, views: usize, extra: &[&str]) {
    let views = views.to_string();
    let mut args = vec![
        "synth",
        "--out",
        dir.to_str().unwrap(),
        "--views",
        &views,
        "--width",
        "98",
        "--height",
        "70",
        "--pred-width",
        "80",
        "--pred-height",
        "60",
    ];
    args.extend_from_slice(extra);
    ok(&args);
}

/// Arguments of `geoid consensus` on files of `dir`.
fn consensus(dir: &Path, geometry: &str, predictions: &str, out: &str) -> Vec<String> {
    let p = |n: &str| dir.join(n).to_str().unwrap().to_string();
    [
        "consensus",
        "--geometry",
        &p(geometry),
        "--predictions",
        &p(predictions),
        "--out",
        &p(out),
    ]
    .map(String::from)
    .to_vec()
}

/// Arguments of `geoid eval` on files of `dir`, JSON to `json`.
fn eval(dir: &Path, consensus: &str, predictions: &str, json: &str) -> Vec<String> {
    let p = |n: &str| dir.join(n).to_str().unwrap().to_string();
    [
        "eval",
        "--consensus",
        &p(consensus),
        "--predictions",
        &p(predictions),
        "--json",
        &p(json),
    ]
    .map(String::from)
    .to_vec()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn synth_consensus_eval_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(d, 4, &[]);
    ok(&strs(&consensus(
        d,
        "geometry.safetensors",
        "predictions.safetensors",
        "c.safetensors",
    )));
    let summary = json(&d.join("c.json"));
    let voxels = summary["voxels"].as_u64().unwrap();
    assert!(voxels > 100, "{summary}");
    assert_eq!(
        summary["heldout_voxels"].as_u64().unwrap(),
        (voxels as f64 * 0.2).round() as u64
    );
    assert!(summary["peak_rss_bytes"].as_u64().unwrap() > 0);
    let mut args = eval(d, "c.safetensors", "predictions.safetensors", "eval.json");
    args.extend([
        "--gt".to_string(),
        d.join("truth.safetensors").to_str().unwrap().to_string(),
    ]);
    let table = ok(&strs(&args));
    assert!(
        table.contains("albedo") && table.contains("voxels scored"),
        "{table}"
    );
    let pred = json(&d.join("eval.json"));
    ok(&strs(&eval(
        d,
        "c.safetensors",
        "truth.safetensors",
        "truth-eval.json",
    )));
    let truth = json(&d.join("truth-eval.json"));
    for m in ["albedo", "roughness", "metallic"] {
        let (a, b) = (
            pred[m]["mad"].as_f64().unwrap(),
            truth[m]["mad"].as_f64().unwrap(),
        );
        assert!(
            b < a,
            "{m}: truth {b} should be more consistent than predictions {a}"
        );
    }
    assert_eq!(pred["voxels_scored"], truth["voxels_scored"]);
    let psnr = pred["quality"]["albedo_psnr"].as_f64().unwrap();
    assert!(psnr > 15.0 && psnr < 60.0, "albedo PSNR {psnr}");
}

#[test]
fn folder_predictions_give_the_same_consensus_as_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(&d.join("f"), 3, &["--folders"]);
    let f = d.join("f");
    assert!(
        f.join("predictions/img_000/albedo.exr").exists()
            && f.join("predictions/img_000/albedo.png").exists()
    );
    ok(&strs(&consensus(
        &f,
        "geometry.safetensors",
        "predictions.safetensors",
        "a.safetensors",
    )));
    ok(&strs(&consensus(
        &f,
        "geometry.safetensors",
        "predictions",
        "b.safetensors",
    )));
    let (a, b) = (json(&f.join("a.json")), json(&f.join("b.json")));
    // EXR is lossless: the same voxels, the same targets.
    assert_eq!(a["voxels"], b["voxels"]);
    assert_eq!(a["targets"], b["targets"]);
    ok(&strs(&eval(&f, "a.safetensors", "predictions", "ea.json")));
    ok(&strs(&eval(
        &f,
        "a.safetensors",
        "predictions.safetensors",
        "eb.json",
    )));
    assert_eq!(
        json(&f.join("ea.json"))["albedo"],
        json(&f.join("eb.json"))["albedo"]
    );
}

#[test]
fn bad_inputs_name_the_file_and_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(d, 3, &[]);
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    std::fs::write(d.join("junk.safetensors"), b"junk").unwrap();
    // (geometry, predictions, output, what the message must say)
    let cases: [(&str, &str, &str, &[&str]); 5] = [
        (
            "nope.safetensors",
            "predictions.safetensors",
            "c.safetensors",
            &["nope.safetensors", "no such"],
        ),
        (
            "junk.safetensors",
            "predictions.safetensors",
            "c.safetensors",
            &["junk.safetensors", "not a safetensors file"],
        ),
        // A geometry file given as predictions.
        (
            "geometry.safetensors",
            "geometry.safetensors",
            "c.safetensors",
            &["geometry.safetensors", "holds none of the tensors"],
        ),
        // Output over an input.
        (
            "geometry.safetensors",
            "predictions.safetensors",
            "predictions.safetensors",
            &["overwrite an input"],
        ),
        // The summary (OUT with .json) would overwrite the output itself.
        (
            "geometry.safetensors",
            "predictions.safetensors",
            "c.json",
            &["must not end in `.json`"],
        ),
    ];
    for (geometry, predictions, out, needles) in cases {
        let e = err(&strs(&consensus(d, geometry, predictions, out)));
        for n in needles {
            assert!(e.contains(n), "{geometry} {predictions} {out}: {e}");
        }
    }
    // Predictions of the same view names made from images of another size.
    let other = d.join("other");
    ok(&[
        "synth",
        "--out",
        other.to_str().unwrap(),
        "--views",
        "5",
        "--width",
        "20",
        "--height",
        "16",
        "--pred-width",
        "20",
        "--pred-height",
        "16",
    ]);
    let e = err(&[
        "consensus",
        "--geometry",
        &p("geometry.safetensors"),
        "--predictions",
        other.join("predictions.safetensors").to_str().unwrap(),
        "--out",
        &p("c.safetensors"),
    ]);
    assert!(e.contains("img_000") && e.contains("image"), "{e}");
    // eval's --json over an input.
    ok(&strs(&consensus(
        d,
        "geometry.safetensors",
        "predictions.safetensors",
        "c.safetensors",
    )));
    let e = err(&strs(&eval(
        d,
        "c.safetensors",
        "predictions.safetensors",
        "predictions.safetensors",
    )));
    assert!(e.contains("overwrite an input"), "{e}");
}

#[test]
fn help_explains_the_options() {
    let h = ok(&["consensus", "--help"]);
    for needle in [
        "--tau-c",
        "quantile",
        "--alpha",
        "--n-min",
        "--holdout",
        "--eps",
        "--outlier-k",
        "--sigma-floor",
        "--targets",
    ] {
        assert!(h.contains(needle), "help lacks {needle}");
    }
}

#[test]
fn outputs_inside_or_around_an_input_are_refused_and_the_input_kept() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("f");
    synth(&f, 3, &["--folders"]);
    let views_json = f.join("predictions/views.json");
    let albedo = f.join("predictions/img_000/albedo.exr");
    let before = (
        std::fs::read(&views_json).unwrap(),
        std::fs::read(&albedo).unwrap(),
    );
    let g = f.join("geometry.safetensors");
    let p = f.join("predictions");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // An output inside the predictions folder (its summary would replace views.json), one over
    // a map inside it, and a folder output that holds an input.
    // `geoid consensus` of the scene into `out`, refused: its message.
    let refused = |out: &Path| {
        err(&strs(&[
            "consensus".into(),
            "--geometry".into(),
            s(&g),
            "--predictions".into(),
            s(&p),
            "--out".into(),
            s(out),
        ]))
    };
    for (out, why) in [
        (p.join("views.safetensors"), "lies inside the input folder"),
        (albedo.clone(), "lies inside the input folder"),
        (f.clone(), "lies inside it"),
    ] {
        let e = refused(&out);
        assert!(
            e.contains("would overwrite an input") && e.contains(why),
            "{e}"
        );
    }
    ok(&strs(&consensus(
        &f,
        "geometry.safetensors",
        "predictions",
        "c.safetensors",
    )));
    let e = err(&strs(&[
        "eval".into(),
        "--consensus".into(),
        s(&f.join("c.safetensors")),
        "--predictions".into(),
        s(&p),
        "--json".into(),
        s(&views_json),
    ]));
    assert!(e.contains("lies inside the input folder"), "{e}");
    // Another spelling of the same folder: through `..` and through a symlink.
    let odd = f.join("predictions/../predictions/x.safetensors");
    let link = dir.path().join("link");
    std::os::unix::fs::symlink(&p, &link).unwrap();
    for out in [odd, link.join("x.safetensors")] {
        let e = refused(&out);
        assert!(e.contains("lies inside the input folder"), "{e}");
    }
    let after = (
        std::fs::read(&views_json).unwrap(),
        std::fs::read(&albedo).unwrap(),
    );
    assert!(after == before, "an input was changed");
}

#[test]
fn a_pipe_or_device_as_geometry_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(d, 2, &[]);
    let fifo = d.join("fifo.safetensors");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let p = d.join("predictions.safetensors");
    for g in [fifo.as_path(), Path::new("/dev/zero")] {
        let e = err(&[
            "consensus",
            "--geometry",
            g.to_str().unwrap(),
            "--predictions",
            p.to_str().unwrap(),
            "--out",
            d.join("c.safetensors").to_str().unwrap(),
        ]);
        assert!(e.contains("not a regular file or folder"), "{e}");
    }
    let e = err(&[
        "consensus",
        "--geometry",
        d.join("geometry.safetensors").to_str().unwrap(),
        "--predictions",
        "/dev/zero",
        "--out",
        d.join("c.safetensors").to_str().unwrap(),
    ]);
    assert!(
        e.contains("/dev/zero") && e.contains("not a regular file or folder"),
        "{e}"
    );
}
