//! The processing grid and the resampling and padding around the networks, as the Marigold
//! reference applies them (diffusers `MarigoldImageProcessor`), on [B, C, H, W] tensors.

use tch::Tensor;

use crate::error::{Error, Result};

/// The grid a batch of images is processed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProcessingGrid {
    /// Resized size (H, W) before padding.
    pub resized: (i64, i64),
    /// Padding (bottom, right) to a multiple of the network's factor.
    pub padding: (i64, i64),
    /// Size (h, w) of the prediction the sampler denoises: the padded size over the VAE
    /// factor, or the padded size itself for a model without a VAE.
    pub latent: (i64, i64),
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

/// Pads right and bottom by edge replication to multiples of `align`; returns the padded
/// tensor and the (bottom, right) amounts.
pub fn pad_to_multiple(x: &Tensor, align: i64) -> Result<(Tensor, (i64, i64))> {
    let s = x.size();
    let (h, w) = (s[s.len() - 2], s[s.len() - 1]);
    let (ph, pw) = ((align - h % align) % align, (align - w % align) % align);
    if ph == 0 && pw == 0 {
        return Ok((x.shallow_clone(), (0, 0)));
    }
    Ok((x.f_replication_pad2d([0, pw, 0, ph])?, (ph, pw)))
}

/// Removes what [`pad_to_multiple`] added.
pub fn unpad(x: &Tensor, (ph, pw): (i64, i64)) -> Tensor {
    let s = x.size();
    let (h, w) = (s[s.len() - 2], s[s.len() - 1]);
    x.narrow(-2, 0, h - ph).narrow(-1, 0, w - pw)
}

/// The grid an H x W image is processed on: resized so the longer side is `resolution` (0
/// keeps the size), then padded (bottom, right) to a multiple of `factor`. Returns (resized,
/// padding).
pub fn processing_size(
    h: i64,
    w: i64,
    resolution: i64,
    factor: i64,
) -> Result<((i64, i64), (i64, i64))> {
    let resized = if resolution > 0 {
        max_edge_size(h, w, resolution)?
    } else {
        (h, w)
    };
    let padding = (
        (factor - resized.0 % factor) % factor,
        (factor - resized.1 % factor) % factor,
    );
    Ok((resized, padding))
}

/// `images` [N, 3, H, W] in [0, 1] on `device` as the networks take them: [-1, 1], resized
/// (antialiased) to `resized`, padded by replication to a multiple of `factor`, f32.
pub fn to_network_input(
    images: &Tensor,
    device: tch::Device,
    resized: (i64, i64),
    factor: i64,
) -> Result<Tensor> {
    let s = images.size();
    let x = images.to_device(device).to_kind(tch::Kind::Float) * 2.0 - 1.0;
    let x = if resized != (s[2], s[3]) {
        resize_antialias(&x, resized.0, resized.1)?
    } else {
        x
    };
    Ok(pad_to_multiple(&x, factor)?.0)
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
    fn padding_replicates_the_last_row_and_column_and_unpads_back() {
        let x = Tensor::arange(6, (Kind::Float, Device::Cpu)).reshape([1, 1, 2, 3]);
        let (p, pad) = pad_to_multiple(&x, 4).unwrap();
        assert_eq!(pad, (2, 1));
        assert_eq!(p.size(), [1, 1, 4, 4]);
        // Bottom-right corner is the last pixel (5); the padded column repeats column 2.
        assert_eq!(f64::try_from(p.get(0).get(0).get(3).get(3)).unwrap(), 5.0);
        assert_eq!(f64::try_from(p.get(0).get(0).get(0).get(3)).unwrap(), 2.0);
        assert_eq!(unpad(&p, pad).size(), [1, 1, 2, 3]);
        assert_eq!(
            f64::try_from((unpad(&p, pad) - &x).abs().max()).unwrap(),
            0.0
        );
    }
}
