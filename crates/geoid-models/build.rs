//! Makes the binaries, tests and benches of this crate start without LD_LIBRARY_PATH, and passes
//! the libtorch folder on (as `DEP_GEOID_LIBTORCH_LIB`) to the crates that build binaries over
//! this one, which must add the same link arguments: cargo applies `rustc-link-arg` only to the
//! targets of the package whose build script prints it.
//!
//! Two link arguments: an rpath to the folder torch-sys linked against (the PyPI wheel's
//! `torch/lib` has no rpath of its own), and `libtorch_cuda` kept as NEEDED under
//! `--no-as-needed` where it exists - nothing references its symbols directly, so the linker
//! would drop it and CUDA would silently report unavailable.

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") else {
        return;
    };
    println!("cargo:lib={lib}");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    if std::path::Path::new(&lib).join("libtorch_cuda.so").exists() {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
}
