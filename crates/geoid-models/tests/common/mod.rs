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

/// f32's unit roundoff u = 2^-24: one correctly rounded operation moves a value by at most u
/// of itself. The float bounds of these tests are written as multiples of it (see each test
/// for the derivation), never as numbers one machine happened to give.
pub const U: f64 = f32::EPSILON as f64 / 2.0;

/// The largest |a - b| over the tensor, in units of u times the reference's largest magnitude
/// (`max|b|`): an error "in ulps of the value range". libtorch's kernels (AVX-512, AVX2, the
/// default path) sum in different orders, so results agree only to a few such ulps, growing
/// with the length of the sums and the depth of the network.
pub fn range_ulps(a: &tch::Tensor, b: &tch::Tensor) -> f64 {
    let scale = f64::try_from(b.to_kind(tch::Kind::Double).abs().max()).unwrap();
    max_abs(a, b) / (U * scale.max(f64::MIN_POSITIVE))
}

/// Asserts `range_ulps(got, want) <= bound` and prints the measured figure (`--nocapture`).
pub fn assert_range_ulps(name: &str, got: &tch::Tensor, want: &tch::Tensor, bound: f64) {
    let e = range_ulps(got, want);
    eprintln!(
        "{name}: {e:.1} u of the range (bound {bound:.0}), max abs {:.2e}",
        max_abs(got, want)
    );
    assert!(
        e <= bound,
        "{name}: {e:.1} u of the range, over the bound of {bound} u"
    );
}

/// The tensors of an oracle file (`oracle.safetensors` of a fixture), by name.
pub fn read_oracle(path: &Path) -> std::collections::HashMap<String, tch::Tensor> {
    tch::Tensor::read_safetensors(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// The oracle tensor `name`.
pub fn get<'a>(
    o: &'a std::collections::HashMap<String, tch::Tensor>,
    name: &str,
) -> &'a tch::Tensor {
    o.get(name)
        .unwrap_or_else(|| panic!("oracle has no {name}"))
}

/// Token ids stored as a tensor.
pub fn ids(t: &tch::Tensor) -> Vec<i64> {
    Vec::<i64>::try_from(t.flatten(0, -1)).unwrap()
}
