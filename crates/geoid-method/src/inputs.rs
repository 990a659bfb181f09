//! Reading the user's inputs in whichever supported form they come, and guarding outputs.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use geoid_core::geometry::{self, Geometry};
use geoid_core::predictions::{self, Predictions};

/// Reads geometry: `geometry.safetensors`, a VGGT `predictions.npz`, a COLMAP model folder
/// (with dense depth maps in `depth_maps`, default `<model>/../stereo/depth_maps`), or a
/// rendered scene folder (its true geometry: true depth unprojected with the true cameras).
pub fn read_geometry(path: &Path, depth_maps: Option<&Path>) -> Result<Geometry> {
    if path.is_dir() && geoid_core::scene::is_scene_dir(path) {
        return Ok(geoid_core::scene::read(path)?.geometry());
    }
    if path.is_dir() {
        let depth = match depth_maps {
            Some(d) => d.to_path_buf(),
            None => path
                .parent()
                .map(|p| p.join("stereo").join("depth_maps"))
                .unwrap_or_else(|| PathBuf::from("stereo/depth_maps")),
        };
        return Ok(geometry::colmap::read(path, &depth)?);
    }
    if !path.exists() {
        bail!(
            "{}: no such geometry file or COLMAP model folder",
            path.display()
        );
    }
    if !path.is_file() {
        bail!(
            "{}: not a regular file or folder (a pipe, device or socket); pass a geometry file",
            path.display()
        );
    }
    match extension(path).as_str() {
        "safetensors" => Ok(geometry::file::read(path)?),
        "npz" => Ok(geometry::npz::read(path)?),
        _ => bail!(
            "{}: unknown geometry format; pass a geometry.safetensors, a VGGT predictions.npz or a COLMAP model folder",
            path.display()
        ),
    }
}

/// Reads predictions (or ground truth) in the folder or the safetensors form.
pub fn read_predictions(path: &Path) -> Result<Predictions> {
    Ok(predictions::folder::read_any(path)?)
}

/// Reads true maps as they are scored: [`read_predictions`], with a rendered scene's `gt/`
/// folder NaN wherever the scene's depth sees no surface ([`geoid_core::scene::surface_only`]).
pub fn read_truth(path: &Path) -> Result<Predictions> {
    Ok(geoid_core::scene::surface_only(
        read_predictions(path)?,
        path,
    )?)
}

fn extension(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default()
}

/// Refuses an output that would write over an input: the output path is an input, lies
/// inside an input folder, or is a folder that holds an input (a command writes its side files,
/// summaries and per-view folders inside or beside its output). Paths are compared after
/// resolving symlinks and `..`, so another spelling of the same file is caught too.
pub fn check_output(out: &Path, inputs: &[&Path]) -> Result<()> {
    let o = resolve(out);
    for input in inputs {
        let i = resolve(input);
        let why = if o == i {
            "it is an input".to_string()
        } else if o.starts_with(&i) {
            format!("it lies inside the input folder {}", input.display())
        } else if i.starts_with(&o) {
            format!("the input {} lies inside it", input.display())
        } else {
            continue;
        };
        bail!(
            "{}: the output would overwrite an input ({why}); choose another --out",
            out.display()
        );
    }
    Ok(())
}

/// `p` made absolute with its deepest existing ancestor canonicalised (symlinks and `..`
/// resolved); the components that do not exist yet are kept as written.
fn resolve(p: &Path) -> PathBuf {
    let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let mut existing = abs.as_path();
    let mut rest = Vec::new();
    loop {
        if let Ok(mut c) = std::fs::canonicalize(existing) {
            c.extend(rest.iter().rev());
            return c;
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                existing = parent;
            }
            _ => return abs,
        }
    }
}

/// Peak resident memory of this process in bytes (Linux), for benchmarks.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Writes JSON atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    geoid_core::io::atomic::write_bytes_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// A JSON file as a value, for reports told apart by their keys before they are read as one.
pub fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}
