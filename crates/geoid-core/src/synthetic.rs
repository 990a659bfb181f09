//! A deterministic synthetic scene: a closed room with a floor checker, striped walls, a metal
//! sphere and a box, seen by S cameras on a hand-held-like arc. It yields exact geometry, true
//! intrinsic maps, and per-view "predictions" that are the true maps with a per-view gain and
//! offset plus pixel noise - clearly not a model, only an input with known answers for tests and
//! benchmarks of the consensus stage.
//!
//! Grids are deliberately different: the original image is `image_width x image_height`, the
//! geometry lives on a `width x height` grid (518 x 392 by default, like VGGT) and the
//! predictions on a `pred_width x pred_height` grid (512 wide), so every sampling path goes
//! through the grid maps.

use rayon::prelude::*;

use crate::buffer::Floats;
use crate::camera::Camera;
use crate::geometry::Geometry;
use crate::grid::ViewGrid;
use crate::map::Map;
use crate::predictions::Predictions;
use crate::rng::{mix64, SplitMix64};

/// Settings of the synthetic scene.
#[derive(Clone, Debug)]
pub struct SyntheticConfig {
    /// Number of views.
    pub views: usize,
    /// Original image size.
    pub image_width: u32,
    /// Original image size.
    pub image_height: u32,
    /// Geometry grid.
    pub width: usize,
    /// Geometry grid.
    pub height: usize,
    /// Prediction grid.
    pub pred_width: usize,
    /// Prediction grid.
    pub pred_height: usize,
    /// Seed of every random choice.
    pub seed: u64,
    /// Per-view albedo gain spread (standard deviation of the gain around 1).
    pub gain_spread: f64,
    /// Per-view roughness / metallicity offset spread.
    pub offset_spread: f64,
    /// Per-pixel noise standard deviation on the predictions.
    pub pixel_noise: f64,
    /// Relative depth noise on the geometry (0 = exact).
    pub depth_noise: f64,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        SyntheticConfig {
            views: 16,
            image_width: 1036,
            image_height: 784,
            width: 518,
            height: 392,
            pred_width: 512,
            pred_height: 387,
            seed: 0,
            gain_spread: 0.05,
            offset_spread: 0.05,
            pixel_noise: 0.01,
            depth_noise: 0.0,
        }
    }
}

/// The generated scene.
pub struct SyntheticScene {
    /// Exact (or depth-noised) geometry.
    pub geometry: Geometry,
    /// Per-view perturbed maps on the prediction grid.
    pub predictions: Predictions,
    /// True maps on the prediction grid.
    pub truth: Predictions,
}

/// Materials: (albedo, roughness, metallic) at a surface point.
type Material = ([f32; 3], f32, f32);

const ROOM_LO: [f64; 3] = [-3.0, -1.5, -2.0];
const ROOM_HI: [f64; 3] = [3.0, 1.0, 5.0];
const SPHERE_C: [f64; 3] = [0.4, 0.45, 2.6];
const SPHERE_R: f64 = 0.55;
const BOX_LO: [f64; 3] = [-1.4, 0.2, 2.2];
const BOX_HI: [f64; 3] = [-0.6, 1.0, 3.0];

/// Closest hit along a ray: distance and material.
fn trace(o: [f64; 3], d: [f64; 3]) -> Option<(f64, Material)> {
    let mut best: Option<(f64, Material)> = None;
    let mut take = |t: f64, m: Material| {
        if t > 1e-6 && best.is_none_or(|b| t < b.0) {
            best = Some((t, m));
        }
    };
    // Sphere.
    let oc = [o[0] - SPHERE_C[0], o[1] - SPHERE_C[1], o[2] - SPHERE_C[2]];
    let b = oc[0] * d[0] + oc[1] * d[1] + oc[2] * d[2];
    let c = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - SPHERE_R * SPHERE_R;
    let disc = b * b - c;
    if disc >= 0.0 {
        take(-b - disc.sqrt(), ([0.9, 0.7, 0.25], 0.2, 1.0));
    }
    // Box (slab test from outside).
    let mut tmin = f64::NEG_INFINITY;
    let mut tmax = f64::INFINITY;
    for k in 0..3 {
        let (a, b) = ((BOX_LO[k] - o[k]) / d[k], (BOX_HI[k] - o[k]) / d[k]);
        tmin = tmin.max(a.min(b));
        tmax = tmax.min(a.max(b));
    }
    if tmax >= tmin && tmin > 0.0 {
        let p = at(o, d, tmin);
        let stripe = ((p[1] * 10.0).floor() as i64).rem_euclid(2) as f32;
        take(tmin, ([0.2 + 0.3 * stripe, 0.5, 0.3], 0.5, 0.0));
    }
    // Room walls, seen from inside.
    for k in 0..3 {
        for (bound, side) in [(ROOM_LO[k], 0), (ROOM_HI[k], 1)] {
            let t = (bound - o[k]) / d[k];
            if t > 0.0 {
                let p = at(o, d, t);
                take(t, wall_material(k, side, p));
            }
        }
    }
    best
}

