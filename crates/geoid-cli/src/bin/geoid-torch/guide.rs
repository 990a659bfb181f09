//! `geoid guide`: phase 3 alone - the guided pass of the predictor over the views of a
//! consensus file.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use geoid_cli::commands::options::model::ModelArgs;
use geoid_cli::commands::options::subset::ViewSubsetArgs;
use geoid_cli::commands::options::GuideArgs;
use geoid_cli::progress::bar;
use geoid_core::consensus::file as consensus_file;
use geoid_core::io::manifest::Fingerprint;
use geoid_method::config::{GuideSettings, ModelSettings};
use geoid_method::inputs::{check_output, write_json};
use geoid_method::shard::{restrict_consensus, ViewSubset};
use geoid_method_models::guidance::Guidance as _;
use geoid_method_models::predictor::{images_fingerprint, Model as _};
use serde::Serialize;

use crate::predict::{summary_name, write_pass};

/// Writes OUT like `geoid predict` does, plus OUT/guide.json (settings, per-view target
/// counts and the loss at every guided step); with --shard or --view-names only those views'
/// folders and `OUT/guide.<shard>.json` (`geoid merge --consensus` then writes the combined files).
#[derive(clap::Args)]
pub struct Args {
    /// The consensus file (`geoid consensus` output).
    #[arg(long, value_name = "FILE")]
    pub consensus: PathBuf,
    /// Folder of the photos the consensus was made from.
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub guide: GuideArgs,
    #[command(flatten)]
    pub subset: ViewSubsetArgs,
}

#[derive(Serialize)]
struct ViewReport {
    name: String,
    targets_albedo: usize,
    targets_roughness: usize,
    targets_metallic: usize,
    /// Per pass (`joint` for Marigold, the modality for RGB<->X), the loss at each guided step.
    losses: BTreeMap<String, Vec<f64>>,
}

#[derive(Serialize)]
struct Summary {
    model: &'static str,
    weights: String,
    consensus: String,
    steps: usize,
    processing_resolution: i64,
    optimizer: String,
    lr: f64,
    guide_from: f64,
    grad_through_unet: bool,
    device: String,
    seconds_load: f64,
    seconds_guide: f64,
    seconds_per_view: f64,
    views: Vec<ViewReport>,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    check_output(&a.out, &[&a.images, &a.consensus])?;
    let m = ModelSettings::from(&a.model);
    let subset = ViewSubset::from(&a.subset);
    let (steps, resolution) = m.paper_steps_and_resolution();
    let settings = GuideSettings::from(&a.guide);
    if settings.align_gain {
        bail!(
            "--align-gain needs each view's unguided albedo, which `geoid guide` is not given: \
             run the whole method with `geoid run --align-gain` (it keeps the unguided pass in OUT/unguided/)"
        );
    }
    let cfg = settings.config(m.kind(), steps)?;
    let png = m.png()?;
    let opts = m.options(true, 1)?;
    let consensus = consensus_file::read(&a.consensus)?;
    let names: Vec<String> = consensus.views.iter().map(|v| v.name.clone()).collect();
    let picked = subset.pick(&names)?;
    let consensus = restrict_consensus(consensus, &picked);
    let mut l = m.load(&a.images)?;
    let key = Fingerprint::new()
        .path(&a.consensus)?
        .str(&images_fingerprint(&l.images)?.hex())
        .str(&m.fingerprint(steps, resolution, &opts)?.hex())
        .str(&format!("{cfg:?}"))
        .hex();
    let t0 = Instant::now();
    let pb = bar(picked.len() as u64, "guided pass");
    let (out, views) = l
        .model
        .guide(&l.images, &consensus, &opts, &cfg, &mut l.noise, |v| {
            pb.set_message(format!("guided pass ({})", v.name));
            pb.inc(1);
        })?;
    pb.finish_and_clear();
    let seconds_guide = t0.elapsed().as_secs_f64();
    write_pass(
        &a.out,
        &out,
        png,
        &key,
        (!subset.is_some()).then_some(names.as_slice()),
    )?;
    let n = views.len().max(1);
    let summary = Summary {
        model: l.model.kind().name(),
        weights: l.root.display().to_string(),
        consensus: a.consensus.display().to_string(),
        steps: l.model.steps(&opts),
        processing_resolution: l.model.resolution(&opts),
        optimizer: format!("{:?}", cfg.optimizer),
        lr: cfg.lr,
        guide_from: cfg.guide_from,
        grad_through_unet: cfg.grad_through_unet,
        device: l.device.clone(),
        seconds_load: l.seconds_load,
        seconds_guide,
        seconds_per_view: seconds_guide / n as f64,
        views: views
            .into_iter()
            .map(|v| ViewReport {
                name: v.name,
                targets_albedo: v.targets[0],
                targets_roughness: v.targets[1],
                targets_metallic: v.targets[2],
                losses: v
                    .passes
                    .into_iter()
                    .map(|p| (p.label, p.log.iter().filter_map(|s| s.loss).collect()))
                    .collect(),
            })
            .collect(),
    };
    write_json(&a.out.join(summary_name("guide", &subset)), &summary)?;
    eprintln!(
        "{} views guided in {seconds_guide:.1} s ({:.2} s per view); predictions in {}",
        summary.views.len(),
        summary.seconds_per_view,
        a.out.display()
    );
    if subset.is_some() {
        eprintln!(
            "once every shard is done: geoid merge {} --consensus {}",
            a.out.display(),
            a.consensus.display()
        );
    }
    Ok(())
}
