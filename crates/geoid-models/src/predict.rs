//! Running a predictor over a folder of photos: images in sorted file-name order, each view's
//! noise keyed by its name, results converted to linear intrinsic maps on the original image
//! grid - the predictions format the consensus reads.

use std::path::Path;

use geoid_core::grid::ViewGrid;
use geoid_core::io::image::{linear_to_srgb, read_image, srgb_to_linear};
pub use geoid_core::io::photos::{list_images, InputImage};
use geoid_core::map::Map;
use geoid_core::predictions::Predictions;
use tch::Tensor;

use crate::error::{Error, Result};
use crate::pipelines::marigold::{Marigold, MarigoldOptions, MATERIAL_GAMMA};
use crate::pipelines::noise::{self, NoiseFile};
use crate::pipelines::pixel::{PixelIid, PREDICTION_CHANNELS};
use crate::pipelines::rgbx::{Aov, RgbX, RgbXOptions};

/// The encoding a predictor takes its photos in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhotoEncoding {
    /// As displayed (sRGB): Marigold's. Linear EXR is sRGB-encoded and clipped.
    Display,
    /// Linear light: RGB<->X's. PNG and JPEG are decoded with x^2.2 as its demo loads them;
    /// EXR is taken as it is, clipped to [0, 1].
    Linear,
}

/// A photo as [1, 3, H, W] in [0, 1] in `encoding`. Gray images are repeated to three
/// channels.
pub fn image_tensor(path: &Path, encoding: PhotoEncoding) -> Result<Tensor> {
    let map = read_image(path)?;
    let is_exr = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    let (w, h) = (map.width as i64, map.height as i64);
    let mut data = map.data;
    if let Some(bad) = data.iter().find(|v| !v.is_finite()) {
        return Err(Error::format(
            path,
            format!("holds a non-finite value ({bad})"),
        ));
    }
    match (is_exr, encoding) {
        (true, PhotoEncoding::Display) => {
            tracing::warn!(
                "{}: linear EXR input, sRGB-encoded and clipped to [0, 1]",
                path.display()
            );
            for v in &mut data {
                *v = linear_to_srgb(v.clamp(0.0, 1.0));
            }
        }
        (false, PhotoEncoding::Linear) => {
            for v in &mut data {
                *v = v.clamp(0.0, 1.0).powf(2.2);
            }
        }
        _ => {}
    }
    let t = Tensor::from_slice(&data).reshape([h, w, map.channels as i64]);
    let t = if map.channels == 1 {
        t.repeat([1, 1, 3])
    } else {
        t
    };
    Ok(t.permute([2, 0, 1]).unsqueeze(0).clamp(0.0, 1.0))
}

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

/// A [C, H, W] tensor as a map (channels interleaved).
pub fn to_map(t: &Tensor) -> Result<Map> {
    let s = t.size();
    let data = Vec::<f32>::try_from(t.permute([1, 2, 0]).contiguous().flatten(0, -1))?;
    Ok(Map {
        width: s[2] as usize,
        height: s[1] as usize,
        channels: s[0] as usize,
        data: data.into(),
    })
}

