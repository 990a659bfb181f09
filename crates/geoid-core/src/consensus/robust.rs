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
    Some(weighted_median_of_sorted(items))
}

/// [`weighted_median`] of items already sorted by (value, weight), not empty.
fn weighted_median_of_sorted(items: &[(f32, f32)]) -> f32 {
    let total: f64 = items.iter().map(|x| x.1.max(0.0) as f64).sum();
    if total <= 0.0 {
        let mut v: Vec<f32> = items.iter().map(|x| x.0).collect();
        return median(&mut v).expect("not empty");
    }
    let half = 0.5 * total;
    let mut acc = 0.0f64;
    for &(v, w) in items.iter() {
        acc += w.max(0.0) as f64;
        if acc >= half {
            return v;
        }
    }
    items[items.len() - 1].0
}

/// `1.4826 * median |y - centre|` (eq. 1's sigma). `scratch` is overwritten.
pub fn scaled_mad(values: &[f32], centre: f32, scratch: &mut Vec<f32>) -> f32 {
    scratch.clear();
    scratch.extend(values.iter().map(|v| (v - centre).abs()));
    scaled_median(scratch)
}

/// `1.4826 *` the median of the deviations, 0 for none.
fn scaled_median(deviations: &mut [f32]) -> f32 {
    median(deviations).map_or(0.0, |m| (MAD_SCALE * m as f64) as f32)
}

/// Eq. 1 for one channel of one voxel: `(weighted_median(items), scaled_mad(values, it))`,
/// NaN and 0 for an empty set, where `values` are the items' values. The same numbers to the
/// bit; a voxel holds a handful of observations (three on average at 16 views), and for up to
/// 16 of them (`SMALL`) the (value, weight) pairs are sorted as one integer key each by insertion
/// in registers instead of through the general sort's comparator, and the deviations likewise
/// for their median (at 16 views the two sorts were a seventh of the run's CPU time).
/// `items` is reordered; `scratch` is overwritten.
pub fn median_and_mad(items: &mut [(f32, f32)], scratch: &mut Vec<f32>) -> (f32, f32) {
    let n = items.len();
    if n == 0 || n > SMALL {
        let s = weighted_median(items).unwrap_or(f32::NAN);
        scratch.clear();
        scratch.extend(items.iter().map(|x| (x.0 - s).abs()));
        return (s, scaled_median(scratch));
    }
    let mut keys = [0u64; SMALL];
    for (k, &(v, w)) in keys.iter_mut().zip(items.iter()) {
        *k = (order_key(v) as u64) << 32 | order_key(w) as u64;
    }
    insertion_sort(&mut keys[..n]);
    for (item, &k) in items.iter_mut().zip(&keys[..n]) {
        *item = (from_order_key((k >> 32) as u32), from_order_key(k as u32));
    }
    let s = weighted_median_of_sorted(items);
    let mut dev = [0u32; SMALL];
    for (d, x) in dev.iter_mut().zip(items.iter()) {
        *d = order_key((x.0 - s).abs());
    }
    insertion_sort(&mut dev[..n]);
    let mid = n / 2;
    let upper = from_order_key(dev[mid]);
    let m = if n % 2 == 1 {
        upper
    } else {
        ((from_order_key(dev[mid - 1]) as f64 + upper as f64) * 0.5) as f32
    };
    (s, (MAD_SCALE * m as f64) as f32)
}

/// Sets up to this size take [`median_and_mad`]'s insertion sorts.
const SMALL: usize = 16;

/// An unsigned key whose order is `f32::total_cmp`'s: the sign bit flipped for positive
/// numbers, every bit for negative ones.
#[inline(always)]
fn order_key(x: f32) -> u32 {
    let b = x.to_bits();
    b ^ ((((b as i32) >> 31) as u32) | 0x8000_0000)
}

/// The f32 of an [`order_key`].
#[inline(always)]
fn from_order_key(k: u32) -> f32 {
    f32::from_bits(if k & 0x8000_0000 != 0 {
        k ^ 0x8000_0000
    } else {
        !k
    })
}

#[inline(always)]
fn insertion_sort<T: Copy + Ord>(a: &mut [T]) {
    for i in 1..a.len() {
        let x = a[i];
        let mut j = i;
        while j > 0 && a[j - 1] > x {
            a[j] = a[j - 1];
            j -= 1;
        }
        a[j] = x;
    }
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

    /// The small-set path against the definitions, bit for bit, on sets of 1 to 20 (both
    /// paths) with ties in value and in weight, zero, negative and all-zero weights, and signed
    /// zeros.
    #[test]
    fn median_and_mad_is_the_weighted_median_and_scaled_mad() {
        let mut r = crate::rng::SplitMix64::new(17);
        let mut scratch = Vec::new();
        for trial in 0..20_000 {
            let n = 1 + trial % 20;
            let levels = [0.0f32, -0.0, 0.25, 0.5, 1.0, -0.75];
            let items: Vec<(f32, f32)> = (0..n)
                .map(|_| {
                    let v = if r.next_f64() < 0.3 {
                        levels[(r.next_f64() * 6.0) as usize % 6]
                    } else {
                        (r.next_f64() * 2.0 - 0.5) as f32
                    };
                    let w = match trial % 4 {
                        0 => 0.0,
                        1 => [0.0f32, 1.0, 2.0][(r.next_f64() * 3.0) as usize % 3],
                        2 => (r.next_f64() * 3.0 - 0.5) as f32,
                        _ => (r.next_f64() * 5.0) as f32,
                    };
                    (v, w)
                })
                .collect();
            let mut a = items.clone();
            let s = weighted_median(&mut a).unwrap();
            let values: Vec<f32> = items.iter().map(|x| x.0).collect();
            let spread = scaled_mad(&values, s, &mut Vec::new());
            let mut b = items.clone();
            let (s2, spread2) = median_and_mad(&mut b, &mut scratch);
            assert_eq!(
                (s.to_bits(), spread.to_bits()),
                (s2.to_bits(), spread2.to_bits()),
                "{items:?}"
            );
        }
        assert_eq!(median_and_mad(&mut [], &mut scratch).1, 0.0);
        assert!(median_and_mad(&mut [], &mut scratch).0.is_nan());
        // By hand: sorted 1 (w 1), 2 (w 1), 3 (w 3), half of 5 reached at 3; deviations
        // 2, 1, 0 -> median 1 -> 1.4826.
        let (s, spread) = median_and_mad(&mut [(3.0, 3.0), (1.0, 1.0), (2.0, 1.0)], &mut scratch);
        assert_eq!((s, spread), (3.0, 1.4826));
    }

    #[test]
    fn order_keys_sort_as_total_cmp() {
        let xs = [
            f32::NEG_INFINITY,
            -2.5,
            -0.0,
            0.0,
            1e-40,
            1.0,
            f32::INFINITY,
            f32::NAN,
        ];
        for a in xs {
            assert_eq!(from_order_key(order_key(a)).to_bits(), a.to_bits());
            for b in xs {
                assert_eq!(order_key(a).cmp(&order_key(b)), a.total_cmp(&b), "{a} {b}");
            }
        }
    }

    #[test]
    fn scaled_mad_by_hand() {
        let mut s = Vec::new();
        // Values 1, 2, 3, 4, 10 around 3: deviations 2, 1, 0, 1, 7 -> median 1 -> 1.4826.
        assert_eq!(scaled_mad(&[1.0, 2.0, 3.0, 4.0, 10.0], 3.0, &mut s), 1.4826);
    }
}
