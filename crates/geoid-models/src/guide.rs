//! Phase 3 over a folder of photos: each view's consensus targets brought from its prediction
//! grid to the processing grid, the guided pass, and the result converted as the unguided
//! predictions are.

use geoid_core::consensus::Consensus;
use geoid_core::grid::{Affine2, ViewGrid};
use geoid_core::map::Map;
use geoid_core::predictions::{Modality, Predictions};
use tch::Device;

use crate::error::{Error, Result};
use crate::guidance::{guided_sample, GuidanceConfig, StepLog, ViewTargets};
use crate::pipelines::marigold::{Marigold, MarigoldGuided, MarigoldOptions};
use crate::pipelines::pixel::{PixelGuided, PixelIid};
use crate::pipelines::rgbx::{RgbX, RgbXGuided, RgbXOptions};
use crate::predict::{
    all_three, image_tensor, marigold_maps, pixel_maps, push_three, rgbx_noise, to_map,
    whole_image_grid, AovMaps, InputImage, NoiseSource, PhotoEncoding, PixelOptions, PredictOutput,
};

/// The targets of view `view` (consensus order) for each modality in [`Modality::ALL`] order,
/// moved from the view's prediction grid to the processing grid `grid` of its image (absent
/// modalities give empty sets). `resized` is the (H, W) of the image on the processing grid
/// before padding.
pub fn view_targets(
    consensus: &Consensus,
    view: usize,
    resized: (i64, i64),
    device: Device,
) -> Result<Vec<ViewTargets>> {
    let map = to_processing(&consensus.views[view], resized);
    Modality::ALL
        .iter()
        .map(
            |&m| match consensus.targets.iter().find(|t| t.modality == m) {
                None => ViewTargets::new(&[], &[], &[], device),
                Some(t) => {
                    let list = &t.views[view];
                    let pixel: Vec<[f32; 2]> = list
                        .pixel
                        .iter()
                        .map(|p| {
                            let (u, v) = map.apply(p[0] as f64, p[1] as f64);
                            [u as f32, v as f32]
                        })
                        .collect();
                    ViewTargets::new(&pixel, &list.value, &list.weight, device)
                }
            },
        )
        .collect()
}

/// The map from a view's prediction grid to its processing grid: both cover the whole image,
/// the processing grid at the resized size (padding is right and bottom, so it adds no offset).
pub fn to_processing(pred_grid: &ViewGrid, resized: (i64, i64)) -> Affine2 {
    let processing = ViewGrid::whole_image(
        pred_grid.name.clone(),
        pred_grid.image_width,
        pred_grid.image_height,
        resized.1 as usize,
        resized.0 as usize,
    );
    pred_grid.affine_to(&processing)
}

/// One sampling pass of a guided view.
#[derive(Debug)]
pub struct GuidedPass {
    /// What the pass predicts: `joint` for Marigold's one pass over all targets, the AOV name
    /// for RGB<->X.
    pub label: String,
    /// The pass, step by step.
    pub log: Vec<StepLog>,
}

/// One guided view's result.
#[derive(Debug)]
pub struct GuidedView {
    /// The view's name.
    pub name: String,
    /// Targets used per modality (albedo, roughness, metallic).
    pub targets: [usize; 3],
    /// Its passes.
    pub passes: Vec<GuidedPass>,
}

/// The image of consensus view `vi` from `images` (same name), as [1, 3, H, W], checked to
/// have the size the consensus was made for.
fn consensus_image<'a>(
    consensus: &Consensus,
    vi: usize,
    images: &'a [InputImage],
    encoding: PhotoEncoding,
) -> Result<(&'a InputImage, tch::Tensor)> {
    let view = &consensus.views[vi];
    let Some(img) = images.iter().find(|i| i.name == view.name) else {
        return Err(Error::Input(format!(
            "the consensus has a view '{}' but no image of that name was given; pass the folder of the photos the consensus was made from",
            view.name
        )));
    };
    let image = image_tensor(&img.path, encoding)?;
    let s = image.size();
    let (h, w) = (s[2], s[3]);
    if (view.image_width as i64, view.image_height as i64) != (w, h) {
        return Err(Error::Input(format!(
            "{}: the image is {w} x {h}, the consensus view '{}' was made for {} x {}",
            img.path.display(),
            img.name,
            view.image_width,
            view.image_height
        )));
    }
    Ok((img, image))
}

