//! The empty-prompt text embedding, computed once per text encoder and kept next to its
//! weights (or in the user's cache when that folder is read-only), so later runs neither load
//! nor run the 1.3 GB encoder.

use std::path::{Path, PathBuf};

use geoid_core::io::safetensors::{SafetensorsFile, SafetensorsWriter, TensorData};
use geoid_core::rng::hash_str;
use tch::{Device, Kind, Tensor};

use super::components;
use crate::error::{Error, Result};

/// File name of the cached embedding.
pub const CACHE_FILE: &str = "geoid_empty_prompt_embedding.safetensors";

/// What the cached embedding was computed from; a mismatch recomputes it.
fn fingerprint(weights: &Path, ids: &[i64]) -> Result<String> {
    let meta = std::fs::metadata(weights).map_err(|e| Error::io(weights, e))?;
    let mtime = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos());
    Ok(format!(
        "{} bytes, modified {mtime}, tokens {ids:?}",
        meta.len()
    ))
}

/// Candidate cache files: next to the weights, then the user cache.
fn candidates(model_root: &Path) -> Vec<PathBuf> {
    let mut out = vec![model_root.join("text_encoder").join(CACHE_FILE)];
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")));
    if let Some(base) = base {
        let root = model_root
            .canonicalize()
            .unwrap_or_else(|_| model_root.to_path_buf());
        let key = format!("{:016x}", hash_str(&root.to_string_lossy()));
        out.push(
            base.join("geoid")
                .join("text-embeddings")
                .join(format!("{key}.safetensors")),
        );
    }
    out
}

/// The last hidden state [1, L, D] (f32, CPU) of the empty prompt for the pipeline at
/// `model_root`: from the cache when it matches the text encoder's weights, else computed and
/// cached.
pub fn empty_prompt_embedding(model_root: &Path, variant: Option<&str>) -> Result<Tensor> {
    let te_dir = model_root.join("text_encoder");
    let weights =
        crate::weights::component_file(&te_dir, components::TRANSFORMERS_WEIGHTS, variant)?;
    let (bos, eos) = components::clip_special_tokens(&model_root.join("tokenizer"))?;
    let ids = [bos, eos];
    let print = fingerprint(&weights, &ids)?;
    let places = candidates(model_root);
    for path in &places {
        if let Some(t) = read_cached(path, &print) {
            tracing::debug!("empty-prompt embedding from {}", path.display());
            return Ok(t);
        }
    }
    tracing::info!(
        "computing the empty-prompt embedding with {}",
        weights.display()
    );
    let encoder = components::text_encoder(&te_dir, variant, Device::Cpu)?;
    let emb = tch::no_grad(|| {
        encoder
            .model
            .forward(&Tensor::from_slice(&ids).unsqueeze(0))
    })?;
    let emb = emb.to_kind(Kind::Float).contiguous();
    let shape: Vec<usize> = emb.size().iter().map(|&d| d as usize).collect();
    let data = Vec::<f32>::try_from(emb.flatten(0, -1))?;
    for path in &places {
        let mut w = SafetensorsWriter::new();
        w.add("embedding", &shape, TensorData::F32(&data));
        w.metadata("source", print.clone());
        match w.write(path) {
            Ok(()) => {
                tracing::debug!("cached the empty-prompt embedding in {}", path.display());
                break;
            }
            Err(e) => tracing::debug!("cannot cache the embedding at {}: {e}", path.display()),
        }
    }
    Ok(emb)
}

fn read_cached(path: &Path, print: &str) -> Option<Tensor> {
    let mut f = SafetensorsFile::open(path).ok()?;
    if f.metadata("source") != Some(print) {
        return None;
    }
    let (shape, data) = f.read_f32("embedding").ok()?;
    let shape: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
    Some(Tensor::from_slice(&data).reshape(&shape))
}
