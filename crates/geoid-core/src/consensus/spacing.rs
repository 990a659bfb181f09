//! The median nearest-neighbour distance d~ of the pooled cloud, which sets the voxel side
//! `delta = alpha * d~` (section 3.3).
//!
//! Exact over the full cloud is too slow at millions of points, so the median is taken over a
//! seeded sample of query points - but every query is answered exactly against the FULL cloud.
//! Subsampling the cloud itself would inflate the distances. The search uses a uniform grid whose
//! cell size only affects speed: rings of cells are searched until no unsearched cell can hold a
//! closer point, so each answer is exact.

use rayon::prelude::*;

use super::voxels::Observations;
use super::ConsensusConfig;
use crate::consensus::sort::{run_starts, sort_pairs};
use crate::grid::ViewGrid;
use crate::map::floor_to_i64;
use crate::rng::hash_str;
use crate::rng::mix64;
use crate::stats::median;

/// Bits per axis of a cell coordinate: at most 2^21 cells per axis.
const KEY_BITS: u32 = 21;
const KEY_MAX: i64 = (1 << KEY_BITS) - 1;

/// A uniform grid over a point cloud, its points copied out in cell order.
///
/// A query reads the cells of a few rings around its own: where each cell was a probe into a
/// hash table and each point a read at its original place, both cache misses, the cells are
/// now grouped into bricks of 4 x 4 x 4 (one probe finds a brick's occupied cells as a bit mask,
/// and the 27 cells of the first ring lie in three or four bricks on average), and each cell's
/// points are consecutive in memory. At 16 views the queries spent two thirds of their time
/// in those two reads (the stage 0.18-0.25 s before, 0.14-0.15 s after).
struct CellGrid<'a> {
    points: &'a [[f32; 3]],
    origin: [f64; 3],
    cell: f64,
    dims: [i64; 3],
    /// Bricks per axis.
    bricks: [i64; 3],
    table: BrickTable,
    /// Start of each occupied cell's points in `sorted` (cells in key order), and the end.
    starts: Vec<u32>,
    /// The points in cell order, and the index of each in `points`.
    sorted: Vec<[f32; 3]>,
    ids: Vec<u32>,
}

/// Cells per brick along each axis (4) as a shift.
const BRICK_SHIFT: i64 = 2;
/// Cells per brick: one bit each in a u64 mask.
const BRICK_CELLS: u32 = 64;

impl<'a> CellGrid<'a> {
    fn new(points: &'a [[f32; 3]], lo: [f64; 3], hi: [f64; 3], cell: f64) -> Self {
        let dims: [i64; 3] = std::array::from_fn(|k| {
            (((hi[k] - lo[k]) / cell).floor() as i64 + 1).clamp(1, KEY_MAX + 1)
        });
        let mut grid = CellGrid {
            points,
            origin: lo,
            cell,
            dims,
            bricks: dims.map(|d| (d + (1 << BRICK_SHIFT) - 1) >> BRICK_SHIFT),
            table: BrickTable::default(),
            starts: Vec::new(),
            sorted: Vec::new(),
            ids: Vec::new(),
        };
        let pairs: Vec<(u64, u32)> = points
            .par_iter()
            .enumerate()
            .map(|(i, p)| (grid.key(grid.cell_of(p)), i as u32))
            .collect();
        let pairs = sort_pairs(pairs);
        let runs = run_starts(&pairs);
        grid.table = BrickTable::new(&pairs, &runs);
        grid.starts = runs.iter().map(|&r| r as u32).collect();
        grid.sorted = pairs.par_iter().map(|&(_, i)| points[i as usize]).collect();
        grid.ids = pairs.into_par_iter().map(|(_, i)| i).collect();
        grid
    }

    /// Cell coordinates, clamped to the grid: a clamped point is farther than its cell says, so
    /// the ring bound below stays valid.
    fn cell_of(&self, p: &[f32; 3]) -> [i64; 3] {
        std::array::from_fn(|k| {
            let x = (p[k] as f64 - self.origin[k]) / self.cell;
            // Beyond the exact range a cell is clamped either way (NaN to the first, as `as` does).
            let cell = floor_to_i64(x).unwrap_or(if x > 0.0 { i64::MAX } else { 0 });
            cell.clamp(0, self.dims[k] - 1)
        })
    }

