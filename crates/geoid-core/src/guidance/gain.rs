//! Per-view albedo gain alignment, beyond the paper and off unless asked for
//! (`--align-gain`). A single-view predictor gets each photo's overall albedo level wrong by a
//! factor (shading taken for colour, the exposure of the photo), and with a few guided steps
//! the sampler spends its updates on that one global factor, at a cost in detail. Aligning the
//! view to the consensus by one gain per channel first leaves guidance only the local
//! disagreement: the sampler sees the view's albedo targets divided by its gain (the
//! consensus in the view's own level), and the guided albedo is multiplied by it afterwards
//! (the view in the consensus's level), which is what users stitching single-view intrinsics
//! do by hand.

use crate::consensus::robust::weighted_median;
use crate::consensus::{Consensus, TargetList};
use crate::map::Map;
use crate::predictions::{Modality, Predictions};

/// Below this many usable targets a view keeps gain 1: too few pixels to tell its level.
pub const MIN_TARGETS: usize = 16;

/// Values below this (linear albedo) say nothing about a ratio.
const FLOOR: f32 = 1e-3;

/// The gains are kept within [1 / MAX_GAIN, MAX_GAIN]: a view 4x off is a failed prediction,
/// not an exposure.
pub const MAX_GAIN: f32 = 4.0;

/// One gain per albedo channel of a view: the target-weighted median of target / prediction
/// over the view's albedo targets, the prediction read bilinearly at each target's position.
/// The median makes a few wrong targets (occlusion edges, outliers that escaped the band)
/// harmless; ratios are taken in log so that 2x and 0.5x weigh alike.
pub fn albedo_gain(albedo: &Map, targets: &TargetList) -> [f32; 3] {
    let mut gain = [1.0; 3];
    let channels = albedo.channels;
    if channels != 3 || targets.value.len() != 3 * targets.len() {
        return gain;
    }
    let mut read = [0.0f32; 3];
    let mut logs: [Vec<(f32, f32)>; 3] = Default::default();
    for (t, (&[u, v], &w)) in targets.pixel.iter().zip(&targets.weight).enumerate() {
        // Skips zero, negative and NaN weights alike.
        if w.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            continue;
        }
        albedo.bilinear(u as f64, v as f64, &mut read);
        for c in 0..3 {
            let target = targets.value[3 * t + c];
            if read[c] > FLOOR && target > FLOOR {
                logs[c].push(((target / read[c]).ln(), w));
            }
        }
    }
    for (c, l) in logs.iter_mut().enumerate() {
        if l.len() >= MIN_TARGETS {
            if let Some(m) = weighted_median(l) {
                gain[c] = m.exp().clamp(1.0 / MAX_GAIN, MAX_GAIN);
            }
        }
    }
    gain
}

/// Brings every view's albedo targets of `c` to the view's level, `albedo[i]` being the
/// unguided albedo of consensus view `i`; returns the gains, one per view (all 1 when the
/// consensus has no albedo).
pub fn align_targets(c: &mut Consensus, albedo: &[&Map]) -> Vec<[f32; 3]> {
    let mut gains = vec![[1.0; 3]; c.views.len()];
    if let Some(t) = c
        .targets
        .iter_mut()
        .find(|t| t.modality == Modality::Albedo)
    {
        for ((list, map), g) in t.views.iter_mut().zip(albedo).zip(&mut gains) {
            *g = albedo_gain(map, list);
            to_view_level(list, *g);
        }
    }
    gains
}

/// Brings the guided albedo of every view back to the consensus's level (`gains` in the
/// views' order, from [`align_targets`]).
pub fn restore(guided: &mut Predictions, gains: &[[f32; 3]]) {
    if let Some(maps) = &mut guided.maps[Modality::Albedo.index()] {
        for (m, &g) in maps.iter_mut().zip(gains) {
            to_consensus_level(m, g);
        }
    }
}

/// The targets in the view's own level: each albedo target divided by the view's gain.
pub fn to_view_level(targets: &mut TargetList, gain: [f32; 3]) {
    for px in targets.value.chunks_exact_mut(3) {
        for (x, g) in px.iter_mut().zip(gain) {
            *x /= g;
        }
    }
}

