//! Marigold IID Appearance as an [`IntrinsicModel`]: one joint pass predicts albedo and the
//! material latent together, so all three modalities' targets guide it at once.

use geoid_core::io::image::srgb_to_linear as srgb_to_linear_value;
use geoid_core::map::Map;
use tch::{Kind, Tensor};

use super::model::{IntrinsicModel, Pass, PredictorOptions, Prepared};
use crate::error::Result;
use crate::io::to_map;
use crate::pipelines::marigold::{Marigold, MATERIAL_GAMMA};
use crate::processing::srgb_to_linear;
use crate::schedulers::DdimScheduler;

/// Linear albedo, roughness and metallicity maps of one view from Marigold's [2, 3, H, W]
/// output (albedo sRGB; material R = roughness, G = metallicity, as value^(1/2.2)).
pub fn marigold_maps(prediction: &Tensor) -> Result<[Map; 3]> {
    let mut albedo = to_map(&prediction.get(0))?;
    for v in &mut albedo.data {
        *v = srgb_to_linear_value(*v);
    }
    let material = to_map(&prediction.get(1))?;
    let channel = |c: usize| Map {
        channels: 1,
        data: material
            .data
            .chunks_exact(3)
            .map(|p| p[c].powf(MATERIAL_GAMMA))
            .collect(),
        ..material
    };
    Ok([albedo, channel(0), channel(1)])
}

impl IntrinsicModel for Marigold {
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
        Marigold::scheduler(self, steps)
    }

    fn passes(&self, _opts: &PredictorOptions) -> Result<Vec<Pass>> {
        Ok(vec![Pass::joint()])
    }

    fn prediction_channels(&self) -> i64 {
        Marigold::prediction_channels(self)
    }

    fn prepare(&self, photos: &Tensor, resolution: i64, batch: usize) -> Result<Prepared> {
        let (condition, grid) = self.image_latents(photos, resolution, batch as i64)?;
        Ok(Prepared { condition, grid })
    }

    fn sample(
        &self,
        prepared: &Prepared,
        start: &Tensor,
        _pass: &Pass,
        scheduler: &DdimScheduler,
        batch: usize,
    ) -> Result<Tensor> {
        let members = start.size()[0] / prepared.views().max(1);
        let image_latent = prepared
            .condition
            .repeat_interleave_self_int(members.max(1), 0, None);
        self.check_noise(start, prepared.views(), members, prepared.grid)?;
        self.denoise(&image_latent, start, scheduler, batch as i64)
    }

    fn output(&self, condition: &Tensor, x: &Tensor, t: i64, _pass: &Pass) -> Tensor {
        self.unet_output(condition, x, t)
    }

    fn linear_maps(&self, x0: &Tensor, _pass: &Pass) -> Vec<Tensor> {
        let b = x0.size()[0];
        let t = self.targets.len() as i64;
        let dec = self.decode(x0);
        let s = dec.size();
        let dec = dec.reshape([b, t, 3, s[2], s[3]]);
        let albedo = srgb_to_linear(&dec.select(1, 0));
        let material = dec.select(1, 1);
        let gamma = f64::from(MATERIAL_GAMMA);
        let channel = |c: i64| {
            material
                .narrow(1, c, 1)
                .clamp_min(0.0)
                .pow_tensor_scalar(gamma)
        };
        vec![albedo, channel(0), channel(1)]
    }

    fn maps(
        &self,
        x: &Tensor,
        _pass: &Pass,
        prepared: &Prepared,
        members: usize,
        size: (i64, i64),
        batch: usize,
    ) -> Result<Vec<Vec<Map>>> {
        let n = prepared.views();
        let decoded = self.decode_batched(x, batch as i64);
        let out = self.finish(decoded, prepared.grid, n, members.max(1) as i64, size)?;
        let t = self.targets.len() as i64;
        (0..n)
            .map(|b| Ok(marigold_maps(&out.prediction.narrow(0, b * t, t))?.into()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marigold_outputs_become_linear_maps() {
        // albedo sRGB 0.5 -> 0.2140 linear; material 0.5 -> 0.5^2.2 = 0.2176.
        let mut v = vec![0.5f32; 2 * 3];
        v[3] = 1.0; // material R (roughness) = 1
        v[4] = 0.25; // material G (metallicity)
        let t = Tensor::from_slice(&v).reshape([2, 3, 1, 1]);
        let [albedo, rough, metal] = marigold_maps(&t).unwrap();
        assert_eq!((albedo.channels, rough.channels, metal.channels), (3, 1, 1));
        assert!((albedo.data[0] - 0.21404).abs() < 1e-4, "{:?}", albedo.data);
        assert_eq!(*rough.data, [1.0]);
        assert!((metal.data[0] - 0.25f32.powf(2.2)).abs() < 1e-7);
        assert!((metal.data[0] - 0.04736).abs() < 1e-4);
    }
}
