//! Exports of a [`Geometry`] that other 3-D tools open: a COLMAP model in both of COLMAP's
//! formats (text and binary, plus dense depth maps in COLMAP's `.bin` format) and a binary PLY
//! point cloud. The per-view material maps go out through [`materials`] (the folders the 3DGS
//! material pipelines read), [`nerfstudio`] (`transforms.json`) and [`gltf`] (packed textures),
//! all on the cameras written here.
//!
//! Conventions, chosen so that [`colmap::read`](super::colmap::read) reads an export back as
//! the same cameras and depth maps:
//! - Cameras: one `PINHOLE` camera per view, at the size of the view's ORIGINAL image
//!   (`image_width x image_height` of its [`ViewGrid`]). This project's grid intrinsics use
//!   `grid_u = (image_u + 0.5) * scale_x - 0.5 + offset_x` with pixel centres at integers;
//!   COLMAP puts the centre of the top-left pixel at (0.5, 0.5), so `colmap_u = image_u + 0.5`
//!   and `grid_u = colmap_u * scale_x - 0.5 + offset_x`. Hence `fx = fx_grid / scale_x` and
//!   `cx = (cx_grid + 0.5 - offset_x) / scale_x`, the same per axis for y: the exact inverse of
//!   the reader. COLMAP's pinhole has no skew, so a camera with skew is refused.
//! - Poses: the camera-from-world `[R | t]` is COLMAP's `cam_from_world`; `R` becomes a unit
//!   Hamilton quaternion `(qw, qx, qy, qz)` with `qw >= 0`. Camera and image ids are the view
//!   index + 1.
//! - Image names: `opts.image_names` when given, else view name + `opts.image_extension`. They
//!   must be relative, without `..` or whitespace (COLMAP cuts names at the first space).
//! - Depth maps: `<depth_dir>/<image name>.geometric.bin`, an ASCII header
//!   `width&height&1&` and little-endian f32 in row-major `[H, W]` order, as COLMAP's
//!   `Mat<float>::Write` lays them out; 0 where there is no valid depth. COLMAP depth maps cover
//!   the whole image, so a grid with padding or a crop (offsets, or a scale that does not fill
//!   the grid) is resampled, nearest pixel, onto the whole-image grid of
//!   `round(image_width * scale_x) x round(image_height * scale_y)` pixels; a whole-image grid
//!   is written as it is. Depth is along the optical axis, so the values need no change.
//!   Only what the reader (and tools that read COLMAP depth maps) need is written: COLMAP's
//!   own `stereo_fusion` also wants the images, normal maps and `.cfg` files of a workspace.
//! - Points: the confident points, as the consensus picks them: finite point and confidence,
//!   on the image (not padding), and `world_points_conf >=` the `conf_quantile` quantile of
//!   those candidates' confidences pooled over views ([`confidence::quantile`]). At most
//!   `max_points` are kept by an even, deterministic stride over the candidates in view then
//!   pixel order.
//! - Colours: see [`Colors`]; values in `[0, 1]` become `round(255 * v)` with no transfer
//!   curve applied, so pass display-encoded (sRGB) values, e.g. images as
//!   [`read_image`](crate::io::image::read_image) returns them; grey 128 without colours.

use std::collections::HashSet;
use std::io::Write;
use std::path::{Component, Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use crate::camera::Camera;
use crate::consensus::confidence::{self, TAU_C};
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::grid::ViewGrid;
use crate::io::atomic::write_atomic;
use crate::map::{round_to_pixel, Map};

mod colmap_bin;
pub mod gltf;
pub mod materials;
pub mod nerfstudio;
#[cfg(test)]
mod testing;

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
    /// of its [`ViewGrid`], e.g. the input photos), read bilinearly where the point's grid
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

/// Options of [`write_ply`].
pub type PlyExport<'a> = PointOptions<'a>;

/// Options of [`write_colmap`].
#[derive(Clone, Debug)]
pub struct ColmapExport<'a> {
    /// The points of `points3D.txt`.
    pub points: PointOptions<'a>,
    /// One image file name per view (may hold folders, as COLMAP names do); default: view name
    /// + `image_extension`.
    pub image_names: Option<&'a [String]>,
    /// Appended to view names when `image_names` is not given (default `.png`).
    pub image_extension: String,
    /// Whether to write the dense depth maps (default true).
    pub depth_maps: bool,
    /// Folder of the depth maps; default `<dir>/../stereo/depth_maps` (the parent of the model
    /// folder, as the CLI's reader defaults to).
    pub depth_dir: Option<PathBuf>,
    /// Whether to write the binary model (`cameras.bin`, `images.bin`, `points3D.bin`) beside
    /// the text one (default true): the 3DGS loaders try `.bin` first, people read `.txt`.
    pub binary: bool,
}

