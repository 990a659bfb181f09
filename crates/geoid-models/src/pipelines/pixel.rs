//! geoid's own small intrinsic model: the UNet2DConditionModel of the Marigold port, a few
//! million parameters, in pixel space. The photo (sRGB, [-1, 1]) is concatenated with the
//! 5-channel prediction (albedo sRGB-encoded, roughness, metallicity, all in [-1, 1]); the
//! sampler is Marigold v1.1's (v-prediction, zero terminal SNR, trailing DDIM). With no VAE
//! the decoder is the identity followed by the output transform (clip, (x + 1) / 2, albedo to
//! linear), so the guided sampler runs its decode step through the same
//! [`IntrinsicModel`](crate::predictor::IntrinsicModel) trait
//! as the latent models. Trained on procedural renders (`geoid train`), it is what lets the
//! whole method run and be measured where no checkpoint can be downloaded.

use std::path::{Path, PathBuf};

use geoid_core::predictors::PredictorKind;
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use super::components::{self, Loaded, DIFFUSERS_WEIGHTS};
use crate::config::PerBlock;
use crate::device::Precision;
use crate::error::{Error, Result};
use crate::hub::ModelFiles;
use crate::models::unet::{UNet2DConditionModel, UNetConfig};
use crate::processing::{
    check_images, processing_grid, resize_bilinear, srgb_to_linear, to_network_input,
    ProcessingGrid,
};
use crate::schedulers::{DdimConfig, DdimScheduler};

/// `_class_name` of the model's `model_index.json`.
pub const PIXEL_CLASS: &str = "GeoidPixelIntrinsicsPipeline";

/// DDIM steps by default (the paper's Marigold setting).
pub const DEFAULT_STEPS: usize = PredictorKind::Pixel.paper_steps();

/// Processing resolution by default: the training renders' 96 px.
pub const DEFAULT_RESOLUTION: i64 = PredictorKind::Pixel.paper_resolution();

/// Prediction channels: albedo (3), roughness, metallicity.
pub const PREDICTION_CHANNELS: i64 = 5;

/// Image channels concatenated in front of the prediction.
pub const IMAGE_CHANNELS: i64 = 3;

/// The architecture: three levels (24, 48, 96 channels), one resnet per level, attention only
/// at the coarsest level and in the mid block (a 96 px view is 24 x 24 there), 8 -> 5 channels.
/// The cross-attention sees a constant zero context (there is no text): its keys and values
/// carry nothing, so the blocks act as self-attention + MLP, as in Marigold's empty-prompt use.
pub fn unet_config() -> UNetConfig {
    let s = |x: &str| x.to_string();
    UNetConfig {
        in_channels: IMAGE_CHANNELS + PREDICTION_CHANNELS,
        out_channels: PREDICTION_CHANNELS,
        down_block_types: vec![
            s("DownBlock2D"),
            s("DownBlock2D"),
            s("CrossAttnDownBlock2D"),
        ],
        up_block_types: vec![s("CrossAttnUpBlock2D"), s("UpBlock2D"), s("UpBlock2D")],
        block_out_channels: vec![24, 48, 96],
        layers_per_block: PerBlock::All(1),
        norm_num_groups: 8,
        cross_attention_dim: PerBlock::All(CONTEXT_DIM),
        attention_head_dim: PerBlock::All(4),
        use_linear_projection: true,
        ..UNetConfig::default()
    }
}

/// Width of the (zero) cross-attention context.
pub const CONTEXT_DIM: i64 = 16;

