//! Training geoid's small pixel-space intrinsic model ([`crate::pipelines::pixel`]) on the
//! procedural renders: Marigold's objective in pixel space. A view's target x0 (albedo sRGB,
//! roughness, metallicity in [-1, 1]) is noised to x_t = sqrt(a_t) x0 + sqrt(1 - a_t) eps at a
//! uniform timestep of the zero-terminal-SNR schedule, and the UNet, given the photo beside
//! x_t, regresses v = sqrt(a_t) eps - sqrt(1 - a_t) x0 (mean squared error over the pixels that
//! see a surface). Adam with a linear warm-up and gradient clipping; the weights written are an
//! exponential moving average of the trained ones, which is what samples well after a short run.

pub mod dataset;

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use serde::Serialize;
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

use crate::error::{Error, Result};
use crate::models::unet::{UNet2DConditionModel, UNetConfig};
use crate::pipelines::pixel::{self, PixelIndex, PIXEL_CLASS};
use crate::schedulers::{DdimConfig, DdimScheduler};
use dataset::{Dataset, Split};

/// Settings of a training run.
#[derive(Debug, Clone, Serialize)]
pub struct TrainConfig {
    /// Optimiser steps at most.
    pub steps: usize,
    /// Stop after this many minutes (checked after each step).
    pub minutes: Option<f64>,
    /// Views per step.
    pub batch: i64,
    /// Side of the random square crop of each batch (the renders are larger).
    pub crop: i64,
    /// Peak learning rate.
    pub lr: f64,
    /// Share of each batch trained at the schedule's last timestep (999, where x_t is pure
    /// noise and v = -x0): the photo-to-materials regression that the sampler's first step
    /// makes and every later step refines. The rest of the batch draws uniform timesteps.
    pub first_step_share: f64,
    /// Steps of linear warm-up.
    pub warmup: usize,
    /// Decay of the weights' moving average.
    pub ema_decay: f64,
    /// Gradient norm clip.
    pub clip_norm: f64,
    /// Seed of batches, crops, timesteps and noise.
    pub seed: i64,
    /// Validation loss every this many steps.
    pub validate_every: usize,
    /// DDIM steps written as the model's default.
    pub default_steps: usize,
    /// Processing resolution written as the model's default.
    pub default_resolution: i64,
}

/// One logged step.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StepRecord {
    /// Step (1-based).
    pub step: usize,
    /// Training loss of the batch.
    pub loss: f64,
    /// Validation loss of the moving-average weights, when measured at this step.
    pub validation: Option<f64>,
    /// Seconds since the start.
    pub seconds: f64,
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    /// Settings.
    pub config: TrainConfig,
    /// Trainable parameters.
    pub parameters: i64,
    /// Training and validation views.
    pub train_views: i64,
    /// Validation views.
    pub validation_views: i64,
    /// Steps taken.
    pub steps: usize,
    /// Wall-clock seconds of the optimisation.
    pub seconds: f64,
    /// Per step.
    pub log: Vec<StepRecord>,
}

/// The schedule's cumulative alphas (zero terminal SNR) as a tensor [1000].
fn alphas(device: Device) -> Result<Tensor> {
    let s = DdimScheduler::new(DdimConfig::marigold())?;
    Ok(Tensor::from_slice(&s.alphas_cumprod).to_device(device))
}

/// The noised input and the v target of `x0` at timesteps `t` [B].
fn noised(x0: &Tensor, t: &Tensor, alphas: &Tensor, noise: &Tensor) -> (Tensor, Tensor) {
    let a = alphas.index_select(0, t).view([-1, 1, 1, 1]);
    let sa = a.sqrt();
    let sb = (a.ones_like() - &a).sqrt();
    let x_t = &sa * x0 + &sb * noise;
    let v = &sa * noise - &sb * x0;
    (x_t, v)
}

/// Masked mean squared error over the 5 channels.
fn masked_mse(out: &Tensor, v: &Tensor, mask: &Tensor) -> Tensor {
    let se = (out - v).square() * mask;
    se.sum(Kind::Float) / (mask.sum(Kind::Float) * out.size()[1] as f64).clamp_min(1.0)
}

fn forward(unet: &UNet2DConditionModel, image: &Tensor, x_t: &Tensor, t: &Tensor) -> Tensor {
    let ctx = pixel::zero_context(pixel::CONTEXT_DIM, image.device(), Kind::Float);
    unet.forward_concat(&[image, x_t], t, &ctx)
}

/// The validation loss of `unet` on up to 32 views at 8 timesteps spread over the schedule,
/// with noise fixed by the seed, so values are comparable between steps.
fn validation_loss(unet: &UNet2DConditionModel, split: &Split, alphas: &Tensor) -> Option<f64> {
    if split.is_empty() {
        return None;
    }
    let n = split.len().min(32);
    tch::no_grad(|| {
        let mut total = 0.0;
        for (j, t) in [31i64, 156, 281, 406, 531, 656, 781, 906]
            .iter()
            .enumerate()
        {
            tch::manual_seed(1000 + j as i64);
            let x0 = split.targets.narrow(0, 0, n);
            let noise = x0.randn_like();
            let t = Tensor::full([n], *t, (Kind::Int64, x0.device()));
            let (x_t, v) = noised(&x0, &t, alphas, &noise);
            let out = forward(unet, &split.images.narrow(0, 0, n), &x_t, &t);
            total += f64::try_from(masked_mse(&out, &v, &split.mask.narrow(0, 0, n))).ok()?;
        }
        Some(total / 8.0)
    })
}

