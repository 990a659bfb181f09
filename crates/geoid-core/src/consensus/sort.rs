//! Sorting millions of (key, index) pairs: the grouping step behind both the nearest-neighbour
//! grid and the voxels. One counting pass scatters the pairs into buckets by the top bits of the
//! key range; the buckets are then sorted independently in parallel. About twice as fast as a
//! parallel comparison sort here, and the result is the same total order (key, then index).

use rayon::prelude::*;

/// log2 of the bucket count.
const BUCKET_BITS: u32 = 12;
/// Below this many pairs a plain sort is faster.
const SMALL: usize = 1 << 15;

/// Sorts `pairs` by key, then by index.
pub fn sort_pairs(pairs: Vec<(u64, u32)>) -> Vec<(u64, u32)> {
    let mut pairs = pairs;
    if pairs.len() < SMALL {
        pairs.sort_unstable();
        return pairs;
    }
    let (lo, hi) = pairs
        .par_iter()
        .fold(
            || (u64::MAX, 0u64),
            |(lo, hi), &(k, _)| (lo.min(k), hi.max(k)),
        )
        .reduce(|| (u64::MAX, 0u64), |a, b| (a.0.min(b.0), a.1.max(b.1)));
    let range = hi - lo;
    let bits = 64 - range.leading_zeros();
    let shift = bits.saturating_sub(BUCKET_BITS);
    let bucket = |k: u64| ((k - lo) >> shift) as usize;
    let n_buckets = (range >> shift) as usize + 1;
    let mut starts = vec![0usize; n_buckets + 1];
    for &(k, _) in &pairs {
        starts[bucket(k) + 1] += 1;
    }
    for b in 0..n_buckets {
        starts[b + 1] += starts[b];
    }
    let mut cursor = starts.clone();
    let mut out = vec![(0u64, 0u32); pairs.len()];
    for &p in &pairs {
        let b = bucket(p.0);
        out[cursor[b]] = p;
        cursor[b] += 1;
    }
    drop(pairs);
    let mut slices: Vec<&mut [(u64, u32)]> = Vec::with_capacity(n_buckets);
    let mut rest: &mut [(u64, u32)] = &mut out;
    for b in 0..n_buckets {
        let (head, tail) = rest.split_at_mut(starts[b + 1] - starts[b]);
        slices.push(head);
        rest = tail;
    }
    slices.into_par_iter().for_each(|s| s.sort_unstable());
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    #[test]
    fn equals_a_plain_sort() {
        let mut r = SplitMix64::new(5);
        for (n, spread) in [
            (100usize, 1000u64),
            (100_000, 1 << 40),
            (70_000, 3),
            (50_000, 0),
        ] {
            let pairs: Vec<(u64, u32)> = (0..n)
                .map(|i| ((r.next_u64() % (spread + 1)) + 77, (n - i) as u32))
                .collect();
            let mut want = pairs.clone();
            want.sort_unstable();
            assert_eq!(sort_pairs(pairs), want, "n = {n}, spread = {spread}");
        }
    }
}