/// The fields of `model_index.json` the pipeline reads and `geoid train` writes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PixelIndex {
    /// [`PIXEL_CLASS`].
    #[serde(rename = "_class_name")]
    pub class_name: String,
    /// DDIM steps by default.
    pub default_denoising_steps: usize,
    /// Longer side of the processing grid by default (the training renders' scale).
    pub default_processing_resolution: i64,
    /// Factor on the initial noise by default (absent: 1). A small model's samples scatter
    /// widely about its mean prediction, which is the more accurate map; a scale below 1
    /// draws them nearer to it while keeping every step for guidance to act on.
    #[serde(default = "unit_noise_scale")]
    pub default_noise_scale: f64,
    /// An edge-aware smoothing of the final maps, guided by the photo (absent: none). One
    /// sample of a small model carries per-pixel colour noise that the truth does not have;
    /// the guided filter averages it away within the regions the photo shows as one surface
    /// and keeps the edges the photo has.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_filter: Option<GuidedFilter>,
}

fn unit_noise_scale() -> f64 {
    1.0
}

/// The guided filter of He, Sun and Tang (ECCV 2010) with the photo's grey level as the
/// guide: per window of `(2 radius + 1)^2` processing pixels, each output channel is the
/// linear function of the guide that best fits it, regularised by `eps` (on the guide's
/// [-1, 1] scale: windows whose guide varies by less than about sqrt(eps) are flattened).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GuidedFilter {
    /// Half the window's side, in processing pixels.
    pub radius: i64,
    /// The regulariser on the guide's variance.
    pub eps: f64,
    /// Half the window's side for the albedo's chroma (its channels less their mean), when
    /// it differs (absent: `radius`). A small model's colour noise comes in blotches a few
    /// pixels wide, wider than the window that keeps the grey level's detail; the true
    /// albedo's colour varies less within a surface than its brightness does.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chroma_radius: Option<i64>,
}

impl GuidedFilter {
    /// `x` [B, C, H, W] filtered with `guide` [B, 3, H, W] (its channel mean as the grey
    /// level); with a [`GuidedFilter::chroma_radius`], channels 0..3 are the albedo.
    pub fn apply(&self, x: &Tensor, guide: &Tensor) -> Tensor {
        let x = x.to_kind(Kind::Float);
        let g = guide.to_kind(Kind::Float).mean_dim(1, true, Kind::Float);
        let channels = x.size()[1];
        match self.chroma_radius {
            Some(rc) if channels >= 3 => {
                // The filter is linear in `x` for a fixed guide, so brightness and chroma
                // filtered apart sum to the whole filtered at one radius when rc = radius.
                let albedo = x.narrow(1, 0, 3);
                let grey = albedo.mean_dim(1, true, Kind::Float);
                let chroma = &albedo - &grey;
                // The grey level and the other channels at the radius, in one filtering.
                let rest = x.narrow(1, 3, channels - 3);
                let at_radius = self.filter(self.radius, &Tensor::cat(&[&grey, &rest], 1), &g);
                let albedo = at_radius.narrow(1, 0, 1) + self.filter(rc, &chroma, &g);
                Tensor::cat(&[albedo, at_radius.narrow(1, 1, channels - 3)], 1)
            }
            _ => self.filter(self.radius, &x, &g),
        }
    }

    fn filter(&self, radius: i64, x: &Tensor, g: &Tensor) -> Tensor {
        let k = 2 * radius + 1;
        let mean = |t: &Tensor| t.avg_pool2d([k, k], [1, 1], [radius, radius], false, false, None);
        let (mean_g, mean_x) = (mean(g), mean(x));
        let var_g = mean(&(g * g)) - &mean_g * &mean_g;
        let cov = mean(&(g * x)) - &mean_g * &mean_x;
        let a = cov / (var_g + self.eps);
        let b = &mean_x - &a * &mean_g;
        mean(&a) * g + mean(&b)
    }

    fn check(&self, path: &Path) -> Result<()> {
        let radius_ok = |r: i64| (1..=16).contains(&r);
        let valid = radius_ok(self.radius)
            && self.chroma_radius.is_none_or(radius_ok)
            && self.eps.is_finite()
            && self.eps > 0.0;
        if !valid {
            return Err(Error::format(
                path,
                format!(
                    "output_filter {{radius {}, eps {}, chroma_radius {:?}}}: each radius must be 1 to 16 processing pixels and eps a positive number",
                    self.radius, self.eps, self.chroma_radius
                ),
            ));
        }
        Ok(())
    }
}

