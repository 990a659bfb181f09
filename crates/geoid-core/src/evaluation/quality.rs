//! Quality against ground truth: albedo PSNR and SSIM, roughness and metallicity RMSE.
//!
//! Predictions and ground truth usually live on different grids (a predictor's 512 px square,
//! the renderer's full image), so every prediction map is resampled onto its ground-truth map's
//! grid through the two views' [`ViewGrid`]s (bilinear, border-replicated) and compared there:
//! the ground truth defines where and how densely a view is scored, and a predictor gains nothing
//! from its own resolution.
//!
//! A ground-truth pixel is scored only if its centre lies on the original image (padding bands of
//! a padded grid have no truth) and its values are finite: NaN is how ground truth says "no
//! truth here" (background, holes). Values on both sides are clamped to `[0, 1]` first, in linear
//! space, since that is the range every modality is defined on and a predictor's overshoot is
//! not worse than the nearest valid value; a NaN prediction counts as 0, the worst guess for
//! most pixels rather than a hole that would hide it.
//!
//! Every metric is computed per view and then averaged over views (not pooled over pixels), so
//! each view weighs the same whatever its resolution or the size of its valid area.

use rayon::prelude::*;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::grid::ViewGrid;
use crate::map::Map;
use crate::predictions::{Modality, Predictions};

/// The PSNR reported for a perfect match. The MSE is floored at `1e-10` so that a perfect view
/// gives a finite number, which JSON can carry (it writes infinity as `null`, the same as "no
/// value"), and which averages with other views instead of making the mean infinite.
pub const PSNR_MAX_DB: f64 = 100.0;

/// SSIM constants of Wang et al. 2004 for data range 1: `(K1 L)^2`, `(K2 L)^2`.
const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;
/// Gaussian window: 11 taps (radius 5), sigma 1.5.
const RADIUS: usize = 5;
const WIN: usize = 2 * RADIUS + 1;
const SIGMA: f64 = 1.5;
/// Output rows per parallel SSIM task: large enough that the 10 extra rows each band filters
/// horizontally are a small overhead, small enough to spread a 512 px image over many cores.
const BAND: usize = 32;

/// The scores of one view. `None` where a modality is missing on either side or the view has no
/// scorable pixel (for SSIM: no 11x11 window of valid pixels).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ViewQuality {
    /// The view's name.
    pub name: String,
    /// Albedo PSNR in dB over all valid pixels and channels.
    pub albedo_psnr: Option<f64>,
    /// Albedo SSIM, mean over valid window positions and channels.
    pub albedo_ssim: Option<f64>,
    /// Roughness RMSE over valid pixels.
    pub roughness_rmse: Option<f64>,
    /// Metallicity RMSE over valid pixels.
    pub metallic_rmse: Option<f64>,
}

/// Scores over all views: each the mean of the per-view values that exist.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Quality {
    /// Mean albedo PSNR (dB), at most [`PSNR_MAX_DB`].
    pub albedo_psnr: Option<f64>,
    /// Mean albedo SSIM.
    pub albedo_ssim: Option<f64>,
    /// Mean roughness RMSE.
    pub roughness_rmse: Option<f64>,
    /// Mean metallicity RMSE.
    pub metallic_rmse: Option<f64>,
    /// Views compared.
    pub views: usize,
    /// The same scores per view, in view order.
    pub per_view: Vec<ViewQuality>,
}

