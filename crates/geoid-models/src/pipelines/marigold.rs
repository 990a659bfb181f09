//! Marigold IID Appearance (Ke et al., "Marigold: Affordable Adaptation of Diffusion-Based
//! Image Generators for Image Analysis"; model `prs-eth/marigold-iid-appearance-v1-1`), as
//! diffusers' `MarigoldIntrinsicsPipeline`: the image latent and an 8-channel prediction latent
//! (albedo, material) go through the UNet for N DDIM steps from noise; each 4-channel half is
//! decoded by the VAE.

use std::path::{Path, PathBuf};

use geoid_core::predictors::MARIGOLD_IID_APPEARANCE;
use serde::Deserialize;
use tch::{Device, Kind, Tensor};

use super::components::{self, Loaded};
use crate::device::Precision;
use crate::error::{Error, Result};
use crate::hub::ModelFiles;
use crate::models::unet::UNet2DConditionModel;
use crate::models::vae::AutoencoderKL;
use crate::processing::{
    check_images, processing_grid, resize_bilinear, to_network_input, ProcessingGrid,
};
use crate::schedulers::{DdimConfig, DdimScheduler};
use crate::text::prompts::empty_prompt_embedding;

/// Marigold stores its material channels as value^(1/2.2); this undoes it.
pub const MATERIAL_GAMMA: f32 = 2.2;

/// Latent channels per target (the VAE's latent width).
const TARGET_CHANNELS: i64 = 4;

/// The fields of `model_index.json` the pipeline reads.
#[derive(Debug, Clone, Deserialize)]
struct ModelIndex {
    #[serde(rename = "_class_name", default)]
    class_name: String,
    #[serde(default)]
    default_denoising_steps: Option<usize>,
    #[serde(default)]
    default_processing_resolution: Option<i64>,
    #[serde(default)]
    target_properties: Option<serde_json::Value>,
    #[serde(default)]
    text_encoder: Option<serde_json::Value>,
}

/// How to run the pipeline; `None` takes the model's own default.
#[derive(Debug, Clone, Default)]
pub struct MarigoldOptions {
    /// DDIM steps (model default: 4).
    pub steps: Option<usize>,
    /// Longer side of the processing grid; 0 processes at the input size (model default: 768).
    pub processing_resolution: Option<i64>,
    /// Predictions per image, combined by the per-pixel median (1: no ensembling).
    pub ensemble: usize,
    /// Images (x members) through the UNet at once.
    pub batch_size: usize,
}

/// The pipeline's result for a batch of N images.
#[derive(Debug)]
pub struct MarigoldOutput {
    /// [N * T, 3, H, W] f32 in [0, 1], image-major (albedo of image 0, material of image 0, ...),
    /// in the model's output spaces (albedo sRGB, material channels value^(1/2.2)).
    pub prediction: Tensor,
    /// Per-pixel MAD over the ensemble, same layout, when the ensemble has several members.
    pub uncertainty: Option<Tensor>,
}

/// A loaded Marigold intrinsics model.
#[derive(Debug)]
pub struct Marigold {
    unet: Loaded<UNet2DConditionModel>,
    vae: Loaded<AutoencoderKL>,
    scheduler: DdimConfig,
    empty_text: Tensor,
    /// Target names in latent order (`albedo`, `material`).
    pub targets: Vec<String>,
    /// The model's default number of DDIM steps.
    pub default_steps: usize,
    /// The model's default processing resolution.
    pub default_resolution: i64,
    /// Where the model was loaded from.
    pub root: PathBuf,
    device: Device,
    kind: Kind,
}

/// The files a Marigold pipeline folder must have.
pub fn needed_files(variant: Option<&str>) -> ModelFiles {
    components::sd_pipeline_files(variant)
}