/// A loaded pixel-space intrinsic model.
#[derive(Debug)]
pub struct PixelIid {
    unet: Loaded<UNet2DConditionModel>,
    scheduler: DdimConfig,
    context: Tensor,
    /// The model's default number of DDIM steps.
    pub default_steps: usize,
    /// The model's default processing resolution.
    pub default_resolution: i64,
    /// The model's default factor on the initial noise.
    pub default_noise_scale: f64,
    /// Its smoothing of the final maps, if any.
    pub output_filter: Option<GuidedFilter>,
    /// Where it was loaded from.
    pub root: PathBuf,
    device: Device,
    kind: Kind,
}

/// The files the model folder must have.
pub fn needed_files() -> ModelFiles {
    components::needed_files(
        &[
            ("unet", "config.json", DIFFUSERS_WEIGHTS),
            ("scheduler", "scheduler_config.json", ""),
        ],
        None,
    )
}

/// The zero context [1, 1, dim] of the cross-attention.
pub fn zero_context(dim: i64, device: Device, kind: Kind) -> Tensor {
    Tensor::zeros([1, 1, dim], (kind, device))
}

/// Pixels of the processing grid replicated around the photo and cut off the prediction. The
/// model denoises the outermost row and column of its grid badly: after ten steps they are
/// saturated colour noise, a frame one processing pixel wide around every output (4 px of a
/// 384 px map processed at 96 px). With the photo's edges repeated outwards that frame falls
/// outside the image; it costs a fifth more pixels per step at 96 x 72.
pub const EDGE_MARGIN: i64 = 4;

/// Resizing factor the UNet needs (2 per downsampler).
pub fn size_factor(cfg: &UNetConfig) -> i64 {
    1 << (cfg.block_out_channels.len() as i64 - 1)
}

impl PixelIid {
    /// Loads the folder `root` (`model_index.json`, `unet/`, `scheduler/`).
    pub fn load(root: &Path, device: Device, precision: Precision) -> Result<Self> {
        let index_path = root.join("model_index.json");
        let raw: serde_json::Value = crate::config::read_json(&index_path)?;
        let class = raw["_class_name"].as_str().unwrap_or("");
        if class != PIXEL_CLASS {
            return Err(Error::format(
                &index_path,
                format!(
                    "is a {} folder; --model pixel needs a {PIXEL_CLASS} (what `geoid train` writes)",
                    if class.is_empty() { "non-diffusers" } else { class }
                ),
            ));
        }
        let index: PixelIndex = crate::config::parse_config(&index_path, raw)?;
        if !(index.default_noise_scale.is_finite() && index.default_noise_scale > 0.0) {
            return Err(Error::format(
                &index_path,
                format!(
                    "default_noise_scale {}: the factor on the initial noise must be a positive number (1 samples as trained)",
                    index.default_noise_scale
                ),
            ));
        }
        if let Some(f) = &index.output_filter {
            f.check(&index_path)?;
        }
        let unet = components::unet(&root.join("unet"), None, device, precision)?;
        let cfg = &unet.model.config;
        if cfg.in_channels != IMAGE_CHANNELS + PREDICTION_CHANNELS
            || cfg.out_channels != PREDICTION_CHANNELS
        {
            return Err(Error::format(
                &root.join("unet").join("config.json"),
                format!(
                    "UNet {} -> {} channels; the pixel model needs {} -> {PREDICTION_CHANNELS} (image + albedo, roughness, metallicity)",
                    cfg.in_channels,
                    cfg.out_channels,
                    IMAGE_CHANNELS + PREDICTION_CHANNELS
                ),
            ));
        }
        let dim =
            cfg.cross_attention_dim
                .get(0, cfg.block_out_channels.len(), "cross_attention_dim")?;
        let scheduler =
            DdimConfig::from_file(&root.join("scheduler").join("scheduler_config.json"))?;
        Ok(Self {
            unet,
            scheduler,
            context: zero_context(dim, device, precision.kind()),
            default_steps: index.default_denoising_steps,
            default_resolution: index.default_processing_resolution,
            default_noise_scale: index.default_noise_scale,
            output_filter: index.output_filter,
            root: root.to_path_buf(),
            device,
            kind: precision.kind(),
        })
    }

