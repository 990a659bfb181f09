//! `geoid train`: trains geoid's small pixel-space intrinsic model on the procedural renders
//! of `scripts/training/render_training.py`, writing a model folder that `--model pixel` loads,
//! with `training.json` (settings, per-step losses) and `loss.png` / `loss.svg`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use geoid_models::training::{self, dataset, TrainConfig};

use geoid_cli::commands::plot::loss_plots;
use geoid_cli::progress::bar;
use geoid_method::inputs::{check_output, read_json, write_json};

/// Options of `geoid train`.
#[derive(clap::Args)]
pub struct Args {
    /// The render folder (scene folders s00000, s00001, ... with done.json).
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// The model folder to write (model_index.json, unet/, scheduler/, training.json, loss.png).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Optimiser steps at most.
    #[arg(long, default_value_t = 4000)]
    pub steps: usize,
    /// Stop after this many minutes, whatever --steps says.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Views per step.
    #[arg(long, default_value_t = 16)]
    pub batch: i64,
    /// Side of the random square crop taken from each batch.
    #[arg(long, default_value_t = 48)]
    pub crop: i64,
    /// Peak learning rate (Adam).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Share of each batch trained at the last timestep (pure noise in, x0 out: the
    /// photo-to-materials regression of the sampler's first step) instead of a uniform one;
    /// 0 is Marigold's uniform timesteps.
    #[arg(long, default_value_t = 0.0, value_parser = share)]
    pub first_step_share: f64,
    /// Steps of linear learning-rate warm-up.
    #[arg(long, default_value_t = 100)]
    pub warmup: usize,
    /// Decay of the moving average of the weights that is written.
    #[arg(long, default_value_t = 0.995)]
    pub ema_decay: f64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: i64,
    /// Validation loss (and a checkpoint) every N steps.
    #[arg(long, default_value_t = 100)]
    pub validate_every: usize,
    /// Read at most this many scenes (for a quick run).
    #[arg(long)]
    pub max_scenes: Option<usize>,
    /// Start from the weights of this model folder instead of from scratch.
    #[arg(long, value_name = "DIR")]
    pub init: Option<PathBuf>,
    /// DDIM steps the model folder records as its default.
    #[arg(long, default_value_t = 10)]
    pub default_steps: usize,
    /// Processing resolution the model folder records as its default.
    #[arg(long, default_value_t = 96)]
    pub default_resolution: i64,
}

fn share(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("{s} is not a share between 0 and 1")),
    }
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    check_output(&a.out, &[&a.data])?;
    let pb = bar(0, "reading renders");
    let data = dataset::read_dataset(&a.data, a.max_scenes, |i, n| {
        pb.set_length(n as u64);
        pb.set_position(i as u64);
    })?;
    pb.finish_and_clear();
    tracing::info!(
        "{} scenes: {} training and {} validation views at {} px",
        data.scenes,
        data.train.len(),
        data.validation.len(),
        data.size
    );
    let cfg = TrainConfig {
        steps: a.steps,
        minutes: a.minutes,
        batch: a.batch,
        crop: a.crop,
        lr: a.lr,
        first_step_share: a.first_step_share,
        warmup: a.warmup,
        ema_decay: a.ema_decay,
        clip_norm: 1.0,
        seed: a.seed,
        validate_every: a.validate_every,
        default_steps: a.default_steps,
        default_resolution: a.default_resolution,
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let init = a
        .init
        .as_ref()
        .map(|d| d.join("unet").join("diffusion_pytorch_model.safetensors"));
    let pb = bar(a.steps as u64, "training");
    let mut smooth = None::<f64>;
    let report = training::train(&data, &cfg, &a.out, init.as_deref(), |r| {
        let s = smooth.map_or(r.loss, |s| 0.98 * s + 0.02 * r.loss);
        smooth = Some(s);
        pb.set_position(r.step as u64);
        pb.set_message(format!("loss {s:.4}"));
        if let Some(v) = r.validation {
            tracing::info!("step {}: training loss {s:.4}, validation {v:.4}", r.step);
        }
    })?;
    pb.finish_and_clear();
    let json = a.out.join("training.json");
    write_json(&json, &report)?;
    loss_plots(&json, read_json(&json)?)?;
    let last_val = report.log.iter().rev().find_map(|r| r.validation);
    println!(
        "{} steps in {:.0} s ({} parameters, {} training views); validation loss {}; model in {}",
        report.steps,
        report.seconds,
        report.parameters,
        report.train_views,
        last_val.map_or("-".into(), |v| format!("{v:.4}")),
        a.out.display()
    );
    Ok(())
}
