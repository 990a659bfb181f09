//! The latent update of eq. 4. Adam is torch.optim.Adam's update (betas 0.9, 0.999, eps 1e-8,
//! bias-corrected) written out, its moments kept for the whole trajectory of a view; SGD is
//! eq. 4 literally, x <- x - lr * grad.

use tch::Tensor;

/// Which update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OptimizerKind {
    /// Adam (the paper's).
    Adam,
    /// Plain gradient descent.
    Sgd,
}

/// Adam's defaults, as torch.optim.Adam's.
const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

/// An optimiser over one latent.
#[derive(Debug)]
pub struct LatentOptimizer {
    kind: OptimizerKind,
    lr: f64,
    step: i32,
    m: Option<Tensor>,
    v: Option<Tensor>,
}

impl LatentOptimizer {
    /// A fresh optimiser with learning rate `lr`.
    pub fn new(kind: OptimizerKind, lr: f64) -> Self {
        Self {
            kind,
            lr,
            step: 0,
            m: None,
            v: None,
        }
    }

    /// The latent after one step along `grad`.
    pub fn step(&mut self, x: &Tensor, grad: &Tensor) -> Tensor {
        match self.kind {
            OptimizerKind::Sgd => x - grad * self.lr,
            OptimizerKind::Adam => {
                self.step += 1;
                let m = match &self.m {
                    Some(m) => m * BETA1 + grad * (1.0 - BETA1),
                    None => grad * (1.0 - BETA1),
                };
                let v = match &self.v {
                    Some(v) => v * BETA2 + grad.square() * (1.0 - BETA2),
                    None => grad.square() * (1.0 - BETA2),
                };
                let bc1 = 1.0 - BETA1.powi(self.step);
                let bc2 = 1.0 - BETA2.powi(self.step);
                let denom = v.sqrt() / bc2.sqrt() + EPS;
                let out = x - (&m / denom) * (self.lr / bc1);
                self.m = Some(m);
                self.v = Some(v);
                out
            }
        }
    }
}
