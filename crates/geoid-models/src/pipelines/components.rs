//! Loading the components of a diffusers pipeline folder (`unet/`, `vae/`, `text_encoder/`,
//! `tokenizer/`, `scheduler/`) through their own configs, each into its own VarStore so that
//! precision and device are set once per component.

use std::path::{Path, PathBuf};

use tch::{nn::VarStore, Device};

use crate::device::Precision;
use crate::error::{Error, Result};
use crate::models::clip::{ClipTextConfig, ClipTextModel};
use crate::models::unet::{UNet2DConditionModel, UNetConfig};
use crate::models::vae::{AutoencoderKL, VaeConfig};
use crate::weights;

/// Buffers that older transformers exports saved with the text encoder and that hold nothing
/// learned.
const CLIP_IGNORED: &[&str] = &[
    "text_model.embeddings.position_ids",
    "embeddings.position_ids",
];

/// A built network with the parameters it was loaded into.
#[derive(Debug)]
pub struct Loaded<M> {
    /// The network.
    pub model: M,
    /// Its parameters (kept alive with it).
    pub vs: VarStore,
    /// The weights file it was loaded from.
    pub file: PathBuf,
}

/// Weight-file stems of the diffusers components.
pub const DIFFUSERS_WEIGHTS: &str = "diffusion_pytorch_model";
/// Weight-file stem of transformers components (the text encoder).
pub const TRANSFORMERS_WEIGHTS: &str = "model";

/// The files a pipeline with these components needs, each as alternatives (plain or fp16
/// variant), for resolving a Hub id.
pub fn needed_files(components: &[(&str, &str, &str)]) -> Vec<Vec<String>> {
    let mut files = vec![vec!["model_index.json".to_string()]];
    for (dir, config, stem) in components {
        files.push(vec![format!("{dir}/{config}")]);
        if !stem.is_empty() {
            files.push(vec![
                format!("{dir}/{stem}.safetensors"),
                format!("{dir}/{stem}.fp16.safetensors"),
            ]);
        }
    }
    files
}

fn build<M>(
    dir: &Path,
    stem: &str,
    variant: Option<&str>,
    device: Device,
    precision: Precision,
    ignore: &[&str],
    make: impl FnOnce(&VarStore) -> Result<M>,
) -> Result<Loaded<M>> {
    let file = weights::component_file(dir, stem, variant)?;
    let mut vs = VarStore::new(device);
    let model = make(&vs)?;
    weights::load(&vs, &file, ignore)?;
    if precision != Precision::F32 {
        vs.set_kind(precision.kind());
    }
    vs.freeze();
    Ok(Loaded { model, vs, file })
}

/// The UNet in `dir` (`config.json` + weights).
pub fn unet(
    dir: &Path,
    variant: Option<&str>,
    device: Device,
    precision: Precision,
) -> Result<Loaded<UNet2DConditionModel>> {
    let cfg = UNetConfig::from_file(&dir.join("config.json"))?;
    build(
        dir,
        DIFFUSERS_WEIGHTS,
        variant,
        device,
        precision,
        &[],
        |vs| UNet2DConditionModel::new(vs.root(), &cfg),
    )
}

/// The VAE in `dir`.
pub fn vae(
    dir: &Path,
    variant: Option<&str>,
    device: Device,
    precision: Precision,
) -> Result<Loaded<AutoencoderKL>> {
    let cfg = VaeConfig::from_file(&dir.join("config.json"))?;
    build(
        dir,
        DIFFUSERS_WEIGHTS,
        variant,
        device,
        precision,
        &[],
        |vs| Ok(AutoencoderKL::new(vs.root(), &cfg)),
    )
}

/// The CLIP text encoder in `dir`.
pub fn text_encoder(
    dir: &Path,
    variant: Option<&str>,
    device: Device,
) -> Result<Loaded<ClipTextModel>> {
    let cfg = ClipTextConfig::from_file(&dir.join("config.json"))?;
    let file = weights::component_file(dir, TRANSFORMERS_WEIGHTS, variant)?;
    let prefixed = weights::names(&file)?
        .iter()
        .any(|n| n.starts_with("text_model."));
    build(
        dir,
        TRANSFORMERS_WEIGHTS,
        variant,
        device,
        Precision::F32,
        CLIP_IGNORED,
        |vs| {
            let root = vs.root();
            Ok(ClipTextModel::new(
                if prefixed { &root / "text_model" } else { root },
                &cfg,
            ))
        },
    )
}

/// The ids of the begin- and end-of-text tokens of the CLIP tokenizer in `dir`: all an empty
/// prompt tokenises to. Read from `vocab.json`, or from `tokenizer.json` when only that exists.
pub fn clip_special_tokens(dir: &Path) -> Result<(i64, i64)> {
    let (bos, eos) = ("<|startoftext|>", "<|endoftext|>");
    let vocab_path = dir.join("vocab.json");
    let (path, vocab) = if vocab_path.is_file() {
        let v: serde_json::Value = crate::config::read_json(&vocab_path)?;
        (vocab_path, v)
    } else {
        let path = dir.join("tokenizer.json");
        let v: serde_json::Value = crate::config::read_json(&path)?;
        let mut vocab = v["model"]["vocab"].clone();
        if let (Some(map), Some(added)) = (vocab.as_object_mut(), v["added_tokens"].as_array()) {
            for t in added {
                if let (Some(c), Some(id)) = (t["content"].as_str(), t["id"].as_i64()) {
                    map.insert(c.to_string(), id.into());
                }
            }
        }
        (path, vocab)
    };
    let id = |tok: &str| {
        vocab[tok].as_i64().ok_or_else(|| {
            Error::format(
                &path,
                format!("the tokenizer has no {tok} token: not a CLIP tokenizer"),
            )
        })
    };
    Ok((id(bos)?, id(eos)?))
}
