//! Phase 3: consensus-guided sampling (paper section 3.4, eq. 3 and 4). Each view's sampler is
//! re-run from its noise; at the guided steps the Tweedie estimate of x0 is decoded, compared
//! with the view's consensus targets under a weighted Huber loss, and the latent takes one
//! optimiser step down that loss before the scheduler's normal step.

pub mod loss;
pub mod optimizer;
pub mod sampler;

pub use loss::{consensus_loss, sample_bilinear, ViewTargets, HUBER_DELTA};
pub use optimizer::{LatentOptimizer, OptimizerKind};
pub use sampler::{guided_sample, GuidanceConfig, GuidedModel, StepLog, GUIDE_FROM};
