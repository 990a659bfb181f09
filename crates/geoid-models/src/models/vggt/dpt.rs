//! The DPT heads (`vggt/heads/dpt_head.py`, `DPTHead` with `pos_embed=True`,
//! `feature_only=False`, `down_ratio=1`; `utils.py` for the sinusoidal UV embedding;
//! `head_act.py` `activate_head`). Four aggregator layers are LayerNormed, projected, given a
//! position embedding and resized to 4x, 2x, 1x, 1/2x the patch grid, fused coarse to fine by
//! RefineNet blocks, upsampled to the image and mapped to the outputs plus a confidence.
//!
//! The reference's ReLUs are in place, so each residual unit adds relu(x), not x, to its
//! output; every upsampling is bilinear with align_corners = true.

use std::collections::BTreeMap;

use tch::{nn, nn::Module, Kind, Tensor};

use super::config::DptConfig;
use crate::error::{Error, Result};
use crate::nn::{conv2d, layer_norm};

/// Scale of the sinusoidal UV position embedding (`_apply_pos_embed`'s `ratio`).
const POS_EMBED_RATIO: f64 = 0.1;
/// Base frequency of the sinusoidal UV embedding (`omega_0`).
const POS_EMBED_OMEGA: f64 = 100.0;

/// How the head maps its first channels to the prediction (`activation`); the last channel is
/// always a confidence 1 + exp(c) (`expp1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadActivation {
    /// exp(y) (depth).
    Exp,
    /// sign(y) (exp(|y|) - 1) (world points).
    InvLog,
}

fn conv_no_bias(vs: nn::Path, c_in: i64, c_out: i64) -> nn::Conv2D {
    let cfg = nn::ConvConfig {
        padding: 1,
        bias: false,
        ..Default::default()
    };
    nn::conv2d(vs, c_in, c_out, 3, cfg)
}

fn conv_transpose(vs: nn::Path, c: i64, k: i64) -> nn::ConvTranspose2D {
    let cfg = nn::ConvTransposeConfig {
        stride: k,
        ..Default::default()
    };
    nn::conv_transpose2d(vs, c, c, k, cfg)
}

fn upsample(x: &Tensor, size: [i64; 2]) -> Result<Tensor> {
    Ok(x.f_upsample_bilinear2d(size, true, None, None)?)
}

/// `ResidualConvUnit` (no batch norm): conv2(relu(conv1(relu(x)))) + relu(x).
#[derive(Debug)]
struct ResidualConvUnit {
    conv1: nn::Conv2D,
    conv2: nn::Conv2D,
}

impl ResidualConvUnit {
    fn new(vs: nn::Path, f: i64) -> Self {
        Self {
            conv1: conv2d(&vs / "conv1", f, f, 3, 1, 1),
            conv2: conv2d(&vs / "conv2", f, f, 3, 1, 1),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let x = x.relu();
        self.conv2.forward(&self.conv1.forward(&x).relu()) + x
    }
}

/// `FeatureFusionBlock`: (x + rcu1(skip)), rcu2, upsample (to `size` or 2x), 1x1 out_conv.
#[derive(Debug)]
struct FusionBlock {
    out_conv: nn::Conv2D,
    res_conf_unit1: Option<ResidualConvUnit>,
    res_conf_unit2: ResidualConvUnit,
}

impl FusionBlock {
    fn new(vs: nn::Path, f: i64, has_residual: bool) -> Self {
        Self {
            out_conv: conv2d(&vs / "out_conv", f, f, 1, 1, 0),
            res_conf_unit1: has_residual.then(|| ResidualConvUnit::new(&vs / "resConfUnit1", f)),
            res_conf_unit2: ResidualConvUnit::new(&vs / "resConfUnit2", f),
        }
    }

