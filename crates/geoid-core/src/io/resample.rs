//! Image resampling as Pillow does it (`Image.resize(..., BICUBIC)`): a separable bicubic
//! filter (a = -0.5) whose support widens with the downscale factor, so shrinking is
//! antialiased. VGGT's reference loader resizes with Pillow; doing the same keeps the geometry
//! of a view on the grid the model was trained to see. Computed in f32; with `clamp01` each
//! pass is clipped to [0, 1] as Pillow's 8-bit passes are (bicubic overshoots at hard edges by
//! up to about 7 %), leaving only Pillow's 8-bit rounding as a difference.

use crate::map::Map;

/// Support of the bicubic kernel at scale 1.
const SUPPORT: f64 = 2.0;
/// Pillow's bicubic parameter.
const A: f64 = -0.5;

fn bicubic(x: f64) -> f64 {
    let x = x.abs();
    if x < 1.0 {
        ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * A
    } else {
        0.0
    }
}

/// Per output sample: the first input index and the normalised weights (Pillow's
/// `precompute_coeffs`).
fn coefficients(input: usize, output: usize) -> Vec<(usize, Vec<f32>)> {
    let scale = input as f64 / output as f64;
    let filter_scale = scale.max(1.0);
    let support = SUPPORT * filter_scale;
    (0..output)
        .map(|o| {
            let centre = (o as f64 + 0.5) * scale;
            let lo = ((centre - support + 0.5).floor().max(0.0)) as usize;
            let hi = ((centre + support + 0.5).floor() as usize).min(input);
            let mut w: Vec<f64> = (lo..hi)
                .map(|i| bicubic((i as f64 - centre + 0.5) / filter_scale))
                .collect();
            let sum: f64 = w.iter().sum();
            if sum != 0.0 {
                w.iter_mut().for_each(|v| *v /= sum);
            }
            (lo, w.into_iter().map(|v| v as f32).collect())
        })
        .collect()
}

/// `map` resized to `width` x `height` (channels kept), each pass clipped to [0, 1] when
/// `clamp01` (display images; leave it off for linear data). A size equal to the input returns
/// a copy untouched.
pub fn resize_bicubic(map: &Map, width: usize, height: usize, clamp01: bool) -> Map {
    let c = map.channels;
    let (w0, h0) = (map.width, map.height);
    if (w0, h0) == (width, height) {
        return map.clone();
    }
    // Horizontal pass: [h0, width, c].
    let cx = coefficients(w0, width);
    let mut tmp = vec![0f32; h0 * width * c];
    for y in 0..h0 {
        let row = &map.data[y * w0 * c..(y + 1) * w0 * c];
        for (x, (lo, w)) in cx.iter().enumerate() {
            let out = &mut tmp[(y * width + x) * c..(y * width + x + 1) * c];
            for (k, &wk) in w.iter().enumerate() {
                let src = &row[(lo + k) * c..(lo + k + 1) * c];
                for ch in 0..c {
                    out[ch] += wk * src[ch];
                }
            }
        }
    }
    if clamp01 {
        tmp.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
    }
    // Vertical pass: [height, width, c].
    let cy = coefficients(h0, height);
    let mut data = vec![0f32; height * width * c];
    for (y, (lo, w)) in cy.iter().enumerate() {
        let out = &mut data[y * width * c..(y + 1) * width * c];
        for (k, &wk) in w.iter().enumerate() {
            let src = &tmp[(lo + k) * width * c..(lo + k + 1) * width * c];
            for (o, s) in out.iter_mut().zip(src) {
                *o += wk * s;
            }
        }
    }
    if clamp01 {
        data.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
    }
    Map {
        width,
        height,
        channels: c,
        data: data.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_by_hand() {
        // a = -0.5: k(0) = 1, k(1) = 0, k(0.5) = 0.5625, k(1.5) = -0.0625.
        assert_eq!(bicubic(0.0), 1.0);
        assert_eq!(bicubic(1.0), 0.0);
        assert!((bicubic(0.5) - 0.5625).abs() < 1e-12);
        assert!((bicubic(-1.5) + 0.0625).abs() < 1e-12);
        assert_eq!(bicubic(2.0), 0.0);
    }

    #[test]
    fn halving_averages_with_the_widened_kernel_and_constants_stay_constant() {
        let flat = Map::filled(10, 6, 3, 0.25);
        let r = resize_bicubic(&flat, 4, 3, false);
        assert_eq!((r.width, r.height, r.channels), (4, 3, 3));
        assert!(r.data.iter().all(|v| (v - 0.25).abs() < 1e-6));
        // A 1-row ramp 0..15 halved to 8: away from the borders (where the widened kernel is
        // cut off) output o sits at input 2o + 0.5 with weights symmetric about it, so it reads
        // the ramp there exactly: o = 3 -> 6.5, o = 4 -> 8.5.
        let ramp = Map {
            width: 16,
            height: 1,
            channels: 1,
            data: (0..16).map(|i| i as f32).collect(),
        };
        let r = resize_bicubic(&ramp, 8, 1, false);
        assert!(
            (r.data[3] - 6.5).abs() < 1e-5 && (r.data[4] - 8.5).abs() < 1e-5,
            "{:?}",
            r.data
        );
        assert!((r.data[2] - 4.5).abs() < 1e-5, "{:?}", r.data);
        // A hard edge overshoots unclipped and stays in [0, 1] clipped.
        let edge = Map {
            width: 8,
            height: 1,
            channels: 1,
            data: vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0].into(),
        };
        let up = resize_bicubic(&edge, 16, 1, false);
        assert!(
            up.data.iter().any(|&v| v > 1.0) && up.data.iter().any(|&v| v < 0.0),
            "{:?}",
            up.data
        );
        let up = resize_bicubic(&edge, 16, 1, true);
        assert!(
            up.data.iter().all(|&v| (0.0..=1.0).contains(&v)),
            "{:?}",
            up.data
        );
        // Same size: untouched.
        assert_eq!(resize_bicubic(&ramp, 16, 1, false).data, ramp.data);
    }
}
