//! The CLIP text encoder (transformers `models/clip/modeling_clip.py`, `CLIPTextModel`), enough
//! to embed a prompt: token + position embeddings, causal pre-norm transformer layers, final
//! LayerNorm; the last hidden state is what Stable Diffusion UNets attend to.

use std::path::Path;

use serde::Deserialize;
use tch::{nn, nn::Module, Tensor};

use super::attention::multi_head_attention;
use crate::config::{read_config, unsupported};
use crate::error::{Error, Result};
use crate::nn::{layer_norm, linear};

/// The fields of a transformers `CLIPTextConfig` (`text_encoder/config.json`) this port reads.
#[derive(Debug, Clone, Deserialize)]
#[serde(default)]
#[allow(missing_docs)]
pub struct ClipTextConfig {
    pub vocab_size: i64,
    pub hidden_size: i64,
    pub intermediate_size: i64,
    pub num_hidden_layers: i64,
    pub num_attention_heads: i64,
    pub max_position_embeddings: i64,
    pub hidden_act: String,
    pub layer_norm_eps: f64,
    /// RGB<->X's pipeline masks the padding out of the prompt's attention when this is set.
    pub use_attention_mask: bool,
}

impl Default for ClipTextConfig {
    fn default() -> Self {
        Self {
            vocab_size: 49408,
            hidden_size: 512,
            intermediate_size: 2048,
            num_hidden_layers: 12,
            num_attention_heads: 8,
            max_position_embeddings: 77,
            hidden_act: "quick_gelu".into(),
            layer_norm_eps: 1e-5,
            use_attention_mask: false,
        }
    }
}

impl ClipTextConfig {
    /// The OpenCLIP ViT-H text tower of Stable Diffusion 2 (`stabilityai/stable-diffusion-2`,
    /// `text_encoder/config.json`), which Marigold and RGB<->X ship.
    pub fn stable_diffusion_2() -> Self {
        Self {
            hidden_size: 1024,
            intermediate_size: 4096,
            num_hidden_layers: 23,
            num_attention_heads: 16,
            hidden_act: "gelu".into(),
            ..Self::default()
        }
    }

    /// Reads `config.json`, refusing what the port does not implement.
    pub fn from_file(path: &Path) -> Result<Self> {
        let cfg: Self = read_config(path)?;
        if cfg.hidden_act != "gelu" && cfg.hidden_act != "quick_gelu" {
            return Err(unsupported(path, "hidden_act", &cfg.hidden_act));
        }
        if cfg.use_attention_mask {
            return Err(unsupported(path, "use_attention_mask", true));
        }
        if cfg.num_attention_heads <= 0 || cfg.hidden_size % cfg.num_attention_heads != 0 {
            return Err(Error::format(
                path,
                "hidden_size must be a multiple of num_attention_heads",
            ));
        }
        Ok(cfg)
    }
}

#[derive(Debug)]
struct EncoderLayer {
    layer_norm1: nn::LayerNorm,
    q_proj: nn::Linear,
    k_proj: nn::Linear,
    v_proj: nn::Linear,
    out_proj: nn::Linear,
    layer_norm2: nn::LayerNorm,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

impl EncoderLayer {
    fn new(vs: nn::Path, cfg: &ClipTextConfig) -> Self {
        let d = cfg.hidden_size;
        let attn = &vs / "self_attn";
        let mlp = &vs / "mlp";
        Self {
            layer_norm1: layer_norm(&vs / "layer_norm1", d, cfg.layer_norm_eps),
            q_proj: linear(&attn / "q_proj", d, d, true),
            k_proj: linear(&attn / "k_proj", d, d, true),
            v_proj: linear(&attn / "v_proj", d, d, true),
            out_proj: linear(&attn / "out_proj", d, d, true),
            layer_norm2: layer_norm(&vs / "layer_norm2", d, cfg.layer_norm_eps),
            fc1: linear(&mlp / "fc1", d, cfg.intermediate_size, true),
            fc2: linear(&mlp / "fc2", cfg.intermediate_size, d, true),
        }
    }
}

/// `CLIPTextModel` without the pooler (nothing here uses it).
#[derive(Debug)]
pub struct ClipTextModel {
    token_embedding: nn::Embedding,
    position_embedding: nn::Embedding,
    layers: Vec<EncoderLayer>,
    final_layer_norm: nn::LayerNorm,
    /// The config it was built from.
    pub config: ClipTextConfig,
}

impl ClipTextModel {
    /// Adds every parameter under `vs`: the `text_model` prefix of transformers 4 exports, or
    /// the root of transformers 5 ones, which drop it.
    pub fn new(tm: nn::Path, cfg: &ClipTextConfig) -> Self {
        let emb = &tm / "embeddings";
        let d = cfg.hidden_size;
        let e = Default::default();
        Self {
            token_embedding: nn::embedding(&emb / "token_embedding", cfg.vocab_size, d, e),
            position_embedding: nn::embedding(
                &emb / "position_embedding",
                cfg.max_position_embeddings,
                d,
                e,
            ),
            layers: (0..cfg.num_hidden_layers)
                .map(|i| EncoderLayer::new(&tm / "encoder" / "layers" / i, cfg))
                .collect(),
            final_layer_norm: layer_norm(&tm / "final_layer_norm", d, cfg.layer_norm_eps),
            config: cfg.clone(),
        }
    }

    /// Last hidden state [B, L, hidden] of token ids [B, L] (int64).
    pub fn forward(&self, ids: &Tensor) -> Result<Tensor> {
        let (_, len) = ids.size2()?;
        if len > self.config.max_position_embeddings {
            return Err(Error::Input(format!(
                "{len} tokens, the text encoder takes at most {}",
                self.config.max_position_embeddings
            )));
        }
        let positions = Tensor::arange(len, (tch::Kind::Int64, ids.device()));
        let mut x = self.token_embedding.forward(ids)
            + self.position_embedding.forward(&positions).unsqueeze(0);
        let heads = self.config.num_attention_heads;
        for l in &self.layers {
            let h = l.layer_norm1.forward(&x);
            let (q, k, v) = (
                l.q_proj.forward(&h),
                l.k_proj.forward(&h),
                l.v_proj.forward(&h),
            );
            x = l
                .out_proj
                .forward(&multi_head_attention(&q, &k, &v, heads, true, false))
                + x;
            let h = l.fc1.forward(&l.layer_norm2.forward(&x));
            let h = if self.config.hidden_act == "gelu" {
                h.gelu("none")
            } else {
                &h * (&h * 1.702).sigmoid()
            };
            x = l.fc2.forward(&h) + x;
        }
        Ok(self.final_layer_norm.forward(&x))
    }
}
