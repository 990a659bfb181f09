//! The options that choose and run the predictor (`geoid predict`, `guide` and `run`).

use std::path::PathBuf;

use geoid_method::config::ModelSettings;

use super::Model;

/// Options that choose and run the predictor.
#[derive(clap::Args, Clone)]
pub struct ModelArgs {
    /// The predictor.
    #[arg(long, value_enum, default_value = "marigold-iid-appearance")]
    pub model: Model,
    /// A local folder in the diffusers layout, or a Hugging Face id resolved through the
    /// Hugging Face cache (HF_HOME, HF_HUB_CACHE; downloaded unless HF_HUB_OFFLINE is set).
    /// Default: the model's own id (prs-eth/marigold-iid-appearance-v1-1, zheng95z/rgb-to-x),
    /// or for --model pixel the embedded model (a folder from `geoid train` replaces it).
    #[arg(long, value_name = "DIR|HUB_ID")]
    pub weights: Option<String>,
    /// Prefer `*.<VARIANT>.safetensors` weights (e.g. fp16) where the folder has them.
    #[arg(long)]
    pub variant: Option<String>,
    /// DDIM steps (default: predict takes the model's, 4 for Marigold IID and 50 for RGB<->X;
    /// guide and run the paper's, 10 and 50).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Longer side of the processing grid in pixels (default: predict takes the model's, 768
    /// for Marigold and 512 for RGB<->X; guide and run the paper's 512); 0 processes at the
    /// input size. Outputs are resized back to the input size.
    #[arg(long)]
    pub resolution: Option<i64>,
    /// RGB<->X only: the modalities to predict, one pass each, from albedo, roughness,
    /// metallic (the three the consensus uses; the default), normal, irradiance.
    #[arg(long, value_name = "LIST")]
    pub modalities: Option<String>,
    /// Seed of the per-view initial noise (each view draws from (seed, its name)).
    #[arg(long, default_value_t = ModelSettings::default().seed)]
    pub seed: u64,
    /// Initial noise from a safetensors file instead: one tensor per view named by its image
    /// stem on the processing grid's latent size - Marigold [8, h/8, w/8] (or [E, 8, h/8, w/8]
    /// with --ensemble E), RGB<->X [5, 4, h/8, w/8] (one per modality in the order albedo,
    /// normal, roughness, metallic, irradiance), the pixel model [5, h + 8, w + 8] (its grid
    /// has a 4-pixel margin; then padded to a multiple of 4) - or a single tensor `noise`
    /// [S, ...] in sorted image order.
    #[arg(long, value_name = "FILE")]
    pub noise: Option<PathBuf>,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value_t = ModelSettings::default().device)]
    pub device: String,
    /// f32, or f16 / bf16 on a GPU.
    #[arg(long, default_value_t = ModelSettings::default().precision)]
    pub precision: String,
    /// PNG depth of the viewable copies (8 or 16; 0 writes EXR only).
    #[arg(long, default_value_t = ModelSettings::default().png_bits)]
    pub png_bits: u8,
    /// Samples per view, each from its own noise, combined by the per-pixel median (Marigold
    /// and the pixel model; guide and run guide every sample). Costs E times the sampling.
    #[arg(long, value_name = "E", default_value_t = 1, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=64))]
    pub ensemble: usize,
    /// Factor on the initial noise of both passes: the sampler's temperature. Below 1 each
    /// sample lies nearer the model's mean prediction, the more accurate map when a model's
    /// samples scatter widely (default: the model's own - 1 for Marigold and RGB<->X, 0.9 for
    /// the embedded pixel model, chosen on the validation scenes).
    #[arg(long, value_name = "S")]
    pub noise_scale: Option<f64>,
}

impl From<&ModelArgs> for ModelSettings {
    fn from(a: &ModelArgs) -> Self {
        ModelSettings {
            model: a.model.kind(),
            weights: a.weights.clone(),
            variant: a.variant.clone(),
            steps: a.steps,
            resolution: a.resolution,
            modalities: a.modalities.clone(),
            seed: a.seed,
            noise: a.noise.clone(),
            device: a.device.clone(),
            precision: a.precision.clone(),
            png_bits: a.png_bits,
            ensemble: a.ensemble,
            noise_scale: a.noise_scale,
        }
    }
}