/// Linear albedo, roughness and metallicity maps of one view from Marigold's [2, 3, H, W]
/// output (albedo sRGB; material R = roughness, G = metallicity, as value^(1/2.2)).
pub fn marigold_maps(prediction: &Tensor) -> Result<[Map; 3]> {
    let mut albedo = to_map(&prediction.get(0))?;
    for v in &mut albedo.data {
        *v = srgb_to_linear(*v);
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

/// Predictions of albedo, roughness and metallicity (in that order in `maps`) on `views`.
pub(crate) fn all_three(views: Vec<ViewGrid>, maps: [Vec<Map>; 3]) -> Predictions {
    let [a, r, m] = maps;
    Predictions {
        views,
        grids_assumed: false,
        maps: [Some(a), Some(r), Some(m)],
    }
}

/// Pushes one view's three maps onto the per-modality lists.
pub(crate) fn push_three(lists: &mut [Vec<Map>; 3], maps: [Map; 3]) {
    for (list, map) in lists.iter_mut().zip(maps) {
        list.push(map);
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

impl PredictOutput {
    /// The consensus maps and nothing else.
    pub fn maps_only(predictions: Predictions) -> Self {
        Self {
            predictions,
            extra: Vec::new(),
        }
    }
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

/// Runs Marigold on every image (several same-size views per batch up to
/// `opts.batch_size`), calling `progress` after each view.
pub fn predict_marigold(
    model: &Marigold,
    images: &[InputImage],
    opts: &MarigoldOptions,
    noise: &mut NoiseSource,
    mut progress: impl FnMut(&str),
) -> Result<Predictions> {
    let members = opts.ensemble.max(1);
    let per_batch = (opts.batch_size.max(1) / members).max(1);
    let mut views = Vec::with_capacity(images.len());
    let mut maps: [Vec<Map>; 3] = Default::default();
    same_size_batches(images, PhotoEncoding::Display, per_batch, |range, batch| {
        let size = batch[0].size();
        let (h, w) = (size[2], size[3]);
        let grid = model.grid(h, w, model.resolution(opts))?;
        let shape = [model.prediction_channels(), grid.latent.0, grid.latent.1];
        let noise = range
            .clone()
            .map(|k| noise.draw(&images[k].name, members, &shape))
            .collect::<Result<Vec<_>>>()?;
        let out = model.predict(&Tensor::cat(&batch, 0), &Tensor::cat(&noise, 0), opts)?;
        let t = model.targets.len() as i64;
        for (b, k) in range.enumerate() {
            push_three(
                &mut maps,
                marigold_maps(&out.prediction.narrow(0, b as i64 * t, t))?,
            );
            views.push(whole_image_grid(&images[k].name, &batch[b]));
            progress(&images[k].name);
        }
        Ok(())
    })?;
    Ok(all_three(views, maps))
}

/// How to run the pixel model.
#[derive(Debug, Clone, Copy)]
pub struct PixelOptions {
    /// DDIM steps.
    pub steps: usize,
    /// Longer side of the processing grid (0: the input size).
    pub resolution: i64,
    /// Views through the UNet at once.
    pub batch_size: usize,
}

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

/// Runs the pixel model on every image (same-size views batched up to `opts.batch_size`).
pub fn predict_pixel(
    model: &PixelIid,
    images: &[InputImage],
    opts: &PixelOptions,
    noise: &mut NoiseSource,
    mut progress: impl FnMut(&str),
) -> Result<Predictions> {
    let scheduler = model.scheduler(opts.steps)?;
    let mut views = Vec::with_capacity(images.len());
    let mut maps: [Vec<Map>; 3] = Default::default();
    same_size_batches(
        images,
        PhotoEncoding::Display,
        opts.batch_size,
        |range, batch| {
            let s = batch[0].size();
            let (input, grid) = model.image_input(&Tensor::cat(&batch, 0), opts.resolution)?;
            let (ph, pw) = grid.padded();
            let noise = range
                .clone()
                .map(|k| noise.draw(&images[k].name, 1, &[PREDICTION_CHANNELS, ph, pw]))
                .collect::<Result<Vec<_>>>()?;
            let x = model.sample(&input, &Tensor::cat(&noise, 0), &scheduler)?;
            let out = model.finish(&model.decode(&x), grid, (s[2], s[3]))?;
            for (b, k) in range.enumerate() {
                let [a, r, m] = pixel_maps(&out.get(b as i64))?;
                maps[0].push(a);
                maps[1].push(r);
                maps[2].push(m);
                views.push(whole_image_grid(&images[k].name, &batch[b]));
                progress(&images[k].name);
            }
            Ok(())
        },
    )?;
    Ok(all_three(views, maps))
}

/// Maps per AOV, one per view, collected into the predictions (albedo, roughness,
/// metallicity) and the extra maps (normal, irradiance).
#[derive(Default)]
pub(crate) struct AovMaps {
    maps: [Vec<Map>; 5],
}

impl AovMaps {
    pub(crate) fn push(&mut self, aov: Aov, map: Map) {
        self.maps[aov.index()].push(map);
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

/// The initial noise of each AOV pass of view `name`: [5, 4, h, w] drawn per view (one per
/// AOV in [`Aov::ALL`] order, so a subset of AOVs sees the same noise as the full set).
pub(crate) fn rgbx_noise(noise: &mut NoiseSource, name: &str, shape: &[i64]) -> Result<Tensor> {
    noise.draw(name, Aov::ALL.len(), shape)
}

/// Runs RGB<->X on every image, one pass per AOV asked for (several same-size views per batch
/// up to `opts.batch_size`), calling `progress` after each view.
pub fn predict_rgbx(
    model: &RgbX,
    images: &[InputImage],
    opts: &RgbXOptions,
    noise: &mut NoiseSource,
    mut progress: impl FnMut(&str),
) -> Result<PredictOutput> {
    let scheduler = model.scheduler(opts.steps)?;
    let mut views = Vec::with_capacity(images.len());
    let mut maps = AovMaps::default();
    same_size_batches(
        images,
        PhotoEncoding::Linear,
        opts.batch_size,
        |range, batch| {
            let s = batch[0].size();
            let (latent, grid) = model.image_latents(&Tensor::cat(&batch, 0), opts.resolution)?;
            let shape = [model.latent_channels(), grid.latent.0, grid.latent.1];
            let noise = range
                .clone()
                .map(|k| rgbx_noise(noise, &images[k].name, &shape))
                .collect::<Result<Vec<_>>>()?;
            for &aov in &opts.aovs {
                let start = Tensor::stack(
                    &noise
                        .iter()
                        .map(|n| n.get(aov.index() as i64))
                        .collect::<Vec<_>>(),
                    0,
                );
                let x = model.sample(&latent, &start, aov, &scheduler)?;
                let out = model.finish(&tch::no_grad(|| model.decode(&x, aov)), (s[2], s[3]))?;
                for b in 0..range.len() {
                    maps.push(aov, to_map(&out.get(b as i64))?);
                }
            }
            for (b, k) in range.enumerate() {
                views.push(whole_image_grid(&images[k].name, &batch[b]));
                progress(&images[k].name);
            }
            Ok(())
        },
    )?;
    Ok(maps.into_output(views, &opts.aovs))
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
