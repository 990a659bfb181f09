//! The base predictors behind one interface, so the commands (predict, guide, run) and the
//! benchmarks treat Marigold IID Appearance and RGB<->X alike.

use std::path::Path;

use geoid_core::consensus::Consensus;
use tch::Device;

use crate::device::Precision;
use crate::error::{Error, Result};
use crate::guidance::GuidanceConfig;
use crate::guide::{guide_marigold, guide_rgbx, GuidedView};
use crate::pipelines::marigold::{self, Marigold, MarigoldOptions, MARIGOLD_IID_APPEARANCE};
use crate::pipelines::rgbx::{self, Aov, RgbX, RgbXOptions, RGB_TO_X};
use crate::predict::{predict_marigold, predict_rgbx, InputImage, NoiseSource, PredictOutput};

/// Which predictor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PredictorKind {
    /// Marigold IID Appearance v1.1: albedo, roughness, metallicity from one joint pass.
    Marigold,
    /// RGB<->X: one text-conditioned pass per AOV.
    RgbX,
}

impl PredictorKind {
    /// The name in options, summaries and logs.
    pub fn name(self) -> &'static str {
        match self {
            PredictorKind::Marigold => "marigold-iid-appearance",
            PredictorKind::RgbX => "rgbx",
        }
    }

    /// The Hub id of the paper's checkpoint.
    pub fn hub_id(self) -> &'static str {
        match self {
            PredictorKind::Marigold => MARIGOLD_IID_APPEARANCE,
            PredictorKind::RgbX => RGB_TO_X,
        }
    }

    /// The files a model folder must have.
    pub fn needed_files(self) -> Vec<Vec<String>> {
        match self {
            PredictorKind::Marigold => marigold::needed_files(),
            PredictorKind::RgbX => rgbx::needed_files(),
        }
    }

    /// DDIM steps of the paper's runs (appendix A): 10 for Marigold, 50 for RGB<->X.
    pub fn paper_steps(self) -> usize {
        match self {
            PredictorKind::Marigold => 10,
            PredictorKind::RgbX => rgbx::PAPER_STEPS,
        }
    }

    /// Guidance learning rate of the paper's runs: 50 for Marigold, 10 for RGB<->X.
    pub fn paper_lr(self) -> f64 {
        match self {
            PredictorKind::Marigold => 50.0,
            PredictorKind::RgbX => 10.0,
        }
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
        })
    }

    /// Which predictor this is.
    pub fn kind(&self) -> PredictorKind {
        match self {
            Predictor::Marigold(_) => PredictorKind::Marigold,
            Predictor::RgbX(_) => PredictorKind::RgbX,
        }
    }

    /// The steps `opts` asks for, or the model's default (Marigold's config; RGB<->X: 50).
    pub fn steps(&self, opts: &PredictorOptions) -> usize {
        opts.steps.unwrap_or(match self {
            Predictor::Marigold(m) => m.default_steps,
            Predictor::RgbX(_) => rgbx::PAPER_STEPS,
        })
    }

    /// The resolution `opts` asks for, or the model's default (Marigold's config, 768;
    /// RGB<->X: the paper's 512).
    pub fn resolution(&self, opts: &PredictorOptions) -> i64 {
        opts.resolution.unwrap_or(match self {
            Predictor::Marigold(m) => m.default_resolution,
            Predictor::RgbX(_) => PAPER_RESOLUTION,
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
            Predictor::Marigold(m) => Ok(PredictOutput {
                predictions: predict_marigold(
                    m,
                    images,
                    &self.marigold_options(opts),
                    noise,
                    progress,
                )?,
                extra: Vec::new(),
            }),
            Predictor::RgbX(m) => {
                predict_rgbx(m, images, &self.rgbx_options(opts)?, noise, progress)
            }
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
                Ok((
                    PredictOutput {
                        predictions,
                        extra: Vec::new(),
                    },
                    views,
                ))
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
        }
    }
}
