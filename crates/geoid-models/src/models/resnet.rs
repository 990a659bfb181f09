//! ResNet blocks and resamplers shared by the UNet and the VAE (diffusers
//! `models/resnet.py`: `ResnetBlock2D` with `time_embedding_norm="default"`, `Downsample2D`,
//! `Upsample2D`).

use tch::{nn, nn::Module, Tensor};

use crate::nn::{conv2d, group_norm, linear};

/// Shape of one `ResnetBlock2D`.
#[derive(Debug, Clone, Copy)]
pub struct ResnetConfig {
    /// Input channels.
    pub c_in: i64,
    /// Output channels.
    pub c_out: i64,
    /// Width of the time embedding, `None` in the VAE (no `time_emb_proj`).
    pub temb: Option<i64>,
    /// GroupNorm groups.
    pub groups: i64,
    /// GroupNorm epsilon.
    pub eps: f64,
    /// The output is divided by this (1 in every SD2 checkpoint).
    pub output_scale_factor: f64,
}

/// `ResnetBlock2D`: norm-SiLU-conv twice, the time embedding added in between, a 1x1 conv on
/// the skip when the channel count changes.
#[derive(Debug)]
pub struct ResnetBlock2D {
    norm1: nn::GroupNorm,
    conv1: nn::Conv2D,
    time_emb_proj: Option<nn::Linear>,
    norm2: nn::GroupNorm,
    conv2: nn::Conv2D,
    conv_shortcut: Option<nn::Conv2D>,
    output_scale_factor: f64,
}

impl ResnetBlock2D {
    /// Adds the block's parameters under `vs`.
    pub fn new(vs: nn::Path, cfg: ResnetConfig) -> Self {
        let ResnetConfig {
            c_in,
            c_out,
            groups,
            eps,
            ..
        } = cfg;
        Self {
            norm1: group_norm(&vs / "norm1", groups, c_in, eps),
            conv1: conv2d(&vs / "conv1", c_in, c_out, 3, 1, 1),
            time_emb_proj: cfg
                .temb
                .map(|t| linear(&vs / "time_emb_proj", t, c_out, true)),
            norm2: group_norm(&vs / "norm2", groups, c_out, eps),
            conv2: conv2d(&vs / "conv2", c_out, c_out, 3, 1, 1),
            conv_shortcut: (c_in != c_out)
                .then(|| conv2d(&vs / "conv_shortcut", c_in, c_out, 1, 1, 0)),
            output_scale_factor: cfg.output_scale_factor,
        }
    }

    /// `x` [B, C_in, H, W], `temb` [B, T] where the block has a time projection.
    pub fn forward(&self, x: &Tensor, temb: Option<&Tensor>) -> Tensor {
        let mut h = self.conv1.forward(&self.norm1.forward(x).silu());
        if let (Some(proj), Some(temb)) = (&self.time_emb_proj, temb) {
            h += proj.forward(&temb.silu()).unsqueeze(-1).unsqueeze(-1);
        }
        let h = self.conv2.forward(&self.norm2.forward(&h).silu());
        let skip = match &self.conv_shortcut {
            Some(c) => c.forward(x),
            None => x.shallow_clone(),
        };
        let out = skip + h;
        if self.output_scale_factor == 1.0 {
            out
        } else {
            out / self.output_scale_factor
        }
    }
}

/// `Downsample2D` with a conv: stride 2; `padding = 0` (the VAE) pads one pixel right and
/// bottom first, as the reference does to keep its checkpoint's alignment.
#[derive(Debug)]
pub struct Downsample2D {
    conv: nn::Conv2D,
    padding: i64,
}

impl Downsample2D {
    /// Adds `conv` under `vs`.
    pub fn new(vs: nn::Path, channels: i64, padding: i64) -> Self {
        Self {
            conv: conv2d(&vs / "conv", channels, channels, 3, 2, padding),
            padding,
        }
    }
}

impl Module for Downsample2D {
    fn forward(&self, x: &Tensor) -> Tensor {
        if self.padding == 0 {
            self.conv.forward(&x.constant_pad_nd([0, 1, 0, 1]))
        } else {
            self.conv.forward(x)
        }
    }
}

/// `Upsample2D` with a conv: nearest-neighbour to `size` (twice the input unless the skip it
/// meets says otherwise), then a 3x3 conv.
#[derive(Debug)]
pub struct Upsample2D {
    conv: nn::Conv2D,
}

impl Upsample2D {
    /// Adds `conv` under `vs`.
    pub fn new(vs: nn::Path, channels: i64) -> Self {
        Self {
            conv: conv2d(&vs / "conv", channels, channels, 3, 1, 1),
        }
    }

    /// `size`: the output's (H, W); `None` doubles the input.
    pub fn forward(&self, x: &Tensor, size: Option<(i64, i64)>) -> Tensor {
        let (h, w) = size.unwrap_or_else(|| {
            let s = x.size();
            (s[2] * 2, s[3] * 2)
        });
        self.conv.forward(&x.upsample_nearest2d([h, w], None, None))
    }
}
