//! The binary PLY point cloud (MeshLab, CloudCompare, Blender).

use std::io::Write;
use std::path::Path;

use super::check::check_geometry;
use super::points::{select_points, PointOptions};
use crate::error::Result;
use crate::geometry::Geometry;
use crate::io::atomic::write_atomic;

/// Options of [`write_ply`].
pub type PlyExport<'a> = PointOptions<'a>;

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
