//! The scheduler settings of a diffusers config that every scheduler shares: what the model
//! predicts, how inference timesteps are spaced, the beta schedule.

use serde::Deserialize;

/// What the model predicts (`prediction_type` of the scheduler config).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PredictionType {
    /// The added noise.
    Epsilon,
    /// v = sqrt(alpha_bar) * noise - sqrt(1 - alpha_bar) * x0 (Salimans and Ho).
    VPrediction,
    /// The clean sample x0 itself.
    Sample,
}

/// How the inference timesteps are spread over the training ones (`timestep_spacing`; table 2
/// of Lin et al., "Common Diffusion Noise Schedules and Sample Steps are Flawed").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimestepSpacing {
    /// Evenly from 0 to T-1, rounded.
    Linspace,
    /// Multiples of T/N from 0, plus `steps_offset`.
    Leading,
    /// Multiples of T/N counted down from T, minus one: always starts at T-1.
    Trailing,
}

/// The beta schedule (`beta_schedule`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BetaSchedule {
    /// Linear from beta_start to beta_end.
    Linear,
    /// Linear in sqrt(beta): Stable Diffusion's.
    ScaledLinear,
    /// Glide's cosine schedule (`squaredcos_cap_v2`).
    #[serde(rename = "squaredcos_cap_v2")]
    SquaredcosCapV2,
}
