//! The predictor of `geoid bench consistency --model` ([`geoid_method::bench`] scores what
//! this runs): geoid's predictors behind the benchmark's [`SceneModel`].

use std::time::Instant;

use anyhow::{Context, Result};
use geoid_core::consensus::Consensus;
use geoid_core::guidance::gain;
use geoid_core::map::Map;
use geoid_core::predictions::{Modality, Predictions};
use geoid_core::scene::Scene;
use geoid_method::bench::{ModelBench, SceneModel};
use geoid_method::progress::Progress;

use crate::guidance::Guidance as _;
use geoid_models::device::{parse_device, Precision};
use geoid_models::guidance::GuidanceConfig;
use geoid_models::predict::{list_images, InputImage, NoiseSource};
use geoid_models::predictor::{Checkpoint, Predictor, PredictorOptions};
use serde::Serialize;

/// The benchmark's [`geoid_method::bench::LoadModel`]: the predictor of `m` for the scene's
/// photos.
pub fn load(m: &ModelBench, scene: &Scene) -> Result<Box<dyn SceneModel>> {
    Ok(Box::new(Runner::load(m, scene)?))
}

/// The settings of a predictor run by the benchmark.
#[derive(Serialize)]
struct ModelRun {
    model: &'static str,
    weights: String,
    steps: usize,
    resolution: i64,
    noise_seed: u64,
    ensemble: usize,
    noise_scale: f64,
    optimizer: String,
    lr: f64,
    guide_from: f64,
    grad_through_unet: bool,
    align_gain: bool,
    seconds_unguided: f64,
    seconds_guided: f64,
    guided_views: usize,
}

/// A predictor run by `geoid bench consistency --model`.
struct Runner {
    model: Predictor,
    weights: String,
    images: Vec<InputImage>,
    opts: PredictorOptions,
    guidance: GuidanceConfig,
    /// The unguided albedo of every scene view, kept when the guided pass aligns gains.
    align_gain: Option<Vec<Map>>,
    noise_seed: u64,
    seconds_guided: f64,
    guided_views: usize,
}

impl Runner {
    /// Loads `model` with the benchmark's settings and finds the scene's photos.
    fn load(a: &ModelBench, scene: &Scene) -> Result<Self> {
        let kind = a.kind;
        let device = parse_device(&a.device)?;
        let root = kind.model_root(a.weights.as_deref(), None)?;
        let predictor = Predictor::load(kind, &root, device, Precision::F32, None)?;
        let listed = list_images(&scene.dir.join("images"))?;
        let images = scene
            .views
            .iter()
            .map(|v| {
                listed
                    .iter()
                    .find(|i| i.name == v.name)
                    .cloned()
                    .with_context(|| format!("the scene has no image of view {}", v.name))
            })
            .collect::<Result<Vec<_>>>()?;
        crate::predictor::check_noise_scale(a.noise_scale)?;
        let steps = a.steps.unwrap_or(kind.paper_steps());
        let opts = PredictorOptions {
            steps: Some(steps),
            resolution: Some(a.resolution.unwrap_or(kind.paper_resolution())),
            ensemble: a.ensemble,
            noise_scale: a.noise_scale,
            batch_size: 1,
            aovs: Vec::new(),
        };
        Ok(Self {
            model: predictor,
            weights: a
                .weights
                .clone()
                .unwrap_or_else(|| kind.hub_id().unwrap_or("embedded").to_string()),
            images,
            opts,
            guidance: a.guide.config(kind, steps)?,
            align_gain: a.guide.align_gain.then(Vec::new),
            noise_seed: a.noise_seed,
            seconds_guided: 0.0,
            guided_views: 0,
        })
    }
}

impl SceneModel for Runner {
    fn name(&self) -> String {
        self.model.kind().name().to_string()
    }

    fn predict(&mut self, scene: &Scene, progress: &mut dyn Progress) -> Result<Predictions> {
        let mut noise = NoiseSource::Seeded(self.noise_seed);
        progress.start("unguided pass", Some(self.images.len()));
        let out = self
            .model
            .predict(&self.images, &self.opts, &mut noise, |name| {
                progress.step(name)
            })?;
        progress.finish();
        let p = out.predictions.matched_to(&scene.views, &scene.dir)?;
        if let Some(kept) = &mut self.align_gain {
            *kept = p
                .get(Modality::Albedo)
                .context("--align-gain needs a predictor of albedo")?
                .to_vec();
        }
        Ok(p)
    }

    fn guide(&mut self, c: &Consensus, idx: &[usize]) -> Result<Predictions> {
        let t = Instant::now();
        let mut noise = NoiseSource::Seeded(self.noise_seed);
        let images: Vec<InputImage> = idx.iter().map(|&i| self.images[i].clone()).collect();
        let aligned = self.align_gain.as_ref().map(|albedo| {
            let mut c = c.clone();
            let views: Vec<&Map> = idx.iter().map(|&i| &albedo[i]).collect();
            let gains = gain::align_targets(&mut c, &views);
            (c, gains)
        });
        let c = aligned.as_ref().map_or(c, |(c, _)| c);
        let (mut out, _) =
            self.model
                .guide(&images, c, &self.opts, &self.guidance, &mut noise, |_| {})?;
        if let Some((_, gains)) = &aligned {
            gain::restore(&mut out.predictions, gains);
        }
        self.seconds_guided += t.elapsed().as_secs_f64();
        self.guided_views += idx.len();
        Ok(out.predictions)
    }

    fn report(&self, seconds_unguided: f64) -> serde_json::Value {
        let run = ModelRun {
            model: self.model.kind().name(),
            weights: self.weights.clone(),
            steps: self.opts.steps.unwrap_or_default(),
            resolution: self.opts.resolution.unwrap_or_default(),
            noise_seed: self.noise_seed,
            ensemble: self.opts.ensemble,
            noise_scale: self.model.noise_scale(&self.opts),
            optimizer: format!("{:?}", self.guidance.optimizer),
            lr: self.guidance.lr,
            guide_from: self.guidance.guide_from,
            grad_through_unet: self.guidance.grad_through_unet,
            align_gain: self.align_gain.is_some(),
            seconds_unguided,
            seconds_guided: self.seconds_guided,
            guided_views: self.guided_views,
        };
        serde_json::to_value(run).unwrap_or_default()
    }
}
