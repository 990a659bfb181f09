//! The settings of a run as plain data. The CLI parses them from flags, the demo fills them in,
//! and a Python or Ray front end can send them as JSON; every front end takes its defaults from
//! the `Default` impls here, so they cannot drift apart.

use std::path::PathBuf;

use geoid_core::consensus::ConsensusConfig;
use geoid_core::predictors::PredictorKind;
use serde::{Deserialize, Serialize};

use crate::shard::ViewSubset;
use crate::stage::Stage;

/// VGGT-1B's Hugging Face id: the geometry's default weights. The same string as
/// `geoid_models::pipelines::vggt::VGGT_1B`, kept here so that the settings build without
/// libtorch (a test of geoid-method-models checks they agree).
pub const VGGT_1B: &str = "facebook/VGGT-1B";

/// VGGT's default grid width, as `geoid_models::pipelines::vggt::WIDTH` (checked the same way).
pub const VGGT_WIDTH: i64 = 518;

/// Everything `geoid run` does, and how.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunConfig {
    /// Folder of photos of one scene, each view named by its file stem.
    pub images: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Geometry of the views instead of running VGGT: geometry.safetensors, a VGGT
    /// predictions.npz or a COLMAP model folder.
    #[serde(default)]
    pub geometry: Option<PathBuf>,
    /// VGGT's weights and settings (without `geometry`).
    #[serde(default)]
    pub vggt: VggtSettings,
    /// Use this many of the images, drawn with `view_seed` (`None`: all).
    #[serde(default)]
    pub views: Option<usize>,
    /// Seed of the view draw.
    #[serde(default)]
    pub view_seed: u64,
    /// The predictor.
    #[serde(default)]
    pub model: ModelSettings,
    /// The guided pass.
    #[serde(default)]
    pub guide: GuideSettings,
    /// Phase 2.
    #[serde(default)]
    pub consensus: ConsensusConfig,
    /// True maps, shown in the report beside the predictions.
    #[serde(default)]
    pub gt: Option<PathBuf>,
    /// Run only this stage (the stages it reads must be done).
    #[serde(default)]
    pub only: Option<Stage>,
    /// With `only` a per-view pass: compute only these views.
    #[serde(default)]
    pub subset: ViewSubset,
}

impl RunConfig {
    /// A whole run of `images` into `out` with every default.
    pub fn new(images: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        Self {
            images: images.into(),
            out: out.into(),
            geometry: None,
            vggt: VggtSettings::default(),
            views: None,
            view_seed: 0,
            model: ModelSettings::default(),
            guide: GuideSettings::default(),
            consensus: ConsensusConfig::default(),
            gt: None,
            only: None,
            subset: ViewSubset::default(),
        }
    }
}

/// How images meet the VGGT grid.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GridMode {
    /// Longer side to the width, padded to a square with white: the whole image is kept.
    #[default]
    Pad,
    /// Width to the width, centre-cropped in height (the reference demo's).
    Crop,
}

/// Phase 1 by VGGT.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct VggtSettings {
    /// A model.safetensors file, a folder holding one, or a Hugging Face id.
    pub weights: String,
    /// A VGGT config JSON; `None`: the one beside the weights, else VGGT-1B's.
    pub config: Option<PathBuf>,
    /// Grid mode.
    pub mode: GridMode,
    /// Grid width in pixels (a multiple of 14).
    pub width: i64,
    /// f32, bf16, f16, or auto (as the reference picks it for the device).
    pub precision: String,
}

impl Default for VggtSettings {
    fn default() -> Self {
        Self {
            weights: VGGT_1B.into(),
            config: None,
            mode: GridMode::Pad,
            width: VGGT_WIDTH,
            precision: "auto".into(),
        }
    }
}

/// The predictor and how it runs (shared by the unguided and the guided pass).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ModelSettings {
    /// The predictor.
    pub model: PredictorKind,
    /// A local folder in the diffusers layout or a Hugging Face id; `None`: the model's own.
    pub weights: Option<String>,
    /// Prefer `*.<variant>.safetensors` weights.
    pub variant: Option<String>,
    /// DDIM steps; `None`: the paper's.
    pub steps: Option<usize>,
    /// Longer side of the processing grid; `None`: the paper's; 0: the input size.
    pub resolution: Option<i64>,
    /// RGB<->X only: the modalities to predict (comma-separated).
    pub modalities: Option<String>,
    /// Seed of the per-view initial noise.
    pub seed: u64,
    /// Initial noise from a safetensors file instead.
    pub noise: Option<PathBuf>,
    /// cpu, cuda, cuda:N or auto.
    pub device: String,
    /// f32, or f16 / bf16 on a GPU.
    pub precision: String,
    /// PNG depth of the viewable copies (8 or 16; 0 writes EXR only).
    pub png_bits: u8,
    /// Samples per view, combined by the per-pixel median (Marigold and the pixel model), in
    /// the unguided and the guided pass alike.
    pub ensemble: usize,
    /// Factor on the initial noise of both passes; `None`: the model's own (1, or what the
    /// pixel model's folder names).
    pub noise_scale: Option<f64>,
}

impl Default for ModelSettings {
    fn default() -> Self {
        Self {
            model: PredictorKind::Marigold,
            weights: None,
            variant: None,
            steps: None,
            resolution: None,
            modalities: None,
            seed: 0,
            noise: None,
            device: "auto".into(),
            precision: "f32".into(),
            png_bits: 16,
            ensemble: 1,
            noise_scale: None,
        }
    }
}

/// The latent update of the guided pass.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Optimizer {
    /// Adam, moments kept over the view's trajectory: the paper's.
    #[default]
    Adam,
    /// Plain gradient descent (eq. 4 as written).
    Sgd,
}

/// Phase 3's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GuideSettings {
    /// The latent update.
    pub optimizer: Optimizer,
    /// Learning rate; `None`: the paper's for the predictor.
    pub lr: Option<f64>,
    /// Share of the steps left unguided at the start; `None`: the predictor's default.
    pub guide_from: Option<f64>,
    /// Backpropagate through the UNet, or treat its output as a constant.
    pub grad_through_unet: bool,
    /// Align each view's albedo to the consensus by one gain per channel around the guided
    /// pass ([`geoid_core::guidance::gain`]; beyond the paper, off by default).
    pub align_gain: bool,
}

impl Default for GuideSettings {
    fn default() -> Self {
        Self {
            optimizer: Optimizer::Adam,
            lr: None,
            guide_from: None,
            grad_through_unet: true,
            align_gain: false,
        }
    }
}
