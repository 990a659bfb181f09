//! The alternating-attention aggregator (`vggt/models/aggregator.py`, `Aggregator`, with
//! `aa_order = [frame, global]`, `aa_block_size = 1`): per frame [camera token, register tokens,
//! DINO patch tokens], then `depth` x (frame block over one frame's tokens, global block over
//! all frames' tokens); layer i's output is cat(frame_i, global_i) along the channels.

use std::collections::BTreeMap;

use tch::{nn, Kind, Tensor};

use super::block::{Block, BlockConfig};
use super::config::VggtConfig;
use super::dino::DinoV2;
use super::rope::{frame_positions, RopeTables};
use crate::error::Result;

/// ImageNet mean and std (`_RESNET_MEAN`, `_RESNET_STD`).
pub const IMAGENET_MEAN: [f64; 3] = [0.485, 0.456, 0.406];
/// See [`IMAGENET_MEAN`].
pub const IMAGENET_STD: [f64; 3] = [0.229, 0.224, 0.225];

/// The aggregator's outputs.
#[derive(Debug)]
pub struct AggregatorOutput {
    /// DINO's normed patch tokens [S, P, C].
    pub dino_patch_tokens: Tensor,
    /// The asked-for layers by index, [S, specials + P, 2C] each.
    pub layers: BTreeMap<usize, Tensor>,
}

/// `Aggregator`.
#[derive(Debug)]
pub struct Aggregator {
    patch_embed: DinoV2,
    frame_blocks: Vec<Block>,
    global_blocks: Vec<Block>,
    camera_token: Tensor,
    register_token: Tensor,
    patch_size: i64,
    head_dim: i64,
    rope_freq: f64,
}

/// `slice_expand_and_flatten`: slot 0 for the first frame, slot 1 for every other one;
/// token [1, 2, X, C] -> [S, X, C].
fn per_frame(token: &Tensor, s: i64) -> Tensor {
    let size = token.size();
    let (x, c) = (size[2], size[3]);
    let first = token.narrow(1, 0, 1);
    let rest = token.narrow(1, 1, 1).expand([1, s - 1, x, c], false);
    Tensor::cat(&[first, rest], 1).reshape([s, x, c])
}

impl Aggregator {
    /// Adds `patch_embed.*`, `frame_blocks.*`, `global_blocks.*`, `camera_token`,
    /// `register_token` under `vs`.
    pub fn new(vs: nn::Path, cfg: &VggtConfig) -> Self {
        let d = cfg.embed_dim;
        let block = BlockConfig {
            dim: d,
            num_heads: cfg.num_heads,
            mlp_ratio: cfg.mlp_ratio,
            init_values: cfg.init_values,
            qk_norm: cfg.qk_norm,
            eps: cfg.norm_eps,
        };
        let zeros = nn::Init::Const(0.0);
        Self {
            patch_embed: DinoV2::new(&vs / "patch_embed", &cfg.dino, cfg.img_size, cfg.patch_size),
            frame_blocks: (0..cfg.depth)
                .map(|i| Block::new(&vs / "frame_blocks" / i, &block))
                .collect(),
            global_blocks: (0..cfg.depth)
                .map(|i| Block::new(&vs / "global_blocks" / i, &block))
                .collect(),
            camera_token: vs.var("camera_token", &[1, 2, 1, d], zeros),
            register_token: vs.var("register_token", &[1, 2, cfg.num_register_tokens, d], zeros),
            patch_size: cfg.patch_size,
            head_dim: d / cfg.num_heads,
            rope_freq: cfg.rope_freq,
        }
    }

    /// Stores every linear and convolution weight in `kind`, as autocast runs them; norms,
    /// LayerScales, tokens and the position embedding stay f32, and with them the residual
    /// stream.
    pub fn store_linear_in(&self, kind: Kind) {
        self.patch_embed.store_linear_in(kind);
        for b in self.frame_blocks.iter().chain(&self.global_blocks) {
            b.store_linear_in(kind);
        }
    }

    /// Runs on `images` [S, 3, H, W] in [0, 1], keeping the layers in `keep`.
    pub fn forward(&self, images: &Tensor, keep: &[usize]) -> Result<AggregatorOutput> {
        let (s, _, h, w) = images.size4()?;
        let kind = self.camera_token.kind();
        let device = images.device();
        let stat = |v: [f64; 3]| {
            Tensor::from_slice(&v)
                .to_kind(Kind::Float)
                .to_device(device)
                .view([1, 3, 1, 1])
        };
        let x = ((images.to_kind(Kind::Float) - stat(IMAGENET_MEAN)) / stat(IMAGENET_STD))
            .to_kind(kind);
        let patches = self.patch_embed.forward(&x)?;
        let camera = per_frame(&self.camera_token, s);
        let register = per_frame(&self.register_token, s);
        let specials = 1 + register.size()[1];
        let mut tokens = Tensor::cat(&[camera, register, patches.shallow_clone()], 1);
        let (_, p, c) = tokens.size3()?;
        let (hp, wp) = (h / self.patch_size, w / self.patch_size);
        let (frame_rope, global_rope) = if self.rope_freq > 0.0 {
            let pos = frame_positions(specials, hp, wp, device);
            let t = RopeTables::new(&pos, self.head_dim, self.rope_freq, kind);
            let g = t.repeat(s);
            (Some(t), Some(g))
        } else {
            (None, None)
        };
        let mut layers = BTreeMap::new();
        for (i, (fb, gb)) in self
            .frame_blocks
            .iter()
            .zip(&self.global_blocks)
            .enumerate()
        {
            tokens = fb.forward(&tokens.reshape([s, p, c]), frame_rope.as_ref());
            let frame_out = tokens.shallow_clone();
            tokens = gb.forward(&tokens.reshape([1, s * p, c]), global_rope.as_ref());
            if keep.contains(&i) {
                let global_out = tokens.reshape([s, p, c]);
                layers.insert(i, Tensor::cat(&[frame_out, global_out], -1));
            }
        }
        Ok(AggregatorOutput {
            dino_patch_tokens: patches,
            layers,
        })
    }
}
