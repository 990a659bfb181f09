//! RGB<->X (Zeng et al., "RGB<->X: Image decomposition and synthesis using material- and
//! lighting-aware diffusion models"; model `zheng95z/rgb-to-x`), as its `rgb2x` pipeline and
//! demo run it: one text-conditioned pass per intrinsic channel (AOV), a Stable Diffusion 2.1
//! UNet fed `cat([x_t, image_latent])`, DDIM with zero-SNR trailing timesteps, VAE decoding.

use std::path::{Path, PathBuf};

use geoid_core::predictions::Modality;
use geoid_core::predictors::PredictorKind;
use serde::Deserialize;
use tch::{Device, Kind, Tensor};

use super::components::{self, Loaded};
use crate::device::Precision;
use crate::error::{Error, Result};
use crate::hub::{ModelFiles, Need};
use crate::models::unet::UNet2DConditionModel;
use crate::models::vae::AutoencoderKL;
use crate::processing::{check_images, resize_antialias, ProcessingGrid};
use crate::schedulers::{DdimConfig, DdimScheduler, TimestepSpacing};
use crate::text::prompts::prompt_embeddings;
use crate::text::tokenizer::{ClipTokenizer, SETTINGS_FILES};

/// DDIM steps of the paper's RGB<->X runs (and the demo's default).
pub const PAPER_STEPS: usize = PredictorKind::RgbX.paper_steps();
/// The pipeline class the model's `model_index.json` names.
const PIPELINE_CLASS: &str = "StableDiffusionAOVMatEstPipeline";

/// One intrinsic channel RGB<->X predicts, each from its own prompt.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Aov {
    /// Diffuse base colour, linear RGB.
    Albedo,
    /// Camera-space normal, encoded in [0, 1].
    Normal,
    /// Roughness.
    Roughness,
    /// Metallicity.
    Metallic,
    /// Diffuse irradiance, linear RGB.
    Irradiance,
}

impl Aov {
    /// All of them, in the order the demo runs them (also the order of per-view noise).
    pub const ALL: [Aov; 5] = [
        Aov::Albedo,
        Aov::Normal,
        Aov::Roughness,
        Aov::Metallic,
        Aov::Irradiance,
    ];

    /// The name used for files and options.
    pub fn name(self) -> &'static str {
        match self {
            Aov::Albedo => "albedo",
            Aov::Normal => "normal",
            Aov::Roughness => "roughness",
            Aov::Metallic => "metallic",
            Aov::Irradiance => "irradiance",
        }
    }

    /// The exact prompt the model was trained with.
    pub fn prompt(self) -> &'static str {
        match self {
            Aov::Albedo => "Albedo (diffuse basecolor)",
            Aov::Normal => "Camera-space Normal",
            Aov::Roughness => "Roughness",
            Aov::Metallic => "Metallicness",
            Aov::Irradiance => "Irradiance (diffuse lighting)",
        }
    }

    /// Channels of the map: roughness and metallicity keep the decoded image's first.
    pub fn channels(self) -> i64 {
        match self {
            Aov::Roughness | Aov::Metallic => 1,
            _ => 3,
        }
    }

    /// The consensus modality it predicts, if any (normal and irradiance have none).
    pub fn modality(self) -> Option<Modality> {
        match self {
            Aov::Albedo => Some(Modality::Albedo),
            Aov::Roughness => Some(Modality::Roughness),
            Aov::Metallic => Some(Modality::Metallic),
            Aov::Normal | Aov::Irradiance => None,
        }
    }

    /// Position in [`Aov::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Reads a comma-separated list (`albedo,roughness,metallic`; `metallicity` is accepted),
    /// without repeats, in [`Aov::ALL`] order.
    pub fn parse_list(list: &str) -> Result<Vec<Aov>> {
        let mut out = Vec::new();
        for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let aov = match item.to_ascii_lowercase().as_str() {
                "albedo" => Aov::Albedo,
                "normal" => Aov::Normal,
                "roughness" => Aov::Roughness,
                "metallic" | "metallicity" => Aov::Metallic,
                "irradiance" => Aov::Irradiance,
                other => {
                    return Err(Error::Input(format!(
                        "unknown modality '{other}': RGB<->X predicts albedo, normal, roughness, metallic and irradiance"
                    )))
                }
            };
            if !out.contains(&aov) {
                out.push(aov);
            }
        }
        if out.is_empty() {
            return Err(Error::Input("no modality asked for".into()));
        }
        out.sort();
        Ok(out)
    }
}

