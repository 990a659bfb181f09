//! The pixel model as an [`IntrinsicModel`]: it denoises the five output channels themselves
//! (no VAE), in one joint pass over the three modalities.

use geoid_core::io::image::srgb_to_linear;
use geoid_core::map::Map;
use tch::{Kind, Tensor};

use super::model::{IntrinsicModel, Pass, PredictorOptions, Prepared};
use crate::error::{Error, Result};
use crate::io::to_map;
use crate::pipelines::pixel::{linear_maps, PixelIid, PREDICTION_CHANNELS};
use crate::schedulers::DdimScheduler;

/// Linear albedo, roughness and metallicity of one view from the pixel model's [5, H, W]
/// output in [0, 1] (albedo sRGB-encoded).
pub fn pixel_maps(out: &Tensor) -> Result<[Map; 3]> {
    let mut albedo = to_map(&out.narrow(0, 0, 3))?;
    for v in &mut albedo.data {
        *v = srgb_to_linear(*v);
    }
    Ok([
        albedo,
        to_map(&out.narrow(0, 3, 1))?,
        to_map(&out.narrow(0, 4, 1))?,
    ])
}

impl IntrinsicModel for PixelIid {
    fn precision(&self) -> Kind {
        self.kind()
    }

    fn default_steps(&self) -> usize {
        self.default_steps
    }

    fn default_resolution(&self) -> i64 {
        self.default_resolution
    }

    fn scheduler(&self, steps: usize) -> Result<DdimScheduler> {
        PixelIid::scheduler(self, steps)
    }

    fn passes(&self, opts: &PredictorOptions) -> Result<Vec<Pass>> {
        if opts.ensemble > 1 {
            return Err(Error::Input(
                "--ensemble is Marigold's; the pixel model runs one sample per view".into(),
            ));
        }
        Ok(vec![Pass::joint()])
    }

    fn prediction_channels(&self) -> i64 {
        PREDICTION_CHANNELS
    }

    fn prepare(&self, photos: &Tensor, resolution: i64, _batch: usize) -> Result<Prepared> {
        let (condition, grid) = self.image_input(photos, resolution)?;
        Ok(Prepared { condition, grid })
    }

    fn sample(
        &self,
        prepared: &Prepared,
        start: &Tensor,
        _pass: &Pass,
        scheduler: &DdimScheduler,
        _batch: usize,
    ) -> Result<Tensor> {
        PixelIid::sample(self, &prepared.condition, start, scheduler)
    }

    fn output(&self, condition: &Tensor, x: &Tensor, t: i64, _pass: &Pass) -> Tensor {
        self.unet_output(condition, x, t)
    }

    fn linear_maps(&self, x0: &Tensor, _pass: &Pass) -> Vec<Tensor> {
        linear_maps(&self.decode(x0))
    }

    fn maps(
        &self,
        x: &Tensor,
        _pass: &Pass,
        prepared: &Prepared,
        _members: usize,
        size: (i64, i64),
        _batch: usize,
    ) -> Result<Vec<Vec<Map>>> {
        let out = self.finish(&self.decode(x), prepared.grid, size)?;
        (0..prepared.views())
            .map(|b| Ok(pixel_maps(&out.get(b))?.into()))
            .collect()
    }
}