impl Default for ColmapExport<'_> {
    fn default() -> Self {
        ColmapExport {
            points: PointOptions::default(),
            image_names: None,
            image_extension: ".png".into(),
            depth_maps: true,
            depth_dir: None,
            binary: true,
        }
    }
}

/// What [`write_colmap`] wrote.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ColmapSummary {
    /// The model folder (`cameras.txt`, `images.txt`, `points3D.txt`).
    pub model_dir: PathBuf,
    /// Cameras = images = views.
    pub images: usize,
    /// Points in `points3D.txt`.
    pub points: usize,
    /// Confident points before the `max_points` cap.
    pub points_confident: usize,
    /// The raw confidence a point needed (`-inf` when there were no candidates).
    pub confidence_threshold: f32,
    /// The depth-map folder, when depth maps were written.
    pub depth_dir: Option<PathBuf>,
    /// Depth-map size per view (`[width, height]`), empty when none were written.
    pub depth_map_sizes: Vec<[usize; 2]>,
}

/// Writes a COLMAP model of `g` into `dir` (`cameras.txt`, `images.txt`, `points3D.txt` and,
/// with `opts.binary`, the same as `.bin`) and, with `opts.depth_maps`, one
/// `<image name>.geometric.bin` depth map per view (see the module docs for every convention).
/// Each file is written atomically; nothing is written when the inputs are refused.
pub fn write_colmap(dir: &Path, g: &Geometry, opts: &ColmapExport) -> Result<ColmapSummary> {
    check_geometry(g)?;
    let names = image_names(g, opts)?;
    let pinholes = pinholes(g)?;
    let points = select_points(g, &opts.points)?;
    let depth = if opts.depth_maps {
        let dir = opts.depth_dir.clone().unwrap_or_else(|| {
            dir.parent()
                .map(|p| p.join("stereo").join("depth_maps"))
                .unwrap_or_else(|| PathBuf::from("stereo/depth_maps"))
        });
        let maps: Vec<(usize, usize, Vec<f32>)> = (0..g.num_views())
            .into_par_iter()
            .map(|s| colmap_depth_map(g, s))
            .collect();
        Some((dir, maps))
    } else {
        None
    };

    let cameras_path = dir.join("cameras.txt");
    write_atomic(&cameras_path, |w| {
        writeln!(w, "# Camera list with one line of data per camera:")?;
        writeln!(w, "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]")?;
        writeln!(w, "# Number of cameras: {}", g.num_views())?;
        for (i, (p, v)) in pinholes.iter().zip(&g.views).enumerate() {
            writeln!(
                w,
                "{} PINHOLE {} {} {} {} {} {}",
                i + 1,
                v.image_width,
                v.image_height,
                p.k[0],
                p.k[1],
                p.k[2],
                p.k[3]
            )?;
        }
        Ok(())
    })?;

    let images_path = dir.join("images.txt");
    write_atomic(&images_path, |w| {
        writeln!(w, "# Image list with two lines of data per image:")?;
        writeln!(
            w,
            "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME"
        )?;
        writeln!(w, "#   POINTS2D[] as (X, Y, POINT3D_ID)")?;
        writeln!(
            w,
            "# Number of images: {}, mean observations per image: 0",
            g.num_views()
        )?;
        for (i, (p, name)) in pinholes.iter().zip(&names).enumerate() {
            let (q, t) = (p.q, p.t);
            writeln!(
                w,
                "{} {} {} {} {} {} {} {} {} {name}",
                i + 1,
                q[0],
                q[1],
                q[2],
                q[3],
                t[0],
                t[1],
                t[2],
                i + 1
            )?;
            writeln!(w)?;
        }
        Ok(())
    })?;

    let points_path = dir.join("points3D.txt");
    write_atomic(&points_path, |w| {
        writeln!(w, "# 3D point list with one line of data per point:")?;
        writeln!(
            w,
            "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)"
        )?;
        writeln!(
            w,
            "# Number of points: {}, mean track length: 0",
            points.pos.len()
        )?;
        for (i, (p, c)) in points.pos.iter().zip(&points.rgb).enumerate() {
            writeln!(
                w,
                "{} {} {} {} {} {} {} 0",
                i + 1,
                p[0],
                p[1],
                p[2],
                c[0],
                c[1],
                c[2]
            )?;
        }
        Ok(())
    })?;

    if opts.binary {
        colmap_bin::write(dir, g, &pinholes, &names, &points)?;
    }

    let mut sizes = Vec::new();
    let depth_dir = match depth {
        None => None,
        Some((depth_dir, maps)) => {
            for (name, (w, h, values)) in names.iter().zip(&maps) {
                let path = depth_dir.join(format!("{name}.geometric.bin"));
                write_atomic(&path, |out| {
                    write!(out, "{w}&{h}&1&")?;
                    let bytes: &[u8] = bytemuck::cast_slice(values.as_slice());
                    if cfg!(target_endian = "little") {
                        out.write_all(bytes)
                    } else {
                        values
                            .iter()
                            .try_for_each(|v| out.write_all(&v.to_le_bytes()))
                    }
                })?;
                sizes.push([*w, *h]);
            }
            Some(depth_dir)
        }
    };

    Ok(ColmapSummary {
        model_dir: dir.to_path_buf(),
        images: g.num_views(),
        points: points.pos.len(),
        points_confident: points.confident,
        confidence_threshold: points.threshold,
        depth_dir,
        depth_map_sizes: sizes,
    })
}