impl Marigold {
    /// Loads the pipeline folder `root` (diffusers layout) onto `device` at `precision`.
    /// `variant` prefers `*.<variant>.safetensors` weights (e.g. `fp16`).
    pub fn load(
        root: &Path,
        device: Device,
        precision: Precision,
        variant: Option<&str>,
    ) -> Result<Self> {
        let index_path = root.join("model_index.json");
        let index: ModelIndex = crate::config::read_config(&index_path)?;
        if index.class_name != "MarigoldIntrinsicsPipeline" {
            return Err(Error::format(
                &index_path,
                format!(
                    "is a {} folder; this predictor needs a MarigoldIntrinsicsPipeline ({MARIGOLD_IID_APPEARANCE})",
                    if index.class_name.is_empty() { "non-diffusers" } else { &index.class_name }
                ),
            ));
        }
        let targets: Vec<String> = index
            .target_properties
            .as_ref()
            .and_then(|t| t["target_names"].as_array().cloned())
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_else(|| vec!["albedo".into(), "material".into()]);
        if targets != ["albedo", "material"] {
            return Err(Error::format(
                &index_path,
                format!(
                    "predicts {targets:?}; geoid needs the appearance model's [\"albedo\", \"material\"] ({MARIGOLD_IID_APPEARANCE})"
                ),
            ));
        }
        components::check_text_encoder(&index_path, index.text_encoder.as_ref())?;
        let unet = components::unet(&root.join("unet"), variant, device, precision)?;
        let vae = components::vae(&root.join("vae"), variant, device, precision)?;
        let scheduler =
            DdimConfig::from_file(&root.join("scheduler").join("scheduler_config.json"))?;
        let lc = vae.model.config.latent_channels;
        let expect_in = lc * (1 + targets.len() as i64);
        let cfg = &unet.model.config;
        if lc != TARGET_CHANNELS
            || cfg.in_channels != expect_in
            || cfg.out_channels != lc * targets.len() as i64
        {
            return Err(Error::format(
                &root.join("unet").join("config.json"),
                format!(
                    "UNet {} -> {} channels does not fit a {lc}-channel VAE and {} targets (needs {expect_in} -> {})",
                    cfg.in_channels,
                    cfg.out_channels,
                    targets.len(),
                    lc * targets.len() as i64
                ),
            ));
        }
        let empty_text = empty_prompt_embedding(root, variant)?
            .to_device(device)
            .to_kind(precision.kind());
        Ok(Self {
            unet,
            vae,
            scheduler,
            empty_text,
            targets,
            default_steps: index.default_denoising_steps.unwrap_or(4),
            default_resolution: index.default_processing_resolution.unwrap_or(768),
            root: root.to_path_buf(),
            device,
            kind: precision.kind(),
        })
    }

    /// The full-size architecture (Marigold IID Appearance's UNet, the SD2 VAE, its scheduler)
    /// with random weights and a random text embedding: for benchmarks, which need the shapes
    /// and the arithmetic but no checkpoint.
    pub fn random(device: Device, precision: Precision) -> Result<Self> {
        let (unet, vae) = components::random_pair(
            device,
            precision,
            &crate::models::unet::UNetConfig::marigold_iid_appearance(),
        )?;
        Ok(Self {
            unet,
            vae,
            scheduler: DdimConfig::marigold(),
            empty_text: Tensor::randn([1, 2, 1024], (precision.kind(), device)),
            targets: vec!["albedo".into(), "material".into()],
            default_steps: 4,
            default_resolution: 768,
            root: PathBuf::new(),
            device,
            kind: precision.kind(),
        })
    }

    /// The precision the networks run in.
    pub fn kind(&self) -> Kind {
        self.kind
    }

    /// The VAE's downscale factor.
    pub fn latent_factor(&self) -> i64 {
        self.vae.model.config.downscale_factor()
    }

    /// Latent channels of the prediction (targets x 4).
    pub fn prediction_channels(&self) -> i64 {
        TARGET_CHANNELS * self.targets.len() as i64
    }

    /// The processing grid of an H x W image at `resolution` (0: the input size).
    pub fn grid(&self, h: i64, w: i64, resolution: i64) -> Result<ProcessingGrid> {
        let f = self.latent_factor();
        let grid = processing_grid(h, w, resolution, 0, f)?;
        Ok(ProcessingGrid {
            latent: (grid.latent.0 / f, grid.latent.1 / f),
            ..grid
        })
    }

