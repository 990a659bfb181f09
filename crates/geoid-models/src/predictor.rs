//! The base predictors behind one interface, so the commands (predict, guide, run) and the
//! benchmarks treat Marigold IID Appearance and RGB<->X alike.

use std::path::Path;

use geoid_core::consensus::Consensus;
use tch::Device;

use crate::device::Precision;
use crate::error::{Error, Result};
use crate::guidance::GuidanceConfig;
use crate::guide::{guide_marigold, guide_pixel, guide_rgbx, GuidedView};
use crate::hub::ModelFiles;
use crate::pipelines::marigold::{self, Marigold, MarigoldOptions, MARIGOLD_IID_APPEARANCE};
use crate::pipelines::pixel::{self, PixelIid};
use crate::pipelines::rgbx::{self, Aov, RgbX, RgbXOptions, RGB_TO_X};
use crate::predict::{
    predict_marigold, predict_pixel, predict_rgbx, InputImage, NoiseSource, PixelOptions,
    PredictOutput,
};

/// Which predictor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PredictorKind {
    /// Marigold IID Appearance v1.1: albedo, roughness, metallicity from one joint pass.
    Marigold,
    /// RGB<->X: one text-conditioned pass per AOV.
    RgbX,
    /// geoid's small pixel-space model, trained on procedural renders (embedded in the binary).
    Pixel,
}

impl PredictorKind {
    /// The name in options, summaries and logs.
    pub fn name(self) -> &'static str {
        match self {
            PredictorKind::Marigold => "marigold-iid-appearance",
            PredictorKind::RgbX => "rgbx",
            PredictorKind::Pixel => "pixel",
        }
    }

    /// The Hub id of the paper's checkpoint (`None`: the model is embedded).
    pub fn hub_id(self) -> Option<&'static str> {
        match self {
            PredictorKind::Marigold => Some(MARIGOLD_IID_APPEARANCE),
            PredictorKind::RgbX => Some(RGB_TO_X),
            PredictorKind::Pixel => None,
        }
    }

    /// The files a model folder must have, with the weights `variant` asked for.
    pub fn needed_files(self, variant: Option<&str>) -> ModelFiles {
        match self {
            PredictorKind::Marigold => marigold::needed_files(variant),
            PredictorKind::RgbX => rgbx::needed_files(variant),
            PredictorKind::Pixel => pixel::needed_files(),
        }
    }

    /// DDIM steps of the paper's runs (appendix A): 10 for Marigold, 50 for RGB<->X; the
    /// pixel model's own default.
    pub fn paper_steps(self) -> usize {
        match self {
            PredictorKind::Marigold => 10,
            PredictorKind::RgbX => rgbx::PAPER_STEPS,
            PredictorKind::Pixel => pixel::DEFAULT_STEPS,
        }
    }

    /// Guidance learning rate of the paper's runs: 50 for Marigold, 10 for RGB<->X; the pixel
    /// model's measured choice (its latent is the maps themselves, in [-1, 1]).
    pub fn paper_lr(self) -> f64 {
        match self {
            PredictorKind::Marigold => 50.0,
            PredictorKind::RgbX => 10.0,
            PredictorKind::Pixel => pixel::DEFAULT_LR,
        }
    }

    /// Processing resolution of the paper's runs (512); the pixel model's training scale.
    pub fn paper_resolution(self) -> i64 {
        match self {
            PredictorKind::Marigold | PredictorKind::RgbX => PAPER_RESOLUTION,
            PredictorKind::Pixel => pixel::DEFAULT_RESOLUTION,
        }
    }
}

/// The model folder of `kind`: `weights` (a folder or a Hub id through the Hugging Face
/// cache), else the model's Hub id, else the embedded pixel model unpacked.
pub fn model_root(
    kind: PredictorKind,
    weights: Option<&str>,
    variant: Option<&str>,
) -> Result<std::path::PathBuf> {
    match weights.or(kind.hub_id()) {
        Some(spec) => crate::hub::resolve(spec, &kind.needed_files(variant)),
        None => pixel::embedded_root(),
    }
}

/// The processing resolution of the paper's runs, for both predictors.
pub const PAPER_RESOLUTION: i64 = 512;

/// How to run a predictor; `None` takes the model's own default.
#[derive(Debug, Clone)]
pub struct PredictorOptions {
    /// DDIM steps.
    pub steps: Option<usize>,
    /// Longer side of the processing grid; 0 processes at the input size.
    pub resolution: Option<i64>,
    /// Predictions per image (Marigold only), combined by the per-pixel median.
    pub ensemble: usize,
    /// Views (x ensemble members) through the UNet at once.
    pub batch_size: usize,
    /// RGB<->X's AOVs (Marigold always predicts albedo, roughness and metallicity).
    pub aovs: Vec<Aov>,
}

/// A loaded predictor.
#[derive(Debug)]
pub enum Predictor {
    /// Marigold IID Appearance.
    Marigold(Marigold),
    /// RGB<->X.
    RgbX(RgbX),
    /// The pixel model.
    Pixel(PixelIid),
}

