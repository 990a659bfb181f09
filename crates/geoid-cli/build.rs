//! `geoid-torch` links libtorch through geoid-models; cargo applies link arguments only to
//! the package whose build script prints them, so the rpath and the kept `libtorch_cuda` that
//! geoid-models' build script explains are repeated here from what it passes on - for that
//! binary (and the tests) alone: `geoid` must not load libtorch at all.

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_GEOID_LIBTORCH_LIB");
    let Ok(lib) = std::env::var("DEP_GEOID_LIBTORCH_LIB") else {
        return;
    };
    println!("cargo:rustc-link-arg-bin=geoid-torch=-Wl,-rpath,{lib}");
    // The tests of the model commands that build their inputs with tch.
    println!("cargo:rustc-link-arg-tests=-Wl,-rpath,{lib}");
    if std::path::Path::new(&lib).join("libtorch_cuda.so").exists() {
        println!(
            "cargo:rustc-link-arg-bin=geoid-torch=-Wl,--no-as-needed,-ltorch_cuda,--as-needed"
        );
    }
}
