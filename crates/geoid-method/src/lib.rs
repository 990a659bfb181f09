//! Geo-ID as a library: the stages of a run in the paper's order (geometry, unguided pass,
//! consensus, guided pass, evaluation), the manifest that lets a rerun skip what is done, the
//! output lock, the shard split and merge of the per-view passes, and the run's settings as
//! plain data. The CLI, the demo, the Python package and a Ray driver call this and write no
//! stage logic of their own; the library prints nothing (progress goes through [`progress`]).
//!
//! The stages that run a model (VGGT, the passes) and the whole run are in
//! `geoid-method-models`, over this crate; this one builds with nothing but Rust.

pub mod bench;
pub mod config;
pub mod consensus;
pub mod evaluation;
pub mod inputs;
pub mod lock;
pub mod outcome;
pub mod pass;
pub mod progress;
pub mod report;
pub mod resume;
pub mod shard;
pub mod stage;
