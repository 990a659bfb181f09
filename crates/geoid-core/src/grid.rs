//! The map between a per-view pixel grid and the original image it was made from.
//!
//! Geometry (VGGT: 518 px wide, a multiple of 14, maybe padded) and intrinsic predictions (512 or
//! 768 px) live on different grids. Every per-view array carries a [`ViewGrid`] and sampling one
//! array at another's pixels always goes through the original image, never through an implicit
//! "same size" assumption. Pixel centres are at integer coordinates:
//! `grid_u = (image_u + 0.5) * scale_x - 0.5 + offset_x`, the same for v.

use serde::{Deserialize, Serialize};

/// One view's grid: its name and how its pixels relate to the original image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewGrid {
    /// Image stem, the key that matches views across files.
    pub name: String,
    /// Width of the original image in pixels.
    pub image_width: u32,
    /// Height of the original image in pixels.
    pub image_height: u32,
    /// Grid pixels per image pixel, horizontally.
    pub scale_x: f64,
    /// Grid pixels per image pixel, vertically.
    pub scale_y: f64,
    /// Horizontal shift in grid pixels: positive for padding on the left, negative for a crop.
    pub offset_x: f64,
    /// Vertical shift in grid pixels: positive for padding on top, negative for a crop.
    pub offset_y: f64,
}

impl ViewGrid {
    /// A grid that covers the whole image of the given size, resampled to `grid_w` x `grid_h`.
    pub fn whole_image(
        name: impl Into<String>,
        image_width: u32,
        image_height: u32,
        grid_w: usize,
        grid_h: usize,
    ) -> Self {
        ViewGrid {
            name: name.into(),
            image_width,
            image_height,
            scale_x: grid_w as f64 / image_width.max(1) as f64,
            scale_y: grid_h as f64 / image_height.max(1) as f64,
            offset_x: 0.0,
            offset_y: 0.0,
        }
    }

    /// The name given to view `index` when a file carries no names.
    pub fn default_name(index: usize) -> String {
        format!("view_{index:03}")
    }

    /// Grid coordinates of an original-image point.
    #[inline]
    pub fn from_image(&self, image_u: f64, image_v: f64) -> (f64, f64) {
        (
            (image_u + 0.5) * self.scale_x - 0.5 + self.offset_x,
            (image_v + 0.5) * self.scale_y - 0.5 + self.offset_y,
        )
    }

    /// Original-image coordinates of a grid point.
    #[inline]
    pub fn to_image(&self, grid_u: f64, grid_v: f64) -> (f64, f64) {
        (
            (grid_u + 0.5 - self.offset_x) / self.scale_x - 0.5,
            (grid_v + 0.5 - self.offset_y) / self.scale_y - 0.5,
        )
    }

    /// Coordinates on `other`'s grid of a point on this grid (both grids of the same image).
    #[inline]
    pub fn map_to(&self, other: &ViewGrid, grid_u: f64, grid_v: f64) -> (f64, f64) {
        let (iu, iv) = self.to_image(grid_u, grid_v);
        other.from_image(iu, iv)
    }

    /// The affine map from this grid to `other` (both of the same image): `map_to` without its
    /// divisions, for loops that map millions of points.
    pub fn affine_to(&self, other: &ViewGrid) -> Affine2 {
        let ax = other.scale_x / self.scale_x;
        let ay = other.scale_y / self.scale_y;
        Affine2 {
            a: [ax, ay],
            b: [
                (0.5 - self.offset_x) * ax - 0.5 + other.offset_x,
                (0.5 - self.offset_y) * ay - 0.5 + other.offset_y,
            ],
        }
    }

    /// The grid-space box that covers the original image: a grid point lies on the image exactly
    /// when `lo <= (u, v) < hi` (the image's outer pixel edges mapped onto this grid).
    pub fn image_box(&self) -> ([f64; 2], [f64; 2]) {
        let (lu, lv) = self.from_image(-0.5, -0.5);
        let (hu, hv) = self.from_image(
            self.image_width as f64 - 0.5,
            self.image_height as f64 - 0.5,
        );
        ([lu, lv], [hu, hv])
    }

    /// Whether an original-image point lies on the image (within the outer pixel edges).
    pub fn image_contains(&self, image_u: f64, image_v: f64) -> bool {
        image_u >= -0.5
            && image_v >= -0.5
            && image_u < self.image_width as f64 - 0.5
            && image_v < self.image_height as f64 - 0.5
    }

