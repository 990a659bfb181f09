//! `UNet2DConditionModel` of the Stable Diffusion 2 family (diffusers
//! `models/unets/unet_2d_condition.py` and the blocks of `unet_2d_blocks.py` it uses:
//! `CrossAttnDownBlock2D`, `DownBlock2D`, `UNetMidBlock2DCrossAttn`, `CrossAttnUpBlock2D`,
//! `UpBlock2D`), config-driven so Marigold's 12 -> 8 channel UNet and RGB<->X's 8 -> 4 one load
//! from their own `config.json`.

use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::{nn, nn::Module, Kind, Tensor};

use super::attention::{Transformer2D, Transformer2DConfig};
use super::resnet::{Downsample2D, ResnetBlock2D, ResnetConfig, Upsample2D};
use crate::config::{read_config, unsupported, PerBlock};
use crate::error::{Error, Result};
use crate::nn::{conv2d, group_norm, linear};

/// The fields of a diffusers UNet `config.json` this port reads, defaults as in diffusers.
/// Fields for features the SD2 family does not use are read so that a config asking for them
/// is refused.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(default)]
#[allow(missing_docs)]
pub struct UNetConfig {
    pub in_channels: i64,
    pub out_channels: i64,
    pub flip_sin_to_cos: bool,
    pub freq_shift: f64,
    pub down_block_types: Vec<String>,
    pub mid_block_type: Option<String>,
    pub up_block_types: Vec<String>,
    pub block_out_channels: Vec<i64>,
    pub layers_per_block: PerBlock<i64>,
    pub downsample_padding: i64,
    pub mid_block_scale_factor: f64,
    pub act_fn: String,
    pub norm_num_groups: i64,
    pub norm_eps: f64,
    pub cross_attention_dim: PerBlock<i64>,
    pub transformer_layers_per_block: PerBlock<i64>,
    /// Read by diffusers as the number of heads when `num_attention_heads` is absent.
    pub attention_head_dim: PerBlock<i64>,
    pub num_attention_heads: Option<PerBlock<i64>>,
    pub use_linear_projection: bool,
    pub upcast_attention: bool,
    pub only_cross_attention: PerBlock<bool>,
    pub dual_cross_attention: bool,
    pub center_input_sample: bool,
    pub class_embed_type: Option<String>,
    pub addition_embed_type: Option<String>,
    pub encoder_hid_dim: Option<i64>,
    pub time_cond_proj_dim: Option<i64>,
    pub time_embedding_type: String,
    pub resnet_time_scale_shift: String,
    pub resnet_out_scale_factor: f64,
    pub conv_in_kernel: i64,
    pub conv_out_kernel: i64,
    pub attention_type: String,
    pub timestep_post_act: Option<String>,
    pub time_embedding_act_fn: Option<String>,
    pub time_embedding_dim: Option<i64>,
    pub resnet_skip_time_act: bool,
    pub num_class_embeds: Option<i64>,
    pub class_embeddings_concat: bool,
    pub projection_class_embeddings_input_dim: Option<i64>,
    pub addition_time_embed_dim: Option<i64>,
    pub encoder_hid_dim_type: Option<String>,
    pub mid_block_only_cross_attention: Option<bool>,
    pub cross_attention_norm: Option<String>,
    pub reverse_transformer_layers_per_block: Option<serde_json::Value>,
}

impl Default for UNetConfig {
    fn default() -> Self {
        let cross = |s: &str| s.to_string();
        Self {
            in_channels: 4,
            out_channels: 4,
            flip_sin_to_cos: true,
            freq_shift: 0.0,
            down_block_types: vec![
                cross("CrossAttnDownBlock2D"),
                cross("CrossAttnDownBlock2D"),
                cross("CrossAttnDownBlock2D"),
                cross("DownBlock2D"),
            ],
            mid_block_type: Some(cross("UNetMidBlock2DCrossAttn")),
            up_block_types: vec![
                cross("UpBlock2D"),
                cross("CrossAttnUpBlock2D"),
                cross("CrossAttnUpBlock2D"),
                cross("CrossAttnUpBlock2D"),
            ],
            block_out_channels: vec![320, 640, 1280, 1280],
            layers_per_block: PerBlock::All(2),
            downsample_padding: 1,
            mid_block_scale_factor: 1.0,
            act_fn: cross("silu"),
            norm_num_groups: 32,
            norm_eps: 1e-5,
            cross_attention_dim: PerBlock::All(1280),
            transformer_layers_per_block: PerBlock::All(1),
            attention_head_dim: PerBlock::All(8),
            num_attention_heads: None,
            use_linear_projection: false,
            upcast_attention: false,
            only_cross_attention: PerBlock::All(false),
            dual_cross_attention: false,
            center_input_sample: false,
            class_embed_type: None,
            addition_embed_type: None,
            encoder_hid_dim: None,
            time_cond_proj_dim: None,
            time_embedding_type: cross("positional"),
            resnet_time_scale_shift: cross("default"),
            resnet_out_scale_factor: 1.0,
            conv_in_kernel: 3,
            conv_out_kernel: 3,
            attention_type: cross("default"),
            timestep_post_act: None,
            time_embedding_act_fn: None,
            time_embedding_dim: None,
            resnet_skip_time_act: false,
            num_class_embeds: None,
            class_embeddings_concat: false,
            projection_class_embeddings_input_dim: None,
            addition_time_embed_dim: None,
            encoder_hid_dim_type: None,
            mid_block_only_cross_attention: None,
            cross_attention_norm: None,
            reverse_transformer_layers_per_block: None,
        }
    }
}

