//! `geoid bench consistency`: the shape of the paper's Table 1 on a rendered scene, where the
//! truth is known. For each view count V and k seeded subsets of V views, on the true and on a
//! perturbed geometry: the held-out MAD of the input predictions, of the predictions with the
//! consensus values written at their targets (what a guided pass that met every target would
//! give), of optional guided predictions, and the error of the consensus values against the
//! true maps.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use geoid_core::consensus::{self, Consensus};
use geoid_core::evaluation::consistency::{consistency, ConsistencyReport, VoxelSet};
use geoid_core::evaluation::truth::{consensus_error, with_targets, ErrorScore};
use geoid_core::geometry::perturb::Perturbation;
use geoid_core::geometry::Geometry;
use geoid_core::predictions::{Modality, Predictions};
use geoid_core::rng::{mix64, SplitMix64};
use geoid_core::scene::simulated::SimulatedConfig;
use geoid_core::scene::{self, select_predictions, Scene};
use serde::{Deserialize, Serialize};

use super::options::scene::{PerturbArgs, SimulatedArgs};
use crate::plot::{Figure, Panel, Series, XAxis};
use crate::progress::bar;
use geoid_core::evaluation::quality::{quality, Quality};
use geoid_method::inputs::{read_json, read_predictions, write_json};
use std::time::Instant;

