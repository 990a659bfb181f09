//! The confidence filter of section 3.2 (tau_c = 0.35).
//!
//! Raw VGGT confidences are `1 + exp(x) >= 1`, so the literal `c >= 0.35` keeps every point. The
//! default reading is therefore a quantile, as VGGT's own demos apply their threshold: drop the
//! `tau_c` least confident share of the pooled points. `absolute` is the literal reading and
//! `normalized` maps `c` back to a sigmoid, `1 - 1/c`, before comparing.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::stats::quantile;

/// Default tau_c (section 3.2).
pub const TAU_C: f64 = 0.35;

/// How tau_c is applied to the confidences.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConfMode {
    /// Keep `c >= quantile(c, tau_c)` over all views pooled.
    Quantile,
    /// Keep `c >= tau_c`.
    Absolute,
    /// Keep `1 - 1/c >= tau_c`.
    Normalized,
}

impl std::str::FromStr for ConfMode {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "quantile" => Ok(ConfMode::Quantile),
            "absolute" => Ok(ConfMode::Absolute),
            "normalized" => Ok(ConfMode::Normalized),
            _ => Err(format!(
                "unknown confidence mode `{s}` (quantile, absolute, normalized)"
            )),
        }
    }
}

/// The raw-confidence threshold that implements `mode` on these confidences: a point is kept
/// when `c >= threshold`. `parts` hold the finite confidences of the candidate points (one slice
/// per view: they are pooled).
pub fn threshold(mode: ConfMode, tau: f64, parts: &[&[f32]]) -> Result<f32> {
    match mode {
        ConfMode::Quantile => {
            if !(0.0..=1.0).contains(&tau) {
                return Err(Error::input(format!(
                    "--tau-c {tau}: a quantile must lie in [0, 1]"
                )));
            }
            Ok(quantile(parts, tau))
        }
        ConfMode::Absolute => Ok(tau as f32),
        ConfMode::Normalized => {
            if !(0.0..1.0).contains(&tau) {
                return Err(Error::input(format!(
                    "--tau-c {tau}: a normalised threshold must lie in [0, 1)"
                )));
            }
            // 1 - 1/c >= tau  <=>  c >= 1 / (1 - tau)   (c > 0)
            Ok((1.0 / (1.0 - tau)) as f32)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_give_hand_computed_thresholds() {
        let c: Vec<f32> = (1..=10).map(|x| x as f32).collect();
        let c = [c.as_slice()];
        assert!((threshold(ConfMode::Quantile, 0.35, &c).unwrap() - 4.15).abs() < 1e-6);
        assert_eq!(threshold(ConfMode::Absolute, 0.35, &c).unwrap(), 0.35);
        // 1 / (1 - 0.5) = 2: c = 2 gives 1 - 1/2 = 0.5, kept.
        assert_eq!(threshold(ConfMode::Normalized, 0.5, &c).unwrap(), 2.0);
        assert!(threshold(ConfMode::Quantile, 1.5, &c).is_err());
        assert!(threshold(ConfMode::Normalized, 1.0, &c).is_err());
    }
}
