//! One module per subcommand.

pub mod bench;
pub mod consensus;
pub mod eval;
pub mod synth;
