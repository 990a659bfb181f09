//! `geoid demo`: the whole method on a committed benchmark scene with the embedded pixel
//! model, so a fresh machine shows it working with no download: a perturbed copy of the true
//! geometry (what an estimate such as VGGT's looks like), then for a few view counts the
//! unguided pass, the consensus, the guided pass and the evaluation - held-out MAD and the
//! quality against the true maps, unguided vs guided.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use geoid_core::consensus::file as consensus_file;
use geoid_core::evaluation::quality::{quality, Quality};
use geoid_core::predictions::Modality;
use geoid_core::{geometry, scene};
use serde::Serialize;

use geoid_cli::commands::options::scene::PerturbArgs;
use geoid_cli::plot::{Figure, Panel, Series, XAxis};
use geoid_cli::progress::Bars;
use geoid_core::predictors::PredictorKind;
use geoid_method::config::RunConfig;
use geoid_method::inputs::{check_output, read_predictions, write_json};

/// Writes `OUT/geometry.safetensors` (the perturbed geometry), `OUT/v<V>/` (one `geoid run` per
/// view count: predictions, consensus, report.html), OUT/demo.md and demo.json (the table),
/// OUT/demo.png and demo.svg (MAD against the view count, unguided and guided).
#[derive(clap::Args)]
pub struct Args {
    /// A rendered scene (default: the tabletop scene of the repository, run from its root).
    #[arg(long, value_name = "DIR", default_value = "data/scenes/tabletop")]
    pub scene: PathBuf,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "geoid-demo")]
    pub out: PathBuf,
    /// View counts, one run each (views drawn with seed 0).
    #[arg(long, value_delimiter = ',', default_value = "4,8,16")]
    pub views: Vec<usize>,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value_t = geoid_method::config::ModelSettings::default().device)]
    pub device: String,
    #[command(flatten)]
    pub perturb: PerturbArgs,
}

#[derive(Serialize)]
struct DemoRow {
    views: usize,
    unguided_mad: BTreeMap<String, f64>,
    guided_mad: BTreeMap<String, f64>,
    unguided_quality: Quality,
    guided_quality: Quality,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    if a.views.is_empty() {
        bail!("--views needs at least one view count");
    }
    if !a.scene.join("scene.json").is_file() {
        bail!(
            "{}: no rendered scene here; run `geoid demo` from the repository root (the scenes are in data/scenes/) or pass --scene",
            a.scene.display()
        );
    }
    check_output(&a.out, &[&a.scene])?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let s = scene::read(&a.scene)?;
    let geo_path = a.out.join("geometry.safetensors");
    geometry::file::write(&geo_path, &a.perturb.config().apply(&s.geometry())?)?;
    let truth = s.scored_truth();
    let mut rows = Vec::new();
    for &v in &a.views {
        let out = a.out.join(format!("v{v}"));
        eprintln!("== {v} views ==");
        let mut cfg = RunConfig::new(a.scene.join("images"), &out);
        cfg.geometry = Some(geo_path.clone());
        cfg.model.model = PredictorKind::Pixel;
        cfg.consensus.estimator = PredictorKind::Pixel.default_estimator();
        cfg.model.device.clone_from(&a.device);
        cfg.views = Some(v);
        let outcome = geoid_method_models::run::run(&cfg, &mut Bars::default())?;
        geoid_cli::outcome::print(&outcome, &out);
        let c = consensus_file::read(&out.join("consensus.safetensors"))?;
        let gt = truth.clone().matched_to(&c.views, &a.scene.join("gt"))?;
        let score = |dir: &str| -> Result<(BTreeMap<String, f64>, Quality)> {
            let p = read_predictions(&out.join(dir))?.matched_to(&c.views, &out.join(dir))?;
            let mad = geoid_core::evaluation::consistency::consistency(
                &c,
                &p,
                geoid_core::evaluation::consistency::VoxelSet::Heldout,
            )?;
            let mads = mad
                .modalities
                .iter()
                .map(|(m, s)| (m.clone(), s.mad))
                .collect();
            Ok((mads, quality(&p, &gt)?))
        };
        let (unguided_mad, unguided_quality) = score("unguided")?;
        let (guided_mad, guided_quality) = score("guided")?;
        rows.push(DemoRow {
            views: v,
            unguided_mad,
            guided_mad,
            unguided_quality,
            guided_quality,
        });
    }
    let table = markdown(&a, &rows);
    println!("\n{table}");
    geoid_core::io::atomic::write_bytes_atomic(&a.out.join("demo.md"), table.as_bytes())?;
    write_json(&a.out.join("demo.json"), &rows)?;
    let fig = figure(&rows);
    fig.write_png(&a.out.join("demo.png"))?;
    fig.write_svg(&a.out.join("demo.svg"))?;
    println!(
        "outputs in {}: demo.md, demo.json, demo.png, and per view count v<V>/report.html",
        a.out.display()
    );
    Ok(())
}

fn markdown(a: &Args, rows: &[DemoRow]) -> String {
    let opt = |x: Option<f64>, d: usize| x.map_or("-".into(), |v| format!("{v:.d$}"));
    let mut s = format!(
        "geoid demo: scene `{}`, perturbed geometry, embedded pixel model. Held-out MAD (lower is more consistent) and quality against the true maps.\n\n",
        a.scene.display()
    );
    s += "| views | albedo MAD unguided | guided | roughness MAD unguided | guided | metallic MAD unguided | guided | albedo PSNR unguided | guided | albedo SSIM unguided | guided | roughness RMSE unguided | guided | metallic RMSE unguided | guided |\n";
    s += &format!("|{}\n", "---:|".repeat(15));
    for r in rows {
        s += &format!("| {} |", r.views);
        for m in Modality::ALL {
            let g = |t: &BTreeMap<String, f64>| opt(t.get(m.name()).copied(), 4);
            s += &format!(" {} | {} |", g(&r.unguided_mad), g(&r.guided_mad));
        }
        let (u, g) = (&r.unguided_quality, &r.guided_quality);
        s += &format!(
            " {} | {} | {} | {} | {} | {} | {} | {} |\n",
            opt(u.albedo_psnr, 2),
            opt(g.albedo_psnr, 2),
            opt(u.albedo_ssim, 3),
            opt(g.albedo_ssim, 3),
            opt(u.roughness_rmse, 4),
            opt(g.roughness_rmse, 4),
            opt(u.metallic_rmse, 4),
            opt(g.metallic_rmse, 4)
        );
    }
    s
}

fn figure(rows: &[DemoRow]) -> Figure {
    let line = |m: Modality, guided: bool| Series {
        label: if guided { "guided" } else { "unguided" }.into(),
        colour: if guided {
            [1.0, 0.5, 0.05]
        } else {
            [0.12, 0.47, 0.71]
        },
        dashed: !guided,
        points: rows
            .iter()
            .filter_map(|r| {
                let t = if guided {
                    &r.guided_mad
                } else {
                    &r.unguided_mad
                };
                t.get(m.name()).map(|&y| (r.views as f64, y, 0.0))
            })
            .collect(),
    };
    Figure {
        panels: Modality::ALL
            .iter()
            .map(|&m| Panel {
                title: format!("{} held-out MAD", m.name()),
                series: vec![line(m, false), line(m, true)],
            })
            .collect(),
        x_label: "views".into(),
        y_label: "MAD".into(),
        x_axis: XAxis::Log2,
    }
}
