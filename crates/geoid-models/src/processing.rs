//! The processing grid and the resampling and padding around the networks, as the Marigold
//! reference applies them (diffusers `MarigoldImageProcessor`), on [B, C, H, W] tensors.

use tch::Tensor;

use crate::error::{Error, Result};

/// The grid a batch of images is processed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProcessingGrid {
    /// Resized size (H, W) before padding.
    pub resized: (i64, i64),
    /// Pixels replicated on every side of the resized image before the padding to a multiple
    /// (0 but for the pixel model: see `pipelines::pixel::EDGE_MARGIN`).
    pub margin: i64,
    /// Padding (bottom, right) to a multiple of the network's factor, after the margin.
    pub padding: (i64, i64),
    /// Size (h, w) of the prediction the sampler denoises: the padded size over the VAE
    /// factor, or the padded size itself for a model without a VAE.
    pub latent: (i64, i64),
}

impl ProcessingGrid {
    /// The resized image's own pixels of `x` [..., H, W] on this grid: without the margin
    /// and the padding.
    pub fn crop(&self, x: &Tensor) -> Tensor {
        x.narrow(-2, self.margin, self.resized.0)
            .narrow(-1, self.margin, self.resized.1)
    }
}

/// The size whose longer side is `max_edge`, the shorter scaled by floor division as the
/// reference's `resize_to_max_edge` (so 30 x 22 at 32 becomes 32 x 23).
pub fn max_edge_size(h: i64, w: i64, max_edge: i64) -> Result<(i64, i64)> {
    let longest = h.max(w);
    let (nh, nw) = (h * max_edge / longest, w * max_edge / longest);
    if nh == 0 || nw == 0 {
        return Err(Error::Input(format!(
            "extreme aspect ratio {w} x {h}: one side would vanish at processing resolution {max_edge}"
        )));
    }
    Ok((nh, nw))
}

/// Checks that `images` is a non-empty [N, 3, H, W] batch with values in [0, 1], as both
/// predictors take it; returns (N, H, W).
pub fn check_images(images: &Tensor) -> Result<(i64, i64, i64)> {
    let size = images.size();
    if size.len() != 4 || size[1] != 3 || size[0] == 0 {
        return Err(Error::Input(format!(
            "images must be [N, 3, H, W]; got {size:?}"
        )));
    }
    let (lo, hi) = (f64::try_from(images.min())?, f64::try_from(images.max())?);
    if !(lo >= 0.0 && hi <= 1.0) {
        return Err(Error::Input(format!(
            "image values must lie in [0, 1]; found [{lo}, {hi}] (NaN counts as outside)"
        )));
    }
    Ok((size[0], size[2], size[3]))
}

/// Bilinear resize, antialiased when shrinking (PyTorch `interpolate(..., antialias=True)`).
pub fn resize_antialias(x: &Tensor, h: i64, w: i64) -> Result<Tensor> {
    Ok(x.f_internal_upsample_bilinear2d_aa([h, w], false, None, None)?)
}

/// Plain bilinear resize with half-pixel centres (`align_corners=False`, no antialias): how the
/// reference brings predictions back to the input size.
pub fn resize_bilinear(x: &Tensor, h: i64, w: i64) -> Result<Tensor> {
    Ok(x.f_upsample_bilinear2d([h, w], false, None, None)?)
}

/// The grid an H x W image is processed on: resized so the longer side is `resolution` (0
/// keeps the size), `margin` pixels added on every side, then padded (bottom, right) to a
/// multiple of `factor`. `latent` is the padded size (divide it by a VAE's factor).
pub fn processing_grid(
    h: i64,
    w: i64,
    resolution: i64,
    margin: i64,
    factor: i64,
) -> Result<ProcessingGrid> {
    let resized = if resolution > 0 {
        max_edge_size(h, w, resolution)?
    } else {
        (h, w)
    };
    let framed = (resized.0 + 2 * margin, resized.1 + 2 * margin);
    let padding = (
        (factor - framed.0 % factor) % factor,
        (factor - framed.1 % factor) % factor,
    );
    Ok(ProcessingGrid {
        resized,
        margin,
        padding,
        latent: (framed.0 + padding.0, framed.1 + padding.1),
    })
}

