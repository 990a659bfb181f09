//! Steps 6-9 of phase 2 as one pass: eq. 2 for every voxel in every view; for the visible pairs
//! of guidance (not held-out) voxels, the view's own initial value at the projected centre, the
//! outlier test, the weight, and the target (merged per pixel or one per voxel).
//!
//! This is the term that grows with views squared (363 M visible pairs at 128 views), so the
//! pass is laid out for the memory system: voxels go in chunks that stay in cache while a group
//! of views reads them (each chunk comes from memory once per group instead of once per view),
//! the projection of a chunk is a branch-free loop the compiler vectorises, and every view's
//! numbers sit at fixed places (five channels: albedo, roughness, metallicity), so the per-pair
//! work has no per-modality indirection.

use rayon::prelude::*;

use crate::map::{read_lanes, round_to_pixel, Tap};
use crate::predictions::{Modality, Predictions};

use super::targets::{outlier_band, outlier_channels, target_weight, TargetForm};
use super::visibility::{DepthView, VisibilityMaps};
use super::{ConsensusConfig, ModalityConsensus, Summary, TargetCounts, TargetList, Targets};

/// Channels of a view's stacked predictions and of a voxel record: albedo 0..3, roughness 3,
/// metallicity 4.
const CHANNELS: usize = 5;
/// Floats per pixel of the merge sums: per modality the weight, the weighted values and the
/// voxel count.
const SUMS: usize = 11;
/// Voxels per chunk: a chunk's records (52 bytes each) and centres stay in the core's cache
/// while the group's views read them.
const CHUNK: usize = 1024;
/// Most views per group: the group's stacks and sums (about 13 MB a view at 512 x 387) stay in
/// the last-level cache.
const MAX_GROUP: usize = 8;

/// Where a modality's numbers sit: its channels in a stack or record, and its place in a
/// pixel's sums.
#[derive(Clone, Copy)]
struct Slot {
    first: usize,
    channels: usize,
    /// Offset in a pixel's sums: weight, `channels` values, count.
    sums: usize,
    /// Index of its weight in a voxel record.
    weight: usize,
    /// Bits of its channels in an outlier mask.
    mask: u32,
}

fn slot(m: Modality) -> Slot {
    let (first, channels, sums, weight) = match m {
        Modality::Albedo => (0, 3, 0, 0),
        Modality::Roughness => (3, 1, 5, 1),
        Modality::Metallic => (4, 1, 8, 2),
    };
    Slot {
        first,
        channels,
        sums,
        weight,
        mask: ((1 << channels) - 1) << first,
    }
}

/// Lanes of the vector reads: the five channels and three lanes to ignore.
const LANES: usize = 8;

/// A voxel's consensus (floats 0..5), outlier band (5..10) and per-modality target weight
/// (10..13), in one cache line. The consensus and the band are read as `LANES`-wide vectors
/// from their first float; the lanes past the fifth are the next field's and are ignored. A
/// voxel whose consensus is not finite gets a negative band, so every view is an outlier there.
#[derive(Clone, Copy, Default)]
#[repr(C, align(64))]
struct Record([f32; 16]);

const BAND: usize = CHANNELS;
const WEIGHT: usize = 2 * CHANNELS;

impl Record {
    fn lanes(&self, at: usize) -> &[f32; LANES] {
        self.0[at..]
            .first_chunk()
            .expect("a record holds 16 floats")
    }
}

fn records(n_views: &[u32], mcs: &[ModalityConsensus], config: &ConsensusConfig) -> Vec<Record> {
    let mut out = vec![Record::default(); n_views.len()];
    out.par_iter_mut()
        .with_min_len(4096)
        .enumerate()
        .for_each(|(v, rec)| {
            for mc in mcs {
                let s = slot(mc.modality);
                let c = s.channels;
                let cons = &mc.value[v * c..(v + 1) * c];
                let sigma = &mc.sigma[v * c..(v + 1) * c];
                let finite = cons.iter().all(|x| x.is_finite());
                for ch in 0..c {
                    rec.0[s.first + ch] = if finite { cons[ch] } else { 0.0 };
                    rec.0[BAND + s.first + ch] = if finite {
                        outlier_band(sigma[ch], config.outlier_k, config.sigma_floor)
                    } else {
                        -1.0
                    };
                }
                rec.0[WEIGHT + s.weight] = target_weight(n_views[v], sigma, config.sigma_floor);
            }
        });
    out
}

