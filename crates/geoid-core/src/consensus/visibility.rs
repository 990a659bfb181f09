//! Visibility of a voxel in a view (eq. 2): the projected centre lands on the view's grid (and
//! on its original image, not in padding), in front of the camera, and its depth agrees with the
//! view's depth map within a relative tolerance.

use crate::camera::Camera;
use crate::grid::ViewGrid;

/// Default relative depth tolerance epsilon (eq. 2).
pub const EPS_VISIBILITY: f64 = 0.05;

/// One view's camera, depth map and grid: what eq. 2 needs.
pub struct DepthView<'a> {
    /// The camera, intrinsics on the depth grid.
    pub camera: &'a Camera,
    /// `[H, W]` depth.
    pub depth: &'a [f32],
    /// Grid columns.
    pub width: usize,
    /// Grid rows.
    pub height: usize,
    /// The depth grid's map to the original image.
    pub grid: &'a ViewGrid,
}

impl DepthView<'_> {
    /// Eq. 2: the projected grid point `(u, v)` when the point is visible, else `None`.
    /// In bounds means the projection rounds to a pixel of the grid, with z > 0; the depth is
    /// read at that nearest pixel.
    pub fn visible(&self, point: [f64; 3], eps: f64) -> Option<(f64, f64)> {
        let (u, v, z) = self.camera.project(point);
        if z.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
            || !u.is_finite()
            || !v.is_finite()
        {
            return None;
        }
        let (x, y) = (u.round(), v.round());
        if x < 0.0 || y < 0.0 || x >= self.width as f64 || y >= self.height as f64 {
            return None;
        }
        let (iu, iv) = self.grid.to_image(u, v);
        if !self.grid.image_contains(iu, iv) {
            return None;
        }
        let d = self.depth[y as usize * self.width + x as usize] as f64;
        if !(d.is_finite() && d > 0.0) {
            return None;
        }
        ((z - d).abs() / d < eps).then_some((u, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq2_by_hand() {
        // Identity camera, f = 10, principal point (2, 2), a 5x5 grid with depth 2 everywhere
        // except pixel (3, 2), which has depth 4.
        let cam = Camera {
            extrinsic: [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ],
            intrinsic: [[10.0, 0.0, 2.0], [0.0, 10.0, 2.0], [0.0, 0.0, 1.0]],
        };
        let mut depth = vec![2.0f32; 25];
        depth[2 * 5 + 3] = 4.0;
        let grid = ViewGrid::whole_image("v", 5, 5, 5, 5);
        let view = DepthView {
            camera: &cam,
            depth: &depth,
            width: 5,
            height: 5,
            grid: &grid,
        };
        // Centre pixel, depth 2.09: |2.09 - 2| / 2 = 0.045 < 0.05 -> visible at (2, 2).
        assert_eq!(view.visible([0.0, 0.0, 2.09], 0.05), Some((2.0, 2.0)));
        // Depth 2.11: 0.055 -> occluded (or behind the surface).
        assert_eq!(view.visible([0.0, 0.0, 2.11], 0.05), None);
        // x = 0.2 at z = 2 -> u = 3: that pixel has depth 4 -> |2 - 4| / 4 = 0.5 -> not visible.
        assert_eq!(view.visible([0.2, 0.0, 2.0], 0.05), None);
        // u = 4.4 rounds to 4: in bounds; u = 4.6 rounds to 5: out of bounds.
        assert_eq!(view.visible([0.48, 0.0, 2.0], 0.05), Some((4.4, 2.0)));
        assert_eq!(view.visible([0.52, 0.0, 2.0], 0.05), None);
        // Behind the camera.
        assert_eq!(view.visible([0.0, 0.0, -2.0], 0.05), None);
    }
}
