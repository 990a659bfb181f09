//! Visibility of a voxel in a view (eq. 2): the projected centre lands on the view's grid (and
//! on its original image, not in padding), in front of the camera, and its depth agrees with the
//! view's depth map within a relative tolerance.

use crate::camera::Camera;
use crate::grid::ViewGrid;
use crate::map::round_to_pixel;

/// Default relative depth tolerance epsilon (eq. 2).
pub const EPS_VISIBILITY: f64 = 0.05;

/// One view's camera, depth map and grid: what eq. 2 needs, with the projection folded into
/// one 3x4 matrix and the image bounds mapped onto the grid, since the test runs for every voxel
/// in every view.
pub struct DepthView<'a> {
    /// `K [R | t]`, row-major.
    projection: [[f64; 4]; 3],
    /// `[H, W]` depth.
    depth: &'a [f32],
    width: usize,
    height: usize,
    /// Grid-space box of the original image.
    image_lo: [f64; 2],
    image_hi: [f64; 2],
    /// The depth grid's map to the original image.
    pub grid: &'a ViewGrid,
}

impl<'a> DepthView<'a> {
    /// A view from its camera (intrinsics on the depth grid), `[H, W]` depth map and grid.
    pub fn new(
        camera: &Camera,
        depth: &'a [f32],
        width: usize,
        height: usize,
        grid: &'a ViewGrid,
    ) -> Self {
        let (k, e) = (&camera.intrinsic, &camera.extrinsic);
        let projection = std::array::from_fn(|r| {
            std::array::from_fn(|c| (0..3).map(|j| k[r][j] * e[j][c]).sum())
        });
        let (image_lo, image_hi) = grid.image_box();
        DepthView {
            projection,
            depth,
            width,
            height,
            image_lo,
            image_hi,
            grid,
        }
    }

    /// Eq. 2: the projected grid point `(u, v)` when the point is visible, else `None`.
    /// In bounds means the projection rounds to a pixel of the grid (and lies on the original
    /// image, not on padding), with z > 0; the depth is read at that nearest pixel.
    #[inline]
    pub fn visible(&self, point: [f64; 3], eps: f64) -> Option<(f64, f64)> {
        let row = |r: usize| {
            let m = &self.projection[r];
            m[0] * point[0] + m[1] * point[1] + m[2] * point[2] + m[3]
        };
        let z = row(2);
        if z.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let inv = 1.0 / z;
        let (u, v) = (row(0) * inv, row(1) * inv);
        if !(u >= self.image_lo[0]
            && v >= self.image_lo[1]
            && u < self.image_hi[0]
            && v < self.image_hi[1])
        {
            return None;
        }
        let px = round_to_pixel(self.width, self.height, u, v)?;
        let d = self.depth[px] as f64;
        if !(d.is_finite() && d > 0.0) {
            return None;
        }
        // |z - d| / d < eps, without the division.
        ((z - d).abs() < eps * d).then_some((u, v))
    }
}

/// What eq. 2 needs of the geometry, kept with the consensus so that visibility can be
/// evaluated again later (by `geoid eval`, by the guided sampler) without the geometry file:
/// cameras, depth maps and their grids.
#[derive(Clone, Debug, PartialEq)]
pub struct VisibilityMaps {
    /// Depth grid of each view.
    pub grids: Vec<ViewGrid>,
    /// Depth grid columns.
    pub width: usize,
    /// Depth grid rows.
    pub height: usize,
    /// `[S, H, W]` depth.
    pub depth: Vec<f32>,
    /// Cameras, intrinsics on the depth grid.
    pub cameras: Vec<Camera>,
}

impl VisibilityMaps {
    /// Number of views.
    pub fn len(&self) -> usize {
        self.cameras.len()
    }

    /// Whether there are no views.
    pub fn is_empty(&self) -> bool {
        self.cameras.is_empty()
    }

    /// View `i` for eq. 2.
    pub fn view(&self, i: usize) -> DepthView<'_> {
        let n = self.width * self.height;
        DepthView::new(
            &self.cameras[i],
            &self.depth[i * n..(i + 1) * n],
            self.width,
            self.height,
            &self.grids[i],
        )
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
        let view = DepthView::new(&cam, &depth, 5, 5, &grid);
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
