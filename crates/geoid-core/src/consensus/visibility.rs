//! Visibility of a voxel in a view (eq. 2): the projected centre lands on the view's grid (and
//! on its original image, not in padding), in front of the camera, and its depth agrees with the
//! view's depth map within a relative tolerance.

use crate::buffer::Floats;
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
        let (z, u, v) = self.project(point);
        self.passes(z, u, v, eps).then_some((u, v))
    }

    /// `(z, u, v)`: camera depth and grid point of a world point. The one place the arithmetic
    /// is written, so that [`DepthView::visible`] and [`DepthView::project_run`] decide alike
    /// to the last bit (the consensus tests a run, `geoid eval` tests points one by one).
    #[inline(always)]
    fn project(&self, point: [f64; 3]) -> (f64, f64, f64) {
        let row = |r: usize| {
            let m = &self.projection[r];
            m[0] * point[0] + m[1] * point[1] + m[2] * point[2] + m[3]
        };
        let z = row(2);
        let inv = 1.0 / z;
        (z, row(0) * inv, row(1) * inv)
    }

    /// The projection of `project` over a run of points given per axis, into `z`, `u`, `v`: a loop
    /// without branches, which the compiler turns into vector code (the consensus projects
    /// every voxel into every view, hundreds of millions of points at 100+ views).
    #[inline(always)]
    pub fn project_run(&self, points: [&[f64]; 3], z: &mut [f64], u: &mut [f64], v: &mut [f64]) {
        let [x, y, w] = points;
        let n = x.len();
        let (y, w, z, u, v) = (&y[..n], &w[..n], &mut z[..n], &mut u[..n], &mut v[..n]);
        for j in 0..n {
            (z[j], u[j], v[j]) = self.project([x[j], y[j], w[j]]);
        }
    }

    /// [`DepthView::passes`] over a run from [`DepthView::project_run`]: the positions `j` of
    /// the visible points, written to the front of `visible`, and their number; `pixel` and
    /// `visible` are scratch of at least the run's length. Two
    /// loops without branches, the depth reads of the second independent of each other, so that
    /// their cache misses overlap instead of queueing behind the tests (most of the pass's time
    /// at 100+ views is waiting on those reads).
    #[inline(always)]
    pub fn passes_run(
        &self,
        (z, u, v): (&[f64], &[f64], &[f64]),
        eps: f64,
        pixel: &mut [u32],
        visible: &mut [u32],
    ) -> usize {
        let n = z.len();
        let (u, v, pixel) = (&u[..n], &v[..n], &mut pixel[..n]);
        for j in 0..n {
            pixel[j] = self
                .depth_pixel(z[j], u[j], v[j])
                .map_or(u32::MAX, |px| px as u32);
        }
        let visible = &mut visible[..n];
        let mut count = 0;
        for j in 0..n {
            let inside = pixel[j] != u32::MAX;
            // Off the grid, pixel 0 stands in: a valid read, decided against by `inside`.
            let d = self.depth[if inside { pixel[j] as usize } else { 0 }];
            visible[count] = j as u32;
            count += (inside & depth_agrees(z[j], d, eps)) as usize;
        }
        count
    }

    /// The tests of eq. 2 on a projected point `(z, u, v)` (from [`DepthView::project_run`]).
    #[inline]
    pub fn passes(&self, z: f64, u: f64, v: f64, eps: f64) -> bool {
        self.depth_pixel(z, u, v)
            .is_some_and(|px| depth_agrees(z, self.depth[px], eps))
    }

    /// The pixel whose depth eq. 2 reads for a projected point: the one it rounds to, when the
    /// point is in front of the camera and on the original image (not on padding). Without
    /// branches, for [`DepthView::passes_run`].
    #[inline(always)]
    fn depth_pixel(&self, z: f64, u: f64, v: f64) -> Option<usize> {
        let on_image = (z > 0.0)
            & (u >= self.image_lo[0])
            & (v >= self.image_lo[1])
            & (u < self.image_hi[0])
            & (v < self.image_hi[1]);
        round_to_pixel(self.width, self.height, u, v).filter(|_| on_image)
    }
}

/// The depth test of eq. 2: `|z - d| / d < eps` (without the division) for a finite, positive
/// depth `d`.
#[inline(always)]
fn depth_agrees(z: f64, d: f32, eps: f64) -> bool {
    let d = d as f64;
    d.is_finite() & (d > 0.0) & ((z - d).abs() < eps * d)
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
    pub depth: Floats,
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

    #[test]
    fn a_projected_run_decides_as_points_one_by_one() {
        // A tilted camera with an off-centre principal point over a 40 x 30 grid of slanted
        // depth; points near the surface, behind it, off the grid and behind the camera.
        let (s, c) = (0.3f64.sin(), 0.3f64.cos());
        let cam = Camera {
            extrinsic: [[c, 0.0, s, 0.1], [0.0, 1.0, 0.0, -0.2], [-s, 0.0, c, 0.5]],
            intrinsic: [[31.0, 0.0, 19.3], [0.0, 29.0, 14.8], [0.0, 0.0, 1.0]],
        };
        let depth: Vec<f32> = (0..30 * 40).map(|i| 2.0 + (i % 40) as f32 * 0.01).collect();
        let grid = ViewGrid::whole_image("v", 40, 30, 40, 30);
        let view = DepthView::new(&cam, &depth, 40, 30, &grid);
        let mut rng = crate::rng::SplitMix64::new(5);
        let n = 4000;
        let mut pts = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        for j in 0..n {
            for (a, axis) in pts.iter_mut().enumerate() {
                axis[j] = if a == 2 {
                    rng.next_f64() * 4.0 - 1.0
                } else {
                    rng.next_f64() * 3.0 - 1.5
                };
            }
        }
        let (mut z, mut u, mut v) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        view.project_run([&pts[0], &pts[1], &pts[2]], &mut z, &mut u, &mut v);
        let (mut pixel, mut visible) = (vec![0u32; n], vec![0u32; n]);
        let count = view.passes_run((&z, &u, &v), 0.05, &mut pixel, &mut visible);
        let one_by_one: Vec<u32> = (0..n as u32)
            .filter(|&j| view.passes(z[j as usize], u[j as usize], v[j as usize], 0.05))
            .collect();
        assert_eq!(visible[..count], one_by_one);
        let mut seen = 0;
        for j in 0..n {
            let one = view.visible([pts[0][j], pts[1][j], pts[2][j]], 0.05);
            let run = view.passes(z[j], u[j], v[j], 0.05).then_some((u[j], v[j]));
            assert_eq!(
                one.map(|(a, b)| (a.to_bits(), b.to_bits())),
                run.map(|(a, b)| (a.to_bits(), b.to_bits()))
            );
            seen += one.is_some() as usize;
        }
        // Some of each kind (131 of the 4000 visible), so the comparison covers both answers.
        assert!(seen > 20 && seen < n - 20, "{seen} of {n} visible");
    }
}
