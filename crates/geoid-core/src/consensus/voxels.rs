//! Axis-aligned voxels over the pooled cloud (section 3.3): index `floor(x / delta)` per axis
//! with the world origin as grid origin, so the same voxel has the same index in any tool; voxels
//! seen by fewer than `n_min` distinct views are dropped; a seeded share is held out.

use rayon::prelude::*;

use crate::consensus::sort::{run_starts, sort_pairs};
use crate::map::floor_to_i64;
use crate::rng::mix64;

/// Default minimum number of distinct views per voxel (section 3.3).
pub const N_MIN: usize = 2;
/// Default share of voxels held out for evaluation (section 3.5).
pub const HOLDOUT: f64 = 0.2;

const AXIS_BITS: u32 = 21;
const AXIS_HALF: i64 = 1 << (AXIS_BITS - 1);

/// The retained points: one observation per point, with where it came from.
#[derive(Clone, Debug, Default)]
pub struct Observations {
    /// World position.
    pub pos: Vec<[f32; 3]>,
    /// Originating view.
    pub view: Vec<u32>,
    /// Pixel on the originating view's geometry grid, `y * W + x`.
    pub pixel: Vec<u32>,
    /// Point confidence.
    pub conf: Vec<f32>,
}

impl Observations {
    /// Number of observations.
    pub fn len(&self) -> usize {
        self.view.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.view.is_empty()
    }
}

/// Voxels that passed the `n_min` test, in Morton order of their index.
#[derive(Clone, Debug, Default)]
pub struct Voxels {
    /// Integer index per axis.
    pub index: Vec<[i32; 3]>,
    /// Distinct views |V(v)| per voxel.
    pub n_views: Vec<u32>,
    /// Observation indices of voxel `v`: `members[starts[v]..starts[v + 1]]`.
    pub starts: Vec<u32>,
    /// Observation indices grouped by voxel.
    pub members: Vec<u32>,
    /// Voxels dropped for having fewer than `n_min` views.
    pub dropped_sparse: usize,
    /// Observations whose index does not fit the grid (points absurdly far from the origin).
    pub out_of_range: usize,
}

impl Voxels {
    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// Observations of voxel `v`.
    pub fn members_of(&self, v: usize) -> &[u32] {
        &self.members[self.starts[v] as usize..self.starts[v + 1] as usize]
    }
}

/// Spreads the low 21 bits of `x` to every third bit.
fn spread3(x: u64) -> u64 {
    let mut x = x & 0x1f_ffff;
    x = (x | (x << 32)) & 0x1f_0000_0000_ffff;
    x = (x | (x << 16)) & 0x1f_0000_ff00_00ff;
    x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

/// Inverse of [`spread3`].
fn compact3(x: u64) -> u64 {
    let mut x = x & 0x1249_2492_4924_9249;
    x = (x | (x >> 2)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x >> 4)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x >> 8)) & 0x1f_0000_ff00_00ff;
    x = (x | (x >> 16)) & 0x1f_0000_0000_ffff;
    x = (x | (x >> 32)) & 0x1f_ffff;
    x
}

/// The voxel's sort key: its index interleaved bit by bit (Morton order). Voxels that are close
/// in space are close in this order, so the per-view passes that project every voxel read depth
/// and prediction maps with good locality.
fn key_of(p: &[f32; 3], size: f64) -> Option<u64> {
    let mut key = 0u64;
    for (axis, &x) in p.iter().enumerate() {
        let i = floor_to_i64(x as f64 / size).filter(|i| (-AXIS_HALF..AXIS_HALF).contains(i))?;
        key |= spread3((i + AXIS_HALF) as u64) << (2 - axis);
    }
    Some(key)
}

fn unpack(key: u64) -> [i32; 3] {
    [0, 1, 2].map(|axis| (compact3(key >> (2 - axis)) as i64 - AXIS_HALF) as i32)
}