/// The voxel facts the pass reads.
pub(super) struct VoxelCells<'a> {
    pub index: &'a [[i32; 3]],
    pub n_views: &'a [u32],
    pub heldout: &'a [bool],
    pub size: f64,
}

/// One view's targets of one modality with the counts behind them.
#[derive(Default)]
struct ViewTargets {
    list: TargetList,
    voxel_targets: usize,
    outliers: usize,
    /// Pixels that received a voxel (the merged targets to come).
    pixels: usize,
}

/// Visible pairs of one view, and how many of them cannot be targets.
#[derive(Default, Clone, Copy)]
struct ViewCounts {
    visible: usize,
    heldout: usize,
    off_grid: usize,
}

/// A worker's buffers, reused from group to group (through a pool: rayon may start a fresh
/// `map_init` state for every group): fresh ones would cost a page fault per 4 KiB, which at
/// these sizes is more than the work itself.
#[derive(Default)]
struct Scratch {
    stacks: Vec<Vec<f32>>,
    sums: Vec<Vec<f32>>,
}

/// One view of a group while the chunks go by.
struct ViewPass<'a> {
    depth: DepthView<'a>,
    to_pred: crate::grid::Affine2,
    width: usize,
    height: usize,
    stack: &'a mut Vec<f32>,
    sums: &'a mut Vec<f32>,
    counts: ViewCounts,
    out: [ViewTargets; 3],
}

/// Steps 6-9 for every view: the targets per modality (in `mcs` order), and the pair counts in
/// `summary`. Parallel over groups of views; a group walks the voxels chunk by chunk.
pub(super) fn build_targets(
    vis: &VisibilityMaps,
    p: &Predictions,
    cells: &VoxelCells,
    mcs: &[ModalityConsensus],
    config: &ConsensusConfig,
    summary: &mut Summary,
) -> Vec<Targets> {
    let recs = records(cells.n_views, mcs, config);
    let slots: Vec<Slot> = mcs.iter().map(|mc| slot(mc.modality)).collect();
    let s = vis.len();
    let threads = rayon::current_num_threads().max(1);
    // At least two groups per worker while views allow, so that the workers stay busy to the
    // end; at most MAX_GROUP views a group.
    let group = s.div_ceil(2 * threads).clamp(1, MAX_GROUP);
    let starts: Vec<usize> = (0..s).step_by(group).collect();
    let pool = std::sync::Mutex::new(Vec::<Scratch>::new());
    let per_view: Vec<(ViewCounts, [ViewTargets; 3])> = starts
        .into_par_iter()
        .map(|first| {
            let mut scratch = pool
                .lock()
                .map(|mut p| p.pop())
                .ok()
                .flatten()
                .unwrap_or_default();
            let views = first..(first + group).min(s);
            let out = group_targets(
                views,
                vis,
                p,
                cells,
                mcs,
                &slots,
                &recs,
                config,
                &mut scratch,
            );
            if let Ok(mut p) = pool.lock() {
                p.push(scratch);
            }
            out
        })
        .flatten_iter()
        .collect();
    drop(recs);
    summary.visible_pairs = per_view.iter().map(|t| t.0.visible).sum();
    summary.heldout_visible_pairs = per_view.iter().map(|t| t.0.heldout).sum();
    summary.off_grid_pairs = per_view.iter().map(|t| t.0.off_grid).sum();
    let mut out: Vec<Targets> = mcs
        .iter()
        .map(|mc| Targets {
            modality: mc.modality,
            views: Vec::with_capacity(s),
        })
        .collect();
    let mut counts: Vec<TargetCounts> = mcs.iter().map(|_| TargetCounts::default()).collect();
    for (i, (_, parts)) in per_view.into_iter().enumerate() {
        for (k, vt) in parts.into_iter().take(mcs.len()).enumerate() {
            counts[k]
                .per_view
                .insert(p.views[i].name.clone(), vt.list.len());
            counts[k].voxel_targets += vt.voxel_targets;
            counts[k].outliers += vt.outliers;
            counts[k].total += vt.list.len();
            out[k].views.push(vt.list);
        }
    }
    for (mc, c) in mcs.iter().zip(counts) {
        summary.targets.insert(mc.modality.name().to_string(), c);
    }
    out
}

