//! Loading the components of a diffusers pipeline folder (`unet/`, `vae/`, `text_encoder/`,
//! `tokenizer/`, `scheduler/`) through their own configs, each into its own VarStore so that
//! precision and device are set once per component.

use std::path::{Path, PathBuf};

use tch::{nn::VarStore, Device};

use crate::device::Precision;
use crate::error::Result;
use crate::hub::{ModelFiles, Need};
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

/// The files a pipeline with these components needs, for resolving a Hub id: each config, and
/// each weights file as the `variant` asked for (then the plain file as the fallback), or
/// without a variant the plain file or else the fp16 one (Marigold v1.1 publishes only that).
pub fn needed_files(components: &[(&str, &str, &str)], variant: Option<&str>) -> ModelFiles {
    let mut required = vec![Need::one("model_index.json")];
    for (dir, config, stem) in components {
        required.push(Need::one(format!("{dir}/{config}")));
        if !stem.is_empty() {
            let plain = format!("{dir}/{stem}.safetensors");
            required.push(match variant {
                Some(v) => Need {
                    alternatives: vec![format!("{dir}/{stem}.{v}.safetensors"), plain],
                    prefer_first: true,
                },
                None => Need::any([plain, format!("{dir}/{stem}.fp16.safetensors")]),
            });
        }
    }
    ModelFiles {
        required,
        optional: Vec::new(),
    }
}

/// The files of a Stable Diffusion 2 style pipeline folder (UNet, VAE, CLIP text encoder and
/// tokenizer, scheduler), as Marigold and RGB<->X ship them.
pub fn sd_pipeline_files(variant: Option<&str>) -> ModelFiles {
    let mut files = needed_files(
        &[
            ("unet", "config.json", DIFFUSERS_WEIGHTS),
            ("vae", "config.json", DIFFUSERS_WEIGHTS),
            ("text_encoder", "config.json", TRANSFORMERS_WEIGHTS),
            ("scheduler", "scheduler_config.json", ""),
        ],
        variant,
    );
    add_tokenizer_files(&mut files);
    files
}

/// The CLIP tokenizer's files: the vocabulary and the merges, or the single `tokenizer.json`
/// that holds both; its config and special-tokens map, which set the padding token, when the
/// repository has them.
pub fn add_tokenizer_files(files: &mut ModelFiles) {
    for f in ["vocab.json", "merges.txt"] {
        files.required.push(Need::any([
            format!("tokenizer/{f}"),
            "tokenizer/tokenizer.json".into(),
        ]));
    }
    for f in crate::text::tokenizer::SETTINGS_FILES {
        files.optional.push(format!("tokenizer/{f}"));
    }
}

/// Refuses a `model_index.json` whose text encoder is not transformers' `CLIPTextModel`: both
/// pipelines condition on `text_encoder(ids)[0]`, which for `CLIPTextModelWithProjection` is
/// the projected (`projection_dim`) pooled embedding, not the hidden states this port computes.
pub fn check_text_encoder(index_path: &Path, entry: Option<&serde_json::Value>) -> Result<()> {
    let class = entry.and_then(|e| e.get(1)).and_then(|c| c.as_str());
    match class {
        None | Some("CLIPTextModel") => Ok(()),
        Some(other) => Err(crate::config::unsupported(
            index_path,
            "text_encoder",
            other,
        )),
    }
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

/// A UNet of the architecture `unet` and the SD2 VAE (both predictors') with random weights,
/// frozen at `precision`: what the benchmarks run, which need the shapes and the arithmetic
/// but no checkpoint.
pub fn random_pair(
    device: Device,
    precision: Precision,
    unet: &UNetConfig,
) -> Result<(Loaded<UNet2DConditionModel>, Loaded<AutoencoderKL>)> {
    let finish = |mut vs: VarStore| {
        vs.set_kind(precision.kind());
        vs.freeze();
        vs
    };
    let unet_vs = VarStore::new(device);
    let unet = UNet2DConditionModel::new(unet_vs.root(), unet)?;
    let vae_vs = VarStore::new(device);
    let vae = AutoencoderKL::new(vae_vs.root(), &VaeConfig::stable_diffusion_2());
    Ok((
        Loaded {
            model: unet,
            vs: finish(unet_vs),
            file: PathBuf::new(),
        },
        Loaded {
            model: vae,
            vs: finish(vae_vs),
            file: PathBuf::new(),
        },
    ))
}