    /// Whether the scale and offsets are usable numbers.
    pub fn is_valid(&self) -> bool {
        self.scale_x.is_finite()
            && self.scale_y.is_finite()
            && self.scale_x > 0.0
            && self.scale_y > 0.0
            && self.offset_x.is_finite()
            && self.offset_y.is_finite()
            && self.image_width > 0
            && self.image_height > 0
    }
}

/// `p -> a * p + b` per axis: a map between two grids of one image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine2 {
    /// Scale per axis.
    pub a: [f64; 2],
    /// Shift per axis.
    pub b: [f64; 2],
}

impl Affine2 {
    /// Applies the map.
    #[inline]
    pub fn apply(&self, u: f64, v: f64) -> (f64, f64) {
        (self.a[0] * u + self.b[0], self.a[1] * v + self.b[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A VGGT-style padded grid: a 1000x750 image resized to 518 wide and padded to 518x518.
    fn vggt_pad() -> ViewGrid {
        let s = 518.0 / 1000.0;
        ViewGrid {
            name: "a".into(),
            image_width: 1000,
            image_height: 750,
            scale_x: s,
            scale_y: s,
            offset_x: 0.0,
            offset_y: (518.0 - 750.0 * s) / 2.0,
        }
    }

    #[test]
    fn pixel_centres_map_to_pixel_centres() {
        let g = ViewGrid::whole_image("a", 100, 50, 200, 100);
        // Centre of image pixel 0 is at grid 0.5 (between grid pixels 0 and 1).
        assert_eq!(g.from_image(0.0, 0.0), (0.5, 0.5));
        // The outer image edge maps to the outer grid edge.
        assert_eq!(g.from_image(-0.5, -0.5), (-0.5, -0.5));
        assert_eq!(g.from_image(99.5, 49.5), (199.5, 99.5));
    }

    #[test]
    fn geometry_to_prediction_grid_round_trips_within_1e3_px() {
        let geo = vggt_pad();
        for (w, h) in [(512usize, 384usize), (768, 576)] {
            let pred = ViewGrid::whole_image("a", 1000, 750, w, h);
            let mut worst: f64 = 0.0;
            for &(u, v) in &[(0.0, 67.0), (517.0, 450.0), (123.4, 300.7), (258.5, 259.0)] {
                let (pu, pv) = geo.map_to(&pred, u, v);
                let (bu, bv) = pred.map_to(&geo, pu, pv);
                worst = worst.max((bu - u).abs()).max((bv - v).abs());
            }
            assert!(worst < 1e-3, "round trip error {worst} px at {w}x{h}");
        }
        // A hand-computed point: geometry (258.5, 258.5) is the image centre (499.5, 374.5)...
        let (iu, iv) = geo.to_image(258.5, 258.5);
        assert!(
            (iu - 499.5).abs() < 1e-9 && (iv - 374.5).abs() < 1e-9,
            "{iu} {iv}"
        );
        // ... which is (255.5, 191.5) on a 512x384 prediction grid.
        let pred = ViewGrid::whole_image("a", 1000, 750, 512, 384);
        let (pu, pv) = pred.from_image(iu, iv);
        assert!(
            (pu - 255.5).abs() < 1e-9 && (pv - 191.5).abs() < 1e-9,
            "{pu} {pv}"
        );
    }

    #[test]
    fn affine_map_and_image_box_agree_with_the_exact_maps() {
        let geo = vggt_pad();
        let pred = ViewGrid::whole_image("a", 1000, 750, 512, 384);
        let aff = geo.affine_to(&pred);
        for &(u, v) in &[(0.0, 67.0), (517.0, 450.0), (123.4, 300.7)] {
            let (a, b) = geo.map_to(&pred, u, v);
            let (c, d) = aff.apply(u, v);
            assert!((a - c).abs() < 1e-9 && (b - d).abs() < 1e-9);
        }
        // The image occupies rows 64.25 .. 452.75 of the padded grid (offset 64.75, 388.5 rows).
        let (lo, hi) = geo.image_box();
        assert!(
            (lo[0] + 0.5).abs() < 1e-9 && (hi[0] - 517.5).abs() < 1e-9,
            "{lo:?} {hi:?}"
        );
        assert!(
            (lo[1] - 64.25).abs() < 1e-9 && (hi[1] - 452.75).abs() < 1e-9,
            "{lo:?} {hi:?}"
        );
    }

    #[test]
    fn padding_lies_outside_the_image() {
        let geo = vggt_pad();
        // Row 0 of the padded grid is in the white band above the image.
        let (iu, iv) = geo.to_image(100.0, 0.0);
        assert!(!geo.image_contains(iu, iv));
        let (iu, iv) = geo.to_image(100.0, 259.0);
        assert!(geo.image_contains(iu, iv));
    }
}
