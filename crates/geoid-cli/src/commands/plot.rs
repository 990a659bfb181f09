//! `geoid plot`: the plots of a consistency benchmark or a training run, drawn from the JSON it
//! wrote. The commands themselves draw their plots this way, so a committed plot can be redrawn
//! (after a change to the drawing, say) without rerunning the models behind it.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Deserialize;

use super::bench_consistency;
use crate::plot::{Figure, Panel, Series, XAxis};
use geoid_method::inputs::read_json;

/// Options of `geoid plot`.
#[derive(clap::Args)]
pub struct Args {
    /// `consistency.json` of `geoid bench consistency` (writes consistency.svg and .png beside
    /// it) or `training.json` of `geoid train` (writes loss.svg and .png beside it).
    #[arg(required = true, value_name = "FILE")]
    pub json: Vec<PathBuf>,
}

/// Draws the plots of every file.
pub fn run(a: Args) -> Result<()> {
    for path in &a.json {
        let value = read_json(path)?;
        let written = if value.get("rows").is_some() {
            bench_consistency::plots(path, value)?
        } else if value.get("log").is_some() {
            loss_plots(path, value)?
        } else {
            bail!(
                "{}: neither a consistency benchmark's report (no \"rows\") nor a training report \
                 (no \"log\")",
                path.display()
            );
        };
        println!("wrote {written}");
    }
    Ok(())
}

/// A step of a training report's log; the rest of the report does not enter the plot.
#[derive(Deserialize)]
struct Step {
    step: usize,
    loss: f64,
    validation: Option<f64>,
}

#[derive(Deserialize)]
struct Training {
    log: Vec<Step>,
}

/// Draws `loss.svg` and `loss.png` beside `training.json` (read as `value`).
pub fn loss_plots(json: &Path, value: serde_json::Value) -> Result<String> {
    let t: Training =
        serde_json::from_value(value).with_context(|| format!("reading {}", json.display()))?;
    let dir = json.parent().unwrap_or(Path::new("."));
    loss_figure(&t.log).write_svg_and_png(dir, "loss")
}

/// Training loss (mean per 50 steps: single steps scatter too much to read) and validation
/// loss against the step.
fn loss_figure(log: &[Step]) -> Figure {
    let train: Vec<(f64, f64, f64)> = log
        .chunks(50)
        .map(|c| {
            let mean = c.iter().map(|x| x.loss).sum::<f64>() / c.len() as f64;
            (c[c.len() - 1].step as f64, mean, 0.0)
        })
        .collect();
    let val = log
        .iter()
        .filter_map(|x| x.validation.map(|v| (x.step as f64, v, 0.0)))
        .collect();
    Figure {
        panels: vec![Panel {
            title: "pixel model training".into(),
            series: vec![
                Series {
                    label: "training (mean of 50 steps)".into(),
                    colour: [0.12, 0.47, 0.71],
                    dashed: false,
                    points: train,
                },
                Series {
                    label: "validation (EMA weights)".into(),
                    colour: [1.0, 0.5, 0.05],
                    dashed: false,
                    points: val,
                },
            ],
        }],
        x_label: "step".into(),
        y_label: "v-prediction MSE".into(),
        x_axis: XAxis::Linear,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stat(mean: Option<f64>) -> serde_json::Value {
        serde_json::json!({ "mean": mean, "std": 0.01 })
    }

    #[test]
    fn redraws_both_kinds_beside_their_json_and_refuses_others() {
        let dir = tempfile::tempdir().unwrap();
        let training = dir.path().join("run/training.json");
        std::fs::create_dir_all(training.parent().unwrap()).unwrap();
        let log: Vec<_> = (1..=120)
            .map(|s| {
                let validation = (s % 60 == 0).then_some(0.5 / s as f64);
                serde_json::json!({ "step": s, "loss": 1.0 / s as f64, "validation": validation })
            })
            .collect();
        std::fs::write(
            &training,
            serde_json::json!({ "steps": 120, "log": log }).to_string(),
        )
        .unwrap();
        // A report from before the quality columns, with a modality no subset scored (NaN
        // written as null).
        let bench = dir.path().join("bench/consistency.json");
        std::fs::create_dir_all(bench.parent().unwrap()).unwrap();
        let rows: Vec<_> = [4, 8]
            .into_iter()
            .flat_map(|v| {
                ["albedo", "roughness", "metallic"].map(|m| {
                    let mean = (m != "metallic").then_some(0.1 / v as f64);
                    serde_json::json!({
                        "geometry": "true", "views": v, "subsets": 5, "modality": m,
                        "input_mad": stat(mean), "written_mad": stat(mean),
                        "consensus_error": stat(mean),
                    })
                })
            })
            .collect();
        std::fs::write(&bench, serde_json::json!({ "rows": rows }).to_string()).unwrap();
        run(Args {
            json: vec![training.clone(), bench.clone()],
        })
        .unwrap();
        let svg = std::fs::read_to_string(dir.path().join("run/loss.svg")).unwrap();
        assert!(svg.contains("pixel model training") && svg.contains("validation (EMA weights)"));
        assert!(dir.path().join("run/loss.png").is_file());
        let svg = std::fs::read_to_string(dir.path().join("bench/consistency.svg")).unwrap();
        assert!(svg.contains("input MAD (true geometry)") && svg.contains("metallic"));
        assert!(dir.path().join("bench/consistency.png").is_file());

        let other = dir.path().join("other.json");
        std::fs::write(&other, "{\"views\": 3}").unwrap();
        let e = run(Args { json: vec![other] }).unwrap_err().to_string();
        assert!(e.contains("neither a consistency benchmark"), "{e}");
    }
}