    /// The precision the UNet runs in.
    pub fn kind(&self) -> Kind {
        self.kind
    }

    /// The device it runs on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// The processing grid of an H x W image at `resolution` (0: the input size), with the
    /// [`EDGE_MARGIN`]. Without a VAE the prediction is as large as the padded image.
    pub fn grid(&self, h: i64, w: i64, resolution: i64) -> Result<ProcessingGrid> {
        processing_grid(
            h,
            w,
            resolution,
            EDGE_MARGIN,
            size_factor(&self.unet.model.config),
        )
    }

    /// `images` [N, 3, H, W] in [0, 1] (sRGB) on the processing grid: [-1, 1], resized
    /// (antialiased) so the longer side is `resolution`, framed by the margin and padded, both
    /// by replication.
    pub fn image_input(
        &self,
        images: &Tensor,
        resolution: i64,
    ) -> Result<(Tensor, ProcessingGrid)> {
        let (_, h, w) = check_images(images)?;
        let grid = self.grid(h, w, resolution)?;
        let x = to_network_input(images, self.device, &grid)?;
        Ok((x.to_kind(self.kind), grid))
    }

    /// A fresh scheduler set to `steps` steps.
    pub fn scheduler(&self, steps: usize) -> Result<DdimScheduler> {
        DdimScheduler::with_steps(self.scheduler.clone(), steps)
    }

    /// The UNet's output (v) for the prediction `x` [B, 5, H, W] next to `image` [B, 3, H, W].
    pub fn unet_output(&self, image: &Tensor, x: &Tensor, t: i64) -> Tensor {
        self.unet.model.forward_concat(
            &[image, &x.to_kind(self.kind)],
            &Tensor::from(t),
            &self.context,
        )
    }

    /// The output transform: [B, 5, H, W] in [0, 1] (albedo still sRGB-encoded).
    /// Differentiable.
    pub fn decode(&self, x: &Tensor) -> Tensor {
        output_transform(x)
    }

    /// The full sampler from `noise` [B, 5, H, W] next to `image`.
    pub fn sample(
        &self,
        image: &Tensor,
        noise: &Tensor,
        scheduler: &DdimScheduler,
    ) -> Result<Tensor> {
        tch::no_grad(|| {
            let mut x = noise.to_device(self.device).to_kind(self.kind);
            for &t in &scheduler.timesteps {
                let out = self.unet_output(image, &x, t);
                x = scheduler.step(&out, t, &x)?;
            }
            Ok(x)
        })
    }

    /// Decoded maps [B, 5, H', W'] on the padded grid -> [B, 5, h, w] on the image's own
    /// grid, on the CPU.
    pub fn finish(
        &self,
        decoded: &Tensor,
        grid: ProcessingGrid,
        (h, w): (i64, i64),
    ) -> Result<Tensor> {
        let x = grid.crop(decoded);
        let x = if grid.resized != (h, w) {
            resize_bilinear(&x, h, w)?
        } else {
            x
        };
        Ok(x.to_device(Device::Cpu))
    }
}

/// The trained model shipped inside the binary (`models/geoid-pixel-iid` in the repository,
/// written by `geoid train`), as (path in the folder, bytes).
const EMBEDDED: [(&str, &[u8]); 3] = [
    (
        "model_index.json",
        include_bytes!("../../../../models/geoid-pixel-iid/model_index.json"),
    ),
    (
        "unet/config.json",
        include_bytes!("../../../../models/geoid-pixel-iid/unet/config.json"),
    ),
    (
        "unet/diffusion_pytorch_model.safetensors",
        include_bytes!(
            "../../../../models/geoid-pixel-iid/unet/diffusion_pytorch_model.safetensors"
        ),
    ),
];

