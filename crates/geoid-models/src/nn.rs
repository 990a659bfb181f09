//! Small layer constructors with the argument order of the PyTorch layers they mirror, so the
//! ports below read like the reference modules.

use tch::nn;

/// `nn.Conv2d(in, out, k, stride, padding)` with bias.
pub fn conv2d(
    vs: nn::Path,
    c_in: i64,
    c_out: i64,
    k: i64,
    stride: i64,
    padding: i64,
) -> nn::Conv2D {
    let cfg = nn::ConvConfig {
        stride,
        padding,
        ..Default::default()
    };
    nn::conv2d(vs, c_in, c_out, k, cfg)
}

/// `nn.Linear(in, out, bias)`.
pub fn linear(vs: nn::Path, c_in: i64, c_out: i64, bias: bool) -> nn::Linear {
    nn::linear(
        vs,
        c_in,
        c_out,
        nn::LinearConfig {
            bias,
            ..Default::default()
        },
    )
}

/// `nn.GroupNorm(groups, channels, eps, affine=True)`.
pub fn group_norm(vs: nn::Path, groups: i64, channels: i64, eps: f64) -> nn::GroupNorm {
    nn::group_norm(
        vs,
        groups,
        channels,
        nn::GroupNormConfig {
            eps,
            ..Default::default()
        },
    )
}

/// `nn.LayerNorm(dim, eps)` over the last axis.
pub fn layer_norm(vs: nn::Path, dim: i64, eps: f64) -> nn::LayerNorm {
    nn::layer_norm(
        vs,
        vec![dim],
        nn::LayerNormConfig {
            eps,
            ..Default::default()
        },
    )
}

/// Stores the parameter `t` in `kind` in place: every handle to it (the VarStore's, the
/// layer's) sees the new precision, as `param.data = param.data.to(kind)` does in PyTorch.
pub fn store_in(t: &tch::Tensor, kind: tch::Kind) {
    let mut handle = t.shallow_clone();
    tch::no_grad(|| handle.set_data(&handle.to_kind(kind)));
}

/// A linear layer's weight and bias stored in `kind` (see [`store_in`]).
pub fn linear_in(l: &nn::Linear, kind: tch::Kind) {
    store_in(&l.ws, kind);
    if let Some(b) = &l.bs {
        store_in(b, kind);
    }
}
