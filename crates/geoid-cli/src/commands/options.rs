//! Argument groups that engine-free commands share with the model commands (`geoid bench
//! consistency --model` runs a predictor through `geoid-torch`, but its options are parsed and
//! shown by both binaries).

use geoid_core::guidance::GUIDE_FROM;

/// The predictors.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Model {
    /// Marigold IID Appearance v1.1 (prs-eth/marigold-iid-appearance-v1-1): albedo, roughness
    /// and metallicity from one pass.
    #[value(alias = "marigold")]
    MarigoldIidAppearance,
    /// RGB<->X (zheng95z/rgb-to-x): one text-conditioned pass per modality (--modalities).
    Rgbx,
    /// geoid's small pixel-space model (2 M parameters, 96 px), trained on procedural renders
    /// and embedded in the binary: the whole method with no download, in seconds on a CPU.
    Pixel,
}

/// The latent update.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Optimizer {
    /// Adam (betas 0.9, 0.999), moments kept over the view's trajectory: the paper's.
    Adam,
    /// x <- x - lr * grad (eq. 4 as written).
    Sgd,
}

/// Guidance settings (shared with `geoid run`).
#[derive(clap::Args, Clone)]
pub struct GuideArgs {
    /// The latent update.
    #[arg(long, value_enum, default_value = "adam")]
    pub optimizer: Optimizer,
    /// Learning rate (default: the paper's, 50 for Marigold and 10 for RGB<->X).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Share of the steps left unguided at the start (paper: guidance on the last 80 %).
    #[arg(long, default_value_t = GUIDE_FROM)]
    pub guide_from: f64,
    /// Backpropagate through the UNet (true) or treat its output as a constant (false).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub grad_through_unet: bool,
}
