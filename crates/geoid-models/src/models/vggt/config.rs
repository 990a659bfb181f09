//! VGGT's configuration: the reference's architecture as defaults, read from a Hub
//! `config.json` when one is given.

use std::path::Path;

use serde::Deserialize;

use crate::config::read_json;
use crate::error::{Error, Result};

/// The DINOv2-with-registers patch embed (`vggt/layers/vision_transformer.py`,
/// `DinoVisionTransformer` as `vit_large` builds it in `Aggregator.__build_patch_embed__`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default)]
pub struct DinoConfig {
    /// Token width; must equal the aggregator's `embed_dim`.
    pub embed_dim: i64,
    /// Number of transformer blocks.
    pub depth: i64,
    /// Attention heads per block.
    pub num_heads: i64,
    /// MLP hidden width over `embed_dim`.
    pub mlp_ratio: f64,
    /// Register tokens after the class token.
    pub num_register_tokens: i64,
    /// LayerScale init; 0 means no LayerScale (no `ls1`/`ls2` tensors).
    pub init_values: f64,
    /// Antialiased bicubic interpolation of the position embedding.
    pub interpolate_antialias: bool,
    /// DINO's interpolation offset; 0 interpolates to the output size, as VGGT does.
    pub interpolate_offset: f64,
    /// LayerNorm epsilon of the blocks and the final norm.
    pub norm_eps: f64,
}

impl Default for DinoConfig {
    fn default() -> Self {
        Self {
            embed_dim: 1024,
            depth: 24,
            num_heads: 16,
            mlp_ratio: 4.0,
            num_register_tokens: 4,
            init_values: 1.0,
            interpolate_antialias: true,
            interpolate_offset: 0.0,
            norm_eps: 1e-6,
        }
    }
}

/// The DPT heads (`vggt/heads/dpt_head.py`, `DPTHead`); depth and point heads share it.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default)]
pub struct DptConfig {
    /// Width of the fusion blocks.
    pub features: i64,
    /// Channels of the four projected aggregator layers.
    pub out_channels: Vec<i64>,
    /// The four aggregator layers the heads read.
    pub intermediate_layer_idx: Vec<usize>,
    /// Width of the last hidden convolution (`head_features_2`, fixed at 32 in the reference).
    pub head_features_2: i64,
    /// Frames per chunk when running the heads (`frames_chunk_size`).
    pub frames_chunk_size: i64,
}

impl Default for DptConfig {
    fn default() -> Self {
        Self {
            features: 256,
            out_channels: vec![256, 512, 1024, 1024],
            intermediate_layer_idx: vec![4, 11, 17, 23],
            head_features_2: 32,
            frames_chunk_size: 8,
        }
    }
}

/// The camera head (`vggt/heads/camera_head.py`, `CameraHead`, pose encoding `absT_quaR_FoV`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default)]
pub struct CameraConfig {
    /// Transformer blocks of the trunk.
    pub trunk_depth: i64,
    /// Attention heads of the trunk.
    pub num_heads: i64,
    /// MLP hidden width over the token width.
    pub mlp_ratio: f64,
    /// LayerScale init of the trunk blocks.
    pub init_values: f64,
    /// Refinement iterations (`num_iterations`).
    pub num_iterations: i64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            trunk_depth: 4,
            num_heads: 16,
            mlp_ratio: 4.0,
            init_values: 0.01,
            num_iterations: 4,
        }
    }
}

/// The dimensions of VGGT (`VGGT.__init__` and `Aggregator.__init__`); the default is VGGT-1B.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default)]
pub struct VggtConfig {
    /// Image size the position embedding was trained for (grid `img_size / patch_size`).
    pub img_size: i64,
    /// Patch side in pixels.
    pub patch_size: i64,
    /// Aggregator token width (the heads see twice this).
    pub embed_dim: i64,
    /// Number of frame blocks (= number of global blocks).
    pub depth: i64,
    /// Attention heads of the aggregator blocks.
    pub num_heads: i64,
    /// MLP hidden width over `embed_dim` in the aggregator.
    pub mlp_ratio: f64,
    /// Register tokens per frame in the aggregator.
    pub num_register_tokens: i64,
    /// RoPE base frequency; 0 or less disables RoPE.
    pub rope_freq: f64,
    /// LayerScale init of the aggregator blocks.
    pub init_values: f64,
    /// LayerNorm on q and k per head before RoPE.
    pub qk_norm: bool,
    /// LayerNorm epsilon of the aggregator blocks (and of the heads' norms).
    pub norm_eps: f64,
    /// The patch embed.
    pub dino: DinoConfig,
    /// The depth and point heads.
    pub dpt: DptConfig,
    /// The camera head.
    pub camera: CameraConfig,
    /// The heads the Hub config switches (`VGGT(enable_camera=..., ...)`); geoid needs these
    /// three, and skips the track head whatever `enable_track` says.
    pub enable_camera: bool,
    /// See `enable_camera`.
    pub enable_depth: bool,
    /// See `enable_camera`.
    pub enable_point: bool,
}

