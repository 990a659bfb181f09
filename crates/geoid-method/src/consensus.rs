//! The consensus stage (phase 2) of a run folder: the voxel consensus of OUT/geometry.safetensors
//! and the unguided pass in OUT/unguided/, into OUT/consensus.safetensors (+ .json).

use std::path::Path;

use anyhow::Result;
use geoid_core::consensus::{self, file as consensus_file, ConsensusConfig};
use geoid_core::geometry;
use geoid_core::io::manifest::Fingerprint;

use crate::inputs::{peak_rss_bytes, read_predictions};
use crate::lock::lock_output;
use crate::progress::Progress;
use crate::resume::Resume;

/// The files the stage writes.
pub const OUTPUTS: &[&str] = &["consensus.safetensors", "consensus.json"];

/// The stage's key: the bytes of what it reads and its settings. The guided pass's key takes
/// this rather than the consensus file's bytes, which hold its timings, so that the views of a
/// pass carry the same key whichever run, retried or not, wrote the consensus file.
pub fn key(out: &Path, config: &ConsensusConfig) -> geoid_core::Result<String> {
    Ok(Fingerprint::new()
        .path(&out.join("geometry.safetensors"))?
        .path(&out.join("unguided"))?
        .str(&format!("{config:?}"))
        .hex())
}

/// Computes the stage's outputs.
pub fn compute(out: &Path, config: &ConsensusConfig, progress: &mut dyn Progress) -> Result<()> {
    progress.start("consensus", None);
    let g = geometry::file::read(&out.join("geometry.safetensors"))?;
    // The folder form: it holds every view whatever their sizes.
    let p = read_predictions(&out.join("unguided"))?.matched_to(&g.views, &out.join("unguided"))?;
    let mut c = consensus::run_with_progress(g, &p, config, &mut |s| progress.message(s))?;
    let path = out.join("consensus.safetensors");
    consensus_file::write(&path, &c)?;
    c.summary.peak_rss_bytes = peak_rss_bytes();
    consensus_file::write_summary(&path, &c.summary)?;
    progress.finish();
    Ok(())
}

/// The stage on its own, for a front end that drives the stages itself (Python): takes the
/// folder's lock, and computes and records the consensus unless the manifest has it with the
/// same key. Returns whether it was computed (false: found done and skipped).
pub fn run(out: &Path, config: &ConsensusConfig, progress: &mut dyn Progress) -> Result<bool> {
    let _lock = lock_output(out, false)?;
    let mut resume = Resume::open(out)?;
    let key = key(out, config)?;
    resume.run("consensus", &key, OUTPUTS, |out| {
        compute(out, config, progress)
    })?;
    Ok(resume.skipped.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::Silent;
    use crate::shard::write_views;
    use geoid_core::synthetic::{generate, SyntheticConfig};

    #[test]
    fn the_stage_is_recorded_and_skipped_until_its_inputs_change() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        let scene = generate(&SyntheticConfig {
            views: 3,
            image_width: 48,
            image_height: 36,
            width: 24,
            height: 18,
            pred_width: 16,
            pred_height: 12,
            ..SyntheticConfig::default()
        });
        geometry::file::write(&out.join("geometry.safetensors"), &scene.geometry).unwrap();
        write_views(&out.join("unguided"), &scene.predictions, &[], None, "k").unwrap();
        let config = ConsensusConfig::default();
        assert!(run(out, &config, &mut Silent).unwrap());
        assert!(out.join("consensus.safetensors").is_file());
        let written = std::fs::read(out.join("consensus.safetensors")).unwrap();
        assert!(!run(out, &config, &mut Silent).unwrap());
        assert_eq!(
            std::fs::read(out.join("consensus.safetensors")).unwrap(),
            written
        );
        let other = ConsensusConfig {
            holdout: 0.3,
            ..config
        };
        assert!(run(out, &other, &mut Silent).unwrap());
    }
}