    /// The cell's key: its brick's row-major number (below 2^57 with at most 2^19 bricks per
    /// axis), then its place in the brick in the low six bits. Below 2^63, so never
    /// [`EMPTY`], and packable with a point index into one u64 for the sort. Sorting by it puts
    /// a brick's cells together, in the order of their bits in the brick's mask.
    fn key(&self, c: [i64; 3]) -> u64 {
        let b = c.map(|x| x >> BRICK_SHIFT);
        let brick = (b[0] * self.bricks[1] + b[1]) * self.bricks[2] + b[2];
        let m = (1 << BRICK_SHIFT) - 1;
        let local = ((c[0] & m) << (2 * BRICK_SHIFT)) | ((c[1] & m) << BRICK_SHIFT) | (c[2] & m);
        ((brick as u64) << BRICK_CELLS.trailing_zeros()) | local as u64
    }

    /// The range of `sorted` holding the cell's points; `memo` keeps the last brick looked up
    /// (a query's next cell is mostly in the same brick).
    fn cell_range(
        &self,
        c: [i64; 3],
        memo: &mut Option<(u64, Option<(u64, u32)>)>,
    ) -> (usize, usize) {
        let key = self.key(c);
        let brick = key >> BRICK_CELLS.trailing_zeros();
        let found = match *memo {
            Some((b, found)) if b == brick => found,
            _ => {
                let found = self.table.get(brick);
                *memo = Some((brick, found));
                found
            }
        };
        let Some((mask, first)) = found else {
            return (0, 0);
        };
        let bit = key & (BRICK_CELLS as u64 - 1);
        if mask >> bit & 1 == 0 {
            return (0, 0);
        }
        let i = first as usize + (mask & ((1u64 << bit) - 1)).count_ones() as usize;
        (self.starts[i] as usize, self.starts[i + 1] as usize)
    }

    /// Exact distance from point `q` to its nearest other point when it lies within `rings`
    /// rings of cells; `None` when it may lie farther (then it is at least `rings * cell` away).
    fn nearest(&self, q: usize, rings: i64) -> Option<f64> {
        let p = self.points[q];
        let c = self.cell_of(&p);
        let mut best = f64::INFINITY;
        let mut memo = None;
        for r in 0..=rings {
            for dx in -r..=r {
                for dy in -r..=r {
                    let on_shell = dx.abs() == r || dy.abs() == r;
                    let mut dz = -r;
                    while dz <= r {
                        let cc = [c[0] + dx, c[1] + dy, c[2] + dz];
                        self.scan_cell(cc, q, &p, &mut best, &mut memo);
                        // Inside the shell's x-y extent only the two z faces are new.
                        dz += if on_shell || r == 0 { 1 } else { 2 * r };
                    }
                }
            }
            // Every point outside the searched block lies beyond its walls: at least the
            // query's distance to the nearest wall, which is r cells plus the query's distance
            // to its own cell's nearest wall. Counting that second part lets many queries stop
            // a ring earlier, most of them in their own cell (the answer is the same exact
            // distance either way; at 16 views the stage took about a fifth less).
            if best.is_finite() && best.sqrt() <= self.clearance(&p, c, r) {
                return Some(best.sqrt());
            }
        }
        None
    }

    /// A lower bound on the distance from `p` (in cell `c`) to any point whose cell lies
    /// outside the block of `r` rings around `c`. A query clamped into the last cell of an axis
    /// lies beyond the block's upper wall; its bound falls back to `r` cells, which still holds
    /// (clamping only ever moves points closer to the block in cell terms).
    fn clearance(&self, p: &[f32; 3], c: [i64; 3], r: i64) -> f64 {
        let walls = (0..3)
            .map(|k| {
                let x = p[k] as f64 - self.origin[k];
                let lo = (c[k] - r) as f64 * self.cell;
                let hi = (c[k] + r + 1) as f64 * self.cell;
                (x - lo).min(hi - x)
            })
            .fold(f64::INFINITY, f64::min);
        walls.max(r as f64 * self.cell)
    }

    fn scan_cell(
        &self,
        cc: [i64; 3],
        q: usize,
        p: &[f32; 3],
        best: &mut f64,
        memo: &mut Option<(u64, Option<(u64, u32)>)>,
    ) {
        if (0..3).any(|k| cc[k] < 0 || cc[k] >= self.dims[k]) {
            return;
        }
        let (a, b) = self.cell_range(cc, memo);
        for (o, &id) in self.sorted[a..b].iter().zip(&self.ids[a..b]) {
            if id as usize != q {
                let d2: f64 = (0..3).map(|k| (o[k] as f64 - p[k] as f64).powi(2)).sum();
                *best = best.min(d2);
            }
        }
    }
}

/// Occupied bricks in an open-addressing hash table: a probe into a table that is at most half
/// full costs one or two cache misses where a binary search over a million keys costs twenty.
#[derive(Default)]
struct BrickTable {
    /// (brick key, mask of its occupied cells, number of its first occupied cell) per slot;
    /// `key == EMPTY` marks a free slot.
    slots: Vec<(u64, u64, u32)>,
    mask: usize,
}

