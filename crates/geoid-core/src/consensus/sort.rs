//! Sorting millions of (key, index) pairs: the grouping step behind both the nearest-neighbour
//! grid and the voxels. One counting pass scatters the pairs into buckets by the top bits of the
//! key range; the buckets are then sorted independently in parallel. When the key range and the
//! indices fit in 64 bits together (the usual case: a scene is a few thousand voxels across),
//! each pair is packed into one u64 first, halving the bytes moved. Several times faster than
//! a parallel comparison sort of the pairs, and the result is the same total order (key, then
//! index).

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
        let packed: Vec<u64> = pairs
            .par_iter()
            .map(|&(k, i)| ((k - lo) << index_bits) | i as u64)
            .collect();
        drop(pairs);
        let sorted = bucket_sort(packed, |x| x);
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
    bucket_sort(pairs, |p| p.0)
}

/// Number of bits needed to hold `x`.
fn bits(x: u64) -> u32 {
    64 - x.leading_zeros()
}

/// Scatters `items` into buckets by the top bits of `key`'s range, then sorts every bucket in
/// parallel. The items' own order must agree with `key` (it is the key, or the key comes first).
fn bucket_sort<T, F>(items: Vec<T>, key: F) -> Vec<T>
where
    T: Copy + Ord + Send + Sync + Default,
    F: Fn(T) -> u64 + Sync,
{
    let (lo, hi) = items
        .par_iter()
        .fold(
            || (u64::MAX, 0u64),
            |(lo, hi), &x| (lo.min(key(x)), hi.max(key(x))),
        )
        .reduce(|| (u64::MAX, 0u64), |a, b| (a.0.min(b.0), a.1.max(b.1)));
    let shift = bits(hi - lo).saturating_sub(BUCKET_BITS);
    let bucket = |x: T| ((key(x) - lo) >> shift) as usize;
    let n_buckets = ((hi - lo) >> shift) as usize + 1;
    let mut starts = vec![0usize; n_buckets + 1];
    for &x in &items {
        starts[bucket(x) + 1] += 1;
    }
    for b in 0..n_buckets {
        starts[b + 1] += starts[b];
    }
    let mut cursor = starts.clone();
    let mut out = vec![T::default(); items.len()];
    for &x in &items {
        let b = bucket(x);
        out[cursor[b]] = x;
        cursor[b] += 1;
    }
    drop(items);
    let mut slices: Vec<&mut [T]> = Vec::with_capacity(n_buckets);
    let mut rest: &mut [T] = &mut out;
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