/// The batch's timesteps: the first `share` of it (rounded) at the last timestep, the others
/// uniform over the schedule.
fn timesteps(b: i64, share: f64, device: Device) -> Tensor {
    let t = Tensor::randint(1000, [b], (Kind::Int64, device));
    let last = ((share.clamp(0.0, 1.0) * b as f64).round() as i64).min(b);
    if last > 0 {
        let _ = t.narrow(0, 0, last).fill_(999);
    }
    t
}

/// A batch: random views, one random crop for the batch, a random horizontal flip.
fn batch(split: &Split, b: i64, crop: i64) -> (Tensor, Tensor, Tensor) {
    let s = split.images.size()[2];
    let idx = Tensor::randint(split.len(), [b], (Kind::Int64, Device::Cpu));
    let crop = crop.min(s);
    let pick = |x: &Tensor| x.index_select(0, &idx);
    let (oy, ox) = (
        i64::try_from(Tensor::randint(
            s - crop + 1,
            [1],
            (Kind::Int64, Device::Cpu),
        ))
        .unwrap_or(0),
        i64::try_from(Tensor::randint(
            s - crop + 1,
            [1],
            (Kind::Int64, Device::Cpu),
        ))
        .unwrap_or(0),
    );
    let flip = f64::try_from(Tensor::rand([1], (Kind::Float, Device::Cpu))).unwrap_or(0.0) < 0.5;
    let cut = |x: Tensor| {
        let x = x.narrow(2, oy, crop).narrow(3, ox, crop);
        if flip {
            x.flip([3])
        } else {
            x
        }
    };
    (
        cut(pick(&split.images)),
        cut(pick(&split.targets)),
        cut(pick(&split.mask)),
    )
}

fn copy_into(dst: &HashMap<String, Tensor>, src: &HashMap<String, Tensor>) -> Result<()> {
    tch::no_grad(|| {
        for (name, d) in dst {
            let s = src
                .get(name)
                .ok_or_else(|| Error::Input(format!("parameter {name} missing")))?;
            d.shallow_clone().f_copy_(s)?;
        }
        Ok(())
    })
}

/// Writes the model folder `out` (model index, UNet config and moving-average weights,
/// scheduler config), each file atomically.
pub fn write_model(out: &Path, ema: &nn::VarStore, cfg: &TrainConfig) -> Result<()> {
    let write = |path: &Path, text: String| -> Result<()> {
        Ok(geoid_core::io::atomic::write_bytes_atomic(
            path,
            text.as_bytes(),
        )?)
    };
    for d in ["unet", "scheduler"] {
        std::fs::create_dir_all(out.join(d)).map_err(|e| Error::io(&out.join(d), e))?;
    }
    let index = PixelIndex {
        class_name: PIXEL_CLASS.into(),
        default_denoising_steps: cfg.default_steps,
        default_processing_resolution: cfg.default_resolution,
        // A freshly trained model samples as trained until its scale is tuned.
        default_noise_scale: 1.0,
        output_filter: None,
    };
    write(&out.join("model_index.json"), json(&index)?)?;
    write(
        &out.join("unet").join("config.json"),
        json(&unet_config_json(&pixel::unet_config()))?,
    )?;
    write(
        &out.join("scheduler").join("scheduler_config.json"),
        json(&serde_json::json!({
            "_class_name": "DDIMScheduler",
            "num_train_timesteps": 1000,
            "beta_start": 0.00085,
            "beta_end": 0.012,
            "beta_schedule": "scaled_linear",
            "clip_sample": false,
            "set_alpha_to_one": false,
            "steps_offset": 1,
            "prediction_type": "v_prediction",
            "timestep_spacing": "trailing",
            "rescale_betas_zero_snr": true
        }))?,
    )?;
    let weights = out.join("unet").join("diffusion_pytorch_model.safetensors");
    let tmp = weights.with_extension("safetensors.tmp");
    let mut named: Vec<(String, Tensor)> = ema.variables().into_iter().collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    Tensor::write_safetensors(&named, &tmp).map_err(|e| Error::format(&tmp, e.to_string()))?;
    std::fs::rename(&tmp, &weights).map_err(|e| Error::io(&weights, e))?;
    Ok(())
}

fn json<T: Serialize>(v: &T) -> Result<String> {
    serde_json::to_string_pretty(v).map_err(|e| Error::Input(e.to_string()))
}

