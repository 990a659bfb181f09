//! A per-view pass (unguided or guided) into `OUT/<stage>/`: only the views missing with this
//! run's key are computed, so a retried or resumed shard redoes nothing; the pass is recorded
//! once every view is there and merged.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use geoid_core::io::image::PngBits;
use geoid_core::map::Map;
use geoid_core::predictions::Predictions;
use serde::Serialize;

use crate::resume::Resume;
use crate::shard::{merge, view_key, write_views, ViewSubset};
use crate::stage::{Role, Stage};

/// What a pass computes for some views.
pub struct ViewMaps {
    /// The maps the consensus reads.
    pub predictions: Predictions,
    /// Other maps written beside them, per name (RGB<->X's normal and irradiance).
    pub extra: Vec<(String, Vec<Map>)>,
}

/// What a shard of a pass did: the next stage merges it.
#[derive(Clone, Debug, Serialize)]
pub struct ShardPass {
    /// The pass.
    pub stage: Stage,
    /// Views of the shard computed now.
    pub computed: usize,
    /// Views of the shard.
    pub picked: usize,
}

/// One pass of a run.
pub struct Pass<'a> {
    /// Which.
    pub stage: Stage,
    /// The key of its inputs and settings, stamped on every view.
    pub key: &'a str,
    /// Compute, only read, or leave alone.
    pub role: Role,
    /// The views this process computes.
    pub subset: &'a ViewSubset,
    /// Every view of the run, in order.
    pub names: &'a [String],
    /// The photos' folder, for the messages that say how to make missing views.
    pub images: &'a Path,
    /// PNG copies of the maps.
    pub png: Option<PngBits>,
}

impl Pass<'_> {
    /// Runs the pass: every view not already there with the key is computed by `compute`
    /// (given indices into `names`) and written, then the folder is merged and the stage
    /// recorded. With a subset, only its missing views are computed and written: no merge, no
    /// record, since other shards are still writing. As a stage only read, it is merged from
    /// what shards wrote, or refused naming the missing views.
    pub fn run(
        &self,
        resume: &mut Resume,
        compute: impl FnOnce(&[usize]) -> Result<ViewMaps>,
    ) -> Result<Option<ShardPass>> {
        let name = self.stage.name();
        let out = resume.out().to_path_buf();
        let dir = out.join(name);
        let produce = |missing: &[String]| {
            format!(
                "geoid run {} --out {} --only {name} --view-names {} (with this run's other options)",
                self.images.display(),
                out.display(),
                missing.join(",")
            )
        };
        let todo = |picked: Vec<usize>| -> Vec<usize> {
            picked
                .into_iter()
                .filter(|&i| view_key(&dir, &self.names[i]).as_deref() != Some(self.key))
                .collect()
        };
        match self.role {
            Role::Skip => Ok(None),
            Role::Need => resume
                .run(name, self.key, &[name], |_| {
                    merge(&dir, self.names, Some(self.key), &produce).map(|_| ())
                })
                .map(|()| None),
            Role::Compute if self.subset.is_some() => {
                if resume.done(name, self.key) {
                    return Ok(None);
                }
                let picked = self.subset.pick(self.names)?;
                let missing = todo(picked.clone());
                let t = Instant::now();
                write_missing(&dir, &missing, self.key, self.png, compute)
                    .with_context(|| format!("stage {name}"))?;
                resume
                    .seconds
                    .insert(name.to_string(), t.elapsed().as_secs_f64());
                Ok(Some(ShardPass {
                    stage: self.stage,
                    computed: missing.len(),
                    picked: picked.len(),
                }))
            }
            Role::Compute => resume
                .run(name, self.key, &[name], |_| {
                    let all = todo((0..self.names.len()).collect());
                    write_missing(&dir, &all, self.key, self.png, compute)?;
                    merge(&dir, self.names, Some(self.key), &produce).map(|_| ())
                })
                .map(|()| None),
        }
    }
}

/// Computes the views `idx` (none: nothing to do) and writes their folders into `dir`.
fn write_missing(
    dir: &Path,
    idx: &[usize],
    key: &str,
    png: Option<PngBits>,
    compute: impl FnOnce(&[usize]) -> Result<ViewMaps>,
) -> Result<()> {
    if idx.is_empty() {
        return Ok(());
    }
    let p = compute(idx)?;
    write_views(dir, &p.predictions, &p.extra, png, key)
}
