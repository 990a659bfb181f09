//! Diffusion schedulers. Only DDIM so far: what Marigold and RGB<->X ship with.

pub mod ddim;
mod schedule;

pub use ddim::{DdimConfig, DdimScheduler};
pub use schedule::{BetaSchedule, PredictionType, TimestepSpacing};