/// The targets of the views `views`: chunk by chunk, each chunk's voxel centres are computed
/// once and projected into every view of the group.
#[allow(clippy::too_many_arguments)]
fn group_targets(
    views: std::ops::Range<usize>,
    vis: &VisibilityMaps,
    p: &Predictions,
    cells: &VoxelCells,
    mcs: &[ModalityConsensus],
    slots: &[Slot],
    recs: &[Record],
    config: &ConsensusConfig,
    scratch: &mut Scratch,
) -> Vec<(ViewCounts, [ViewTargets; 3])> {
    let n = views.len();
    let merge = config.targets == TargetForm::Pixel;
    scratch.stacks.resize_with(n, Vec::new);
    scratch.sums.resize_with(n, Vec::new);
    let mut passes: Vec<ViewPass> = views
        .clone()
        .zip(scratch.stacks.iter_mut().zip(scratch.sums.iter_mut()))
        .map(|(i, (stack, sums))| {
            let maps: Vec<&crate::map::Map> = mcs
                .iter()
                .map(|mc| &p.get(mc.modality).expect("present")[i])
                .collect();
            let (width, height) = (maps[0].width, maps[0].height);
            stack.clear();
            // Padding after the last pixel for the vector reads.
            stack.resize(width * height * CHANNELS + LANES - CHANNELS, 0.0);
            for (m, sl) in maps.iter().zip(slots) {
                let c = sl.channels;
                for (dst, src) in stack.chunks_exact_mut(CHANNELS).zip(m.data.chunks_exact(c)) {
                    dst[sl.first..sl.first + c].copy_from_slice(src);
                }
            }
            sums.clear();
            if merge {
                sums.resize(width * height * SUMS, 0.0);
            }
            ViewPass {
                depth: vis.view(i),
                to_pred: vis.grids[i].affine_to(&p.views[i]),
                width,
                height,
                stack,
                sums,
                counts: ViewCounts::default(),
                out: Default::default(),
            }
        })
        .collect();

    let mut centre = [vec![0f64; CHUNK], vec![0f64; CHUNK], vec![0f64; CHUNK]];
    let (mut z, mut u, mut v) = (vec![0f64; CHUNK], vec![0f64; CHUNK], vec![0f64; CHUNK]);
    for (c, index) in cells.index.chunks(CHUNK).enumerate() {
        let base = c * CHUNK;
        let m = index.len();
        for (j, idx) in index.iter().enumerate() {
            for (axis, &i) in centre.iter_mut().zip(idx) {
                axis[j] = (i as f64 + 0.5) * cells.size;
            }
        }
        let points = [&centre[0][..m], &centre[1][..m], &centre[2][..m]];
        for pass in &mut passes {
            pass.depth
                .project_run(points, &mut z[..m], &mut u[..m], &mut v[..m]);
            for j in 0..m {
                if !pass.depth.passes(z[j], u[j], v[j], config.eps) {
                    continue;
                }
                pass.counts.visible += 1;
                let vox = base + j;
                if cells.heldout[vox] {
                    pass.counts.heldout += 1;
                    continue;
                }
                pass.pair(u[j], v[j], &recs[vox], slots, merge);
            }
        }
    }

    passes
        .into_iter()
        .map(|pass| {
            let ViewPass {
                width,
                height,
                sums,
                counts,
                mut out,
                ..
            } = pass;
            if merge {
                merged_lists(sums, width, width * height, slots, &mut out);
            } else {
                for ot in &mut out {
                    let l = &mut ot.list;
                    l.pixel.shrink_to_fit();
                    l.value.shrink_to_fit();
                    l.weight.shrink_to_fit();
                    l.voxels.shrink_to_fit();
                }
            }
            (counts, out)
        })
        .collect()
}

