//! The safetensors reader: header checks, then every tensor read in full.
#![no_main]
#[path = "common.rs"]
mod common;

use geoid_core::io::safetensors::SafetensorsFile;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = common::folder();
    let p = common::file(dir.path(), "x.safetensors", data);
    if let Ok(mut f) = SafetensorsFile::open(&p) {
        let names: Vec<String> = f.names().map(str::to_string).collect();
        for n in names {
            let _ = f.read_f32(&n);
            let _ = f.read_i64(&n);
        }
    }
});
