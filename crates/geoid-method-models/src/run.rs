//! The whole method as one call: geometry, unguided pass, consensus, guided pass, evaluation,
//! each skipped when the manifest has it done with the same key, so an interrupted run resumes.
//!
//! A run of one stage (`only`), and of one shard of a per-view pass (`subset`), lets a
//! scheduler spread a scene over machines sharing OUT: geometry, then the unguided shards,
//! then the consensus (which merges the unguided views after checking that every one is
//! there), then the guided shards, then the evaluation.

use anyhow::{bail, Context, Result};
use geoid_core::consensus::file as consensus_file;
use geoid_core::geometry as geometry_file;
use geoid_core::guidance::gain;
use geoid_core::io::manifest::Fingerprint;
use geoid_core::predictions::Modality;
use geoid_models::predict::{list_images, InputImage, PredictOutput};

use crate::geometry::{self, Vggt};
use crate::guidance::Guidance;
use crate::predictor::{images_fingerprint, Loaded, Model};
use geoid_method::config::RunConfig;
use geoid_method::consensus;
use geoid_method::evaluation::{self, RunSettings};
use geoid_method::inputs::{check_output, read_predictions};
use geoid_method::lock::lock_output;
use geoid_method::outcome::RunOutcome;
use geoid_method::pass::{Pass, ViewMaps};
use geoid_method::progress::Progress;
use geoid_method::resume::{not_done, Resume};
use geoid_method::shard::restrict_consensus;
use geoid_method::stage::{Role, Stage};

/// A pass's maps as the library writes them.
fn view_maps(p: PredictOutput) -> ViewMaps {
    ViewMaps {
        predictions: p.predictions,
        extra: p.extra,
    }
}

