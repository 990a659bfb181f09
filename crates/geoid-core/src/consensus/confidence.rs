//! The confidence filter of section 3.2 (tau_c = 0.35).
//!
//! Raw VGGT confidences are `1 + exp(x) >= 1`, so the literal `c >= 0.35` keeps every point. The
//! default reading is therefore a quantile, as VGGT's own demos apply their threshold: drop the
//! `tau_c` least confident share of the pooled points. `absolute` is the literal reading and
//! `normalized` maps `c` back to a sigmoid, `1 - 1/c`, before comparing.

use serde::{Deserialize, Serialize};

use rayon::prelude::*;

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

/// Bits of the order-preserving key that pick a histogram bin.
const BIN_SHIFT: u32 = 16;

/// A u32 whose order is the order of the (finite) floats.
fn order_key(x: f32) -> u32 {
    let b = x.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// NumPy's default (linear) quantile of the pooled values: position `q (n - 1)` in sorted order,
/// interpolated. Exact, without sorting tens of millions of values: a histogram over the top 16
/// bits of an order-preserving key finds the bins that hold the two order statistics, and only
/// those bins are sorted. Returns -inf for an empty set so that nothing is dropped by it.
pub fn quantile(parts: &[&[f32]], q: f64) -> f32 {
    let n: usize = parts.iter().map(|p| p.len()).sum();
    if n == 0 {
        return f32::NEG_INFINITY;
    }
    let pos = q * (n - 1) as f64;
    let lo = pos.floor() as usize;
    let frac = pos - lo as f64;
    let hi = if frac > 0.0 { (lo + 1).min(n - 1) } else { lo };
    let bins = 1usize << (32 - BIN_SHIFT);
    let hist = parts
        .par_iter()
        .flat_map(|p| p.par_chunks(1 << 16))
        .fold(
            || vec![0u32; bins],
            |mut h, chunk| {
                for &x in chunk {
                    h[(order_key(x) >> BIN_SHIFT) as usize] += 1;
                }
                h
            },
        )
        .reduce(
            || vec![0u32; bins],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        );
    // Bins holding ranks lo and hi, and the rank at which the first of them starts.
    let mut cum = 0usize;
    let (mut b_lo, mut b_hi, mut start) = (None, None, 0);
    for (b, &c) in hist.iter().enumerate() {
        let next = cum + c as usize;
        if b_lo.is_none() && lo < next {
            b_lo = Some(b);
            start = cum;
        }
        if hi < next {
            b_hi = Some(b);
            break;
        }
        cum = next;
    }
    let (b_lo, b_hi) = (
        b_lo.unwrap_or(bins - 1) as u32,
        b_hi.unwrap_or(bins - 1) as u32,
    );
    let mut picked: Vec<f32> = parts
        .par_iter()
        .flat_map(|p| p.par_iter())
        .filter(|&&x| (b_lo..=b_hi).contains(&(order_key(x) >> BIN_SHIFT)))
        .copied()
        .collect();
    picked.sort_unstable_by(|a, b| a.total_cmp(b));
    let a = picked[lo - start];
    let b = picked[hi - start];
    (a as f64 + (b as f64 - a as f64) * frac) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_matches_numpy_linear() {
        // np.quantile([1, 2, 3, 4, 5, 6, 7, 8, 9, 10], 0.35) = 4.15
        let v: Vec<f32> = (1..=10).map(|x| x as f32).collect();
        assert!((quantile(&[&v], 0.35) - 4.15).abs() < 1e-6);
        // Split over views, the same pooled answer.
        assert!((quantile(&[&v[..3], &v[3..]], 0.35) - 4.15).abs() < 1e-6);
        // np.quantile([5, 1, 3], 0.5) = 3; q = 0 -> min; q = 1 -> max.
        assert_eq!(quantile(&[&[5.0, 1.0, 3.0]], 0.5), 3.0);
        assert_eq!(quantile(&[&[5.0, 1.0], &[3.0]], 0.0), 1.0);
        assert_eq!(quantile(&[&[5.0, 1.0, 3.0]], 1.0), 5.0);
        assert_eq!(quantile(&[], 0.5), f32::NEG_INFINITY);
    }

    #[test]
    fn histogram_quantile_equals_sorting_on_large_inputs() {
        let mut r = crate::rng::SplitMix64::new(9);
        let v: Vec<f32> = (0..300_000)
            .map(|_| (1.0 + (2.0 * r.next_normal()).exp()) as f32)
            .collect();
        let mut sorted = v.clone();
        sorted.sort_by(|a, b| a.total_cmp(b));
        for q in [0.0, 0.1, 0.35, 0.5, 0.999, 1.0] {
            let pos = q * (v.len() - 1) as f64;
            let (lo, frac) = (pos.floor() as usize, pos - pos.floor());
            let hi = (lo + 1).min(v.len() - 1);
            let want = (sorted[lo] as f64 + (sorted[hi] as f64 - sorted[lo] as f64) * frac) as f32;
            assert_eq!(quantile(&[&v[..1000], &v[1000..]], q), want, "q = {q}");
        }
        // Negative values and ties.
        let w = [-3.0f32, -1.0, -1.0, 2.0];
        assert_eq!(quantile(&[&w], 0.5), -1.0);
    }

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
