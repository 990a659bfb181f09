//! `geoid run` end to end on a small synthetic scene with the tiny random Marigold model: every
//! file is written, a rerun skips every stage, and a run killed in the guided stage resumes
//! there without redoing the earlier ones.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use common::{ok, small_scene, strs, tiny_model};
use std::time::{Duration, Instant};

/// A 4-view synthetic scene with photos (64 x 48) and a private copy of the tiny model.
fn scene(d: &Path) -> PathBuf {
    small_scene(d);
    tiny_model(d)
}

fn run_args<'a>(d: &'a Path, out: &'a str, model: &'a str, steps: &'a str) -> Vec<String> {
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    [
        "-q",
        "run",
        &p("images"),
        "--out",
        out,
        "--geometry",
        &p("geometry.safetensors"),
        "--weights",
        model,
        "--resolution",
        "32",
        "--steps",
        steps,
        "--device",
        "cpu",
        "--lr",
        "0.5",
    ]
    .map(String::from)
    .to_vec()
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn skipped(out: &Path) -> Vec<String> {
    summary(out)["skipped"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect()
}

fn mtime(p: &Path) -> std::time::SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

#[test]
fn run_writes_everything_and_a_rerun_skips_every_stage() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = scene(d);
    let out = d.join("run");
    let args = run_args(d, out.to_str().unwrap(), model.to_str().unwrap(), "3");
    let table = ok(&strs(&args));
    assert!(
        table.contains("albedo") && table.contains("guided MAD"),
        "{table}"
    );
    for f in [
        "geometry.safetensors",
        "consensus.safetensors",
        "consensus.json",
        "unguided/predictions.safetensors",
        "guided/predictions.safetensors",
        "guided/img_000/albedo.exr",
        "guided/img_000/albedo.png",
        "guided/img_003/metallic.exr",
        "summary.json",
        "manifest.json",
        "report.html",
        "report/view0_photo.png",
        // Rows: 0 unguided, 1 guided (then truth and errors with --gt).
        "report/view3_row1_roughness.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let s = summary(&out);
    assert_eq!(s["views"].as_array().unwrap().len(), 4);
    assert_eq!(s["steps"], 3);
    assert!(s["voxels"].as_u64().unwrap() > 50, "{s}");
    assert!(s["voxels_scored"].as_u64().unwrap() > 10, "{s}");
    for m in ["albedo", "roughness", "metallic"] {
        let row = &s["consistency"][m];
        assert!(row["unguided_mad"].as_f64().unwrap() > 0.0, "{s}");
        assert!(row["guided_mad"].as_f64().unwrap() > 0.0, "{s}");
    }
    assert!(skipped(&out).is_empty());
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("report/view2_row0_albedo.png") && html.contains("<td>albedo</td>"),
        "{html}"
    );

    let before = mtime(&out.join("guided/predictions.safetensors"));
    ok(&strs(&args));
    assert_eq!(
        skipped(&out),
        ["geometry", "unguided", "consensus", "guided"]
    );
    assert_eq!(mtime(&out.join("guided/predictions.safetensors")), before);

    // A guided map deleted, or an unguided one changed, redoes that stage (and no other: the
    // redone outputs are the same, so the later stages' inputs are unchanged).
    let lost = out.join("guided/img_001/albedo.exr");
    let bytes = std::fs::read(&lost).unwrap();
    std::fs::remove_file(&lost).unwrap();
    ok(&strs(&args));
    assert_eq!(skipped(&out), ["geometry", "unguided", "consensus"]);
    assert_eq!(std::fs::read(&lost).unwrap(), bytes);
    let changed_map = out.join("unguided/img_002/roughness.png");
    let bytes = std::fs::read(&changed_map).unwrap();
    std::fs::write(&changed_map, b"not a png").unwrap();
    ok(&strs(&args));
    assert_eq!(skipped(&out), ["geometry", "consensus", "guided"]);
    assert_eq!(std::fs::read(&changed_map).unwrap(), bytes);

    // A changed guidance setting reruns the guided stage only.
    let mut changed = args.clone();
    changed.extend(["--optimizer".to_string(), "sgd".to_string()]);
    ok(&strs(&changed));
    assert_eq!(skipped(&out), ["geometry", "unguided", "consensus"]);

    // So does --align-gain, which reads the unguided albedo and moves the guided one.
    let albedo = out.join("guided/predictions.safetensors");
    let plain = std::fs::read(&albedo).unwrap();
    changed.push("--align-gain".to_string());
    ok(&strs(&changed));
    assert_eq!(skipped(&out), ["geometry", "unguided", "consensus"]);
    assert_eq!(summary(&out)["align_gain"], true);
    assert_ne!(std::fs::read(&albedo).unwrap(), plain);
}

