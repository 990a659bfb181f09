//! `geoid eval`: held-out cross-view consistency of any predictions, and quality against
//! ground truth.

use std::path::PathBuf;

use anyhow::{Context, Result};
use geoid_core::consensus::file;
use geoid_core::evaluation::consistency::{consistency, ConsistencyReport, VoxelSet};
use geoid_core::evaluation::quality::{quality, Quality};
use serde::Serialize;

use geoid_method::inputs::{check_output, read_predictions, read_truth, write_json};

/// Cross-view consistency (MAD, lower is better) of per-view predictions on a consensus file's
/// voxels, as the paper scores every method: for each voxel, the views where it is visible,
/// the median absolute deviation of their values at the projected centre.
///
/// Works for predictions from any method and at any resolution, as long as the views carry the
/// same names (or come in the same order) as the consensus file's.
#[derive(clap::Args)]
pub struct Args {
    /// A consensus file from `geoid consensus`.
    #[arg(long, value_name = "FILE")]
    pub consensus: PathBuf,
    /// The predictions to score (predictions.safetensors or a folder).
    #[arg(long, value_name = "FILE|DIR")]
    pub predictions: PathBuf,
    /// Voxels to score: `heldout` (never used as targets; the paper's protocol) or `all`.
    #[arg(long, default_value = "heldout")]
    pub voxels: VoxelSet,
    /// Write the scores as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Ground-truth maps (predictions format): adds albedo PSNR / SSIM and roughness /
    /// metallicity RMSE. A rendered scene's gt/ is scored where its depth sees a surface only
    /// (the renderer's background maps are zeros, no material's); elsewhere NaN marks pixels
    /// without truth.
    #[arg(long, value_name = "FILE|DIR")]
    pub gt: Option<PathBuf>,
}

#[derive(Serialize)]
struct Report {
    #[serde(flatten)]
    consistency: ConsistencyReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    quality: Option<Quality>,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    if let Some(json) = &args.json {
        let mut inputs = vec![args.consensus.as_path(), args.predictions.as_path()];
        inputs.extend(args.gt.as_deref());
        check_output(json, &inputs)?;
    }
    let c = file::read(&args.consensus)?;
    let p = read_predictions(&args.predictions)?.matched_to(&c.views, &args.predictions)?;
    let consistency = consistency(&c, &p, args.voxels)
        .with_context(|| format!("scoring {}", args.predictions.display()))?;
    let quality = match &args.gt {
        Some(gt) => {
            let g = read_truth(gt)?.matched_to(&c.views, gt)?;
            Some(quality(&p, &g)?)
        }
        None => None,
    };
    let report = Report {
        consistency,
        quality,
    };
    print_table(&report);
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    Ok(())
}

fn print_table(r: &Report) {
    let c = &r.consistency;
    println!(
        "{:<10} {:>10} {:>10} {:>10}",
        "modality", "MAD", "std", "median"
    );
    for (m, s) in &c.modalities {
        println!(
            "{m:<10} {:>10.5} {:>10.5} {:>10.5}",
            s.mad, s.mad_std, s.mad_median
        );
    }
    println!(
        "{} voxels scored ({:?}), {} skipped (visible in fewer than 2 views), {:.2} views per voxel",
        c.voxels_scored, c.voxels, c.voxels_skipped, c.mean_views_per_scored_voxel
    );
    if let Some(q) = &r.quality {
        let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.4}"));
        println!(
            "quality vs ground truth ({} views): albedo PSNR {} dB, SSIM {}; roughness RMSE {}; metallic RMSE {}",
            q.views,
            f(q.albedo_psnr),
            f(q.albedo_ssim),
            f(q.roughness_rmse),
            f(q.metallic_rmse)
        );
    }
}