impl UNetConfig {
    /// Stable Diffusion 2 (`stabilityai/stable-diffusion-2`, `unet/config.json`) with Marigold
    /// IID Appearance v1.1's 12 input and 8 output channels
    /// (`prs-eth/marigold-iid-appearance-v1-1`, `unet/config.json`).
    pub fn marigold_iid_appearance() -> Self {
        Self {
            in_channels: 12,
            out_channels: 8,
            cross_attention_dim: PerBlock::All(1024),
            attention_head_dim: PerBlock::Each(vec![5, 10, 20, 20]),
            use_linear_projection: true,
            ..Self::default()
        }
    }

    /// Stable Diffusion 2.1 (`stabilityai/stable-diffusion-2-1`, with its upcast attention)
    /// with RGB<->X's 8 input channels (noise and image latent) and 4 output channels.
    pub fn rgb_to_x() -> Self {
        Self {
            in_channels: 8,
            out_channels: 4,
            upcast_attention: true,
            ..Self::marigold_iid_appearance()
        }
    }

    /// Reads `config.json`, refusing what the port does not implement.
    pub fn from_file(path: &Path) -> Result<Self> {
        let cfg: Self = read_config(path)?;
        cfg.check(path)?;
        Ok(cfg)
    }

    fn check(&self, path: &Path) -> Result<()> {
        let n = self.block_out_channels.len();
        if n == 0 || self.down_block_types.len() != n || self.up_block_types.len() != n {
            return Err(Error::format(
                path,
                "block_out_channels, down_block_types and up_block_types need the same non-zero length",
            ));
        }
        for t in &self.down_block_types {
            if t != "CrossAttnDownBlock2D" && t != "DownBlock2D" {
                return Err(unsupported(path, "down_block_types", t));
            }
        }
        for t in &self.up_block_types {
            if t != "CrossAttnUpBlock2D" && t != "UpBlock2D" {
                return Err(unsupported(path, "up_block_types", t));
            }
        }
        match self.mid_block_type.as_deref() {
            Some("UNetMidBlock2DCrossAttn") => {}
            other => return Err(unsupported(path, "mid_block_type", format!("{other:?}"))),
        }
        let plain = [
            ("class_embed_type", self.class_embed_type.is_some()),
            ("addition_embed_type", self.addition_embed_type.is_some()),
            ("encoder_hid_dim", self.encoder_hid_dim.is_some()),
            ("time_cond_proj_dim", self.time_cond_proj_dim.is_some()),
            ("dual_cross_attention", self.dual_cross_attention),
            ("center_input_sample", self.center_input_sample),
            (
                "only_cross_attention",
                self.only_cross_attention != PerBlock::All(false),
            ),
            (
                "time_embedding_type",
                self.time_embedding_type != "positional",
            ),
            (
                "resnet_time_scale_shift",
                self.resnet_time_scale_shift != "default",
            ),
            ("act_fn", self.act_fn != "silu"),
            ("attention_type", self.attention_type != "default"),
            ("conv_in_kernel", self.conv_in_kernel != 3),
            ("conv_out_kernel", self.conv_out_kernel != 3),
            ("timestep_post_act", self.timestep_post_act.is_some()),
            (
                "time_embedding_act_fn",
                self.time_embedding_act_fn.is_some(),
            ),
            (
                "time_embedding_dim",
                self.time_embedding_dim
                    .is_some_and(|d| Some(d) != self.block_out_channels.first().map(|c| c * 4)),
            ),
            ("resnet_skip_time_act", self.resnet_skip_time_act),
            ("num_class_embeds", self.num_class_embeds.is_some()),
            ("class_embeddings_concat", self.class_embeddings_concat),
            (
                "projection_class_embeddings_input_dim",
                self.projection_class_embeddings_input_dim.is_some(),
            ),
            (
                "addition_time_embed_dim",
                self.addition_time_embed_dim.is_some(),
            ),
            ("encoder_hid_dim_type", self.encoder_hid_dim_type.is_some()),
            (
                "mid_block_only_cross_attention",
                self.mid_block_only_cross_attention == Some(true),
            ),
            ("cross_attention_norm", self.cross_attention_norm.is_some()),
            (
                "reverse_transformer_layers_per_block",
                self.reverse_transformer_layers_per_block.is_some(),
            ),
        ];
        if let Some((field, _)) = plain.iter().find(|(_, bad)| *bad) {
            return Err(unsupported(path, field, self.shown(field)));
        }
        for i in 0..n {
            self.heads(i)?;
            self.layers_per_block.get(i, n, "layers_per_block")?;
            self.transformer_layers_per_block
                .get(i, n, "transformer_layers_per_block")?;
            self.cross_attention_dim.get(i, n, "cross_attention_dim")?;
        }
        Ok(())
    }