/// Runs `cfg` into `cfg.out`.
pub fn run(cfg: &RunConfig, progress: &mut dyn Progress) -> Result<RunOutcome> {
    let mut inputs = vec![cfg.images.as_path()];
    inputs.extend(cfg.geometry.as_deref());
    inputs.extend(cfg.gt.as_deref());
    check_output(&cfg.out, &inputs)?;
    std::fs::create_dir_all(&cfg.out).with_context(|| format!("creating {}", cfg.out.display()))?;
    let sharded = cfg.subset.is_some();
    if sharded && !matches!(cfg.only, Some(Stage::Unguided | Stage::Guided)) {
        bail!(
            "--shard and --view-names split a per-view pass: give --only unguided or --only guided \
             (the geometry, the consensus and the evaluation are one step each per scene)"
        );
    }
    let _lock = lock_output(&cfg.out, sharded)?;
    let role = |s: Stage| Role::of(s, cfg.only);
    let m = &cfg.model;
    let kind = m.kind();
    let (steps, resolution) = m.paper_steps_and_resolution();
    let guidance = cfg.guide.config(kind, steps)?;
    let png = m.png()?;
    let images = geometry::select(list_images(&cfg.images)?, cfg.views, cfg.view_seed)?;
    let names: Vec<String> = images.iter().map(|i| i.name.clone()).collect();
    let opts = m.options(true, 1)?;
    let mut resume = Resume::open(&cfg.out)?;
    let mut outcome = RunOutcome {
        only: cfg.only,
        shard: None,
        summary: None,
    };

    let fp_images = images_fingerprint(&images)?;
    let fp_model = m.fingerprint(steps, resolution, &opts)?;

    if role(Stage::Geometry) != Role::Skip {
        let key = geometry::key(
            cfg.geometry.as_deref(),
            &cfg.vggt,
            &m.device,
            &names,
            &fp_images,
        )?;
        if role(Stage::Geometry) == Role::Need {
            resume.require(Stage::Geometry, &key, &cfg.images)?;
        } else {
            resume.run("geometry", &key, &["geometry.safetensors"], |out| {
                let g = match &cfg.geometry {
                    Some(src) => {
                        progress.start("geometry", None);
                        let g = geometry::from_file(src, &images)?;
                        progress.finish();
                        g
                    }
                    None => cfg.vggt.run(&m.device, &images, progress)?,
                };
                geometry_file::file::write(&out.join("geometry.safetensors"), &g)?;
                Ok(())
            })?;
        }
    }

    // The model is loaded once, and only when a pass has to run.
    let mut loaded: Option<Loaded> = None;
    let ensure_loaded = |loaded: &mut Option<Loaded>| -> Result<()> {
        if loaded.is_none() {
            *loaded = Some(m.load(&cfg.images)?);
        }
        Ok(())
    };

    let unguided_key = Fingerprint::new()
        .str(&fp_images.hex())
        .str(&fp_model.hex())
        .hex();
    let pass = |stage: Stage, key| Pass {
        stage,
        key,
        role: role(stage),
        subset: &cfg.subset,
        names: &names,
        images: &cfg.images,
        png,
    };
    outcome.shard = pass(Stage::Unguided, &unguided_key).run(&mut resume, |idx| {
        ensure_loaded(&mut loaded)?;
        let l = loaded.as_mut().context("the model is loaded")?;
        let chosen: Vec<InputImage> = idx.iter().map(|&i| images[i].clone()).collect();
        progress.start("unguided pass", Some(chosen.len()));
        let p = l.model.predict(&chosen, &opts, &mut l.noise, |name| {
            progress.step(&format!("unguided pass ({name})"))
        })?;
        progress.finish();
        Ok(view_maps(p))
    })?;

    let mut consensus_key = String::new();
    if role(Stage::Consensus) != Role::Skip {
        consensus_key = match consensus::key(&cfg.out, &cfg.consensus) {
            Ok(k) => k,
            // A stage that only reads the consensus needs it there, inputs and all.
            Err(e) if role(Stage::Consensus) == Role::Need => {
                return Err(anyhow::Error::from(e).context(not_done(
                    Stage::Consensus,
                    &cfg.images,
                    &cfg.out,
                )))
            }
            Err(e) => return Err(e.into()),
        };
        if role(Stage::Consensus) == Role::Need {
            resume.require(Stage::Consensus, &consensus_key, &cfg.images)?;
        } else {
            resume.run("consensus", &consensus_key, consensus::OUTPUTS, |out| {
                consensus::compute(out, &cfg.consensus, progress)
            })?;
        }
    }

    if role(Stage::Guided) != Role::Skip {
        let consensus_path = cfg.out.join("consensus.safetensors");
        let mut guided_key = Fingerprint::new();
        guided_key
            .str(&consensus_key)
            .str(&fp_images.hex())
            .str(&fp_model.hex())
            .str(&format!("{guidance:?}"));
        // Only when on, so that the runs made before the option keep their key.
        if cfg.guide.align_gain {
            guided_key.str("align-gain");
        }
        let guided_key = guided_key.hex();
        let shard = pass(Stage::Guided, &guided_key).run(&mut resume, |idx| {
            let c = consensus_file::read(&consensus_path)?;
            let mut keep = idx
                .iter()
                .map(|&i| {
                    c.views
                        .iter()
                        .position(|v| v.name == names[i])
                        .with_context(|| format!("the consensus has no view `{}`", names[i]))
                })
                .collect::<Result<Vec<_>>>()?;
            keep.sort_unstable();
            let mut c = restrict_consensus(c, &keep);
            let gains = if cfg.guide.align_gain {
                let dir = cfg.out.join("unguided");
                let unguided = read_predictions(&dir)?.matched_to(&c.views, &dir)?;
                let albedo = unguided
                    .get(Modality::Albedo)
                    .context("--align-gain needs a predictor of albedo")?;
                Some(gain::align_targets(
                    &mut c,
                    &albedo.iter().collect::<Vec<_>>(),
                ))
            } else {
                None
            };
            ensure_loaded(&mut loaded)?;
            let l = loaded.as_mut().context("the model is loaded")?;
            progress.start("guided pass", Some(keep.len()));
            let (mut p, _) = l
                .model
                .guide(&images, &c, &opts, &guidance, &mut l.noise, |v| {
                    progress.step(&format!("guided pass ({})", v.name))
                })?;
            if let Some(g) = &gains {
                gain::restore(&mut p.predictions, g);
            }
            progress.finish();
            Ok(view_maps(p))
        })?;
        outcome.shard = outcome.shard.or(shard);
    }

    if role(Stage::Evaluation) != Role::Compute {
        return Ok(outcome);
    }
    let settings = RunSettings {
        views: names,
        model: kind.name().to_string(),
        weights: m.weights().to_string(),
        steps,
        processing_resolution: resolution,
        optimizer: format!("{:?}", guidance.optimizer),
        lr: guidance.lr,
        guide_from: guidance.guide_from,
        grad_through_unet: guidance.grad_through_unet,
        align_gain: cfg.guide.align_gain,
        seed: m.seed,
    };
    outcome.summary = Some(evaluation::run(
        resume,
        &images,
        cfg.gt.as_deref(),
        settings,
    )?);
    Ok(outcome)
}
