//! The knobs of the rendered scenes' stand-ins: the simulated predictor and the perturbed
//! geometry (shared by `geoid scene`, `geoid demo` and `geoid bench consistency`).

use geoid_core::geometry::perturb::Perturbation;
use geoid_core::scene::simulated::SimulatedConfig;

/// Knobs of the simulated predictor (a simulation, not a model; see README).
#[derive(clap::Args, Clone)]
pub struct SimulatedArgs {
    /// Seed of the simulated predictor.
    #[arg(long, default_value_t = 0)]
    pub sim_seed: u64,
    /// Std of the log per-view albedo gain.
    #[arg(long, default_value_t = SimulatedConfig::default().gain_spread)]
    pub sim_gain: f64,
    /// Std of the log per-view, per-channel colour cast.
    #[arg(long, default_value_t = SimulatedConfig::default().cast_spread)]
    pub sim_cast: f64,
    /// Exponent of the rendered shading leaking into albedo.
    #[arg(long, default_value_t = SimulatedConfig::default().shading_leak)]
    pub sim_shading_leak: f64,
    /// Share by which a full highlight lowers roughness.
    #[arg(long, default_value_t = SimulatedConfig::default().highlight_leak)]
    pub sim_highlight_leak: f64,
    /// Std of the per-view roughness offset.
    #[arg(long, default_value_t = SimulatedConfig::default().roughness_offset)]
    pub sim_roughness_offset: f64,
    /// Probability that a metallic block is flipped.
    #[arg(long, default_value_t = SimulatedConfig::default().metal_flip)]
    pub sim_metal_flip: f64,
    /// Metallic flip block side, pixels.
    #[arg(long, default_value_t = SimulatedConfig::default().flip_block)]
    pub sim_flip_block: usize,
    /// Std of the per-pixel noise.
    #[arg(long, default_value_t = SimulatedConfig::default().noise)]
    pub sim_noise: f64,
}

impl SimulatedArgs {
    /// The core configuration.
    pub fn config(&self) -> SimulatedConfig {
        SimulatedConfig {
            seed: self.sim_seed,
            gain_spread: self.sim_gain,
            cast_spread: self.sim_cast,
            shading_leak: self.sim_shading_leak,
            highlight_leak: self.sim_highlight_leak,
            roughness_offset: self.sim_roughness_offset,
            metal_flip: self.sim_metal_flip,
            flip_block: self.sim_flip_block,
            noise: self.sim_noise,
        }
    }
}

/// Knobs of the geometry perturbation.
#[derive(clap::Args, Clone)]
pub struct PerturbArgs {
    /// Seed of the perturbation.
    #[arg(long, default_value_t = 0)]
    pub perturb_seed: u64,
    /// Std of the per-pixel relative depth error.
    #[arg(long, default_value_t = Perturbation::default().depth_noise)]
    pub depth_noise: f64,
    /// Std of the per-view relative depth scale error.
    #[arg(long, default_value_t = Perturbation::default().depth_scale)]
    pub depth_scale: f64,
    /// Std of the camera rotation error, degrees.
    #[arg(long, default_value_t = Perturbation::default().rotation_deg)]
    pub rotation_deg: f64,
    /// Std of the camera translation error per axis, share of the view's median depth.
    #[arg(long, default_value_t = Perturbation::default().translation)]
    pub translation: f64,
    /// Share of flying-pixel outliers.
    #[arg(long, default_value_t = Perturbation::default().outliers)]
    pub outliers: f64,
    /// Std of the log-confidence noise.
    #[arg(long, default_value_t = Perturbation::default().confidence_noise)]
    pub confidence_noise: f64,
}

impl PerturbArgs {
    /// The core configuration.
    pub fn config(&self) -> Perturbation {
        Perturbation {
            seed: self.perturb_seed,
            depth_noise: self.depth_noise,
            depth_scale: self.depth_scale,
            rotation_deg: self.rotation_deg,
            translation: self.translation,
            outliers: self.outliers,
            confidence_noise: self.confidence_noise,
        }
    }
}
