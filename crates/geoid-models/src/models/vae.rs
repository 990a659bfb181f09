//! `AutoencoderKL` (diffusers `models/autoencoders/autoencoder_kl.py` and `vae.py`: `Encoder`,
//! `Decoder` with `DownEncoderBlock2D`, `UpDecoderBlock2D`, `UNetMidBlock2D`), config-driven.

use std::path::Path;

use serde::Deserialize;
use tch::{nn, nn::Module, Tensor};

use super::attention::SpatialSelfAttention;
use super::resnet::{Downsample2D, ResnetBlock2D, ResnetConfig, Upsample2D};
use crate::config::{read_config, unsupported};
use crate::error::{Error, Result};
use crate::nn::{conv2d, group_norm};

/// Epsilon of every norm in the VAE (fixed in the reference, not a config field).
const VAE_EPS: f64 = 1e-6;

/// The fields of a diffusers VAE `config.json` this port reads, defaults as in diffusers.
#[derive(Debug, Clone, Deserialize)]
#[serde(default)]
#[allow(missing_docs)]
pub struct VaeConfig {
    pub in_channels: i64,
    pub out_channels: i64,
    pub down_block_types: Vec<String>,
    pub up_block_types: Vec<String>,
    pub block_out_channels: Vec<i64>,
    pub layers_per_block: i64,
    pub act_fn: String,
    pub latent_channels: i64,
    pub norm_num_groups: i64,
    pub scaling_factor: f64,
    pub shift_factor: Option<f64>,
    pub use_quant_conv: bool,
    pub use_post_quant_conv: bool,
    pub mid_block_add_attention: bool,
    pub force_upcast: bool,
}

impl Default for VaeConfig {
    fn default() -> Self {
        Self {
            in_channels: 3,
            out_channels: 3,
            down_block_types: vec!["DownEncoderBlock2D".into()],
            up_block_types: vec!["UpDecoderBlock2D".into()],
            block_out_channels: vec![64],
            layers_per_block: 1,
            act_fn: "silu".into(),
            latent_channels: 4,
            norm_num_groups: 32,
            scaling_factor: 0.18215,
            shift_factor: None,
            use_quant_conv: true,
            use_post_quant_conv: true,
            mid_block_add_attention: true,
            force_upcast: true,
        }
    }
}

impl VaeConfig {
    /// The Stable Diffusion 2 VAE (`stabilityai/stable-diffusion-2`, `vae/config.json`), which
    /// Marigold and RGB<->X ship unchanged.
    pub fn stable_diffusion_2() -> Self {
        Self {
            down_block_types: vec!["DownEncoderBlock2D".into(); 4],
            up_block_types: vec!["UpDecoderBlock2D".into(); 4],
            block_out_channels: vec![128, 256, 512, 512],
            layers_per_block: 2,
            ..Self::default()
        }
    }

    /// Reads `config.json`, refusing what the port does not implement.
    pub fn from_file(path: &Path) -> Result<Self> {
        let cfg: Self = read_config(path)?;
        let n = cfg.block_out_channels.len();
        if n == 0 || cfg.down_block_types.len() != n || cfg.up_block_types.len() != n {
            return Err(Error::format(
                path,
                "block_out_channels, down_block_types and up_block_types need the same non-zero length",
            ));
        }
        if let Some(t) = cfg
            .down_block_types
            .iter()
            .find(|t| *t != "DownEncoderBlock2D")
        {
            return Err(unsupported(path, "down_block_types", t));
        }
        if let Some(t) = cfg.up_block_types.iter().find(|t| *t != "UpDecoderBlock2D") {
            return Err(unsupported(path, "up_block_types", t));
        }
        if cfg.act_fn != "silu" {
            return Err(unsupported(path, "act_fn", &cfg.act_fn));
        }
        // A shifted latent space is another VAE family's (SD3, Flux); neither reference pipeline
        // subtracts it, so such a VAE would run silently wrong there and is refused here.
        // `force_upcast` is read by neither Marigold's nor RGB<->X's pipeline, so it changes
        // nothing and either value is accepted.
        if let Some(s) = cfg.shift_factor.filter(|&s| s != 0.0) {
            return Err(unsupported(path, "shift_factor", s));
        }
        Ok(cfg)
    }

