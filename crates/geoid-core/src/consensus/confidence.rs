//! The confidence filter of section 3.2 (tau_c = 0.35).
//!
//! Raw VGGT confidences are `1 + exp(x) >= 1`, so the literal `c >= 0.35` keeps every point. The
//! default reading is therefore a quantile, as VGGT's own demos apply their threshold: drop the
//! `tau_c` least confident share of the pooled points. `absolute` is the literal reading and
//! `normalized` maps `c` back to a sigmoid, `1 - 1/c`, before comparing.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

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
/// when `c >= threshold`. `confidences` holds the finite confidences of the candidate points.
pub fn threshold(mode: ConfMode, tau: f64, confidences: &[f32]) -> Result<f32> {
    match mode {
        ConfMode::Quantile => {
            if !(0.0..=1.0).contains(&tau) {
                return Err(Error::input(format!(
                    "--tau-c {tau}: a quantile must lie in [0, 1]"
                )));
            }
            Ok(quantile(confidences, tau))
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

/// NumPy's default (linear) quantile: position `q (n - 1)` in sorted order, interpolated.
/// Returns -inf for an empty set so that nothing is dropped by it.
pub fn quantile(values: &[f32], q: f64) -> f32 {
    let n = values.len();
    if n == 0 {
        return f32::NEG_INFINITY;
    }
    let pos = q * (n - 1) as f64;
    let lo = pos.floor() as usize;
    let frac = pos - lo as f64;
    let mut v = values.to_vec();
    let (_, &mut a, rest) = v.select_nth_unstable_by(lo, |x, y| x.total_cmp(y));
    if frac == 0.0 || rest.is_empty() {
        return a;
    }
    let b = rest
        .iter()
        .copied()
        .min_by(|x, y| x.total_cmp(y))
        .expect("non-empty");
    (a as f64 + (b as f64 - a as f64) * frac) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_matches_numpy_linear() {
        // np.quantile([1, 2, 3, 4, 5, 6, 7, 8, 9, 10], 0.35) = 4.15
        let v: Vec<f32> = (1..=10).map(|x| x as f32).collect();
        assert!((quantile(&v, 0.35) - 4.15).abs() < 1e-6);
        // np.quantile([5, 1, 3], 0.5) = 3; q = 0 -> min; q = 1 -> max.
        assert_eq!(quantile(&[5.0, 1.0, 3.0], 0.5), 3.0);
        assert_eq!(quantile(&[5.0, 1.0, 3.0], 0.0), 1.0);
        assert_eq!(quantile(&[5.0, 1.0, 3.0], 1.0), 5.0);
    }

    #[test]
    fn modes_give_hand_computed_thresholds() {
        let c: Vec<f32> = (1..=10).map(|x| x as f32).collect();
        assert!((threshold(ConfMode::Quantile, 0.35, &c).unwrap() - 4.15).abs() < 1e-6);
        assert_eq!(threshold(ConfMode::Absolute, 0.35, &c).unwrap(), 0.35);
        // 1 / (1 - 0.5) = 2: c = 2 gives 1 - 1/2 = 0.5, kept.
        assert_eq!(threshold(ConfMode::Normalized, 0.5, &c).unwrap(), 2.0);
        assert!(threshold(ConfMode::Quantile, 1.5, &c).is_err());
        assert!(threshold(ConfMode::Normalized, 1.0, &c).is_err());
    }
}
