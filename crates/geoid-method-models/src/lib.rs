//! The stages of the method that run a model - VGGT's geometry, the predictor's unguided and
//! guided passes - and the whole run, over the engine-free stages, manifest and lock of
//! `geoid-method`.
//!
//! A crate of its own rather than a feature of `geoid-method`: cargo unifies a package's
//! features over one build, so a `models` feature turned on for `geoid-torch` would link
//! libtorch into the engine-free `geoid` binary too (which uses `geoid-method` for its inputs
//! and merges), and `geoid` must start without it.

pub mod bench;
pub mod geometry;
pub mod guidance;
pub mod predictor;
pub mod run;
