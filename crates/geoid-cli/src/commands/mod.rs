//! One module per subcommand.

pub mod bench;
pub mod bench_consistency;
pub mod bench_models;
pub mod consensus;
pub mod demo;
pub mod eval;
pub mod export;
pub mod geometry;
pub mod guide;
pub mod predict;
pub mod run;
pub mod scene;
pub mod synth;
pub mod train;