fn target_counts(targets: &[ViewTargets]) -> [usize; 3] {
    [0, 1, 2].map(|i| targets[i].len() as usize)
}

/// The results of a predictor that guides all three modalities in one pass, view by view.
#[derive(Default)]
struct Joint {
    views: Vec<ViewGrid>,
    maps: [Vec<Map>; 3],
    logs: Vec<GuidedView>,
}

impl Joint {
    fn push(
        &mut self,
        img: &InputImage,
        image: &tch::Tensor,
        maps: [Map; 3],
        targets: &[ViewTargets],
        log: Vec<StepLog>,
        progress: &mut impl FnMut(&GuidedView),
    ) {
        push_three(&mut self.maps, maps);
        self.views.push(whole_image_grid(&img.name, image));
        let done = GuidedView {
            name: img.name.clone(),
            targets: target_counts(targets),
            passes: vec![GuidedPass {
                label: "joint".into(),
                log,
            }],
        };
        progress(&done);
        self.logs.push(done);
    }

    fn finish(self) -> (Predictions, Vec<GuidedView>) {
        (all_three(self.views, self.maps), self.logs)
    }
}

/// Runs the guided pass of Marigold on every view of the consensus, in its order, each with
/// the image of the same name from `images` (extra images are ignored), one view at a time;
/// `progress` is called after each.
pub fn guide_marigold(
    model: &Marigold,
    images: &[InputImage],
    consensus: &Consensus,
    opts: &MarigoldOptions,
    cfg: &GuidanceConfig,
    noise: &mut NoiseSource,
    mut progress: impl FnMut(&GuidedView),
) -> Result<(Predictions, Vec<GuidedView>)> {
    let steps = opts.steps.unwrap_or(model.default_steps);
    let scheduler = model.scheduler(steps)?;
    let resolution = model.resolution(opts);
    let mut joint = Joint::default();
    for vi in 0..consensus.views.len() {
        let (img, image) = consensus_image(consensus, vi, images, PhotoEncoding::Display)?;
        let s = image.size();
        let (image_latent, grid) = model.image_latents(&image, resolution, 1)?;
        let targets = vec![view_targets(
            consensus,
            vi,
            grid.resized,
            image_latent.device(),
        )?];
        let shape = [model.prediction_channels(), grid.latent.0, grid.latent.1];
        // In the model's precision, as the unguided pass has it.
        let x_t = noise
            .draw(&img.name, 1, &shape)?
            .to_device(image_latent.device())
            .to_kind(model.kind());
        let guided = MarigoldGuided {
            model,
            image_latent,
        };
        let (latent, log) = guided_sample(&guided, &scheduler, &x_t, &targets, cfg)?;
        let decoded = tch::no_grad(|| model.decode(&latent));
        let out = model.finish(decoded, grid, 1, 1, (s[2], s[3]))?;
        joint.push(
            img,
            &image,
            marigold_maps(&out.prediction)?,
            &targets[0],
            log,
            &mut progress,
        );
    }
    Ok(joint.finish())
}

/// Runs RGB<->X over every view of the consensus, in its order: one pass per AOV in `opts`,
/// guided by that modality's targets (albedo, roughness, metallicity; normal and irradiance
/// have no consensus and run unguided, from the same noise as `geoid predict` draws).
pub fn guide_rgbx(
    model: &RgbX,
    images: &[InputImage],
    consensus: &Consensus,
    opts: &RgbXOptions,
    cfg: &GuidanceConfig,
    noise: &mut NoiseSource,
    mut progress: impl FnMut(&GuidedView),
) -> Result<(PredictOutput, Vec<GuidedView>)> {
    let scheduler = model.scheduler(opts.steps)?;
    let mut views = Vec::new();
    let mut maps = AovMaps::default();
    let mut logs = Vec::new();
    for vi in 0..consensus.views.len() {
        let (img, image) = consensus_image(consensus, vi, images, PhotoEncoding::Linear)?;
        let s = image.size();
        let (image_latent, grid) = model.image_latents(&image, opts.resolution)?;
        let all = view_targets(consensus, vi, grid.resized, image_latent.device())?;
        let shape = [model.latent_channels(), grid.latent.0, grid.latent.1];
        let start = rgbx_noise(noise, &img.name, &shape)?.to_device(image_latent.device());
        let mut passes = Vec::new();
        for &aov in &opts.aovs {
            let x_t = start
                .get(aov.index() as i64)
                .unsqueeze(0)
                .to_kind(model.kind());
            let latent = match aov.modality() {
                Some(m) => {
                    let guided = RgbXGuided {
                        model,
                        image_latent: image_latent.shallow_clone(),
                        aov,
                    };
                    let targets = vec![vec![all[m.index()].shallow_clone()]];
                    let (latent, log) = guided_sample(&guided, &scheduler, &x_t, &targets, cfg)?;
                    passes.push(GuidedPass {
                        label: aov.name().into(),
                        log,
                    });
                    latent
                }
                None => model.sample(&image_latent, &x_t, aov, &scheduler)?,
            };
            let out = model.finish(&tch::no_grad(|| model.decode(&latent, aov)), (s[2], s[3]))?;
            maps.push(aov, to_map(&out.get(0))?);
        }
        views.push(whole_image_grid(&img.name, &image));
        let done = GuidedView {
            name: img.name.clone(),
            targets: target_counts(&all),
            passes,
        };
        progress(&done);
        logs.push(done);
    }
    Ok((maps.into_output(views, &opts.aovs), logs))
}

