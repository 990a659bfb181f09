//! JPEG photos (read only): baseline or progressive, gray, YCbCr or RGB, used as stored (the
//! EXIF orientation is reported, not applied; see the [module docs](super)).

use std::path::Path;

use super::limits::check_pixels;
use crate::error::{Error, Result};
use crate::map::Map;

pub(super) fn read_jpeg(path: &Path) -> Result<Map> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    // The decoder is fuzzed, but a photo folder is untrusted input and one bad file should not
    // take a whole run down: a panic inside it becomes an error naming the file. Only local
    // buffers are touched, so nothing is left half-updated.
    let (map, orientation) =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| decode_jpeg(path, &bytes)))
            .map_err(|_| Error::format(path, "the JPEG decoder failed on this file"))??;
    // 1 is "as stored"; 0 (written by some cameras for "unknown") and values past 8 make viewers
    // show the image as stored too, so only 2 to 8 disagree with what the user sees.
    if let Some(o @ 2..=8) = orientation {
        tracing::warn!(
            "{}: EXIF orientation {o} asks viewers to {}; the image is used as stored \
             ({}x{}), so geometry and predictions share that pixel grid. If that is not wanted, \
             rotate the file first (e.g. `exiftran -ai` or `mogrify -auto-orient`)",
            path.display(),
            match o {
                2 => "mirror it left to right",
                3 => "rotate it by 180 degrees",
                4 => "mirror it top to bottom",
                5 => "transpose it",
                6 => "rotate it 90 degrees clockwise",
                7 => "transverse it",
                _ => "rotate it 90 degrees counter-clockwise",
            },
            map.width,
            map.height
        );
    }
    Ok(map)
}

/// Decodes the JPEG file `bytes` (read from `path`, which errors name) into a map, and returns
/// the EXIF orientation it declares, if any.
pub(super) fn decode_jpeg(path: &Path, bytes: &[u8]) -> Result<(Map, Option<u16>)> {
    use zune_jpeg::errors::DecodeErrors;
    use zune_jpeg::zune_core::bytestream::ZCursor;
    use zune_jpeg::zune_core::colorspace::ColorSpace;
    use zune_jpeg::zune_core::options::DecoderOptions;
    use zune_jpeg::JpegDecoder;

    let unreadable = |e: DecodeErrors| Error::format(path, format!("not a readable JPEG: {e}"));
    // Strict: a truncated file or corrupt entropy-coded data is an error, where the lenient
    // default would fill what it cannot decode with gray and carry on.
    let options = DecoderOptions::default().set_strict_mode(true);
    let mut headers = JpegDecoder::new_with_options(ZCursor::new(bytes), options);
    headers.decode_headers().map_err(unreadable)?;
    if let Some((w, h)) = headers.dimensions() {
        check_pixels(path, w as u64, h as u64)?;
    }
    let orientation = headers.exif().and_then(|tiff| exif_orientation(tiff));
    let (out, channels) = match headers.input_colorspace() {
        Some(ColorSpace::Luma) => (ColorSpace::Luma, 1),
        Some(ColorSpace::YCbCr | ColorSpace::RGB) => (ColorSpace::RGB, 3),
        Some(ColorSpace::CMYK | ColorSpace::YCCK) => {
            return Err(Error::format(
                path,
                "CMYK JPEG is not supported (its colours depend on a print profile); \
                 convert it to RGB first, e.g. with `magick in.jpg -colorspace sRGB out.jpg`",
            ));
        }
        other => {
            return Err(Error::format(
                path,
                format!(
                    "JPEG colour space {other:?} is not supported; gray, YCbCr and RGB are read"
                ),
            ));
        }
    };
    if ends_after_scan(bytes) == Some(false) {
        return Err(Error::format(
            path,
            "not a readable JPEG: it ends without its end-of-image marker, so the file is \
             truncated (copy or export it again)",
        ));
    }
    // The decoder picks its colour conversion when it reads the headers, so the output colour
    // space is set on a fresh decoder rather than on the one that has read them.
    let mut decoder =
        JpegDecoder::new_with_options(ZCursor::new(bytes), options.jpeg_set_out_colorspace(out));
    let pixels = decoder.decode().map_err(unreadable)?;
    let (w, h) = decoder
        .dimensions()
        .ok_or_else(|| Error::format(path, "JPEG decoder returned no image size"))?;
    if w == 0 || h == 0 {
        return Err(Error::format(path, "JPEG has no pixels"));
    }
    if pixels.len() != w * h * channels {
        return Err(Error::format(
            path,
            format!(
                "JPEG decoder returned {} bytes for a {w}x{h}x{channels} image",
                pixels.len()
            ),
        ));
    }
    let map = Map {
        width: w,
        height: h,
        channels,
        data: pixels.iter().map(|&v| v as f32 / 255.0).collect(),
    };
    Ok((map, orientation))
}

