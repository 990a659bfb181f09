//! The guided sampling loop, written once for any latent-diffusion predictor: the predictor
//! supplies its model output and its decoded, linear maps; the loop does Tweedie, the loss,
//! the latent update and the scheduler step.

use tch::Tensor;

use super::loss::{consensus_loss, ViewTargets};
use super::optimizer::{LatentOptimizer, OptimizerKind};
use crate::error::{Error, Result};
use crate::schedulers::DdimScheduler;

pub use geoid_core::guidance::GUIDE_FROM;

/// What a predictor must provide to be guided.
pub trait GuidedModel {
    /// The model output (noise, v or x0, as the scheduler's prediction type says) for the
    /// prediction latent `x` [B, C, h, w] at timestep `t`. Differentiable in `x` when the
    /// caller records gradients.
    fn output(&self, x: &Tensor, t: i64) -> Tensor;
    /// The linear maps of the clean latent `x0` [B, C, h, w], one [B, c_m, H, W] tensor per
    /// target set (in the order the targets are given), on the grid the target pixels refer to.
    /// Differentiable in `x0`.
    fn maps(&self, x0: &Tensor) -> Vec<Tensor>;
}

/// Settings of the guided pass.
#[derive(Debug, Clone, Copy)]
pub struct GuidanceConfig {
    /// Adam (paper) or SGD.
    pub optimizer: OptimizerKind,
    /// Learning rate eta (paper: 50 for Marigold at 10 steps, 10 for RGB<->X at 50).
    pub lr: f64,
    /// Steps with index < guide_from x N run unguided.
    pub guide_from: f64,
    /// Backpropagate through the UNet (true) or treat its output as a constant.
    pub grad_through_unet: bool,
}

impl GuidanceConfig {
    /// The paper's settings with learning rate `lr`.
    pub fn paper(lr: f64) -> Self {
        Self {
            optimizer: OptimizerKind::Adam,
            lr,
            guide_from: GUIDE_FROM,
            grad_through_unet: true,
        }
    }

    /// Whether step `k` of `n` is guided.
    pub fn guided(&self, k: usize, n: usize) -> bool {
        k as f64 >= self.guide_from * n as f64
    }
}

/// One step of the pass, for logs and reports.
#[derive(Debug, Clone, Copy)]
pub struct StepLog {
    /// Training timestep.
    pub timestep: i64,
    /// Whether it was guided.
    pub guided: bool,
    /// Consensus loss before the update (guided steps), summed over the batch.
    pub loss: Option<f64>,
}

/// The consensus loss (eq. 3) of the latent `x_t` at timestep `t`, summed over the batch
/// (`targets[b][m]`: element b, target set m), with its gradient with respect to `x_t`, and
/// the model output there (detached), which the scheduler step then uses.
pub fn loss_and_grad(
    model: &dyn GuidedModel,
    scheduler: &DdimScheduler,
    x_t: &Tensor,
    t: i64,
    targets: &[Vec<ViewTargets>],
    grad_through_unet: bool,
) -> Result<(f64, Tensor, Tensor)> {
    let x = x_t.detach().set_requires_grad(true);
    let out = if grad_through_unet {
        model.output(&x, t)
    } else {
        tch::no_grad(|| model.output(&x, t))
    };
    let (x0, _) = scheduler.predict_x0_and_noise(&out, t, &x)?;
    let loss = total_loss(model, &x0, targets)?;
    let grad = Tensor::f_run_backward(&[&loss], &[&x], false, false)?
        .pop()
        .ok_or_else(|| Error::Input("no gradient".into()))?;
    let value = f64::try_from(&loss)?;
    let grad_finite = bool::try_from(grad.isfinite().all())?;
    if !value.is_finite() || !grad_finite {
        return Err(Error::Input(format!(
            "the consensus loss at timestep {t} is {value} and its gradient {}finite: the guided step would write NaN into the latent; in f16 use bf16 or f32, or lower --lr",
            if grad_finite { "" } else { "not " }
        )));
    }
    Ok((value, grad, out.detach()))
}

/// The loss alone (no gradient), e.g. to check that a step went down.
pub fn loss_at(
    model: &dyn GuidedModel,
    scheduler: &DdimScheduler,
    x_t: &Tensor,
    t: i64,
    targets: &[Vec<ViewTargets>],
) -> Result<f64> {
    tch::no_grad(|| {
        let out = model.output(x_t, t);
        let (x0, _) = scheduler.predict_x0_and_noise(&out, t, x_t)?;
        Ok(f64::try_from(&total_loss(model, &x0, targets)?)?)
    })
}

fn total_loss(
    model: &dyn GuidedModel,
    x0: &Tensor,
    targets: &[Vec<ViewTargets>],
) -> Result<Tensor> {
    let maps = model.maps(x0);
    let b = x0.size()[0] as usize;
    if targets.len() != b {
        return Err(Error::Input(format!(
            "{} target lists for a batch of {b}",
            targets.len()
        )));
    }
    let mut loss: Option<Tensor> = None;
    for (i, per_view) in targets.iter().enumerate() {
        if per_view.len() != maps.len() {
            return Err(Error::Input(format!(
                "{} target sets for a model with {} outputs",
                per_view.len(),
                maps.len()
            )));
        }
        for (map, tg) in maps.iter().zip(per_view) {
            let l = consensus_loss(&map.narrow(0, i as i64, 1), tg);
            loss = Some(match loss {
                Some(acc) => acc + l,
                None => l,
            });
        }
    }
    loss.ok_or_else(|| Error::Input("no targets".into()))
}

/// The guided pass from `noise` [B, C, h, w]: at every step the model output; at guided steps
/// first one optimiser step of the latent down the consensus loss; then the scheduler step
/// (with the model output computed before the update). Returns the final latent and a log
/// per step. Views are independent: a batch is the same as its views one by one.
pub fn guided_sample(
    model: &dyn GuidedModel,
    scheduler: &DdimScheduler,
    noise: &Tensor,
    targets: &[Vec<ViewTargets>],
    cfg: &GuidanceConfig,
) -> Result<(Tensor, Vec<StepLog>)> {
    let n = scheduler.timesteps.len();
    let any_target = targets.iter().flatten().any(|t| !t.is_empty());
    let mut opt = LatentOptimizer::new(cfg.optimizer, cfg.lr);
    let mut x = noise.shallow_clone();
    let mut log = Vec::with_capacity(n);
    for (k, &t) in scheduler.timesteps.iter().enumerate() {
        let guided = any_target && cfg.guided(k, n);
        let (out, loss) = if guided {
            let (loss, grad, out) =
                loss_and_grad(model, scheduler, &x, t, targets, cfg.grad_through_unet)?;
            x = tch::no_grad(|| opt.step(&x, &grad));
            (out, Some(loss))
        } else {
            (tch::no_grad(|| model.output(&x, t)), None)
        };
        x = tch::no_grad(|| scheduler.step(&out, t, &x))?;
        log.push(StepLog {
            timestep: t,
            guided,
            loss,
        });
    }
    Ok((x, log))
}
