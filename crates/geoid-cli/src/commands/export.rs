//! `geoid export`: geometry in the formats other 3D tools open.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;
use geoid_core::geometry::export::{
    write_colmap_text, write_ply, ColmapExport, Colors, PointOptions, MAX_POINTS,
};
use geoid_core::geometry::Geometry;
use geoid_core::io::image::read_image;
use geoid_core::io::photos::list_images;
use geoid_core::map::Map;

use crate::inputs::{check_output, read_geometry};

/// The export formats.
#[derive(Subcommand)]
pub enum Export {
    /// A COLMAP text model (cameras.txt, images.txt, points3D.txt; PINHOLE cameras on the
    /// original images) and, unless --no-depth-maps, dense depth maps in COLMAP's .bin format
    /// under OUT/../stereo/depth_maps, so COLMAP, nerfstudio or gsplat tools take the scene.
    Colmap(Args),
    /// A binary PLY point cloud (x, y, z, red, green, blue) of the confident points.
    Ply(Args),
}

/// Options of both exports.
#[derive(clap::Args)]
pub struct Args {
    /// Geometry: geometry.safetensors, a VGGT predictions.npz or a COLMAP model folder.
    #[arg(long, value_name = "FILE|DIR")]
    pub geometry: PathBuf,
    /// Output: a folder (colmap) or a .ply file (ply).
    #[arg(long, value_name = "PATH")]
    pub out: PathBuf,
    /// The photos: points take their colours, and COLMAP images their file names.
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// Keep points with confidence at or above this quantile (pooled over views).
    #[arg(long, default_value_t = 0.35)]
    pub conf_quantile: f64,
    /// At most this many points (an even stride over the confident ones).
    #[arg(long, default_value_t = MAX_POINTS)]
    pub max_points: usize,
    /// colmap: no depth maps.
    #[arg(long)]
    pub no_depth_maps: bool,
}

/// The photos of the geometry's views, by name, with their file names.
fn photos(g: &Geometry, dir: &std::path::Path) -> Result<(Vec<Map>, Vec<String>)> {
    let listed = list_images(dir)?;
    let mut maps = Vec::new();
    let mut names = Vec::new();
    for v in &g.views {
        let img = listed.iter().find(|i| i.name == v.name).with_context(|| {
            format!(
                "{}: no image named {} for the geometry's view",
                dir.display(),
                v.name
            )
        })?;
        maps.push(read_image(&img.path)?);
        names.push(
            img.path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        );
    }
    Ok((maps, names))
}

/// Runs an export.
pub fn run(e: Export) -> Result<()> {
    let (a, colmap) = match e {
        Export::Colmap(a) => (a, true),
        Export::Ply(a) => (a, false),
    };
    check_output(&a.out, &[&a.geometry])?;
    let g = read_geometry(&a.geometry, None)?;
    let (maps, names) = match &a.images {
        Some(dir) => {
            let (m, n) = photos(&g, dir)?;
            (Some(m), Some(n))
        }
        None => (None, None),
    };
    let points = PointOptions {
        conf_quantile: a.conf_quantile,
        max_points: a.max_points,
        colors: maps.as_deref().map_or(Colors::None, Colors::Image),
    };
    if colmap {
        let opts = ColmapExport {
            points,
            image_names: names.as_deref(),
            depth_maps: !a.no_depth_maps,
            ..ColmapExport::default()
        };
        let s = write_colmap_text(&a.out, &g, &opts)?;
        eprintln!(
            "COLMAP model in {}: {} images, {} points{}",
            s.model_dir.display(),
            s.images,
            s.points,
            s.depth_dir
                .map(|d| format!(", depth maps in {}", d.display()))
                .unwrap_or_default()
        );
    } else {
        let n = write_ply(&a.out, &g, &points)?;
        eprintln!("{n} points in {}", a.out.display());
    }
    Ok(())
}
