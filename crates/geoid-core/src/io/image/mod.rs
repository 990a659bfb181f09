//! PNG (8/16-bit) and EXR (linear float) images, and JPEG photos (read only).
//!
//! Maps live in memory as linear f32 and the formats differ only in how they get there:
//!
//! - PNG and JPEG store integers, so reading scales them to `[0, 1]` (and PNG writing clamps and
//!   rounds). Whether those numbers are sRGB-encoded is a property of the *content* (albedo and
//!   photos are colour and conventionally sRGB in 8/16-bit files; roughness and metallicity are
//!   data and are not), so [`read_image`] returns the stored values and the caller decodes with
//!   [`srgb_to_linear`] where the content calls for it. PNG `sRGB`/`gAMA`/`iCCP` chunks and JPEG
//!   ICC profiles are deliberately not interpreted: predictors write them inconsistently, and the
//!   meaning of a map is fixed by its modality.
//! - EXR stores floats that are linear by convention, so values are taken exactly as stored.
//!
//! JPEG is read so that folders of photos can be fed to the predictor; it is never written, since
//! its loss would corrupt data maps. A photo is used as stored: its EXIF orientation is *not*
//! applied, like the reference VGGT and Marigold loaders, so geometry and predictions share one
//! pixel grid. A file whose orientation asks viewers to rotate or mirror it gets a warning saying
//! so; rotate such files first (e.g. `exiftran -ai` or `mogrify -auto-orient`) if the stored
//! grid is not the one wanted. A truncated or corrupt JPEG is an error rather than an image
//! partly filled with gray, as lenient decoders (and browsers) show it.
//!
//! The decoder is chosen by the file extension rather than by sniffing the content, so a file
//! named `albedo.png` that holds something else fails with an error naming it instead of being
//! read as whatever it happens to be.

use std::path::Path;

use crate::error::{Error, Result};
use crate::map::Map;

mod exr_file;
mod jpeg_file;
mod limits;
mod png_file;
mod srgb;
#[cfg(test)]
mod tests;

pub use self::exr_file::write_exr;
pub use self::limits::{set_max_pixels, MAX_PIXELS_DEFAULT};
pub use self::png_file::{write_png, PngBits};
pub use self::srgb::{linear_to_srgb, srgb_to_linear};

/// The formats [`read_image`] understands, for error messages.
const SUPPORTED: &str = "supported: .png (8/16-bit gray, gray+alpha, RGB, RGBA, palette), \
                         .jpg/.jpeg (8-bit gray, YCbCr, RGB; baseline or progressive) and .exr";

/// The image formats, chosen by file extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Png,
    Jpeg,
    Exr,
}

/// The format of `path` by its extension (case-insensitive), if it is one we read.
fn format_of(path: &Path) -> Option<Format> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    match ext.as_str() {
        "png" => Some(Format::Png),
        "jpg" | "jpeg" => Some(Format::Jpeg),
        "exr" => Some(Format::Exr),
        _ => None,
    }
}

/// Whether [`read_image`] reads `path` by its extension: `.png`, `.exr`, `.jpg` or `.jpeg`, in
/// any case. For listing input folders.
///
/// Only the name is looked at: the file system is not touched, so a caller listing a folder
/// still checks that the entry is a file, and a misnamed file is reported when it is read.
pub fn is_image_file(path: &Path) -> bool {
    format_of(path).is_some()
}

/// Reads a PNG, JPEG or EXR image into a map: 1 channel for gray or single-channel images, 3 for
/// colour.
///
/// PNG and JPEG values are scaled to `[0, 1]` and returned as stored (no sRGB decoding, see the
/// module docs); PNG alpha is dropped because no modality uses it (see [`read_image_and_alpha`]). JPEG pixels are returned in
/// their stored orientation whatever the EXIF orientation says (see the module docs); CMYK JPEGs
/// are refused. EXR values are returned as stored.
pub fn read_image(path: &Path) -> Result<Map> {
    Ok(read_image_and_alpha(path)?.0)
}

/// [`read_image`], and the PNG's alpha channel when it has one (`[0, 1]`, one value per pixel),
/// for a caller that composites transparent photos (VGGT's loader puts them on white).
pub fn read_image_and_alpha(path: &Path) -> Result<(Map, Option<Vec<f32>>)> {
    match format_of(path) {
        Some(Format::Png) => png_file::read_png(path),
        Some(Format::Jpeg) => Ok((jpeg_file::read_jpeg(path)?, None)),
        Some(Format::Exr) => Ok((exr_file::read_exr(path)?, None)),
        None => Err(Error::format(
            path,
            format!("not a supported image file (by its extension); {SUPPORTED}"),
        )),
    }
}
