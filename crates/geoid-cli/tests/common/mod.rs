//! Helpers shared by the end-to-end tests of the `geoid` binary (each test file uses a part).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `geoid` with `args`.
pub fn geoid(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_geoid"))
        .args(args)
        .output()
        .expect("geoid runs")
}

/// Runs `geoid`, asserts success, returns stdout.
pub fn ok(args: &[&str]) -> String {
    let out = geoid(args);
    assert!(
        out.status.success(),
        "geoid {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `geoid`, asserts failure, returns stderr.
pub fn err(args: &[&str]) -> String {
    let out = geoid(args);
    assert!(!out.status.success(), "geoid {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `&str`s of owned arguments.
pub fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// Copies a folder recursively.
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// A private copy of geoid-models' tiny random Marigold model in `dir`/model (runs cache their
/// text embedding next to the weights, which must not land in the repository).
pub fn tiny_model(dir: &Path) -> PathBuf {
    tiny_model_of("marigold-tiny", dir)
}

/// A private copy of geoid-models' fixture model `fixture` (e.g. `rgbx-tiny`) in `dir`/model.
pub fn tiny_model_of(fixture: &str, dir: &Path) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../geoid-models/tests/fixtures")
        .join(fixture)
        .join("model");
    let dst = dir.join("model");
    copy_dir(&src, &dst);
    dst
}

/// A 4-view synthetic scene in `d` (geometry at 32 x 24, photos and predictions at 64 x 48).
pub fn small_scene(d: &Path) {
    ok(&[
        "synth",
        "--out",
        d.to_str().unwrap(),
        "--views",
        "4",
        "--width",
        "32",
        "--height",
        "24",
        "--pred-width",
        "64",
        "--pred-height",
        "48",
        "--photos",
    ]);
}

/// The committed tabletop scene.
pub fn tabletop() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/scenes/tabletop")
}

/// A copy of the tabletop scene reduced to its first `n` views (name order).
pub fn tabletop_subset(dir: &Path, n: usize) -> PathBuf {
    let out = dir.join("scene");
    copy_dir(&tabletop(), &out);
    let cams: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("cameras.json")).unwrap()).unwrap();
    let dropped: Vec<String> = cams.keys().skip(n).cloned().collect();
    let kept: serde_json::Map<String, serde_json::Value> = cams.into_iter().take(n).collect();
    std::fs::write(
        out.join("cameras.json"),
        serde_json::to_string(&kept).unwrap(),
    )
    .unwrap();
    for name in dropped {
        std::fs::remove_file(out.join("images").join(format!("{name}.png"))).unwrap();
        std::fs::remove_file(out.join("depth").join(format!("{name}.png"))).unwrap();
        std::fs::remove_dir_all(out.join("gt").join(&name)).unwrap();
    }
    out
}

/// CRC-32 (IEEE), for hand-made PNG chunks.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 == 1 {
                (c >> 1) ^ 0xedb8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}
