//! A COLMAP text model: cameras.txt and images.txt from the two halves of the input.
#![no_main]
#[path = "common.rs"]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| common::read_colmap_model(
    data,
    ["cameras.txt", "images.txt"]
));