/// Groups observations into voxels of side `size` and keeps those seen by >= `n_min` views.
pub fn voxelize(obs: &Observations, size: f64, n_min: usize) -> Voxels {
    let pairs: Vec<(u64, u32)> = obs
        .pos
        .par_iter()
        .enumerate()
        .filter_map(|(i, p)| key_of(p, size).map(|k| (k, i as u32)))
        .collect();
    let out_of_range = obs.len() - pairs.len();
    let pairs = sort_pairs(pairs);
    let bounds = run_starts(&pairs);
    let groups = bounds.len() - 1;
    let firsts = view_firsts(&obs.view);
    let view_of = |i: u32| match &firsts {
        Some(f) => (f.partition_point(|&s| s <= i) - 1) as u32,
        None => obs.view[i as usize],
    };
    let n_views: Vec<u32> = (0..groups)
        .into_par_iter()
        .map_init(Vec::new, |views: &mut Vec<u32>, g| {
            let members = pairs[bounds[g]..bounds[g + 1]]
                .iter()
                .map(|&(_, i)| view_of(i));
            if firsts.is_some() {
                // Observations come view by view and a voxel's are in index order, so its
                // views ascend: the distinct ones are the changes, no sort needed.
                let mut last = None;
                return members.filter(|&v| last.replace(v) != Some(v)).count() as u32;
            }
            views.clear();
            views.extend(members);
            views.sort_unstable();
            views.dedup();
            views.len() as u32
        })
        .collect();
    let keep: Vec<usize> = (0..groups)
        .into_par_iter()
        .filter(|&g| n_views[g] as usize >= n_min.max(1))
        .collect();
    let mut starts = Vec::with_capacity(keep.len() + 1);
    starts.push(0u32);
    for &g in &keep {
        starts.push(starts[starts.len() - 1] + (bounds[g + 1] - bounds[g]) as u32);
    }
    Voxels {
        index: keep
            .par_iter()
            .map(|&g| unpack(pairs[bounds[g]].0))
            .collect(),
        n_views: keep.par_iter().map(|&g| n_views[g]).collect(),
        members: keep
            .par_iter()
            .flat_map_iter(|&g| pairs[bounds[g]..bounds[g + 1]].iter().map(|&(_, i)| i))
            .collect(),
        starts,
        dropped_sparse: groups - keep.len(),
        out_of_range,
    }
}

/// The first observation of every view when the observations come view by view (as the
/// confidence filter emits them), else `None`. A voxel's members are scattered over the whole
/// observation list; their views then follow from their indices through this short table, which
/// stays in cache, where each read of `view` would be a cache miss.
fn view_firsts(view: &[u32]) -> Option<Vec<u32>> {
    if !view.is_sorted() {
        return None;
    }
    let views = view.last().map_or(0, |&v| v as usize + 1);
    Some(
        (0..views as u32)
            .map(|v| view.partition_point(|&w| w < v) as u32)
            .collect(),
    )
}

