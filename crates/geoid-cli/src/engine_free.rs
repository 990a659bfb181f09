//! The engine-free `geoid` command line: the engine-free commands run here, the model commands
//! are handed to `geoid-torch` ([`crate::forward`]). The `geoid` binary and the Python
//! package's `geoid` command both call [`main`].

use clap::{Parser, Subcommand};
use std::ffi::OsString;

use crate::cli::{status, CoreCommand, Limits, Verbosity};
use crate::commands::bench::{self, CoreBench};
use crate::commands::bench_consistency;
use crate::forward::{exec_torch, torch_exe, Forwarded};

/// Geo-ID: make per-view intrinsic predictions consistent across views through a voxel
/// consensus over the scene geometry.
#[derive(Parser)]
#[command(name = "geoid", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(flatten)]
    log: Verbosity,
    #[command(flatten)]
    limits: Limits,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    #[command(flatten)]
    Core(CoreCommand),
    /// The whole method on a committed benchmark scene with the embedded pixel model: no
    /// download, about a minute on a CPU (runs a model).
    Demo(Forwarded),
    /// Phase 1: cameras, depth and world points of a folder of photos from VGGT (runs a model).
    Geometry(Forwarded),
    /// Run a base predictor (Marigold IID Appearance, RGB<->X or geoid's pixel model),
    /// unguided, on a folder of photos (runs a model).
    Predict(Forwarded),
    /// Phase 3: the guided pass of the predictor, pulled towards a consensus file's targets
    /// (runs a model).
    Guide(Forwarded),
    /// The whole method: geometry -> unguided predictions -> consensus -> guided predictions
    /// -> held-out consistency of both (runs a model).
    Run(Forwarded),
    /// Train geoid's small pixel-space intrinsic model on procedural renders (runs a model).
    Train(Forwarded),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(Bench),
}

#[derive(Subcommand)]
enum Bench {
    #[command(flatten)]
    Core(CoreBench),
    /// Seconds per UNet call and per VAE decode of the full-size SD2 configuration (runs a
    /// model).
    Diffusion(Forwarded),
    /// Seconds per view of the unguided and guided passes (runs a model).
    Guidance(Forwarded),
    /// Seconds and peak memory of the full-size VGGT-1B architecture (runs a model).
    Vggt(Forwarded),
}

/// `geoid --version`: the model binary's (which names the libtorch it runs on and the devices
/// it can use) where there is one; else this build's.
fn print_version(args: &[OsString]) -> anyhow::Result<()> {
    if torch_exe().is_ok() {
        exec_torch(args)?;
    }
    println!("geoid {}", env!("CARGO_PKG_VERSION"));
    println!("engine-free build: no model binary (geoid-torch) found; model commands unavailable");
    Ok(())
}

/// Runs the engine-free `geoid` on `args` (the program's name first), as the binary and the
/// Python package's `geoid` command do, and gives the process's exit code (0 success, 1 a
/// failed command, 2 a command line clap refused).
pub fn main(args: Vec<OsString>) -> u8 {
    let rest = &args[args.len().min(1)..];
    if rest.iter().any(|a| a == "--version" || a == "-V") {
        return status(print_version(rest));
    }
    let cli = match Cli::try_parse_from(&args) {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return e.exit_code().clamp(0, 255) as u8;
        }
    };
    cli.limits.apply();
    let command = match cli.command {
        Command::Core(c) => c,
        Command::Bench(Bench::Core(CoreBench::Consensus(a))) => {
            cli.log.init();
            return status(bench::consensus(a));
        }
        Command::Bench(Bench::Core(CoreBench::Consistency(a))) if a.model.is_none() => {
            cli.log.init();
            return status(bench_consistency::run(*a, None));
        }
        _ => return status(exec_torch(rest).map(|_| ())),
    };
    cli.log.init();
    status(command.run())
}
