//! A rendered scene folder: scene.json and cameras.json from the two halves of the input.
#![no_main]
#[path = "common.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = common::folder();
    let (scene, cameras) = common::halves(data);
    common::file(dir.path(), "scene.json", scene);
    common::file(dir.path(), "cameras.json", cameras);
    std::fs::create_dir_all(dir.path().join("depth")).expect("a folder");
    let _ = geoid_core::scene::read(dir.path());
});
