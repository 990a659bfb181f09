//! `geoid consensus`: phase 2 of the paper from a geometry and per-view predictions.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use geoid_core::consensus::confidence::ConfMode;
use geoid_core::consensus::targets::TargetForm;
use geoid_core::consensus::{self, file, ConsensusConfig, Estimator};

use crate::inputs::{check_output, peak_rss_bytes, read_geometry, read_predictions};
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

/// The settings of phase 2, shared by every command that runs it.
#[derive(clap::Args, Clone)]
pub struct Settings {
    /// How --tau-c applies: `quantile` drops that share of the least confident points (VGGT
    /// confidences are >= 1, so the literal reading keeps all); `absolute` keeps c >= tau;
    /// `normalized` keeps 1 - 1/c >= tau.
    #[arg(long, default_value = "quantile", value_name = "MODE")]
    pub conf_mode: ConfMode,
    /// Confidence threshold tau_c (section 3.2).
    #[arg(long, default_value_t = consensus::confidence::TAU_C)]
    pub tau_c: f64,
    /// Voxel side = alpha x median nearest-neighbour distance of the pooled cloud.
    #[arg(long, default_value_t = consensus::ALPHA)]
    pub alpha: f64,
    /// Fixed voxel side in world units (overrides --alpha).
    #[arg(long)]
    pub voxel_size: Option<f64>,
    /// Minimum distinct views per voxel.
    #[arg(long, default_value_t = consensus::voxels::N_MIN)]
    pub n_min: usize,
    /// Share of voxels held out for evaluation, never used as targets.
    #[arg(long, default_value_t = consensus::voxels::HOLDOUT)]
    pub holdout: f64,
    /// Seed of the held-out split and of the nearest-neighbour query sample.
    #[arg(long = "split-seed", id = "split_seed", default_value_t = 0)]
    pub seed: u64,
    /// Relative depth tolerance of the visibility test (eq. 2).
    #[arg(long, default_value_t = consensus::visibility::EPS_VISIBILITY)]
    pub eps: f64,
    /// A view's value further than k x max(sigma, floor) from the consensus gets no target.
    #[arg(long, default_value_t = consensus::targets::OUTLIER_K)]
    pub outlier_k: f64,
    /// Floor on sigma in the outlier rule and the target weight.
    #[arg(long, default_value_t = consensus::targets::SIGMA_FLOOR)]
    pub sigma_floor: f64,
    /// Query points for the median nearest-neighbour distance (each answered exactly).
    #[arg(long, default_value_t = consensus::NN_SAMPLES)]
    pub nn_samples: usize,
    /// Target form: `pixel` merges the visible voxels that land in one prediction pixel into
    /// one target (weighted mean value, summed weight; the same Huber loss up to sub-pixel
    /// position, and at most one target per pixel however many views); `voxel` keeps one
    /// target per visible voxel at its sub-pixel projection (the literal reading).
    #[arg(long, default_value = "pixel", value_name = "FORM")]
    pub targets: TargetForm,
    /// Voxel estimator: `median` (eq. 1: weighted median, 1.4826 x MAD) or `mean` (weighted
    /// mean and std, the paper's ablation). `--outlier-k inf` turns outlier rejection off.
    #[arg(long, default_value = "median", value_name = "EST")]
    pub estimator: Estimator,
}

impl Settings {
    /// The core configuration.
    pub fn config(&self) -> ConsensusConfig {
        ConsensusConfig {
            conf_mode: self.conf_mode,
            tau_c: self.tau_c,
            alpha: self.alpha,
            voxel_size: self.voxel_size,
            n_min: self.n_min,
            holdout: self.holdout,
            seed: self.seed,
            eps: self.eps,
            outlier_k: self.outlier_k,
            sigma_floor: self.sigma_floor,
            nn_samples: self.nn_samples,
            targets: self.targets,
            estimator: self.estimator,
        }
    }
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
