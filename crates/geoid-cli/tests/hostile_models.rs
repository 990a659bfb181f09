//! The bad-input corpus of the model commands (issue 18; the engine-free ones are in
//! `hostile.rs`): each case runs `geoid predict`, `guide`, `run` or `geometry` on one hostile
//! input or setting with the tiny random Marigold model, and asserts the exit code, the words of
//! the message, and that no file that was there before was changed.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::{crc32, small_scene, tiny_model};

fn snapshot(dir: &Path, files: &mut BTreeMap<PathBuf, Vec<u8>>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            snapshot(&p, files);
        } else if p.is_file() {
            files.insert(p.clone(), std::fs::read(&p).unwrap());
        }
    }
}

/// Runs `args` (`D/` the case folder, `M` the model) in a fresh small scene after `setup`.
fn refused(setup: impl Fn(&Path), args: &[&str], needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    small_scene(d);
    let model = tiny_model(d);
    setup(d);
    let mut before = BTreeMap::new();
    snapshot(d, &mut before);
    let dstr = format!("{}/", d.display());
    let args: Vec<String> = args
        .iter()
        .map(|a| {
            a.replace("D/", &dstr)
                .replace("MODEL", model.to_str().unwrap())
        })
        .collect();
    let out = Command::new(env!("CARGO_BIN_EXE_geoid"))
        .args(&args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).replace(&dstr, "D/");
    assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{args:?}: no `{n}` in {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    let mut after = BTreeMap::new();
    snapshot(d, &mut after);
    for (p, bytes) in &before {
        // The model's text-embedding cache may appear beside the weights; inputs stay as they were.
        assert_eq!(after.get(p), Some(bytes), "{} changed", p.display());
    }
}

/// `geoid predict` of the scene's photos into `out` with the model `weights`, then `extra`.
fn predict(out: &'static str, weights: &'static str, extra: &[&'static str]) -> Vec<&'static str> {
    let mut a = vec![
        "predict",
        "--images",
        "D/images",
        "--out",
        out,
        "--weights",
        weights,
    ];
    a.extend_from_slice(extra);
    a
}

/// `geoid predict` at a small resolution, or with `extra` (which may set its own).
fn predict_with(extra: &[&'static str]) -> Vec<&'static str> {
    let mut a = predict("D/p", "MODEL", &["--steps", "2"]);
    if !extra.contains(&"--resolution") {
        a.extend_from_slice(&["--resolution", "32"]);
    }
    a.extend_from_slice(extra);
    a
}

#[test]
fn absurd_settings_are_refused_before_any_allocation() {
    refused(|_| {}, &predict_with(&["--resolution", "100000"]),
        &["--resolution 100000: the processing grid's longer side must lie in 0 (the input size) to 4096"]);
    refused(
        |_| {},
        &predict("D/p", "MODEL", &["--steps", "0"]),
        &["--steps 0: a pass needs at least one DDIM step"],
    );
    let run = [
        "run",
        "D/images",
        "--out",
        "D/r",
        "--geometry",
        "D/geometry.safetensors",
        "--weights",
        "MODEL",
        "--resolution",
        "32",
        "--steps",
        "1",
    ];
    refused(
        |_| {},
        &run,
        &["--steps 1 with --guide-from 0.2 guides no step"],
    );
}

#[test]
fn hostile_photos_and_weights_are_refused_by_name() {
    // A PNG whose header declares 20000 x 20000 pixels (it holds a few hundred bytes).
    let bomb = |d: &Path| {
        let src = std::fs::read(d.join("images/img_001.png")).unwrap();
        let mut png = src[..16].to_vec();
        // Width and height of IHDR at bytes 16..24, then its CRC must match: rebuild the chunk.
        let mut ihdr = b"IHDR".to_vec();
        ihdr.extend_from_slice(&20000u32.to_be_bytes());
        ihdr.extend_from_slice(&20000u32.to_be_bytes());
        ihdr.extend_from_slice(&src[24..29]);
        let crc = crc32(&ihdr);
        png.truncate(12);
        png.extend_from_slice(&ihdr);
        png.extend_from_slice(&crc.to_be_bytes());
        png.extend_from_slice(&src[33..]);
        std::fs::write(d.join("images/img_001.png"), png).unwrap();
    };
    refused(
        bomb,
        &predict_with(&[]),
        &[
            "D/images/img_001.png: declares 20000 x 20000",
            "--max-pixels",
        ],
    );
    refused(
        |_| {},
        &predict("D/p", "D/no-such-model", &[]),
        &["D/no-such-model: no such folder"],
    );
    refused(
        |d| std::fs::remove_dir_all(d.join("model/unet")).unwrap(),
        &predict_with(&[]),
        &["unet"],
    );
    refused(
        |d| std::fs::write(d.join("model/unet/config.json"), b"{").unwrap(),
        &predict_with(&[]),
        &["unet/config.json", "not a valid config"],
    );
    refused(
        |d| std::fs::write(d.join("images/img_002.png"), b"not a png").unwrap(),
        &predict_with(&[]),
        &["D/images/img_002.png: not a readable PNG"],
    );
    // The vggt README's own download, a PyTorch pickle.
    refused(
        |d| std::fs::write(d.join("model.pt"), b"PK\x03\x04archive/data.pkl").unwrap(),
        &[
            "geometry",
            "D/images",
            "--out",
            "D/g.safetensors",
            "--weights",
            "D/model.pt",
        ],
        &["D/model.pt: is a PyTorch pickle", "torch.load("],
    );
    refused(
        |_| {},
        &predict("D/images/p", "MODEL", &[]),
        &["the output would overwrite an input"],
    );
}
