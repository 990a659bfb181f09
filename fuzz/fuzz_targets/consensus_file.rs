//! The consensus file: every tensor, offset, target pixel, value, weight and voxel index.
#![no_main]
#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = common::folder();
    let p = common::file(dir.path(), "c.safetensors", data);
    let _ = geoid_core::consensus::file::read(&p);
});