    fn forward(&self, x: &Tensor, skip: Option<&Tensor>, size: Option<[i64; 2]>) -> Result<Tensor> {
        // A new tensor, never an in-place add: `x` may be another block's output.
        let out = match (&self.res_conf_unit1, skip) {
            (Some(unit), Some(skip)) => x + unit.forward(skip),
            _ => x.shallow_clone(),
        };
        let out = self.res_conf_unit2.forward(&out);
        let size = match size {
            Some(s) => s,
            None => {
                let (_, _, h, w) = out.size4()?;
                [2 * h, 2 * w]
            }
        };
        Ok(self.out_conv.forward(&upsample(&out, size)?))
    }
}

/// The sinusoidal UV embedding added to a feature map [N, C, h, w] of an image W x H
/// (`_apply_pos_embed`: `create_uv_grid` and `position_grid_to_embed`).
fn apply_pos_embed(x: &Tensor, img_w: i64, img_h: i64) -> Result<Tensor> {
    let (_, c, h, w) = x.size4()?;
    let device = x.device();
    let aspect = img_w as f64 / img_h as f64;
    let diag = (aspect * aspect + 1.0).sqrt();
    let (span_x, span_y) = (aspect / diag, 1.0 / diag);
    let lin = |span: f64, n: i64| {
        let edge = span * (n - 1) as f64 / n as f64;
        Tensor::linspace(-edge, edge, n, (x.kind(), device))
    };
    // [h, w] grids of u (x) and v (y), in the feature map's dtype as in the reference.
    let u = lin(span_x, w)
        .unsqueeze(0)
        .expand([h, w], false)
        .reshape([-1]);
    let v = lin(span_y, h)
        .unsqueeze(1)
        .expand([h, w], false)
        .reshape([-1]);
    // make_sincos_pos_embed in f64: omega = 1 / omega_0^(arange(D/2) / (D/2)), D = C / 2.
    let half = c / 2;
    let omega = Tensor::arange(half / 2, (Kind::Double, device)) / (half as f64 / 2.0);
    let omega = Tensor::pow_scalar(POS_EMBED_OMEGA, &omega).reciprocal();
    let sincos = |p: &Tensor| {
        let out = p.to_kind(Kind::Double).unsqueeze(1) * omega.unsqueeze(0);
        Tensor::cat(&[out.sin(), out.cos()], 1).to_kind(Kind::Float)
    };
    let emb = Tensor::cat(&[sincos(&u), sincos(&v)], -1).view([h, w, c]);
    let emb = (emb * POS_EMBED_RATIO)
        .permute([2, 0, 1])
        .unsqueeze(0)
        .to_kind(x.kind());
    Ok(x + emb)
}

/// The resize after each projection: ConvTranspose 4x, ConvTranspose 2x, identity, conv /2.
#[derive(Debug)]
enum Resize {
    Up(nn::ConvTranspose2D),
    Identity,
    Down(nn::Conv2D),
}

impl Resize {
    fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            Resize::Up(c) => c.forward(x),
            Resize::Identity => x.shallow_clone(),
            Resize::Down(c) => c.forward(x),
        }
    }
}

/// `DPTHead`.
#[derive(Debug)]
pub struct DptHead {
    norm: nn::LayerNorm,
    projects: Vec<nn::Conv2D>,
    resize_layers: Vec<Resize>,
    layer_rn: Vec<nn::Conv2D>,
    /// refinenet1..4.
    refinenets: Vec<FusionBlock>,
    output_conv1: nn::Conv2D,
    output_conv2_0: nn::Conv2D,
    output_conv2_2: nn::Conv2D,
    layer_idx: Vec<usize>,
    patch_size: i64,
    activation: HeadActivation,
}

impl DptHead {
    /// Adds `norm`, `projects.*`, `resize_layers.{0,1,3}`, `scratch.*` under `vs`; the head
    /// predicts `output_dim` channels (the last a confidence) from tokens of width `dim_in`.
    pub fn new(
        vs: nn::Path,
        dim_in: i64,
        patch_size: i64,
        output_dim: i64,
        activation: HeadActivation,
        cfg: &DptConfig,
        norm_eps: f64,
    ) -> Self {
        let oc = &cfg.out_channels;
        let f = cfg.features;
        let scratch = &vs / "scratch";
        let rl = &vs / "resize_layers";
        Self {
            norm: layer_norm(&vs / "norm", dim_in, norm_eps),
            projects: oc
                .iter()
                .enumerate()
                .map(|(i, &o)| conv2d(&vs / "projects" / i, dim_in, o, 1, 1, 0))
                .collect(),
            resize_layers: vec![
                Resize::Up(conv_transpose(&rl / 0, oc[0], 4)),
                Resize::Up(conv_transpose(&rl / 1, oc[1], 2)),
                Resize::Identity,
                Resize::Down(conv2d(&rl / 3, oc[3], oc[3], 3, 2, 1)),
            ],
            layer_rn: oc
                .iter()
                .enumerate()
                .map(|(i, &o)| conv_no_bias(&scratch / format!("layer{}_rn", i + 1), o, f))
                .collect(),
            refinenets: (1..=4)
                .map(|i| FusionBlock::new(&scratch / format!("refinenet{i}"), f, i != 4))
                .collect(),
            output_conv1: conv2d(&scratch / "output_conv1", f, f / 2, 3, 1, 1),
            output_conv2_0: conv2d(
                &scratch / "output_conv2" / 0,
                f / 2,
                cfg.head_features_2,
                3,
                1,
                1,
            ),
            output_conv2_2: conv2d(
                &scratch / "output_conv2" / 2,
                cfg.head_features_2,
                output_dim,
                1,
                1,
                0,
            ),
            layer_idx: cfg.intermediate_layer_idx.clone(),
            patch_size,
            activation,
        }
    }

