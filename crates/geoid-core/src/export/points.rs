//! Which points the exports write (the confident ones, as the consensus picks them) and their
//! colours.

use rayon::prelude::*;

use crate::consensus::confidence::TAU_C;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::map::Map;
use crate::stats;

/// Default cap on exported points.
pub const MAX_POINTS: usize = 200_000;

/// Where the colours of exported points come from.
#[derive(Clone, Copy, Debug, Default)]
pub enum Colors<'a> {
    /// No colours: every point is grey 128.
    #[default]
    None,
    /// One 1- or 3-channel map per view on the view's geometry grid (`width x height` of the
    /// geometry), read at the point's own pixel.
    Grid(&'a [Map]),
    /// One 1- or 3-channel map per view on its original image (`image_width x image_height`
    /// of its [`ViewGrid`](crate::grid::ViewGrid), e.g. the input photos), read bilinearly where the point's grid
    /// pixel lies on the image.
    Image(&'a [Map]),
}

/// Which points are exported and how they are coloured; shared by both exports.
#[derive(Clone, Debug)]
pub struct PointOptions<'a> {
    /// Drop this least confident share of the candidate points (default tau_c = 0.35).
    pub conf_quantile: f64,
    /// At most this many points (default [`MAX_POINTS`]); fewer confident points are all kept.
    pub max_points: usize,
    /// Point colours.
    pub colors: Colors<'a>,
}

impl Default for PointOptions<'_> {
    fn default() -> Self {
        PointOptions {
            conf_quantile: TAU_C,
            max_points: MAX_POINTS,
            colors: Colors::None,
        }
    }
}

/// The exported points.
pub(crate) struct Selected {
    pub(crate) pos: Vec<[f32; 3]>,
    pub(crate) rgb: Vec<[u8; 3]>,
    /// Points that passed the confidence filter (before the cap).
    pub(crate) confident: usize,
    pub(crate) threshold: f32,
}

/// Checks the colour maps against the views and grids.
fn check_colors(g: &Geometry, colors: &Colors) -> Result<()> {
    let (maps, what) = match colors {
        Colors::None => return Ok(()),
        Colors::Grid(m) => (*m, "geometry grid"),
        Colors::Image(m) => (*m, "original image"),
    };
    if maps.len() != g.num_views() {
        return Err(Error::input(format!(
            "point colours: {} colour maps for {} views",
            maps.len(),
            g.num_views()
        )));
    }
    for (m, v) in maps.iter().zip(&g.views) {
        let want = match colors {
            Colors::Image(_) => (v.image_width as usize, v.image_height as usize),
            _ => (g.width, g.height),
        };
        if (m.width, m.height) != want
            || !matches!(m.channels, 1 | 3)
            || m.data.len() != m.width * m.height * m.channels
        {
            return Err(Error::input(format!(
                "point colours of view `{}`: a {}x{} map with {} channels ({} values), expected \
                 1 or 3 channels on the {what}, {}x{}",
                v.name,
                m.width,
                m.height,
                m.channels,
                m.data.len(),
                want.0,
                want.1
            )));
        }
    }
    Ok(())
}

/// A colour in `[0, 1]` (NaN = 0) as an 8-bit level.
fn level(v: f32) -> u8 {
    if v.is_nan() {
        0
    } else {
        (v.clamp(0.0, 1.0) * 255.0).round() as u8
    }
}

/// Whether candidate `c` of `n` is among the `k` kept by the even stride: exactly `k` of
/// `0..n` are, spread evenly (`k <= n`).
pub(crate) fn keep(c: usize, k: usize, n: usize) -> bool {
    if n == 0 {
        return false;
    }
    let (c, k, n) = (c as u128, k as u128, n as u128);
    (c + 1) * k / n > c * k / n
}

/// The confident points (see the module docs) and their colours.
pub(crate) fn select_points(g: &Geometry, opts: &PointOptions) -> Result<Selected> {
    let q = opts.conf_quantile;
    if !(0.0..=1.0).contains(&q) {
        return Err(Error::input(format!(
            "confidence quantile {q}: a quantile must lie in [0, 1]"
        )));
    }
    check_colors(g, &opts.colors)?;
    let n = g.pixels_per_view();
    let w = g.width;
    // A candidate: finite point and confidence, on the image rather than on padding.
    let candidate = |s: usize, px: usize| -> Option<usize> {
        let i = s * n + px;
        let p = &g.world_points[3 * i..3 * i + 3];
        let c = g.world_points_conf[i];
        if !(p.iter().all(|x| x.is_finite()) && c.is_finite()) {
            return None;
        }
        let grid = &g.views[s];
        let (iu, iv) = grid.to_image((px % w) as f64, (px / w) as f64);
        grid.image_contains(iu, iv).then_some(i)
    };
    let conf: Vec<Vec<f32>> = (0..g.num_views())
        .into_par_iter()
        .map(|s| {
            (0..n)
                .filter_map(|px| candidate(s, px))
                .map(|i| g.world_points_conf[i])
                .collect()
        })
        .collect();
    let parts: Vec<&[f32]> = conf.iter().map(|c| c.as_slice()).collect();
    let threshold = stats::quantile(&parts, q);
    let counts: Vec<usize> = conf
        .iter()
        .map(|c| c.iter().filter(|&&x| x >= threshold).count())
        .collect();
    drop(conf);
    let total: usize = counts.iter().sum();
    let k = opts.max_points.min(total);
    let mut starts = Vec::with_capacity(counts.len());
    let mut acc = 0;
    for c in &counts {
        starts.push(acc);
        acc += c;
    }
    let per_view: Vec<_> = (0..g.num_views())
        .into_par_iter()
        .map(|s| {
            let (mut pos, mut rgb): (Vec<[f32; 3]>, Vec<[u8; 3]>) = (Vec::new(), Vec::new());
            let mut c = starts[s];
            let mut col = [0.5f32; 3];
            for px in 0..n {
                let Some(i) = candidate(s, px) else { continue };
                if g.world_points_conf[i] < threshold {
                    continue;
                }
                let kept = keep(c, k, total);
                c += 1;
                if !kept {
                    continue;
                }
                pos.push([
                    g.world_points[3 * i],
                    g.world_points[3 * i + 1],
                    g.world_points[3 * i + 2],
                ]);
                rgb.push(match opts.colors {
                    Colors::None => [128; 3],
                    Colors::Grid(maps) | Colors::Image(maps) => {
                        let m = &maps[s];
                        let (x, y) = (px % w, px / w);
                        if let Colors::Image(_) = opts.colors {
                            let (iu, iv) = g.views[s].to_image(x as f64, y as f64);
                            m.bilinear(iu, iv, &mut col[..m.channels]);
                        } else {
                            col[..m.channels].copy_from_slice(m.pixel(x, y));
                        }
                        if m.channels == 1 {
                            [level(col[0]); 3]
                        } else {
                            col.map(level)
                        }
                    }
                });
            }
            (pos, rgb)
        })
        .collect();
    let mut out = Selected {
        pos: Vec::with_capacity(k),
        rgb: Vec::with_capacity(k),
        confident: total,
        threshold,
    };
    for (p, c) in per_view {
        out.pos.extend(p);
        out.rgb.extend(c);
    }
    Ok(out)
}