    /// The value of `field` as the config would write it, for an error message.
    fn shown(&self, field: &str) -> String {
        serde_json::to_value(self)
            .map(|v| v[field].to_string())
            .unwrap_or_default()
    }

    /// Heads of down block `i` (diffusers takes `attention_head_dim` as the head count when
    /// `num_attention_heads` is absent, a naming accident it keeps for compatibility).
    fn heads(&self, i: usize) -> Result<i64> {
        let n = self.block_out_channels.len();
        match &self.num_attention_heads {
            Some(h) => h.get(i, n, "num_attention_heads"),
            None => self.attention_head_dim.get(i, n, "attention_head_dim"),
        }
    }
}

/// Sinusoidal embedding of (possibly fractional) timesteps `[B]` -> `[B, dim]`, as diffusers'
/// `get_timestep_embedding` with `max_period` 10000 and scale 1.
pub fn timestep_embedding(t: &Tensor, dim: i64, flip_sin_to_cos: bool, freq_shift: f64) -> Tensor {
    let half = dim / 2;
    let exponent = Tensor::arange(half, (Kind::Float, t.device())) * (-(10000f64).ln());
    let freqs = (exponent / (half as f64 - freq_shift)).exp();
    let args = t.to_kind(Kind::Float).unsqueeze(1) * freqs.unsqueeze(0);
    let (sin, cos) = (args.sin(), args.cos());
    let emb = if flip_sin_to_cos {
        Tensor::cat(&[cos, sin], -1)
    } else {
        Tensor::cat(&[sin, cos], -1)
    };
    if dim % 2 == 1 {
        emb.constant_pad_nd([0, 1])
    } else {
        emb
    }
}

/// One down or up block: resnets, a transformer after each resnet in cross-attention blocks,
/// and a resampler unless it is the last block.
#[derive(Debug)]
struct Block {
    resnets: Vec<ResnetBlock2D>,
    attentions: Vec<Transformer2D>,
    downsampler: Option<Downsample2D>,
    upsampler: Option<Upsample2D>,
}

/// The mid block: resnet, transformer, resnet.
#[derive(Debug)]
struct MidBlock {
    resnet_in: ResnetBlock2D,
    attention: Transformer2D,
    resnet_out: ResnetBlock2D,
}

/// The UNet. Field names follow the checkpoint's keys.
#[derive(Debug)]
pub struct UNet2DConditionModel {
    conv_in: nn::Conv2D,
    time_linear_1: nn::Linear,
    time_linear_2: nn::Linear,
    down_blocks: Vec<Block>,
    mid_block: MidBlock,
    up_blocks: Vec<Block>,
    conv_norm_out: nn::GroupNorm,
    conv_out: nn::Conv2D,
    /// The config it was built from.
    pub config: UNetConfig,
}

