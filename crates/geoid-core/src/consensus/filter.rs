//! Step 1: the points that take part (finite, on the image, confident enough).

use rayon::prelude::*;

use super::voxels::Observations;
use super::{confidence, ConsensusConfig, Summary};
use crate::error::Result;
use crate::geometry::Geometry;

/// Step 1: drop non-finite points and points on padding, then apply the confidence filter.
/// Two passes over the views (count, then fill in place) so that no per-view copy of the
/// observations is ever concatenated.
pub(super) fn filter_points(
    g: &Geometry,
    config: &ConsensusConfig,
    summary: &mut Summary,
) -> Result<Observations> {
    let n = g.pixels_per_view();
    let w = g.width;
    let valid = |view: usize, px: usize| -> Option<usize> {
        let i = view * n + px;
        let p = &g.world_points[3 * i..3 * i + 3];
        if !(p.iter().all(|x| x.is_finite()) && g.world_points_conf[i].is_finite()) {
            return None;
        }
        Some(i)
    };
    // Whether a grid pixel lies on the original image is one test per column and one per row
    // (the grid map is per axis), so it is decided once per column and row of each view rather
    // than with two divisions per pixel; 0 lies inside on the other axis of any image.
    let on_image: Vec<(Vec<bool>, Vec<bool>)> = g
        .views
        .iter()
        .map(|grid| {
            let cols = (0..w)
                .map(|x| grid.image_contains(grid.to_image(x as f64, 0.0).0, 0.0))
                .collect();
            let rows = (0..g.height)
                .map(|y| grid.image_contains(0.0, grid.to_image(0.0, y as f64).1))
                .collect();
            (cols, rows)
        })
        .collect();
    // Every pixel of `view` with whether it lies on the original image, row by row (the
    // division a pixel number would need per point cost more than the tests themselves).
    let pixels = |view: usize| {
        let (cols, rows) = &on_image[view];
        rows.iter()
            .flat_map(move |&row| cols.iter().map(move |&col| row && col))
            .enumerate()
    };
    // Pass 1: the candidate confidences (for the quantile) and the drop counts.
    let parts: Vec<(Vec<f32>, usize, usize)> = (0..g.num_views())
        .into_par_iter()
        .map(|view| {
            let mut conf = Vec::with_capacity(n);
            let (mut nonfinite, mut outside) = (0, 0);
            for (px, inside) in pixels(view) {
                match valid(view, px) {
                    None => nonfinite += 1,
                    Some(_) if !inside => outside += 1,
                    Some(i) => conf.push(g.world_points_conf[i]),
                }
            }
            (conf, nonfinite, outside)
        })
        .collect();
    summary.points_nonfinite = parts.iter().map(|p| p.1).sum();
    summary.points_outside_image = parts.iter().map(|p| p.2).sum();
    if summary.points_nonfinite > 0 {
        tracing::warn!(
            "{} points with NaN or infinite values were dropped",
            summary.points_nonfinite
        );
    }
    let thr = {
        let all: Vec<&[f32]> = parts.iter().map(|p| p.0.as_slice()).collect();
        confidence::threshold(config.conf_mode, config.tau_c, &all)?
    };
    summary.confidence_threshold = thr as f64;
    let counts: Vec<usize> = parts
        .par_iter()
        .map(|p| p.0.iter().filter(|&&c| c >= thr).count())
        .collect();
    drop(parts);
    let total: usize = counts.iter().sum();
    summary.points_kept = total;
    // Pass 2: fill each view's slice of the output in parallel.
    let mut obs = Observations {
        pos: vec![[0.0; 3]; total],
        view: vec![0; total],
        pixel: vec![0; total],
        conf: vec![0.0; total],
    };
    {
        let mut slices = Vec::with_capacity(counts.len());
        let (mut pos, mut view, mut pixel, mut conf) = (
            obs.pos.as_mut_slice(),
            obs.view.as_mut_slice(),
            obs.pixel.as_mut_slice(),
            obs.conf.as_mut_slice(),
        );
        for &c in &counts {
            let (a, b) = pos.split_at_mut(c);
            let (e, f) = view.split_at_mut(c);
            let (h, i) = pixel.split_at_mut(c);
            let (k, l) = conf.split_at_mut(c);
            slices.push((a, e, h, k));
            (pos, view, pixel, conf) = (b, f, i, l);
        }
        slices
            .into_par_iter()
            .enumerate()
            .for_each(|(v, (pos, view, pixel, conf))| {
                let mut k = 0;
                for (px, inside) in pixels(v) {
                    let Some(i) = valid(v, px) else { continue };
                    let c = g.world_points_conf[i];
                    if c >= thr && inside {
                        pos[k] = [
                            g.world_points[3 * i],
                            g.world_points[3 * i + 1],
                            g.world_points[3 * i + 2],
                        ];
                        view[k] = v as u32;
                        pixel[k] = px as u32;
                        conf[k] = c;
                        k += 1;
                    }
                }
            });
    }
    Ok(obs)
}