#[test]
fn a_run_killed_in_the_guided_stage_resumes_there() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = scene(d);
    let out = d.join("run");
    // Many steps, so that the guided stage lasts long enough to be interrupted.
    let args = run_args(d, out.to_str().unwrap(), model.to_str().unwrap(), "20");
    let mut child = Command::new(env!("CARGO_BIN_EXE_geoid"))
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let manifest = out.join("manifest.json");
    let start = Instant::now();
    loop {
        let text = std::fs::read_to_string(&manifest).unwrap_or_default();
        if text.contains("\"consensus\"") {
            break;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before its consensus stage"
        );
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "no consensus stage after 10 minutes"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run finished before it could be interrupted in the guided stage"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.join("summary.json").exists());
    let unguided = mtime(&out.join("unguided/predictions.safetensors"));
    ok(&strs(&args));
    assert_eq!(skipped(&out), ["geometry", "unguided", "consensus"]);
    assert_eq!(
        mtime(&out.join("unguided/predictions.safetensors")),
        unguided
    );
    assert!(out.join("guided/predictions.safetensors").is_file());
}

#[test]
fn a_geometry_without_view_names_is_matched_to_the_photos_by_order() {
    use geoid_core::io::safetensors::{SafetensorsFile, SafetensorsWriter, TensorData};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = scene(d);
    // The same geometry with its `views` metadata stripped, as an imported npz arrives.
    let mut f = SafetensorsFile::open(&d.join("geometry.safetensors")).unwrap();
    let names: Vec<String> = f.names().map(str::to_string).collect();
    let tensors: Vec<(String, Vec<usize>, Vec<f32>)> = names
        .iter()
        .map(|n| {
            let (shape, data) = f.read_f32(n).unwrap();
            (n.clone(), shape, data)
        })
        .collect();
    let mut w = SafetensorsWriter::new();
    for (n, shape, data) in &tensors {
        w.add(n, shape, TensorData::F32(data));
    }
    w.write(&d.join("bare.safetensors")).unwrap();
    let out = d.join("run");
    let mut args = run_args(d, out.to_str().unwrap(), model.to_str().unwrap(), "2");
    let g = args.iter().position(|a| a == "--geometry").unwrap();
    args[g + 1] = d.join("bare.safetensors").to_str().unwrap().to_string();
    ok(&strs(&args));
    let s = summary(&out);
    assert_eq!(
        s["views"],
        serde_json::json!(["img_000", "img_001", "img_002", "img_003"])
    );
    assert!(s["voxels_scored"].as_u64().unwrap() > 10, "{s}");
}

#[test]
fn a_run_into_the_folder_of_its_geometry_is_refused_and_the_geometry_kept() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = scene(d);
    let geometry = d.join("geometry.safetensors");
    let before = std::fs::read(&geometry).unwrap();
    let args = run_args(d, d.to_str().unwrap(), model.to_str().unwrap(), "2");
    let e = common::err(&strs(&args));
    // (The photos' folder lies inside it too; the first input named is reported.)
    assert!(
        e.contains("would overwrite an input") && e.contains("lies inside it"),
        "{e}"
    );
    assert!(std::fs::read(&geometry).unwrap() == before);
}

#[test]
fn a_second_run_on_a_locked_folder_stops_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = scene(d);
    let out = d.join("run");
    std::fs::create_dir_all(&out).unwrap();
    // This test holds the lock as a running `geoid run` would.
    let held = std::fs::File::create(out.join(".geoid-run.lock")).unwrap();
    held.try_lock().unwrap();
    let args = run_args(d, out.to_str().unwrap(), model.to_str().unwrap(), "2");
    let e = common::err(&strs(&args));
    assert!(
        e.contains("another `geoid run` is writing this folder"),
        "{e}"
    );
    assert!(!out.join("manifest.json").exists());
    // Released (as when that run ends or is killed): the run goes ahead.
    drop(held);
    ok(&strs(&args));
    assert!(out.join("summary.json").is_file());
}