/// Brick keys lie below 2^57, so this value never occurs.
const EMPTY: u64 = u64::MAX;

impl BrickTable {
    /// The table of the bricks of the runs of sorted `pairs` (`runs` as from `run_starts`).
    fn new(pairs: &[(u64, u32)], runs: &[usize]) -> Self {
        let shift = BRICK_CELLS.trailing_zeros();
        let cells = runs.len() - 1;
        let brick_of = |cell: usize| pairs[runs[cell]].0 >> shift;
        let firsts: Vec<usize> = (0..cells)
            .into_par_iter()
            .filter(|&i| i == 0 || brick_of(i) != brick_of(i - 1))
            .collect();
        let size = (2 * firsts.len()).next_power_of_two().max(2);
        let mut t = BrickTable {
            slots: vec![(EMPTY, 0, 0); size],
            mask: size - 1,
        };
        for (k, &first) in firsts.iter().enumerate() {
            let end = firsts.get(k + 1).copied().unwrap_or(cells);
            let brick = brick_of(first);
            let occupied = (first..end).fold(0u64, |m, cell| {
                m | 1 << (pairs[runs[cell]].0 & (BRICK_CELLS as u64 - 1))
            });
            let mut i = mix64(brick) as usize & t.mask;
            while t.slots[i].0 != EMPTY {
                i = (i + 1) & t.mask;
            }
            t.slots[i] = (brick, occupied, first as u32);
        }
        t
    }

    /// The brick's mask of occupied cells and the number of its first occupied cell.
    fn get(&self, brick: u64) -> Option<(u64, u32)> {
        if self.slots.is_empty() {
            return None;
        }
        let mut i = mix64(brick) as usize & self.mask;
        loop {
            let (k, m, first) = self.slots[i];
            if k == brick {
                return Some((m, first));
            }
            if k == EMPTY {
                return None;
            }
            i = (i + 1) & self.mask;
        }
    }
}

/// Rings searched per query before the query is set aside as "far": the median only needs the
/// queries below it answered exactly.
const RINGS: i64 = 3;

/// Median over `queries` of each query point's exact nearest-neighbour distance in `points`.
/// Returns `None` when fewer than two points exist.
pub fn median_nn_distance(points: &[[f32; 3]], queries: &[usize]) -> Option<f64> {
    if points.len() < 2 || queries.is_empty() {
        return None;
    }
    let (lo, hi) = bounds(points);
    let mut cell = cell_size(lo, hi, points.len());
    let longest = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let mut pilot_done = false;
    loop {
        let grid = CellGrid::new(points, lo, hi, cell);
        // A pilot of a few hundred queries checks the cell size against the distances that are
        // actually there: a thick, noisy cloud has much larger ones than its bounding box
        // suggests, and then one rebuild at twice the pilot median keeps each query to a few
        // cells. (Cells that are too large only cost distance checks, not a rebuild.)
        if !pilot_done {
            pilot_done = true;
            let step = (queries.len() / PILOT).max(1);
            let mut pilot: Vec<f32> = queries
                .par_iter()
                .step_by(step)
                .map(|&q| grid.nearest(q, RINGS).map_or(f32::INFINITY, |d| d as f32))
                .collect();
            if let Some(p) = median(&mut pilot).filter(|p| *p > 0.0) {
                let p = if p.is_finite() {
                    p as f64
                } else {
                    cell * RINGS as f64
                };
                if p > 2.0 * cell {
                    cell = (2.0 * p).max(longest / KEY_MAX as f64);
                    continue;
                }
            }
        }
        // Far queries count as +inf: the median is exact as long as it lands on a near one.
        let mut d: Vec<f32> = queries
            .par_iter()
            .map(|&q| grid.nearest(q, RINGS).map_or(f32::INFINITY, |d| d as f32))
            .collect();
        let m = median(&mut d)?;
        if m.is_finite() {
            return Some(m as f64);
        }
        if cell * RINGS as f64 > 2.0 * longest {
            // Every cell was searched: the remaining queries have no other point at all.
            return None;
        }
        cell *= 4.0;
    }
}

/// Queries in the pilot that checks the cell size.
const PILOT: usize = 500;

fn bounds(points: &[[f32; 3]]) -> ([f64; 3], [f64; 3]) {
    points
        .par_iter()
        .fold(
            || ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |(mut lo, mut hi), p| {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k] as f64);
                    hi[k] = hi[k].max(p[k] as f64);
                }
                (lo, hi)
            },
        )
        .reduce(
            || ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |a, b| {
                (
                    std::array::from_fn(|k| a.0[k].min(b.0[k])),
                    std::array::from_fn(|k| a.1[k].max(b.1[k])),
                )
            },
        )
}

