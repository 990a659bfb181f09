//! The pre-norm transformer block VGGT uses everywhere (`vggt/layers/block.py` `Block`,
//! `attention.py` `Attention`, `mlp.py` `Mlp`, `layer_scale.py` `LayerScale`): DINO's blocks,
//! the aggregator's frame and global blocks (with q/k LayerNorm and 2D RoPE), the camera trunk.

use tch::{nn, nn::Module, Kind, Tensor};

use super::rope::RopeTables;
use crate::nn::{layer_norm, linear, linear_in};

/// A linear layer on `x` in the layer's own precision. With the weights in bf16 or f16 this
/// is what autocast does to a linear: inputs cast down, output in the low precision.
fn linear_in_kind(l: &nn::Linear, x: &Tensor) -> Tensor {
    l.forward(&x.to_kind(l.ws.kind()))
}

/// A LayerNorm in f32 whatever its input, as autocast runs it: the residual stream and the
/// normalised tokens stay f32 when the linear layers run in low precision.
fn norm_f32(n: &nn::LayerNorm, x: &Tensor) -> Tensor {
    n.forward(&x.to_kind(Kind::Float))
}

/// The options of one block.
#[derive(Debug, Clone, Copy)]
pub struct BlockConfig {
    /// Token width.
    pub dim: i64,
    /// Attention heads.
    pub num_heads: i64,
    /// MLP hidden width over `dim` (truncated, as `int(dim * mlp_ratio)`).
    pub mlp_ratio: f64,
    /// LayerScale init; 0 means no LayerScale.
    pub init_values: f64,
    /// q/k LayerNorm per head.
    pub qk_norm: bool,
    /// LayerNorm epsilon (norm1, norm2 and the q/k norms).
    pub eps: f64,
}

/// `Attention` with a fused qkv projection, optional q/k norm and RoPE.
#[derive(Debug)]
struct Attention {
    qkv: nn::Linear,
    q_norm: Option<nn::LayerNorm>,
    k_norm: Option<nn::LayerNorm>,
    proj: nn::Linear,
    heads: i64,
}

impl Attention {
    fn new(vs: nn::Path, c: &BlockConfig) -> Self {
        let hd = c.dim / c.num_heads;
        Self {
            qkv: linear(&vs / "qkv", c.dim, 3 * c.dim, true),
            q_norm: c.qk_norm.then(|| layer_norm(&vs / "q_norm", hd, c.eps)),
            k_norm: c.qk_norm.then(|| layer_norm(&vs / "k_norm", hd, c.eps)),
            proj: linear(&vs / "proj", c.dim, c.dim, true),
            heads: c.num_heads,
        }
    }

    fn store_linear_in(&self, kind: Kind) {
        linear_in(&self.qkv, kind);
        linear_in(&self.proj, kind);
    }

    /// x [B, N, C]; `rope` holds the cos/sin of the N tokens' positions.
    fn forward(&self, x: &Tensor, rope: Option<&RopeTables>) -> Tensor {
        let (b, n, c) = x.size3().expect("attention input is [B, N, C]");
        let qkv = linear_in_kind(&self.qkv, x)
            .reshape([b, n, 3, self.heads, c / self.heads])
            .permute([2, 0, 3, 1, 4]);
        let (mut q, mut k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        if let Some(qn) = &self.q_norm {
            q = norm_f32(qn, &q);
        }
        if let Some(kn) = &self.k_norm {
            k = norm_f32(kn, &k);
        }
        if let Some(r) = rope {
            q = r.apply(&q);
            k = r.apply(&k);
        }
        // Attention in the projections' precision (autocast casts all three inputs).
        let kind = self.qkv.ws.kind();
        let out = Tensor::scaled_dot_product_attention(
            &q.to_kind(kind),
            &k.to_kind(kind),
            &v.to_kind(kind),
            None::<Tensor>,
            0.0,
            false,
            None,
            false,
        );
        linear_in_kind(&self.proj, &out.transpose(1, 2).reshape([b, n, c]))
    }
}

/// `Block`: x + ls1(attn(norm1(x))), then x + ls2(mlp(norm2(x))), GELU (exact) in the MLP.
#[derive(Debug)]
pub struct Block {
    norm1: nn::LayerNorm,
    attn: Attention,
    ls1: Option<Tensor>,
    norm2: nn::LayerNorm,
    fc1: nn::Linear,
    fc2: nn::Linear,
    ls2: Option<Tensor>,
}

impl Block {
    /// Adds `norm1`, `attn.*`, `ls1.gamma`, `norm2`, `mlp.fc1`, `mlp.fc2`, `ls2.gamma` under `vs`.
    pub fn new(vs: nn::Path, c: &BlockConfig) -> Self {
        let hidden = (c.dim as f64 * c.mlp_ratio) as i64;
        let gamma = |name: &str| {
            (c.init_values != 0.0)
                .then(|| (&vs / name).var("gamma", &[c.dim], nn::Init::Const(c.init_values)))
        };
        Self {
            norm1: layer_norm(&vs / "norm1", c.dim, c.eps),
            attn: Attention::new(&vs / "attn", c),
            ls1: gamma("ls1"),
            norm2: layer_norm(&vs / "norm2", c.dim, c.eps),
            fc1: linear(&vs / "mlp" / "fc1", c.dim, hidden, true),
            fc2: linear(&vs / "mlp" / "fc2", hidden, c.dim, true),
            ls2: gamma("ls2"),
        }
    }

    /// Stores the linear layers' weights in `kind` (autocast's low precision); the norms and
    /// LayerScales keep theirs.
    pub fn store_linear_in(&self, kind: Kind) {
        self.attn.store_linear_in(kind);
        linear_in(&self.fc1, kind);
        linear_in(&self.fc2, kind);
    }

    /// x [B, N, C] -> [B, N, C]. The additions promote to the wider type, so with low-precision
    /// linear layers the residual stream stays in f32, as under autocast.
    pub fn forward(&self, x: &Tensor, rope: Option<&RopeTables>) -> Tensor {
        let scale = |t: Tensor, g: &Option<Tensor>| match g {
            Some(g) => t * g,
            None => t,
        };
        let a = self.attn.forward(&norm_f32(&self.norm1, x), rope);
        let x = x + scale(a, &self.ls1);
        let h = linear_in_kind(&self.fc1, &norm_f32(&self.norm2, &x)).gelu("none");
        let m = linear_in_kind(&self.fc2, &h);
        &x + scale(m, &self.ls2)
    }
}

/// `Mlp` on its own (the camera head's `pose_branch`): fc1, GELU, fc2.
#[derive(Debug)]
pub struct Mlp {
    fc1: nn::Linear,
    fc2: nn::Linear,
}

impl Mlp {
    /// Adds `fc1` and `fc2` under `vs`.
    pub fn new(vs: nn::Path, c_in: i64, hidden: i64, c_out: i64) -> Self {
        Self {
            fc1: linear(&vs / "fc1", c_in, hidden, true),
            fc2: linear(&vs / "fc2", hidden, c_out, true),
        }
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Tensor {
        self.fc2.forward(&self.fc1.forward(x).gelu("none"))
    }
}
