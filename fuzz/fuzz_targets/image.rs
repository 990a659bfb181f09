//! The image readers (PNG, JPEG, EXR), the first byte choosing which; headers past the pixel
//! limit are refused before decoding.
#![no_main]
#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&kind, bytes)) = data.split_first() else {
        return;
    };
    geoid_core::io::image::set_max_pixels(1 << 22);
    let name = ["x.png", "x.jpg", "x.exr"][kind as usize % 3];
    let dir = common::folder();
    let p = common::file(dir.path(), name, bytes);
    let _ = geoid_core::io::image::read_image_and_alpha(&p);
});
