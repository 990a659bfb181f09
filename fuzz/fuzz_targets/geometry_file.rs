//! geometry.safetensors: tensors, shapes, the views metadata and the camera checks.
#![no_main]
#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = common::folder();
    let p = common::file(dir.path(), "geometry.safetensors", data);
    let _ = geoid_core::geometry::file::read(&p);
});
