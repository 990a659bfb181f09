//! Phase 3's sampler settings from a run's: the predictor's learning rate and guided share of
//! the steps unless they are given, refused when they would guide no step (the guided maps
//! would be the unguided ones, reported as a 0 % change).

use anyhow::{bail, Result};
use geoid_models::guidance::{GuidanceConfig, OptimizerKind};
use geoid_models::predictor::PredictorKind;

use geoid_method::config::{GuideSettings, Optimizer};

/// The sampler's settings of a run's.
pub trait Guidance {
    /// The sampler's config for the predictor `kind` sampling in `steps` steps.
    fn config(&self, kind: PredictorKind, steps: usize) -> Result<GuidanceConfig>;
}

impl Guidance for GuideSettings {
    fn config(&self, kind: PredictorKind, steps: usize) -> Result<GuidanceConfig> {
        let guide_from = self.guide_from.unwrap_or(kind.default_guide_from());
        if !(0.0..=1.0).contains(&guide_from) {
            bail!("--guide-from {guide_from} must lie in [0, 1]");
        }
        let lr = self.lr.unwrap_or(kind.paper_lr());
        if !(lr.is_finite() && lr > 0.0) {
            bail!("--lr {lr} must be a positive number");
        }
        let cfg = GuidanceConfig {
            optimizer: match self.optimizer {
                Optimizer::Adam => OptimizerKind::Adam,
                Optimizer::Sgd => OptimizerKind::Sgd,
            },
            lr,
            guide_from,
            grad_through_unet: self.grad_through_unet,
        };
        if !(0..steps).any(|k| cfg.guided(k, steps)) {
            bail!(
                "--steps {steps} with --guide-from {guide_from} guides no step (step k of N is guided when k >= guide-from x N); \
                 take more steps or a smaller --guide-from"
            );
        }
        Ok(cfg)
    }
}
