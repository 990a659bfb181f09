//! `geoid bench consistency`: the command line of [`geoid_method::bench`] (the runner), which
//! prints its table, writes the report and draws the plots from it.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use geoid_core::predictions::Modality;
use geoid_method::bench::{self, BenchConfig, Geometries, LoadModel, ModelBench};
use geoid_method::config::GuideSettings;
use geoid_method::inputs::read_json;
use serde::Deserialize;

use super::options::scene::{PerturbArgs, SimulatedArgs};
use crate::plot::{Figure, Panel, Series, XAxis};
use crate::progress::Bars;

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
    /// Samples per view in both passes, combined by the per-pixel median (Marigold and the
    /// pixel model).
    #[arg(long, value_name = "E", default_value_t = 1, requires = "model", value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=64))]
    pub ensemble: usize,
    /// Factor on the initial noise of both passes (default: the model's own; the embedded
    /// pixel model's is 0.9).
    #[arg(long, value_name = "S", requires = "model")]
    pub noise_scale: Option<f64>,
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

impl ConsistencyBench {
    /// The runner's settings.
    pub fn config(&self) -> BenchConfig {
        BenchConfig {
            scene: self.scene.clone(),
            views: self.views.clone(),
            subsets: self.subsets,
            seed: self.seed,
            geometries: match self.geometry.as_str() {
                "true" => Geometries::True,
                "perturbed" => Geometries::Perturbed,
                _ => Geometries::Both,
            },
            predictions: self.predictions.clone(),
            guided: self.guided.clone(),
            model: self.model.map(|m| ModelBench {
                kind: m.kind(),
                weights: self.weights.clone(),
                steps: self.steps,
                resolution: self.resolution,
                noise_seed: self.noise_seed,
                ensemble: self.ensemble,
                noise_scale: self.noise_scale,
                device: self.device.clone(),
                guide: GuideSettings::from(&self.guide),
            }),
            simulated: self.simulated.config(),
            perturbation: self.perturb.config(),
            consensus: self.settings.config_for(self.model.map(|m| m.kind())),
        }
    }
}

/// Runs the benchmark (`load`: the model binary's loader of `--model`), prints its table and
/// writes the report and plots under `--out`.
pub fn run(a: ConsistencyBench, load: Option<LoadModel>) -> Result<()> {
    let report = bench::run(&a.config(), load, &mut Bars::default())?;
    print!("{}", bench::markdown(&report));
    if let Some(out) = &a.out {
        let json = bench::write(&report, out)?;
        plots(&json, read_json(&json)?)?;
        println!("wrote {}/consistency.{{md,json,svg,png}}", out.display());
    }
    Ok(())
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
