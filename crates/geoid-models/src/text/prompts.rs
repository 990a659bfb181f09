//! Prompt embeddings (Marigold's empty prompt, RGB<->X's five), computed once per text encoder
//! and kept next to its weights (or in the user's cache when that folder is read-only), so
//! later runs neither load nor run the 1.3 GB encoder.

use std::path::{Path, PathBuf};

use geoid_core::io::safetensors::{SafetensorsFile, SafetensorsWriter, TensorData};
use geoid_core::rng::hash_str;
use tch::{Device, Kind, Tensor};

use crate::error::{Error, Result};
use crate::pipelines::components;
use crate::text::tokenizer::ClipTokenizer;

/// File name of the cached embedding of the prompt labelled `label` (e.g. `empty`).
pub fn cache_file(label: &str) -> String {
    format!("geoid_{label}_prompt_embedding.safetensors")
}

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
fn candidates(model_root: &Path, label: &str) -> Vec<PathBuf> {
    let mut out = vec![model_root.join("text_encoder").join(cache_file(label))];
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
                .join(format!("{key}-{label}.safetensors")),
        );
    }
    out
}

/// The last hidden state [1, L, D] (f32, CPU) of the empty prompt for the pipeline at
/// `model_root`, tokenised without padding (`[BOS, EOS]`), as Marigold conditions on it.
pub fn empty_prompt_embedding(model_root: &Path, variant: Option<&str>) -> Result<Tensor> {
    let tokenizer = ClipTokenizer::from_dir(&model_root.join("tokenizer"))?;
    let ids = tokenizer.encode("");
    prompt_embeddings(model_root, variant, &[("empty", ids)])?
        .pop()
        .ok_or_else(|| Error::Input("no prompt embedded".into()))
}

/// The last hidden states [1, L, D] (f32, CPU) of the token sequences `prompts` (a label for
/// the cache file, the ids): each from the cache when it matches the text encoder's weights,
/// else computed - the encoder is loaded only when one is missing - and cached.
pub fn prompt_embeddings(
    model_root: &Path,
    variant: Option<&str>,
    prompts: &[(&str, Vec<i64>)],
) -> Result<Vec<Tensor>> {
    let te_dir = model_root.join("text_encoder");
    let weights =
        crate::weights::component_file(&te_dir, components::TRANSFORMERS_WEIGHTS, variant)?;
    let mut encoder = None;
    let mut out = Vec::with_capacity(prompts.len());
    for (label, ids) in prompts {
        let print = fingerprint(&weights, ids)?;
        let places = candidates(model_root, label);
        if let Some(t) = places.iter().find_map(|p| read_cached(p, &print)) {
            tracing::debug!("{label} prompt embedding from the cache");
            out.push(t);
            continue;
        }
        let enc = match encoder.take() {
            Some(e) => e,
            None => {
                tracing::info!("computing prompt embeddings with {}", weights.display());
                components::text_encoder(&te_dir, variant, Device::Cpu)?
            }
        };
        let emb = tch::no_grad(|| enc.model.forward(&Tensor::from_slice(ids).unsqueeze(0)))?;
        encoder = Some(enc);
        let emb = emb.to_kind(Kind::Float).contiguous();
        write_cache(&places, &print, &emb)?;
        out.push(emb);
    }
    Ok(out)
}

fn write_cache(places: &[PathBuf], print: &str, emb: &Tensor) -> Result<()> {
    let shape: Vec<usize> = emb.size().iter().map(|&d| d as usize).collect();
    let data = Vec::<f32>::try_from(emb.flatten(0, -1))?;
    for path in places {
        let mut w = SafetensorsWriter::new();
        w.add("embedding", &shape, TensorData::F32(&data));
        w.metadata("source", print.to_string());
        match w.write(path) {
            Ok(()) => {
                tracing::debug!("cached the prompt embedding in {}", path.display());
                break;
            }
            Err(e) => tracing::debug!("cannot cache the embedding at {}: {e}", path.display()),
        }
    }
    Ok(())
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
