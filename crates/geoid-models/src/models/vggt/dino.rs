//! DINOv2 with registers as VGGT's patch embed (`vggt/layers/vision_transformer.py`,
//! `DinoVisionTransformer.forward_features`, and `patch_embed.py` `PatchEmbed`): conv patchify,
//! class token, position embedding interpolated from the stored grid, register tokens, blocks,
//! final LayerNorm; VGGT keeps the normed patch tokens only.

use tch::{nn, nn::Module, Kind, Tensor};

use super::block::{Block, BlockConfig};
use super::DinoConfig;
use crate::error::Result;
use crate::nn::{layer_norm, store_in};

/// `DinoVisionTransformer` (no head; `mask_token` is carried for the state dict only).
#[derive(Debug)]
pub struct DinoV2 {
    proj: nn::Conv2D,
    cls_token: Tensor,
    pos_embed: Tensor,
    register_tokens: Option<Tensor>,
    _mask_token: Tensor,
    blocks: Vec<Block>,
    norm: nn::LayerNorm,
    patch_size: i64,
    /// Side of the stored position-embedding grid.
    grid: i64,
    antialias: bool,
    offset: f64,
}

impl DinoV2 {
    /// Adds `patch_embed.proj`, `cls_token`, `pos_embed`, `register_tokens`, `mask_token`,
    /// `blocks.*`, `norm` under `vs`; the position embedding is for `img_size / patch_size`
    /// patches a side.
    pub fn new(vs: nn::Path, cfg: &DinoConfig, img_size: i64, patch_size: i64) -> Self {
        let d = cfg.embed_dim;
        let grid = img_size / patch_size;
        let zeros = nn::Init::Const(0.0);
        let conv = nn::ConvConfig {
            stride: patch_size,
            ..Default::default()
        };
        let block = BlockConfig {
            dim: d,
            num_heads: cfg.num_heads,
            mlp_ratio: cfg.mlp_ratio,
            init_values: cfg.init_values,
            qk_norm: false,
            eps: cfg.norm_eps,
        };
        Self {
            proj: nn::conv2d(&vs / "patch_embed" / "proj", 3, d, patch_size, conv),
            cls_token: vs.var("cls_token", &[1, 1, d], zeros),
            pos_embed: vs.var("pos_embed", &[1, grid * grid + 1, d], zeros),
            register_tokens: (cfg.num_register_tokens > 0)
                .then(|| vs.var("register_tokens", &[1, cfg.num_register_tokens, d], zeros)),
            _mask_token: vs.var("mask_token", &[1, d], zeros),
            blocks: (0..cfg.depth)
                .map(|i| Block::new(&vs / "blocks" / i, &block))
                .collect(),
            norm: layer_norm(&vs / "norm", d, cfg.norm_eps),
            patch_size,
            grid,
            antialias: cfg.interpolate_antialias,
            offset: cfg.interpolate_offset,
        }
    }

    /// `interpolate_pos_encoding`: the stored embedding when the grid is the stored square one,
    /// else the patch part resized bicubically (in f32, antialiased when configured).
    fn pos_encoding(&self, hp: i64, wp: i64) -> Result<Tensor> {
        let m = self.grid;
        if hp * wp == m * m && hp == wp {
            return Ok(self.pos_embed.shallow_clone());
        }
        let kind = self.pos_embed.kind();
        let pe = self.pos_embed.to_kind(Kind::Float);
        let d = pe.size()[2];
        let class = pe.narrow(1, 0, 1);
        let patch = pe
            .narrow(1, 1, m * m)
            .reshape([1, m, m, d])
            .permute([0, 3, 1, 2]);
        let (size, sh, sw) = if self.offset != 0.0 {
            let sh = (hp as f64 + self.offset) / m as f64;
            let sw = (wp as f64 + self.offset) / m as f64;
            (
                [
                    (m as f64 * sh).floor() as i64,
                    (m as f64 * sw).floor() as i64,
                ],
                Some(sh),
                Some(sw),
            )
        } else {
            ([hp, wp], None, None)
        };
        let patch = if self.antialias {
            patch.f_internal_upsample_bicubic2d_aa(size, false, sh, sw)?
        } else {
            patch.f_upsample_bicubic2d(size, false, sh, sw)?
        };
        let patch = patch.permute([0, 2, 3, 1]).reshape([1, -1, d]);
        Ok(Tensor::cat(&[class, patch], 1).to_kind(kind))
    }

    /// Stores the patch convolution's and the blocks' linear weights in `kind`.
    pub fn store_linear_in(&self, kind: Kind) {
        store_in(&self.proj.ws, kind);
        if let Some(b) = &self.proj.bs {
            store_in(b, kind);
        }
        self.blocks.iter().for_each(|b| b.store_linear_in(kind));
    }

    /// Normed patch tokens [B, hp * wp, C] of normalised images [B, 3, H, W].
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, _, h, w) = x.size4()?;
        let (hp, wp) = (h / self.patch_size, w / self.patch_size);
        let patches = self
            .proj
            .forward(&x.to_kind(self.proj.ws.kind()))
            .to_kind(Kind::Float)
            .flatten(2, -1)
            .transpose(1, 2);
        let tokens = Tensor::cat(&[self.cls_token.expand([b, -1, -1], false), patches], 1);
        let mut tokens = tokens + self.pos_encoding(hp, wp)?;
        if let Some(reg) = &self.register_tokens {
            let n = tokens.size()[1];
            tokens = Tensor::cat(
                &[
                    tokens.narrow(1, 0, 1),
                    reg.expand([b, -1, -1], false),
                    tokens.narrow(1, 1, n - 1),
                ],
                1,
            );
        }
        for blk in &self.blocks {
            tokens = blk.forward(&tokens, None);
        }
        let normed = self.norm.forward(&tokens);
        let skip = 1 + self.register_tokens.as_ref().map_or(0, |r| r.size()[1]);
        let n = normed.size()[1];
        Ok(normed.narrow(1, skip, n - skip))
    }
}