    /// The resolution `opts` asks for, or the model's default.
    pub fn resolution(&self, opts: &MarigoldOptions) -> i64 {
        opts.processing_resolution
            .unwrap_or(self.default_resolution)
    }

    /// Runs the pipeline on `images` [N, 3, H, W] (f32, values in [0, 1]) with initial noise
    /// `noise` [N * E, T * 4, h, w] (image-major: the E members of image 0 first) on the
    /// processing grid's latent size.
    pub fn predict(
        &self,
        images: &Tensor,
        noise: &Tensor,
        opts: &MarigoldOptions,
    ) -> Result<MarigoldOutput> {
        tch::no_grad(|| self.predict_inner(images, noise, opts))
    }

    /// Checks `images` [N, 3, H, W] (values in [0, 1]) and brings them to the processing
    /// grid: [-1, 1], resized (antialiased) so the longer side is `resolution`, padded by
    /// replication to a multiple of the VAE factor. Returns the image latents [N, 4, h, w]
    /// (VAE mean x scaling factor, in batches of `batch`) and the grid.
    pub fn image_latents(
        &self,
        images: &Tensor,
        resolution: i64,
        batch: i64,
    ) -> Result<(Tensor, ProcessingGrid)> {
        let (n, h, w) = check_images(images)?;
        let grid = self.grid(h, w, resolution)?;
        let x = to_network_input(images, self.device, &grid)?.to_kind(self.kind);
        let scale = self.vae.model.config.scaling_factor;
        let batch = batch.max(1);
        let latents = tch::no_grad(|| {
            Tensor::cat(
                &(0..n)
                    .step_by(batch as usize)
                    .map(|i| {
                        self.vae
                            .model
                            .encode_mean(&x.narrow(0, i, batch.min(n - i)))
                            * scale
                    })
                    .collect::<Vec<_>>(),
                0,
            )
        });
        Ok((latents, grid))
    }

    /// A fresh scheduler set to `steps` steps.
    pub fn scheduler(&self, steps: usize) -> Result<DdimScheduler> {
        DdimScheduler::with_steps(self.scheduler.clone(), steps)
    }

    /// The UNet's output for the prediction latent `pred` [B, T*4, h, w] next to `image_latent`
    /// [B, 4, h, w] at timestep `t`, with the empty-prompt conditioning. Records gradients when
    /// the caller's context does.
    pub fn unet_output(&self, image_latent: &Tensor, pred: &Tensor, t: i64) -> Tensor {
        self.unet.model.forward_concat(
            &[image_latent, &pred.to_kind(self.kind)],
            &Tensor::from(t),
            &self.empty_text,
        )
    }

    /// Decodes prediction latents [B, T*4, h, w] to [B * T, 3, H, W] in [0, 1] on the padded
    /// processing grid (albedo sRGB, material value^(1/2.2)), as the reference: VAE decode of
    /// z / scaling factor, clip to [-1, 1], (x + 1) / 2. Differentiable in `pred`.
    pub fn decode(&self, pred: &Tensor) -> Tensor {
        let s = pred.size();
        let t = self.targets.len() as i64;
        let z = pred
            .reshape([s[0] * t, TARGET_CHANNELS, s[2], s[3]])
            .to_kind(self.kind);
        let img = self
            .vae
            .model
            .decode(&(z / self.vae.model.config.scaling_factor));
        ((img.clamp(-1.0, 1.0) + 1.0) / 2.0).to_kind(Kind::Float)
    }

    /// Checks that `noise` has the shape of `n` images x `e` members on `grid`.
    pub fn check_noise(&self, noise: &Tensor, n: i64, e: i64, grid: ProcessingGrid) -> Result<()> {
        let t = self.targets.len() as i64;
        let want = [n * e, t * TARGET_CHANNELS, grid.latent.0, grid.latent.1];
        if noise.size() != want {
            return Err(Error::Input(format!(
                "initial noise has shape {:?}; this batch needs {want:?}",
                noise.size()
            )));
        }
        Ok(())
    }

