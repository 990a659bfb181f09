//! `geometry.safetensors`: the project's geometry file (README, "File formats").
//!
//! Tensors `world_points` `[S,H,W,3]` f32, `world_points_conf` `[S,H,W]`, `depth` `[S,H,W]` (a
//! trailing 1, as VGGT writes it, is accepted), `depth_conf` `[S,H,W]`, `extrinsic` `[S,3,4]`
//! (camera-from-world, OpenCV), `intrinsic` `[S,3,3]`; metadata `views`.

use std::path::Path;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::io::safetensors::{SafetensorsFile, SafetensorsWriter, TensorData};
use crate::io::views::{parse_views, views_json, VIEWS_KEY};

/// Reads a geometry file.
pub fn read(path: &Path) -> Result<Geometry> {
    let mut f = SafetensorsFile::open(path)?;
    let (shape, world_points) = f.read_floats("world_points")?;
    if shape.len() != 4 || shape[3] != 3 {
        return Err(Error::format(
            path,
            format!("tensor `world_points` has shape {shape:?}, expected [S, H, W, 3]"),
        ));
    }
    let (s, h, w) = (shape[0], shape[1], shape[2]);
    let grid = [Some(s), Some(h), Some(w)];
    let (_, world_points_conf) = f.read_floats_shaped("world_points_conf", &grid)?;
    let depth = if f.info("depth").is_some_and(|i| i.shape.len() == 4) {
        f.read_floats_shaped("depth", &[Some(s), Some(h), Some(w), Some(1)])?
            .1
    } else {
        f.read_floats_shaped("depth", &grid)?.1
    };
    let (_, depth_conf) = f.read_floats_shaped("depth_conf", &grid)?;
    let (_, extrinsic) = f.read_f32_shaped("extrinsic", &[Some(s), Some(3), Some(4)])?;
    let (_, intrinsic) = f.read_f32_shaped("intrinsic", &[Some(s), Some(3), Some(3)])?;
    let cameras = (0..s)
        .map(|i| {
            Camera::from_f32(
                &extrinsic[i * 12..(i + 1) * 12],
                &intrinsic[i * 9..(i + 1) * 9],
            )
        })
        .collect();
    let parsed = parse_views(path, f.metadata(VIEWS_KEY), s, w, h)?;
    let g = Geometry {
        views: parsed.views,
        width: w,
        height: h,
        world_points,
        world_points_conf,
        depth,
        depth_conf,
        cameras,
    };
    g.validate()
        .map_err(|e| Error::format(path, e.to_string()))?;
    Ok(g)
}

/// Writes a geometry file atomically.
pub fn write(path: &Path, g: &Geometry) -> Result<()> {
    g.validate()?;
    let (s, h, w) = (g.num_views(), g.height, g.width);
    let extrinsic: Vec<f32> = g.cameras.iter().flat_map(|c| c.extrinsic_f32()).collect();
    let intrinsic: Vec<f32> = g.cameras.iter().flat_map(|c| c.intrinsic_f32()).collect();
    let mut out = SafetensorsWriter::new();
    out.add(
        "world_points",
        &[s, h, w, 3],
        TensorData::F32(&g.world_points),
    );
    out.add(
        "world_points_conf",
        &[s, h, w],
        TensorData::F32(&g.world_points_conf),
    );
    out.add("depth", &[s, h, w], TensorData::F32(&g.depth));
    out.add("depth_conf", &[s, h, w], TensorData::F32(&g.depth_conf));
    out.add("extrinsic", &[s, 3, 4], TensorData::F32(&extrinsic));
    out.add("intrinsic", &[s, 3, 3], TensorData::F32(&intrinsic));
    out.metadata(VIEWS_KEY, views_json(&g.views));
    out.write(path)
}
