//! What the targets share: inputs become files in a temporary folder, since every reader of
//! geoid-core reads paths (they check file types and sizes before reading).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A fresh temporary folder for one input.
pub fn folder() -> tempfile::TempDir {
    tempfile::tempdir().expect("a temporary folder")
}

/// Writes `bytes` to `dir/name` and returns the path.
pub fn file(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    if let Some(parent) = p.parent() {
        std::fs::create_dir_all(parent).expect("a folder");
    }
    std::fs::write(&p, bytes).expect("a file");
    p
}

/// `data` cut in two at its first 0xFF byte (the second part empty when there is none), so one
/// input can fill two files.
pub fn halves(data: &[u8]) -> (&[u8], &[u8]) {
    match data.iter().position(|&b| b == 0xff) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[]),
    }
}

/// A valid 4 x 3 COLMAP depth map of ones.
pub fn depth_map() -> Vec<u8> {
    let mut b = b"4&3&1&".to_vec();
    for _ in 0..12 {
        b.extend_from_slice(&1f32.to_le_bytes());
    }
    b
}

/// Reads a COLMAP model whose two files (`names`) are the halves of `data`, with a valid depth
/// map for an image named `a.png`.
pub fn read_colmap_model(data: &[u8], names: [&str; 2]) {
    let dir = folder();
    let (cameras, images) = halves(data);
    file(dir.path(), &format!("sparse/{}", names[0]), cameras);
    file(dir.path(), &format!("sparse/{}", names[1]), images);
    file(dir.path(), "depth/a.png.geometric.bin", &depth_map());
    let _ =
        geoid_core::geometry::colmap::read(&dir.path().join("sparse"), &dir.path().join("depth"));
}
