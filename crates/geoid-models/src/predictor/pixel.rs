//! The pixel model as an [`IntrinsicModel`]: it denoises the five output channels themselves
//! (no VAE), in one joint pass over the three modalities. An ensemble of samples per view is
//! combined by the per-pixel median, as Marigold's: with this small model one sample is a draw
//! from a wide posterior, and the median of several moves towards its centre.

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

/// The photos of `condition` [N, 3, H, W] repeated for each of `start`'s members
/// [N x E, 5, H, W] (member-minor, as the noise draws are laid out).
fn members_condition(condition: &Tensor, start: &Tensor) -> Result<Tensor> {
    let (n, b) = (condition.size()[0], start.size()[0]);
    if n == 0 || b % n != 0 {
        return Err(Error::Input(format!(
            "{b} noise draws for {n} views: the pixel model needs the same number of draws for every view"
        )));
    }
    Ok(condition.repeat_interleave_self_int(b / n, 0, None))
}

/// The per-pixel median over each view's `e` members of `x` [N x E, C, H, W] (member-minor):
/// [N, C, H, W]. Of an even count it is the lower middle value, as torch's (and Marigold's).
fn ensemble_median(x: &Tensor, n: i64, e: i64) -> Result<Tensor> {
    let s = x.size();
    if e <= 1 {
        return Ok(x.shallow_clone());
    }
    if s.first() != Some(&(n * e)) || s.len() != 4 {
        return Err(Error::Input(format!(
            "{s:?} predictions are not {n} views x {e} members"
        )));
    }
    Ok(x.reshape([n, e, s[1], s[2], s[3]]).median_dim(1, false).0)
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

    fn default_noise_scale(&self) -> f64 {
        self.default_noise_scale
    }

    fn scheduler(&self, steps: usize) -> Result<DdimScheduler> {
        PixelIid::scheduler(self, steps)
    }

    fn passes(&self, _opts: &PredictorOptions) -> Result<Vec<Pass>> {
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
        let image = members_condition(&prepared.condition, start)?;
        PixelIid::sample(self, &image, start, scheduler)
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
        members: usize,
        size: (i64, i64),
        _batch: usize,
    ) -> Result<Vec<Vec<Map>>> {
        let decoded = ensemble_median(&self.decode(x), prepared.views(), members as i64)?;
        let decoded = match &self.output_filter {
            // Back into the maps' [0, 1]: a fitted line can overshoot near an edge.
            Some(f) => tch::no_grad(|| f.apply(&decoded, &prepared.condition).clamp(0.0, 1.0)),
            None => decoded,
        };
        let out = self.finish(&decoded, prepared.grid, size)?;
        (0..prepared.views())
            .map(|b| Ok(pixel_maps(&out.get(b))?.into()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ensemble_median_is_per_pixel_over_each_views_members() {
        // Two views x three members of a 1-channel 1x2 map, member-minor.
        let v: [f32; 12] = [
            0.1, 0.9, 0.5, 0.2, 0.3, 0.4, // view 0: members (0.1, 0.9) (0.5, 0.2) (0.3, 0.4)
            1.0, 2.0, 3.0, 6.0, 2.0, 4.0, // view 1
        ];
        let x = Tensor::from_slice(&v).reshape([6, 1, 1, 2]);
        let m = ensemble_median(&x, 2, 3).unwrap();
        assert_eq!(m.size(), [2, 1, 1, 2]);
        let got = Vec::<f32>::try_from(m.flatten(0, -1)).unwrap();
        // View 0: median(0.1, 0.5, 0.3) = 0.3, median(0.9, 0.2, 0.4) = 0.4; view 1: 2, 4.
        assert_eq!(got, [0.3, 0.4, 2.0, 4.0]);
        // Two members: the lower middle value.
        let two = ensemble_median(&x.narrow(0, 0, 4), 2, 2).unwrap();
        let got = Vec::<f32>::try_from(two.flatten(0, -1)).unwrap();
        assert_eq!(got, [0.1, 0.2, 0.3, 0.4]);
        assert!(ensemble_median(&x, 4, 2).is_err());
    }

    #[test]
    fn each_views_photo_is_repeated_for_its_members() {
        let photos = Tensor::from_slice(&[1f32, 2.0]).reshape([2, 1, 1, 1]);
        let start = Tensor::zeros([6, 5, 1, 1], (Kind::Float, tch::Device::Cpu));
        let c = members_condition(&photos, &start).unwrap();
        let got = Vec::<f32>::try_from(c.flatten(0, -1)).unwrap();
        assert_eq!(got, [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]);
        let odd = Tensor::zeros([5, 5, 1, 1], (Kind::Float, tch::Device::Cpu));
        assert!(members_condition(&photos, &odd).is_err());
    }
}
