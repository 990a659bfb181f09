//! A COLMAP binary model: cameras.bin and images.bin from the two halves of the input.
#![no_main]
#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = common::folder();
    let (cameras, images) = common::halves(data);
    common::file(dir.path(), "sparse/cameras.bin", cameras);
    common::file(dir.path(), "sparse/images.bin", images);
    common::file(
        dir.path(),
        "depth/a.png.geometric.bin",
        &common::depth_map(),
    );
    let _ =
        geoid_core::geometry::colmap::read(&dir.path().join("sparse"), &dir.path().join("depth"));
});
