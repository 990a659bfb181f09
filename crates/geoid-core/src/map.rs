//! A dense per-view map (one modality of one view, or a ground-truth image) and the two ways of
//! reading it at a non-integer pixel.

/// A `width x height` grid of `channels` interleaved f32 values, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Values per pixel.
    pub channels: usize,
    /// `height * width * channels` values.
    pub data: Vec<f32>,
}

impl Map {
    /// A map filled with `value`.
    pub fn filled(width: usize, height: usize, channels: usize, value: f32) -> Self {
        Map {
            width,
            height,
            channels,
            data: vec![value; width * height * channels],
        }
    }

    /// The values of pixel `(x, y)`.
    pub fn pixel(&self, x: usize, y: usize) -> &[f32] {
        let i = (y * self.width + x) * self.channels;
        &self.data[i..i + self.channels]
    }

    /// Bilinear interpolation at grid point `(u, v)` (pixel centres at integers) into `out`,
    /// replicating the border, so points up to half a pixel outside the outer centres still read
    /// the edge value.
    pub fn bilinear(&self, u: f64, v: f64, out: &mut [f32]) {
        let c = self.channels;
        let uc = u.clamp(0.0, (self.width - 1) as f64);
        let vc = v.clamp(0.0, (self.height - 1) as f64);
        let x0 = uc.floor() as usize;
        let y0 = vc.floor() as usize;
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let fx = (uc - x0 as f64) as f32;
        let fy = (vc - y0 as f64) as f32;
        let row0 = y0 * self.width;
        let row1 = y1 * self.width;
        for (k, o) in out.iter_mut().enumerate().take(c) {
            let a = self.data[(row0 + x0) * c + k];
            let b = self.data[(row0 + x1) * c + k];
            let d = self.data[(row1 + x0) * c + k];
            let e = self.data[(row1 + x1) * c + k];
            let top = a + (b - a) * fx;
            let bottom = d + (e - d) * fx;
            *o = top + (bottom - top) * fy;
        }
    }

    /// The pixel that `(u, v)` rounds to, if it lies on the grid.
    pub fn nearest_index(&self, u: f64, v: f64) -> Option<usize> {
        let x = u.round();
        let y = v.round();
        if x >= 0.0 && y >= 0.0 && (x as usize) < self.width && (y as usize) < self.height {
            Some(y as usize * self.width + x as usize)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_by_hand() {
        // 2x2 single channel: [[0, 1], [2, 4]].
        let m = Map {
            width: 2,
            height: 2,
            channels: 1,
            data: vec![0.0, 1.0, 2.0, 4.0],
        };
        let mut o = [0.0];
        m.bilinear(0.5, 0.5, &mut o);
        assert_eq!(o[0], 1.75);
        m.bilinear(0.25, 1.0, &mut o);
        assert_eq!(o[0], 2.5);
        // Border replicate: half a pixel outside reads the corner.
        m.bilinear(-0.5, -0.5, &mut o);
        assert_eq!(o[0], 0.0);
        m.bilinear(1.5, 1.5, &mut o);
        assert_eq!(o[0], 4.0);
    }

    #[test]
    fn nearest_rounds_and_rejects_off_grid() {
        let m = Map::filled(4, 3, 1, 0.0);
        assert_eq!(m.nearest_index(2.4, 1.6), Some(2 * 4 + 2));
        assert_eq!(m.nearest_index(-0.4, 0.0), Some(0));
        assert_eq!(m.nearest_index(-0.6, 0.0), None);
        assert_eq!(m.nearest_index(3.4, 2.4), Some(11));
        assert_eq!(m.nearest_index(3.6, 0.0), None);
    }
}
