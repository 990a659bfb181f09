//! DDIM (Song et al. 2021) with eta = 0, as diffusers `schedulers/scheduling_ddim.py`. The
//! training schedule is computed with libtorch's own f32 kernels in the reference's order, so
//! timesteps and alphas are bit-identical to it; a step is the deterministic DDIM update.

use std::path::Path;

use serde::Deserialize;
use tch::{Device, Kind, Tensor};

use super::schedule::{BetaSchedule, PredictionType, TimestepSpacing};
use crate::config::{parse_config, read_json, unsupported};
use crate::error::{Error, Result};

/// The fields of a diffusers `scheduler_config.json` DDIM reads, defaults as in diffusers.
#[derive(Debug, Clone, Deserialize)]
#[serde(default)]
#[allow(missing_docs)]
pub struct DdimConfig {
    pub num_train_timesteps: i64,
    pub beta_start: f64,
    pub beta_end: f64,
    pub beta_schedule: BetaSchedule,
    pub trained_betas: Option<Vec<f64>>,
    pub clip_sample: bool,
    pub clip_sample_range: f64,
    pub set_alpha_to_one: bool,
    pub steps_offset: i64,
    pub prediction_type: PredictionType,
    pub thresholding: bool,
    pub timestep_spacing: TimestepSpacing,
    pub rescale_betas_zero_snr: bool,
}

impl Default for DdimConfig {
    fn default() -> Self {
        Self {
            num_train_timesteps: 1000,
            beta_start: 0.0001,
            beta_end: 0.02,
            beta_schedule: BetaSchedule::Linear,
            trained_betas: None,
            clip_sample: true,
            clip_sample_range: 1.0,
            set_alpha_to_one: true,
            steps_offset: 0,
            prediction_type: PredictionType::Epsilon,
            thresholding: false,
            timestep_spacing: TimestepSpacing::Leading,
            rescale_betas_zero_snr: false,
        }
    }
}

impl DdimConfig {
    /// Marigold IID Appearance v1.1's scheduler
    /// (`prs-eth/marigold-iid-appearance-v1-1`, `scheduler/scheduler_config.json`): v-prediction
    /// on a zero-terminal-SNR schedule with trailing spacing.
    pub fn marigold() -> Self {
        Self {
            beta_start: 0.00085,
            beta_end: 0.012,
            beta_schedule: BetaSchedule::ScaledLinear,
            clip_sample: false,
            set_alpha_to_one: false,
            steps_offset: 1,
            prediction_type: PredictionType::VPrediction,
            timestep_spacing: TimestepSpacing::Trailing,
            rescale_betas_zero_snr: true,
            ..Self::default()
        }
    }

    /// Reads `scheduler_config.json`, refusing what the port does not implement.
    pub fn from_file(path: &Path) -> Result<Self> {
        let raw: serde_json::Value = read_json(path)?;
        if let Some(class) = raw.get("_class_name").and_then(|c| c.as_str()) {
            if class != "DDIMScheduler" {
                return Err(unsupported(path, "_class_name", class));
            }
        }
        Self::from_value(path, raw)
    }

    /// A DDIM built from the config of any diffusers scheduler, as `DDIMScheduler.from_config`
    /// does: the fields DDIM knows are taken, the others ignored. RGB<->X's demo builds its
    /// sampler this way.
    pub fn from_any_scheduler_file(path: &Path) -> Result<Self> {
        Self::from_value(path, read_json(path)?)
    }

    fn from_value(path: &Path, raw: serde_json::Value) -> Result<Self> {
        let cfg: Self = parse_config(path, raw)?;
        if cfg.thresholding {
            return Err(unsupported(path, "thresholding", true));
        }
        if cfg.num_train_timesteps < 1 {
            return Err(Error::format(
                path,
                "num_train_timesteps must be at least 1",
            ));
        }
        if let Some(b) = &cfg.trained_betas {
            if b.len() as i64 != cfg.num_train_timesteps {
                return Err(Error::format(
                    path,
                    format!(
                        "{} trained_betas for {} timesteps",
                        b.len(),
                        cfg.num_train_timesteps
                    ),
                ));
            }
        }
        Ok(cfg)
    }
}

