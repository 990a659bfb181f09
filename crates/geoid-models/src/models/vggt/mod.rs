//! VGGT, the Visual Geometry Grounded Transformer (Wang et al., CVPR 2025), ported from
//! facebookresearch/vggt at commit 44b3afb (`vggt/models/vggt.py`, `VGGT`) without the track
//! head: a DINOv2-with-registers patch embed, the alternating frame/global [`aggregator`], the
//! iterative [`camera_head`], and the [`dpt`] depth and point heads; [`geometry`] turns the pose
//! encoding into cameras and unprojects depth.
//!
//! Every dimension is a field of [`VggtConfig`], whose default is the released VGGT-1B; the
//! state-dict names are those of the checkpoint (`facebook/VGGT-1B`, `model.safetensors`, minus
//! the `track_head.*` tensors).

pub mod aggregator;
pub mod block;
pub mod camera_head;
mod config;
pub mod dino;
pub mod dpt;
pub mod geometry;
pub mod rope;

use std::collections::BTreeMap;

use tch::{nn, Kind, Tensor};

use crate::error::{Error, Result};
pub use config::{CameraConfig, DinoConfig, DptConfig, VggtConfig};

use aggregator::Aggregator;
use camera_head::CameraHead;
use dpt::{DptHead, HeadActivation};

/// What [`Vggt::forward`] returns for S frames of H x W (the reference's batch axis dropped).
#[derive(Debug)]
pub struct VggtOutput {
    /// Pose encoding of the last iteration [S, 9]: T (3), quaternion xyzw (4), fov_h, fov_w.
    pub pose_enc: Tensor,
    /// Pose encoding after each refinement iteration, [S, 9] each.
    pub pose_enc_list: Vec<Tensor>,
    /// Camera-from-world [R | t] [S, 3, 4] (OpenCV axes, world = first camera).
    pub extrinsic: Tensor,
    /// Pinhole intrinsics in pixels [S, 3, 3].
    pub intrinsic: Tensor,
    /// Depth [S, H, W, 1].
    pub depth: Tensor,
    /// Depth confidence [S, H, W].
    pub depth_conf: Tensor,
    /// World points [S, H, W, 3] from the point head.
    pub world_points: Tensor,
    /// Point confidence [S, H, W].
    pub world_points_conf: Tensor,
    /// DINO's normed patch tokens [S, P, C] (`x_norm_patchtokens`).
    pub dino_patch_tokens: Tensor,
    /// The kept aggregator layers ([`VggtConfig::kept_layers`]) by index, [S, 5 + P, 2C] each.
    pub aggregator_layers: BTreeMap<usize, Tensor>,
}

/// VGGT without the track head.
#[derive(Debug)]
pub struct Vggt {
    aggregator: Aggregator,
    camera_head: CameraHead,
    depth_head: DptHead,
    point_head: DptHead,
    /// The config it was built from.
    pub config: VggtConfig,
}

impl Vggt {
    /// What the reference's bf16 (or f16) autocast does, made permanent: the aggregator's linear
    /// and convolution weights are stored in `kind` (half the memory), so those layers and the
    /// attention run in it, while its LayerNorms, LayerScales, tokens and position embedding -
    /// and with them the residual stream - stay f32, and the heads run in f32 as the reference
    /// runs them (autocast disabled).
    pub fn autocast(&self, kind: Kind) {
        self.aggregator.store_linear_in(kind);
    }

    /// Adds every parameter under `vs` (the checkpoint's root: `aggregator.*`, `camera_head.*`,
    /// `depth_head.*`, `point_head.*`).
    pub fn new(vs: nn::Path, cfg: &VggtConfig) -> Result<Self> {
        cfg.validate()?;
        let dim_in = 2 * cfg.embed_dim;
        Ok(Self {
            aggregator: Aggregator::new(&vs / "aggregator", cfg),
            camera_head: CameraHead::new(&vs / "camera_head", dim_in, cfg),
            depth_head: DptHead::new(
                &vs / "depth_head",
                dim_in,
                cfg.patch_size,
                2,
                HeadActivation::Exp,
                &cfg.dpt,
                cfg.norm_eps,
            ),
            point_head: DptHead::new(
                &vs / "point_head",
                dim_in,
                cfg.patch_size,
                4,
                HeadActivation::InvLog,
                &cfg.dpt,
                cfg.norm_eps,
            ),
            config: cfg.clone(),
        })
    }

    /// Runs the model on `images` [S, 3, H, W] in [0, 1] (H and W multiples of the patch size;
    /// ImageNet normalisation happens inside). Call it under `tch::no_grad` for inference.
    pub fn forward(&self, images: &Tensor) -> Result<VggtOutput> {
        let size = images.size();
        let p = self.config.patch_size;
        if size.len() != 4 || size[0] < 1 || size[1] != 3 {
            return Err(Error::Input(format!(
                "VGGT takes images [S, 3, H, W], got {size:?}"
            )));
        }
        let (h, w) = (size[2], size[3]);
        if h < p || w < p || h % p != 0 || w % p != 0 {
            return Err(Error::Input(format!(
                "VGGT needs H and W to be multiples of the patch size {p}, got {h} x {w}"
            )));
        }
        if !matches!(
            images.kind(),
            Kind::Float | Kind::Double | Kind::Half | Kind::BFloat16
        ) {
            return Err(Error::Input(format!(
                "VGGT takes floating-point images, got {:?}",
                images.kind()
            )));
        }
        let agg = self
            .aggregator
            .forward(images, &self.config.kept_layers())?;
        let last = agg
            .layers
            .get(&(self.config.depth as usize - 1))
            .ok_or_else(|| Error::Input("last aggregator layer missing".into()))?;
        let pose_enc_list = self.camera_head.forward(last)?;
        let pose_enc = pose_enc_list
            .last()
            .ok_or_else(|| Error::Input("camera head ran no iteration".into()))?
            .shallow_clone();
        let (extrinsic, intrinsic) = geometry::pose_encoding_to_extri_intri(&pose_enc, h, w)?;
        let patch_start = 1 + self.config.num_register_tokens;
        let chunk = self.config.dpt.frames_chunk_size;
        let (depth, depth_conf) = self
            .depth_head
            .forward(&agg.layers, patch_start, h, w, chunk)?;
        let (world_points, world_points_conf) =
            self.point_head
                .forward(&agg.layers, patch_start, h, w, chunk)?;
        Ok(VggtOutput {
            pose_enc,
            pose_enc_list,
            extrinsic,
            intrinsic,
            depth,
            depth_conf,
            world_points,
            world_points_conf,
            dino_patch_tokens: agg.dino_patch_tokens,
            aggregator_layers: agg.layers,
        })
    }
}
