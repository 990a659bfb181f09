//! The COLMAP model in text form, the dense depth maps, and the camera conversions the other
//! exports share (see the conventions in the [module docs](super)).

use std::collections::HashSet;
use std::io::Write;
use std::path::{Component, Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use super::cameras::pinholes;
use super::check::check_geometry;
use super::colmap_bin;
use super::points::{select_points, PointOptions};
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::grid::ViewGrid;
use crate::io::atomic::write_atomic;
use crate::map::round_to_pixel;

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
pub(crate) fn colmap_depth_map(g: &Geometry, s: usize) -> (usize, usize, Vec<f32>) {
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
