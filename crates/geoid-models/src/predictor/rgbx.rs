//! RGB<->X as an [`IntrinsicModel`]: one text-conditioned pass per AOV, each guided by its
//! own modality's targets (normal and irradiance have no consensus and run unguided).

use geoid_core::map::Map;
use tch::{Kind, Tensor};

use super::model::{IntrinsicModel, Pass, PredictorOptions, Prepared};
use crate::error::{Error, Result};
use crate::io::{to_map, PhotoEncoding};
use crate::pipelines::rgbx::{Aov, RgbX, PAPER_STEPS};
use crate::predictor::kind::PAPER_RESOLUTION;
use crate::schedulers::DdimScheduler;

/// The AOV of one of RGB<->X's passes.
fn aov(pass: &Pass) -> Aov {
    pass.outputs[0]
}

impl IntrinsicModel for RgbX {
    fn encoding(&self) -> PhotoEncoding {
        PhotoEncoding::Linear
    }

    fn precision(&self) -> Kind {
        self.kind()
    }

    fn default_steps(&self) -> usize {
        PAPER_STEPS
    }

    fn default_resolution(&self) -> i64 {
        PAPER_RESOLUTION
    }

    fn scheduler(&self, steps: usize) -> Result<DdimScheduler> {
        RgbX::scheduler(self, steps)
    }

    fn passes(&self, opts: &PredictorOptions) -> Result<Vec<Pass>> {
        if opts.ensemble > 1 {
            return Err(Error::Input(
                "--ensemble is Marigold's and the pixel model's; RGB<->X runs one sample per AOV"
                    .into(),
            ));
        }
        let aovs = if opts.aovs.is_empty() {
            vec![Aov::Albedo, Aov::Roughness, Aov::Metallic]
        } else {
            opts.aovs.clone()
        };
        Ok(aovs.into_iter().map(Pass::of).collect())
    }

    fn noise_draws(&self, _members: usize) -> usize {
        Aov::ALL.len()
    }

    fn prediction_channels(&self) -> i64 {
        self.latent_channels()
    }

    fn prepare(&self, photos: &Tensor, resolution: i64, _batch: usize) -> Result<Prepared> {
        let (condition, grid) = self.image_latents(photos, resolution)?;
        Ok(Prepared { condition, grid })
    }

    fn sample(
        &self,
        prepared: &Prepared,
        start: &Tensor,
        pass: &Pass,
        scheduler: &DdimScheduler,
        _batch: usize,
    ) -> Result<Tensor> {
        RgbX::sample(self, &prepared.condition, start, aov(pass), scheduler)
    }

    fn output(&self, condition: &Tensor, x: &Tensor, t: i64, pass: &Pass) -> Tensor {
        self.unet_output(condition, x, t, aov(pass))
    }

    fn linear_maps(&self, x0: &Tensor, pass: &Pass) -> Vec<Tensor> {
        vec![self.decode(x0, aov(pass))]
    }

    fn maps(
        &self,
        x: &Tensor,
        pass: &Pass,
        prepared: &Prepared,
        _members: usize,
        size: (i64, i64),
        _batch: usize,
    ) -> Result<Vec<Vec<Map>>> {
        let out = self.finish(&tch::no_grad(|| self.decode(x, aov(pass))), size)?;
        (0..prepared.views())
            .map(|b| Ok(vec![to_map(&out.get(b))?]))
            .collect()
    }
}
