//! `geoid`: consistent intrinsic decompositions (albedo, roughness, metallicity) across an
//! unordered set of photos of one scene (Geo-ID). This binary links no tensor engine: it runs
//! the engine-free commands itself and hands the model commands to `geoid-torch` (see the
//! library's docs).

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use geoid_cli::cli::{finish, init_logging, CoreCommand};
use geoid_cli::commands::bench::{self, CoreBench};
use geoid_cli::commands::bench_consistency;
use geoid_cli::forward::{exec_torch, torch_exe, Forwarded};

/// mimalloc keeps freed memory for reuse: phase 2 allocates and frees hundreds of megabytes in
/// large blocks, which the system allocator maps fresh each time (a page fault per 4 KiB).
/// Built without its transparent-huge-page advice (`no_thp`): on the 2-core VM every fault on
/// an advised region zeroed a whole 2 MiB page, and regions purged and reused were zeroed again,
/// which cost a fifth of phase 2's CPU time.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Geo-ID: make per-view intrinsic predictions consistent across views through a voxel
/// consensus over the scene geometry.
#[derive(Parser)]
#[command(name = "geoid", version, about, long_about = None, propagate_version = true)]
struct Cli {
    /// More log output (-v debug, -vv trace). RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only warnings and errors.
    #[arg(short, long, global = true)]
    quiet: bool,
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
fn print_version() -> anyhow::Result<()> {
    if torch_exe().is_ok() {
        exec_torch()?;
    }
    println!("geoid {}", env!("CARGO_PKG_VERSION"));
    println!("engine-free build: no model binary (geoid-torch) found; model commands unavailable");
    Ok(())
}

fn main() -> ExitCode {
    if std::env::args()
        .skip(1)
        .any(|a| a == "--version" || a == "-V")
    {
        return finish(print_version());
    }
    let cli = Cli::parse();
    let command = match cli.command {
        Command::Core(c) => c,
        Command::Bench(Bench::Core(CoreBench::Consensus(a))) => {
            init_logging(cli.quiet, cli.verbose);
            return finish(bench::consensus(a));
        }
        Command::Bench(Bench::Core(CoreBench::Consistency(a))) if a.model.is_none() => {
            init_logging(cli.quiet, cli.verbose);
            return finish(bench_consistency::run(*a, None));
        }
        _ => return finish(exec_torch().map(|_| ())),
    };
    init_logging(cli.quiet, cli.verbose);
    finish(command.run())
}
