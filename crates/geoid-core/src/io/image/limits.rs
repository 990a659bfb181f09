//! What an image file may hold: the pixel limit checked against a file's header before decoding
//! (decompression bombs), and the maps a writer accepts.

use std::path::Path;

use crate::error::{Error, Result};
use crate::map::Map;

/// Default limit on the pixels of one image: 100 million, above the largest camera photos (a
/// 61 MP full frame) and below what fits a 32 GB machine once decoded to f32 and processed.
pub const MAX_PIXELS_DEFAULT: u64 = 100_000_000;

static MAX_PIXELS: std::sync::atomic::AtomicU64 =
    std::sync::atomic::AtomicU64::new(MAX_PIXELS_DEFAULT);

/// Sets the limit on pixels per image for this process (the CLI's `--max-pixels`): a small file
/// can declare a huge image (a decompression bomb), so the size in its header is checked
/// against this before anything is allocated.
pub fn set_max_pixels(n: u64) {
    MAX_PIXELS.store(n, std::sync::atomic::Ordering::Relaxed);
}

/// Refuses a `width x height` image at `path` over the pixel limit, before it is decoded.
pub(super) fn check_pixels(path: &Path, width: u64, height: u64) -> Result<()> {
    let limit = MAX_PIXELS.load(std::sync::atomic::Ordering::Relaxed);
    let pixels = width.saturating_mul(height);
    if pixels > limit {
        return Err(Error::format(
            path,
            format!(
                "declares {width} x {height} = {:.1} million pixels, over the limit of {:.1} million \
                 per image (decoding it would take {:.1} GB); downscale it, or raise the limit with \
                 --max-pixels {pixels} if the machine has the memory",
                pixels as f64 / 1e6,
                limit as f64 / 1e6,
                pixels as f64 * 16.0 / 1e9
            ),
        ));
    }
    Ok(())
}

/// Checks that `map` is a 1- or 3-channel, non-empty, well-formed map that `path` can hold.
pub(super) fn check_writable(path: &Path, map: &Map, what: &str) -> Result<()> {
    if map.channels != 1 && map.channels != 3 {
        return Err(Error::input(format!(
            "{}: cannot write a {}-channel map as {what}; 1 (gray) or 3 (RGB) channels are written",
            path.display(),
            map.channels
        )));
    }
    if map.width == 0 || map.height == 0 || map.data.len() != map.width * map.height * map.channels
    {
        return Err(Error::input(format!(
            "{}: map is empty or its data does not match {}x{}x{}",
            path.display(),
            map.width,
            map.height,
            map.channels
        )));
    }
    Ok(())
}