/// The scheduler config is the same for every pixel model; written, not embedded.
const EMBEDDED_SCHEDULER: &str =
    include_str!("../../../../models/geoid-pixel-iid/scheduler/scheduler_config.json");

/// 64-bit FNV-1a: names the unpacked copy of the embedded model by its content.
fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Where unpacked copies of embedded models go: `$GEOID_CACHE`, else `$XDG_CACHE_HOME/geoid`,
/// else `~/.cache/geoid`.
pub fn cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("GEOID_CACHE") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(d).join("geoid");
    }
    std::env::var_os("HOME")
        .map(|h| PathBuf::from(h).join(".cache").join("geoid"))
        .unwrap_or_else(|| std::env::temp_dir().join("geoid"))
}

/// The embedded model as a folder the loader reads: unpacked once (atomically, file by file)
/// to `<cache>/models/pixel-<content hash>` and reused after.
pub fn embedded_root() -> Result<PathBuf> {
    let mut h = 0xcbf2_9ce4_8422_2325;
    for (name, bytes) in EMBEDDED {
        h = fnv1a(bytes, fnv1a(name.as_bytes(), h));
    }
    h = fnv1a(EMBEDDED_SCHEDULER.as_bytes(), h);
    let root = cache_dir().join("models").join(format!("pixel-{h:016x}"));
    let files = EMBEDDED.iter().copied().chain([(
        "scheduler/scheduler_config.json",
        EMBEDDED_SCHEDULER.as_bytes(),
    )]);
    for (name, bytes) in files {
        let path = root.join(name);
        if path.is_file() {
            continue;
        }
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        geoid_core::io::atomic::write_bytes_atomic(&path, bytes)?;
    }
    Ok(root)
}

/// Clip to [-1, 1], then (x + 1) / 2, in f32. Differentiable.
pub fn output_transform(x: &Tensor) -> Tensor {
    ((x.clamp(-1.0, 1.0) + 1.0) / 2.0).to_kind(Kind::Float)
}

