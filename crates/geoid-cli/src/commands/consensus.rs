//! `geoid consensus`: phase 2 of the paper from a geometry and per-view predictions.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use geoid_core::consensus::{self, file};

use geoid_method::inputs::{check_output, peak_rss_bytes, read_geometry, read_predictions};

use super::options::consensus::Settings;
use crate::progress::spinner;

/// Voxel consensus (eq. 1), visibility (eq. 2) and per-view guidance targets.
///
/// Writes OUT (safetensors: voxels, consensus and sigma per modality, targets per view and
/// modality, and the depth maps and cameras that visibility needs) and OUT with `.json`
/// (counts, voxel size, seconds per stage). Defaults are the paper's (section 3.5).
#[derive(clap::Args)]
pub struct Args {
    /// Geometry: geometry.safetensors, a VGGT predictions.npz, or a COLMAP model folder.
    #[arg(long, value_name = "FILE|DIR")]
    pub geometry: PathBuf,
    /// COLMAP dense depth maps (default: MODEL/../stereo/depth_maps, the COLMAP dense workspace layout).
    #[arg(long, value_name = "DIR")]
    pub depth_maps: Option<PathBuf>,
    /// Initial per-view predictions: a predictions.safetensors or a folder with one subfolder
    /// per view (albedo/roughness/metallic as EXR or PNG).
    #[arg(long, value_name = "FILE|DIR")]
    pub predictions: PathBuf,
    /// Output consensus file.
    #[arg(long, value_name = "FILE", default_value = "consensus.safetensors")]
    pub out: PathBuf,
    #[command(flatten)]
    pub settings: Settings,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    check_output(&args.out, &[&args.geometry, &args.predictions])?;
    let summary = file::summary_path(&args.out);
    if summary == args.out {
        anyhow::bail!(
            "{}: the summary goes next to the output with `.json`, so the output must not end in `.json`; use e.g. consensus.safetensors",
            args.out.display()
        );
    }
    check_output(&summary, &[&args.geometry, &args.predictions])?;
    let config = args.settings.config();
    let pb = spinner("reading geometry and predictions");
    let t = Instant::now();
    let geometry = read_geometry(&args.geometry, args.depth_maps.as_deref())?;
    let predictions =
        read_predictions(&args.predictions)?.matched_to(&geometry.views, &args.predictions)?;
    let load = t.elapsed().as_secs_f64();
    let mut result = consensus::run_with_progress(geometry, &predictions, &config, &mut |stage| {
        pb.set_message(stage.to_string())
    })
    .with_context(|| {
        format!(
            "consensus of {} and {}",
            args.geometry.display(),
            args.predictions.display()
        )
    })?;
    drop(predictions);
    result.summary.seconds.load = load;
    pb.set_message(format!("writing {}", args.out.display()));
    let t = Instant::now();
    file::write(&args.out, &result)?;
    result.summary.seconds.write = t.elapsed().as_secs_f64();
    result.summary.peak_rss_bytes = peak_rss_bytes();
    file::write_summary(&args.out, &result.summary)?;
    pb.finish_and_clear();
    let s = &result.summary;
    tracing::info!(
        "{} views: {} of {} points kept, voxel size {:.5}, {} voxels ({} held out, {:.2} points and {:.2} views each), {:.3} s",
        s.views,
        s.points_kept,
        s.points_in,
        s.voxel_size,
        s.voxels,
        s.heldout_voxels,
        s.mean_observations_per_voxel,
        s.mean_views_per_voxel,
        s.seconds.total()
    );
    for (m, t) in &s.targets {
        tracing::info!("{m}: {} targets, {} outliers excluded", t.total, t.outliers);
    }
    println!("{}", args.out.display());
    Ok(())
}
