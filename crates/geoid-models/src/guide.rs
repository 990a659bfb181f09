//! Phase 3 over a folder of photos: each view's consensus targets brought from its prediction
//! grid to the processing grid, the guided pass, and the result converted as the unguided
//! predictions are.

use geoid_core::consensus::Consensus;
use geoid_core::grid::{Affine2, ViewGrid};
use geoid_core::predictions::Modality;
use tch::Device;

use crate::error::{Error, Result};
use crate::guidance::{guided_sample, GuidanceConfig, StepLog, ViewTargets};
use crate::io::{image_tensor, PhotoEncoding};
use crate::predict::{
    noise_shape, whole_image_grid, AovMaps, InputImage, NoiseSource, PredictOutput, Run,
};
use crate::predictor::model::{Guided, IntrinsicModel, PredictorOptions};
use crate::processing::ProcessingGrid;

/// The targets of view `view` (consensus order) for each modality in [`Modality::ALL`] order,
/// moved from the view's prediction grid to the processing grid `grid` of its image (absent
/// modalities give empty sets).
pub fn view_targets(
    consensus: &Consensus,
    view: usize,
    grid: &ProcessingGrid,
    device: Device,
) -> Result<Vec<ViewTargets>> {
    let map = to_processing(&consensus.views[view], grid);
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
/// the processing grid at the resized size, shifted by the margin (the padding is right and
/// bottom, so it adds no offset).
pub fn to_processing(pred_grid: &ViewGrid, grid: &ProcessingGrid) -> Affine2 {
    let mut processing = ViewGrid::whole_image(
        pred_grid.name.clone(),
        pred_grid.image_width,
        pred_grid.image_height,
        grid.resized.1 as usize,
        grid.resized.0 as usize,
    );
    processing.offset_x += grid.margin as f64;
    processing.offset_y += grid.margin as f64;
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
    Modality::ALL.map(|m| targets[m.index()].len() as usize)
}

/// The guided pass over every view of the consensus, in its order, each with the image of
/// the same name from `images` (extra images are ignored), one view at a time: every pass of
/// the model, guided by its outputs' targets (a pass with an output that has no consensus,
/// like RGB<->X's normal, runs unguided from the same noise `geoid predict` draws).
/// `progress` is called after each view.
pub fn guide(
    model: &dyn IntrinsicModel,
    images: &[InputImage],
    consensus: &Consensus,
    opts: &PredictorOptions,
    cfg: &GuidanceConfig,
    noise: &mut NoiseSource,
    mut progress: impl FnMut(&GuidedView),
) -> Result<(PredictOutput, Vec<GuidedView>)> {
    let run = Run::new(model, opts)?;
    let members = opts.ensemble.max(1);
    let mut views = Vec::new();
    let mut maps = AovMaps::default();
    let mut logs = Vec::new();
    for vi in 0..consensus.views.len() {
        let (img, image) = consensus_image(consensus, vi, images, model.encoding())?;
        let s = image.size();
        let prepared = model.prepare(&image, run.resolution, run.batch)?;
        let device = prepared.condition.device();
        let all = view_targets(consensus, vi, &prepared.grid, device)?;
        let shape = noise_shape(model, prepared.grid.latent);
        let drawn = [run
            .scaled(noise.draw(&img.name, model.noise_draws(members), &shape)?)
            .to_device(device)];
        // Every member is guided by the view's targets, beside its own copy of the photo.
        let condition = prepared
            .condition
            .repeat_interleave_self_int(members as i64, 0, None);
        let mut passes = Vec::new();
        for pass in &run.passes {
            // In the model's precision, as the unguided pass has it.
            let x_t = pass.start(&drawn).to_kind(model.precision());
            let latent = match pass.guided_by() {
                Some(modalities) => {
                    let targets: Vec<Vec<_>> = (0..members)
                        .map(|_| {
                            modalities
                                .iter()
                                .map(|m| all[m.index()].shallow_clone())
                                .collect()
                        })
                        .collect();
                    let guided = Guided::new(model, &condition, pass);
                    let (latent, log) =
                        guided_sample(&guided, &run.scheduler, &x_t, &targets, cfg)?;
                    passes.push(GuidedPass {
                        label: pass.label.into(),
                        log,
                    });
                    latent.detach()
                }
                None => {
                    tch::no_grad(|| model.sample(&prepared, &x_t, pass, &run.scheduler, run.batch))?
                }
            };
            let per_view = tch::no_grad(|| {
                model.maps(&latent, pass, &prepared, members, (s[2], s[3]), run.batch)
            })?;
            maps.push_views(pass, per_view);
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
    Ok((maps.into_output(views, &run.outputs()), logs))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_move_to_the_processing_grid_through_the_image() {
        // Predictions at 64 x 48 of a 128 x 96 image; processed at 32 x 24 (+ padding).
        let pred = ViewGrid::whole_image("v", 128, 96, 64, 48);
        let grid = |resized, margin| ProcessingGrid {
            resized,
            margin,
            padding: (0, 0),
            latent: resized,
        };
        let m = to_processing(&pred, &grid((24, 32), 0));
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
        // The pixel model's margin of 4 moves the image 4 pixels right and down its grid.
        let (u, v) = to_processing(&pred, &grid((24, 32), 4)).apply(63.0, 47.0);
        assert!(
            (u - 35.25).abs() < 1e-12 && (v - 27.25).abs() < 1e-12,
            "{u} {v}"
        );
        // RGB<->X floors each side on its own: a 22 wide, 30 high image (predicted at its size)
        // at 32 is processed at 22 x 32 (width 23 floored to 22): y scales by 32 / 30, x not at
        // all, so p_y = (v + 0.5) * 32 / 30 - 0.5.
        let pred = ViewGrid::whole_image("w", 22, 30, 22, 30);
        let (u, v) = to_processing(&pred, &grid((32, 22), 0)).apply(5.0, 29.0);
        assert!(
            (u - 5.0).abs() < 1e-12 && (v - (29.5 * 32.0 / 30.0 - 0.5)).abs() < 1e-12,
            "{u} {v}"
        );
    }
}