/// Rescales betas to zero terminal SNR (Lin et al. 2023, algorithm 1), in f32 as diffusers'
/// `rescale_zero_terminal_snr`.
fn rescale_zero_terminal_snr(betas: &Tensor) -> Tensor {
    let alphas_bar_sqrt = (1.0f64 - betas).cumprod(0, Kind::Float).sqrt();
    let a0 = alphas_bar_sqrt.get(0);
    let at = alphas_bar_sqrt.get(-1);
    let shifted = (&alphas_bar_sqrt - &at) * (&a0 / (&a0 - &at));
    let alphas_bar = shifted.square();
    let n = alphas_bar.size()[0];
    let ratios = alphas_bar.narrow(0, 1, n - 1) / alphas_bar.narrow(0, 0, n - 1);
    let alphas = Tensor::cat(&[alphas_bar.narrow(0, 0, 1), ratios], 0);
    1.0f64 - alphas
}

/// Glide's cosine schedule, in f64 as the reference's Python loop, then f32.
fn squaredcos_betas(n: i64) -> Vec<f64> {
    let alpha_bar = |t: f64| {
        ((t + 0.008) / 1.008 * std::f64::consts::PI / 2.0)
            .cos()
            .powi(2)
    };
    (0..n)
        .map(|i| {
            let (t1, t2) = (i as f64 / n as f64, (i + 1) as f64 / n as f64);
            (1.0 - alpha_bar(t2) / alpha_bar(t1)).min(0.999)
        })
        .collect()
}

/// A DDIM scheduler set to a number of inference steps.
#[derive(Debug, Clone)]
pub struct DdimScheduler {
    /// Its config.
    pub config: DdimConfig,
    /// alpha_bar(t) for every training timestep, f32 as the reference has them.
    pub alphas_cumprod: Vec<f32>,
    /// alpha_bar before the first training step (1, or alpha_bar(0)).
    pub final_alpha_cumprod: f32,
    /// The inference timesteps, from noisiest.
    pub timesteps: Vec<i64>,
    steps: i64,
}

impl DdimScheduler {
    /// The training schedule of `config`, not yet set to any number of steps.
    pub fn new(config: DdimConfig) -> Result<Self> {
        let n = config.num_train_timesteps;
        let cpu = (Kind::Float, Device::Cpu);
        let mut betas = match (&config.trained_betas, config.beta_schedule) {
            (Some(b), _) => Tensor::from_slice(b).to_kind(Kind::Float),
            (None, BetaSchedule::Linear) => {
                Tensor::linspace(config.beta_start, config.beta_end, n, cpu)
            }
            (None, BetaSchedule::ScaledLinear) => {
                Tensor::linspace(config.beta_start.sqrt(), config.beta_end.sqrt(), n, cpu).square()
            }
            (None, BetaSchedule::SquaredcosCapV2) => {
                Tensor::from_slice(&squaredcos_betas(n)).to_kind(Kind::Float)
            }
        };
        if config.rescale_betas_zero_snr {
            betas = rescale_zero_terminal_snr(&betas);
        }
        let alphas_cumprod = (1.0f64 - betas).cumprod(0, Kind::Float);
        let alphas_cumprod = Vec::<f32>::try_from(&alphas_cumprod)?;
        let final_alpha_cumprod = if config.set_alpha_to_one {
            1.0
        } else {
            alphas_cumprod[0]
        };
        Ok(Self {
            config,
            alphas_cumprod,
            final_alpha_cumprod,
            timesteps: Vec::new(),
            steps: 0,
        })
    }

    /// A scheduler of `config` set to `steps` inference steps.
    pub fn with_steps(config: DdimConfig, steps: usize) -> Result<Self> {
        let mut s = Self::new(config)?;
        s.set_timesteps(steps)?;
        Ok(s)
    }

