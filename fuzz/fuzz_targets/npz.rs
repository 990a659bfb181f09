//! A VGGT predictions.npz: the zip archive, each .npy in it, and the geometry built from them.
#![no_main]
#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = common::folder();
    let p = common::file(dir.path(), "predictions.npz", data);
    let _ = geoid_core::geometry::npz::read(&p);
});
