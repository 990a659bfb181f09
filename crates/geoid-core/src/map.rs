//! A dense per-view map (one modality of one view, or a ground-truth image) and the two ways of
//! reading it at a non-integer pixel.

use crate::buffer::Floats;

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
    pub data: Floats,
}

impl Map {
    /// A map filled with `value`.
    pub fn filled(width: usize, height: usize, channels: usize, value: f32) -> Self {
        Map {
            width,
            height,
            channels,
            data: vec![value; width * height * channels].into(),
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
    #[inline]
    pub fn bilinear(&self, u: f64, v: f64, out: &mut [f32]) {
        self.read(&Tap::new(self.width, self.height, u, v), out);
    }

    /// Reads a precomputed [`Tap`] (for maps of the tap's size), so that several maps of one
    /// grid are read at one point for the cost of one coordinate computation.
    #[inline]
    pub fn read(&self, tap: &Tap, out: &mut [f32]) {
        read_interleaved(&self.data, self.channels, tap, out);
    }
}

/// The four pixels and weights of a bilinear read at one point of a `width x height` grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tap {
    i00: usize,
    i01: usize,
    i10: usize,
    i11: usize,
    fx: f32,
    fy: f32,
}

impl Tap {
    /// The tap at `(u, v)`, border replicated.
    #[inline]
    pub fn new(width: usize, height: usize, u: f64, v: f64) -> Self {
        let uc = u.clamp(0.0, (width - 1) as f64);
        let vc = v.clamp(0.0, (height - 1) as f64);
        // Both are >= 0 here, so truncation is floor (and needs no libm call).
        let x0 = to_index(uc);
        let y0 = to_index(vc);
        let x1 = (x0 + 1).min(width - 1);
        let y1 = (y0 + 1).min(height - 1);
        Tap {
            i00: y0 * width + x0,
            i01: y0 * width + x1,
            i10: y1 * width + x0,
            i11: y1 * width + x1,
            fx: (uc - x0 as f64) as f32,
            fy: (vc - y0 as f64) as f32,
        }
    }

