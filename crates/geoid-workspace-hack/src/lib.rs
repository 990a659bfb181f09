//! Deliberately empty: see Cargo.toml. The crate exists for its dependency list.