fn wall_material(axis: usize, side: usize, p: [f64; 3]) -> Material {
    match (axis, side) {
        // Floor (y = +1, OpenCV y down): a 0.5 m checker.
        (1, 1) => {
            let check = (((p[0] * 2.0).floor() + (p[2] * 2.0).floor()) as i64).rem_euclid(2) as f32;
            ([0.3 + 0.3 * check, 0.3 + 0.2 * check, 0.35], 0.7, 0.0)
        }
        // Ceiling.
        (1, 0) => ([0.9, 0.9, 0.9], 0.95, 0.0),
        // Back and front walls: vertical stripes, a brushed-metal band at mid height.
        (2, _) => {
            let stripe = ((p[0] * 3.0).floor() as i64).rem_euclid(2) as f32;
            let metal = if p[1].abs() < 0.15 { 1.0 } else { 0.0 };
            ([0.75, 0.7 - 0.2 * stripe, 0.6], 0.9 - 0.5 * metal, metal)
        }
        _ => ([0.45, 0.55, 0.7], 0.8, 0.0),
    }
}

fn at(o: [f64; 3], d: [f64; 3], t: f64) -> [f64; 3] {
    [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]
}

/// The camera of view `i`: an arc in front of the sphere with some hand-held wobble.
fn camera(i: usize, cfg: &SyntheticConfig, width: usize, height: usize) -> Camera {
    let mut r = SplitMix64::new(mix64(cfg.seed ^ (i as u64 + 1)));
    let a = -0.8 + 1.6 * (i as f64 + 0.5) / cfg.views.max(1) as f64 + 0.05 * r.next_normal();
    let eye = [
        2.0 * a.sin() + 0.1 * r.next_normal(),
        -0.2 + 0.1 * r.next_normal(),
        2.4 - 2.4 * a.cos() + 0.1 * r.next_normal(),
    ];
    let target = [0.1 * r.next_normal(), 0.3 + 0.1 * r.next_normal(), 2.6];
    let f = 0.9 * width as f64;
    let k = [
        [f, 0.0, (width as f64 - 1.0) / 2.0],
        [0.0, f, (height as f64 - 1.0) / 2.0],
        [0.0, 0.0, 1.0],
    ];
    Camera::look_at(eye, target, [0.0, -1.0, 0.0], k)
}

/// Ray through grid pixel `(u, v)` of `cam`, normalised, and its z component in camera space.
fn ray(cam: &Camera, u: f64, v: f64) -> ([f64; 3], f64) {
    let c = cam.centre();
    let p = cam.unproject(u, v, 1.0);
    let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    ([d[0] / n, d[1] / n, d[2] / n], 1.0 / n)
}