/// `images` [N, 3, H, W] in [0, 1] on `device` as the networks take them on `grid`: [-1, 1],
/// resized (antialiased) to `grid.resized`, the grid's margin on every side and its padding
/// (bottom, right) added by edge replication, f32.
pub fn to_network_input(
    images: &Tensor,
    device: tch::Device,
    grid: &ProcessingGrid,
) -> Result<Tensor> {
    let s = images.size();
    let resized = grid.resized;
    let x = images.to_device(device).to_kind(tch::Kind::Float) * 2.0 - 1.0;
    let x = if resized != (s[2], s[3]) {
        resize_antialias(&x, resized.0, resized.1)?
    } else {
        x
    };
    let (m, (ph, pw)) = (grid.margin, grid.padding);
    if m == 0 && ph == 0 && pw == 0 {
        return Ok(x);
    }
    Ok(x.f_replication_pad2d([m, m + pw, m, m + ph])?)
}

/// sRGB decoding (IEC 61966-2-1) of values in [0, 1], differentiable.
pub fn srgb_to_linear(x: &Tensor) -> Tensor {
    let low = x / 12.92;
    let high = ((x + 0.055) / 1.055).clamp_min(0.0).pow_tensor_scalar(2.4);
    low.where_self(&x.le(0.04045), &high)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn max_edge_floors_the_short_side() {
        assert_eq!(max_edge_size(30, 22, 32).unwrap(), (32, 23));
        assert_eq!(max_edge_size(22, 30, 24).unwrap(), (17, 24));
        assert_eq!(max_edge_size(3000, 4000, 768).unwrap(), (576, 768));
        assert!(max_edge_size(1, 5000, 768).is_err());
    }

    #[test]
    fn the_margin_and_the_padding_replicate_the_edges_and_crop_back() {
        // A 2 x 3 image, kept at its size, a margin of 1, padded to a multiple of 4: the
        // framed 4 x 5 grows to 4 x 8 (padding 0 rows, 3 columns).
        let grid = processing_grid(2, 3, 0, 1, 4).unwrap();
        assert_eq!(grid.resized, (2, 3));
        assert_eq!(grid.padding, (0, 3));
        assert_eq!(grid.latent, (4, 8));
        let image = Tensor::arange(6, (Kind::Float, Device::Cpu)).reshape([1, 1, 2, 3]) / 5.0;
        let image = image.repeat([1, 3, 1, 1]);
        let x = to_network_input(&image, Device::Cpu, &grid).unwrap();
        assert_eq!(x.size(), [1, 3, 4, 8]);
        let at = |r: i64, c: i64| f64::try_from(x.get(0).get(0).get(r).get(c)).unwrap();
        // Network values are 2 p - 1 of pixel p / 5: the top-left corner repeats pixel 0
        // (-1), the image starts at (1, 1), the bottom-right corner repeats pixel 5 (1).
        assert_eq!(at(0, 0), -1.0);
        assert_eq!(at(1, 1), -1.0);
        assert!((at(1, 2) - (2.0 * 0.2 - 1.0)).abs() < 1e-6);
        assert_eq!(at(3, 7), 1.0);
        assert_eq!(at(2, 4), 1.0);
        let back = grid.crop(&x);
        assert_eq!(back.size(), [1, 3, 2, 3]);
        assert!(f64::try_from((back - (image * 2.0 - 1.0)).abs().max()).unwrap() < 1e-6);
        // Without a margin the grid is the reference's: padding right and bottom only.
        let plain = processing_grid(30, 22, 32, 0, 8).unwrap();
        assert_eq!(
            (plain.resized, plain.padding, plain.latent),
            ((32, 23), (0, 1), (32, 24))
        );
    }

    #[test]
    fn padding_replicates_the_last_row_and_column() {
        // A 2 x 3 image without a margin, padded to a multiple of 4: 2 rows and 1 column.
        let grid = processing_grid(2, 3, 0, 0, 4).unwrap();
        assert_eq!((grid.padding, grid.latent), ((2, 1), (4, 4)));
        let image = Tensor::arange(6, (Kind::Float, Device::Cpu)).reshape([1, 1, 2, 3]) / 5.0;
        let p = to_network_input(&image.repeat([1, 3, 1, 1]), Device::Cpu, &grid).unwrap();
        assert_eq!(p.size(), [1, 3, 4, 4]);
        // Bottom-right corner is the last pixel (5 -> 1); the padded column repeats column 2
        // (2 -> 2 * 0.4 - 1).
        assert_eq!(f64::try_from(p.get(0).get(0).get(3).get(3)).unwrap(), 1.0);
        let top_right = f64::try_from(p.get(0).get(0).get(0).get(3)).unwrap();
        assert!((top_right - (2.0 * 0.4 - 1.0)).abs() < 1e-6, "{top_right}");
        assert_eq!(grid.crop(&p).size(), [1, 3, 2, 3]);
    }
}
