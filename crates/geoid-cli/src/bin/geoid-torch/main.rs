//! `geoid-torch`: every `geoid` command, the model commands among them (VGGT, Marigold,
//! RGB<->X, the pixel model, the guided sampler), linked to libtorch. Users type `geoid`, which
//! hands the model commands over to this binary; the engine-free commands run here too, for
//! the stages of `geoid run` and `geoid demo`. This binary only parses, wires and reports; the
//! method lives in `geoid-core` and `geoid-models`.

mod bench_models;
mod demo;
mod geometry;
mod guide;
mod predict;
mod run;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use geoid_cli::cli::{finish, torch_error_message, CoreCommand, Limits, Verbosity};
use geoid_cli::commands::bench::{self, CoreBench};
use geoid_cli::commands::bench_consistency;

/// mimalloc, with its transparent-huge-page advice and without purging: see
/// [`geoid_cli::allocator`].
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
    /// download, about a minute on a CPU.
    ///
    /// A perturbed copy of the scene's true geometry stands in for an estimate; for each view
    /// count the unguided pass, the consensus, the guided pass and the held-out MAD of both,
    /// plus albedo PSNR / SSIM and roughness / metallicity RMSE against the true maps. Run it
    /// from the repository root (the scenes are in data/scenes/).
    Demo(demo::Args),
    /// Phase 1: cameras, depth and world points of a folder of photos from VGGT.
    ///
    /// Images are brought to the VGGT grid as the reference loader does (--mode pad keeps the
    /// whole image on a white square; crop centre-crops), resized with Pillow's bicubic; every
    /// view's map from that grid to its image is stored in the file's `views` metadata.
    Geometry(geometry::Args),
    /// Run a base predictor (Marigold IID Appearance, or RGB<->X with --model rgbx), unguided,
    /// on a folder of photos.
    ///
    /// Every image is processed independently, as the single-view model was trained: resized so
    /// its longer side is --resolution, N DDIM steps from seeded noise (RGB<->X: one pass per
    /// modality), decoded, resized back, converted to linear albedo, roughness and metallicity. The output folder is what
    /// `geoid consensus` and `geoid eval` read as --predictions.
    Predict(predict::Args),
    /// Phase 3: the guided pass of the predictor, pulled towards a consensus file's targets.
    ///
    /// Each view is sampled again from its seeded noise; at every step from --guide-from on, the
    /// Tweedie estimate of the clean latent is decoded, read at the view's targets, and the
    /// latent takes one optimiser step down the weighted Huber loss (eq. 3, 4) before the DDIM
    /// step. Defaults are the paper's: 512 px, 10 steps and Adam at lr 50 for Marigold, 50 steps
    /// and lr 10 for RGB<->X (each modality's pass by its own targets), last 80 % guided,
    /// gradient through the UNet.
    Guide(guide::Args),
    /// The whole method: geometry -> unguided predictions -> consensus -> guided predictions
    /// -> held-out consistency of both.
    ///
    /// Paper defaults: 512 px, 10 DDIM steps and Adam at lr 50 (RGB<->X: 50 steps, lr 10) on the
    /// last 80 % of the steps,
    /// the consensus defaults of `geoid consensus`. Each stage is skipped on a rerun when its
    /// inputs and settings are unchanged (OUT/manifest.json), so an interrupted run resumes.
    Run(Box<run::Args>),
    /// Train geoid's small pixel-space intrinsic model on procedural renders.
    ///
    /// The renders come from scripts/training/render_training.py. Marigold's objective in pixel
    /// space: v-prediction on a zero-terminal-SNR schedule, the photo concatenated with the
    /// noised target, masked MSE over the pixels that see a surface; Adam, warm-up, gradient
    /// clipping; the moving average of the weights is written. Runs on the CPU.
    Train(train::Args),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(Bench),
}

/// Benchmarks.
#[derive(Subcommand)]
enum Bench {
    #[command(flatten)]
    Core(CoreBench),
    /// Seconds per UNet call and per VAE decode of the full-size SD2 configuration (random
    /// weights, no checkpoint needed); `scripts/bench-diffusion.sh` puts diffusers next to it.
    Diffusion(bench_models::DiffusionBench),
    /// Seconds per view of Marigold's unguided and guided passes (full-size architecture,
    /// random weights, random targets): the cost of phase 3.
    Guidance(bench_models::GuidanceBench),
    /// Seconds and peak memory of the full-size VGGT-1B architecture (random weights).
    Vggt(bench_models::VggtBench),
}

/// `geoid --version`: the crate version, then the libtorch it runs on and the devices it can
/// use (found at run time, since the binary may run against another machine's libtorch).
fn print_version() {
    println!("geoid {}", env!("CARGO_PKG_VERSION"));
    println!("{}", geoid_models::device::TorchInfo::current().describe());
}

/// libtorch reports failures such as running out of GPU memory as panics of tch's tensor
/// operations; they get a one-line error with what to change instead of a backtrace prompt.
/// Other panics are bugs and keep the default report.
fn install_panic_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let text = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        let Some(msg) = torch_error_message(text) else {
            return default(info);
        };
        eprintln!("error: libtorch failed: {msg}");
        if msg.contains("out of memory") {
            eprintln!(
                "hint: use fewer views (--views), a lower --resolution, or --precision bf16 on a GPU"
            );
        }
    }));
}

fn main() -> ExitCode {
    geoid_cli::allocator::keep_freed_memory();
    install_panic_hook();
    if std::env::args()
        .skip(1)
        .any(|a| a == "--version" || a == "-V")
    {
        print_version();
        return ExitCode::SUCCESS;
    }
    let cli = Cli::parse();
    cli.log.init();
    cli.limits.apply();
    finish(match cli.command {
        Command::Core(c) => c.run(),
        Command::Demo(a) => demo::run(a),
        Command::Geometry(a) => geometry::run(a),
        Command::Predict(a) => predict::run(a),
        Command::Guide(a) => guide::run(a),
        Command::Run(a) => run::run(*a),
        Command::Train(a) => train::run(a),
        Command::Bench(Bench::Core(CoreBench::Consensus(a))) => bench::consensus(a),
        Command::Bench(Bench::Core(CoreBench::Consistency(a))) => {
            bench_consistency::run(*a, Some(geoid_method_models::bench::load))
        }
        Command::Bench(Bench::Diffusion(a)) => bench_models::run(a),
        Command::Bench(Bench::Guidance(a)) => bench_models::guidance(a),
        Command::Bench(Bench::Vggt(a)) => bench_models::vggt(a),
    })
}
