//! One .npy array: magic, header dictionary, dtype, shape against the data.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = geoid_core::io::npy::read_npy(data, std::path::Path::new("fuzz.npy"));
});
