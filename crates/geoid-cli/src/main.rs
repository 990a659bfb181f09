//! `geoid`: consistent intrinsic decompositions (albedo, roughness, metallicity) across an
//! unordered set of photos of one scene (Geo-ID). This binary only parses, wires and reports;
//! the method lives in `geoid-core` (geometry files, consensus, evaluation) and `geoid-models`
//! (VGGT, Marigold, the guided sampler).

mod commands;
mod inputs;
mod plot;
mod progress;
mod report;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use tracing_subscriber::EnvFilter;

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
    /// The whole method on a committed benchmark scene with the embedded pixel model: no
    /// download, about a minute on a CPU.
    ///
    /// A perturbed copy of the scene's true geometry stands in for an estimate; for each view
    /// count the unguided pass, the consensus, the guided pass and the held-out MAD of both,
    /// plus albedo PSNR / SSIM and roughness / metallicity RMSE against the true maps. Run it
    /// from the repository root (the scenes are in data/scenes/).
    Demo(commands::demo::Args),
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
    /// Phase 1: cameras, depth and world points of a folder of photos from VGGT.
    ///
    /// Images are brought to the VGGT grid as the reference loader does (--mode pad keeps the
    /// whole image on a white square; crop centre-crops), resized with Pillow's bicubic; every
    /// view's map from that grid to its image is stored in the file's `views` metadata.
    Geometry(commands::geometry::Args),
    /// Run a base predictor (Marigold IID Appearance, or RGB<->X with --model rgbx), unguided,
    /// on a folder of photos.
    ///
    /// Every image is processed independently, as the single-view model was trained: resized so
    /// its longer side is --resolution, N DDIM steps from seeded noise (RGB<->X: one pass per
    /// modality), decoded, resized back, converted to linear albedo, roughness and metallicity. The output folder is what
    /// `geoid consensus` and `geoid eval` read as --predictions.
    Predict(commands::predict::Args),
    /// Phase 3: the guided pass of the predictor, pulled towards a consensus file's targets.
    ///
    /// Each view is sampled again from its seeded noise; at every step from --guide-from on, the
    /// Tweedie estimate of the clean latent is decoded, read at the view's targets, and the
    /// latent takes one optimiser step down the weighted Huber loss (eq. 3, 4) before the DDIM
    /// step. Defaults are the paper's: 512 px, 10 steps and Adam at lr 50 for Marigold, 50 steps
    /// and lr 10 for RGB<->X (each modality's pass by its own targets), last 80 % guided,
    /// gradient through the UNet.
    Guide(commands::guide::Args),
    /// The whole method: geometry -> unguided predictions -> consensus -> guided predictions
    /// -> held-out consistency of both.
    ///
    /// Paper defaults: 512 px, 10 DDIM steps and Adam at lr 50 (RGB<->X: 50 steps, lr 10) on the
    /// last 80 % of the steps,
    /// the consensus defaults of `geoid consensus`. Each stage is skipped on a rerun when its
    /// inputs and settings are unchanged (OUT/manifest.json), so an interrupted run resumes.
    Run(Box<commands::run::Args>),
    /// Export geometry for other 3D tools (COLMAP text model with depth maps, PLY points).
    #[command(subcommand)]
    Export(commands::export::Export),
    /// Write a synthetic scene (geometry, perturbed predictions, true maps) with known answers.
    Synth(commands::synth::Args),
    /// A rendered scene's true or perturbed geometry as a geometry file, and the simulated
    /// predictor's maps (a simulation, not a model) as a predictions folder.
    Scene(commands::scene::Args),
    /// Train geoid's small pixel-space intrinsic model on procedural renders.
    ///
    /// The renders come from scripts/training/render_training.py. Marigold's objective in pixel
    /// space: v-prediction on a zero-terminal-SNR schedule, the photo concatenated with the
    /// noised target, masked MSE over the pixels that see a surface; Adam, warm-up, gradient
    /// clipping; the moving average of the weights is written. Runs on the CPU.
    Train(commands::train::Args),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(commands::bench::Bench),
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

/// The first line of libtorch's message in a tch panic (`... Err value: Torch("message\n
/// Exception raised from ...")`, newlines escaped by Debug).
fn torch_error_message(panic: &str) -> Option<&str> {
    let start = panic.find("Torch(\"")? + "Torch(\"".len();
    let rest = &panic[start..];
    let end = [rest.find("\\n"), rest.find("\")")]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(rest.len());
    Some(&rest[..end])
}

fn main() -> ExitCode {
    install_panic_hook();
    if std::env::args()
        .skip(1)
        .any(|a| a == "--version" || a == "-V")
    {
        print_version();
        return ExitCode::SUCCESS;
    }
    let cli = Cli::parse();
    let level = match (cli.quiet, cli.verbose) {
        (true, _) => "warn",
        (false, 0) => "info",
        (false, 1) => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    let result = match cli.command {
        Command::Demo(a) => commands::demo::run(a),
        Command::Consensus(a) => commands::consensus::run(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::Geometry(a) => commands::geometry::run(a),
        Command::Predict(a) => commands::predict::run(a),
        Command::Guide(a) => commands::guide::run(a),
        Command::Run(a) => commands::run::run(*a),
        Command::Export(e) => commands::export::run(e),
        Command::Synth(a) => commands::synth::run(a),
        Command::Scene(a) => commands::scene::run(a),
        Command::Train(a) => commands::train::run(a),
        Command::Bench(b) => commands::bench::run(b),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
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