/// Options of `geoid bench consistency`.
#[derive(clap::Args)]
pub struct ConsistencyBench {
    /// A rendered scene folder (scripts/scenes/render_scenes.py).
    #[arg(long, value_name = "DIR")]
    pub scene: PathBuf,
    /// View counts V.
    #[arg(long, value_delimiter = ',', default_value = "4,8,16,32")]
    pub views: Vec<usize>,
    /// Seeded subsets of V views per count (one when V is all views: every subset is the same).
    #[arg(long, default_value_t = 5)]
    pub subsets: usize,
    /// Seed of the subsets.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Which geometries: the true one, the perturbed one, or both.
    #[arg(long, default_value = "both", value_parser = ["both", "true", "perturbed"])]
    pub geometry: String,
    /// Initial predictions of a real predictor (a predictions folder or file over the scene's
    /// views); default: the simulated predictor.
    #[arg(long, value_name = "DIR|FILE")]
    pub predictions: Option<PathBuf>,
    /// Guided predictions of the same predictor, scored on the consensus of --predictions
    /// (they should come from the targets of that consensus for the same views).
    #[arg(long, value_name = "DIR|FILE", requires = "predictions")]
    pub guided: Option<PathBuf>,
    /// Run this predictor on the scene's photos instead of reading predictions: the unguided
    /// pass once per view, then for every subset the consensus of its views and the guided pass
    /// of those views by that consensus (the whole method per subset). `pixel` needs no
    /// download; the others take --weights.
    #[arg(long, value_enum, conflicts_with = "predictions")]
    pub model: Option<super::options::Model>,
    /// The model folder or Hub id (default: the model's own; pixel: the embedded model).
    #[arg(long, value_name = "DIR|HUB_ID", requires = "model")]
    pub weights: Option<String>,
    /// DDIM steps (default: the paper's setting of the model).
    #[arg(long, requires = "model")]
    pub steps: Option<usize>,
    /// Processing resolution (default: the paper's setting of the model).
    #[arg(long, requires = "model")]
    pub resolution: Option<i64>,
    /// Seed of the per-view noise of both passes.
    #[arg(long, default_value_t = 0)]
    pub noise_seed: u64,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
    #[command(flatten)]
    pub guide: super::options::GuideArgs,
    /// Writes `consistency.md`, `.json`, `.png` and `.svg` here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub simulated: SimulatedArgs,
    #[command(flatten)]
    pub perturb: PerturbArgs,
    #[command(flatten)]
    pub settings: super::options::consensus::Settings,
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
    /// Albedo SSIM (albedo rows only).
    #[serde(skip_serializing_if = "Option::is_none")]
    input_ssim: Option<Stat>,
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
struct Report {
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

/// Loads the predictor of `--model` for a scene.
pub type LoadModel =
    fn(&ConsistencyBench, super::options::Model, &Scene) -> Result<Box<dyn SceneModel>>;

/// A predictor the benchmark runs itself (`--model`): implemented by `geoid-torch`, which
/// owns the models, so this benchmark and its scoring stay engine-free.
pub trait SceneModel {
    /// The predictor's name in the report.
    fn name(&self) -> String;
    /// The unguided predictions of every view of the scene.
    fn predict(&mut self, scene: &Scene) -> Result<Predictions>;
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
pub fn run(a: ConsistencyBench, load: Option<LoadModel>) -> Result<()> {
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
    let sim = a.simulated.config();
    let mut runner = match (a.model, load) {
        (Some(m), Some(load)) => Some(load(&a, m, &scene)?),
        (Some(_), None) => {
            bail!("--model needs the model binary: run it as `geoid bench consistency`")
        }
        (None, _) => None,
    };
    let t_unguided = Instant::now();
    let (input, predictor) = match (&a.predictions, &mut runner) {
        (Some(p), _) => (read_over(&scene, p)?, p.display().to_string()),
        (None, Some(r)) => (r.predict(&scene)?, r.name()),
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
    let perturbation = a.perturb.config();
    let config = a.settings.config();
    let true_geo = scene.geometry();
    let perturbed = perturbation.apply(&true_geo)?;
    let geometries: Vec<(&'static str, &Geometry)> =
        [("true", &true_geo), ("perturbed", &perturbed)]
            .into_iter()
            .filter(|(name, _)| a.geometry == "both" || a.geometry == *name)
            .collect();
    let plan: Vec<(usize, Vec<Vec<usize>>)> = a
        .views
        .iter()
        .map(|&v| (v, subsets(total, v, a.subsets, a.seed)))
        .collect();
    let jobs: usize = plan.iter().map(|(_, s)| s.len()).sum::<usize>() * geometries.len();
    let pb = bar(jobs as u64, "bench consistency");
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
                results.push(score(&c, &preds, guided_here.as_ref(), &scene, idx)?);
                pb.inc(1);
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
                    input_ssim: albedo.then(|| col(&|r| r.input_quality.albedo_ssim)),
                    guided_ssim: (albedo && has_guided)
                        .then(|| col(&|r| r.guided_quality.as_ref().and_then(|q| q.albedo_ssim))),
                });
            }
            runs.insert(format!("{geo_name}/{v}"), results);
        }
    }
    pb.finish_and_clear();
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
    let table = markdown(&report);
    print!("{table}");
    if let Some(out) = &a.out {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        geoid_core::io::atomic::write_bytes_atomic(&out.join("consistency.md"), table.as_bytes())?;
        let json = out.join("consistency.json");
        write_json(&json, &report)?;
        plots(&json, read_json(&json)?)?;
        println!("wrote {}/consistency.{{md,json,svg,png}}", out.display());
    }
    Ok(())
}

fn score(
    c: &Consensus,
    preds: &Predictions,
    guided: Option<&Predictions>,
    scene: &Scene,
    idx: &[usize],
) -> Result<SubsetResult> {
    let truth = select_predictions(&scene.truth, idx);
    Ok(SubsetResult {
        views: idx.iter().map(|&i| scene.views[i].name.clone()).collect(),
        voxels: c.len(),
        input: consistency(c, preds, VoxelSet::Heldout)?,
        written: consistency(c, &with_targets(c, preds)?, VoxelSet::Heldout)?,
        guided: guided
            .map(|g| consistency(c, g, VoxelSet::Heldout))
            .transpose()?,
        consensus_error: consensus_error(c, &truth)?,
        input_quality: quality(preds, &truth)?,
        guided_quality: guided.map(|g| quality(g, &truth)).transpose()?,
    })
}

