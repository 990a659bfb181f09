//! Running a predictor over a folder of photos: images in sorted file-name order, each view's
//! noise keyed by its name, results converted to linear intrinsic maps on the original image
//! grid - the predictions format the consensus reads.

use geoid_core::grid::ViewGrid;
pub use geoid_core::io::photos::{list_images, InputImage};
use geoid_core::map::Map;
use geoid_core::predictions::Predictions;
use tch::Tensor;

use crate::error::Result;
use crate::io::{image_tensor, PhotoEncoding};
use crate::noise::{self, NoiseFile};
use crate::pipelines::rgbx::Aov;
use crate::predictor::model::{IntrinsicModel, Pass, PredictorOptions};

/// Where the initial noise comes from.
pub enum NoiseSource {
    /// Seeded per view name (and ensemble member).
    Seeded(u64),
    /// Read from a file.
    File(NoiseFile),
}

impl NoiseSource {
    /// Noise [members, C, h, w] for the view `name`.
    pub fn draw(&mut self, name: &str, members: usize, shape: &[i64]) -> Result<Tensor> {
        match self {
            NoiseSource::Seeded(seed) => Ok(Tensor::stack(
                &(0..members)
                    .map(|m| noise::seeded(*seed, name, m, shape))
                    .collect::<Vec<_>>(),
                0,
            )),
            NoiseSource::File(f) => f.get(name, members, shape),
        }
    }
}

/// What a predictor gives for a folder of photos.
#[derive(Debug)]
pub struct PredictOutput {
    /// The maps the consensus reads (those the predictor was asked for).
    pub predictions: Predictions,
    /// Further maps per view (RGB<->X's normal and irradiance), by name, in view order.
    pub extra: Vec<(String, Vec<Map>)>,
}

/// Calls `each` on runs of consecutive same-size images, at most `per_batch` long, with their
/// index range and tensors [1, 3, H, W].
fn same_size_batches(
    images: &[InputImage],
    encoding: PhotoEncoding,
    per_batch: usize,
    mut each: impl FnMut(std::ops::Range<usize>, Vec<Tensor>) -> Result<()>,
) -> Result<()> {
    let mut i = 0;
    let mut pending: Option<Tensor> = None;
    while i < images.len() {
        let first = match pending.take() {
            Some(t) => t,
            None => image_tensor(&images[i].path, encoding)?,
        };
        let size = first.size();
        let mut batch = vec![first];
        let mut j = i + 1;
        while j < images.len() && batch.len() < per_batch.max(1) {
            let next = image_tensor(&images[j].path, encoding)?;
            if next.size() != size {
                pending = Some(next);
                break;
            }
            batch.push(next);
            j += 1;
        }
        each(i..j, batch)?;
        i = j;
    }
    Ok(())
}

/// The grid of predictions made at the size of `image` [1, 3, H, W].
pub(crate) fn whole_image_grid(name: &str, image: &Tensor) -> ViewGrid {
    let s = image.size();
    let (h, w) = (s[2], s[3]);
    ViewGrid::whole_image(name.to_string(), w as u32, h as u32, w as usize, h as usize)
}

/// Maps per AOV, one per view, collected into the predictions (albedo, roughness,
/// metallicity) and the extra maps (normal, irradiance).
#[derive(Default)]
pub(crate) struct AovMaps {
    maps: [Vec<Map>; 5],
}

impl AovMaps {
    /// Each view's maps of `pass`, one per output.
    pub(crate) fn push_views(&mut self, pass: &Pass, per_view: Vec<Vec<Map>>) {
        for view in per_view {
            for (aov, map) in pass.outputs.iter().zip(view) {
                self.maps[aov.index()].push(map);
            }
        }
    }

    pub(crate) fn into_output(self, views: Vec<ViewGrid>, aovs: &[Aov]) -> PredictOutput {
        let mut maps = self.maps.map(Some);
        let mut take = |a: Aov| {
            if aovs.contains(&a) {
                maps[a.index()].take()
            } else {
                None
            }
        };
        let predictions = Predictions {
            views,
            grids_assumed: false,
            maps: [take(Aov::Albedo), take(Aov::Roughness), take(Aov::Metallic)],
        };
        let extra = [Aov::Normal, Aov::Irradiance]
            .into_iter()
            .filter_map(|a| take(a).map(|m| (a.name().to_string(), m)))
            .collect();
        PredictOutput { predictions, extra }
    }
}