#[derive(Debug, Deserialize)]
struct ModelIndex {
    #[serde(rename = "_class_name", default)]
    class_name: String,
    #[serde(default)]
    text_encoder: Option<serde_json::Value>,
}

/// A loaded RGB<->X model.
#[derive(Debug)]
pub struct RgbX {
    unet: Loaded<UNet2DConditionModel>,
    vae: Loaded<AutoencoderKL>,
    scheduler: DdimConfig,
    /// Prompt embeddings [1, 77, D] in [`Aov::ALL`] order, in the model's precision.
    prompts: Vec<Tensor>,
    /// Where the model was loaded from.
    pub root: PathBuf,
    device: Device,
    kind: Kind,
}

/// The files an RGB<->X folder must have.
pub fn needed_files(variant: Option<&str>) -> ModelFiles {
    let mut files = components::sd_pipeline_files(variant);
    // Its padding token ("!", not CLIP's default) is in the tokenizer's settings: one of the
    // two files must be there, and both are fetched.
    let settings: Vec<String> = SETTINGS_FILES
        .iter()
        .map(|f| format!("tokenizer/{f}"))
        .collect();
    files.optional.retain(|f| !settings.contains(f));
    files.required.push(Need::any(settings.clone()));
    files.optional.extend(settings);
    files
}

/// The DDIM the demo builds from the stored scheduler config: whatever scheduler class it
/// names, with zero terminal SNR and trailing timesteps forced on.
pub fn scheduler_config(path: &Path) -> Result<DdimConfig> {
    let mut cfg = DdimConfig::from_any_scheduler_file(path)?;
    cfg.rescale_betas_zero_snr = true;
    cfg.timestep_spacing = TimestepSpacing::Trailing;
    Ok(cfg)
}

impl RgbX {
    /// Loads the model folder `root` (diffusers layout) onto `device` at `precision`; the five
    /// prompt embeddings come from the cache next to the text encoder or are computed once.
    pub fn load(
        root: &Path,
        device: Device,
        precision: Precision,
        variant: Option<&str>,
    ) -> Result<Self> {
        let index_path = root.join("model_index.json");
        let index: ModelIndex = crate::config::read_config(&index_path)?;
        if index.class_name == "MarigoldIntrinsicsPipeline" {
            return Err(Error::format(
                &index_path,
                "is a Marigold model; use --model marigold-iid-appearance for it",
            ));
        }
        if index.class_name != PIPELINE_CLASS {
            tracing::warn!(
                "{}: pipeline class '{}', not {PIPELINE_CLASS}; running it as RGB<->X",
                index_path.display(),
                index.class_name
            );
        }
        components::check_text_encoder(&index_path, index.text_encoder.as_ref())?;
        let unet = components::unet(&root.join("unet"), variant, device, precision)?;
        let vae = components::vae(&root.join("vae"), variant, device, precision)?;
        let lc = vae.model.config.latent_channels;
        let cfg = &unet.model.config;
        if cfg.in_channels != 2 * lc || cfg.out_channels != lc {
            return Err(Error::format(
                &root.join("unet").join("config.json"),
                format!(
                    "UNet {} -> {} channels; RGB<->X with a {lc}-channel VAE needs {} -> {lc} (noise and image latent in, one AOV out)",
                    cfg.in_channels,
                    cfg.out_channels,
                    2 * lc
                ),
            ));
        }
        let scheduler = scheduler_config(&root.join("scheduler").join("scheduler_config.json"))?;
        let tokenizer_dir = root.join("tokenizer");
        if !SETTINGS_FILES
            .iter()
            .any(|f| tokenizer_dir.join(f).is_file())
        {
            return Err(Error::format(
                &tokenizer_dir.join(SETTINGS_FILES[1]),
                "missing, and tokenizer_config.json too: RGB<->X pads its prompts with the token they name (\"!\", Stable Diffusion 2's), and CLIP's default would change every embedding; copy them from zheng95z/rgb-to-x",
            ));
        }
        let tokenizer = ClipTokenizer::from_dir(&root.join("tokenizer"))?;
        let labelled: Vec<(&str, Vec<i64>)> = Aov::ALL
            .iter()
            .map(|a| (a.name(), tokenizer.encode_padded(a.prompt())))
            .collect();
        let prompts = prompt_embeddings(root, variant, &labelled)?
            .into_iter()
            .map(|t| t.to_device(device).to_kind(precision.kind()))
            .collect();
        Ok(Self {
            unet,
            vae,
            scheduler,
            prompts,
            root: root.to_path_buf(),
            device,
            kind: precision.kind(),
        })
    }

