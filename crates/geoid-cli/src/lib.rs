//! The engine-free half of the `geoid` command: argument definitions, the commands that need no
//! tensor engine (consensus, eval, export, synth, scene, plot, the consensus and consistency
//! benchmarks), and the hand-over of model commands to `geoid-torch`.
//!
//! Two binaries are built from this package. `geoid` links nothing of libtorch, so it starts in
//! a millisecond and installs with nothing but Rust; it runs every engine-free command itself
//! and replaces itself by `geoid-torch` (the same command line) for the commands that run a
//! model. `geoid-torch` (feature `models`, on by default) holds every command and links
//! libtorch. Users only ever type `geoid`.

pub mod allocator;
pub mod cli;
pub mod commands;
pub mod engine_free;
pub mod forward;
pub mod outcome;
pub mod plot;
pub mod progress;
