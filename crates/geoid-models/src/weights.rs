//! Finding a model and loading its tensors strictly: every parameter the port builds must be in
//! the file with the same shape, and every tensor in the file must be used. A mismatch is an
//! error naming the tensors and both shapes - a wrong checkpoint never half-loads.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use tch::{nn::VarStore, Kind, Tensor};

use crate::error::{Error, Result};

/// At most this many names of each kind of mismatch are listed in an error.
const LISTED: usize = 8;

/// The weights file of a diffusers component folder: `<stem>.safetensors`, or with the
/// variant (`<stem>.fp16.safetensors`) when asked for or when it is the only one there.
pub fn component_file(dir: &Path, stem: &str, variant: Option<&str>) -> Result<PathBuf> {
    let plain = dir.join(format!("{stem}.safetensors"));
    let candidates: Vec<PathBuf> = match variant {
        Some(v) => vec![dir.join(format!("{stem}.{v}.safetensors")), plain],
        None => vec![plain, dir.join(format!("{stem}.fp16.safetensors"))],
    };
    for (i, c) in candidates.iter().enumerate() {
        if c.is_file() {
            if i > 0 && variant.is_some() {
                tracing::warn!(
                    "{}: no {}; loading {} instead",
                    dir.display(),
                    candidates[0]
                        .file_name()
                        .unwrap_or_default()
                        .to_string_lossy(),
                    c.file_name().unwrap_or_default().to_string_lossy()
                );
            }
            return Ok(c.clone());
        }
    }
    if dir.join(format!("{stem}.safetensors.index.json")).is_file() {
        return Err(Error::format(
            dir,
            "sharded weights (*.safetensors.index.json) are not supported; merge the shards into one safetensors file",
        ));
    }
    let bin = dir.join(format!("{stem}.bin"));
    let hint = if bin.is_file() {
        format!(
            "only the pickle {} is there; convert it to safetensors (e.g. load it in diffusers and save_pretrained(..., safe_serialization=True))",
            bin.display()
        )
    } else {
        "the folder must hold a safetensors file in the diffusers layout".into()
    };
    Err(Error::NotFound(format!(
        "{}: no {} ({hint})",
        dir.display(),
        candidates
            .iter()
            .filter_map(|c| c.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect::<Vec<_>>()
            .join(" or ")
    )))
}

/// The tensor names in a safetensors `file` (from its header alone).
pub fn names(file: &Path) -> Result<Vec<String>> {
    let f = geoid_core::io::safetensors::SafetensorsFile::open(file)?;
    Ok(f.names().map(str::to_string).collect())
}

/// Whether `name` is in `ignore`: an exact name, or a prefix ending in `.` (a whole submodule).
fn ignored(name: &str, ignore: &[&str]) -> bool {
    ignore
        .iter()
        .any(|p| name == *p || (p.ends_with('.') && name.starts_with(p)))
}

/// Loads `file` into the variables of `vs`, converting the file's dtype (f32, f16, bf16) to the
/// variables' own. `ignore` names tensors a checkpoint may carry that the model does not need
/// (buffers older exporters saved, or a whole head when it ends in `.`).
pub fn load(vs: &VarStore, file: &Path, ignore: &[&str]) -> Result<()> {
    let tensors = Tensor::read_safetensors(file)
        .map_err(|e| Error::format(file, format!("cannot read as safetensors: {e}")))?;
    let mut stored: HashMap<String, Tensor> = tensors.into_iter().collect();
    let vars = vs.variables();
    let mut missing = Vec::new();
    let mut wrong = Vec::new();
    for (name, var) in &vars {
        match stored.get(name) {
            None => missing.push(format!("{name} {:?}", var.size())),
            Some(t) if t.size() != var.size() => wrong.push(format!(
                "{name}: file {:?}, model {:?}",
                t.size(),
                var.size()
            )),
            Some(t)
                if !matches!(
                    t.kind(),
                    Kind::Float | Kind::Half | Kind::BFloat16 | Kind::Double
                ) =>
            {
                wrong.push(format!(
                    "{name}: dtype {:?}, a float type is needed",
                    t.kind()
                ))
            }
            Some(_) => {}
        }
    }
    let extra: BTreeMap<String, Vec<i64>> = stored
        .iter()
        .filter(|(n, _)| !vars.contains_key(*n) && !ignored(n, ignore))
        .map(|(n, t)| (n.clone(), t.size()))
        .collect();
    if !missing.is_empty() || !wrong.is_empty() || !extra.is_empty() {
        missing.sort();
        wrong.sort();
        let mut parts = Vec::new();
        let list = |what: &str, items: Vec<String>| {
            let n = items.len();
            let shown: Vec<String> = items.into_iter().take(LISTED).collect();
            let more = if n > LISTED {
                format!(" and {} more", n - LISTED)
            } else {
                String::new()
            };
            format!("{n} {what}: {}{more}", shown.join(", "))
        };
        if !missing.is_empty() {
            parts.push(list("missing from the file (name, model shape)", missing));
        }
        if !wrong.is_empty() {
            parts.push(list("with the wrong shape or type", wrong));
        }
        if !extra.is_empty() {
            let extra = extra
                .into_iter()
                .map(|(n, s)| format!("{n} {s:?}"))
                .collect();
            parts.push(list(
                "in the file but not in the model (name, file shape)",
                extra,
            ));
        }
        return Err(Error::format(
            file,
            format!(
                "does not match the model its config.json describes: {}. Is this the right checkpoint for this folder's config?",
                parts.join("; ")
            ),
        ));
    }
    tch::no_grad(|| -> Result<()> {
        for (name, mut var) in vars {
            if let Some(t) = stored.remove(&name) {
                var.f_copy_(&t)?;
            }
        }
        Ok(())
    })
}