/// Whether the JPEG file `bytes` has an end-of-image marker after the start of its first scan.
/// Without one the file was cut short, which the strict decoder misses when the cut falls in the
/// last row of blocks. `None` when the segments before the first scan cannot be walked; the
/// decoder, which has accepted them, then has the last word.
fn ends_after_scan(bytes: &[u8]) -> Option<bool> {
    let mut at = 2; // past the start-of-image marker
    loop {
        if *bytes.get(at)? != 0xFF {
            return None;
        }
        match *bytes.get(at + 1)? {
            0xFF => at += 1, // fill byte before a marker
            0xDA => break,   // start of scan
            0x01 | 0xD0..=0xD7 => at += 2,
            _ => {
                let len = u16::from_be_bytes([*bytes.get(at + 2)?, *bytes.get(at + 3)?]);
                at = at.checked_add(2 + usize::from(len))?;
            }
        }
    }
    // Entropy-coded data escapes 0xFF as 0xFF 0x00, so 0xFF 0xD9 past this point is the marker.
    Some(bytes[at..].windows(2).any(|w| w == [0xFF, 0xD9]))
}

/// The EXIF orientation (tag 0x0112 of IFD0, 1 to 8 when valid) in `tiff`, an EXIF block as it
/// follows the `Exif\0\0` header of a JPEG's APP1 segment: a TIFF header (`II` or `MM`, 42, the
/// offset of IFD0) and the IFDs it points to. `None` when the tag is absent or anything on the way
/// to it is malformed; never panics, whatever the bytes.
pub(super) fn exif_orientation(tiff: &[u8]) -> Option<u16> {
    let big_endian = match tiff.get(..2)? {
        b"MM" => true,
        b"II" => false,
        _ => return None,
    };
    let u16_at = |at: usize| -> Option<u16> {
        let b: [u8; 2] = tiff.get(at..at.checked_add(2)?)?.try_into().ok()?;
        Some(if big_endian {
            u16::from_be_bytes(b)
        } else {
            u16::from_le_bytes(b)
        })
    };
    let u32_at = |at: usize| -> Option<u32> {
        let b: [u8; 4] = tiff.get(at..at.checked_add(4)?)?.try_into().ok()?;
        Some(if big_endian {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    };
    if u16_at(2)? != 42 {
        return None;
    }
    let ifd0 = usize::try_from(u32_at(4)?).ok()?;
    let entries = u16_at(ifd0)?;
    // Each entry is 12 bytes: tag, type, count, then the value itself when it fits in 4 bytes.
    for i in 0..usize::from(entries) {
        let entry = ifd0.checked_add(2 + 12 * i)?;
        if u16_at(entry)? != 0x0112 {
            continue;
        }
        const SHORT: u16 = 3;
        if u16_at(entry + 2)? != SHORT || u32_at(entry + 4)? == 0 {
            return None;
        }
        return u16_at(entry + 8);
    }
    None
}