/// Settings every pass of a run shares, from the options and the model's defaults.
pub(crate) struct Run {
    pub(crate) passes: Vec<Pass>,
    pub(crate) scheduler: crate::schedulers::DdimScheduler,
    pub(crate) resolution: i64,
    pub(crate) batch: usize,
    pub(crate) noise_scale: f64,
}

impl Run {
    pub(crate) fn new(model: &dyn IntrinsicModel, opts: &PredictorOptions) -> Result<Self> {
        Ok(Self {
            passes: model.passes(opts)?,
            scheduler: model.scheduler(opts.steps.unwrap_or(model.default_steps()))?,
            resolution: opts.resolution.unwrap_or(model.default_resolution()),
            batch: opts.batch_size.max(1),
            noise_scale: opts.noise_scale.unwrap_or(model.default_noise_scale()),
        })
    }

    /// A view's drawn noise [draws, C, h, w] at the run's scale.
    pub(crate) fn scaled(&self, drawn: Tensor) -> Tensor {
        if self.noise_scale == 1.0 {
            drawn
        } else {
            drawn * self.noise_scale
        }
    }

    /// Every output of every pass, in pass order.
    pub(crate) fn outputs(&self) -> Vec<Aov> {
        self.passes.iter().flat_map(|p| p.outputs.clone()).collect()
    }
}

/// The noise shape [C, h, w] of one draw on `prepared`'s grid.
pub(crate) fn noise_shape(model: &dyn IntrinsicModel, grid_latent: (i64, i64)) -> [i64; 3] {
    [model.prediction_channels(), grid_latent.0, grid_latent.1]
}

/// The unguided predictions of every image: same-size views batched (up to
/// `opts.batch_size` views x ensemble members through the UNet at once), every pass of the
/// model on each batch; `progress` is called after each view.
pub fn predict(
    model: &dyn IntrinsicModel,
    images: &[InputImage],
    opts: &PredictorOptions,
    noise: &mut NoiseSource,
    mut progress: impl FnMut(&str),
) -> Result<PredictOutput> {
    let run = Run::new(model, opts)?;
    let members = opts.ensemble.max(1);
    let per_batch = (run.batch / members).max(1);
    let mut views = Vec::with_capacity(images.len());
    let mut maps = AovMaps::default();
    same_size_batches(images, model.encoding(), per_batch, |range, photos| {
        let s = photos[0].size();
        let prepared = model.prepare(&Tensor::cat(&photos, 0), run.resolution, run.batch)?;
        let shape = noise_shape(model, prepared.grid.latent);
        let drawn = range
            .clone()
            .map(|k| {
                let drawn = noise.draw(&images[k].name, model.noise_draws(members), &shape)?;
                Ok(run.scaled(drawn))
            })
            .collect::<Result<Vec<_>>>()?;
        for pass in &run.passes {
            let x = tch::no_grad(|| {
                model.sample(
                    &prepared,
                    &pass.start(&drawn),
                    pass,
                    &run.scheduler,
                    run.batch,
                )
            })?;
            let per_view = model.maps(&x, pass, &prepared, members, (s[2], s[3]), run.batch)?;
            maps.push_views(pass, per_view);
        }
        for (b, k) in range.enumerate() {
            views.push(whole_image_grid(&images[k].name, &photos[b]));
            progress(&images[k].name);
        }
        Ok(())
    })?;
    Ok(maps.into_output(views, &run.outputs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_noise_depends_on_name_and_member_only() {
        let a = noise::seeded(1, "img", 0, &[2, 3]);
        assert_eq!(a.size(), [2, 3]);
        let same = noise::seeded(1, "img", 0, &[2, 3]);
        assert_eq!(f64::try_from((&a - same).abs().max()).unwrap(), 0.0);
        for other in [
            noise::seeded(2, "img", 0, &[2, 3]),
            noise::seeded(1, "img2", 0, &[2, 3]),
            noise::seeded(1, "img", 1, &[2, 3]),
        ] {
            assert!(f64::try_from((&a - other).abs().max()).unwrap() > 0.0);
        }
        // Roughly standard normal over many draws.
        let big = noise::seeded(5, "x", 0, &[20000]);
        let (m, s) = (
            f64::try_from(big.mean(tch::Kind::Float)).unwrap(),
            f64::try_from(big.std(true)).unwrap(),
        );
        assert!(
            m.abs() < 0.03 && (s - 1.0).abs() < 0.03,
            "mean {m}, std {s}"
        );
    }
}