fn markdown(r: &Report) -> String {
    let guided = r.rows.iter().any(|row| row.guided_mad.is_some());
    let mut s = format!(
        "Scene `{}`, predictions: {}. Held-out MAD (mean +- std over subsets); consensus error = mean |s_v - truth| over voxels; quality against the truth over the subset's views: albedo PSNR (dB) and SSIM, roughness / metallic RMSE.\n\n",
        r.scene, r.predictor
    );
    s += "| geometry | views | subsets | modality | input MAD | written MAD |";
    if guided {
        s += " guided MAD |";
    }
    s += " consensus error | input PSNR / RMSE |";
    if guided {
        s += " guided PSNR / RMSE |";
    }
    s += " input SSIM |";
    if guided {
        s += " guided SSIM |";
    }
    let cols = if guided { 12 } else { 9 };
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
        s += &format!(" {} | {} |", f(row.consensus_error), f(row.input_quality));
        if guided {
            s += &format!(" {} |", q(row.guided_quality));
        }
        s += &format!(" {} |", q(row.input_ssim));
        if guided {
            s += &format!(" {} |", q(row.guided_ssim));
        }
        s += "\n";
    }
    s
}

/// What the plot takes from a report's rows. Read from the JSON, so that `geoid plot` draws
/// committed reports too, those written before the quality columns included.
#[derive(Deserialize)]
struct PlotRow {
    geometry: String,
    views: usize,
    modality: String,
    input_mad: PlotStat,
    written_mad: PlotStat,
    guided_mad: Option<PlotStat>,
    consensus_error: PlotStat,
}

/// A [`Stat`] as JSON has it: a NaN (no subset scored) is written as null.
#[derive(Clone, Copy, Deserialize)]
struct PlotStat {
    mean: Option<f64>,
    std: Option<f64>,
}

#[derive(Deserialize)]
struct PlotReport {
    rows: Vec<PlotRow>,
}

/// Draws `consistency.svg` and `consistency.png` beside `consistency.json` (read as `value`).
pub fn plots(json: &Path, value: serde_json::Value) -> Result<String> {
    let r: PlotReport =
        serde_json::from_value(value).with_context(|| format!("reading {}", json.display()))?;
    let dir = json.parent().unwrap_or(Path::new("."));
    figure(&r.rows).write_svg_and_png(dir, "consistency")
}

fn figure(rows: &[PlotRow]) -> Figure {
    let blue = [0.12, 0.47, 0.71];
    let orange = [1.0, 0.5, 0.05];
    let green = [0.17, 0.63, 0.17];
    let purple = [0.58, 0.4, 0.74];
    let panels = Modality::ALL
        .iter()
        .map(|m| {
            let mut series = Vec::new();
            for (geo, dashed) in [("true", false), ("perturbed", true)] {
                let rows: Vec<&PlotRow> = rows
                    .iter()
                    .filter(|row| row.geometry == geo && row.modality == m.name())
                    .collect();
                let pts = |f: &dyn Fn(&PlotRow) -> Option<PlotStat>| {
                    rows.iter()
                        .filter_map(|row| {
                            let s = f(row)?;
                            Some((row.views as f64, s.mean?, s.std.unwrap_or(0.0)))
                        })
                        .filter(|p| p.1.is_finite())
                        .collect::<Vec<_>>()
                };
                let mut add = |label: &str, colour, points: Vec<(f64, f64, f64)>| {
                    if !points.is_empty() {
                        series.push(Series {
                            label: format!("{label} ({geo} geometry)"),
                            colour,
                            dashed,
                            points,
                        });
                    }
                };
                add("input MAD", blue, pts(&|row| Some(row.input_mad)));
                add("written MAD", orange, pts(&|row| Some(row.written_mad)));
                add("guided MAD", purple, pts(&|row| row.guided_mad));
                add(
                    "consensus error",
                    green,
                    pts(&|row| Some(row.consensus_error)),
                );
            }
            Panel {
                title: m.name().to_string(),
                series,
            }
        })
        .collect();
    Figure {
        panels,
        x_label: "views".into(),
        y_label: "MAD / error".into(),
        x_axis: XAxis::Log2,
    }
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
