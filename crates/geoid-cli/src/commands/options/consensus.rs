//! The options of phase 2, shared by every command that runs it.

use geoid_core::consensus::confidence::ConfMode;
use geoid_core::consensus::targets::TargetForm;
use geoid_core::consensus::{self, ConsensusConfig, Estimator};
use geoid_core::predictors::PredictorKind;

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
    /// mean and std, the paper's ablation). Default: the predictor's - the paper's median, the
    /// mean for the pixel model (chosen on the validation scenes); median with no predictor.
    /// `--outlier-k inf` turns outlier rejection off.
    #[arg(long, value_name = "EST")]
    pub estimator: Option<Estimator>,
}

impl Settings {
    /// The core configuration of a consensus made without a predictor (the paper's estimator
    /// unless one is asked for).
    pub fn config(&self) -> ConsensusConfig {
        self.config_for(None)
    }

    /// The core configuration of a run with predictor `kind`: its estimator unless one is
    /// asked for.
    pub fn config_for(&self, kind: Option<PredictorKind>) -> ConsensusConfig {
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
            estimator: self
                .estimator
                .or(kind.map(PredictorKind::default_estimator))
                .unwrap_or_default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        settings: Settings,
    }

    fn estimator(args: &[&str], kind: Option<PredictorKind>) -> Estimator {
        let cli = Cli::try_parse_from(std::iter::once("geoid").chain(args.iter().copied()))
            .expect("the options parse");
        cli.settings.config_for(kind).estimator
    }

    #[test]
    fn the_estimator_is_the_predictors_unless_asked_for() {
        assert_eq!(estimator(&[], None), Estimator::Median);
        assert_eq!(
            estimator(&[], Some(PredictorKind::Marigold)),
            Estimator::Median
        );
        assert_eq!(estimator(&[], Some(PredictorKind::RgbX)), Estimator::Median);
        assert_eq!(estimator(&[], Some(PredictorKind::Pixel)), Estimator::Mean);
        assert_eq!(
            estimator(&["--estimator", "median"], Some(PredictorKind::Pixel)),
            Estimator::Median
        );
        assert_eq!(
            estimator(&["--estimator", "mean"], Some(PredictorKind::Marigold)),
            Estimator::Mean
        );
    }
}
