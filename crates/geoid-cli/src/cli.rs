//! What both binaries share around the commands: the engine-free subcommands, logging, and
//! how errors reach the user.

use std::process::ExitCode;

use clap::Subcommand;
use tracing_subscriber::EnvFilter;

use crate::commands;

/// The subcommands that need no tensor engine, with their help; both binaries list them.
#[derive(Subcommand)]
pub enum CoreCommand {
    /// Phase 2: voxel consensus and per-view guidance targets from geometry + predictions.
    ///
    /// Pools the confident 3D points of all views, groups them into voxels of alpha x the median
    /// nearest-neighbour distance, takes per voxel the weighted median (eq. 1) of the views'
    /// initial predictions and its MAD, holds out a share of voxels for evaluation, and writes
    /// for every view the targets of the voxels it sees (eq. 2), outliers excluded. OUT holds
    /// voxels, consensus, targets and the depth maps and cameras; OUT with `.json` the counts
    /// and seconds per stage. Defaults are the paper's.
    Consensus(commands::consensus::Args),
    /// Score any predictions for cross-view consistency on a consensus file's voxels (and
    /// against ground truth with --gt).
    ///
    /// For every held-out voxel (or every voxel with `--voxels all`) and the views where it is
    /// visible, the median absolute deviation of their values at the projected centre; averaged
    /// over channels, then voxels. Lower is more consistent. Predictions from any method and at
    /// any resolution are scored on the same correspondences, as long as their views carry the
    /// consensus file's names (or come in its order).
    Eval(commands::eval::Args),
    /// Export geometry and the material maps on it for other 3D tools (COLMAP, PLY, MatSpray,
    /// nerfstudio, glTF textures).
    #[command(subcommand)]
    Export(commands::export::Export),
    /// Check that a pass folder written in shards (`geoid predict|guide --shard K/N`) holds
    /// every view, made with one set of settings, and write its combined files (views.json,
    /// predictions.safetensors).
    Merge(commands::merge::Args),
    /// Write a synthetic scene (geometry, perturbed predictions, true maps) with known answers.
    Synth(commands::synth::Args),
    /// A rendered scene's true or perturbed geometry as a geometry file, and the simulated
    /// predictor's maps (a simulation, not a model) as a predictions folder.
    Scene(commands::scene::Args),
    /// Draw the plots of a consistency benchmark (consistency.json) or a training run
    /// (training.json) from its JSON, beside it: no rerun of the models behind them.
    Plot(commands::plot::Args),
}

impl CoreCommand {
    /// Runs the command.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            CoreCommand::Consensus(a) => commands::consensus::run(a),
            CoreCommand::Eval(a) => commands::eval::run(a),
            CoreCommand::Export(e) => commands::export::run(e),
            CoreCommand::Merge(a) => commands::merge::run(a),
            CoreCommand::Synth(a) => commands::synth::run(a),
            CoreCommand::Scene(a) => commands::scene::run(a),
            CoreCommand::Plot(a) => commands::plot::run(a),
        }
    }
}

/// The logging options of both binaries: `-q` / `-v` (RUST_LOG overrides), on stderr.
#[derive(clap::Args)]
pub struct Verbosity {
    /// More log output (-v debug, -vv trace). RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only warnings and errors.
    #[arg(short, long, global = true)]
    quiet: bool,
}

/// Limits every command applies to its inputs.
#[derive(clap::Args, Clone, Debug)]
pub struct Limits {
    /// Refuse images of more pixels than this (checked from the file's header, before decoding:
    /// a small file can declare a huge image).
    #[arg(long, global = true, value_name = "N", default_value_t = geoid_core::io::image::MAX_PIXELS_DEFAULT)]
    max_pixels: u64,
}

impl Limits {
    /// Makes the limits this process's.
    pub fn apply(&self) {
        geoid_core::io::image::set_max_pixels(self.max_pixels);
    }
}

impl Verbosity {
    /// Starts logging at the chosen level.
    pub fn init(&self) {
        let level = match (self.quiet, self.verbose) {
            (true, _) => "warn",
            (false, 0) => "info",
            (false, 1) => "debug",
            _ => "trace",
        };
        let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(level));
        // A second call in one process (the Python package runs commands in the interpreter's)
        // keeps the first subscriber.
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .with_target(false)
            .try_init();
    }
}

/// The exit code of a command's result (0 or 1), with the error and its causes on stderr.
pub fn status(result: anyhow::Result<()>) -> u8 {
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

/// [`status`] as a process exit code.
pub fn finish(result: anyhow::Result<()>) -> ExitCode {
    ExitCode::from(status(result))
}

/// The first line of libtorch's message in a tch panic (`... Err value: Torch("message\n
/// Exception raised from ...")`, newlines escaped by Debug).
pub fn torch_error_message(panic: &str) -> Option<&str> {
    let start = panic.find("Torch(\"")? + "Torch(\"".len();
    let rest = &panic[start..];
    let end = [rest.find("\\n"), rest.find("\")")]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(rest.len());
    Some(&rest[..end])
}

#[cfg(test)]
mod tests {
    use super::torch_error_message;

    #[test]
    fn libtorch_panics_become_their_first_line() {
        let p = r#"called `Result::unwrap()` on an `Err` value: Torch("CUDA out of memory. Tried to allocate 2.00 GiB\nException raised from malloc at c10/cuda/CUDACachingAllocator.cpp:1 (most recent call first):\nframe #0: ...")"#;
        assert_eq!(
            torch_error_message(p),
            Some("CUDA out of memory. Tried to allocate 2.00 GiB")
        );
        assert_eq!(
            torch_error_message(r#"Err value: Torch("short")"#),
            Some("short")
        );
        assert_eq!(torch_error_message("index out of bounds"), None);
    }
}
