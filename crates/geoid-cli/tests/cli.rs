//! The `geoid` binary end to end: synth -> consensus -> eval, and the messages users see on bad
//! input.

use std::path::Path;
use std::process::{Command, Output};

fn geoid(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_geoid"))
        .args(args)
        .output()
        .expect("geoid runs")
}

fn ok(args: &[&str]) -> String {
    let out = geoid(args);
    assert!(
        out.status.success(),
        "geoid {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn err(args: &[&str]) -> String {
    let out = geoid(args);
    assert!(!out.status.success(), "geoid {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn synth(dir: &Path, views: usize) {
    ok(&[
        "synth",
        "--out",
        dir.to_str().unwrap(),
        "--views",
        &views.to_string(),
        "--width",
        "98",
        "--height",
        "70",
        "--pred-width",
        "80",
        "--pred-height",
        "60",
    ]);
}

#[test]
fn synth_consensus_eval_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(d, 4);
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    ok(&[
        "consensus",
        "--geometry",
        &p("geometry.safetensors"),
        "--predictions",
        &p("predictions.safetensors"),
        "--out",
        &p("c.safetensors"),
    ]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("c.json")).unwrap()).unwrap();
    let voxels = summary["voxels"].as_u64().unwrap();
    assert!(voxels > 100, "{summary}");
    assert_eq!(
        summary["heldout_voxels"].as_u64().unwrap(),
        (voxels as f64 * 0.2).round() as u64
    );
    assert!(summary["peak_rss_bytes"].as_u64().unwrap() > 0);
    let table = ok(&[
        "eval",
        "--consensus",
        &p("c.safetensors"),
        "--predictions",
        &p("predictions.safetensors"),
        "--json",
        &p("eval.json"),
        "--gt",
        &p("truth.safetensors"),
    ]);
    assert!(
        table.contains("albedo") && table.contains("voxels scored"),
        "{table}"
    );
    let pred: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("eval.json")).unwrap()).unwrap();
    ok(&[
        "eval",
        "--consensus",
        &p("c.safetensors"),
        "--predictions",
        &p("truth.safetensors"),
        "--json",
        &p("truth-eval.json"),
    ]);
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("truth-eval.json")).unwrap()).unwrap();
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
fn bad_inputs_name_the_file_and_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    synth(d, 3);
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    // A missing geometry file.
    let e = err(&[
        "consensus",
        "--geometry",
        &p("nope.safetensors"),
        "--predictions",
        &p("predictions.safetensors"),
    ]);
    assert!(
        e.contains("nope.safetensors") && e.contains("no such"),
        "{e}"
    );
    // Not a safetensors file.
    std::fs::write(d.join("junk.safetensors"), b"junk").unwrap();
    let e = err(&[
        "consensus",
        "--geometry",
        &p("junk.safetensors"),
        "--predictions",
        &p("predictions.safetensors"),
    ]);
    assert!(
        e.contains("junk.safetensors") && e.contains("not a safetensors file"),
        "{e}"
    );
    // Predictions of other views.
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
        other.join("geometry.safetensors").to_str().unwrap(),
    ]);
    assert!(e.contains("geometry.safetensors"), "{e}");
    // Output over an input.
    let e = err(&[
        "consensus",
        "--geometry",
        &p("geometry.safetensors"),
        "--predictions",
        &p("predictions.safetensors"),
        "--out",
        &p("predictions.safetensors"),
    ]);
    assert!(e.contains("overwrite an input"), "{e}");
    // A predictions file from a different image size than the geometry.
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
    ] {
        assert!(h.contains(needle), "help lacks {needle}");
    }
}