/// Scores `pred` against `gt`. Both must list the same views in the same order (match both to
/// the geometry with [`Predictions::matched_to`] first), each view's grids relating to the same
/// original image.
pub fn quality(pred: &Predictions, gt: &Predictions) -> Result<Quality> {
    if pred.views.len() != gt.views.len() {
        return Err(Error::input(format!(
            "quality: {} predicted views but {} ground-truth views; match both to the same geometry first",
            pred.views.len(),
            gt.views.len()
        )));
    }
    for (p, g) in pred.views.iter().zip(&gt.views) {
        if p.name != g.name {
            return Err(Error::input(format!(
                "quality: predicted view `{}` faces ground-truth view `{}`; match both to the same geometry first",
                p.name, g.name
            )));
        }
        if (p.image_width, p.image_height) != (g.image_width, g.image_height) {
            return Err(Error::input(format!(
                "quality: view `{}` comes from a {}x{} image in the predictions but a {}x{} image in the ground truth",
                p.name, p.image_width, p.image_height, g.image_width, g.image_height
            )));
        }
    }
    let pair = |m: Modality| -> Result<Option<(&[Map], &[Map])>> {
        let (Some(p), Some(g)) = (pred.get(m), gt.get(m)) else {
            return Ok(None);
        };
        if p.len() != pred.views.len() || g.len() != gt.views.len() {
            return Err(Error::input(format!(
                "quality: {} has {} predicted and {} ground-truth maps for {} views",
                m.name(),
                p.len(),
                g.len(),
                gt.views.len()
            )));
        }
        Ok(Some((p, g)))
    };
    let albedo = pair(Modality::Albedo)?;
    let roughness = pair(Modality::Roughness)?;
    let metallic = pair(Modality::Metallic)?;

    let mut per_view = Vec::with_capacity(pred.views.len());
    for (i, (pv, gv)) in pred.views.iter().zip(&gt.views).enumerate() {
        let on_gt = |maps: Option<(&[Map], &[Map])>, m: Modality| -> Result<Option<Resampled>> {
            maps.map(|(p, g)| resample(&p[i], pv, &g[i], gv, m))
                .transpose()
        };
        let a = on_gt(albedo, Modality::Albedo)?;
        let r = on_gt(roughness, Modality::Roughness)?;
        let m = on_gt(metallic, Modality::Metallic)?;
        let albedo_psnr = a.as_ref().and_then(mse).map(psnr);
        let albedo_ssim = a.as_ref().and_then(ssim);
        if albedo_psnr.is_some() && albedo_ssim.is_none() {
            tracing::warn!(
                "view `{}`: no 11x11 window of valid albedo pixels; SSIM not scored for this view",
                gv.name
            );
        }
        per_view.push(ViewQuality {
            name: gv.name.clone(),
            albedo_psnr,
            albedo_ssim,
            roughness_rmse: r.as_ref().and_then(mse).map(f64::sqrt),
            metallic_rmse: m.as_ref().and_then(mse).map(f64::sqrt),
        });
    }
    let mean = |f: fn(&ViewQuality) -> Option<f64>| {
        let values: Vec<f64> = per_view.iter().filter_map(f).collect();
        (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
    };
    Ok(Quality {
        albedo_psnr: mean(|v| v.albedo_psnr),
        albedo_ssim: mean(|v| v.albedo_ssim),
        roughness_rmse: mean(|v| v.roughness_rmse),
        metallic_rmse: mean(|v| v.metallic_rmse),
        views: per_view.len(),
        per_view,
    })
}

/// A prediction resampled onto a ground-truth grid, both clamped to `[0, 1]`.
struct Resampled {
    width: usize,
    height: usize,
    channels: usize,
    pred: Vec<f32>,
    gt: Vec<f32>,
    /// Per pixel: on the original image and finite in every ground-truth channel.
    valid: Vec<bool>,
}

fn clamp01(v: f32) -> f32 {
    if v.is_nan() {
        0.0
    } else {
        v.clamp(0.0, 1.0)
    }
}

/// Samples `pred` (on `pred_view`'s grid) at every pixel centre of `gt` (on `gt_view`'s grid).
fn resample(
    pred: &Map,
    pred_view: &ViewGrid,
    gt: &Map,
    gt_view: &ViewGrid,
    m: Modality,
) -> Result<Resampled> {
    let c = gt.channels;
    let well_formed =
        |x: &Map| x.width > 0 && x.height > 0 && x.data.len() == x.width * x.height * x.channels;
    if pred.channels != c || !well_formed(pred) || !well_formed(gt) {
        return Err(Error::input(format!(
            "quality: view `{}`: {} maps are {}x{}x{} (prediction) and {}x{}x{} (ground truth); \
             both need the same channel count and matching data",
            gt_view.name,
            m.name(),
            pred.width,
            pred.height,
            pred.channels,
            gt.width,
            gt.height,
            c
        )));
    }
    let (w, h) = (gt.width, gt.height);
    let mut out = vec![0f32; w * h * c];
    let mut valid = vec![false; w * h];
    let nan_predictions: usize = out
        .par_chunks_mut(w * c)
        .zip(valid.par_chunks_mut(w))
        .enumerate()
        .map(|(y, (row, ok_row))| {
            let mut nans = 0;
            for x in 0..w {
                let (iu, iv) = gt_view.to_image(x as f64, y as f64);
                let g = gt.pixel(x, y);
                if !gt_view.image_contains(iu, iv) || !g.iter().all(|v| v.is_finite()) {
                    continue;
                }
                ok_row[x] = true;
                let (pu, pv) = pred_view.from_image(iu, iv);
                let px = &mut row[x * c..(x + 1) * c];
                pred.bilinear(pu, pv, px);
                for v in px.iter_mut() {
                    nans += usize::from(v.is_nan());
                    *v = clamp01(*v);
                }
            }
            nans
        })
        .sum();
    if nan_predictions > 0 {
        tracing::warn!(
            "view `{}`: {nan_predictions} {} prediction value(s) are NaN where ground truth exists; scored as 0",
            gt_view.name,
            m.name()
        );
    }
    Ok(Resampled {
        width: w,
        height: h,
        channels: c,
        pred: out,
        gt: gt.data.iter().map(|&v| clamp01(v)).collect(),
        valid,
    })
}

/// Mean squared error over valid pixels and all channels; `None` without a valid pixel.
fn mse(r: &Resampled) -> Option<f64> {
    let c = r.channels;
    let (sum, n) =
        r.valid
            .iter()
            .enumerate()
            .filter(|(_, ok)| **ok)
            .fold((0f64, 0usize), |(s, n), (i, _)| {
                let e: f64 = (0..c)
                    .map(|k| {
                        let d = r.pred[i * c + k] as f64 - r.gt[i * c + k] as f64;
                        d * d
                    })
                    .sum();
                (s + e, n + c)
            });
    (n > 0).then(|| sum / n as f64)
}

/// PSNR in dB for data range 1, capped at [`PSNR_MAX_DB`].
fn psnr(mse: f64) -> f64 {
    10.0 * (1.0 / mse.max(1e-10)).log10()
}

/// SSIM averaged over channels; `None` when no window of valid pixels fits.
fn ssim(r: &Resampled) -> Option<f64> {
    let c = r.channels;
    let plane =
        |data: &[f32], k: usize| -> Vec<f32> { data.iter().skip(k).step_by(c).copied().collect() };
    let per_channel: Vec<f64> = (0..c)
        .filter_map(|k| {
            ssim_plane(
                &plane(&r.pred, k),
                &plane(&r.gt, k),
                &r.valid,
                r.width,
                r.height,
            )
        })
        .collect();
    (per_channel.len() == c && c > 0).then(|| per_channel.iter().sum::<f64>() / c as f64)
}

/// The normalised 1-D Gaussian taps; the 2-D window is their outer product.
fn gaussian_taps() -> [f64; WIN] {
    let mut t = [0f64; WIN];
    for (i, v) in t.iter_mut().enumerate() {
        let d = i as f64 - RADIUS as f64;
        *v = (-d * d / (2.0 * SIGMA * SIGMA)).exp();
    }
    let sum: f64 = t.iter().sum();
    t.iter_mut().for_each(|v| *v /= sum);
    t
}

/// Mean SSIM of one channel over the window positions that lie wholly on the image ('valid'
/// convolution, as in the usual crop of the filtered maps) and cover only valid pixels.
///
/// Separable: the five local moments are filtered along rows, then along columns, in bands of
/// [`BAND`] output rows so that memory stays a few rows wide whatever the image size.
fn ssim_plane(x: &[f32], y: &[f32], valid: &[bool], w: usize, h: usize) -> Option<f64> {
    if w < WIN || h < WIN {
        return None;
    }
    let taps = gaussian_taps();
    // Summed-area table of invalid pixels: a window is usable iff its count is 0.
    let mut bad = vec![0u32; (w + 1) * (h + 1)];
    for yy in 0..h {
        let mut run = 0u32;
        for xx in 0..w {
            run += u32::from(!valid[yy * w + xx]);
            bad[(yy + 1) * (w + 1) + xx + 1] = bad[yy * (w + 1) + xx + 1] + run;
        }
    }
    let window_ok = |ox: usize, oy: usize| {
        let at = |xx: usize, yy: usize| bad[yy * (w + 1) + xx];
        at(ox + WIN, oy + WIN) + at(ox, oy) == at(ox, oy + WIN) + at(ox + WIN, oy)
    };
    let (ow, oh) = (w - WIN + 1, h - WIN + 1);
    let bands: Vec<(f64, usize)> = (0..oh.div_ceil(BAND))
        .into_par_iter()
        .map(|b| {
            let r0 = b * BAND;
            let rows = BAND.min(oh - r0);
            let in_rows = rows + WIN - 1;
            // Horizontal pass over input rows r0 .. r0 + in_rows: moments x, y, xx, yy, xy.
            let mut hm = vec![[0f64; 5]; in_rows * ow];
            for j in 0..in_rows {
                let base = (r0 + j) * w;
                for ox in 0..ow {
                    let mut acc = [0f64; 5];
                    for (t, &g) in taps.iter().enumerate() {
                        let a = x[base + ox + t] as f64;
                        let b = y[base + ox + t] as f64;
                        acc[0] += g * a;
                        acc[1] += g * b;
                        acc[2] += g * a * a;
                        acc[3] += g * b * b;
                        acc[4] += g * a * b;
                    }
                    hm[j * ow + ox] = acc;
                }
            }
            // Vertical pass and the SSIM map, summed over usable windows.
            let (mut sum, mut n) = (0f64, 0usize);
            for j in 0..rows {
                for ox in 0..ow {
                    if !window_ok(ox, r0 + j) {
                        continue;
                    }
                    let mut acc = [0f64; 5];
                    for (t, &g) in taps.iter().enumerate() {
                        let v = &hm[(j + t) * ow + ox];
                        for k in 0..5 {
                            acc[k] += g * v[k];
                        }
                    }
                    let [mx, my, exx, eyy, exy] = acc;
                    let vx = exx - mx * mx;
                    let vy = eyy - my * my;
                    let cxy = exy - mx * my;
                    sum += ((2.0 * mx * my + C1) * (2.0 * cxy + C2))
                        / ((mx * mx + my * my + C1) * (vx + vy + C2));
                    n += 1;
                }
            }
            (sum, n)
        })
        .collect();
    // Summed in band order so the result does not depend on thread scheduling.
    let (sum, n) = bands
        .iter()
        .fold((0f64, 0usize), |(s, n), (bs, bn)| (s + bs, n + bn));
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_view(name: &str, w: usize, h: usize) -> ViewGrid {
        ViewGrid::whole_image(name, w as u32, h as u32, w, h)
    }

    fn preds(
        views: Vec<ViewGrid>,
        albedo: Option<Vec<Map>>,
        roughness: Option<Vec<Map>>,
        metallic: Option<Vec<Map>>,
    ) -> Predictions {
        Predictions {
            views,
            grids_assumed: false,
            maps: [albedo, roughness, metallic],
        }
    }

    fn map_from(w: usize, h: usize, c: usize, f: impl Fn(usize, usize, usize) -> f32) -> Map {
        let mut data = Vec::with_capacity(w * h * c);
        for y in 0..h {
            for x in 0..w {
                for k in 0..c {
                    data.push(f(x, y, k));
                }
            }
        }
        Map {
            width: w,
            height: h,
            channels: c,
            data: data.into(),
        }
    }

    /// Deterministic test images with dyadic values (exact in f32 and in Python's float64), the
    /// same formulas as in the scikit-image snippet below.
    fn pattern_a(x: usize, y: usize, k: usize) -> f32 {
        ((x * 7 + y * 13 + k * 5) % 17) as f32 / 16.0
    }
    fn pattern_b(x: usize, y: usize, k: usize) -> f32 {
        let d = ((x * 3 + y * 5 + k) % 7) as f32 - 3.0;
        (pattern_a(x, y, k) + d / 32.0).clamp(0.0, 1.0)
    }

    #[test]
    fn psnr_of_a_constant_error() {
        let v = vec![one_view("a", 16, 16)];
        let gt = preds(
            v.clone(),
            Some(vec![Map::filled(16, 16, 3, 0.5)]),
            None,
            None,
        );
        // Error 0.1: MSE 0.01 -> 10 log10(100) = 20 dB, up to 0.6 and 0.5 being f32.
        let p = preds(
            v.clone(),
            Some(vec![Map::filled(16, 16, 3, 0.6)]),
            None,
            None,
        );
        let q = quality(&p, &gt).unwrap();
        assert!(
            (q.albedo_psnr.unwrap() - 20.0).abs() < 1e-5,
            "{:?}",
            q.albedo_psnr
        );
        // Error 0.125 is exact: MSE 1/64 -> 10 log10(64) = 18.061799739838872 dB.
        let p = preds(
            v.clone(),
            Some(vec![Map::filled(16, 16, 3, 0.625)]),
            None,
            None,
        );
        let q = quality(&p, &gt).unwrap();
        assert!((q.albedo_psnr.unwrap() - 18.061_799_739_838_87).abs() < 1e-12);
        assert_eq!(q.views, 1);
        assert_eq!((q.roughness_rmse, q.metallic_rmse), (None, None));
        // Identical: capped PSNR, SSIM exactly 1.
        let q = quality(&gt, &gt).unwrap();
        assert_eq!(q.albedo_psnr, Some(PSNR_MAX_DB));
        assert!((q.albedo_ssim.unwrap() - 1.0).abs() < 1e-12);
        let json = serde_json::to_string(&q).unwrap();
        assert!(
            json.contains("\"albedo_psnr\":100.0")
                && json.contains("\"per_view\":[{\"name\":\"a\""),
            "{json}"
        );
    }

    #[test]
    fn rmse_of_known_patterns_is_averaged_over_views() {
        let v = vec![one_view("a", 4, 4), one_view("b", 2, 2)];
        let zeros = || vec![Map::filled(4, 4, 1, 0.0), Map::filled(2, 2, 1, 0.0)];
        // View a: checkerboard of 0.3 errors -> MSE 0.09 / 2 -> RMSE 0.3 / sqrt 2.
        // View b: one pixel of four off by 0.2 -> MSE 0.01 -> RMSE 0.1.
        let pred_r = vec![
            map_from(4, 4, 1, |x, y, _| if (x + y) % 2 == 0 { 0.3 } else { 0.0 }),
            map_from(2, 2, 1, |x, y, _| if (x, y) == (1, 0) { 0.2 } else { 0.0 }),
        ];
        // Metallic: over-range predictions are clamped, so 1.5 against 1.0 is no error.
        let gt_m = vec![Map::filled(4, 4, 1, 1.0), Map::filled(2, 2, 1, 1.0)];
        let pred_m = vec![Map::filled(4, 4, 1, 1.5), Map::filled(2, 2, 1, 1.0)];
        let gt = preds(v.clone(), None, Some(zeros()), Some(gt_m));
        let p = preds(v, None, Some(pred_r), Some(pred_m));
        let q = quality(&p, &gt).unwrap();
        let a = 0.3f32 as f64 / 2f64.sqrt();
        let b = 0.2f32 as f64 / 2.0;
        assert!((q.per_view[0].roughness_rmse.unwrap() - a).abs() < 1e-12);
        assert!((q.per_view[1].roughness_rmse.unwrap() - b).abs() < 1e-12);
        assert!((q.roughness_rmse.unwrap() - (a + b) / 2.0).abs() < 1e-12);
        assert_eq!(q.metallic_rmse, Some(0.0));
        assert_eq!((q.albedo_psnr, q.albedo_ssim), (None, None));
    }

    #[test]
    fn nan_ground_truth_and_padding_are_not_scored() {
        // Ground truth on a padded grid: an 8x4 image on an 8x8 grid with 2 rows of padding top
        // and bottom. The prediction covers the image only (8x4).
        let gt_view = ViewGrid {
            name: "a".into(),
            image_width: 8,
            image_height: 4,
            scale_x: 1.0,
            scale_y: 1.0,
            offset_x: 0.0,
            offset_y: 2.0,
        };
        // Padding rows hold 0.9 (they must not count), image rows 0.5, except a NaN pixel.
        let mut gt_map = map_from(
            8,
            8,
            1,
            |_, y, _| if (2..6).contains(&y) { 0.5 } else { 0.9 },
        );
        gt_map.data[3 * 8 + 4] = f32::NAN;
        // The prediction is right everywhere except at the NaN pixel, image (4, 1).
        let pred_map = map_from(8, 4, 1, |x, y, _| if (x, y) == (4, 1) { 0.0 } else { 0.5 });
        let gt = preds(vec![gt_view], None, Some(vec![gt_map]), None);
        let p = preds(vec![one_view("a", 8, 4)], None, Some(vec![pred_map]), None);
        let q = quality(&p, &gt).unwrap();
        assert_eq!(q.roughness_rmse, Some(0.0));

        // All ground truth NaN: nothing to score.
        let mut gt = gt;
        gt.maps[1].as_mut().unwrap()[0].data.fill(f32::NAN);
        let q = quality(&p, &gt).unwrap();
        assert_eq!(q.roughness_rmse, None);
        assert_eq!(q.per_view[0].roughness_rmse, None);
    }

    #[test]
    fn resampling_between_2x_and_1x_grids_of_one_image() {
        // A 4x2 image. A quantity linear in the image coordinate, 0.1 + 0.2 u, is reproduced
        // exactly by bilinear interpolation wherever no border clamp is involved.
        let lin = |u: f64| (0.1 + 0.2 * u) as f32;
        let image = |k: f64| (k + 0.5) / 2.0 - 0.5; // image u of 2x-grid pixel k
        let one_x = map_from(4, 2, 1, |x, _, _| lin(x as f64));
        let two_x = map_from(8, 4, 1, |x, _, _| lin(image(x as f64)));
        let g1 = ViewGrid::whole_image("a", 4, 2, 4, 2);
        let g2 = ViewGrid::whole_image("a", 4, 2, 8, 4);

        // 2x prediction on 1x truth: 1x centres fall between 2x centres, all interior: exact.
        let p = preds(vec![g2.clone()], None, Some(vec![two_x.clone()]), None);
        let gt = preds(vec![g1.clone()], None, Some(vec![one_x.clone()]), None);
        let q = quality(&p, &gt).unwrap();
        assert!(q.roughness_rmse.unwrap() < 1e-7, "{:?}", q.roughness_rmse);

        // 1x prediction on 2x truth: the outer 2x columns sit a quarter pixel outside the outer
        // 1x centres and read the clamped edge value, 0.05 off (0.1 vs 0.05, 0.7 vs 0.75); the
        // other six columns are exact. MSE = 2 * 0.05^2 / 8 -> RMSE 0.025.
        let p = preds(vec![g1], None, Some(vec![one_x]), None);
        let gt = preds(vec![g2], None, Some(vec![two_x]), None);
        let q = quality(&p, &gt).unwrap();
        assert!(
            (q.roughness_rmse.unwrap() - 0.025).abs() < 1e-7,
            "{:?}",
            q.roughness_rmse
        );
    }

    /// SSIM written the obvious way: a full 2-D window at every position, moments about the mean.
    fn ssim_direct(a: &Map, b: &Map, valid: &[bool]) -> f64 {
        let (w, h) = (a.width, a.height);
        // (row, column, weight) of every window tap, the 2-D Gaussian normalised as a whole.
        let mut taps = Vec::with_capacity(WIN * WIN);
        for i in 0..WIN {
            for j in 0..WIN {
                let (di, dj) = (i as f64 - 5.0, j as f64 - 5.0);
                taps.push((i, j, (-(di * di + dj * dj) / (2.0 * 1.5 * 1.5)).exp()));
            }
        }
        let total: f64 = taps.iter().map(|t| t.2).sum();
        let mut sum = 0.0;
        let mut n = 0;
        for oy in 0..=h - WIN {
            for ox in 0..=w - WIN {
                if taps.iter().any(|&(i, j, _)| !valid[(oy + i) * w + ox + j]) {
                    continue;
                }
                let at = |m: &Map, i: usize, j: usize| m.data[(oy + i) * w + ox + j] as f64;
                let (mut mx, mut my) = (0.0, 0.0);
                for &(i, j, g) in &taps {
                    mx += g / total * at(a, i, j);
                    my += g / total * at(b, i, j);
                }
                let (mut vx, mut vy, mut cxy) = (0.0, 0.0, 0.0);
                for &(i, j, g) in &taps {
                    let wt = g / total;
                    vx += wt * (at(a, i, j) - mx).powi(2);
                    vy += wt * (at(b, i, j) - my).powi(2);
                    cxy += wt * (at(a, i, j) - mx) * (at(b, i, j) - my);
                }
                let c1 = 0.0001;
                let c2 = 0.0009;
                sum += (2.0 * mx * my + c1) * (2.0 * cxy + c2)
                    / ((mx * mx + my * my + c1) * (vx + vy + c2));
                n += 1;
            }
        }
        sum / n as f64
    }

    #[test]
    fn ssim_matches_a_direct_implementation_with_and_without_a_mask() {
        // 45 rows: two bands of 32 output rows, so the band seam is covered too.
        let (w, h) = (23, 45);
        let a = map_from(w, h, 1, pattern_a);
        let b = map_from(w, h, 1, pattern_b);
        let mut valid = vec![true; w * h];
        let fast = ssim_plane(&a.data, &b.data, &valid, w, h).unwrap();
        let slow = ssim_direct(&a, &b, &valid);
        assert!((fast - slow).abs() < 1e-12, "{fast} {slow}");
        assert!(fast < 0.99 && fast > 0.1);
        // Invalid pixels drop every window that touches them.
        valid[20 * w + 7] = false;
        valid[3 * w + 20] = false;
        let fast_masked = ssim_plane(&a.data, &b.data, &valid, w, h).unwrap();
        let slow_masked = ssim_direct(&a, &b, &valid);
        assert!(
            (fast_masked - slow_masked).abs() < 1e-12,
            "{fast_masked} {slow_masked}"
        );
        assert!((fast_masked - fast).abs() > 1e-6);
        // Too small for one window.
        assert_eq!(
            ssim_plane(
                &a.data[..10 * 10],
                &b.data[..10 * 10],
                &valid[..100],
                10,
                10
            ),
            None
        );
    }

    #[test]
    fn ssim_matches_scikit_image() {
        // scikit-image 0.26.0, Python 3.11, computed once:
        //
        //   import numpy as np
        //   from skimage.metrics import structural_similarity
        //   H, W = 20, 24
        //   y, x, k = np.meshgrid(np.arange(H), np.arange(W), np.arange(3), indexing="ij")
        //   a = ((x * 7 + y * 13 + k * 5) % 17) / 16.0
        //   b = np.clip(a + (((x * 3 + y * 5 + k) % 7) - 3) / 32.0, 0, 1)
        //   print(repr(structural_similarity(a[..., 0], b[..., 0], gaussian_weights=True,
        //       sigma=1.5, use_sample_covariance=False, data_range=1)))
        //   print(repr(structural_similarity(a, b, gaussian_weights=True, sigma=1.5,
        //       use_sample_covariance=False, data_range=1, channel_axis=-1)))
        //
        // -> 0.9809258660987934 (channel 0) and 0.9794369023234207 (RGB)
        const SKIMAGE_GRAY: f64 = 0.9809258660987934;
        const SKIMAGE_RGB: f64 = 0.9794369023234207;
        let (w, h) = (24, 20);
        let a0 = map_from(w, h, 1, |x, y, _| pattern_a(x, y, 0));
        let b0 = map_from(w, h, 1, |x, y, _| pattern_b(x, y, 0));
        let gray = ssim_plane(&b0.data, &a0.data, &vec![true; w * h], w, h).unwrap();
        assert!((gray - SKIMAGE_GRAY).abs() < 1e-9, "{gray}");

        // Through `quality`: prediction b, ground truth a, RGB albedo on the same grid.
        let v = vec![one_view("a", w, h)];
        let p = preds(
            v.clone(),
            Some(vec![map_from(w, h, 3, pattern_b)]),
            None,
            None,
        );
        let gt = preds(v, Some(vec![map_from(w, h, 3, pattern_a)]), None, None);
        let q = quality(&p, &gt).unwrap();
        assert!(
            (q.albedo_ssim.unwrap() - SKIMAGE_RGB).abs() < 1e-9,
            "{:?}",
            q.albedo_ssim
        );
    }

    #[test]
    fn mismatched_views_are_errors_and_missing_modalities_none() {
        let gt = preds(
            vec![one_view("a", 4, 4)],
            None,
            Some(vec![Map::filled(4, 4, 1, 0.0)]),
            None,
        );
        let p = preds(
            vec![one_view("b", 4, 4)],
            None,
            Some(vec![Map::filled(4, 4, 1, 0.0)]),
            None,
        );
        assert!(quality(&p, &gt).unwrap_err().to_string().contains("`b`"));
        let p = preds(
            vec![one_view("a", 5, 4)],
            None,
            Some(vec![Map::filled(5, 4, 1, 0.0)]),
            None,
        );
        assert!(quality(&p, &gt).unwrap_err().to_string().contains("5x4"));
        let p = preds(
            vec![one_view("a", 4, 4)],
            None,
            None,
            Some(vec![Map::filled(4, 4, 1, 0.0)]),
        );
        let q = quality(&p, &gt).unwrap();
        assert_eq!(
            (q.roughness_rmse, q.metallic_rmse, q.views),
            (None, None, 1)
        );
    }
}
