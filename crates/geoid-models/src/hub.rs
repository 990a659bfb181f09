//! Where a model's files are: a local folder in the Hugging Face layout, or a Hub id found in
//! (or downloaded into) the Hugging Face cache, with the cache locations and HF_HUB_OFFLINE the
//! Python tools use, so a model fetched by either is found by both.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The Hugging Face hub cache folder: `HF_HUB_CACHE`, else `HF_HOME/hub`, else
/// `$XDG_CACHE_HOME/huggingface/hub`, else `~/.cache/huggingface/hub`.
pub fn cache_dir() -> PathBuf {
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    if let Some(p) = var("HF_HUB_CACHE") {
        return p;
    }
    if let Some(p) = var("HF_HOME") {
        return p.join("hub");
    }
    let cache = var("XDG_CACHE_HOME")
        .or_else(|| var("HOME").map(|h| h.join(".cache")))
        .unwrap_or_else(|| PathBuf::from(".cache"));
    cache.join("huggingface").join("hub")
}

/// Whether HF_HUB_OFFLINE forbids downloads.
pub fn offline() -> bool {
    std::env::var("HF_HUB_OFFLINE")
        .map(|v| matches!(v.to_ascii_lowercase().as_str(), "1" | "true" | "yes" | "on"))
        .unwrap_or(false)
}

/// Whether `spec` reads as a Hub id (`owner/name`) rather than a path: not when it starts like a
/// path (`.`, `/`, `~`) or when its first component is a folder here (a mistyped path).
pub fn is_hub_id(spec: &str) -> bool {
    if spec.starts_with(['.', '/', '~']) {
        return false;
    }
    let parts: Vec<&str> = spec.split('/').collect();
    if parts.first().is_some_and(|p| Path::new(p).is_dir()) {
        return false;
    }
    parts.len() == 2
        && parts.iter().all(|p| {
            !p.is_empty()
                && p.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
                && !p.starts_with('.')
        })
}

/// The snapshot folder of `id` in the cache at `cache`, if it has one: the commit `refs/main`
/// names, else the only (or most recently modified) snapshot.
pub fn cached_snapshot(cache: &Path, id: &str) -> Option<PathBuf> {
    let repo = cache.join(format!("models--{}", id.replace('/', "--")));
    if let Ok(commit) = std::fs::read_to_string(repo.join("refs").join("main")) {
        let dir = repo.join("snapshots").join(commit.trim());
        if dir.is_dir() {
            return Some(dir);
        }
    }
    let entries = std::fs::read_dir(repo.join("snapshots")).ok()?;
    entries
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .max_by_key(|e| e.metadata().and_then(|m| m.modified()).ok())
        .map(|e| e.path())
}

/// One file a model needs, as alternatives of which one must exist, in order of preference.
#[derive(Debug, Clone, PartialEq)]
pub struct Need {
    /// Paths relative to the model root.
    pub alternatives: Vec<String>,
    /// Whether the first alternative is what the user asked for (a weights variant), so that a
    /// download takes it and a cached copy of another alternative is not enough when the
    /// network is there; otherwise any alternative will do.
    pub prefer_first: bool,
}

impl Need {
    /// A file with no alternative.
    pub fn one(path: impl Into<String>) -> Self {
        Self::any([path.into()])
    }

    /// Any one of `alternatives`.
    pub fn any(alternatives: impl IntoIterator<Item = String>) -> Self {
        Self {
            alternatives: alternatives.into_iter().collect(),
            prefer_first: false,
        }
    }
}

/// The files of a model, for resolving a Hub id.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ModelFiles {
    /// Files the model cannot load without.
    pub required: Vec<Need>,
    /// Files read when they are there (e.g. `tokenizer/special_tokens_map.json`, which sets
    /// the padding token of the Stable Diffusion 2 tokenizers): downloaded when the repository
    /// has them.
    pub optional: Vec<String>,
}

impl ModelFiles {
    /// Every file named, required alternatives and optional files alike.
    pub fn names(&self) -> impl Iterator<Item = &String> {
        self.required
            .iter()
            .flat_map(|n| n.alternatives.iter())
            .chain(self.optional.iter())
    }
}

