//! Attention and transformer blocks (diffusers `models/attention_processor.py` `Attention` with
//! `AttnProcessor2_0`, `models/attention.py` `BasicTransformerBlock` and `FeedForward` with
//! GEGLU, `models/transformers/transformer_2d.py` `Transformer2DModel` for continuous inputs).
//! Attention goes through libtorch's scaled_dot_product_attention, which picks the flash or
//! memory-efficient kernel on a GPU.

use tch::{nn, nn::Module, Kind, Tensor};

use crate::nn::{conv2d, group_norm, layer_norm, linear};

/// Multi-head attention with diffusers' parameter names (`to_q`, `to_k`, `to_v`, `to_out.0`).
#[derive(Debug)]
pub struct Attention {
    to_q: nn::Linear,
    to_k: nn::Linear,
    to_v: nn::Linear,
    to_out: nn::Linear,
    heads: i64,
    /// Softmax in f32 for half-precision inputs (the config's `upcast_attention`).
    upcast: bool,
}

impl Attention {
    /// `dim` query width, `context_dim` key/value width (= `dim` for self-attention),
    /// `heads` x `head_dim` the inner width, `qkv_bias` whether q/k/v have biases.
    pub fn new(
        vs: nn::Path,
        dim: i64,
        context_dim: i64,
        heads: i64,
        head_dim: i64,
        qkv_bias: bool,
        upcast: bool,
    ) -> Self {
        let inner = heads * head_dim;
        Self {
            to_q: linear(&vs / "to_q", dim, inner, qkv_bias),
            to_k: linear(&vs / "to_k", context_dim, inner, qkv_bias),
            to_v: linear(&vs / "to_v", context_dim, inner, qkv_bias),
            to_out: linear(&vs / "to_out" / 0, inner, dim, true),
            heads,
            upcast,
        }
    }

    /// `x` [B, N, dim], `context` [B, M, context_dim] (None: self-attention).
    pub fn forward(&self, x: &Tensor, context: Option<&Tensor>) -> Tensor {
        let ctx = context.unwrap_or(x);
        let q = self.to_q.forward(x);
        let k = self.to_k.forward(ctx);
        let v = self.to_v.forward(ctx);
        let out = multi_head_attention(&q, &k, &v, self.heads, false, self.upcast);
        self.to_out.forward(&out)
    }
}

/// Scaled dot-product attention over `heads` heads of q [B, N, H*d], k, v [B, M, H*d]; the
/// result is [B, N, H*d]. `upcast` computes in f32 when the inputs are half precision.
pub fn multi_head_attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    heads: i64,
    causal: bool,
    upcast: bool,
) -> Tensor {
    let (b, n, inner) = q.size3().expect("attention inputs are [B, N, C]");
    let split = |t: &Tensor| t.view([b, -1, heads, inner / heads]).transpose(1, 2);
    let kind = q.kind();
    let (q, k, v) = if upcast && kind != Kind::Float {
        (
            split(q).to_kind(Kind::Float),
            split(k).to_kind(Kind::Float),
            split(v).to_kind(Kind::Float),
        )
    } else {
        (split(q), split(k), split(v))
    };
    let out =
        Tensor::scaled_dot_product_attention(&q, &k, &v, None::<Tensor>, 0.0, causal, None, false);
    out.to_kind(kind).transpose(1, 2).reshape([b, n, inner])
}

/// `FeedForward` with GEGLU: `net.0.proj` to twice the inner width, value x GELU(gate),
/// `net.2` back.
#[derive(Debug)]
struct FeedForward {
    proj: nn::Linear,
    out: nn::Linear,
}

impl FeedForward {
    fn new(vs: nn::Path, dim: i64, mult: i64) -> Self {
        let inner = dim * mult;
        Self {
            proj: linear(&vs / "net" / 0 / "proj", dim, inner * 2, true),
            out: linear(&vs / "net" / 2, inner, dim, true),
        }
    }
}

impl Module for FeedForward {
    fn forward(&self, x: &Tensor) -> Tensor {
        let h = self.proj.forward(x).chunk(2, -1);
        self.out.forward(&(&h[0] * h[1].gelu("none")))
    }
}

/// `BasicTransformerBlock`: self-attention, cross-attention on the text, GEGLU feed-forward,
/// each pre-normed (LayerNorm eps 1e-5) with a residual.
#[derive(Debug)]
struct BasicTransformerBlock {
    norm1: nn::LayerNorm,
    attn1: Attention,
    norm2: nn::LayerNorm,
    attn2: Attention,
    norm3: nn::LayerNorm,
    ff: FeedForward,
}

impl BasicTransformerBlock {
    fn new(
        vs: nn::Path,
        dim: i64,
        heads: i64,
        head_dim: i64,
        cross_dim: i64,
        upcast: bool,
    ) -> Self {
        Self {
            norm1: layer_norm(&vs / "norm1", dim, 1e-5),
            attn1: Attention::new(&vs / "attn1", dim, dim, heads, head_dim, false, upcast),
            norm2: layer_norm(&vs / "norm2", dim, 1e-5),
            attn2: Attention::new(
                &vs / "attn2",
                dim,
                cross_dim,
                heads,
                head_dim,
                false,
                upcast,
            ),
            norm3: layer_norm(&vs / "norm3", dim, 1e-5),
            ff: FeedForward::new(&vs / "ff", dim, 4),
        }
    }