impl ViewPass<'_> {
    /// A visible pair of a guidance voxel at grid point `(u, v)`: its prediction grid point, the
    /// view's own value there, the outlier test per modality, and the target.
    #[inline]
    fn pair(&mut self, u: f64, v: f64, rec: &Record, slots: &[Slot], merge: bool) {
        let (pu, pv) = self.to_pred.apply(u, v);
        // A prediction grid may be a crop: a voxel seen off it has no prediction to guide. On
        // the grid, the merge pixel is the one the projection rounds to.
        let Some(px) = round_to_pixel(self.width, self.height, pu, pv) else {
            self.counts.off_grid += 1;
            return;
        };
        let tap = Tap::new(self.width, self.height, pu, pv);
        let y: [f32; LANES] = read_lanes(self.stack, CHANNELS, &tap);
        let bad = outlier_channels(&y, rec.lanes(0), rec.lanes(BAND));
        let mut unused = [0.0; SUMS];
        let cell: &mut [f32; SUMS] = match merge {
            true => self.sums[px * SUMS..]
                .first_chunk_mut()
                .expect("a pixel of the sums"),
            false => &mut unused,
        };
        for (ot, sl) in self.out.iter_mut().zip(slots) {
            if bad & sl.mask != 0 {
                ot.outliers += 1;
                continue;
            }
            ot.voxel_targets += 1;
            let w = rec.0[WEIGHT + sl.weight];
            let value = &rec.0[sl.first..sl.first + sl.channels];
            if merge {
                let s = &mut cell[sl.sums..sl.sums + sl.channels + 2];
                ot.pixels += (s[sl.channels + 1] == 0.0) as usize;
                s[0] += w;
                for (acc, &x) in s[1..=sl.channels].iter_mut().zip(value) {
                    *acc += w * x;
                }
                s[sl.channels + 1] += 1.0;
            } else {
                let l = &mut ot.list;
                l.pixel.push([pu as f32, pv as f32]);
                l.value.extend_from_slice(value);
                l.weight.push(w);
                l.voxels.push(1);
            }
        }
    }
}

/// A view's merged targets from its pixel sums, every modality in one scan: the weighted mean
/// value at each pixel that received a voxel, with the summed weight and the voxel count.
fn merged_lists(
    sums: &[f32],
    width: usize,
    pixels: usize,
    slots: &[Slot],
    out: &mut [ViewTargets; 3],
) {
    for (ot, sl) in out.iter_mut().zip(slots) {
        let (n, c) = (ot.pixels, sl.channels);
        ot.list = TargetList {
            pixel: Vec::with_capacity(n),
            value: Vec::with_capacity(n * c),
            weight: Vec::with_capacity(n),
            voxels: Vec::with_capacity(n),
        };
    }
    for (px, cell) in sums[..pixels * SUMS].chunks_exact(SUMS).enumerate() {
        for (ot, sl) in out.iter_mut().zip(slots) {
            let c = sl.channels;
            let s = &cell[sl.sums..sl.sums + c + 2];
            let w = s[0];
            if s[c + 1] == 0.0 || w.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                continue;
            }
            let l = &mut ot.list;
            l.pixel.push([(px % width) as f32, (px / width) as f32]);
            l.value.extend(s[1..=c].iter().map(|x| x / w));
            l.weight.push(w);
            l.voxels.push(s[c + 1] as u32);
        }
    }
}
