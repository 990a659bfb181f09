//! The evaluation stage: the held-out consistency (MAD) of the unguided and the guided pass on
//! the voxels the consensus never used as targets, written as OUT/summary.json and
//! OUT/report.html. It is cheap, so it always runs.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use geoid_core::consensus::file as consensus_file;
use geoid_core::evaluation::consistency::{consistency, VoxelSet};
use geoid_core::io::photos::InputImage;
use serde::Serialize;

use crate::inputs::{read_predictions, read_truth, write_json};
use crate::report::{self, Passes, TableRow};
use crate::resume::Resume;

/// The settings a summary reports, as the run used them (defaults resolved).
#[derive(Clone, Debug, Serialize)]
pub struct RunSettings {
    /// The views, by name.
    pub views: Vec<String>,
    /// The predictor's name.
    pub model: String,
    /// Its weights, as asked for.
    pub weights: String,
    /// DDIM steps.
    pub steps: usize,
    /// Longer side of the processing grid.
    pub processing_resolution: i64,
    /// The guidance's latent update.
    pub optimizer: String,
    /// Its learning rate.
    pub lr: f64,
    /// Share of the steps left unguided.
    pub guide_from: f64,
    /// Whether the gradient goes through the UNet.
    pub grad_through_unet: bool,
    /// Whether each view's albedo was aligned to the consensus by a gain around the guided
    /// pass.
    pub align_gain: bool,
    /// Seed of the initial noise.
    pub seed: u64,
}

/// One modality's line of the table.
#[derive(Clone, Debug, Serialize)]
pub struct ModalityRow {
    /// Held-out MAD of the unguided pass.
    pub unguided_mad: f64,
    /// Held-out MAD of the guided pass.
    pub guided_mad: f64,
    /// Change from unguided to guided, in percent.
    pub change_percent: f64,
}

/// OUT/summary.json: the settings first, then what the run found.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// The settings the run used.
    #[serde(flatten)]
    pub settings: RunSettings,
    /// Voxels of the consensus.
    pub voxels: usize,
    /// Of which held out.
    pub heldout_voxels: usize,
    /// Held-out voxels seen by enough views to be scored.
    pub voxels_scored: usize,
    /// Per modality.
    pub consistency: BTreeMap<String, ModalityRow>,
    /// Seconds per stage (0: skipped).
    pub seconds: BTreeMap<String, f64>,
    /// Stages found done and skipped.
    pub skipped: Vec<String>,
}

/// Scores OUT/unguided/ and OUT/guided/ on OUT/consensus.safetensors and writes the summary
/// and the report (`images`: the run's photos; `gt`: true maps for the report).
pub fn run(
    mut resume: Resume,
    images: &[InputImage],
    gt: Option<&Path>,
    settings: RunSettings,
) -> Result<Summary> {
    let out = resume.out().to_path_buf();
    let t = Instant::now();
    let c = consensus_file::read(&out.join("consensus.safetensors"))?;
    let load_pass = |dir: &str| -> Result<_> {
        let path = out.join(dir);
        Ok(read_predictions(&path)?.matched_to(&c.views, &path)?)
    };
    let (unguided, guided) = (load_pass("unguided")?, load_pass("guided")?);
    let before = consistency(&c, &unguided, VoxelSet::Heldout)?;
    let after = consistency(&c, &guided, VoxelSet::Heldout)?;
    resume
        .seconds
        .insert("evaluation".into(), t.elapsed().as_secs_f64());
    let rows: BTreeMap<String, ModalityRow> = before
        .modalities
        .iter()
        .filter_map(|(m, b)| {
            after.modalities.get(m).map(|g| {
                (
                    m.clone(),
                    ModalityRow {
                        unguided_mad: b.mad,
                        guided_mad: g.mad,
                        change_percent: 100.0 * (g.mad - b.mad) / b.mad.max(f64::MIN_POSITIVE),
                    },
                )
            })
        })
        .collect();
    let summary = Summary {
        settings,
        voxels: c.len(),
        heldout_voxels: c.heldout.iter().filter(|&&h| h).count(),
        voxels_scored: after.voxels_scored,
        consistency: rows,
        seconds: resume.seconds,
        skipped: resume.skipped,
    };
    write_json(&out.join("summary.json"), &summary)?;
    let table: Vec<TableRow> = summary
        .consistency
        .iter()
        .map(|(m, r)| (m.clone(), r.unguided_mad, r.guided_mad, r.change_percent))
        .collect();
    let by_name: Vec<InputImage> = c
        .views
        .iter()
        .filter_map(|v| images.iter().find(|i| i.name == v.name).cloned())
        .collect();
    let truth = match gt {
        Some(path) => Some(read_truth(path)?.matched_to(&c.views, path)?),
        None => None,
    };
    let passes = Passes {
        unguided: &unguided,
        guided: &guided,
        truth: truth.as_ref(),
    };
    report::write(&out, &by_name, &passes, &table, &report_settings(&summary))?;
    Ok(summary)
}

/// The settings line of the report.
fn report_settings(summary: &Summary) -> String {
    let s = &summary.settings;
    format!(
        "{} views, {} steps at {} px, {} lr {}, guidance from {} of the steps{}, {} voxels ({} held out, {} scored)",
        s.views.len(),
        s.steps,
        s.processing_resolution,
        s.optimizer,
        s.lr,
        s.guide_from,
        if s.align_gain { ", albedo gain aligned" } else { "" },
        summary.voxels,
        summary.heldout_voxels,
        summary.voxels_scored
    )
}
