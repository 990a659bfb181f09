//! One module per subcommand.

pub mod bench;
pub mod bench_diffusion;
pub mod consensus;
pub mod eval;
pub mod predict;
pub mod synth;
