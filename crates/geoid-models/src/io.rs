//! Tensors in and out of the predictors: photos read as [1, 3, H, W] in the encoding a model
//! takes, model outputs written back as maps.

use std::path::Path;

use geoid_core::io::image::{linear_to_srgb, read_image};
use geoid_core::map::Map;
use tch::Tensor;

use crate::error::{Error, Result};

/// The encoding a predictor takes its photos in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhotoEncoding {
    /// As displayed (sRGB): Marigold's. Linear EXR is sRGB-encoded and clipped.
    Display,
    /// Linear light: RGB<->X's. PNG and JPEG are decoded with x^2.2 as its demo loads them;
    /// EXR is taken as it is, clipped to [0, 1].
    Linear,
}

/// A photo as [1, 3, H, W] in [0, 1] in `encoding`. Gray images are repeated to three
/// channels.
pub fn image_tensor(path: &Path, encoding: PhotoEncoding) -> Result<Tensor> {
    let map = read_image(path)?;
    let is_exr = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    let (w, h) = (map.width as i64, map.height as i64);
    let mut data = map.data;
    if let Some(bad) = data.iter().find(|v| !v.is_finite()) {
        return Err(Error::format(
            path,
            format!("holds a non-finite value ({bad})"),
        ));
    }
    match (is_exr, encoding) {
        (true, PhotoEncoding::Display) => {
            tracing::warn!(
                "{}: linear EXR input, sRGB-encoded and clipped to [0, 1]",
                path.display()
            );
            for v in &mut data {
                *v = linear_to_srgb(v.clamp(0.0, 1.0));
            }
        }
        (false, PhotoEncoding::Linear) => {
            for v in &mut data {
                *v = v.clamp(0.0, 1.0).powf(2.2);
            }
        }
        _ => {}
    }
    let t = Tensor::from_slice(&data).reshape([h, w, map.channels as i64]);
    let t = if map.channels == 1 {
        t.repeat([1, 1, 3])
    } else {
        t
    };
    Ok(t.permute([2, 0, 1]).unsqueeze(0).clamp(0.0, 1.0))
}

/// A [C, H, W] tensor as a map (channels interleaved).
pub fn to_map(t: &Tensor) -> Result<Map> {
    let s = t.size();
    let data = Vec::<f32>::try_from(t.permute([1, 2, 0]).contiguous().flatten(0, -1))?;
    Ok(Map {
        width: s[2] as usize,
        height: s[1] as usize,
        channels: s[0] as usize,
        data: data.into(),
    })
}
