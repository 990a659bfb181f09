//! One module per engine-free subcommand, plus the argument groups the model commands share
//! with them.

pub mod bench;
pub mod bench_consistency;
pub mod consensus;
pub mod eval;
pub mod export;
pub mod merge;
pub mod options;
pub mod plot;
pub mod scene;
pub mod synth;
