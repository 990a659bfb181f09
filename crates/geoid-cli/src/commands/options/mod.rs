//! Argument groups shared by several commands, each a thin clap face of a settings type of
//! `geoid-method` (its defaults are the library's), so that no command takes its arguments from
//! another. The engine-free commands and the model commands share them (`geoid bench
//! consistency --model` runs a predictor through `geoid-torch`, but its options are parsed and
//! shown by both binaries).

pub mod consensus;
pub mod model;
pub mod scene;
pub mod subset;
pub mod vggt;

use geoid_method::config::{self, GuideSettings, ModelName};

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
    #[arg(long, default_value_t = GuideSettings::default().guide_from)]
    pub guide_from: f64,
    /// Backpropagate through the UNet (true) or treat its output as a constant (false).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub grad_through_unet: bool,
}

impl From<Model> for ModelName {
    fn from(m: Model) -> Self {
        match m {
            Model::MarigoldIidAppearance => ModelName::MarigoldIidAppearance,
            Model::Rgbx => ModelName::Rgbx,
            Model::Pixel => ModelName::Pixel,
        }
    }
}

impl From<&GuideArgs> for GuideSettings {
    fn from(a: &GuideArgs) -> Self {
        GuideSettings {
            optimizer: match a.optimizer {
                Optimizer::Adam => config::Optimizer::Adam,
                Optimizer::Sgd => config::Optimizer::Sgd,
            },
            lr: a.lr,
            guide_from: a.guide_from,
            grad_through_unet: a.grad_through_unet,
        }
    }
}
