//! Resuming by fingerprint: every stage records the key of its inputs and settings in
//! OUT/manifest.json, and is skipped on a rerun when the key is unchanged and its outputs are
//! there, so an interrupted run resumes where it stopped.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use geoid_core::io::manifest::Manifest;

use crate::stage::Stage;

/// The manifest of one output folder, and what this run did with each stage.
pub struct Resume {
    manifest: Manifest,
    out: PathBuf,
    /// Seconds per stage computed (0 for a skipped one).
    pub seconds: BTreeMap<String, f64>,
    /// The stages found done and skipped, in order.
    pub skipped: Vec<String>,
}

impl Resume {
    /// Reads OUT/manifest.json (none yet: nothing is done).
    pub fn open(out: &Path) -> Result<Self> {
        Ok(Self {
            manifest: Manifest::load(&out.join("manifest.json"))?,
            out: out.to_path_buf(),
            seconds: BTreeMap::new(),
            skipped: Vec::new(),
        })
    }

    /// The output folder.
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Runs `f` unless `stage` is done with `key`; records it after.
    pub fn run(
        &mut self,
        stage: &str,
        key: &str,
        outputs: &[&str],
        f: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<()> {
        if self.done(stage, key) {
            return Ok(());
        }
        // A stage being redone is not done: if this run is interrupted, the next one must not
        // take the half-rewritten outputs for the old ones.
        self.manifest.forget(stage)?;
        let t = Instant::now();
        f(&self.out).with_context(|| format!("stage {stage}"))?;
        let s = t.elapsed().as_secs_f64();
        self.manifest.record(stage, key, outputs, s)?;
        self.seconds.insert(stage.to_string(), s);
        Ok(())
    }

    /// Whether `stage` is done with `key` (then counted as skipped).
    pub fn done(&mut self, stage: &str, key: &str) -> bool {
        if self.manifest.is_done(stage, key) {
            tracing::info!("{stage}: unchanged, skipped");
            self.skipped.push(stage.to_string());
            self.seconds.insert(stage.to_string(), 0.0);
            return true;
        }
        false
    }

    /// A one-step stage this run reads but does not compute: it must be done.
    pub fn require(&mut self, stage: Stage, key: &str, images: &Path) -> Result<()> {
        if self.done(stage.name(), key) {
            return Ok(());
        }
        bail!(not_done(stage, images, &self.out))
    }
}

/// The message for a stage that should have been run before.
pub fn not_done(stage: Stage, images: &Path, out: &Path) -> String {
    format!(
        "stage {0} is not done (or its inputs changed); run it first: geoid run {1} --out {2} --only {0} (with this run's other options)",
        stage.name(),
        images.display(),
        out.display()
    )
}