/// Writes the confident points of `g` (see the module docs) as a binary little-endian PLY with
/// `float x, y, z` and `uchar red, green, blue`, which MeshLab, CloudCompare and Blender read;
/// returns the number of points written.
pub fn write_ply(path: &Path, g: &Geometry, opts: &PlyExport) -> Result<usize> {
    check_geometry(g)?;
    let points = select_points(g, opts)?;
    let n = points.pos.len();
    write_atomic(path, |w| {
        w.write_all(ply_header(n).as_bytes())?;
        for (p, c) in points.pos.iter().zip(&points.rgb) {
            for v in p {
                w.write_all(&v.to_le_bytes())?;
            }
            w.write_all(c)?;
        }
        Ok(())
    })?;
    Ok(n)
}

/// The PLY header for `n` vertices.
fn ply_header(n: usize) -> String {
    format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by geoid\nelement vertex {n}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
}

/// Shapes, cameras and grids that both exports need.
fn check_geometry(g: &Geometry) -> Result<()> {
    if g.num_views() == 0 || g.width == 0 || g.height == 0 {
        return Err(Error::input(format!(
            "geometry is empty ({} views of {}x{}): nothing to export",
            g.num_views(),
            g.width,
            g.height
        )));
    }
    g.validate()?;
    if let Some(v) = g.views.iter().find(|v| !v.is_valid()) {
        return Err(Error::input(format!(
            "geometry: view `{}` has an unusable grid map (scale {} x {}, offset {} x {}, image \
             {}x{})",
            v.name, v.scale_x, v.scale_y, v.offset_x, v.offset_y, v.image_width, v.image_height
        )));
    }
    Ok(())
}

/// A view's camera in COLMAP's terms.
struct Pinhole {
    /// `fx, fy, cx, cy` in COLMAP's pixel convention on the original image.
    k: [f64; 4],
    /// `qw, qx, qy, qz` of `cam_from_world`.
    q: [f64; 4],
    t: [f64; 3],
}

/// Every view's camera in COLMAP's terms, or the first that COLMAP cannot represent.
fn pinholes(g: &Geometry) -> Result<Vec<Pinhole>> {
    g.cameras
        .iter()
        .zip(&g.views)
        .map(|(c, v)| colmap_camera(c, v))
        .collect()
}

/// Converts one camera (see the module docs), refusing what COLMAP cannot represent.
fn colmap_camera(cam: &Camera, v: &ViewGrid) -> Result<Pinhole> {
    let k = &cam.intrinsic;
    if k[0][1].abs() > 1e-6 * k[0][0] {
        return Err(Error::input(format!(
            "camera of view `{}` has skew {} (K[0][1]); COLMAP's PINHOLE model has none",
            v.name, k[0][1]
        )));
    }
    let e = &cam.extrinsic;
    let r: [[f64; 3]; 3] = std::array::from_fn(|i| [e[i][0], e[i][1], e[i][2]]);
    let q = quaternion(&r).ok_or_else(|| {
        Error::input(format!(
            "camera of view `{}`: the extrinsic's 3x3 part {r:?} is not a rotation \
             (R R^T != I or det R < 0 beyond 1e-4), which a COLMAP pose must be",
            v.name
        ))
    })?;
    Ok(Pinhole {
        k: [
            k[0][0] / v.scale_x,
            k[1][1] / v.scale_y,
            (k[0][2] + 0.5 - v.offset_x) / v.scale_x,
            (k[1][2] + 0.5 - v.offset_y) / v.scale_y,
        ],
        q,
        t: [e[0][3], e[1][3], e[2][3]],
    })
}

