//! `geoid bench consistency` as a library: seeded subsets of a rendered scene's views, the
//! consensus of each on the true and on a perturbed geometry, and the held-out consistency
//! and quality against the truth of the input, written (targets) and guided predictions. The
//! predictions come from a file, the simulated predictor, or a model the caller loads
//! ([`SceneModel`]; geoid-method-models has the one for geoid's predictors), so this runner
//! stays engine-free.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use geoid_core::consensus::{self, Consensus, ConsensusConfig};
use geoid_core::evaluation::consistency::{consistency, ConsistencyReport, VoxelSet};
use geoid_core::evaluation::quality::{quality, Quality};
use geoid_core::evaluation::truth::{consensus_error, with_targets, ErrorScore};
use geoid_core::geometry::perturb::Perturbation;
use geoid_core::geometry::Geometry;
use geoid_core::predictions::{Modality, Predictions};
use geoid_core::predictors::PredictorKind;
use geoid_core::rng::{mix64, SplitMix64};
use geoid_core::scene::simulated::SimulatedConfig;
use geoid_core::scene::{self, select_predictions, Scene};
use serde::Serialize;

use crate::config::GuideSettings;
use crate::inputs::{read_predictions, write_json};
use crate::progress::Progress;

/// Which geometries a benchmark scores on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Geometries {
    /// The true and the perturbed one.
    Both,
    /// The scene's true geometry only.
    True,
    /// The perturbed geometry only.
    Perturbed,
}

impl Geometries {
    fn includes(self, name: &str) -> bool {
        match self {
            Geometries::Both => true,
            Geometries::True => name == "true",
            Geometries::Perturbed => name == "perturbed",
        }
    }
}

/// A predictor the benchmark runs itself, and how.
#[derive(Clone, Debug)]
pub struct ModelBench {
    /// The predictor.
    pub kind: PredictorKind,
    /// Its folder or Hub id; `None`: the model's own (pixel: the embedded model).
    pub weights: Option<String>,
    /// DDIM steps; `None`: the paper's.
    pub steps: Option<usize>,
    /// Processing resolution; `None`: the paper's.
    pub resolution: Option<i64>,
    /// Seed of the per-view noise of both passes.
    pub noise_seed: u64,
    /// Samples per view in both passes, combined by the per-pixel median.
    pub ensemble: usize,
    /// Factor on the initial noise of both passes; `None`: the model's own.
    pub noise_scale: Option<f64>,
    /// cpu, cuda, cuda:N or auto.
    pub device: String,
    /// The guided pass.
    pub guide: GuideSettings,
}

/// What a consistency benchmark runs.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// A rendered scene folder (scripts/scenes/render_scenes.py).
    pub scene: PathBuf,
    /// View counts V.
    pub views: Vec<usize>,
    /// Seeded subsets of V views per count.
    pub subsets: usize,
    /// Seed of the subsets.
    pub seed: u64,
    /// Which geometries.
    pub geometries: Geometries,
    /// Initial predictions of a real predictor over the scene's views; `None`: the simulated
    /// predictor, or `model`.
    pub predictions: Option<PathBuf>,
    /// Guided predictions scored on the consensus of `predictions`.
    pub guided: Option<PathBuf>,
    /// A predictor to run on the scene's photos instead.
    pub model: Option<ModelBench>,
    /// The simulated predictor.
    pub simulated: SimulatedConfig,
    /// The perturbation of the geometry.
    pub perturbation: Perturbation,
    /// The consensus.
    pub consensus: ConsensusConfig,
}

/// Scores of one subset.
#[derive(Serialize)]
struct SubsetResult {
    views: Vec<String>,
    voxels: usize,
    input: ConsistencyReport,
    written: ConsistencyReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    guided: Option<ConsistencyReport>,
    consensus_error: BTreeMap<String, ErrorScore>,
    /// Quality of the input predictions against the truth, over the subset's views.
    input_quality: Quality,
    /// Quality of the input with the consensus written at its targets: what a guided pass
    /// that met every target exactly would score, so the accuracy the consensus itself offers
    /// (a guided score below it is accuracy the guidance gave away, one above it came from
    /// the model).
    written_quality: Quality,
    #[serde(skip_serializing_if = "Option::is_none")]
    guided_quality: Option<Quality>,
}