/// The linear albedo [B, 3], roughness and metallicity [B, 1] maps of decoded outputs.
pub fn linear_maps(decoded: &Tensor) -> Vec<Tensor> {
    vec![
        srgb_to_linear(&decoded.narrow(1, 0, 3)),
        decoded.narrow(1, 3, 1),
        decoded.narrow(1, 4, 1),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn architecture_is_a_few_million_parameters() {
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let cfg = unet_config();
        UNet2DConditionModel::new(vs.root(), &cfg).unwrap();
        let n: i64 = vs
            .trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum();
        assert!((1_000_000..6_000_000).contains(&n), "{n} parameters");
        assert_eq!(size_factor(&cfg), 4);
    }

    #[test]
    fn output_transform_and_albedo_decoding_by_hand() {
        // x = 0 -> 0.5 -> albedo ((0.5 + 0.055) / 1.055)^2.4 = 0.21404; roughness 0.5; x = 2
        // clips to 1.
        let x = Tensor::from_slice(&[0f32, 0.0, 2.0, 0.0, -1.0]).reshape([1, 5, 1, 1]);
        let maps = linear_maps(&output_transform(&x));
        let a = Vec::<f32>::try_from(maps[0].flatten(0, -1)).unwrap();
        assert!(
            (a[0] - 0.21404).abs() < 1e-4 && (a[2] - 1.0).abs() < 1e-6,
            "{a:?}"
        );
        assert_eq!(f32::try_from(maps[1].flatten(0, -1).get(0)).unwrap(), 0.5);
        assert_eq!(f32::try_from(maps[2].flatten(0, -1).get(0)).unwrap(), 0.0);
    }

    /// The guided filter by hand: a constant map stays constant; where the guide is flat it is
    /// the window mean of the window means (here a 1 x 3 row, radius 1: borders average over
    /// what is inside); a map that is the guide itself keeps its step within eps.
    #[test]
    fn guided_filter_by_hand() {
        let f = GuidedFilter {
            radius: 1,
            eps: 1e-4,
            chroma_radius: None,
        };
        let flat = Tensor::zeros([1, 3, 1, 3], (Kind::Float, Device::Cpu));
        let x = Tensor::from_slice(&[0.0f32, 3.0, 6.0]).reshape([1, 1, 1, 3]);
        // Window means 1.5, 3, 4.5; their window means 2.25, 3, 3.75.
        let got = Vec::<f32>::try_from(f.apply(&x, &flat).flatten(0, -1)).unwrap();
        for (g, want) in got.iter().zip([2.25f32, 3.0, 3.75]) {
            assert!((g - want).abs() < 1e-5, "{got:?}");
        }
        let constant = Tensor::full([1, 2, 4, 4], 0.3, (Kind::Float, Device::Cpu));
        // A fixed, uneven guide: every window's variance is far above eps, so the slopes
        // fitted to the constant are rounding (about 1e-8 over a variance near 0.3).
        let guide = Tensor::arange(48, (Kind::Float, Device::Cpu))
            .sin()
            .reshape([1, 3, 4, 4]);
        let max = f64::try_from((f.apply(&constant, &guide) - 0.3).abs().max()).unwrap();
        assert!(max < 1e-6, "{max}");
        // A step from -1 to 1 in the guide and in the map: kept to within 1e-3 everywhere.
        let row: Vec<f32> = (0..8).map(|i| if i < 4 { -1.0 } else { 1.0 }).collect();
        let step = Tensor::from_slice(&row).reshape([1, 1, 1, 8]);
        let guide = step.repeat([1, 3, 1, 1]);
        let err = f64::try_from((f.apply(&step, &guide) - &step).abs().max()).unwrap();
        assert!(err < 1e-3, "{err}");
        assert!(f.check(Path::new("m")).is_ok());
        for bad in [(0, 0.01), (1, 0.0), (1, f64::NAN), (17, 0.01)] {
            let g = GuidedFilter {
                radius: bad.0,
                eps: bad.1,
                chroma_radius: None,
            };
            assert!(g.check(Path::new("m")).is_err(), "{bad:?}");
        }
    }

    /// The chroma radius: at the grey level's radius it is the plain filter; wider, it leaves
    /// a grey albedo and the other channels as they were and smooths only colour.
    #[test]
    fn guided_filter_chroma_radius_by_hand() {
        let plain = GuidedFilter {
            radius: 1,
            eps: 1e-3,
            chroma_radius: None,
        };
        let same = GuidedFilter {
            chroma_radius: Some(1),
            ..plain
        };
        let wide = GuidedFilter {
            chroma_radius: Some(3),
            ..plain
        };
        let cpu = (Kind::Float, Device::Cpu);
        let x = Tensor::arange(5 * 64, cpu).cos().reshape([1, 5, 8, 8]);
        let guide = Tensor::arange(3 * 64, cpu).sin().reshape([1, 3, 8, 8]);
        let diff = |a: &Tensor, b: &Tensor| f64::try_from((a - b).abs().max()).unwrap();
        // Linear in the map: apart and together agree to f32 rounding of values near 1.
        assert!(diff(&same.apply(&x, &guide), &plain.apply(&x, &guide)) < 1e-5);
        // A grey albedo (three equal channels) has no chroma: the wide form changes nothing.
        let grey = Tensor::cat(
            &[x.narrow(1, 0, 1).repeat([1, 3, 1, 1]), x.narrow(1, 3, 2)],
            1,
        );
        assert!(diff(&wide.apply(&grey, &guide), &plain.apply(&grey, &guide)) < 1e-5);
        // Colour on a flat guide: the mean of 7 x 7 window means (radius 3) of the chroma, plus
        // the 3 x 3 one of the grey level. One red pixel (1, 0, 0) in the middle of a 1 x 7
        // row: grey 1/3 there, chroma (2/3, -1/3, -1/3); at radius 3 every window holds it,
        // so the chroma everywhere is its share over the window's pixels inside the row.
        let flat = Tensor::zeros([1, 3, 1, 7], cpu);
        let mut red = vec![0f32; 5 * 7];
        red[3] = 1.0;
        let red = Tensor::from_slice(&red).reshape([1, 5, 1, 7]);
        let out = wide.apply(&red, &flat);
        let r = Vec::<f32>::try_from(out.narrow(1, 0, 1).flatten(0, -1)).unwrap();
        let g = Vec::<f32>::try_from(out.narrow(1, 1, 1).flatten(0, -1)).unwrap();
        // Window means of the chroma at radius 3: (2/3) / (pixels of the window in the row),
        // 4, 5, 6, 7, 6, 5, 4 pixels from the left; their window means again.
        let n = [4.0f32, 5.0, 6.0, 7.0, 6.0, 5.0, 4.0];
        let m1: Vec<f32> = n.iter().map(|k| 2.0 / 3.0 / k).collect();
        let m2: Vec<f32> = (0..7usize)
            .map(|i| {
                let w = i.saturating_sub(3)..(i + 4).min(7);
                m1[w.clone()].iter().sum::<f32>() / w.len() as f32
            })
            .collect();
        // The grey level at radius 1: 1/3 at the middle, window means 0, 1/9, 1/9, 1/9, ...
        let grey_at = |i: usize| -> f32 {
            let mean1 = |j: usize| -> f32 {
                let w = j.saturating_sub(1)..(j + 2).min(7);
                let s = w
                    .clone()
                    .map(|k| if k == 3 { 1.0 / 3.0 } else { 0.0 })
                    .sum::<f32>();
                s / w.len() as f32
            };
            let w = i.saturating_sub(1)..(i + 2).min(7);
            w.clone().map(mean1).sum::<f32>() / w.len() as f32
        };
        for i in 0..7 {
            assert!((r[i] - (grey_at(i) + m2[i])).abs() < 1e-6, "{i}: {r:?}");
            assert!(
                (g[i] - (grey_at(i) - m2[i] / 2.0)).abs() < 1e-6,
                "{i}: {g:?}"
            );
        }
        let bad = GuidedFilter {
            chroma_radius: Some(0),
            ..plain
        };
        assert!(bad.check(Path::new("m")).is_err());
        assert!(wide.check(Path::new("m")).is_ok());
    }

    #[test]
    fn a_folder_without_a_noise_scale_samples_as_trained() {
        let older = r#"{"_class_name": "GeoidPixelIntrinsicsPipeline",
            "default_denoising_steps": 10, "default_processing_resolution": 96}"#;
        let index: PixelIndex = serde_json::from_str(older).unwrap();
        assert_eq!(index.default_noise_scale, 1.0);
        // Nor an output filter: none, and none written back.
        assert_eq!(index.output_filter, None);
        assert!(!serde_json::to_string(&index)
            .unwrap()
            .contains("output_filter"));
        let filtered = older.replace(
            "96}",
            r#"96, "output_filter": {"radius": 1, "eps": 0.001}}"#,
        );
        let index: PixelIndex = serde_json::from_str(&filtered).unwrap();
        assert_eq!(
            index.output_filter,
            Some(GuidedFilter {
                radius: 1,
                eps: 0.001,
                chroma_radius: None,
            })
        );
        let embedded: PixelIndex = serde_json::from_slice(EMBEDDED[0].1).unwrap();
        assert_eq!(embedded.default_noise_scale, 0.9);
        assert_eq!(
            embedded.output_filter,
            Some(GuidedFilter {
                radius: 1,
                eps: 0.001,
                chroma_radius: None,
            })
        );
    }
}
