//! A COLMAP depth map (`width&height&channels&` then f32s) under a valid one-image model.
#![no_main]
#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

const CAMERAS: &str = "1 PINHOLE 4 3 2 2 2 1.5\n";
const IMAGES: &str = "1 1 0 0 0 0 0 0 1 a.png\n\n";

fuzz_target!(|data: &[u8]| {
    let dir = common::folder();
    common::file(dir.path(), "sparse/cameras.txt", CAMERAS.as_bytes());
    common::file(dir.path(), "sparse/images.txt", IMAGES.as_bytes());
    common::file(dir.path(), "depth/a.png.geometric.bin", data);
    let _ =
        geoid_core::geometry::colmap::read(&dir.path().join("sparse"), &dir.path().join("depth"));
});
