//! The settings of phase 2, their defaults (the paper's, section 3.5) and their checks.

use serde::{Deserialize, Serialize};

use super::confidence::{ConfMode, TAU_C};
use super::targets::{TargetForm, OUTLIER_K, SIGMA_FLOOR};
use super::visibility::EPS_VISIBILITY;
use super::voxels::{HOLDOUT, N_MIN};
use crate::error::{Error, Result};

/// Default voxel multiple alpha: delta = alpha * median NN distance (section 3.3).
pub const ALPHA: f64 = 2.5;
/// Default number of query points for the median NN estimate.
pub const NN_SAMPLES: usize = 50_000;

/// Settings of phase 2; the defaults are the paper's (section 3.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConsensusConfig {
    /// How `tau_c` applies to the confidences.
    pub conf_mode: ConfMode,
    /// Confidence threshold tau_c.
    pub tau_c: f64,
    /// Voxel multiple alpha.
    pub alpha: f64,
    /// Fixed voxel side, overriding alpha.
    pub voxel_size: Option<f64>,
    /// Minimum distinct views per voxel.
    pub n_min: usize,
    /// Share of voxels held out for evaluation.
    pub holdout: f64,
    /// Seed of the held-out split and of the NN query sample.
    pub seed: u64,
    /// Relative depth tolerance of eq. 2.
    pub eps: f64,
    /// Outlier multiple k.
    pub outlier_k: f64,
    /// Floor on sigma.
    pub sigma_floor: f64,
    /// Query points for the median NN distance.
    pub nn_samples: usize,
    /// Target representation.
    pub targets: TargetForm,
    /// Estimator of a voxel's consensus and spread.
    pub estimator: Estimator,
}

/// How a voxel's observations become its consensus value and spread.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    /// Eq. 1: weighted median and 1.4826 x MAD (the paper's).
    #[default]
    Median,
    /// Weighted mean and weighted standard deviation (the paper's table 3 ablation).
    Mean,
}

impl std::str::FromStr for Estimator {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "median" => Ok(Estimator::Median),
            "mean" => Ok(Estimator::Mean),
            _ => Err(format!("unknown estimator `{s}` (median, mean)")),
        }
    }
}

impl Default for ConsensusConfig {
    fn default() -> Self {
        ConsensusConfig {
            conf_mode: ConfMode::Quantile,
            tau_c: TAU_C,
            alpha: ALPHA,
            voxel_size: None,
            n_min: N_MIN,
            holdout: HOLDOUT,
            seed: 0,
            eps: EPS_VISIBILITY,
            outlier_k: OUTLIER_K,
            sigma_floor: SIGMA_FLOOR,
            nn_samples: NN_SAMPLES,
            targets: TargetForm::Pixel,
            estimator: Estimator::Median,
        }
    }
}

/// Checks every setting, for a run and for a consensus file read back.
pub fn check_config(c: &ConsensusConfig) -> Result<()> {
    let bad = |what: &str| Err(Error::input(what.to_string()));
    if !c.tau_c.is_finite() {
        return bad("--tau-c must be a finite number");
    }
    if !(c.alpha.is_finite() && c.alpha > 0.0) {
        return bad("--alpha must be a positive number");
    }
    if let Some(s) = c.voxel_size {
        if !(s.is_finite() && s > 0.0) {
            return bad("--voxel-size must be a positive number");
        }
    }
    if !(0.0..1.0).contains(&c.holdout) {
        return bad("--holdout must lie in [0, 1)");
    }
    if !(c.eps.is_finite() && c.eps > 0.0) {
        return bad("--eps must be a positive number");
    }
    // Infinity is allowed: no outlier rejection (the paper's ablation).
    if c.outlier_k.is_nan() || c.outlier_k <= 0.0 {
        return bad("--outlier-k must be a positive number (inf: no outlier rejection)");
    }
    if !(c.sigma_floor.is_finite() && c.sigma_floor > 0.0) {
        return bad("--sigma-floor must be a positive number");
    }
    if c.n_min < 1 || c.nn_samples < 1 {
        return bad("--n-min and the NN sample size must be at least 1");
    }
    Ok(())
}