    /// The sampler from `noise` [B, T*4, h, w] beside `image_latent` [B, 4, h, w], `batch`
    /// at a time: the final prediction latents.
    pub fn denoise(
        &self,
        image_latent: &Tensor,
        noise: &Tensor,
        scheduler: &DdimScheduler,
        batch: i64,
    ) -> Result<Tensor> {
        tch::no_grad(|| {
            let m = noise.size()[0];
            let noise = noise.to_device(self.device).to_kind(self.kind);
            let mut done = Vec::new();
            for i in (0..m).step_by(batch.max(1) as usize) {
                let b = batch.max(1).min(m - i);
                let img_lat = image_latent.narrow(0, i, b);
                let mut pred = noise.narrow(0, i, b);
                for &ts in &scheduler.timesteps {
                    let out = self.unet_output(&img_lat, &pred, ts);
                    pred = scheduler.step(&out, ts, &pred)?;
                }
                done.push(pred);
            }
            Ok(Tensor::cat(&done, 0))
        })
    }

    /// [`Self::decode`] of `latents`, `batch` at a time, without gradients.
    pub fn decode_batched(&self, latents: &Tensor, batch: i64) -> Tensor {
        tch::no_grad(|| {
            let m = latents.size()[0];
            let batch = batch.max(1);
            Tensor::cat(
                &(0..m)
                    .step_by(batch as usize)
                    .map(|i| self.decode(&latents.narrow(0, i, batch.min(m - i))))
                    .collect::<Vec<_>>(),
                0,
            )
        })
    }

    fn predict_inner(
        &self,
        images: &Tensor,
        noise: &Tensor,
        opts: &MarigoldOptions,
    ) -> Result<MarigoldOutput> {
        let size = images.size();
        let (n, h, w) = (
            size.first().copied().unwrap_or(0),
            size.get(2).copied().unwrap_or(0),
            size.get(3).copied().unwrap_or(0),
        );
        let batch = opts.batch_size.max(1) as i64;
        let (image_latent, grid) = self.image_latents(images, self.resolution(opts), batch)?;
        let e = opts.ensemble.max(1) as i64;
        let image_latent = image_latent.repeat_interleave_self_int(e, 0, None);
        self.check_noise(noise, n, e, grid)?;
        let scheduler = self.scheduler(opts.steps.unwrap_or(self.default_steps))?;
        let latents = self.denoise(&image_latent, noise, &scheduler, batch)?;
        let decoded = self.decode_batched(&latents, batch);
        self.finish(decoded, grid, n, e, (h, w))
    }

    /// From decoded maps [N * E * T, 3, H', W'] on the padded grid to the output: crop, median
    /// over the ensemble (with its MAD), resize back to (h, w), on the CPU.
    pub fn finish(
        &self,
        decoded: Tensor,
        grid: ProcessingGrid,
        n: i64,
        e: i64,
        (h, w): (i64, i64),
    ) -> Result<MarigoldOutput> {
        let t = self.targets.len() as i64;
        let prediction = grid.crop(&decoded);
        let (ph, pw) = grid.resized;
        let (prediction, uncertainty) = if e > 1 {
            let members = prediction.reshape([n, e, t, 3, ph, pw]);
            let (median, _) = members.median_dim(1, true);
            let mad = (&members - &median).abs().median_dim(1, false).0;
            (
                median.squeeze_dim(1).reshape([n * t, 3, ph, pw]),
                Some(mad.reshape([n * t, 3, ph, pw])),
            )
        } else {
            (prediction, None)
        };
        let back = |x: Tensor| -> Result<Tensor> {
            let x = if (ph, pw) != (h, w) {
                resize_bilinear(&x, h, w)?
            } else {
                x
            };
            Ok(x.to_device(Device::Cpu))
        };
        Ok(MarigoldOutput {
            prediction: back(prediction)?,
            uncertainty: uncertainty.map(back).transpose()?,
        })
    }
}
