//! Cargo resolves a package's build-dependencies (and so unifies their features) only when the
//! package has a build script: this one does nothing.
fn main() {}