/// The unit quaternion `(w, x, y, z)`, `w >= 0`, of a rotation matrix (Shepperd's method), or
/// `None` when `r` is not a rotation within 1e-4.
fn quaternion(r: &[[f64; 3]; 3]) -> Option<[f64; 4]> {
    let mut worst: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
            worst = worst.max((dot - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    if !(worst <= 1e-4 && det > 0.0) {
        return None;
    }
    let tr = r[0][0] + r[1][1] + r[2][2];
    let q = if tr > 0.0 {
        let s = 2.0 * (tr + 1.0).sqrt();
        [
            s / 4.0,
            (r[2][1] - r[1][2]) / s,
            (r[0][2] - r[2][0]) / s,
            (r[1][0] - r[0][1]) / s,
        ]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = 2.0 * (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt();
        [
            (r[2][1] - r[1][2]) / s,
            s / 4.0,
            (r[0][1] + r[1][0]) / s,
            (r[0][2] + r[2][0]) / s,
        ]
    } else if r[1][1] > r[2][2] {
        let s = 2.0 * (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt();
        [
            (r[0][2] - r[2][0]) / s,
            (r[0][1] + r[1][0]) / s,
            s / 4.0,
            (r[1][2] + r[2][1]) / s,
        ]
    } else {
        let s = 2.0 * (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt();
        [
            (r[1][0] - r[0][1]) / s,
            (r[0][2] + r[2][0]) / s,
            (r[1][2] + r[2][1]) / s,
            s / 4.0,
        ]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    Some(q.map(|v| sign * v / n))
}

/// The image file names, checked for what COLMAP and the file system need.
fn image_names(g: &Geometry, opts: &ColmapExport) -> Result<Vec<String>> {
    let names: Vec<String> = match opts.image_names {
        Some(n) if n.len() != g.num_views() => {
            return Err(Error::input(format!(
                "COLMAP export: {} image names for {} views",
                n.len(),
                g.num_views()
            )))
        }
        Some(n) => n.to_vec(),
        None => g
            .views
            .iter()
            .map(|v| format!("{}{}", v.name, opts.image_extension))
            .collect(),
    };
    let mut seen = HashSet::new();
    for name in &names {
        let bad = |why: &str| Error::input(format!("COLMAP export: image name {name:?} {why}"));
        if name.is_empty() {
            return Err(bad("is empty"));
        }
        if name.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(bad(
                "holds whitespace or control characters, which COLMAP's text format cannot \
                 carry (it cuts names at the first space); pass other image names",
            ));
        }
        if Path::new(name)
            .components()
            .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
        {
            return Err(bad(
                "must be a relative path without `..` (depth maps are written under it)",
            ));
        }
        if !seen.insert(name.as_str()) {
            return Err(bad("appears twice"));
        }
    }
    Ok(names)
}

/// View `s`'s depth map as COLMAP keeps it: `(width, height, [H, W] values)`, 0 = no depth,
/// on the whole-image grid (resampled, nearest pixel, when the view's grid is not one).
fn colmap_depth_map(g: &Geometry, s: usize) -> (usize, usize, Vec<f32>) {
    let v = &g.views[s];
    let n = g.pixels_per_view();
    let depth = &g.depth[s * n..(s + 1) * n];
    let valid = |z: f32| if z.is_finite() && z > 0.0 { z } else { 0.0 };
    let dw = ((v.image_width as f64 * v.scale_x).round() as usize).max(1);
    let dh = ((v.image_height as f64 * v.scale_y).round() as usize).max(1);
    let target = ViewGrid::whole_image(v.name.clone(), v.image_width, v.image_height, dw, dh);
    let whole = (dw, dh) == (g.width, g.height)
        && v.offset_x == 0.0
        && v.offset_y == 0.0
        && target.scale_x == v.scale_x
        && target.scale_y == v.scale_y;
    if whole {
        return (dw, dh, depth.iter().map(|&z| valid(z)).collect());
    }
    let map = target.affine_to(v);
    let mut out = Vec::with_capacity(dw * dh);
    for y in 0..dh {
        for x in 0..dw {
            let (u, vv) = map.apply(x as f64, y as f64);
            out.push(round_to_pixel(g.width, g.height, u, vv).map_or(0.0, |i| valid(depth[i])));
        }
    }
    (dw, dh, out)
}

/// The exported points.
struct Selected {
    pos: Vec<[f32; 3]>,
    rgb: Vec<[u8; 3]>,
    /// Points that passed the confidence filter (before the cap).
    confident: usize,
    threshold: f32,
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
fn keep(c: usize, k: usize, n: usize) -> bool {
    if n == 0 {
        return false;
    }
    let (c, k, n) = (c as u128, k as u128, n as u128);
    (c + 1) * k / n > c * k / n
}

/// The confident points (see the module docs) and their colours.
fn select_points(g: &Geometry, opts: &PointOptions) -> Result<Selected> {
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
    let threshold = confidence::quantile(&parts, q);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::colmap;
    use crate::synthetic::{generate, SyntheticConfig};

    fn tiny() -> Geometry {
        generate(&SyntheticConfig {
            views: 3,
            image_width: 48,
            image_height: 36,
            width: 24,
            height: 18,
            pred_width: 16,
            pred_height: 12,
            ..SyntheticConfig::default()
        })
        .geometry
    }

    fn identity(k: [[f64; 3]; 3]) -> Camera {
        Camera {
            extrinsic: [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ],
            intrinsic: k,
        }
    }

    fn max_diff<'a>(
        a: impl IntoIterator<Item = &'a f64>,
        b: impl IntoIterator<Item = &'a f64>,
    ) -> f64 {
        a.into_iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn colmap_export_reads_back_as_the_same_cameras_and_depth() {
        let g = tiny();
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("sparse");
        let sum = write_colmap(&model, &g, &ColmapExport::default()).unwrap();
        let depth_dir = dir.path().join("stereo").join("depth_maps");
        assert_eq!(sum.depth_dir.as_deref(), Some(depth_dir.as_path()));
        assert_eq!(sum.images, 3);
        assert_eq!(sum.depth_map_sizes, vec![[24, 18]; 3]);
        assert!(depth_dir.join("img_002.png.geometric.bin").is_file());

        let back = colmap::read(&model, &depth_dir).unwrap();
        // Names (stems of `img_00i.png`), image sizes, grid maps and grid size.
        assert_eq!(back.views, g.views);
        assert_eq!((back.width, back.height), (24, 18));
        for (a, b) in back.cameras.iter().zip(&g.cameras) {
            let e = max_diff(a.extrinsic.iter().flatten(), b.extrinsic.iter().flatten());
            let k = max_diff(a.intrinsic.iter().flatten(), b.intrinsic.iter().flatten());
            assert!(e < 1e-6 && k < 1e-4, "extrinsic {e}, intrinsic {k}");
        }
        // Every ray of the closed room hits, so every depth is valid and comes back bit-exact.
        assert!(g.depth.iter().all(|z| z.is_finite() && *z > 0.0));
        assert_eq!(back.depth, g.depth);
        // ... and unprojects to the same world points.
        let worst = back
            .world_points
            .iter()
            .zip(&g.world_points)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "{worst}");

        // points3D.txt: the confident 35 % quantile cut, one line per point, grey, error 0.
        let conf: Vec<f32> = g.world_points_conf.to_vec();
        let thr = confidence::quantile(&[&conf], 0.35);
        let want = conf.iter().filter(|&&c| c >= thr).count();
        assert_eq!((sum.points, sum.points_confident), (want, want));
        assert_eq!(sum.confidence_threshold, thr);
        let text = std::fs::read_to_string(model.join("points3D.txt")).unwrap();
        let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(lines.len(), want);
        let f: Vec<&str> = lines[0].split(' ').collect();
        assert_eq!(f.len(), 8);
        assert_eq!(
            (f[0], f[4], f[5], f[6], f[7]),
            ("1", "128", "128", "128", "0")
        );
    }

    #[test]
    fn padded_grid_converts_intrinsics_by_hand_and_resamples_depth() {
        // A 40x30 image at scale 0.5 (20x15) padded by 3 rows top and bottom: a 20x21 grid.
        let view = ViewGrid {
            name: "v".into(),
            image_width: 40,
            image_height: 30,
            scale_x: 0.5,
            scale_y: 0.5,
            offset_x: 0.0,
            offset_y: 3.0,
        };
        let k = [[50.0, 0.0, 9.75], [0.0, 40.0, 10.25], [0.0, 0.0, 1.0]];
        let (w, h) = (20, 21);
        let depth: Vec<f32> = (0..w * h)
            .map(|i| 1.0 + (i / w) as f32 + 0.01 * (i % w) as f32)
            .collect();
        let g = Geometry::from_depth(vec![view], w, h, depth, None, vec![identity(k)]);
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("m");
        let sum = write_colmap(&model, &g, &ColmapExport::default()).unwrap();
        assert_eq!(sum.depth_map_sizes, vec![[20, 15]]);

        // fx = 50 / 0.5 = 100, fy = 40 / 0.5 = 80; cx = (9.75 + 0.5 - 0) / 0.5 = 20.5,
        // cy = (10.25 + 0.5 - 3) / 0.5 = 15.5: COLMAP's centre of image pixel (20, 15), which
        // the padded grid puts at (9.75, 10.25).
        let cams = std::fs::read_to_string(model.join("cameras.txt")).unwrap();
        assert_eq!(
            cams.lines().last(),
            Some("1 PINHOLE 40 30 100 80 20.5 15.5")
        );
        let images = std::fs::read_to_string(model.join("images.txt")).unwrap();
        let data: Vec<&str> = images.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(data, ["1 1 0 0 0 0 0 0 1 v.png", ""]);

        // The depth map covers the image only: its row r is grid row r + 3.
        let back = colmap::read(&model, &dir.path().join("stereo/depth_maps")).unwrap();
        assert_eq!((back.width, back.height), (20, 15));
        assert_eq!(
            back.cameras[0].intrinsic,
            [[50.0, 0.0, 9.75], [0.0, 40.0, 7.25], [0.0, 0.0, 1.0]]
        );
        for r in 0..15 {
            for c in 0..20 {
                assert_eq!(back.depth[r * 20 + c], g.depth[(r + 3) * 20 + c]);
            }
        }
        // The same world point at (5, 0) there and (5, 3) here: depth 4.05.
        let p = &back.world_points[5 * 3..5 * 3 + 3];
        let i = 3 * 20 + 5;
        let q = &g.world_points[i * 3..i * 3 + 3];
        assert!(
            p.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-6),
            "{p:?} {q:?}"
        );
    }

    #[test]
    fn ply_header_count_and_first_vertex() {
        // 2x2 grid over a 4x4 image; identity pose; depth 2; confidence 1, 2, 3, 4.
        let k = [[2.0, 0.0, 0.5], [0.0, 2.0, 0.5], [0.0, 0.0, 1.0]];
        let view = ViewGrid::whole_image("p", 4, 4, 2, 2);
        let g = Geometry::from_depth(
            vec![view],
            2,
            2,
            vec![2.0; 4],
            Some(vec![1.0, 2.0, 3.0, 4.0]),
            vec![identity(k)],
        );
        let grid_colors = [Map {
            width: 2,
            height: 2,
            channels: 3,
            data: vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.2, 0.2, 0.2].into(),
        }];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("points.ply");
        let opts = PlyExport {
            colors: Colors::Grid(&grid_colors),
            ..PlyExport::default()
        };
        // quantile(1, 2, 3, 4; 0.35) = 1 + 0.35 * 3 = 2.05: pixels 2 and 3 are kept.
        assert_eq!(write_ply(&path, &g, &opts).unwrap(), 2);
        let bytes = std::fs::read(&path).unwrap();
        let header = "ply\nformat binary_little_endian 1.0\ncomment written by geoid\n\
                      element vertex 2\nproperty float x\nproperty float y\nproperty float z\n\
                      property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
        assert_eq!(&bytes[..header.len()], header.as_bytes());
        assert_eq!(bytes.len(), header.len() + 2 * 15);
        // Pixel (0, 1) at depth 2: ((0 - 0.5) / 2 * 2, (1 - 0.5) / 2 * 2, 2) = (-0.5, 0.5, 2);
        // colour (1, 0.5, 0) -> (255, 128, 0) (127.5 rounds up).
        let v = &bytes[header.len()..header.len() + 15];
        let f = |i: usize| f32::from_le_bytes(v[i * 4..i * 4 + 4].try_into().unwrap());
        assert_eq!((f(0), f(1), f(2)), (-0.5, 0.5, 2.0));
        assert_eq!(&v[12..], &[255, 128, 0]);

        // Colours from the 4x4 image, grey: grid (0, 1) is image (0.5, 2.5), bilinear of
        // 0.1 col + 0.2 row = 0.05 + 0.5 = 0.55 -> round(140.25) = 140.
        let image_colors = [Map {
            width: 4,
            height: 4,
            channels: 1,
            data: (0..16)
                .map(|i| 0.1 * (i % 4) as f32 + 0.2 * (i / 4) as f32)
                .collect(),
        }];
        let opts = PlyExport {
            colors: Colors::Image(&image_colors),
            max_points: 1,
            ..PlyExport::default()
        };
        assert_eq!(write_ply(&path, &g, &opts).unwrap(), 1);
        let bytes = std::fs::read(&path).unwrap();
        let header = header.replace("vertex 2", "vertex 1");
        assert_eq!(bytes.len(), header.len() + 15);
        // With one of two kept, the stride keeps the second: pixel (1, 1), (0.5, 0.5, 2),
        // image (2.5, 2.5) -> 0.25 + 0.5 = 0.75 -> round(191.25) = 191.
        let v = &bytes[header.len()..];
        let f = |i: usize| f32::from_le_bytes(v[i * 4..i * 4 + 4].try_into().unwrap());
        assert_eq!((f(0), f(1), f(2)), (0.5, 0.5, 2.0));
        assert_eq!(&v[12..], &[191, 191, 191]);

        // A colour map of the wrong size names the view.
        let opts = PlyExport {
            colors: Colors::Image(&grid_colors),
            ..PlyExport::default()
        };
        let err = write_ply(&path, &g, &opts).unwrap_err().to_string();
        assert!(err.contains("view `p`") && err.contains("4x4"), "{err}");
    }

    /// One view of 4x3 pixels with confidence 1..=12; pixel 6 (confidence 7) has no point and
    /// pixel 11 has a NaN confidence.
    fn hand_confidences(offset_x: f64, image_width: u32) -> Geometry {
        let (w, h) = (4, 3);
        let mut world_points: Vec<f32> = (0..w * h).flat_map(|i| [i as f32, 0.0, 1.0]).collect();
        world_points[6 * 3] = f32::NAN;
        let mut conf: Vec<f32> = (1..=12).map(|c| c as f32).collect();
        conf[11] = f32::NAN;
        let k = [[4.0, 0.0, 1.5], [0.0, 4.0, 1.0], [0.0, 0.0, 1.0]];
        Geometry {
            views: vec![ViewGrid {
                name: "c".into(),
                image_width,
                image_height: 3,
                scale_x: 1.0,
                scale_y: 1.0,
                offset_x,
                offset_y: 0.0,
            }],
            width: w,
            height: h,
            world_points: world_points.into(),
            world_points_conf: conf.clone().into(),
            depth: vec![1.0; w * h].into(),
            depth_conf: conf.into(),
            cameras: vec![identity(k)],
        }
    }

    #[test]
    fn quantile_and_cap_keep_the_hand_counted_points() {
        let g = hand_confidences(0.0, 4);
        let conf_of = |s: &Selected| -> Vec<f32> {
            s.pos.iter().map(|p| p[0] + 1.0).collect() // point x = pixel = confidence - 1
        };
        // Candidates 1..=11 without 7: np.quantile(.., 0.35) at 0.35 * 9 = 3.15 -> 4.15.
        let s = select_points(&g, &PointOptions::default()).unwrap();
        assert!((s.threshold - 4.15).abs() < 1e-6, "{}", s.threshold);
        assert_eq!(s.confident, 6);
        assert_eq!(conf_of(&s), [5.0, 6.0, 8.0, 9.0, 10.0, 11.0]);
        // At most 4: the even stride keeps candidates 1, 2, 4, 5 of 0..6.
        let opts = PointOptions {
            max_points: 4,
            ..PointOptions::default()
        };
        let s = select_points(&g, &opts).unwrap();
        assert_eq!((s.confident, s.pos.len()), (6, 4));
        assert_eq!(conf_of(&s), [6.0, 8.0, 10.0, 11.0]);
        assert!(s.rgb.iter().all(|c| *c == [128; 3]));
        // Quantile 0 keeps every candidate, 1 only the most confident.
        let at = |q: f64| {
            let opts = PointOptions {
                conf_quantile: q,
                ..PointOptions::default()
            };
            select_points(&g, &opts).unwrap().pos.len()
        };
        assert_eq!((at(0.0), at(1.0)), (10, 1));
        assert!(select_points(
            &g,
            &PointOptions {
                conf_quantile: 1.5,
                ..PointOptions::default()
            }
        )
        .is_err());

        // Column 0 on padding (a 3-wide image shifted by one grid pixel): candidates 2, 3, 4,
        // 6, 8, 10, 11; at 0.35 * 6 = 2.1 -> 4.2; kept 6, 8, 10, 11.
        let g = hand_confidences(1.0, 3);
        let s = select_points(&g, &PointOptions::default()).unwrap();
        assert!((s.threshold - 4.2).abs() < 1e-6, "{}", s.threshold);
        assert_eq!(conf_of(&s), [6.0, 8.0, 10.0, 11.0]);
    }

    #[test]
    fn stride_keeps_exactly_k_evenly() {
        for (n, k) in [(10, 3), (7, 7), (1_000_003, 200_000), (5, 0), (1, 1)] {
            let kept: Vec<usize> = (0..n).filter(|&c| keep(c, k, n)).collect();
            assert_eq!(kept.len(), k, "n = {n}, k = {k}");
            if k > 1 {
                let gaps: Vec<usize> = kept.windows(2).map(|w| w[1] - w[0]).collect();
                let (lo, hi) = (n / k, n.div_ceil(k));
                assert!(gaps.iter().all(|&g| g == lo || g == hi), "n = {n}, k = {k}");
            }
        }
    }

    /// The rotation of a unit quaternion, as COLMAP (and the reader) build it.
    fn rotation_of(q: [f64; 4]) -> [[f64; 3]; 3] {
        crate::geometry::colmap::rotation(q).expect("a unit quaternion")
    }

    #[test]
    fn quaternions_round_trip_through_every_branch() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        // 90 degrees about z: (h, 0, 0, h), as in the reader's tests.
        let q = quaternion(&[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).unwrap();
        assert!(max_diff(&q, &[h, 0.0, 0.0, h]) < 1e-15, "{q:?}");
        let mut rs = vec![
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]], // 180 about x
            [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]], // 180 about y
            [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]], // 180 about z
            [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],   // 120 about (1,1,1)
        ];
        rs.extend(tiny().cameras.iter().map(|c| {
            let e = c.extrinsic;
            std::array::from_fn(|i| [e[i][0], e[i][1], e[i][2]])
        }));
        for r in &rs {
            let q = quaternion(r).unwrap();
            assert!(q[0] >= 0.0 && (q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
            let back = rotation_of(q);
            assert!(
                max_diff(back.iter().flatten(), r.iter().flatten()) < 1e-12,
                "{r:?}"
            );
        }
        // A reflection and a scaled matrix are not rotations.
        assert!(quaternion(&[[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).is_none());
        assert!(quaternion(&[[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]]).is_none());
    }

    #[test]
    fn bad_inputs_are_refused_naming_the_view_or_file() {
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("sparse");
        let opts = ColmapExport::default();

        let mut g = tiny();
        g.cameras[1].extrinsic[0][3] = f64::NAN;
        let err = write_colmap(&model, &g, &opts).unwrap_err().to_string();
        assert!(
            err.contains("`img_001`") && err.contains("non-finite"),
            "{err}"
        );
        let err = write_ply(&dir.path().join("p.ply"), &g, &PlyExport::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("`img_001`"), "{err}");
        // Nothing was written.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);

        let mut g = tiny();
        g.cameras[2].intrinsic[0][1] = 0.5;
        let err = write_colmap(&model, &g, &opts).unwrap_err().to_string();
        assert!(err.contains("`img_002`") && err.contains("skew"), "{err}");

        let mut g = tiny();
        g.cameras[0].extrinsic[0][0] *= 1.1;
        let err = write_colmap(&model, &g, &opts).unwrap_err().to_string();
        assert!(
            err.contains("`img_000`") && err.contains("not a rotation"),
            "{err}"
        );

        let g = tiny();
        let names = ["a.png".to_string(), "b c.png".into(), "d.png".into()];
        let bad = ColmapExport {
            image_names: Some(&names),
            ..ColmapExport::default()
        };
        let err = write_colmap(&model, &g, &bad).unwrap_err().to_string();
        assert!(
            err.contains("\"b c.png\"") && err.contains("whitespace"),
            "{err}"
        );
        let names = ["a.png".to_string(), "../b.png".into(), "d.png".into()];
        let bad = ColmapExport {
            image_names: Some(&names),
            ..ColmapExport::default()
        };
        let err = write_colmap(&model, &g, &bad).unwrap_err().to_string();
        assert!(err.contains("\"../b.png\"") && err.contains(".."), "{err}");

        let empty = Geometry {
            views: vec![],
            width: 0,
            height: 0,
            world_points: vec![].into(),
            world_points_conf: vec![].into(),
            depth: vec![].into(),
            depth_conf: vec![].into(),
            cameras: vec![],
        };
        let err = write_colmap(&model, &empty, &opts).unwrap_err().to_string();
        assert!(err.contains("empty"), "{err}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);

        // A model folder that cannot be created (under a regular file) names it.
        let file = dir.path().join("file.txt");
        std::fs::write(&file, b"x").unwrap();
        let under = file.join("sparse");
        let err = write_colmap(&under, &g, &opts).unwrap_err();
        assert!(matches!(err, Error::Io { .. }), "{err}");
        assert!(
            err.to_string().contains(&under.display().to_string()),
            "{err}"
        );
        let err = write_ply(&under.join("p.ply"), &g, &PlyExport::default()).unwrap_err();
        assert!(err.to_string().contains("file.txt"), "{err}");
    }

    #[test]
    fn custom_names_and_depth_folder() {
        let g = tiny();
        let dir = tempfile::tempdir().unwrap();
        let names = [
            "x/img_000.jpg".to_string(),
            "img_001.jpg".into(),
            "z.jpg".into(),
        ];
        let depth_dir = dir.path().join("dm");
        let opts = ColmapExport {
            image_names: Some(&names),
            depth_dir: Some(depth_dir.clone()),
            points: PointOptions {
                max_points: 10,
                ..PointOptions::default()
            },
            ..ColmapExport::default()
        };
        let sum = write_colmap(dir.path(), &g, &opts).unwrap();
        assert_eq!(sum.points, 10);
        assert!(depth_dir.join("x/img_000.jpg.geometric.bin").is_file());
        let back = colmap::read(dir.path(), &depth_dir).unwrap();
        // Read back ordered by image name and named by stem.
        let got: Vec<&str> = back.views.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(got, ["img_001", "img_000", "z"]);
        assert_eq!(back.depth[..24 * 18], g.depth[24 * 18..2 * 24 * 18]);

        // Without depth maps, only the model.
        let other = dir.path().join("m2");
        let opts = ColmapExport {
            depth_maps: false,
            ..ColmapExport::default()
        };
        let sum = write_colmap(&other, &g, &opts).unwrap();
        assert!(sum.depth_dir.is_none() && sum.depth_map_sizes.is_empty());
        assert!(!dir.path().join("stereo").exists());
    }
}
