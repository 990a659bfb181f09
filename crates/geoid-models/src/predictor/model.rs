//! The one interface every base predictor implements. Predict, guide and the benchmarks are
//! written once against it; a predictor says how it processes a photo (its grid and
//! conditioning), what it denoises, how its output becomes linear maps, and which sampling
//! passes a view takes.

use std::fmt::Debug;

use geoid_core::map::Map;
use geoid_core::predictions::Modality;
use tch::{Kind, Tensor};

use crate::error::Result;
use crate::guidance::GuidedModel;
use crate::io::PhotoEncoding;
use crate::pipelines::rgbx::Aov;
use crate::processing::ProcessingGrid;
use crate::schedulers::DdimScheduler;

/// How to run a predictor; `None` takes the model's own default.
#[derive(Debug, Clone)]
pub struct PredictorOptions {
    /// DDIM steps.
    pub steps: Option<usize>,
    /// Longer side of the processing grid; 0 processes at the input size.
    pub resolution: Option<i64>,
    /// Samples per image (Marigold and the pixel model), combined by the per-pixel median.
    pub ensemble: usize,
    /// Factor on the initial noise of both passes (the sampler's temperature): below 1 a
    /// sample lies nearer the model's mean prediction.
    pub noise_scale: Option<f64>,
    /// Views (x ensemble members) through the UNet at once.
    pub batch_size: usize,
    /// RGB<->X's AOVs (Marigold always predicts albedo, roughness and metallicity).
    pub aovs: Vec<Aov>,
}

/// One sampling pass of a view.
#[derive(Debug, Clone)]
pub struct Pass {
    /// What the pass predicts, for logs: `joint` for a pass over all modalities, else the
    /// AOV's name.
    pub label: &'static str,
    /// The maps it outputs, in the order [`IntrinsicModel::maps`] and
    /// [`IntrinsicModel::linear_maps`] return them. The AOVs are RGB<->X's names for the
    /// maps; Marigold and the pixel model output the first three.
    pub outputs: Vec<Aov>,
    /// Which of the view's noise draws it starts from: `None` all of them (one per ensemble
    /// member), `Some(i)` draw `i` only (RGB<->X draws one per AOV, so a subset of AOVs
    /// sees the same noise as the full set).
    pub noise: Option<usize>,
}

impl Pass {
    /// The one pass of a predictor that outputs the three modalities together (Marigold, the
    /// pixel model), from all of a view's noise draws.
    pub fn joint() -> Self {
        Self {
            label: "joint",
            outputs: vec![Aov::Albedo, Aov::Roughness, Aov::Metallic],
            noise: None,
        }
    }

    /// A pass of one AOV from its own noise draw (RGB<->X's).
    pub fn of(aov: Aov) -> Self {
        Self {
            label: aov.name(),
            outputs: vec![aov],
            noise: Some(aov.index()),
        }
    }

    /// The consensus modalities that guide the pass, one target set per output; `None` when
    /// an output has no consensus (RGB<->X's normal and irradiance run unguided).
    pub fn guided_by(&self) -> Option<Vec<Modality>> {
        self.outputs.iter().map(|a| a.modality()).collect()
    }

    /// The initial noise of this pass for a batch of views, from each view's draws
    /// [draws, C, h, w]: [views x members, C, h, w].
    pub fn start(&self, drawn: &[Tensor]) -> Tensor {
        match self.noise {
            None => Tensor::cat(drawn, 0),
            Some(i) => Tensor::stack(
                &drawn.iter().map(|d| d.get(i as i64)).collect::<Vec<_>>(),
                0,
            ),
        }
    }
}

/// A batch of photos on a predictor's processing grid.
#[derive(Debug)]
pub struct Prepared {
    /// What the denoiser is conditioned on, [N, c, h, w] on the model's device: the image
    /// latents of a latent-diffusion model, the network input of a pixel-space one.
    pub condition: Tensor,
    /// The grid the photos were brought to.
    pub grid: ProcessingGrid,
}

