//! Sorting millions of (key, index) pairs: the grouping step behind both the nearest-neighbour
//! grid and the voxels.
//!
//! When the key range and the indices fit in 64 bits together, each pair is packed into one u64,
//! which halves the bytes moved and makes each comparison one instruction; the packed values are
//! distributed on their leading bits into buckets that fit in cache and each bucket is sorted on
//! its own, in parallel (on the 2-core machine a third of the time of a parallel comparison sort
//! of the whole array). When they do not fit - Morton keys of a scene that straddles the world
//! origin differ in their top bits, since the index offset puts the origin at a power of two -
//! the pairs are first distributed on the leading bits of their keys: within a bucket the key
//! range is 4096 times smaller, so the buckets, sorted the same way in parallel, pack again.
//! Either way the result is the one total order (key, then index).

use rayon::prelude::*;

/// Sorts `pairs` by key, then by index.
pub fn sort_pairs(pairs: Vec<(u64, u32)>) -> Vec<(u64, u32)> {
    let mut pairs = pairs;
    sort_slice(&mut pairs);
    pairs
}

/// Pairs below which a plain comparison sort is as fast as any distribution.
const SMALL: usize = 1 << 12;

fn sort_slice(pairs: &mut [(u64, u32)]) {
    if pairs.len() <= SMALL {
        pairs.sort_unstable();
        return;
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
        let sorted = sort_packed(packed, key_bits + index_bits);
        let mask = if index_bits == 0 {
            0
        } else {
            u64::MAX >> (64 - index_bits)
        };
        pairs
            .par_iter_mut()
            .zip(sorted.par_iter())
            .for_each(|(p, &x)| *p = ((x >> index_bits) + lo, (x & mask) as u32));
        return;
    }
    // key_bits > 64 - 32 here, so the shift leaves every bucket a narrower key range.
    let shift = key_bits - BUCKET_BITS;
    let (spread, sizes) = distribute(pairs, |p| ((p.0 - lo) >> shift) as usize);
    pairs
        .par_iter_mut()
        .zip(spread.par_iter())
        .for_each(|(p, &x)| *p = x);
    drop(spread);
    split(pairs, &sizes).into_par_iter().for_each(sort_slice);
}

/// Leading bits that pick a bucket: 4096 buckets, whose counters fit in L1 and whose contents
/// (a few thousand values each at these sizes) fit in L2.
const BUCKET_BITS: u32 = 12;

/// A stable distribution of `items` into `2^BUCKET_BITS` buckets by `bucket` (below that
/// count): each worker scatters its share of the input into its own region of every bucket.
/// Returns the distributed items and the bucket sizes.
fn distribute<T, F>(items: &[T], bucket: F) -> (Vec<T>, Vec<usize>)
where
    T: Copy + Default + Send + Sync,
    F: Fn(&T) -> usize + Sync,
{
    let buckets = 1usize << BUCKET_BITS;
    let chunk = items
        .len()
        .div_ceil(rayon::current_num_threads().max(1))
        .max(1);
    let parts: Vec<&[T]> = items.chunks(chunk).collect();
    let counts: Vec<Vec<usize>> = parts
        .par_iter()
        .map(|part| {
            let mut c = vec![0usize; buckets];
            for x in *part {
                c[bucket(x)] += 1;
            }
            c
        })
        .collect();
    let mut out = vec![T::default(); items.len()];
    // Bucket-major, part-minor regions: part t's items of bucket b follow part t - 1's.
    let mut regions: Vec<Vec<&mut [T]>> =
        parts.iter().map(|_| Vec::with_capacity(buckets)).collect();
    let mut rest = out.as_mut_slice();
    for b in 0..buckets {
        for (t, c) in counts.iter().enumerate() {
            let (region, tail) = std::mem::take(&mut rest).split_at_mut(c[b]);
            regions[t].push(region);
            rest = tail;
        }
    }
    parts
        .par_iter()
        .zip(regions)
        .for_each(|(part, mut regions)| {
            let mut fill = vec![0usize; buckets];
            for x in *part {
                let b = bucket(x);
                regions[b][fill[b]] = *x;
                fill[b] += 1;
            }
        });
    let sizes = (0..buckets)
        .map(|b| counts.iter().map(|c| c[b]).sum())
        .collect();
    (out, sizes)
}

/// `items` cut into consecutive slices of the given sizes.
fn split<'a, T>(items: &'a mut [T], sizes: &[usize]) -> Vec<&'a mut [T]> {
    let mut slices = Vec::with_capacity(sizes.len());
    let mut rest = items;
    for &size in sizes {
        let (slice, tail) = std::mem::take(&mut rest).split_at_mut(size);
        slices.push(slice);
        rest = tail;
    }
    slices
}

/// Sorts `values`, all below `2^bits`: distributed on their leading bits, then every bucket
/// sorted on its own, in parallel.
fn sort_packed(values: Vec<u64>, bits: u32) -> Vec<u64> {
    let n = values.len();
    let shift = bits.saturating_sub(BUCKET_BITS);
    let (mut out, sizes) = distribute(&values, |&x| (x >> shift) as usize);
    drop(values);
    // A bucket holding a large share (a cloud concentrated in a few leading-bit cells) is
    // itself sorted in parallel.
    let large = n / 16;
    split(&mut out, &sizes).into_par_iter().for_each(|s| {
        if s.len() > large {
            s.par_sort_unstable()
        } else {
            s.sort_unstable()
        }
    });
    out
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
        // The last case has one far key: every other value lands in the first bucket, which is
        // then sorted in parallel.
        for (n, spread, far) in [
            (100usize, 1000u64, false),
            (100_000, 1 << 40, false),
            (70_000, 3, false),
            (50_000, 0, false),
            (60_000, 1000, true),
        ] {
            let mut pairs: Vec<(u64, u32)> = (0..n)
                .map(|i| ((r.next_u64() % (spread + 1)) + 77, (n - i) as u32))
                .collect();
            if far {
                pairs[n / 3].0 = 1 << 30;
            }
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

    #[test]
    fn keys_too_wide_to_pack_sort_too() {
        // Keys on both sides of 2^63 (the Morton keys of a scene around the world origin) and a
        // few near u64::MAX: 64 key bits, no room for the index.
        let mut r = SplitMix64::new(9);
        let n = 90_000usize;
        let pairs: Vec<(u64, u32)> = (0..n)
            .map(|i| {
                let k = match i % 10 {
                    0 => u64::MAX - r.next_u64() % 50,
                    _ => (1u64 << 63) - 20_000 + r.next_u64() % 40_000,
                };
                (k, (i * 7919 % n) as u32)
            })
            .collect();
        let mut want = pairs.clone();
        want.sort_unstable();
        assert_eq!(sort_pairs(pairs), want);
    }
}