/// Runs the guided pass of the pixel model on every view of the consensus, one view at a
/// time, as [`guide_marigold`] does: one pass over the three modalities' targets.
pub fn guide_pixel(
    model: &PixelIid,
    images: &[InputImage],
    consensus: &Consensus,
    opts: &PixelOptions,
    cfg: &GuidanceConfig,
    noise: &mut NoiseSource,
    mut progress: impl FnMut(&GuidedView),
) -> Result<(Predictions, Vec<GuidedView>)> {
    let scheduler = model.scheduler(opts.steps)?;
    let mut joint = Joint::default();
    for vi in 0..consensus.views.len() {
        let (img, image) = consensus_image(consensus, vi, images, PhotoEncoding::Display)?;
        let s = image.size();
        let (input, grid) = model.image_input(&image, opts.resolution)?;
        let targets = vec![view_targets(consensus, vi, grid.resized, input.device())?];
        let (ph, pw) = grid.padded();
        let x_t = noise
            .draw(
                &img.name,
                1,
                &[crate::pipelines::pixel::PREDICTION_CHANNELS, ph, pw],
            )?
            .to_device(input.device())
            .to_kind(model.kind());
        let guided = PixelGuided {
            model,
            image: input,
        };
        let (x, log) = guided_sample(&guided, &scheduler, &x_t, &targets, cfg)?;
        let out = model.finish(&model.decode(&x.detach()), grid, (s[2], s[3]))?;
        joint.push(
            img,
            &image,
            pixel_maps(&out.get(0))?,
            &targets[0],
            log,
            &mut progress,
        );
    }
    Ok(joint.finish())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_move_to_the_processing_grid_through_the_image() {
        // Predictions at 64 x 48 of a 128 x 96 image; processed at 32 x 24 (+ padding).
        let pred = ViewGrid::whole_image("v", 128, 96, 64, 48);
        let m = to_processing(&pred, (24, 32));
        // Prediction pixel u covers image [2u, 2u + 2); processing pixel p covers [4p, 4p + 4):
        // p = (u + 0.5) / 2 - 0.5.
        let (u, v) = m.apply(1.0, 3.0);
        assert!(
            (u - 0.25).abs() < 1e-12 && (v - 1.25).abs() < 1e-12,
            "{u} {v}"
        );
        let (u, v) = m.apply(63.0, 47.0);
        assert!(
            (u - 31.25).abs() < 1e-12 && (v - 23.25).abs() < 1e-12,
            "{u} {v}"
        );
        // RGB<->X floors each side on its own: a 22 wide, 30 high image (predicted at its size)
        // at 32 is processed at 22 x 32 (width 23 floored to 22): y scales by 32 / 30, x not at
        // all, so p_y = (v + 0.5) * 32 / 30 - 0.5.
        let pred = ViewGrid::whole_image("w", 22, 30, 22, 30);
        let (u, v) = to_processing(&pred, (32, 22)).apply(5.0, 29.0);
        assert!(
            (u - 5.0).abs() < 1e-12 && (v - (29.5 * 32.0 / 30.0 - 0.5)).abs() < 1e-12,
            "{u} {v}"
        );
    }
}