impl Predictor {
    /// Loads the model folder `root` of `kind`.
    pub fn load(
        kind: PredictorKind,
        root: &Path,
        device: Device,
        precision: Precision,
        variant: Option<&str>,
    ) -> Result<Self> {
        Ok(match kind {
            PredictorKind::Marigold => {
                Predictor::Marigold(Marigold::load(root, device, precision, variant)?)
            }
            PredictorKind::RgbX => Predictor::RgbX(RgbX::load(root, device, precision, variant)?),
            PredictorKind::Pixel => Predictor::Pixel(PixelIid::load(root, device, precision)?),
        })
    }

    /// Which predictor this is.
    pub fn kind(&self) -> PredictorKind {
        match self {
            Predictor::Marigold(_) => PredictorKind::Marigold,
            Predictor::RgbX(_) => PredictorKind::RgbX,
            Predictor::Pixel(_) => PredictorKind::Pixel,
        }
    }

    /// The steps `opts` asks for, or the model's default (Marigold's config; RGB<->X: 50).
    pub fn steps(&self, opts: &PredictorOptions) -> usize {
        opts.steps.unwrap_or(match self {
            Predictor::Marigold(m) => m.default_steps,
            Predictor::RgbX(_) => rgbx::PAPER_STEPS,
            Predictor::Pixel(m) => m.default_steps,
        })
    }

    /// The resolution `opts` asks for, or the model's default (Marigold's config, 768;
    /// RGB<->X: the paper's 512).
    pub fn resolution(&self, opts: &PredictorOptions) -> i64 {
        opts.resolution.unwrap_or(match self {
            Predictor::Marigold(m) => m.default_resolution,
            Predictor::RgbX(_) => PAPER_RESOLUTION,
            Predictor::Pixel(m) => m.default_resolution,
        })
    }

    fn pixel_options(&self, opts: &PredictorOptions) -> Result<PixelOptions> {
        if opts.ensemble > 1 {
            return Err(Error::Input(
                "--ensemble is Marigold's; the pixel model runs one sample per view".into(),
            ));
        }
        Ok(PixelOptions {
            steps: self.steps(opts),
            resolution: self.resolution(opts),
            batch_size: opts.batch_size.max(1),
        })
    }

    fn marigold_options(&self, opts: &PredictorOptions) -> MarigoldOptions {
        MarigoldOptions {
            steps: Some(self.steps(opts)),
            processing_resolution: Some(self.resolution(opts)),
            ensemble: opts.ensemble.max(1),
            batch_size: opts.batch_size.max(1),
        }
    }

    fn rgbx_options(&self, opts: &PredictorOptions) -> Result<RgbXOptions> {
        if opts.ensemble > 1 {
            return Err(Error::Input(
                "--ensemble is Marigold's; RGB<->X runs one sample per AOV".into(),
            ));
        }
        Ok(RgbXOptions {
            aovs: if opts.aovs.is_empty() {
                vec![Aov::Albedo, Aov::Roughness, Aov::Metallic]
            } else {
                opts.aovs.clone()
            },
            steps: self.steps(opts),
            resolution: self.resolution(opts),
            batch_size: opts.batch_size.max(1),
        })
    }

    /// The unguided predictions of every image, calling `progress` after each view.
    pub fn predict(
        &self,
        images: &[InputImage],
        opts: &PredictorOptions,
        noise: &mut NoiseSource,
        progress: impl FnMut(&str),
    ) -> Result<PredictOutput> {
        match self {
            Predictor::Marigold(m) => Ok(PredictOutput::maps_only(predict_marigold(
                m,
                images,
                &self.marigold_options(opts),
                noise,
                progress,
            )?)),
            Predictor::RgbX(m) => {
                predict_rgbx(m, images, &self.rgbx_options(opts)?, noise, progress)
            }
            Predictor::Pixel(m) => Ok(PredictOutput::maps_only(predict_pixel(
                m,
                images,
                &self.pixel_options(opts)?,
                noise,
                progress,
            )?)),
        }
    }

    /// The guided predictions of every view of `consensus` (phase 3).
    pub fn guide(
        &self,
        images: &[InputImage],
        consensus: &Consensus,
        opts: &PredictorOptions,
        cfg: &GuidanceConfig,
        noise: &mut NoiseSource,
        progress: impl FnMut(&GuidedView),
    ) -> Result<(PredictOutput, Vec<GuidedView>)> {
        match self {
            Predictor::Marigold(m) => {
                let (predictions, views) = guide_marigold(
                    m,
                    images,
                    consensus,
                    &self.marigold_options(opts),
                    cfg,
                    noise,
                    progress,
                )?;
                Ok((PredictOutput::maps_only(predictions), views))
            }
            Predictor::RgbX(m) => guide_rgbx(
                m,
                images,
                consensus,
                &self.rgbx_options(opts)?,
                cfg,
                noise,
                progress,
            ),
            Predictor::Pixel(m) => {
                let (predictions, views) = guide_pixel(
                    m,
                    images,
                    consensus,
                    &self.pixel_options(opts)?,
                    cfg,
                    noise,
                    progress,
                )?;
                Ok((PredictOutput::maps_only(predictions), views))
            }
        }
    }
}