    /// How many image pixels one latent pixel spans along each axis.
    pub fn downscale_factor(&self) -> i64 {
        1 << (self.block_out_channels.len() - 1)
    }
}

/// The VAE's mid block: resnet, optional self-attention, resnet.
#[derive(Debug)]
struct MidBlock {
    resnet_in: ResnetBlock2D,
    attention: Option<SpatialSelfAttention>,
    resnet_out: ResnetBlock2D,
}

impl MidBlock {
    fn new(vs: nn::Path, cfg: &VaeConfig, c: i64) -> Self {
        let r = resnet_cfg(cfg, c, c);
        Self {
            resnet_in: ResnetBlock2D::new(&vs / "resnets" / 0, r),
            attention: cfg.mid_block_add_attention.then(|| {
                SpatialSelfAttention::new(&vs / "attentions" / 0, c, cfg.norm_num_groups, VAE_EPS)
            }),
            resnet_out: ResnetBlock2D::new(&vs / "resnets" / 1, r),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let mut x = self.resnet_in.forward(x, None);
        if let Some(a) = &self.attention {
            x = a.forward(&x);
        }
        self.resnet_out.forward(&x, None)
    }
}

fn resnet_cfg(cfg: &VaeConfig, c_in: i64, c_out: i64) -> ResnetConfig {
    ResnetConfig {
        c_in,
        c_out,
        temb: None,
        groups: cfg.norm_num_groups,
        eps: VAE_EPS,
        output_scale_factor: 1.0,
    }
}

/// Image [B, 3, H, W] in [-1, 1] -> the moments (mean, log-variance) of the latent.
#[derive(Debug)]
struct Encoder {
    conv_in: nn::Conv2D,
    blocks: Vec<(Vec<ResnetBlock2D>, Option<Downsample2D>)>,
    mid_block: MidBlock,
    conv_norm_out: nn::GroupNorm,
    conv_out: nn::Conv2D,
}

impl Encoder {
    fn new(vs: nn::Path, cfg: &VaeConfig) -> Self {
        let boc = &cfg.block_out_channels;
        let n = boc.len();
        let mut c_prev = boc[0];
        let blocks = (0..n)
            .map(|i| {
                let vs = &vs / "down_blocks" / i;
                let resnets = (0..cfg.layers_per_block)
                    .map(|j| {
                        let c_in = if j == 0 { c_prev } else { boc[i] };
                        ResnetBlock2D::new(&vs / "resnets" / j, resnet_cfg(cfg, c_in, boc[i]))
                    })
                    .collect();
                c_prev = boc[i];
                let down =
                    (i + 1 < n).then(|| Downsample2D::new(&vs / "downsamplers" / 0, boc[i], 0));
                (resnets, down)
            })
            .collect();
        Self {
            conv_in: conv2d(&vs / "conv_in", cfg.in_channels, boc[0], 3, 1, 1),
            blocks,
            mid_block: MidBlock::new(&vs / "mid_block", cfg, boc[n - 1]),
            conv_norm_out: group_norm(
                &vs / "conv_norm_out",
                cfg.norm_num_groups,
                boc[n - 1],
                VAE_EPS,
            ),
            conv_out: conv2d(
                &vs / "conv_out",
                boc[n - 1],
                2 * cfg.latent_channels,
                3,
                1,
                1,
            ),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let mut x = self.conv_in.forward(x);
        for (resnets, down) in &self.blocks {
            for r in resnets {
                x = r.forward(&x, None);
            }
            if let Some(d) = down {
                x = d.forward(&x);
            }
        }
        let x = self.mid_block.forward(&x);
        self.conv_out
            .forward(&self.conv_norm_out.forward(&x).silu())
    }
}

/// Latent [B, C, h, w] -> image [B, 3, H, W] (unclipped).
#[derive(Debug)]
struct Decoder {
    conv_in: nn::Conv2D,
    mid_block: MidBlock,
    blocks: Vec<(Vec<ResnetBlock2D>, Option<Upsample2D>)>,
    conv_norm_out: nn::GroupNorm,
    conv_out: nn::Conv2D,
}

impl Decoder {
    fn new(vs: nn::Path, cfg: &VaeConfig) -> Self {
        let boc = &cfg.block_out_channels;
        let n = boc.len();
        let mut c_prev = boc[n - 1];
        let blocks = (0..n)
            .map(|i| {
                let vs = &vs / "up_blocks" / i;
                let c_out = boc[n - 1 - i];
                let resnets = (0..cfg.layers_per_block + 1)
                    .map(|j| {
                        let c_in = if j == 0 { c_prev } else { c_out };
                        ResnetBlock2D::new(&vs / "resnets" / j, resnet_cfg(cfg, c_in, c_out))
                    })
                    .collect();
                c_prev = c_out;
                let up = (i + 1 < n).then(|| Upsample2D::new(&vs / "upsamplers" / 0, c_out));
                (resnets, up)
            })
            .collect();
        Self {
            conv_in: conv2d(&vs / "conv_in", cfg.latent_channels, boc[n - 1], 3, 1, 1),
            mid_block: MidBlock::new(&vs / "mid_block", cfg, boc[n - 1]),
            blocks,
            conv_norm_out: group_norm(&vs / "conv_norm_out", cfg.norm_num_groups, boc[0], VAE_EPS),
            conv_out: conv2d(&vs / "conv_out", boc[0], cfg.out_channels, 3, 1, 1),
        }
    }

