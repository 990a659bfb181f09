//! The cameras in COLMAP's terms (pinhole intrinsics on the original image, `cam_from_world` as a
//! unit quaternion and a translation), shared by the COLMAP model in both forms and by
//! nerfstudio's `transforms.json`; the conventions are in the [module docs](super).

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::grid::ViewGrid;

/// A view's camera in COLMAP's terms.
pub(crate) struct Pinhole {
    /// `fx, fy, cx, cy` in COLMAP's pixel convention on the original image.
    pub(crate) k: [f64; 4],
    /// `qw, qx, qy, qz` of `cam_from_world`.
    pub(crate) q: [f64; 4],
    pub(crate) t: [f64; 3],
}

/// Every view's camera in COLMAP's terms, or the first that COLMAP cannot represent.
pub(crate) fn pinholes(g: &Geometry) -> Result<Vec<Pinhole>> {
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
pub(crate) fn quaternion(r: &[[f64; 3]; 3]) -> Option<[f64; 4]> {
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
