//! The camera head (`vggt/heads/camera_head.py`, `CameraHead.trunk_fn`, and `head_act.py`
//! `activate_pose`): the last layer's camera tokens, LayerNormed, attend across frames through a
//! trunk of blocks; each refinement iteration modulates them (adaLN: shift, scale, gate) with an
//! embedding of the previous raw prediction (a learned empty pose at first) and adds a delta.
//! The activated encoding is [T (linear), quaternion (linear), ReLU(fov_h, fov_w)].

use tch::{nn, nn::Module, Tensor};

use super::block::{Block, BlockConfig, Mlp};
use super::config::VggtConfig;
use crate::error::Result;
use crate::nn::{layer_norm, linear};

/// Length of the `absT_quaR_FoV` pose encoding.
pub const POSE_DIM: i64 = 9;

/// `CameraHead` for `absT_quaR_FoV`.
#[derive(Debug)]
pub struct CameraHead {
    trunk: Vec<Block>,
    token_norm: nn::LayerNorm,
    trunk_norm: nn::LayerNorm,
    empty_pose_tokens: Tensor,
    embed_pose: nn::Linear,
    pose_ln_modulation: nn::Linear,
    adaln_eps: f64,
    pose_branch: Mlp,
    num_iterations: i64,
}

/// LayerNorm eps of the affine-free adaLN norm (`adaln_norm`).
const ADALN_EPS: f64 = 1e-6;

impl CameraHead {
    /// Adds `trunk.*`, `token_norm`, `trunk_norm`, `empty_pose_tokens`, `embed_pose`,
    /// `poseLN_modulation.1`, `pose_branch.*` under `vs`; `dim_in` = 2 x aggregator width.
    pub fn new(vs: nn::Path, dim_in: i64, cfg: &VggtConfig) -> Self {
        let c = &cfg.camera;
        let block = BlockConfig {
            dim: dim_in,
            num_heads: c.num_heads,
            mlp_ratio: c.mlp_ratio,
            init_values: c.init_values,
            qk_norm: false,
            eps: cfg.norm_eps,
        };
        Self {
            trunk: (0..c.trunk_depth)
                .map(|i| Block::new(&vs / "trunk" / i, &block))
                .collect(),
            token_norm: layer_norm(&vs / "token_norm", dim_in, cfg.norm_eps),
            trunk_norm: layer_norm(&vs / "trunk_norm", dim_in, cfg.norm_eps),
            empty_pose_tokens: vs.var("empty_pose_tokens", &[1, 1, POSE_DIM], nn::Init::Const(0.0)),
            embed_pose: linear(&vs / "embed_pose", POSE_DIM, dim_in, true),
            pose_ln_modulation: linear(&vs / "poseLN_modulation" / 1, dim_in, 3 * dim_in, true),
            adaln_eps: ADALN_EPS,
            pose_branch: Mlp::new(&vs / "pose_branch", dim_in, dim_in / 2, POSE_DIM),
            num_iterations: c.num_iterations,
        }
    }

    /// The activated pose encoding [S, 9] after each iteration, from the last aggregator layer
    /// [S, P, 2C] (token 0 of each frame is its camera token).
    pub fn forward(&self, last_layer: &Tensor) -> Result<Vec<Tensor>> {
        let (s, _, c) = last_layer.size3()?;
        // [1, S, C]: the trunk attends across the frames.
        let tokens = self
            .token_norm
            .forward(&last_layer.select(1, 0).unsqueeze(0));
        let normed = tokens.layer_norm([c], None::<Tensor>, None::<Tensor>, self.adaln_eps, true);
        let mut raw: Option<Tensor> = None;
        let mut out = Vec::with_capacity(self.num_iterations as usize);
        for _ in 0..self.num_iterations {
            let input = match &raw {
                None => self
                    .embed_pose
                    .forward(&self.empty_pose_tokens.expand([1, s, POSE_DIM], false)),
                Some(p) => self.embed_pose.forward(p),
            };
            let m = self.pose_ln_modulation.forward(&input.silu()).chunk(3, -1);
            let (shift, scale, gate) = (&m[0], &m[1], &m[2]);
            let mut x = gate * (&normed * (scale + 1.0) + shift) + &tokens;
            for blk in &self.trunk {
                x = blk.forward(&x, None);
            }
            let delta = self.pose_branch.forward(&self.trunk_norm.forward(&x));
            let pred = match raw.take() {
                None => delta,
                Some(p) => p + delta,
            };
            out.push(activate_pose(&pred).squeeze_dim(0));
            raw = Some(pred);
        }
        Ok(out)
    }
}

/// `activate_pose` with translation and quaternion linear and the field of view through ReLU.
pub fn activate_pose(pred: &Tensor) -> Tensor {
    Tensor::cat(
        &[
            pred.narrow(-1, 0, 7),
            pred.narrow(-1, 7, POSE_DIM - 7).relu(),
        ],
        -1,
    )
}