/// Generates the scene.
pub fn generate(cfg: &SyntheticConfig) -> SyntheticScene {
    let (w, h) = (cfg.width, cfg.height);
    let geo_grid = |i: usize| {
        ViewGrid::whole_image(
            format!("img_{i:03}"),
            cfg.image_width,
            cfg.image_height,
            w,
            h,
        )
    };
    let pred_grid = |i: usize| {
        ViewGrid::whole_image(
            format!("img_{i:03}"),
            cfg.image_width,
            cfg.image_height,
            cfg.pred_width,
            cfg.pred_height,
        )
    };
    let cameras: Vec<Camera> = (0..cfg.views).map(|i| camera(i, cfg, w, h)).collect();

    // Geometry on the geometry grid.
    let per_view: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = (0..cfg.views)
        .into_par_iter()
        .map(|i| {
            let cam = &cameras[i];
            let mut r = SplitMix64::new(mix64(cfg.seed ^ 0xdead ^ (i as u64) << 32));
            let mut pts = Vec::with_capacity(w * h * 3);
            let mut conf = Vec::with_capacity(w * h);
            let mut depth = Vec::with_capacity(w * h);
            for y in 0..h {
                for x in 0..w {
                    let (d, zscale) = ray(cam, x as f64, y as f64);
                    match trace(cam.centre(), d) {
                        Some((t, _)) => {
                            let z = t * zscale * (1.0 + cfg.depth_noise * r.next_normal());
                            let p = cam.unproject(x as f64, y as f64, z);
                            pts.extend(p.map(|v| v as f32));
                            depth.push(z as f32);
                            // Confident in the middle of the image, less so towards the edges.
                            let rx = (x as f64 / w as f64 - 0.5).abs()
                                + (y as f64 / h as f64 - 0.5).abs();
                            conf.push(
                                (1.0 + (3.0 - 4.0 * rx + 0.5 * r.next_normal()).exp()) as f32,
                            );
                        }
                        None => {
                            pts.extend([f32::NAN; 3]);
                            depth.push(f32::NAN);
                            conf.push(1.0);
                        }
                    }
                }
            }
            (pts, conf, depth)
        })
        .collect();
    let mut world_points = Vec::with_capacity(cfg.views * w * h * 3);
    let mut world_points_conf = Vec::with_capacity(cfg.views * w * h);
    let mut depth = Vec::with_capacity(cfg.views * w * h);
    for (p, c, d) in per_view {
        world_points.extend(p);
        world_points_conf.extend(c);
        depth.extend(d);
    }
    let world_points_conf = Floats::from(world_points_conf);
    let geometry = Geometry {
        views: (0..cfg.views).map(geo_grid).collect(),
        width: w,
        height: h,
        world_points: world_points.into(),
        depth_conf: world_points_conf.clone(),
        world_points_conf,
        depth: depth.into(),
        cameras: cameras.clone(),
    };

    // True and perturbed maps on the prediction grid: the same cameras, rescaled intrinsics.
    let (pw, ph) = (cfg.pred_width, cfg.pred_height);
    let maps: Vec<[Map; 6]> = (0..cfg.views)
        .into_par_iter()
        .map(|i| {
            let g = geo_grid(i);
            let pg = pred_grid(i);
            let cam = &cameras[i];
            let mut r = SplitMix64::new(mix64(cfg.seed ^ 0xbeef ^ (i as u64) << 40));
            let gain: [f64; 3] = std::array::from_fn(|_| 1.0 + cfg.gain_spread * r.next_normal());
            let rough_off = cfg.offset_spread * r.next_normal();
            let metal_off = cfg.offset_spread * r.next_normal();
            let mut m: [Map; 6] = [
                Map::filled(pw, ph, 3, 0.0),
                Map::filled(pw, ph, 1, 0.0),
                Map::filled(pw, ph, 1, 0.0),
                Map::filled(pw, ph, 3, 0.0),
                Map::filled(pw, ph, 1, 0.0),
                Map::filled(pw, ph, 1, 0.0),
            ];
            for y in 0..ph {
                for x in 0..pw {
                    let (gu, gv) = pg.map_to(&g, x as f64, y as f64);
                    let (d, _) = ray(cam, gu, gv);
                    let (alb, rough, metal) =
                        trace(cam.centre(), d).map_or(([0.0; 3], 0.0, 0.0), |h| h.1);
                    let px = y * pw + x;
                    let noise = |r: &mut SplitMix64| (cfg.pixel_noise * r.next_normal()) as f32;
                    for k in 0..3 {
                        m[0].data[px * 3 + k] = alb[k];
                        m[3].data[px * 3 + k] =
                            (alb[k] * gain[k] as f32 + noise(&mut r)).clamp(0.0, 1.0);
                    }
                    m[1].data[px] = rough;
                    m[2].data[px] = metal;
                    m[4].data[px] = (rough + rough_off as f32 + noise(&mut r)).clamp(0.0, 1.0);
                    m[5].data[px] = (metal + metal_off as f32 + noise(&mut r)).clamp(0.0, 1.0);
                }
            }
            m
        })
        .collect();
    let views: Vec<ViewGrid> = (0..cfg.views).map(pred_grid).collect();
    let mut truth = Predictions {
        views: views.clone(),
        grids_assumed: false,
        maps: [Some(Vec::new()), Some(Vec::new()), Some(Vec::new())],
    };
    let mut predictions = truth.clone();
    for [a, r, m, pa, pr, pm] in maps {
        for (list, map) in truth.maps.iter_mut().zip([a, r, m]) {
            list.as_mut().expect("set").push(map);
        }
        for (list, map) in predictions.maps.iter_mut().zip([pa, pr, pm]) {
            list.as_mut().expect("set").push(map);
        }
    }
    SyntheticScene {
        geometry,
        predictions,
        truth,
    }
}