    fn forward(&self, z: &Tensor) -> Tensor {
        let mut x = self.mid_block.forward(&self.conv_in.forward(z));
        for (resnets, up) in &self.blocks {
            for r in resnets {
                x = r.forward(&x, None);
            }
            if let Some(u) = up {
                x = u.forward(&x, None);
            }
        }
        self.conv_out
            .forward(&self.conv_norm_out.forward(&x).silu())
    }
}

/// The VAE. `encode_mean` and `decode` work on unscaled latents; multiply by
/// `config.scaling_factor` to get the diffusion model's latents.
#[derive(Debug)]
pub struct AutoencoderKL {
    encoder: Encoder,
    decoder: Decoder,
    quant_conv: Option<nn::Conv2D>,
    post_quant_conv: Option<nn::Conv2D>,
    /// The config it was built from.
    pub config: VaeConfig,
}

impl AutoencoderKL {
    /// Adds every parameter under `vs` (the root of the VAE's safetensors file).
    pub fn new(vs: nn::Path, cfg: &VaeConfig) -> Self {
        let lc = cfg.latent_channels;
        Self {
            encoder: Encoder::new(&vs / "encoder", cfg),
            decoder: Decoder::new(&vs / "decoder", cfg),
            quant_conv: cfg
                .use_quant_conv
                .then(|| conv2d(&vs / "quant_conv", 2 * lc, 2 * lc, 1, 1, 0)),
            post_quant_conv: cfg
                .use_post_quant_conv
                .then(|| conv2d(&vs / "post_quant_conv", lc, lc, 1, 1, 0)),
            config: cfg.clone(),
        }
    }

    /// Mean of the latent distribution of `image` [B, 3, H, W] in [-1, 1] (its mode: what
    /// Marigold uses as the image latent). H and W must be multiples of the downscale factor.
    pub fn encode_mean(&self, image: &Tensor) -> Tensor {
        let mut moments = self.encoder.forward(image);
        if let Some(q) = &self.quant_conv {
            moments = q.forward(&moments);
        }
        moments.narrow(1, 0, self.config.latent_channels)
    }

    /// Image of the (unscaled) latent `z` [B, C, h, w]; values nominally in [-1, 1], unclipped.
    pub fn decode(&self, z: &Tensor) -> Tensor {
        match &self.post_quant_conv {
            Some(p) => self.decoder.forward(&p.forward(z)),
            None => self.decoder.forward(z),
        }
    }
}
