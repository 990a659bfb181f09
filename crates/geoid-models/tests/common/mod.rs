//! Helpers shared by the parity and loading tests (each test file uses a part).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The tiny random Marigold fixture folder.
pub fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/marigold-tiny")
}

/// The tiny random RGB<->X fixture folder.
pub fn rgbx_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/rgbx-tiny")
}

/// The tiny random VGGT fixture folder (the reference's oracle).
pub fn vggt_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/vggt-tiny")
}

/// The tiny VGGT's config (`config.json` holds it under `config`).
pub fn tiny_vggt_config() -> geoid_models::models::vggt::VggtConfig {
    geoid_models::models::vggt::VggtConfig::from_file(&vggt_fixture().join("config.json")).unwrap()
}

/// Max abs difference of two tensors of the same shape, in f64.
pub fn max_abs(a: &tch::Tensor, b: &tch::Tensor) -> f64 {
    assert_eq!(a.size(), b.size(), "shapes differ");
    f64::try_from(
        (a.to_kind(tch::Kind::Double) - b.to_kind(tch::Kind::Double))
            .abs()
            .max(),
    )
    .unwrap()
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

/// A private copy of the tiny model, so that the embedding cache the pipeline writes next to
/// the weights stays out of the repository.
pub fn model_copy() -> tempfile::TempDir {
    model_copy_of(&fixture())
}

/// A private copy of the `model/` folder of the fixture `fixture`.
pub fn model_copy_of(fixture: &Path) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    copy_dir(&fixture.join("model"), dir.path());
    dir
}
