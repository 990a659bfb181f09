//! The rpath to libtorch for this package's own test binary: cargo applies link arguments
//! only to the package whose build script prints them (geoid-models' are not passed on).

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_GEOID_LIBTORCH_LIB");
    if let Ok(lib) = std::env::var("DEP_GEOID_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    }
}