/// Resolves `spec` (a folder, or a Hub id) to a local folder that holds the `files` a model
/// needs. A Hub id missing from the cache (or cached without the weights variant asked for) is
/// downloaded unless HF_HUB_OFFLINE is set.
pub fn resolve(spec: &str, files: &ModelFiles) -> Result<PathBuf> {
    let path = Path::new(spec);
    if path.is_dir() {
        return Ok(path.to_path_buf());
    }
    if !is_hub_id(spec) {
        return Err(Error::NotFound(format!(
            "{spec}: no such folder (give a folder in the diffusers layout, or a Hugging Face id such as owner/name)"
        )));
    }
    let cache = cache_dir();
    let offline = offline();
    if let Some(dir) = cached_snapshot(&cache, spec) {
        let complete = missing(&dir, &files.required).is_empty();
        let preferred = files
            .required
            .iter()
            .filter(|n| n.prefer_first)
            .all(|n| dir.join(&n.alternatives[0]).is_file());
        if complete && (preferred || offline) {
            return Ok(dir);
        }
    }
    if offline {
        return Err(Error::NotFound(format!(
            "{spec} is not (completely) in the Hugging Face cache at {} and HF_HUB_OFFLINE is set. \
             Download it where the network allows with `huggingface-cli download {spec}` (or run \
             geoid there without HF_HUB_OFFLINE), then copy the cache or pass the folder with --weights.",
            cache.display()
        )));
    }
    download(spec, &cache, files)
}

fn missing(dir: &Path, needs: &[Need]) -> Vec<String> {
    needs
        .iter()
        .filter(|n| !n.alternatives.iter().any(|f| dir.join(f).is_file()))
        .map(|n| n.alternatives.join(" | "))
        .collect()
}

/// Which file of each need to fetch from a repository listing `listed`: the first alternative
/// it has, with a warning where that is not the preferred one; an error names a need the
/// repository cannot meet.
pub fn choose<'a>(
    needs: &'a [Need],
    listed: &[String],
) -> std::result::Result<Vec<&'a str>, String> {
    needs
        .iter()
        .map(|n| {
            let Some(name) = n.alternatives.iter().find(|f| listed.contains(f)) else {
                return Err(format!(
                    "the repository has none of {}",
                    n.alternatives.join(", ")
                ));
            };
            if n.prefer_first && *name != n.alternatives[0] {
                tracing::warn!(
                    "the repository has no {}; downloading {name} instead",
                    n.alternatives[0]
                );
            }
            Ok(name.as_str())
        })
        .collect()
}

/// Downloads the files of `id` into the cache and returns the snapshot folder: only the
/// alternative chosen for each need (so `--variant fp16` fetches the fp16 weights alone), and
/// the optional files the repository has.
fn download(id: &str, cache: &Path, files: &ModelFiles) -> Result<PathBuf> {
    let fail = |what: String| {
        Error::NotFound(format!(
            "{id}: could not download from the Hugging Face Hub ({what}). Check the network and the id; \
             with `huggingface-cli download {id}` on a machine with network, copy {} here, or pass a local \
             folder with --weights.",
            cache.display()
        ))
    };
    tracing::info!("downloading {id} into {}", cache.display());
    let api = hf_hub::api::sync::ApiBuilder::new()
        .with_cache_dir(cache.to_path_buf())
        .with_progress(true)
        .build()
        .map_err(|e| fail(e.to_string()))?;
    let repo = api.model(id.to_string());
    let listed: Vec<String> = repo
        .info()
        .map_err(|e| fail(e.to_string()))?
        .siblings
        .into_iter()
        .map(|s| s.rfilename)
        .collect();
    let chosen = choose(&files.required, &listed).map_err(fail)?;
    let optional = files
        .optional
        .iter()
        .map(String::as_str)
        .filter(|f| listed.iter().any(|l| l == f));
    let mut root = None;
    for name in chosen.into_iter().chain(optional) {
        let local = repo.get(name).map_err(|e| fail(format!("{name}: {e}")))?;
        if root.is_none() {
            let depth = Path::new(name).components().count();
            root = local.ancestors().nth(depth).map(Path::to_path_buf);
        }
    }
    root.ok_or_else(|| fail("nothing to download".into()))
}
