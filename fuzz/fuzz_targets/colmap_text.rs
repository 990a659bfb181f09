//! A COLMAP text model: cameras.txt and images.txt from the two halves of the input, with a
//! valid depth map for any image named `a.png`.
#![no_main]
#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = common::folder();
    let (cameras, images) = common::halves(data);
    common::file(dir.path(), "sparse/cameras.txt", cameras);
    common::file(dir.path(), "sparse/images.txt", images);
    common::file(
        dir.path(),
        "depth/a.png.geometric.bin",
        &common::depth_map(),
    );
    let _ =
        geoid_core::geometry::colmap::read(&dir.path().join("sparse"), &dir.path().join("depth"));
});
