//! Sorting millions of (key, index) pairs: the grouping step behind both the nearest-neighbour
//! grid and the voxels. When the key range and the indices fit in 64 bits together (the usual
//! case: a scene is a few thousand voxels across), each pair is packed into one u64 first, which
//! halves the bytes moved and makes each comparison one instruction; measured on the 2-core
//! machine this beat both a parallel sort of the pairs and a bucketed sort. The result is the
//! same total order (key, then index) either way.

use rayon::prelude::*;

/// Sorts `pairs` by key, then by index.
pub fn sort_pairs(pairs: Vec<(u64, u32)>) -> Vec<(u64, u32)> {
    let mut pairs = pairs;
    if pairs.is_empty() {
        return pairs;
    }
    let (lo, hi, max_index) = pairs
        .par_iter()
        .fold(
            || (u64::MAX, 0u64, 0u32),
            |(lo, hi, mi), &(k, i)| (lo.min(k), hi.max(k), mi.max(i)),
        )
        .reduce(
            || (u64::MAX, 0u64, 0u32),
            |a, b| (a.0.min(b.0), a.1.max(b.1), a.2.max(b.2)),
        );
    let key_bits = bits(hi - lo);
    let index_bits = bits(max_index as u64);
    if key_bits + index_bits <= 64 {
        let mut sorted: Vec<u64> = pairs
            .par_iter()
            .map(|&(k, i)| ((k - lo) << index_bits) | i as u64)
            .collect();
        drop(pairs);
        sorted.par_sort_unstable();
        let mask = if index_bits == 0 {
            0
        } else {
            u64::MAX >> (64 - index_bits)
        };
        return sorted
            .par_iter()
            .map(|&x| ((x >> index_bits) + lo, (x & mask) as u32))
            .collect();
    }
    pairs.par_sort_unstable();
    pairs
}

/// Where the runs of equal keys of sorted `pairs` start, plus `pairs.len()` at the end.
pub fn run_starts(pairs: &[(u64, u32)]) -> Vec<usize> {
    let mut starts: Vec<usize> = (0..pairs.len())
        .into_par_iter()
        .filter(|&i| i == 0 || pairs[i].0 != pairs[i - 1].0)
        .collect();
    starts.push(pairs.len());
    starts
}

/// Number of bits needed to hold `x`.
fn bits(x: u64) -> u32 {
    64 - x.leading_zeros()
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
            let sorted = sort_pairs(pairs);
            assert_eq!(sorted, want, "n = {n}, spread = {spread}");
            let runs = run_starts(&sorted);
            assert_eq!(runs.last(), Some(&n));
            assert!(runs
                .windows(2)
                .all(|w| w[0] < w[1] && sorted[w[0]].0 == sorted[w[1] - 1].0));
            let distinct = {
                let mut k: Vec<u64> = sorted.iter().map(|p| p.0).collect();
                k.dedup();
                k.len()
            };
            assert_eq!(runs.len() - 1, distinct);
        }
    }
}