/// A cell size that holds a handful of points per cell for clouds that sample surfaces (as
/// depth-map clouds do): the area of the bounding box's faces spread over the points gives the
/// expected spacing. Only speed depends on it.
fn cell_size(lo: [f64; 3], hi: [f64; 3], n: usize) -> f64 {
    let e: [f64; 3] = std::array::from_fn(|k| (hi[k] - lo[k]).max(0.0));
    let area = e[0] * e[1] + e[1] * e[2] + e[2] * e[0];
    let longest = e.iter().copied().fold(0.0, f64::max);
    let spacing = if area > 0.0 {
        (area / n as f64).sqrt()
    } else {
        longest / n as f64
    };
    let floor = longest / KEY_MAX as f64;
    (2.0 * spacing).max(floor).max(f64::MIN_POSITIVE)
}

/// The NN query sample: each point is chosen by a seeded hash of its view's NAME and its pixel,
/// so the same points are chosen whatever order the views come in.
pub(super) fn nn_queries(
    views: &[ViewGrid],
    obs: &Observations,
    config: &ConsensusConfig,
) -> Vec<usize> {
    let n = obs.len();
    if n <= config.nn_samples {
        return (0..n).collect();
    }
    let p = config.nn_samples as f64 / n as f64;
    let limit = (p * u64::MAX as f64) as u64;
    let salt = mix64(config.seed ^ 0x6e6e_2d71_7565_7279);
    let view_hash: Vec<u64> = views.iter().map(|v| hash_str(&v.name)).collect();
    (0..n)
        .into_par_iter()
        .filter(|&i| {
            mix64(view_hash[obs.view[i] as usize] ^ mix64(obs.pixel[i] as u64 ^ salt)) < limit
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn brute_force(points: &[[f32; 3]]) -> Vec<f32> {
        (0..points.len())
            .map(|i| {
                let mut best = f64::INFINITY;
                for (j, o) in points.iter().enumerate() {
                    if i != j {
                        let d: f64 = (0..3)
                            .map(|k| (o[k] as f64 - points[i][k] as f64).powi(2))
                            .sum();
                        best = best.min(d);
                    }
                }
                best.sqrt() as f32
            })
            .collect()
    }

    /// A surface cloud: a noisy floor plane and a sphere, plus far outliers.
    fn cloud(n: usize) -> Vec<[f32; 3]> {
        let mut r = SplitMix64::new(3);
        let mut pts = Vec::with_capacity(n);
        for i in 0..n {
            let p = if i % 3 == 0 {
                let (a, b) = (
                    r.next_f64() * std::f64::consts::TAU,
                    (2.0 * r.next_f64() - 1.0).acos(),
                );
                [b.sin() * a.cos(), b.sin() * a.sin() + 0.2, b.cos() + 1.5]
            } else if i % 500 == 7 {
                [r.next_f64() * 50.0, -20.0, r.next_f64() * 30.0]
            } else {
                [
                    4.0 * r.next_f64() - 2.0,
                    1.0 + 0.002 * r.next_normal(),
                    4.0 * r.next_f64(),
                ]
            };
            pts.push(p.map(|x| x as f32));
        }
        pts
    }

    #[test]
    fn all_queries_give_the_exact_median() {
        let pts = cloud(3000);
        let mut exact = brute_force(&pts);
        let exact = median(&mut exact).unwrap() as f64;
        let all: Vec<usize> = (0..pts.len()).collect();
        let est = median_nn_distance(&pts, &all).unwrap();
        assert!((est - exact).abs() <= 1e-9 * exact, "{est} vs {exact}");
    }

    #[test]
    fn sampled_queries_are_within_2_percent_of_exact() {
        let pts = cloud(12_000);
        let mut exact = brute_force(&pts);
        let exact = median(&mut exact).unwrap() as f64;
        let queries = SplitMix64::new(11).choose(pts.len(), 4000);
        let est = median_nn_distance(&pts, &queries).unwrap();
        let rel = (est - exact).abs() / exact;
        assert!(
            rel < 0.02,
            "estimate {est}, exact {exact}, relative error {rel}"
        );
    }

    #[test]
    fn degenerate_clouds() {
        assert_eq!(median_nn_distance(&[[0.0; 3]], &[0]), None);
        // Duplicates: the nearest other point is at distance 0.
        assert_eq!(
            median_nn_distance(&[[1.0; 3], [1.0; 3], [1.0; 3]], &[0, 1, 2]),
            Some(0.0)
        );
        // A line of points one unit apart (zero-area bounding box).
        let line: Vec<[f32; 3]> = (0..50).map(|i| [i as f32, 0.0, 0.0]).collect();
        assert_eq!(
            median_nn_distance(&line, &(0..50).collect::<Vec<_>>()),
            Some(1.0)
        );
    }
}
