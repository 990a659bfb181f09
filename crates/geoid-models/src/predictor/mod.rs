//! The base predictors behind one interface ([`IntrinsicModel`]), so the commands (predict,
//! guide, run) and the benchmarks treat Marigold IID Appearance, RGB<->X and the pixel model
//! alike; [`PredictorKind`] lists them.

pub mod kind;
mod marigold;
pub mod model;
mod pixel;
mod rgbx;

use std::path::Path;

use geoid_core::consensus::Consensus;
use tch::Device;

use crate::device::Precision;
use crate::error::Result;
use crate::guidance::GuidanceConfig;
use crate::guide::{guide, GuidedView};
use crate::predict::{predict, InputImage, NoiseSource, PredictOutput};
pub use crate::predictor::kind::{Checkpoint, PredictorKind, PAPER_RESOLUTION};
pub use crate::predictor::marigold::marigold_maps;
pub use crate::predictor::model::{Guided, IntrinsicModel, Pass, PredictorOptions, Prepared};
pub use crate::predictor::pixel::pixel_maps;

/// The model folder of `kind`: see [`PredictorKind::model_root`].
pub fn model_root(
    kind: PredictorKind,
    weights: Option<&str>,
    variant: Option<&str>,
) -> Result<std::path::PathBuf> {
    kind.model_root(weights, variant)
}

/// A loaded predictor and which one it is.
#[derive(Debug)]
pub struct Predictor {
    kind: PredictorKind,
    model: Box<dyn IntrinsicModel>,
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
        Ok(Self {
            kind,
            model: kind.load(root, device, precision, variant)?,
        })
    }

    /// The full-size architecture of `kind` with random weights (see
    /// [`PredictorKind::random`]).
    pub fn random(kind: PredictorKind, device: Device, precision: Precision) -> Result<Self> {
        Ok(Self {
            kind,
            model: kind.random(device, precision)?,
        })
    }

    /// Which predictor this is.
    pub fn kind(&self) -> PredictorKind {
        self.kind
    }

    /// The model behind the common interface.
    pub fn model(&self) -> &dyn IntrinsicModel {
        &*self.model
    }

    /// The steps `opts` asks for, or the model's default.
    pub fn steps(&self, opts: &PredictorOptions) -> usize {
        opts.steps.unwrap_or(self.model.default_steps())
    }

    /// The resolution `opts` asks for, or the model's default.
    pub fn resolution(&self, opts: &PredictorOptions) -> i64 {
        opts.resolution.unwrap_or(self.model.default_resolution())
    }

    /// The factor on the initial noise `opts` asks for, or the model's default.
    pub fn noise_scale(&self, opts: &PredictorOptions) -> f64 {
        opts.noise_scale.unwrap_or(self.model.default_noise_scale())
    }

    /// The unguided predictions of every image, calling `progress` after each view.
    pub fn predict(
        &self,
        images: &[InputImage],
        opts: &PredictorOptions,
        noise: &mut NoiseSource,
        progress: impl FnMut(&str),
    ) -> Result<PredictOutput> {
        predict(self.model(), images, opts, noise, progress)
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
        guide(self.model(), images, consensus, opts, cfg, noise, progress)
    }
}
