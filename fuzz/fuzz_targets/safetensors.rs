//! The safetensors reader: header checks, then every tensor read in full, copied and lent.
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
            // A lent tensor's own map: every value read through it.
            if let Ok((_, v)) = f.read_floats(&n) {
                std::hint::black_box(v.iter().copied().fold(0.0f32, f32::max));
            }
        }
    }
});
