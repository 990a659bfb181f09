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

use geoid_core::predictors::PredictorKind;
use geoid_method::config::{self, GuideSettings};

/// A predictor on the command line: its name or alias from geoid-core's list, with that
/// list's help line, so neither binary repeats the list.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Model(pub PredictorKind);

impl Model {
    /// The predictor chosen.
    pub fn kind(self) -> PredictorKind {
        self.0
    }
}

/// [`PredictorKind::ALL`] as command-line values.
const MODELS: [Model; PredictorKind::ALL.len()] = {
    let mut out = [Model(PredictorKind::ALL[0]); PredictorKind::ALL.len()];
    let mut i = 1;
    while i < out.len() {
        out[i] = Model(PredictorKind::ALL[i]);
        i += 1;
    }
    out
};

impl clap::ValueEnum for Model {
    fn value_variants<'a>() -> &'a [Self] {
        &MODELS
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        let k = self.0;
        Some(
            clap::builder::PossibleValue::new(k.name())
                .aliases(k.aliases().iter().copied())
                .help(k.about()),
        )
    }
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
    /// Learning rate (default: the paper's, 50 for Marigold and 10 for RGB<->X; 0.02 for the
    /// pixel model, chosen on the validation scenes).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Share of the steps left unguided at the start (default: the paper's 0.2, guidance on the
    /// last 80 %; 0.5 for the pixel model, chosen on the validation scenes).
    #[arg(long)]
    pub guide_from: Option<f64>,
    /// Backpropagate through the UNet (true) or treat its output as a constant (false).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub grad_through_unet: bool,
    /// Beyond the paper: align each view's albedo to the consensus by one gain per channel (the
    /// weighted median ratio over its targets) before guiding it, so guidance fixes only local
    /// disagreement, and apply the gain to the guided albedo (needs the unguided pass).
    #[arg(long)]
    pub align_gain: bool,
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
            align_gain: a.align_gain,
        }
    }
}