/// The held-out flags: the `round(share * N)` voxels with the smallest seeded hash of their
/// integer index. Keyed by the index, so the split does not depend on view order and is the
/// same for the same voxel in any run with the same seed and voxel size.
pub fn split_heldout(index: &[[i32; 3]], share: f64, seed: u64) -> Vec<bool> {
    let n = index.len();
    let k = ((share.clamp(0.0, 1.0) * n as f64).round() as usize).min(n);
    let salt = mix64(seed ^ 0x6765_6f69_642d_686f);
    let mut ranked: Vec<(u64, u32)> = index
        .iter()
        .enumerate()
        .map(|(v, ix)| {
            let packed = ix.iter().fold(0u64, |acc, &i| {
                (acc << AXIS_BITS) | (i as i64 + AXIS_HALF) as u64
            });
            (mix64(packed ^ salt), v as u32)
        })
        .collect();
    // Only which voxels are among the k smallest matters, not their order: a selection is
    // linear where a sort is not. (hash, voxel) pairs are distinct, so the set is unique.
    if k > 0 && k < n {
        ranked.select_nth_unstable(k);
    }
    let mut out = vec![false; n];
    for &(_, v) in &ranked[..k] {
        out[v as usize] = true;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(points: &[([f32; 3], u32)]) -> Observations {
        Observations {
            pos: points.iter().map(|p| p.0).collect(),
            view: points.iter().map(|p| p.1).collect(),
            pixel: (0..points.len() as u32).collect(),
            conf: vec![1.0; points.len()],
        }
    }

    #[test]
    fn index_is_floor_with_world_origin() {
        // Size 0.5: x = -0.1 -> -1, 0.49 -> 0, 0.5 -> 1, -0.5 -> -1, -0.51 -> -2.
        for (x, want) in [(-0.1f32, -1), (0.49, 0), (0.5, 1), (-0.5, -1), (-0.51, -2)] {
            assert_eq!(
                unpack(key_of(&[x, 0.0, 0.0], 0.5).unwrap())[0],
                want,
                "x = {x}"
            );
        }
        assert_eq!(key_of(&[1e9, 0.0, 0.0], 0.001), None);
        for ix in [[0, 0, 0], [-1, 5, -1_048_576], [1_048_575, -7, 3]] {
            let p = ix.map(|i| i as f32 + 0.5);
            assert_eq!(unpack(key_of(&p, 1.0).unwrap()), ix);
        }
        // Interleaving: x bit above y bit above z bit, from the offset index.
        let k = |i: [i32; 3]| key_of(&i.map(|x| x as f32 + 0.5), 1.0).unwrap();
        assert!(k([0, 0, 1]) < k([0, 1, 0]) && k([0, 1, 0]) < k([1, 0, 0]));
    }

    #[test]
    fn n_min_drops_single_view_voxels() {
        let o = obs(&[
            ([0.1, 0.1, 0.1], 0),
            ([0.2, 0.2, 0.2], 1),
            ([0.3, 0.1, 0.2], 1),
            ([1.1, 0.1, 0.1], 0),
            ([1.2, 0.1, 0.1], 0),
            ([-0.2, 0.1, 0.1], 2),
            ([-0.3, 0.1, 0.1], 3),
        ]);
        let v = voxelize(&o, 1.0, 2);
        // Morton order: x is the most significant interleaved bit, so x = -1 comes first.
        assert_eq!(v.index, vec![[-1, 0, 0], [0, 0, 0]]);
        assert_eq!(v.n_views, vec![2, 2]);
        assert_eq!(v.dropped_sparse, 1);
        let mut m: Vec<u32> = v.members_of(1).to_vec();
        m.sort();
        assert_eq!(m, vec![0, 1, 2]);
    }

    #[test]
    fn views_follow_from_indices_when_grouped() {
        // View 1 has no observations: indices 2 and 3 belong to view 2.
        assert_eq!(view_firsts(&[0, 0, 2, 2, 3]), Some(vec![0, 2, 2, 4]));
        assert_eq!(view_firsts(&[1, 0]), None);
        assert_eq!(view_firsts(&[]), Some(vec![]));
    }

    #[test]
    fn views_are_counted_once_whether_or_not_observations_come_view_by_view() {
        // One voxel seen by views 0, 0, 1, 3, 3 and another by view 2 twice, in view order
        // (as the confidence filter emits them) and shuffled.
        let sorted = [
            ([0.1, 0.1, 0.1], 0),
            ([0.2, 0.1, 0.1], 0),
            ([0.3, 0.1, 0.1], 1),
            ([2.1, 0.1, 0.1], 2),
            ([2.2, 0.1, 0.1], 2),
            ([0.4, 0.1, 0.1], 3),
            ([0.5, 0.1, 0.1], 3),
        ];
        let mut shuffled = sorted;
        shuffled.swap(0, 6);
        shuffled.swap(2, 4);
        for points in [sorted, shuffled] {
            let v = voxelize(&obs(&points), 1.0, 1);
            assert_eq!(v.index, vec![[0, 0, 0], [2, 0, 0]]);
            assert_eq!(v.n_views, vec![3, 1]);
        }
        assert!(view_firsts(&obs(&sorted).view).is_some());
        assert!(view_firsts(&obs(&shuffled).view).is_none());
    }

    #[test]
    fn heldout_share_is_exact_and_seeded() {
        let index: Vec<[i32; 3]> = (0..1000).map(|i| [i, -i, i / 7]).collect();
        let a = split_heldout(&index, 0.2, 1);
        assert_eq!(a.iter().filter(|&&h| h).count(), 200);
        assert_eq!(a, split_heldout(&index, 0.2, 1));
        assert_ne!(a, split_heldout(&index, 0.2, 2));
        // Keyed by index: the same voxels in another order get the same flags.
        let mut rev = index.clone();
        rev.reverse();
        let b = split_heldout(&rev, 0.2, 1);
        let mut b_rev = b.clone();
        b_rev.reverse();
        assert_eq!(a, b_rev);
    }
}
