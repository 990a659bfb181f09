//! Order statistics shared by the consensus, the geometry tools and the evaluation: the plain
//! median, the plain MAD and NumPy's linear quantile of pooled values.

use rayon::prelude::*;

/// Plain median; the mean of the two middle values for an even count. `values` is reordered.
pub fn median(values: &mut [f32]) -> Option<f32> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mid = n / 2;
    let (_, &mut upper, _) = values.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    if n % 2 == 1 {
        return Some(upper);
    }
    let lower = values[..mid]
        .iter()
        .copied()
        .max_by(|a, b| a.total_cmp(b))
        .expect("mid > 0 for even n >= 2");
    Some(((lower as f64 + upper as f64) * 0.5) as f32)
}

/// Plain MAD around the plain median, `median |y - median y|` (the evaluation's C_v, no 1.4826).
pub fn mad(values: &[f32], scratch: &mut Vec<f32>) -> Option<f32> {
    scratch.clear();
    scratch.extend_from_slice(values);
    let m = median(scratch)?;
    scratch.clear();
    scratch.extend(values.iter().map(|v| (v - m).abs()));
    median(scratch)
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
    fn median_and_mad_by_hand() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
        let mut s = Vec::new();
        // Plain MAD of 1, 2, 4, 8: median 3, deviations 2, 1, 1, 5 -> median 1.5.
        assert_eq!(mad(&[1.0, 2.0, 4.0, 8.0], &mut s), Some(1.5));
        assert_eq!(mad(&[0.5, 0.5], &mut s), Some(0.0));
    }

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
}