    /// The bilinear mix of one channel's four taps.
    #[inline(always)]
    fn mix(&self, a: f32, b: f32, d: f32, e: f32) -> f32 {
        let top = a + (b - a) * self.fx;
        let bottom = d + (e - d) * self.fx;
        top + (bottom - top) * self.fy
    }
}

/// `x as usize` for an `x` in `[0, 2^53)` (NaN gives 0 either way), through i64: that
/// conversion is one instruction and a fix-up where the unsigned one takes a dozen, and the
/// consensus converts coordinates for every visible (voxel, view) pair, hundreds of millions.
#[inline]
pub fn to_index(x: f64) -> usize {
    x as i64 as usize
}

/// `x.floor() as i64` for `|x| < 2^62`; `None` beyond and for NaN. `f64::floor` is a call into
/// libm on the x86-64 baseline (rounding instructions came with SSE4.1), and the consensus
/// floors three coordinates of every point twice (the spacing grid's cells, the voxels' index):
/// a truncation and a compare are exact in that range and inline.
#[inline(always)]
pub fn floor_to_i64(x: f64) -> Option<i64> {
    const LIMIT: f64 = (1u64 << 62) as f64;
    let t = x as i64;
    // `as` saturates out of range, where the step down may wrap: that value is not returned.
    let floor = t.wrapping_sub(((t as f64) > x) as i64);
    (x.abs() < LIMIT).then_some(floor)
}

/// Bilinear read of `channels` interleaved values per pixel at a [`Tap`], into `out`.
#[inline]
pub fn read_interleaved(data: &[f32], channels: usize, tap: &Tap, out: &mut [f32]) {
    let c = channels;
    let at = |i: usize| &data[i * c..(i + 1) * c];
    let (p00, p01, p10, p11) = (at(tap.i00), at(tap.i01), at(tap.i10), at(tap.i11));
    for ((((o, &a), &b), &d), &e) in out.iter_mut().zip(p00).zip(p01).zip(p10).zip(p11) {
        *o = tap.mix(a, b, d, e);
    }
}

/// [`read_interleaved`] of `N` values per tap from data with `stride` values per pixel, for the
/// consensus's target pass (five channels per visible pair, 363 M pairs at 128 views): a
/// fixed-size read whose lanes compile to vector code. `N` may exceed `stride` (a vector wider
/// than a pixel): the data then needs `N - stride` values of padding after the last pixel, and
/// the extra lanes hold the next pixel's mix, to be ignored. The same arithmetic as
/// [`read_interleaved`], so the same values to the last bit.
#[inline(always)]
pub fn read_lanes<const N: usize>(data: &[f32], stride: usize, tap: &Tap) -> [f32; N] {
    let at = |i: usize| -> [f32; N] {
        *data[i * stride..]
            .first_chunk::<N>()
            .expect("a tap of the grid the data covers, with its padding")
    };
    let (p00, p01, p10, p11) = (at(tap.i00), at(tap.i01), at(tap.i10), at(tap.i11));
    std::array::from_fn(|c| tap.mix(p00[c], p01[c], p10[c], p11[c]))
}

/// The pixel of a `width x height` grid that `(u, v)` rounds to (half away from zero), if any.
#[inline]
pub fn round_to_pixel(width: usize, height: usize, u: f64, v: f64) -> Option<usize> {
    // round(u) lies in [0, W) exactly when u lies in (-0.5, W - 0.5) (halves go away from zero);
    // there u + 0.5 > 0 and truncating it is the rounding. Without branches (the index wraps
    // where it is not used), so that the consensus's runs of eq. 2 compile to straight code.
    let on = (u > -0.5) & (v > -0.5) & (u < width as f64 - 0.5) & (v < height as f64 - 0.5);
    let px = to_index(v + 0.5)
        .wrapping_mul(width)
        .wrapping_add(to_index(u + 0.5));
    on.then_some(px)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_to_i64_by_hand() {
        for (x, want) in [
            (2.7, Some(2)),
            (2.0, Some(2)),
            (-0.5, Some(-1)),
            (-1.0, Some(-1)),
            (-1.25, Some(-2)),
            (-0.0, Some(0)),
            (4.0e18, Some(4_000_000_000_000_000_000)),
            (-4.0e18, Some(-4_000_000_000_000_000_000)),
            (5.0e18, None),
            (f64::NEG_INFINITY, None),
            (f64::NAN, None),
        ] {
            assert_eq!(floor_to_i64(x), want, "{x}");
        }
        // Against floor where the fraction is one ulp from an integer.
        for x in [1.0f64, -3.0, 1e15] {
            for y in [x.next_down(), x.next_up()] {
                assert_eq!(floor_to_i64(y), Some(y.floor() as i64), "{y}");
            }
        }
    }

    #[test]
    fn bilinear_by_hand() {
        // 2x2 single channel: [[0, 1], [2, 4]].
        let m = Map {
            width: 2,
            height: 2,
            channels: 1,
            data: vec![0.0, 1.0, 2.0, 4.0].into(),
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
        assert_eq!(round_to_pixel(4, 3, 2.4, 1.6), Some(2 * 4 + 2));
        assert_eq!(round_to_pixel(4, 3, -0.4, 0.0), Some(0));
        assert_eq!(round_to_pixel(4, 3, -0.6, 0.0), None);
        assert_eq!(round_to_pixel(4, 3, 3.4, 2.4), Some(11));
        assert_eq!(round_to_pixel(4, 3, 3.6, 0.0), None);
        // Halves round away from zero, as f64::round does.
        assert_eq!(round_to_pixel(4, 3, 2.5, 0.5), Some(4 + 3));
        assert_eq!(round_to_pixel(4, 3, -0.5, 0.0), None);
        assert_eq!(round_to_pixel(4, 3, 3.499, 2.499), Some(11));
        for &(u, v) in &[(0.3f64, 0.7f64), (1.5, 1.49), (2.51, 0.0), (-0.49, 2.2)] {
            let want = v.round() as usize * 4 + u.round() as usize;
            assert_eq!(round_to_pixel(4, 3, u, v), Some(want), "({u}, {v})");
        }
    }
}
