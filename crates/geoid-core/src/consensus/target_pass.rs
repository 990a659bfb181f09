//! Steps 6-9 of phase 2 as one pass: eq. 2 for every voxel in every view; for the visible pairs
//! of guidance (not held-out) voxels, the view's own initial value at the projected centre, the
//! outlier test, the weight, and the target (merged per pixel or one per voxel).
//!
//! This is the term that grows with views squared (363 M visible pairs at 128 views), and its
//! time is mostly waiting on reads of the view's maps (depth, predictions, merge sums) at the
//! projected pixels. So a view walks the voxels in chunks, and each chunk goes through phases
//! that each run over the whole chunk (projection, eq. 2, the view's own values and the outlier
//! tests, the targets): within a phase the reads are independent of each other and their cache
//! misses overlap. The projection is a branch-free loop the compiler vectorises, and every
//! number sits at a fixed place (five channels: albedo, roughness, metallicity), so the per-pair
//! work has no per-modality indirection. (Walking a chunk through a group of views at once, so
//! that each chunk is read from memory once per group, measured no faster and held the group's
//! buffers: 230 MB more at 128 views.)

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
/// Voxels per chunk: the phases' buffers stay in the core's first-level caches.
const CHUNK: usize = 1024;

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

/// The slots of albedo, roughness and metallicity, in [`Modality::ALL`] order: constants, so
/// that the per-pair loop over modalities unrolls with every offset known.
const SLOTS: [Slot; 3] = [slot(0, 3, 0, 0), slot(3, 1, 5, 1), slot(4, 1, 8, 2)];

const fn slot(first: usize, channels: usize, sums: usize, weight: usize) -> Slot {
    Slot {
        first,
        channels,
        sums,
        weight,
        mask: ((1 << channels) - 1) << first,
    }
}

/// A modality's place in [`SLOTS`].
fn slot_of(m: Modality) -> usize {
    match m {
        Modality::Albedo => 0,
        Modality::Roughness => 1,
        Modality::Metallic => 2,
    }
}

/// Lanes of the vector reads: the five channels and three lanes to ignore.
const LANES: usize = 8;

/// A voxel's consensus (floats 0..5), outlier band (5..10) and per-modality target weight
/// (10..13). The consensus and the band are read as `LANES`-wide vectors from their first
/// float; the lanes past the fifth are the next field's and are ignored. A voxel whose consensus
/// is not finite gets a negative band, so every view is an outlier there.
#[derive(Clone, Copy, Default)]
struct Record([f32; 13]);

const BAND: usize = CHANNELS;
const WEIGHT: usize = 2 * CHANNELS;

impl Record {
    fn lanes(&self, at: usize) -> &[f32; LANES] {
        self.0[at..]
            .first_chunk()
            .expect("a record holds both fields' lanes")
    }
}

