//! The robust statistics of eq. 1: weighted median and median absolute deviation, and the
//! non-robust estimators of the ablation.

use crate::stats::median;

/// Scale that makes the MAD a consistent estimator of a normal distribution's sigma (eq. 1).
pub const MAD_SCALE: f64 = 1.4826;

/// Weighted median: the smallest value, in sorted order, whose cumulative weight reaches half of
/// the total weight. Zero-weight entries never decide it unless every weight is zero, in which
/// case the plain median is returned. Sorting by (value, weight) makes the result, and the
/// floating-point sums behind it, independent of the order of the input (view-permutation
/// invariance).
///
/// `items` is reordered. Returns `None` for an empty slice.
pub fn weighted_median(items: &mut [(f32, f32)]) -> Option<f32> {
    if items.is_empty() {
        return None;
    }
    items.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let total: f64 = items.iter().map(|x| x.1.max(0.0) as f64).sum();
    if total <= 0.0 {
        let mut v: Vec<f32> = items.iter().map(|x| x.0).collect();
        return median(&mut v);
    }
    let half = 0.5 * total;
    let mut acc = 0.0f64;
    for &(v, w) in items.iter() {
        acc += w.max(0.0) as f64;
        if acc >= half {
            return Some(v);
        }
    }
    items.last().map(|x| x.0)
}

/// `1.4826 * median |y - centre|` (eq. 1's sigma). `scratch` is overwritten.
pub fn scaled_mad(values: &[f32], centre: f32, scratch: &mut Vec<f32>) -> f32 {
    scratch.clear();
    scratch.extend(values.iter().map(|v| (v - centre).abs()));
    median(scratch).map_or(0.0, |m| (MAD_SCALE * m as f64) as f32)
}

/// Weighted mean and weighted standard deviation (population form, weights as frequencies):
/// the non-robust estimators the paper's ablation puts in place of eq. 1. Non-positive
/// weights count as zero; when every weight is zero the plain mean and std are returned.
/// Returns `None` for an empty slice.
pub fn weighted_mean_std(items: &[(f32, f32)]) -> Option<(f32, f32)> {
    if items.is_empty() {
        return None;
    }
    let total: f64 = items.iter().map(|x| x.1.max(0.0) as f64).sum();
    let w = |x: &(f32, f32)| {
        if total > 0.0 {
            x.1.max(0.0) as f64
        } else {
            1.0
        }
    };
    let norm: f64 = items.iter().map(w).sum();
    let mean = items.iter().map(|x| w(x) * x.0 as f64).sum::<f64>() / norm;
    let var = items
        .iter()
        .map(|x| w(x) * (x.0 as f64 - mean).powi(2))
        .sum::<f64>()
        / norm;
    Some((mean as f32, var.sqrt() as f32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighted_mean_and_std_by_hand() {
        // Values 1, 2, 4 with weights 1, 1, 2: mean (1 + 2 + 8) / 4 = 2.75; variance
        // (1.75^2 + 0.75^2 + 2 * 1.25^2) / 4 = (3.0625 + 0.5625 + 3.125) / 4 = 1.6875.
        let (m, s) = weighted_mean_std(&[(1.0, 1.0), (2.0, 1.0), (4.0, 2.0)]).unwrap();
        assert!((m - 2.75).abs() < 1e-6, "{m}");
        assert!((s - 1.6875f32.sqrt()).abs() < 1e-6, "{s}");
        // All weights zero: the plain mean 2, std sqrt(2/3).
        let (m, s) = weighted_mean_std(&[(1.0, 0.0), (3.0, 0.0)]).unwrap();
        assert_eq!((m, s), (2.0, 1.0));
        assert_eq!(weighted_mean_std(&[]), None);
    }

    #[test]
    fn weighted_median_by_hand() {
        // Sorted: 1 (w 1), 2 (w 1), 3 (w 3). Total 5, half 2.5: cumulative 1, 2, 5 -> 3.
        let mut a = [(3.0, 3.0), (1.0, 1.0), (2.0, 1.0)];
        assert_eq!(weighted_median(&mut a), Some(3.0));
        // Equal weights, even count: cumulative reaches half exactly at the lower middle.
        let mut b = [(4.0, 1.0), (1.0, 1.0), (3.0, 1.0), (2.0, 1.0)];
        assert_eq!(weighted_median(&mut b), Some(2.0));
        // A single heavy observation wins.
        let mut c = [(0.1, 1.0), (0.9, 10.0), (0.2, 1.0)];
        assert_eq!(weighted_median(&mut c), Some(0.9));
    }

    #[test]
    fn weighted_median_ties_and_zero_weights() {
        // Ties in value: 2 appears with weights 1 and 2; total 5, half 2.5:
        // sorted (1,1) (2,1) (2,2) (5,1): cumulative 1, 2, 4 -> 2.
        let mut a = [(2.0, 2.0), (5.0, 1.0), (2.0, 1.0), (1.0, 1.0)];
        assert_eq!(weighted_median(&mut a), Some(2.0));
        // Zero weights never decide: 9 has weight 0.
        let mut b = [(9.0, 0.0), (1.0, 1.0), (3.0, 1.0), (2.0, 2.0)];
        // Sorted 1 (1), 2 (2), 3 (1), 9 (0): total 4, half 2: cumulative 1, 3 -> 2.
        assert_eq!(weighted_median(&mut b), Some(2.0));
        // All weights zero: plain median (mean of the middle two of 1, 2, 3, 9 = 2.5).
        let mut c = [(9.0, 0.0), (1.0, 0.0), (3.0, 0.0), (2.0, 0.0)];
        assert_eq!(weighted_median(&mut c), Some(2.5));
        assert_eq!(weighted_median(&mut []), None);
    }

    #[test]
    fn weighted_median_ignores_input_order() {
        let base = [(0.3, 1.7), (0.1, 0.2), (0.3, 0.4), (0.7, 1.1), (0.2, 0.9)];
        let mut rev = base;
        rev.reverse();
        let mut a = base;
        assert_eq!(weighted_median(&mut a), weighted_median(&mut rev));
    }

    #[test]
    fn scaled_mad_by_hand() {
        let mut s = Vec::new();
        // Values 1, 2, 3, 4, 10 around 3: deviations 2, 1, 0, 1, 7 -> median 1 -> 1.4826.
        assert_eq!(scaled_mad(&[1.0, 2.0, 3.0, 4.0, 10.0], 3.0, &mut s), 1.4826);
    }
}
