//! predictions.safetensors: the modalities, their shapes and the views metadata.
#![no_main]
#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = common::folder();
    let p = common::file(dir.path(), "predictions.safetensors", data);
    let _ = geoid_core::predictions::file::read(&p);
});