    /// Prediction [S, H, W, output_dim - 1] and confidence [S, H, W] from the aggregator
    /// `layers` (indexed as in the aggregator; patch tokens from `patch_start` on), run over
    /// `chunk` frames at a time.
    pub fn forward(
        &self,
        layers: &BTreeMap<usize, Tensor>,
        patch_start: i64,
        h: i64,
        w: i64,
        chunk: i64,
    ) -> Result<(Tensor, Tensor)> {
        let mut inputs = Vec::with_capacity(self.layer_idx.len());
        for i in &self.layer_idx {
            let t = layers
                .get(i)
                .ok_or_else(|| Error::Input(format!("DPT head needs aggregator layer {i}")))?;
            inputs.push(t);
        }
        let s = inputs[0].size()[0];
        let mut preds = Vec::new();
        let mut confs = Vec::new();
        let mut start = 0;
        while start < s {
            let n = chunk.min(s - start);
            let (p, c) = self.forward_frames(&inputs, patch_start, h, w, start, n)?;
            preds.push(p);
            confs.push(c);
            start += n;
        }
        Ok((Tensor::cat(&preds, 0), Tensor::cat(&confs, 0)))
    }

    fn forward_frames(
        &self,
        inputs: &[&Tensor],
        patch_start: i64,
        h: i64,
        w: i64,
        start: i64,
        n: i64,
    ) -> Result<(Tensor, Tensor)> {
        let (ph, pw) = (h / self.patch_size, w / self.patch_size);
        let mut feats = Vec::with_capacity(4);
        for (k, t) in inputs.iter().enumerate() {
            let tokens = t.narrow(0, start, n);
            let p = tokens.size()[1];
            let x = self
                .norm
                .forward(&tokens.narrow(1, patch_start, p - patch_start));
            let c = x.size()[2];
            let x = x.permute([0, 2, 1]).reshape([n, c, ph, pw]);
            let x = apply_pos_embed(&self.projects[k].forward(&x), w, h)?;
            feats.push(self.resize_layers[k].forward(&x));
        }
        let rn: Vec<Tensor> = feats
            .iter()
            .zip(&self.layer_rn)
            .map(|(x, conv)| conv.forward(x))
            .collect();
        let hw = |t: &Tensor| -> Result<[i64; 2]> {
            let (_, _, a, b) = t.size4()?;
            Ok([a, b])
        };
        let r = &self.refinenets;
        let out = r[3].forward(&rn[3], None, Some(hw(&rn[2])?))?;
        let out = r[2].forward(&out, Some(&rn[2]), Some(hw(&rn[1])?))?;
        let out = r[1].forward(&out, Some(&rn[1]), Some(hw(&rn[0])?))?;
        let out = r[0].forward(&out, Some(&rn[0]), None)?;
        let out = self.output_conv1.forward(&out);
        let out = upsample(&out, [ph * self.patch_size, pw * self.patch_size])?;
        let out = apply_pos_embed(&out, w, h)?;
        let out = self
            .output_conv2_2
            .forward(&self.output_conv2_0.forward(&out).relu());
        // activate_head: channels last, prediction channels then the confidence.
        let fmap = out.permute([0, 2, 3, 1]);
        let ch = fmap.size()[3];
        let y = fmap.narrow(3, 0, ch - 1);
        let conf = fmap.select(3, ch - 1).exp() + 1.0;
        let pred = match self.activation {
            HeadActivation::Exp => y.exp(),
            HeadActivation::InvLog => y.sign() * y.abs().expm1(),
        };
        Ok((pred, conf))
    }
}