fn records(n_views: &[u32], mcs: &[ModalityConsensus], config: &ConsensusConfig) -> Vec<Record> {
    let mut out = vec![Record::default(); n_views.len()];
    out.par_iter_mut()
        .with_min_len(4096)
        .enumerate()
        .for_each(|(v, rec)| {
            for mc in mcs {
                let s = SLOTS[slot_of(mc.modality)];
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

/// A worker's buffers, reused from view to view (through a pool: rayon may start a fresh
/// `map_init` state for every view): fresh ones would cost a page fault per 4 KiB, which at
/// these sizes is more than the work itself.
#[derive(Default)]
struct Scratch {
    stack: Vec<f32>,
    sums: Vec<f32>,
    centre: [Vec<f64>; 3],
    run: Run,
}

/// One view while the chunks go by.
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
/// `summary`. Parallel over views; a view walks the voxels chunk by chunk.
pub(super) fn build_targets(
    vis: &VisibilityMaps,
    p: &Predictions,
    cells: &VoxelCells,
    mcs: &[ModalityConsensus],
    config: &ConsensusConfig,
    summary: &mut Summary,
) -> Vec<Targets> {
    let recs = records(cells.n_views, mcs, config);
    let mut present = [false; 3];
    for mc in mcs {
        present[slot_of(mc.modality)] = true;
    }
    let s = vis.len();
    let inputs = PassInputs {
        vis,
        p,
        cells,
        mcs,
        present,
        recs: &recs,
        config,
    };
    let pool = std::sync::Mutex::new(Vec::<Scratch>::new());
    let per_view: Vec<(ViewCounts, [ViewTargets; 3])> = (0..s)
        .into_par_iter()
        .map(|i| {
            let mut scratch = pool
                .lock()
                .map(|mut p| p.pop())
                .ok()
                .flatten()
                .unwrap_or_default();
            let out = view_targets(i, &inputs, &mut scratch);
            if let Ok(mut p) = pool.lock() {
                p.push(scratch);
            }
            out
        })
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
        let mut parts = parts.map(Some);
        for (k, mc) in mcs.iter().enumerate() {
            let vt = parts[slot_of(mc.modality)].take().unwrap_or_default();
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

/// What every view's pass reads.
struct PassInputs<'a> {
    vis: &'a VisibilityMaps,
    p: &'a Predictions,
    cells: &'a VoxelCells<'a>,
    mcs: &'a [ModalityConsensus],
    present: [bool; 3],
    recs: &'a [Record],
    config: &'a ConsensusConfig,
}

/// The targets of view `i`, chunk by chunk: compiled twice, for the x86-64 baseline and for
/// AVX2, and run as the CPU allows (the one binary runs anywhere). The pass is vector code
/// throughout (projections four f64 lanes wide, the eight-lane reads of a view's stacked
/// channels in one register), and with AVX2 it takes a third less time at 128 views (12.3-13.1 s
/// -> 8.4-9.5 s on the 2-core development machine, docs/bench/consensus.md). The same
/// operations in the same order either way - Rust never fuses a multiply and an add on its
/// own - so the same bits.
fn view_targets(
    i: usize,
    inputs: &PassInputs,
    scratch: &mut Scratch,
) -> (ViewCounts, [ViewTargets; 3]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && !portable_only() {
        // SAFETY: the CPU has AVX2, checked just above: all that the function requires.
        return unsafe { view_targets_avx2(i, inputs, scratch) };
    }
    view_targets_in(i, inputs, scratch)
}

/// Whether a test asks for the baseline form on a CPU that has AVX2.
#[cfg(all(target_arch = "x86_64", not(test)))]
#[inline(always)]
fn portable_only() -> bool {
    false
}
#[cfg(all(target_arch = "x86_64", test))]
use tests::portable_only;

/// [`view_targets_in`] compiled for AVX2 (its callees are inlined into it, so they are too).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn view_targets_avx2(
    i: usize,
    inputs: &PassInputs,
    scratch: &mut Scratch,
) -> (ViewCounts, [ViewTargets; 3]) {
    view_targets_in(i, inputs, scratch)
}

/// The pass over one view, inlined into each compiled form of [`view_targets`].
#[inline(always)]
fn view_targets_in(
    i: usize,
    inputs: &PassInputs,
    scratch: &mut Scratch,
) -> (ViewCounts, [ViewTargets; 3]) {
    let PassInputs {
        vis,
        p,
        cells,
        mcs,
        present,
        recs,
        config,
    } = *inputs;
    let merge = config.targets == TargetForm::Pixel;
    let Scratch {
        stack,
        sums,
        centre,
        run,
    } = scratch;
    let maps: Vec<&crate::map::Map> = mcs
        .iter()
        .map(|mc| &p.get(mc.modality).expect("present")[i])
        .collect();
    let (width, height) = (maps[0].width, maps[0].height);
    stack.clear();
    // Padding after the last pixel for the vector reads.
    stack.resize(width * height * CHANNELS + LANES - CHANNELS, 0.0);
    for (m, mc) in maps.iter().zip(mcs) {
        let sl = SLOTS[slot_of(mc.modality)];
        let pixels = stack.chunks_exact_mut(CHANNELS);
        // Fixed-size copies per pixel: with the channel count only known at run time each was
        // a call to memcpy, 600 K of them per view.
        match sl.channels {
            3 => {
                for (dst, src) in pixels.zip(m.data.as_chunks::<3>().0) {
                    dst[sl.first..sl.first + 3].copy_from_slice(src);
                }
            }
            _ => {
                for (dst, &src) in pixels.zip(m.data.iter()) {
                    dst[sl.first] = src;
                }
            }
        }
    }
    sums.clear();
    if merge {
        sums.resize(width * height * SUMS, 0.0);
    }
    let mut pass = ViewPass {
        depth: vis.view(i),
        to_pred: vis.grids[i].affine_to(&p.views[i]),
        width,
        height,
        stack,
        sums,
        counts: ViewCounts::default(),
        out: Default::default(),
    };
    for axis in centre.iter_mut() {
        axis.resize(CHUNK, 0.0);
    }
    for (c, index) in cells.index.chunks(CHUNK).enumerate() {
        let m = index.len();
        // Axis by axis: one loop per axis vectorises, where one over the voxels writing all
        // three axes did not.
        for (k, axis) in centre.iter_mut().enumerate() {
            for (c, idx) in axis[..m].iter_mut().zip(index) {
                *c = (idx[k] as f64 + 0.5) * cells.size;
            }
        }
        let points = [&centre[0][..m], &centre[1][..m], &centre[2][..m]];
        pass.chunk(points, c * CHUNK, cells.heldout, recs, present, config, run);
    }
    let ViewPass {
        sums,
        counts,
        mut out,
        ..
    } = pass;
    if merge {
        merged_lists(sums, width, width * height, present, &mut out);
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
}

/// A worker's buffers for one chunk in one view, each of the chunk's length.
struct Run {
    z: Vec<f64>,
    u: Vec<f64>,
    v: Vec<f64>,
    pixel: Vec<u32>,
    visible: Vec<u32>,
    hits: Vec<Hit>,
}

impl Default for Run {
    fn default() -> Self {
        Run {
            z: vec![0.0; CHUNK],
            u: vec![0.0; CHUNK],
            v: vec![0.0; CHUNK],
            pixel: vec![0; CHUNK],
            visible: vec![0; CHUNK],
            hits: Vec::with_capacity(CHUNK),
        }
    }
}

/// A visible pair of a guidance voxel on the prediction grid: the pixel it rounds to, the
/// voxel, the channels in which the view's value is an outlier, and the grid point.
#[derive(Clone, Copy)]
struct Hit {
    pixel: u32,
    voxel: u32,
    outside: u32,
    at: [f32; 2],
}

impl ViewPass<'_> {
    /// One chunk of voxels (centres `points`, the first numbered `base`) in this view, in
    /// phases that each run over the whole chunk: projection, eq. 2, the view's own values and
    /// the outlier tests, then the targets. Each phase's memory reads are independent of each
    /// other, so their cache misses overlap.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn chunk(
        &mut self,
        points: [&[f64]; 3],
        base: usize,
        heldout: &[bool],
        recs: &[Record],
        present: [bool; 3],
        config: &ConsensusConfig,
        run: &mut Run,
    ) {
        let m = points[0].len();
        let (z, u, v) = (&mut run.z[..m], &mut run.u[..m], &mut run.v[..m]);
        self.depth.project_run(points, z, u, v);
        let count = self
            .depth
            .passes_run((z, u, v), config.eps, &mut run.pixel, &mut run.visible);
        self.counts.visible += count;
        let merge = config.targets == TargetForm::Pixel;
        run.hits.clear();
        for &j in &run.visible[..count] {
            let j = j as usize;
            let voxel = base + j;
            if heldout[voxel] {
                self.counts.heldout += 1;
                continue;
            }
            let (pu, pv) = self.to_pred.apply(u[j], v[j]);
            // A prediction grid may be a crop: a voxel seen off it has no prediction to guide.
            let Some(pixel) = round_to_pixel(self.width, self.height, pu, pv) else {
                self.counts.off_grid += 1;
                continue;
            };
            let rec = &recs[voxel];
            let tap = Tap::new(self.width, self.height, pu, pv);
            let y: [f32; LANES] = read_lanes(self.stack, CHANNELS, &tap);
            run.hits.push(Hit {
                pixel: pixel as u32,
                voxel: voxel as u32,
                outside: outlier_channels(&y, rec.lanes(0), rec.lanes(BAND)),
                at: [pu as f32, pv as f32],
            });
        }
        for hit in &run.hits {
            self.target(hit, &recs[hit.voxel as usize], present, merge);
        }
    }

    /// The targets of one hit, per modality: none where it is an outlier, else its consensus
    /// and weight, into the pixel's sums or as a target of its own.
    #[inline(always)]
    fn target(&mut self, hit: &Hit, rec: &Record, present: [bool; 3], merge: bool) {
        let mut unused = [0.0; SUMS];
        let cell: &mut [f32; SUMS] = match merge {
            true => self.sums[hit.pixel as usize * SUMS..]
                .first_chunk_mut()
                .expect("a pixel of the sums"),
            false => &mut unused,
        };
        for (k, (ot, sl)) in self.out.iter_mut().zip(&SLOTS).enumerate() {
            if !present[k] {
                continue;
            }
            if hit.outside & sl.mask != 0 {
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
                l.pixel.push(hit.at);
                l.value.extend_from_slice(value);
                l.weight.push(w);
                l.voxels.push(1);
            }
        }
    }
}

/// A view's merged targets from its pixel sums, every modality in one scan: the weighted mean
/// value at each pixel that received a voxel, with the summed weight and the voxel count.
#[inline(always)]
fn merged_lists(
    sums: &[f32],
    width: usize,
    pixels: usize,
    present: [bool; 3],
    out: &mut [ViewTargets; 3],
) {
    for (ot, sl) in out.iter_mut().zip(&SLOTS) {
        let (n, c) = (ot.pixels, sl.channels);
        ot.list = TargetList {
            pixel: Vec::with_capacity(n),
            value: Vec::with_capacity(n * c),
            weight: Vec::with_capacity(n),
            voxels: Vec::with_capacity(n),
        };
    }
    // Row by row: a pixel's (x, y) from its number would be an integer division per target.
    let rows = sums[..pixels * SUMS].chunks_exact(width * SUMS);
    for (y, row) in rows.enumerate() {
        for (x, cell) in row.chunks_exact(SUMS).enumerate() {
            for (k, (ot, sl)) in out.iter_mut().zip(&SLOTS).enumerate() {
                if !present[k] {
                    continue;
                }
                let c = sl.channels;
                let s = &cell[sl.sums..sl.sums + c + 2];
                let w = s[0];
                if s[c + 1] == 0.0 || w.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                    continue;
                }
                let l = &mut ot.list;
                l.pixel.push([x as f32, y as f32]);
                l.value.extend(s[1..=c].iter().map(|v| v / w));
                l.weight.push(w);
                l.voxels.push(s[c + 1] as u32);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::cell::Cell;

    use super::TargetForm;
    use crate::consensus::{run, ConsensusConfig};
    use crate::synthetic::{generate, SyntheticConfig};

    thread_local! {
        /// Set by a test to run the baseline form of the pass on a CPU with AVX2 (rayon's
        /// workers read their own copy, so the test runs its pass on one thread).
        static PORTABLE: Cell<bool> = const { Cell::new(false) };
    }

    #[cfg(target_arch = "x86_64")]
    pub(super) fn portable_only() -> bool {
        PORTABLE.with(Cell::get)
    }

    /// The AVX2 form against the baseline, every target bit for bit, in both target forms (on
    /// a CPU without AVX2 both runs are the baseline's).
    #[test]
    fn both_compiled_forms_give_the_same_bits() {
        let scene = generate(&SyntheticConfig {
            views: 5,
            width: 96,
            height: 72,
            pred_width: 90,
            pred_height: 70,
            ..Default::default()
        });
        for targets in [TargetForm::Pixel, TargetForm::Voxel] {
            let config = ConsensusConfig {
                targets,
                ..Default::default()
            };
            let one_thread = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .expect("a thread pool");
            let mut runs = [false, true].map(|portable| {
                one_thread.install(|| {
                    PORTABLE.with(|p| p.set(portable));
                    run(scene.geometry.clone(), &scene.predictions, &config).expect("a valid scene")
                })
            });
            for r in &mut runs {
                r.summary.seconds = Default::default();
            }
            let [fast, portable] = runs;
            assert!(
                portable.summary.visible_pairs > 10_000,
                "{:?}",
                portable.summary
            );
            assert_eq!(fast.summary, portable.summary, "{targets:?}");
            for (a, b) in fast.targets.iter().zip(&portable.targets) {
                for (x, y) in a.views.iter().zip(&b.views) {
                    assert!(!x.is_empty());
                    assert_eq!(x.pixel, y.pixel, "{targets:?}");
                    assert_eq!(x.weight, y.weight, "{targets:?}");
                    assert_eq!(x.voxels, y.voxels, "{targets:?}");
                    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&x.value), bits(&y.value), "{targets:?}");
                }
            }
        }
    }
}