    /// Sets the inference timesteps for `steps` steps (diffusers `set_timesteps`).
    pub fn set_timesteps(&mut self, steps: usize) -> Result<()> {
        let t = self.config.num_train_timesteps;
        let n = steps as i64;
        if n < 1 || n > t {
            return Err(Error::Input(format!(
                "{steps} inference steps: the scheduler takes 1 to {t} (its num_train_timesteps)"
            )));
        }
        self.timesteps = match self.config.timestep_spacing {
            TimestepSpacing::Linspace => {
                // numpy's linspace(0, T-1, N): i * step, the last value exactly T-1.
                let step = if n > 1 {
                    (t - 1) as f64 / (n - 1) as f64
                } else {
                    0.0
                };
                (0..n)
                    .rev()
                    .map(|i| {
                        let x = if n > 1 && i == n - 1 {
                            (t - 1) as f64
                        } else {
                            i as f64 * step
                        };
                        x.round_ties_even() as i64
                    })
                    .collect()
            }
            TimestepSpacing::Leading => {
                let ratio = t / n;
                (0..n)
                    .rev()
                    .map(|i| i * ratio + self.config.steps_offset)
                    .collect()
            }
            TimestepSpacing::Trailing => {
                // numpy's arange(T, 0, -T/N): ceil(T / (T/N)) values T + i * d, with d the
                // difference of the first two (numpy fills from those).
                let step = -(t as f64 / n as f64);
                let len = ((0.0 - t as f64) / step).ceil() as i64;
                let d = (t as f64 + step) - t as f64;
                (0..len)
                    .map(|i| {
                        let x = if i == 0 {
                            t as f64
                        } else {
                            t as f64 + i as f64 * d
                        };
                        x.round_ties_even() as i64 - 1
                    })
                    .collect()
            }
        };
        self.steps = n;
        Ok(())
    }

    /// alpha_bar at training timestep `t`; below 0, the value before the first step.
    fn alpha_bar(&self, t: i64) -> f32 {
        if t < 0 {
            self.final_alpha_cumprod
        } else {
            self.alphas_cumprod[t as usize]
        }
    }

    /// The model's estimate of the clean sample x0 and of the noise at `timestep`, from its
    /// output: Tweedie's formula for epsilon and v-prediction. The guided sampler needs x0
    /// alone; [`step`](Self::step) needs both.
    pub fn predict_x0_and_noise(
        &self,
        model_output: &Tensor,
        timestep: i64,
        sample: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let t = self.check_timestep(timestep)?;
        let a = self.alpha_bar(t);
        let b = 1.0 - a;
        let (sa, sb) = (f64::from(a.sqrt()), f64::from(b.sqrt()));
        let (x0, eps) = match self.config.prediction_type {
            PredictionType::Epsilon => (
                (sample - model_output * sb) / sa,
                model_output.shallow_clone(),
            ),
            PredictionType::Sample => (
                model_output.shallow_clone(),
                (sample - model_output * sa) / sb,
            ),
            PredictionType::VPrediction => (
                sample * sa - model_output * sb,
                model_output * sa + sample * sb,
            ),
        };
        let x0 = if self.config.clip_sample {
            let r = self.config.clip_sample_range;
            x0.clamp(-r, r)
        } else {
            x0
        };
        Ok((x0, eps))
    }

    /// One deterministic DDIM step (eta = 0) from `sample` at `timestep` to the previous
    /// timestep, given the model output there.
    pub fn step(&self, model_output: &Tensor, timestep: i64, sample: &Tensor) -> Result<Tensor> {
        let (x0, eps) = self.predict_x0_and_noise(model_output, timestep, sample)?;
        let prev = timestep - self.config.num_train_timesteps / self.steps;
        let a_prev = self.alpha_bar(prev);
        let direction = f64::from((1.0 - a_prev).sqrt());
        Ok(x0 * f64::from(a_prev.sqrt()) + eps * direction)
    }

