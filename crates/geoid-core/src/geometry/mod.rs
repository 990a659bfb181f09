//! Phase 1 of the paper: per-view world points, confidences, depth and cameras.
//!
//! Sources: the project's `geometry.safetensors` ([`file`](mod@file)), the `predictions.npz` of the
//! reference VGGT demo ([`npz`]), and COLMAP models with dense depth ([`colmap`]).

pub mod colmap;
pub mod file;
pub mod npz;
pub mod perturb;

use crate::buffer::Floats;
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::grid::ViewGrid;

/// Geometry of S views on one common `width x height` grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Geometry {
    /// One grid per view, in tensor order.
    pub views: Vec<ViewGrid>,
    /// Grid columns.
    pub width: usize,
    /// Grid rows.
    pub height: usize,
    /// `[S, H, W, 3]` world points (world = first camera for VGGT).
    pub world_points: Floats,
    /// `[S, H, W]` point confidence (VGGT: `1 + exp(x)`, so >= 1).
    pub world_points_conf: Floats,
    /// `[S, H, W]` depth along the optical axis.
    pub depth: Floats,
    /// `[S, H, W]` depth confidence.
    pub depth_conf: Floats,
    /// One camera per view, intrinsics in pixels of the grid.
    pub cameras: Vec<Camera>,
}

/// How far an extrinsic's R may be from a rotation: VGGT's come from unit quaternions and
/// COLMAP's too, orthonormal to f32 precision (1e-7); 1e-3 leaves room for f16-stored poses
/// and refuses any real scale or shear.
const ROTATION_TOLERANCE: f64 = 1e-3;

/// The largest entry of |R R^T - I| and det R of the extrinsic's left 3 x 3.
fn rotation_error(e: &[[f64; 4]; 3]) -> (f64, f64) {
    let mut off: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| e[i][k] * e[j][k]).sum();
            off = off.max((dot - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    let det = e[0][0] * (e[1][1] * e[2][2] - e[1][2] * e[2][1])
        - e[0][1] * (e[1][0] * e[2][2] - e[1][2] * e[2][0])
        + e[0][2] * (e[1][0] * e[2][1] - e[1][1] * e[2][0]);
    (off, det)
}

impl Geometry {
    /// Number of views S.
    pub fn num_views(&self) -> usize {
        self.views.len()
    }

    /// Pixels of one view's grid.
    pub fn pixels_per_view(&self) -> usize {
        self.width * self.height
    }

    /// Builds geometry from per-view depth maps by unprojecting every pixel with its camera;
    /// pixels with no valid depth (<= 0 or not finite) get NaN points, which consensus drops.
    pub fn from_depth(
        views: Vec<ViewGrid>,
        width: usize,
        height: usize,
        depth: Vec<f32>,
        depth_conf: Option<Vec<f32>>,
        cameras: Vec<Camera>,
    ) -> Self {
        let n = width * height;
        let mut world_points = vec![f32::NAN; depth.len() * 3];
        for (s, cam) in cameras.iter().enumerate() {
            for y in 0..height {
                for x in 0..width {
                    let i = s * n + y * width + x;
                    let z = depth[i];
                    if z.is_finite() && z > 0.0 {
                        let p = cam.unproject(x as f64, y as f64, z as f64);
                        for k in 0..3 {
                            world_points[i * 3 + k] = p[k] as f32;
                        }
                    }
                }
            }
        }
        let depth_conf = depth_conf.unwrap_or_else(|| vec![1.0; depth.len()]);
        Geometry {
            views,
            width,
            height,
            world_points: world_points.into(),
            world_points_conf: depth_conf.clone().into(),
            depth: depth.into(),
            depth_conf: depth_conf.into(),
            cameras,
        }
    }

    /// Checks that every array has the size its shape implies and that cameras are usable.
    pub fn validate(&self) -> Result<()> {
        let s = self.num_views();
        let n = s * self.pixels_per_view();
        let check = |name: &str, len: usize, want: usize| {
            if len == want {
                Ok(())
            } else {
                Err(Error::input(format!(
                    "geometry: `{name}` holds {len} values, expected {want} for {s} views of {}x{}",
                    self.width, self.height
                )))
            }
        };
        check("world_points", self.world_points.len(), n * 3)?;
        check("world_points_conf", self.world_points_conf.len(), n)?;
        check("depth", self.depth.len(), n)?;
        check("depth_conf", self.depth_conf.len(), n)?;
        check("extrinsic/intrinsic", self.cameras.len(), s)?;
        if let Some(i) = self.cameras.iter().position(|c| !c.is_valid()) {
            return Err(Error::input(format!(
                "geometry: camera of view `{}` has non-finite entries, a focal length <= 0, or an intrinsic matrix whose lower rows are not [0, fy, cy], [0, 0, 1]",
                self.views[i].name
            )));
        }
        for (c, v) in self.cameras.iter().zip(&self.views) {
            let (off, det) = rotation_error(&c.extrinsic);
            if off > ROTATION_TOLERANCE || (det - 1.0).abs() > ROTATION_TOLERANCE {
                return Err(Error::input(format!(
                    "geometry: camera of view `{}`: the R of its [R | t] is not a rotation (R R^T is {off:.3e} off the identity, det R = {det:.4}); \
                     the extrinsic must be camera-from-world with an orthonormal R, since a scaled or mirrored one misplaces every point",
                    v.name
                )));
            }
        }
        Ok(())
    }

    /// This geometry with clones that share its values (see [`Floats::into_shared`]).
    pub fn into_shared(self) -> Geometry {
        Geometry {
            world_points: self.world_points.into_shared(),
            world_points_conf: self.world_points_conf.into_shared(),
            depth: self.depth.into_shared(),
            depth_conf: self.depth_conf.into_shared(),
            ..self
        }
    }

    /// The views at `indices`, in that order (used to draw `--views V` of a larger set).
    pub fn select(&self, indices: &[usize]) -> Geometry {
        let n = self.pixels_per_view();
        let pick = |a: &[f32], c: usize| -> Vec<f32> {
            indices
                .iter()
                .flat_map(|&i| a[i * n * c..(i + 1) * n * c].iter().copied())
                .collect()
        };
        Geometry {
            views: indices.iter().map(|&i| self.views[i].clone()).collect(),
            width: self.width,
            height: self.height,
            world_points: pick(&self.world_points, 3).into(),
            world_points_conf: pick(&self.world_points_conf, 1).into(),
            depth: pick(&self.depth, 1).into(),
            depth_conf: pick(&self.depth_conf, 1).into(),
            cameras: indices.iter().map(|&i| self.cameras[i]).collect(),
        }
    }
}