impl UNet2DConditionModel {
    /// Adds every parameter under `vs` (the root of `diffusion_pytorch_model.safetensors`).
    /// `cfg` must have passed [`UNetConfig::from_file`]'s checks (presets do).
    pub fn new(vs: nn::Path, cfg: &UNetConfig) -> Result<Self> {
        let boc = &cfg.block_out_channels;
        let n = boc.len();
        let temb = boc[0] * 4;
        let groups = cfg.norm_num_groups;
        let resnet = |c_in, c_out, scale| ResnetConfig {
            c_in,
            c_out,
            temb: Some(temb),
            groups,
            eps: cfg.norm_eps,
            output_scale_factor: scale,
        };
        let transformer = |channels, i: usize| -> Result<Transformer2DConfig> {
            Ok(Transformer2DConfig {
                channels,
                heads: cfg.heads(i)?,
                layers: cfg.transformer_layers_per_block.get(
                    i,
                    n,
                    "transformer_layers_per_block",
                )?,
                cross_attention_dim: cfg.cross_attention_dim.get(i, n, "cross_attention_dim")?,
                groups,
                linear_projection: cfg.use_linear_projection,
                upcast_attention: cfg.upcast_attention,
            })
        };
        let out_scale = cfg.resnet_out_scale_factor;

        let mut down_blocks = Vec::with_capacity(n);
        let mut c_prev = boc[0];
        for (i, kind) in cfg.down_block_types.iter().enumerate() {
            let vs = &vs / "down_blocks" / i;
            let c_out = boc[i];
            let layers = cfg.layers_per_block.get(i, n, "layers_per_block")?;
            let cross = kind == "CrossAttnDownBlock2D";
            let mut block = Block {
                resnets: Vec::new(),
                attentions: Vec::new(),
                downsampler: None,
                upsampler: None,
            };
            for j in 0..layers {
                let c_in = if j == 0 { c_prev } else { c_out };
                block.resnets.push(ResnetBlock2D::new(
                    &vs / "resnets" / j,
                    resnet(c_in, c_out, out_scale),
                ));
                if cross {
                    block.attentions.push(Transformer2D::new(
                        &vs / "attentions" / j,
                        transformer(c_out, i)?,
                    ));
                }
            }
            if i + 1 < n {
                block.downsampler = Some(Downsample2D::new(
                    &vs / "downsamplers" / 0,
                    c_out,
                    cfg.downsample_padding,
                ));
            }
            down_blocks.push(block);
            c_prev = c_out;
        }

        let c_mid = boc[n - 1];
        let mid_vs = &vs / "mid_block";
        let mid_scale = cfg.mid_block_scale_factor;
        let mid_block = MidBlock {
            resnet_in: ResnetBlock2D::new(&mid_vs / "resnets" / 0, resnet(c_mid, c_mid, mid_scale)),
            attention: Transformer2D::new(&mid_vs / "attentions" / 0, transformer(c_mid, n - 1)?),
            resnet_out: ResnetBlock2D::new(
                &mid_vs / "resnets" / 1,
                resnet(c_mid, c_mid, mid_scale),
            ),
        };

        let mut up_blocks = Vec::with_capacity(n);
        let mut c_prev = c_mid;
        for (i, kind) in cfg.up_block_types.iter().enumerate() {
            let vs = &vs / "up_blocks" / i;
            let r = n - 1 - i;
            let c_out = boc[r];
            let c_skip_last = boc[r.saturating_sub(1)];
            let layers = cfg.layers_per_block.get(r, n, "layers_per_block")? + 1;
            let cross = kind == "CrossAttnUpBlock2D";
            let mut block = Block {
                resnets: Vec::new(),
                attentions: Vec::new(),
                downsampler: None,
                upsampler: None,
            };
            for j in 0..layers {
                let c_skip = if j == layers - 1 { c_skip_last } else { c_out };
                let c_in = if j == 0 { c_prev } else { c_out };
                block.resnets.push(ResnetBlock2D::new(
                    &vs / "resnets" / j,
                    resnet(c_in + c_skip, c_out, out_scale),
                ));
                if cross {
                    block.attentions.push(Transformer2D::new(
                        &vs / "attentions" / j,
                        transformer(c_out, r)?,
                    ));
                }
            }
            if i + 1 < n {
                block.upsampler = Some(Upsample2D::new(&vs / "upsamplers" / 0, c_out));
            }
            up_blocks.push(block);
            c_prev = c_out;
        }

        Ok(Self {
            conv_in: conv2d(&vs / "conv_in", cfg.in_channels, boc[0], 3, 1, 1),
            time_linear_1: linear(&vs / "time_embedding" / "linear_1", boc[0], temb, true),
            time_linear_2: linear(&vs / "time_embedding" / "linear_2", temb, temb, true),
            down_blocks,
            mid_block,
            up_blocks,
            conv_norm_out: group_norm(&vs / "conv_norm_out", groups, boc[0], cfg.norm_eps),
            conv_out: conv2d(&vs / "conv_out", boc[0], cfg.out_channels, 3, 1, 1),
            config: cfg.clone(),
        })
    }