    fn check_timestep(&self, t: i64) -> Result<i64> {
        if self.steps == 0 {
            return Err(Error::Input(
                "set_timesteps must be called before stepping".into(),
            ));
        }
        if t < 0 || t >= self.config.num_train_timesteps {
            return Err(Error::Input(format!(
                "timestep {t} outside the training schedule 0..{}",
                self.config.num_train_timesteps
            )));
        }
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scheduler(cfg: DdimConfig, steps: usize) -> DdimScheduler {
        let mut s = DdimScheduler::new(cfg).unwrap();
        s.set_timesteps(steps).unwrap();
        s
    }

    #[test]
    fn trailing_spacing_starts_at_the_last_training_step() {
        // t = round(arange(1000, 0, -1000/N)) - 1 (models.md).
        assert_eq!(
            scheduler(DdimConfig::marigold(), 4).timesteps,
            [999, 749, 499, 249]
        );
        assert_eq!(
            scheduler(DdimConfig::marigold(), 3).timesteps,
            [999, 666, 332]
        );
        assert_eq!(scheduler(DdimConfig::marigold(), 1).timesteps, [999]);
    }

    #[test]
    fn leading_and_linspace_spacing() {
        let leading = DdimConfig {
            steps_offset: 1,
            ..DdimConfig::default()
        };
        assert_eq!(scheduler(leading, 5).timesteps, [801, 601, 401, 201, 1]);
        let linspace = DdimConfig {
            timestep_spacing: TimestepSpacing::Linspace,
            ..DdimConfig::default()
        };
        // linspace(0, 999, 7) = 0, 166.5, 333, 499.5, 666, 832.5, 999, rounded half to even.
        assert_eq!(
            scheduler(linspace, 7).timesteps,
            [999, 832, 666, 500, 333, 166, 0]
        );
    }

    #[test]
    fn zero_terminal_snr_ends_at_alpha_bar_zero() {
        let s = DdimScheduler::new(DdimConfig::marigold()).unwrap();
        assert_eq!(s.alphas_cumprod[999], 0.0);
        // alpha_bar(0) = 1 - beta_0 = 1 - 0.00085 before rescaling, and rescaling keeps it.
        assert!((s.alphas_cumprod[0] - (1.0 - 0.00085)).abs() < 1e-6);
        assert_eq!(s.final_alpha_cumprod, s.alphas_cumprod[0]);
        let plain = DdimScheduler::new(DdimConfig::default()).unwrap();
        assert_eq!(plain.final_alpha_cumprod, 1.0);
    }

    #[test]
    fn v_prediction_at_zero_snr_reads_x0_as_minus_v() {
        // At t = 999 alpha_bar = 0: x0 = sqrt(0) x - sqrt(1) v = -v, eps = x.
        let s = scheduler(DdimConfig::marigold(), 4);
        let x = Tensor::from_slice(&[0.3f32, -1.2]);
        let v = Tensor::from_slice(&[0.5f32, 2.0]);
        let (x0, eps) = s.predict_x0_and_noise(&v, 999, &x).unwrap();
        assert_eq!(Vec::<f32>::try_from(&x0).unwrap(), [-0.5, -2.0]);
        assert_eq!(Vec::<f32>::try_from(&eps).unwrap(), [0.3, -1.2]);
    }

    #[test]
    fn epsilon_step_by_hand() {
        // Linear betas 0.0001..0.02 over 1000 steps, 10 leading steps: from t = 900 to 800.
        let cfg = DdimConfig {
            clip_sample: false,
            ..DdimConfig::default()
        };
        let s = scheduler(cfg, 10);
        let (a, a_prev) = (s.alphas_cumprod[900] as f64, s.alphas_cumprod[800] as f64);
        let (x, e) = (0.7f64, -0.4f64);
        let x0 = (x - (1.0 - a).sqrt() * e) / a.sqrt();
        let want = a_prev.sqrt() * x0 + (1.0 - a_prev).sqrt() * e;
        let got = s
            .step(
                &Tensor::from_slice(&[e as f32]),
                900,
                &Tensor::from_slice(&[x as f32]),
            )
            .unwrap();
        let got = f64::try_from(got.get(0)).unwrap();
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        // The last step goes to alpha_bar = 1 (set_alpha_to_one): the result is x0 itself.
        let last = s
            .step(
                &Tensor::from_slice(&[e as f32]),
                0,
                &Tensor::from_slice(&[x as f32]),
            )
            .unwrap();
        let a0 = s.alphas_cumprod[0] as f64;
        let x0 = (x - (1.0 - a0).sqrt() * e) / a0.sqrt();
        assert!((f64::try_from(last.get(0)).unwrap() - x0).abs() < 1e-5);
        // clip_sample (the default) bounds x0 to [-1, 1]: the same step from x = 3 with no
        // noise estimate gives sqrt(alpha_bar_prev) * 1 instead of x / sqrt(alpha_bar).
        let clipped = scheduler(DdimConfig::default(), 10)
            .step(
                &Tensor::from_slice(&[0f32]),
                900,
                &Tensor::from_slice(&[3f32]),
            )
            .unwrap();
        assert!((f64::try_from(clipped.get(0)).unwrap() - a_prev.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn bad_step_counts_and_unset_schedules_are_errors() {
        let mut s = DdimScheduler::new(DdimConfig::marigold()).unwrap();
        let x = Tensor::from_slice(&[0.0f32]);
        assert!(s.step(&x, 999, &x).is_err());
        assert!(s.set_timesteps(0).is_err());
        assert!(s.set_timesteps(1001).is_err());
        s.set_timesteps(4).unwrap();
        assert!(s.step(&x, 1000, &x).is_err());
    }
}