    /// The full-size architecture (the SD 2.1 UNet with 8 input channels, the SD2 VAE, the
    /// demo's scheduler) with random weights and random prompt embeddings: for benchmarks.
    pub fn random(device: Device, precision: Precision) -> Result<Self> {
        let (unet, vae) = components::random_pair(
            device,
            precision,
            &crate::models::unet::UNetConfig::rgb_to_x(),
        )?;
        Ok(Self {
            unet,
            vae,
            // SD 2.1's stored DDIM config with the demo's overrides is Marigold v1.1's.
            scheduler: DdimConfig::marigold(),
            prompts: Aov::ALL
                .iter()
                .map(|_| Tensor::randn([1, 77, 1024], (precision.kind(), device)))
                .collect(),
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

    /// Latent channels of one AOV.
    pub fn latent_channels(&self) -> i64 {
        self.vae.model.config.latent_channels
    }

    /// The processing grid of an H x W image at `resolution` (0: the input size), as the demo
    /// sizes it: the longer side becomes `resolution`, the shorter `int(resolution / ratio)`
    /// (or `* ratio`) in floating point, and both are floored to a multiple of the VAE factor.
    /// The image is resized to it, never padded.
    pub fn grid(&self, h: i64, w: i64, resolution: i64) -> Result<ProcessingGrid> {
        let (rh, rw) = if resolution > 0 {
            let ratio = h as f64 / w as f64;
            if h > w {
                (resolution, (resolution as f64 / ratio) as i64)
            } else {
                ((resolution as f64 * ratio) as i64, resolution)
            }
        } else {
            (h, w)
        };
        let f = self.latent_factor();
        let resized = (rh / f * f, rw / f * f);
        if resized.0 == 0 || resized.1 == 0 {
            return Err(Error::Input(format!(
                "a {w} x {h} image has a side under {f} px at processing resolution {resolution}; use a larger --resolution"
            )));
        }
        Ok(ProcessingGrid {
            resized,
            margin: 0,
            padding: (0, 0),
            latent: (resized.0 / f, resized.1 / f),
        })
    }

    /// Image latents [N, 4, h, w] of linear photos `images` [N, 3, H, W] in [0, 1] (the demo
    /// decodes LDR photos with x^2.2, see [`crate::io::PhotoEncoding`]): resized to the
    /// processing grid (bilinear, antialiased), brought to [-1, 1], VAE mean x scaling factor.
    pub fn image_latents(
        &self,
        images: &Tensor,
        resolution: i64,
    ) -> Result<(Tensor, ProcessingGrid)> {
        let (_, h, w) = check_images(images)?;
        let grid = self.grid(h, w, resolution)?;
        let linear = images.to_device(self.device).to_kind(Kind::Float);
        let linear = if grid.resized != (h, w) {
            resize_antialias(&linear, grid.resized.0, grid.resized.1)?
        } else {
            linear
        };
        let x = (linear * 2.0 - 1.0).to_kind(self.kind);
        let scale = self.vae.model.config.scaling_factor;
        let latents = tch::no_grad(|| self.vae.model.encode_mean(&x) * scale);
        Ok((latents, grid))
    }

    /// A fresh scheduler set to `steps` steps.
    pub fn scheduler(&self, steps: usize) -> Result<DdimScheduler> {
        DdimScheduler::with_steps(self.scheduler.clone(), steps)
    }

    /// The UNet's output for the AOV latent `x` [B, 4, h, w] beside `image_latent` at `t`,
    /// conditioned on `aov`'s prompt. Records gradients when the caller's context does.
    pub fn unet_output(&self, image_latent: &Tensor, x: &Tensor, t: i64, aov: Aov) -> Tensor {
        self.unet.model.forward_concat(
            &[&x.to_kind(self.kind), image_latent],
            &Tensor::from(t),
            &self.prompts[aov.index()],
        )
    }

    /// The map of `aov` decoded from latents [B, 4, h, w]: VAE decode of z / scaling factor,
    /// (x / 2 + 0.5) clamped to [0, 1], the first channel for roughness and metallicity;
    /// [B, C, H, W] f32 on the processing grid, linear. Differentiable in `x`.
    pub fn decode(&self, x: &Tensor, aov: Aov) -> Tensor {
        let img = self
            .vae
            .model
            .decode(&(x.to_kind(self.kind) / self.vae.model.config.scaling_factor));
        let img = (img / 2.0 + 0.5).clamp(0.0, 1.0).to_kind(Kind::Float);
        if aov.channels() == 1 {
            img.narrow(1, 0, 1)
        } else {
            img
        }
    }

    /// One unguided pass of `aov` for the image latents [B, 4, h, w] from `noise` (same shape;
    /// DDIM's initial noise scale is 1).
    pub fn sample(
        &self,
        image_latent: &Tensor,
        noise: &Tensor,
        aov: Aov,
        scheduler: &DdimScheduler,
    ) -> Result<Tensor> {
        if noise.size() != image_latent.size() {
            return Err(Error::Input(format!(
                "initial noise has shape {:?}; the image latents are {:?}",
                noise.size(),
                image_latent.size()
            )));
        }
        tch::no_grad(|| {
            let mut x = noise.to_device(self.device).to_kind(self.kind);
            for &t in &scheduler.timesteps {
                let out = self.unet_output(image_latent, &x, t, aov);
                x = scheduler.step(&out, t, &x)?;
            }
            Ok(x)
        })
    }

    /// Maps [B, C, H', W'] on the processing grid back to the photo's (h, w), on the CPU.
    pub fn finish(&self, map: &Tensor, (h, w): (i64, i64)) -> Result<Tensor> {
        let s = map.size();
        let map = if (s[2], s[3]) != (h, w) {
            resize_antialias(map, h, w)?
        } else {
            map.shallow_clone()
        };
        Ok(map.to_device(Device::Cpu))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modality_lists_are_read_in_a_fixed_order_without_repeats() {
        assert_eq!(
            Aov::parse_list("metallicity, albedo,roughness,albedo").unwrap(),
            [Aov::Albedo, Aov::Roughness, Aov::Metallic]
        );
        let msg = Aov::parse_list("albedo,depth").unwrap_err().to_string();
        assert!(msg.contains("'depth'"), "{msg}");
        assert!(Aov::parse_list(" , ").is_err());
        assert_eq!(Aov::Metallic.index(), 3);
        assert_eq!((Aov::Roughness.channels(), Aov::Normal.channels()), (1, 3));
    }
}
