//! Sharded per-view stages with the embedded pixel model: `geoid predict --shard` and `geoid
//! run --only ... --shard` write the same bytes as one process, a merge names the views that are
//! missing, and bad shard arguments are refused with a message.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::{err, geoid, ok, strs};

/// A 6-view synthetic scene (photos 48 x 36) in `d`: images/ and geometry.safetensors.
fn scene(d: &Path) {
    ok(&[
        "synth",
        "--out",
        d.to_str().unwrap(),
        "--views",
        "6",
        "--width",
        "24",
        "--height",
        "18",
        "--pred-width",
        "48",
        "--pred-height",
        "36",
        "--photos",
    ]);
}

/// Every file under `dir` (relative path -> bytes), leaving out the summaries that hold
/// timings and the lock file (the consensus file is compared without its timings).
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            if p.is_dir() {
                walk(root, &p, out);
            } else if !(rel.ends_with("predict.json")
                || rel.starts_with("predict.")
                || rel.starts_with("summary")
                || rel.starts_with("report")
                || rel.starts_with("manifest")
                || rel == "consensus.json"
                || rel == ".geoid-run.lock")
            {
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// A safetensors file as its header (without the consensus summary's timings, which differ
/// between any two runs) and its data bytes.
fn without_timings(bytes: &[u8]) -> (serde_json::Value, &[u8]) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let summary = header["__metadata__"]
        .as_object_mut()
        .unwrap()
        .remove("summary");
    assert!(summary.is_some_and(|s| s.as_str().unwrap().contains("seconds")));
    (header, &bytes[8 + n..])
}

fn assert_same(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(
        fa.keys().collect::<Vec<_>>(),
        fb.keys().collect::<Vec<_>>(),
        "file lists differ"
    );
    for (name, bytes) in &fa {
        if name == "consensus.safetensors" {
            assert!(
                without_timings(bytes) == without_timings(&fb[name]),
                "{name} differs"
            );
        } else {
            assert!(bytes == &fb[name], "{name} differs");
        }
    }
}

fn model_args() -> Vec<String> {
    ["--model", "pixel", "--device", "cpu", "--steps", "2"]
        .map(String::from)
        .to_vec()
}

#[test]
fn predict_in_three_shards_merges_to_the_bytes_of_one_process() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    scene(d);
    let images = d.join("images");
    let predict = |out: &Path, extra: &[&str]| {
        let mut a: Vec<String> = ["-q", "predict", "--images"].map(String::from).to_vec();
        a.push(images.to_str().unwrap().into());
        a.push("--out".into());
        a.push(out.to_str().unwrap().into());
        a.extend(model_args());
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let whole = d.join("whole");
    ok(&strs(&predict(&whole, &[])));
    let split = d.join("split");
    ok(&strs(&predict(&split, &["--shard", "3/3"])));
    ok(&strs(&predict(
        &split,
        &["--view-names", "img_000,img_001"],
    )));
    // A merge before every shard is done names the missing views and how to make them.
    let merge = |out: &Path| {
        vec![
            "merge".to_string(),
            out.to_str().unwrap().into(),
            "--images".into(),
            images.to_str().unwrap().into(),
        ]
    };
    let msg = err(&strs(&merge(&split)));
    assert!(
        msg.contains(
            "2 of the 6 views are missing (or changed since written): `img_002`, `img_003`"
        ) && msg.contains("--view-names img_002,img_003"),
        "{msg}"
    );
    assert!(!split.join("views.json").exists());
    ok(&strs(&predict(&split, &["--shard", "2/3"])));
    ok(&strs(&merge(&split)));
    assert!(split.join("predict.shard-3-of-3.json").is_file());
    assert_same(&whole, &split);
    let f = files(&whole);
    assert_eq!(f.keys().filter(|k| k.ends_with("/view.json")).count(), 6);
    assert!(f["predictions.safetensors"].len() > 6 * 48 * 36 * 5 * 4);
}

#[test]
fn a_run_in_stages_and_shards_gives_the_bytes_of_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    scene(d);
    let run = |out: &str, extra: &[&str]| {
        let mut a: Vec<String> = vec![
            "-q".into(),
            "run".into(),
            d.join("images").to_str().unwrap().into(),
            "--out".into(),
            d.join(out).to_str().unwrap().into(),
            "--geometry".into(),
            d.join("geometry.safetensors").to_str().unwrap().into(),
        ];
        a.extend(model_args());
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let table = ok(&strs(&run("whole", &[])));
    assert!(table.contains("guided MAD"), "{table}");

    ok(&strs(&run("split", &["--only", "geometry"])));
    // The consensus before the unguided shards: it names the missing views.
    ok(&strs(&run(
        "split",
        &["--only", "unguided", "--shard", "1/3"],
    )));
    let msg = err(&strs(&run("split", &["--only", "consensus"])));
    assert!(
        msg.contains("4 of the 6 views are missing")
            && msg.contains("--only unguided --view-names img_002,img_003,img_004,img_005"),
        "{msg}"
    );
    for k in ["2/3", "3/3", "3/3"] {
        ok(&strs(&run("split", &["--only", "unguided", "--shard", k])));
    }
    ok(&strs(&run("split", &["--only", "consensus"])));
    // A guided shard before the consensus of a fresh folder is refused by name.
    let msg = err(&strs(&run(
        "early",
        &["--only", "guided", "--shard", "1/2"],
    )));
    assert!(msg.contains("--only consensus"), "{msg}");
    for k in ["2/3", "1/3", "3/3"] {
        ok(&strs(&run("split", &["--only", "guided", "--shard", k])));
    }
    let table_split = ok(&strs(&run("split", &["--only", "evaluation"])));
    assert_eq!(table, table_split);
    assert_same(&d.join("whole"), &d.join("split"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("split/summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["views"].as_array().unwrap().len(), 6);
    // A shard of a stage already recorded is skipped.
    let again = geoid(&strs(&run(
        "split",
        &["--only", "guided", "--shard", "1/3"],
    )));
    assert!(again.status.success());
}

#[test]
fn bad_shards_and_view_lists_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    scene(d);
    let images = d.join("images");
    let out = d.join("p");
    let predict = |extra: &[&str]| {
        let mut a: Vec<String> = vec![
            "predict".into(),
            "--images".into(),
            images.to_str().unwrap().into(),
            "--out".into(),
            out.to_str().unwrap().into(),
        ];
        a.extend(model_args());
        a.extend(extra.iter().map(|s| s.to_string()));
        geoid(&strs(&a))
    };
    for (bad, says) in [
        ("3/2", "shard 3 of 2 does not exist"),
        ("0/0", "at least one shard"),
        ("x/2", "not a whole number"),
        ("2", "is not K/N"),
    ] {
        let o = predict(&["--shard", bad]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{bad}: {e}");
        assert!(e.contains(says), "{bad}: {e}");
    }
    let o = predict(&["--view-names", "img_001,nope"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("no view named `nope` among the 6 views"), "{e}");
    let o = predict(&["--shard", "1/2", "--view-names", "img_001"]);
    assert_eq!(o.status.code(), Some(2));

    let msg = err(&[
        "run",
        images.to_str().unwrap(),
        "--out",
        d.join("r").to_str().unwrap(),
        "--model",
        "pixel",
        "--shard",
        "1/2",
    ]);
    assert!(
        msg.contains("give --only unguided or --only guided"),
        "{msg}"
    );
    let msg = err(&[
        "merge",
        d.join("none").to_str().unwrap(),
        "--images",
        images.to_str().unwrap(),
    ]);
    assert!(msg.contains("no such folder"), "{msg}");
}