impl Prepared {
    /// Photos in the batch.
    pub fn views(&self) -> i64 {
        self.condition.size()[0]
    }
}

/// A base intrinsic predictor (Marigold IID Appearance, RGB<->X, the pixel model).
pub trait IntrinsicModel: Debug {
    /// The encoding it takes its photos in: as displayed (sRGB) unless it says otherwise.
    fn encoding(&self) -> PhotoEncoding {
        PhotoEncoding::Display
    }
    /// The precision its networks run in.
    fn precision(&self) -> Kind;
    /// DDIM steps when none are asked for.
    fn default_steps(&self) -> usize;
    /// Processing resolution when none is asked for.
    fn default_resolution(&self) -> i64;
    /// Factor on the initial noise when none is asked for: 1, the distribution the model was
    /// trained to denoise, unless its folder names the scale its sampler was tuned at.
    fn default_noise_scale(&self) -> f64 {
        1.0
    }
    /// A fresh scheduler set to `steps` steps.
    fn scheduler(&self, steps: usize) -> Result<DdimScheduler>;
    /// The passes every view runs under `opts`; an error names an option this model does not
    /// take.
    fn passes(&self, opts: &PredictorOptions) -> Result<Vec<Pass>>;
    /// Noise draws per view for `members` ensemble members.
    fn noise_draws(&self, members: usize) -> usize {
        members
    }
    /// Channels of the prediction the sampler denoises.
    fn prediction_channels(&self) -> i64;
    /// Photos [N, 3, H, W] in [0, 1] (in [`Self::encoding`]) on the processing grid at
    /// `resolution`, encoded `batch` at a time.
    fn prepare(&self, photos: &Tensor, resolution: i64, batch: usize) -> Result<Prepared>;
    /// The unguided sampler of `pass` from `start` [N x members, C, h, w], `batch` at a time;
    /// the final predictions, same shape.
    fn sample(
        &self,
        prepared: &Prepared,
        start: &Tensor,
        pass: &Pass,
        scheduler: &DdimScheduler,
        batch: usize,
    ) -> Result<Tensor>;
    /// The model output of `pass` for the prediction `x` beside `condition` at timestep `t`;
    /// differentiable in `x` when the caller records gradients.
    fn output(&self, condition: &Tensor, x: &Tensor, t: i64, pass: &Pass) -> Tensor;
    /// The linear maps of the clean prediction `x0`, one [B, c, H, W] per output of `pass`,
    /// on the padded processing grid; differentiable in `x0`.
    fn linear_maps(&self, x0: &Tensor, pass: &Pass) -> Vec<Tensor>;
    /// The final predictions of `pass` (N views x `members`) as maps on the photos' (h, w)
    /// grid: per view, one linear map per output (ensemble members combined).
    fn maps(
        &self,
        x: &Tensor,
        pass: &Pass,
        prepared: &Prepared,
        members: usize,
        size: (i64, i64),
        batch: usize,
    ) -> Result<Vec<Vec<Map>>>;
}

/// A predictor's pass over a batch of prepared photos, as the guided sampler takes it.
pub struct Guided<'a> {
    model: &'a dyn IntrinsicModel,
    condition: &'a Tensor,
    pass: &'a Pass,
}

impl<'a> Guided<'a> {
    /// `pass` of `model` beside `condition` (a [`Prepared::condition`]).
    pub fn new(model: &'a dyn IntrinsicModel, condition: &'a Tensor, pass: &'a Pass) -> Self {
        Self {
            model,
            condition,
            pass,
        }
    }
}

impl GuidedModel for Guided<'_> {
    fn output(&self, x: &Tensor, t: i64) -> Tensor {
        self.model.output(self.condition, x, t, self.pass)
    }

    fn maps(&self, x0: &Tensor) -> Vec<Tensor> {
        self.model.linear_maps(x0, self.pass)
    }
}
