//! One module per subcommand.

pub mod bench;
pub mod bench_diffusion;
pub mod consensus;
pub mod eval;
pub mod guide;
pub mod predict;
pub mod run;
pub mod synth;