/// The guided albedo in the consensus's level: multiplied by the view's gain, kept in [0, 1]
/// (the range every predictor's albedo is decoded to).
pub fn to_consensus_level(albedo: &mut Map, gain: [f32; 3]) {
    if albedo.channels != 3 {
        return;
    }
    for px in albedo.data.chunks_exact_mut(3) {
        for (x, g) in px.iter_mut().zip(gain) {
            *x = (*x * g).clamp(0.0, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn targets(n: usize, value: [f32; 3], weight: f32) -> TargetList {
        TargetList {
            pixel: (0..n)
                .map(|i| [(i % 4) as f32, (i / 4 % 4) as f32])
                .collect(),
            value: (0..n).flat_map(|_| value).collect(),
            weight: vec![weight; n],
            voxels: vec![1; n],
        }
    }

    #[test]
    fn gain_is_the_weighted_median_ratio_per_channel() {
        // A 4x4 view of albedo (0.2, 0.4, 0.5); 16 targets at (0.3, 0.2, 0.5) with weight 1 and
        // 15 wrong ones at (0.9, 0.9, 0.9) with weight 0.5: half the total weight is 11.75, and
        // the 16 right ratios (1.5, 0.5, 1) carry 16 of the 23.5 in every channel, so the
        // median is theirs.
        let albedo = Map {
            width: 4,
            height: 4,
            channels: 3,
            data: (0..16).flat_map(|_| [0.2f32, 0.4, 0.5]).collect(),
        };
        let mut t = targets(16, [0.3, 0.2, 0.5], 1.0);
        let wrong = targets(15, [0.9, 0.9, 0.9], 0.5);
        t.pixel.extend(wrong.pixel);
        t.value.extend(wrong.value);
        t.weight.extend(wrong.weight);
        let g = albedo_gain(&albedo, &t);
        for (got, want) in g.iter().zip([1.5f32, 0.5, 1.0]) {
            assert!((got - want).abs() < 1e-5, "{g:?}");
        }
    }

    #[test]
    fn too_few_targets_dark_pixels_and_extreme_ratios() {
        let dark = Map {
            width: 4,
            height: 4,
            channels: 3,
            data: (0..16).flat_map(|_| [0.0005f32, 0.01, 0.1]).collect(),
        };
        // 15 targets: below MIN_TARGETS, gain 1 in every channel.
        assert_eq!(
            albedo_gain(&dark, &targets(15, [0.5, 0.5, 0.5], 1.0)),
            [1.0; 3]
        );
        // 16: red reads below the floor (gain 1), green 0.5 / 0.01 = 50 is clamped to 4,
        // blue 0.5 / 0.1 = 5 too.
        assert_eq!(
            albedo_gain(&dark, &targets(16, [0.5, 0.5, 0.5], 1.0)),
            [1.0, MAX_GAIN, MAX_GAIN]
        );
        // Zero-weight targets do not count.
        assert_eq!(
            albedo_gain(&dark, &targets(16, [0.5, 0.5, 0.5], 0.0)),
            [1.0; 3]
        );
    }

    #[test]
    fn levels_divide_targets_and_multiply_the_guided_map() {
        let mut t = targets(2, [0.3, 0.2, 0.5], 1.0);
        to_view_level(&mut t, [1.5, 0.5, 1.0]);
        for (got, want) in t.value.iter().zip([0.2f32, 0.4, 0.5, 0.2, 0.4, 0.5]) {
            assert!((got - want).abs() < 1e-6);
        }
        let mut m = Map {
            width: 2,
            height: 1,
            channels: 3,
            data: vec![0.2, 0.4, 0.5, 0.8, 0.1, 0.0].into(),
        };
        to_consensus_level(&mut m, [1.5, 0.5, 1.0]);
        // 0.8 x 1.5 = 1.2 is kept at 1.
        for (got, want) in m.data.iter().zip([0.3f32, 0.2, 0.5, 1.0, 0.05, 0.0]) {
            assert!((got - want).abs() < 1e-6, "{:?}", m.data);
        }
    }
}