    fn forward(&self, x: &Tensor, context: &Tensor) -> Tensor {
        let x = self.attn1.forward(&self.norm1.forward(x), None) + x;
        let x = self.attn2.forward(&self.norm2.forward(&x), Some(context)) + x;
        self.ff.forward(&self.norm3.forward(&x)) + x
    }
}

/// Shape of one `Transformer2DModel`.
#[derive(Debug, Clone, Copy)]
pub struct Transformer2DConfig {
    /// Channels of the feature map (= heads x head_dim in every SD2 block).
    pub channels: i64,
    /// Attention heads.
    pub heads: i64,
    /// Transformer blocks (`transformer_layers_per_block`).
    pub layers: i64,
    /// Width of the text embedding.
    pub cross_attention_dim: i64,
    /// GroupNorm groups of the input norm (eps 1e-6).
    pub groups: i64,
    /// `proj_in`/`proj_out` as Linear (SD2) instead of 1x1 Conv (SD1).
    pub linear_projection: bool,
    /// Softmax in f32 for half-precision inputs.
    pub upcast_attention: bool,
}

/// The in/out projection, Linear on tokens or 1x1 conv on the map.
#[derive(Debug)]
enum Projection {
    Linear(nn::Linear),
    Conv(nn::Conv2D),
}

/// `Transformer2DModel`: GroupNorm, project in, transformer blocks over the H*W tokens with the
/// text as context, project out, residual.
#[derive(Debug)]
pub struct Transformer2D {
    norm: nn::GroupNorm,
    proj_in: Projection,
    blocks: Vec<BasicTransformerBlock>,
    proj_out: Projection,
}

impl Transformer2D {
    /// Adds the model's parameters under `vs`.
    pub fn new(vs: nn::Path, cfg: Transformer2DConfig) -> Self {
        let c = cfg.channels;
        let head_dim = c / cfg.heads;
        let inner = cfg.heads * head_dim;
        let proj = |name: &str, a: i64, b: i64| {
            if cfg.linear_projection {
                Projection::Linear(linear(&vs / name, a, b, true))
            } else {
                Projection::Conv(conv2d(&vs / name, a, b, 1, 1, 0))
            }
        };
        let blocks = (0..cfg.layers)
            .map(|i| {
                BasicTransformerBlock::new(
                    &vs / "transformer_blocks" / i,
                    inner,
                    cfg.heads,
                    head_dim,
                    cfg.cross_attention_dim,
                    cfg.upcast_attention,
                )
            })
            .collect();
        Self {
            norm: group_norm(&vs / "norm", cfg.groups, c, 1e-6),
            proj_in: proj("proj_in", c, inner),
            blocks,
            proj_out: proj("proj_out", inner, c),
        }
    }

    /// `x` [B, C, H, W], `context` [B, M, cross_attention_dim].
    pub fn forward(&self, x: &Tensor, context: &Tensor) -> Tensor {
        let (b, _, h, w) = x.size4().expect("feature maps are [B, C, H, W]");
        let to_tokens = |t: Tensor| {
            let c = t.size()[1];
            t.permute([0, 2, 3, 1]).reshape([b, h * w, c])
        };
        let to_map = |t: Tensor| {
            let c = t.size()[2];
            t.reshape([b, h, w, c]).permute([0, 3, 1, 2]).contiguous()
        };
        let normed = self.norm.forward(x);
        let mut tokens = match &self.proj_in {
            Projection::Linear(l) => l.forward(&to_tokens(normed)),
            Projection::Conv(c) => to_tokens(c.forward(&normed)),
        };
        for block in &self.blocks {
            tokens = block.forward(&tokens, context);
        }
        let out = match &self.proj_out {
            Projection::Linear(l) => to_map(l.forward(&tokens)),
            Projection::Conv(c) => c.forward(&to_map(tokens)),
        };
        out + x
    }
}

/// The VAE's single-head spatial self-attention (diffusers `Attention` with `group_norm`,
/// residual connection, biases on q/k/v; the old `AttentionBlock` layout).
#[derive(Debug)]
pub struct SpatialSelfAttention {
    group_norm: nn::GroupNorm,
    attn: Attention,
}

impl SpatialSelfAttention {
    /// Adds the block's parameters under `vs`.
    pub fn new(vs: nn::Path, channels: i64, groups: i64, eps: f64) -> Self {
        Self {
            group_norm: group_norm(&vs / "group_norm", groups, channels, eps),
            attn: Attention::new(vs, channels, channels, 1, channels, true, true),
        }
    }
}

impl Module for SpatialSelfAttention {
    fn forward(&self, x: &Tensor) -> Tensor {
        let (b, c, h, w) = x.size4().expect("feature maps are [B, C, H, W]");
        let tokens = self
            .group_norm
            .forward(x)
            .view([b, c, h * w])
            .transpose(1, 2);
        let out = self.attn.forward(&tokens, None);
        out.transpose(1, 2).reshape([b, c, h, w]) + x
    }
}