    /// The model output for the channel concatenation of `parts` (each [B, c, h, w]) at
    /// `timestep` (a scalar or `[B]`), with `context` [1, M, cross_dim] shared by the batch: the
    /// call every conditioned pipeline makes (image and prediction side by side).
    pub fn forward_concat(&self, parts: &[&Tensor], timestep: &Tensor, context: &Tensor) -> Tensor {
        let b = parts[0].size()[0];
        let input = Tensor::cat(parts, 1);
        let context = context.expand([b, -1, -1], false);
        self.forward(&input, &timestep.to_device(input.device()), &context)
    }

    /// The model output (noise, v or x0 as the scheduler's prediction type says) for `sample`
    /// [B, in, h, w] at `timestep` (a scalar or `[B]`) with text `context` [B, M, cross_dim].
    pub fn forward(&self, sample: &Tensor, timestep: &Tensor, context: &Tensor) -> Tensor {
        let b = sample.size()[0];
        let t = timestep
            .to_device(sample.device())
            .reshape([-1])
            .expand([b], false);
        let boc0 = self.config.block_out_channels[0];
        let t_emb = timestep_embedding(
            &t,
            boc0,
            self.config.flip_sin_to_cos,
            self.config.freq_shift,
        )
        .to_kind(sample.kind());
        let emb = self
            .time_linear_2
            .forward(&self.time_linear_1.forward(&t_emb).silu());

        let mut x = self.conv_in.forward(sample);
        let mut skips = vec![x.shallow_clone()];
        for block in &self.down_blocks {
            for (j, resnet) in block.resnets.iter().enumerate() {
                x = resnet.forward(&x, Some(&emb));
                if let Some(attn) = block.attentions.get(j) {
                    x = attn.forward(&x, context);
                }
                skips.push(x.shallow_clone());
            }
            if let Some(down) = &block.downsampler {
                x = down.forward(&x);
                skips.push(x.shallow_clone());
            }
        }

        x = self.mid_block.resnet_in.forward(&x, Some(&emb));
        x = self.mid_block.attention.forward(&x, context);
        x = self.mid_block.resnet_out.forward(&x, Some(&emb));

        for block in &self.up_blocks {
            for (j, resnet) in block.resnets.iter().enumerate() {
                let skip = skips
                    .pop()
                    .expect("one skip per up resnet, by construction");
                x = resnet.forward(&Tensor::cat(&[&x, &skip], 1), Some(&emb));
                if let Some(attn) = block.attentions.get(j) {
                    x = attn.forward(&x, context);
                }
            }
            if let Some(up) = &block.upsampler {
                let size = skips.last().map(|s| {
                    let s = s.size();
                    (s[2], s[3])
                });
                x = up.forward(&x, size);
            }
        }
        self.conv_out
            .forward(&self.conv_norm_out.forward(&x).silu())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestep_embedding_by_hand() {
        // dim 4: half 2, freqs exp(-ln(10000) * [0, 1] / 2) = [1, 0.01].
        let t = Tensor::from_slice(&[0i64, 100]);
        let e = timestep_embedding(&t, 4, true, 0.0);
        let e = Vec::<f32>::try_from(e.flatten(0, -1)).unwrap();
        // flip_sin_to_cos: [cos, cos, sin, sin].
        let want = [
            1.0,
            1.0,
            0.0,
            0.0,
            100f32.cos(),
            1f32.cos(),
            100f32.sin(),
            1f32.sin(),
        ];
        for (g, w) in e.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{e:?}");
        }
        let odd = timestep_embedding(&t, 5, false, 1.0);
        assert_eq!(odd.size(), [2, 5]);
    }

    #[test]
    fn config_checks_refuse_what_is_not_ported() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.json");
        std::fs::write(&path, r#"{"addition_embed_type": "text_time"}"#).unwrap();
        let msg = UNetConfig::from_file(&path).unwrap_err().to_string();
        assert!(msg.contains("addition_embed_type"), "{msg}");
        std::fs::write(&path, r#"{"attention_head_dim": [5, 10]}"#).unwrap();
        let msg = UNetConfig::from_file(&path).unwrap_err().to_string();
        assert!(
            msg.contains("attention_head_dim has 2 entries for 4 blocks"),
            "{msg}"
        );
        std::fs::write(&path, "{}").unwrap();
        assert_eq!(
            UNetConfig::from_file(&path).unwrap().block_out_channels,
            [320, 640, 1280, 1280]
        );
    }
}