/// The diffusers `config.json` of the architecture (the fields this port reads).
fn unet_config_json(c: &UNetConfig) -> serde_json::Value {
    serde_json::json!({
        "_class_name": "UNet2DConditionModel",
        "in_channels": c.in_channels,
        "out_channels": c.out_channels,
        "down_block_types": c.down_block_types,
        "mid_block_type": c.mid_block_type,
        "up_block_types": c.up_block_types,
        "block_out_channels": c.block_out_channels,
        "layers_per_block": 1,
        "norm_num_groups": c.norm_num_groups,
        "cross_attention_dim": pixel::CONTEXT_DIM,
        "attention_head_dim": 4,
        "use_linear_projection": c.use_linear_projection,
        "flip_sin_to_cos": c.flip_sin_to_cos,
        "freq_shift": c.freq_shift,
    })
}

/// Trains from scratch (or from the weights in `init`), writing the model to `out` every
/// `validate_every` steps and at the end; `progress` sees each step's record.
pub fn train(
    data: &Dataset,
    cfg: &TrainConfig,
    out: &Path,
    init: Option<&Path>,
    mut progress: impl FnMut(&StepRecord),
) -> Result<TrainReport> {
    tch::manual_seed(cfg.seed);
    let device = Device::Cpu;
    let arch = pixel::unet_config();
    let vs = nn::VarStore::new(device);
    let unet = UNet2DConditionModel::new(vs.root(), &arch)?;
    let mut ema_vs = nn::VarStore::new(device);
    let ema_unet = UNet2DConditionModel::new(ema_vs.root(), &arch)?;
    if let Some(file) = init {
        crate::weights::load(&vs, file, &[])?;
    }
    copy_into(&ema_vs.variables(), &vs.variables())?;
    ema_vs.freeze();
    let params = vs.variables();
    let ema_params = ema_vs.variables();
    let parameters = vs
        .trainable_variables()
        .iter()
        .map(|t| t.numel() as i64)
        .sum();
    let alphas = alphas(device)?;
    let mut opt = nn::Adam::default().build(&vs, cfg.lr)?;
    let start = Instant::now();
    let mut log = Vec::new();
    let mut steps = 0;
    for step in 1..=cfg.steps {
        let lr = cfg.lr * (step as f64 / cfg.warmup.max(1) as f64).min(1.0);
        opt.set_lr(lr);
        let (image, x0, mask) = batch(&data.train, cfg.batch, cfg.crop);
        let t = timesteps(cfg.batch, cfg.first_step_share, device);
        let noise = x0.randn_like();
        let (x_t, v) = noised(&x0, &t, &alphas, &noise);
        let pred = forward(&unet, &image, &x_t, &t);
        let loss = masked_mse(&pred, &v, &mask);
        opt.backward_step_clip_norm(&loss, cfg.clip_norm);
        let decay = cfg
            .ema_decay
            .min((1.0 + step as f64) / (10.0 + step as f64));
        tch::no_grad(|| -> Result<()> {
            for (name, e) in &ema_params {
                if let Some(p) = params.get(name) {
                    let mut e = e.shallow_clone();
                    let _ = e.f_mul_scalar_(decay)?;
                    let _ = e.f_add_(&(p * (1.0 - decay)))?;
                }
            }
            Ok(())
        })?;
        steps = step;
        let last = step == cfg.steps
            || cfg
                .minutes
                .is_some_and(|m| start.elapsed().as_secs_f64() >= m * 60.0);
        let validate = step % cfg.validate_every.max(1) == 0 || last;
        let record = StepRecord {
            step,
            loss: f64::try_from(&loss)?,
            validation: if validate {
                validation_loss(&ema_unet, &data.validation, &alphas)
            } else {
                None
            },
            seconds: start.elapsed().as_secs_f64(),
        };
        if !record.loss.is_finite() {
            return Err(Error::Input(format!(
                "the training loss is {} at step {step}; lower --lr",
                record.loss
            )));
        }
        progress(&record);
        log.push(record);
        if validate {
            write_model(out, &ema_vs, cfg)?;
        }
        if last {
            break;
        }
    }
    Ok(TrainReport {
        config: cfg.clone(),
        parameters,
        train_views: data.train.len(),
        validation_views: data.validation.len(),
        steps,
        seconds: start.elapsed().as_secs_f64(),
        log,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_step_share_puts_that_part_of_the_batch_at_the_last_timestep() {
        tch::manual_seed(7);
        let t = Vec::<i64>::try_from(timesteps(12, 0.25, Device::Cpu)).unwrap();
        assert_eq!(&t[..3], &[999, 999, 999]);
        assert!(t[3..].iter().all(|&x| (0..1000).contains(&x)));
        assert!(t[3..].iter().any(|&x| x != 999));
        // 0.3 of 5 rounds to 2; shares outside [0, 1] are clamped.
        let t = Vec::<i64>::try_from(timesteps(5, 0.3, Device::Cpu)).unwrap();
        assert_eq!(t.iter().take_while(|&&x| x == 999).count(), 2);
        let t = Vec::<i64>::try_from(timesteps(4, 1.5, Device::Cpu)).unwrap();
        assert_eq!(t, vec![999; 4]);
        let u = Vec::<i64>::try_from(timesteps(64, 0.0, Device::Cpu)).unwrap();
        assert!(u.iter().filter(|&&x| x == 999).count() < 4);
    }
}