/// Mean and std over subsets.
#[derive(Clone, Copy, Default, Serialize)]
struct Stat {
    mean: f64,
    std: f64,
}

fn stat(v: &[f64]) -> Stat {
    if v.is_empty() {
        return Stat {
            mean: f64::NAN,
            std: f64::NAN,
        };
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    Stat {
        mean,
        std: var.sqrt(),
    }
}

/// One table row: a geometry, a view count, a modality.
#[derive(Serialize)]
struct Row {
    geometry: &'static str,
    views: usize,
    subsets: usize,
    modality: &'static str,
    input_mad: Stat,
    written_mad: Stat,
    #[serde(skip_serializing_if = "Option::is_none")]
    guided_mad: Option<Stat>,
    consensus_error: Stat,
    /// Against the truth: albedo PSNR (dB), roughness / metallic RMSE.
    input_quality: Stat,
    #[serde(skip_serializing_if = "Option::is_none")]
    guided_quality: Option<Stat>,
    /// Quality of the input with the consensus written at its targets.
    written_quality: Stat,
    /// Albedo SSIM (albedo rows only).
    #[serde(skip_serializing_if = "Option::is_none")]
    input_ssim: Option<Stat>,
    #[serde(skip_serializing_if = "Option::is_none")]
    written_ssim: Option<Stat>,
    #[serde(skip_serializing_if = "Option::is_none")]
    guided_ssim: Option<Stat>,
}

/// The quality figure of a modality: albedo PSNR, roughness / metallic RMSE.
fn quality_of(q: &Quality, m: Modality) -> Option<f64> {
    match m {
        Modality::Albedo => q.albedo_psnr,
        Modality::Roughness => q.roughness_rmse,
        Modality::Metallic => q.metallic_rmse,
    }
}

#[derive(Serialize)]
pub struct Report {
    scene: String,
    predictor: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    model: Option<serde_json::Value>,
    simulated: Option<SimulatedConfig>,
    perturbation: Perturbation,
    consensus: consensus::ConsensusConfig,
    rows: Vec<Row>,
    runs: BTreeMap<String, Vec<SubsetResult>>,
}

/// Loads the predictor a benchmark runs for a scene.
pub type LoadModel = fn(&ModelBench, &Scene) -> Result<Box<dyn SceneModel>>;

/// A predictor the benchmark runs itself: implemented over geoid-models by
/// geoid-method-models, so this benchmark and its scoring stay engine-free.
pub trait SceneModel {
    /// The predictor's name in the report.
    fn name(&self) -> String;
    /// The unguided predictions of every view of the scene, a step of `progress` per view.
    fn predict(&mut self, scene: &Scene, progress: &mut dyn Progress) -> Result<Predictions>;
    /// The guided predictions of the views of `c` (the scene's views `idx`).
    fn guide(&mut self, c: &Consensus, idx: &[usize]) -> Result<Predictions>;
    /// The settings and timings of the runs, for the report (`seconds_unguided` measured here).
    fn report(&self, seconds_unguided: f64) -> serde_json::Value;
}

/// The seeded subsets of `v` of `total` views.
fn subsets(total: usize, v: usize, k: usize, seed: u64) -> Vec<Vec<usize>> {
    if v >= total {
        return vec![(0..total).collect()];
    }
    (0..k)
        .map(|j| SplitMix64::new(mix64(seed ^ ((v as u64) << 16) ^ j as u64)).choose(total, v))
        .collect()
}

/// Predictions from a file or folder, matched to the scene's views.
fn read_over(scene: &Scene, path: &Path) -> Result<Predictions> {
    Ok(read_predictions(path)?.matched_to(&scene.views, path)?)
}

/// Runs the benchmark.
pub fn run(
    a: &BenchConfig,
    load: Option<LoadModel>,
    progress: &mut dyn Progress,
) -> Result<Report> {
    if a.views.is_empty() || a.subsets == 0 {
        bail!("--views and --subsets must not be empty");
    }
    let scene = scene::read(&a.scene)?;
    let total = scene.num_views();
    if let Some(&v) = a.views.iter().find(|&&v| v < 2 || v > total) {
        bail!(
            "--views {v}: the scene {} has {total} views and the consensus needs at least 2",
            a.scene.display()
        );
    }
    let sim = a.simulated.clone();
    let mut runner = match (&a.model, load) {
        (Some(m), Some(load)) => Some(load(m, &scene)?),
        (Some(_), None) => {
            bail!("--model needs the model binary: run it as `geoid bench consistency`")
        }
        (None, _) => None,
    };
    let t_unguided = Instant::now();
    let (input, predictor) = match (&a.predictions, &mut runner) {
        (Some(p), _) => (read_over(&scene, p)?, p.display().to_string()),
        (None, Some(r)) => (r.predict(&scene, progress)?, r.name()),
        (None, None) => (
            sim.predict(&scene)?,
            "simulated predictor (not a model)".to_string(),
        ),
    };
    let seconds_unguided = t_unguided.elapsed().as_secs_f64();
    let guided = a
        .guided
        .as_deref()
        .map(|p| read_over(&scene, p))
        .transpose()?;
    let perturbation = a.perturbation.clone();
    let config = a.consensus.clone();
    let scored = scene.scored_truth();
    let true_geo = scene.geometry();
    let perturbed = perturbation.apply(&true_geo)?;
    let geometries: Vec<(&'static str, &Geometry)> =
        [("true", &true_geo), ("perturbed", &perturbed)]
            .into_iter()
            .filter(|(name, _)| a.geometries.includes(name))
            .collect();
    let plan: Vec<(usize, Vec<Vec<usize>>)> = a
        .views
        .iter()
        .map(|&v| (v, subsets(total, v, a.subsets, a.seed)))
        .collect();
    let jobs: usize = plan.iter().map(|(_, s)| s.len()).sum::<usize>() * geometries.len();
    progress.start("bench consistency", Some(jobs));
    let mut rows = Vec::new();
    let mut runs = BTreeMap::new();
    for (geo_name, geo) in geometries {
        for (v, sets) in &plan {
            let mut results = Vec::new();
            for idx in sets {
                let preds = select_predictions(&input, idx);
                let c = consensus::run(geo.select(idx), &preds, &config).with_context(|| {
                    format!("consensus of {v} views on the {geo_name} geometry")
                })?;
                let guided_here = match (&mut runner, &guided) {
                    (Some(r), _) => Some(r.guide(&c, idx)?),
                    (None, Some(g)) => Some(select_predictions(g, idx)),
                    (None, None) => None,
                };
                results.push(score(
                    &c,
                    &preds,
                    guided_here.as_ref(),
                    &scene,
                    &scored,
                    idx,
                )?);
                progress.step(&format!("{geo_name} geometry, {v} views"));
            }
            for m in Modality::ALL {
                let name = m.name();
                let col = |f: &dyn Fn(&SubsetResult) -> Option<f64>| {
                    stat(&results.iter().filter_map(f).collect::<Vec<_>>())
                };
                let mad = |r: &ConsistencyReport| r.modalities.get(name).map(|s| s.mad);
                let has_guided = results.iter().any(|r| r.guided.is_some());
                let albedo = m == Modality::Albedo;
                rows.push(Row {
                    geometry: geo_name,
                    views: *v,
                    subsets: results.len(),
                    modality: name,
                    input_mad: col(&|r| mad(&r.input)),
                    written_mad: col(&|r| mad(&r.written)),
                    guided_mad: has_guided.then(|| col(&|r| r.guided.as_ref().and_then(mad))),
                    consensus_error: col(&|r| r.consensus_error.get(name).map(|e| e.mean)),
                    input_quality: col(&|r| quality_of(&r.input_quality, m)),
                    guided_quality: has_guided.then(|| {
                        col(&|r| r.guided_quality.as_ref().and_then(|q| quality_of(q, m)))
                    }),
                    written_quality: col(&|r| quality_of(&r.written_quality, m)),
                    input_ssim: albedo.then(|| col(&|r| r.input_quality.albedo_ssim)),
                    written_ssim: albedo.then(|| col(&|r| r.written_quality.albedo_ssim)),
                    guided_ssim: (albedo && has_guided)
                        .then(|| col(&|r| r.guided_quality.as_ref().and_then(|q| q.albedo_ssim))),
                });
            }
            runs.insert(format!("{geo_name}/{v}"), results);
        }
    }
    progress.finish();
    let model = runner.as_ref().map(|r| r.report(seconds_unguided));
    let report = Report {
        scene: a.scene.display().to_string(),
        predictor,
        model,
        simulated: a.predictions.is_none().then_some(sim),
        perturbation,
        consensus: config,
        rows,
        runs,
    };
    Ok(report)
}

fn score(
    c: &Consensus,
    preds: &Predictions,
    guided: Option<&Predictions>,
    scene: &Scene,
    scored: &Predictions,
    idx: &[usize],
) -> Result<SubsetResult> {
    // The consensus error reads the truth at voxel centres, all on surfaces (their bilinear
    // taps may reach into the background, as they always have); quality scores the surface.
    let truth = select_predictions(&scene.truth, idx);
    let scored = select_predictions(scored, idx);
    let written = with_targets(c, preds)?;
    Ok(SubsetResult {
        views: idx.iter().map(|&i| scene.views[i].name.clone()).collect(),
        voxels: c.len(),
        input: consistency(c, preds, VoxelSet::Heldout)?,
        written: consistency(c, &written, VoxelSet::Heldout)?,
        guided: guided
            .map(|g| consistency(c, g, VoxelSet::Heldout))
            .transpose()?,
        consensus_error: consensus_error(c, &truth)?,
        input_quality: quality(preds, &scored)?,
        written_quality: quality(&written, &scored)?,
        guided_quality: guided.map(|g| quality(g, &scored)).transpose()?,
    })
}

/// The report as a Markdown table.
pub fn markdown(r: &Report) -> String {
    let guided = r.rows.iter().any(|row| row.guided_mad.is_some());
    let mut s = format!(
        "Scene `{}`, predictions: {}. Held-out MAD (mean +- std over subsets); consensus error = mean |s_v - truth| over voxels; quality against the truth over the subset's views: albedo PSNR (dB) and SSIM, roughness / metallic RMSE; written = the input with the consensus written at its targets.\n\n",
        r.scene, r.predictor
    );
    s += "| geometry | views | subsets | modality | input MAD | written MAD |";
    if guided {
        s += " guided MAD |";
    }
    s += " consensus error | input PSNR / RMSE | written PSNR / RMSE |";
    if guided {
        s += " guided PSNR / RMSE |";
    }
    s += " input SSIM | written SSIM |";
    if guided {
        s += " guided SSIM |";
    }
    let cols = if guided { 14 } else { 11 };
    s += &format!("\n|---|---:|---:|---|{}\n", "---:|".repeat(cols - 4));
    let f = |x: Stat| format!("{:.4} +- {:.4}", x.mean, x.std);
    let q = |x: Option<Stat>| x.map_or("".to_string(), f);
    for row in &r.rows {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} |",
            row.geometry,
            row.views,
            row.subsets,
            row.modality,
            f(row.input_mad),
            f(row.written_mad)
        );
        if guided {
            s += &format!(" {} |", q(row.guided_mad));
        }
        s += &format!(
            " {} | {} | {} |",
            f(row.consensus_error),
            f(row.input_quality),
            f(row.written_quality)
        );
        if guided {
            s += &format!(" {} |", q(row.guided_quality));
        }
        s += &format!(" {} | {} |", q(row.input_ssim), q(row.written_ssim));
        if guided {
            s += &format!(" {} |", q(row.guided_ssim));
        }
        s += "\n";
    }
    s
}

/// Writes `consistency.md` and `consistency.json` of `report` into `out`; returns the JSON's
/// path (the CLI draws its plots from it).
pub fn write(report: &Report, out: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    geoid_core::io::atomic::write_bytes_atomic(
        &out.join("consistency.md"),
        markdown(report).as_bytes(),
    )?;
    let json = out.join("consistency.json");
    write_json(&json, report)?;
    Ok(json)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsets_are_seeded_distinct_and_one_when_all_views() {
        let a = subsets(32, 8, 5, 0);
        assert_eq!(a.len(), 5);
        assert!(a.iter().all(|s| s.len() == 8));
        assert_eq!(a, subsets(32, 8, 5, 0));
        assert_ne!(a[0], a[1]);
        assert_eq!(subsets(32, 32, 5, 0), vec![(0..32).collect::<Vec<_>>()]);
    }

    #[test]
    fn stat_by_hand() {
        let s = stat(&[1.0, 3.0]);
        assert_eq!((s.mean, s.std), (2.0, 1.0));
    }
}