impl Default for VggtConfig {
    fn default() -> Self {
        Self {
            img_size: 518,
            patch_size: 14,
            embed_dim: 1024,
            depth: 24,
            num_heads: 16,
            mlp_ratio: 4.0,
            num_register_tokens: 4,
            rope_freq: 100.0,
            init_values: 0.01,
            qk_norm: true,
            norm_eps: 1e-5,
            dino: DinoConfig::default(),
            dpt: DptConfig::default(),
            camera: CameraConfig::default(),
            enable_camera: true,
            enable_depth: true,
            enable_point: true,
        }
    }
}

impl VggtConfig {
    /// VGGT-1B (`facebook/VGGT-1B`, `VGGT()` with its default arguments; the checkpoint ships
    /// no config of its own).
    pub fn vggt_1b() -> Self {
        Self::default()
    }

    /// Reads a config JSON with the fields of [`VggtConfig`] (missing ones take the VGGT-1B
    /// values), at the top level or under a `config` key (the fixture's form), and checks it.
    pub fn from_file(path: &Path) -> Result<Self> {
        let value: serde_json::Value = read_json(path)?;
        let value = value.get("config").cloned().unwrap_or(value);
        let cfg: Self = crate::config::parse_config(path, value)?;
        for (head, on) in [
            ("enable_camera", cfg.enable_camera),
            ("enable_depth", cfg.enable_depth),
            ("enable_point", cfg.enable_point),
        ] {
            if !on {
                return Err(Error::format(
                    path,
                    format!("{head} is false: geoid needs VGGT's camera, depth and point heads"),
                ));
            }
        }
        cfg.validate()
            .map_err(|e| Error::format(path, e.to_string()))?;
        Ok(cfg)
    }

    /// Checks that the dimensions fit together.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Input(format!("VGGT config: {m}")));
        if self.patch_size <= 0 || self.img_size % self.patch_size != 0 {
            return bad(format!(
                "img_size {} must be a positive multiple of patch_size {}",
                self.img_size, self.patch_size
            ));
        }
        if self.dino.embed_dim != self.embed_dim {
            return bad(format!(
                "dino.embed_dim {} must equal embed_dim {}",
                self.dino.embed_dim, self.embed_dim
            ));
        }
        let heads_ok = |d: i64, h: i64| h > 0 && d % h == 0;
        if !heads_ok(self.embed_dim, self.num_heads)
            || !heads_ok(self.dino.embed_dim, self.dino.num_heads)
            || !heads_ok(2 * self.embed_dim, self.camera.num_heads)
        {
            return bad("every width must be a multiple of its number of heads".into());
        }
        if self.rope_freq > 0.0 && (self.embed_dim / self.num_heads) % 4 != 0 {
            return bad(format!(
                "2D RoPE needs a head dim divisible by 4, got {}",
                self.embed_dim / self.num_heads
            ));
        }
        if self.depth <= 0 {
            return bad("depth must be positive".into());
        }
        if self.dpt.out_channels.len() != 4 || self.dpt.intermediate_layer_idx.len() != 4 {
            return bad("dpt.out_channels and dpt.intermediate_layer_idx need 4 entries".into());
        }
        if let Some(i) = self
            .dpt
            .intermediate_layer_idx
            .iter()
            .find(|&&i| i as i64 >= self.depth)
        {
            return bad(format!(
                "dpt layer {i} does not exist (depth {})",
                self.depth
            ));
        }
        if self.dpt.features % 2 != 0 || self.dpt.frames_chunk_size <= 0 {
            return bad("dpt.features must be even and frames_chunk_size positive".into());
        }
        if self.camera.num_iterations <= 0 {
            return bad("camera.num_iterations must be positive".into());
        }
        Ok(())
    }

    /// The aggregator layers the heads read: the DPT layers and the last one (camera head).
    pub fn kept_layers(&self) -> Vec<usize> {
        let mut keep = self.dpt.intermediate_layer_idx.clone();
        keep.push(self.depth as usize - 1);
        keep.sort_unstable();
        keep.dedup();
        keep
    }
}
