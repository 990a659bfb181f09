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

use std::fs::File;
use std::io::{BufReader, Cursor};
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;
use crate::map::Map;

/// The formats [`read_image`] understands, for error messages.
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
fn check_pixels(path: &Path, width: u64, height: u64) -> Result<()> {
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

const SUPPORTED: &str = "supported: .png (8/16-bit gray, gray+alpha, RGB, RGBA, palette), \
                         .jpg/.jpeg (8-bit gray, YCbCr, RGB; baseline or progressive) and .exr";

/// Sample depth of a written PNG.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PngBits {
    /// 8 bits per sample: small files, enough for sRGB-encoded colour.
    Eight,
    /// 16 bits per sample: for linear data, where 8 bits band visibly in the darks.
    Sixteen,
}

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
        Some(Format::Png) => read_png(path),
        Some(Format::Jpeg) => Ok((read_jpeg(path)?, None)),
        Some(Format::Exr) => Ok((read_exr(path)?, None)),
        None => Err(Error::format(
            path,
            format!("not a supported image file (by its extension); {SUPPORTED}"),
        )),
    }
}

fn read_png(path: &Path) -> Result<(Map, Option<Vec<f32>>)> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    // EXPAND turns palette images into RGB(A) and 1/2/4-bit gray into 8-bit, so only 8 and 16
    // bits of gray/RGB with or without alpha remain to handle below.
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder
        .read_info()
        .map_err(|e| Error::format(path, format!("not a readable PNG: {e}")))?;
    let (w, h) = reader.info().size();
    check_pixels(path, w.into(), h.into())?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| Error::format(path, "PNG is too large to decode on this machine"))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| Error::format(path, format!("PNG image data is unreadable: {e}")))?;
    let (stored, keep) = match info.color_type {
        png::ColorType::Grayscale => (1, 1),
        png::ColorType::GrayscaleAlpha => (2, 1),
        png::ColorType::Rgb => (3, 3),
        png::ColorType::Rgba => (4, 3),
        png::ColorType::Indexed => {
            return Err(Error::format(
                path,
                "palette PNG was not expanded to RGB by the decoder",
            ));
        }
    };
    let bytes_per_sample = match info.bit_depth {
        png::BitDepth::Eight => 1,
        png::BitDepth::Sixteen => 2,
        other => {
            return Err(Error::format(
                path,
                format!(
                    "unsupported PNG bit depth {} after expansion; 8 or 16 bits are read",
                    other as u8
                ),
            ));
        }
    };
    let (w, h) = (info.width as usize, info.height as usize);
    if w == 0 || h == 0 {
        return Err(Error::format(path, "PNG has no pixels"));
    }
    let row_bytes = w * stored * bytes_per_sample;
    if info.line_size < row_bytes || buf.len() < info.line_size * (h - 1) + row_bytes {
        return Err(Error::format(
            path,
            "PNG decoder returned fewer bytes than the image needs",
        ));
    }
    let mut data = Vec::with_capacity(w * h * keep);
    let mut alpha = (stored > keep).then(|| Vec::with_capacity(w * h));
    let max = if bytes_per_sample == 1 {
        255.0
    } else {
        65535.0
    };
    for y in 0..h {
        let row = &buf[y * info.line_size..y * info.line_size + row_bytes];
        for px in row.chunks_exact(stored * bytes_per_sample) {
            let sample = |i: usize| -> f32 {
                if bytes_per_sample == 1 {
                    px[i] as f32 / max
                } else {
                    u16::from_be_bytes([px[2 * i], px[2 * i + 1]]) as f32 / max
                }
            };
            data.extend((0..keep).map(sample));
            if let Some(a) = alpha.as_mut() {
                a.push(sample(keep));
            }
        }
    }
    Ok((
        Map {
            width: w,
            height: h,
            channels: keep,
            data: data.into(),
        },
        alpha,
    ))
}

fn read_jpeg(path: &Path) -> Result<Map> {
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
fn decode_jpeg(path: &Path, bytes: &[u8]) -> Result<(Map, Option<u16>)> {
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
fn exif_orientation(tiff: &[u8]) -> Option<u16> {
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

fn read_exr(path: &Path) -> Result<Map> {
    use exr::prelude::{FlatSamples, ReadChannels, ReadLayers};

    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| match e {
        exr::error::Error::Io(io) => Error::io(path, io),
        other => Error::format(path, format!("not a readable OpenEXR file: {other}")),
    })?;
    for header in &meta.headers {
        let size = header.layer_size;
        check_pixels(path, size.0 as u64, size.1 as u64)?;
    }
    let image = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| match e {
            exr::error::Error::Io(io) => Error::io(path, io),
            other => Error::format(path, format!("not a readable OpenEXR file: {other}")),
        })?;
    let layer = image.layer_data;
    let (w, h) = (layer.size.0, layer.size.1);
    if w == 0 || h == 0 {
        return Err(Error::format(path, "EXR layer has no pixels"));
    }
    let channels = &layer.channel_data.list;
    let names: Vec<String> = channels.iter().map(|c| c.name.to_string()).collect();
    let find = |n: &str| names.iter().position(|x| x == n);
    let listed = || names.join(", ");

    // Which stored channels become the map's channels, in order.
    let picked: Vec<usize> = if let (Some(r), Some(g), Some(b)) = (find("R"), find("G"), find("B"))
    {
        let extra: Vec<&str> = names
            .iter()
            .filter(|n| !matches!(n.as_str(), "R" | "G" | "B" | "A"))
            .map(String::as_str)
            .collect();
        if !extra.is_empty() {
            tracing::warn!(
                "{}: reading R, G, B and ignoring channel(s) {}",
                path.display(),
                extra.join(", ")
            );
        }
        vec![r, g, b]
    } else if find("RY").is_some() || find("BY").is_some() {
        // Luminance/chroma files carry colour in RY/BY; reading Y alone would silently turn a
        // colour image into gray.
        return Err(Error::format(
            path,
            format!(
                "luminance/chroma EXR (channels {}) is not supported; save it as R, G, B",
                listed()
            ),
        ));
    } else if let Some(y) = find("Y") {
        vec![y]
    } else {
        let non_alpha: Vec<usize> = (0..names.len()).filter(|&i| names[i] != "A").collect();
        match non_alpha.as_slice() {
            [only] => vec![*only],
            _ => {
                return Err(Error::format(
                    path,
                    format!(
                        "EXR channels [{}] are neither R, G, B(, A), nor Y, nor a single channel; \
                         save colour as R, G, B and scalar maps as Y",
                        listed()
                    ),
                ));
            }
        }
    };

    let mut planes: Vec<Vec<f32>> = Vec::with_capacity(picked.len());
    for &i in &picked {
        let ch = &channels[i];
        if ch.sampling.0 != 1 || ch.sampling.1 != 1 {
            return Err(Error::format(
                path,
                format!(
                    "EXR channel `{}` is subsampled; only full-resolution channels are read",
                    names[i]
                ),
            ));
        }
        let plane: Vec<f32> = match &ch.sample_data {
            FlatSamples::F16(v) => v.iter().map(|s| s.to_f32()).collect(),
            FlatSamples::F32(v) => v.clone(),
            FlatSamples::U32(v) => v.iter().map(|&s| s as f32).collect(),
        };
        if plane.len() != w * h {
            return Err(Error::format(
                path,
                format!(
                    "EXR channel `{}` holds {} samples, expected {w}x{h}",
                    names[i],
                    plane.len()
                ),
            ));
        }
        planes.push(plane);
    }
    let c = planes.len();
    let mut data = vec![0f32; w * h * c];
    for (k, plane) in planes.iter().enumerate() {
        for (px, &v) in data.chunks_exact_mut(c).zip(plane) {
            px[k] = v;
        }
    }
    Ok(Map {
        width: w,
        height: h,
        channels: c,
        data: data.into(),
    })
}

/// Checks that `map` is a 1- or 3-channel, non-empty, well-formed map that `path` can hold.
fn check_writable(path: &Path, map: &Map, what: &str) -> Result<()> {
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

/// Writes a 1- or 3-channel map as a gray or RGB PNG, atomically.
///
/// Values are clamped to `[0, 1]` (NaN is written as 0), sRGB-encoded when `encode_srgb` (for
/// albedo, so 8 bits spend their levels where the eye sees them) or kept linear otherwise, then
/// rounded to the nearest level. sRGB-encoded files carry an `sRGB` chunk so viewers show them
/// right; linear ones carry no colour chunk, as is usual for data textures.
pub fn write_png(path: &Path, map: &Map, bits: PngBits, encode_srgb: bool) -> Result<()> {
    check_writable(path, map, "PNG")?;
    let (w, h) = match (u32::try_from(map.width), u32::try_from(map.height)) {
        (Ok(w), Ok(h)) => (w, h),
        _ => {
            return Err(Error::input(format!(
                "{}: map is too large for PNG",
                path.display()
            )))
        }
    };
    let level = |v: f32| -> f32 {
        let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
        if encode_srgb {
            linear_to_srgb(v).clamp(0.0, 1.0)
        } else {
            v
        }
    };
    let samples: Vec<u8> = match bits {
        PngBits::Eight => map
            .data
            .iter()
            .map(|&v| (level(v) * 255.0).round() as u8)
            .collect(),
        PngBits::Sixteen => map
            .data
            .iter()
            .flat_map(|&v| ((level(v) * 65535.0).round() as u16).to_be_bytes())
            .collect(),
    };
    let mut bytes = Vec::new();
    let encoded = (|| -> std::result::Result<(), png::EncodingError> {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(if map.channels == 1 {
            png::ColorType::Grayscale
        } else {
            png::ColorType::Rgb
        });
        enc.set_depth(match bits {
            PngBits::Eight => png::BitDepth::Eight,
            PngBits::Sixteen => png::BitDepth::Sixteen,
        });
        if encode_srgb {
            enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
        }
        let mut writer = enc.write_header()?;
        writer.write_image_data(&samples)?;
        writer.finish()
    })();
    encoded.map_err(|e| Error::input(format!("{}: PNG encoding failed: {e}", path.display())))?;
    write_bytes_atomic(path, &bytes)
}

/// Writes a 1-channel map as EXR channel `Y` or a 3-channel map as `R`, `G`, `B`, f32, linear,
/// losslessly (ZIP) and atomically. Values are written as they are, NaN and all.
pub fn write_exr(path: &Path, map: &Map) -> Result<()> {
    use exr::prelude::{
        AnyChannel, AnyChannels, Encoding, FlatSamples, Image, SmallVec, WritableImage,
    };

    check_writable(path, map, "EXR")?;
    let c = map.channels;
    let names: &[&str] = if c == 1 { &["Y"] } else { &["R", "G", "B"] };
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let plane: Vec<f32> = map.data.iter().skip(k).step_by(c).copied().collect();
            AnyChannel::new(*name, FlatSamples::F32(plane))
        })
        .collect();
    let image = Image::from_encoded_channels(
        (map.width, map.height),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(list),
    );
    let mut bytes = Cursor::new(Vec::new());
    image
        .write()
        .to_buffered(&mut bytes)
        .map_err(|e| Error::input(format!("{}: EXR encoding failed: {e}", path.display())))?;
    write_bytes_atomic(path, bytes.get_ref())
}

/// Decodes an sRGB-encoded value to linear with the exact IEC 61966-2-1 piecewise curve (the
/// linear toe matters: a pure 2.2 power would shift dark albedo by several percent).
pub fn srgb_to_linear(x: f32) -> f32 {
    let x = x as f64;
    let y = if x <= 0.04045 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    };
    y as f32
}

/// Encodes a linear value to sRGB with the exact IEC 61966-2-1 piecewise curve, the inverse of
/// [`srgb_to_linear`].
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = x as f64;
    let y = if x <= 0.0031308 {
        x * 12.92
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    y as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(width: usize, height: usize, channels: usize, data: Vec<f32>) -> Map {
        Map {
            width,
            height,
            channels,
            data: data.into(),
        }
    }

    /// Writes a raw PNG with the given layout so the reader is tested on files this module's
    /// writer would never produce (palette, alpha, low bit depths).
    fn raw_png(
        path: &Path,
        w: u32,
        h: u32,
        color: png::ColorType,
        depth: png::BitDepth,
        data: &[u8],
        palette: Option<&[u8]>,
    ) {
        let file = File::create(path).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
        enc.set_color(color);
        enc.set_depth(depth);
        if let Some(p) = palette {
            enc.set_palette(p.to_vec());
        }
        let mut wr = enc.write_header().unwrap();
        wr.write_image_data(data).unwrap();
        wr.finish().unwrap();
    }

    #[test]
    fn srgb_curve_by_hand() {
        // ((0.5 + 0.055) / 1.055)^2.4 = 0.526066...^2.4 = 0.214041140
        assert!((srgb_to_linear(0.5) - 0.214_041_14).abs() < 1e-7);
        // Linear toe: 0.04045 / 12.92 = 0.0031308050
        assert!((srgb_to_linear(0.04045) - 0.003_130_805).abs() < 1e-9);
        assert!((srgb_to_linear(0.02) - 0.02 / 12.92).abs() < 1e-9);
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-7);
        // 1.055 * 0.5^(1/2.4) - 0.055 = 1.055 * 0.7491535 - 0.055 = 0.7353570
        assert!((linear_to_srgb(0.5) - 0.735_357).abs() < 1e-6);
        // Linear toe: 0.003 * 12.92 = 0.03876
        assert!((linear_to_srgb(0.003) - 0.038_76).abs() < 1e-8);
        // At the knee the published constants leave the two pieces 3e-8 apart (0.04044994 by the
        // toe, 0.04044991 by the power law): either side is within 1e-7.
        assert!((linear_to_srgb(0.003_130_8) - 0.040_449_94).abs() < 1e-7);
        assert!((linear_to_srgb(1.0) - 1.0).abs() < 1e-7);
        // The two pieces meet (to within the curve's published rounding) and invert each other.
        for i in 0..=1000 {
            let x = i as f32 / 1000.0;
            assert!((linear_to_srgb(srgb_to_linear(x)) - x).abs() < 2e-6, "{x}");
        }
    }

    #[test]
    fn png_round_trips_8_and_16_bit_gray_and_rgb() {
        let dir = tempfile::tempdir().unwrap();
        let rgb = map(3, 2, 3, (0..18).map(|i| i as f32 / 17.0).collect());
        let gray = map(2, 2, 1, vec![0.0, 0.25, 0.5, 1.0]);
        for (bits, levels) in [(PngBits::Eight, 255.0f32), (PngBits::Sixteen, 65535.0)] {
            for m in [&rgb, &gray] {
                let p = dir.path().join(format!("a{}{levels}.PNG", m.channels));
                write_png(&p, m, bits, false).unwrap();
                let back = read_image(&p).unwrap();
                assert_eq!(
                    (back.width, back.height, back.channels),
                    (m.width, m.height, m.channels)
                );
                for (a, b) in m.data.iter().zip(&back.data) {
                    assert!((a - b).abs() <= 0.5 / levels + 1e-7, "{a} {b} at {levels}");
                }
            }
        }
    }

    #[test]
    fn png_clamps_rounds_and_encodes_srgb() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.png");
        // -1 and NaN clamp to 0, 2 clamps to 1; 0.5/255 would round half away (to 1 level), 0.49
        // levels rounds down.
        let m = map(
            5,
            1,
            1,
            vec![-1.0, 2.0, f32::NAN, 0.51 / 255.0, 0.49 / 255.0],
        );
        write_png(&p, &m, PngBits::Eight, false).unwrap();
        let back = read_image(&p).unwrap();
        assert_eq!(back.data, vec![0.0, 1.0, 0.0, 1.0 / 255.0, 0.0].into());
        // sRGB: linear 0.214041 encodes to 0.5 -> level 127.5 -> 128 (nearest, half up).
        let m = map(1, 1, 1, vec![0.214_041_14]);
        write_png(&p, &m, PngBits::Eight, true).unwrap();
        let back = read_image(&p).unwrap();
        assert!(back.data[0] == 128.0 / 255.0 || back.data[0] == 127.0 / 255.0);
        // Linear 0.5 encodes to 0.735357 -> level 187.52 -> 188.
        let m = map(1, 1, 1, vec![0.5]);
        write_png(&p, &m, PngBits::Eight, true).unwrap();
        assert_eq!(read_image(&p).unwrap().data, vec![188.0 / 255.0].into());
        // And decoding it gives back the linear value within one 8-bit step.
        assert!((srgb_to_linear(188.0 / 255.0) - 0.5).abs() < 0.005);
    }

    #[test]
    fn png_reader_handles_alpha_palette_and_low_bit_depth() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.png");
        // RGBA 8-bit: alpha dropped.
        raw_png(
            &p,
            1,
            1,
            png::ColorType::Rgba,
            png::BitDepth::Eight,
            &[255, 0, 51, 7],
            None,
        );
        assert_eq!(read_image(&p).unwrap(), map(1, 1, 3, vec![1.0, 0.0, 0.2]));
        let (m, alpha) = read_image_and_alpha(&p).unwrap();
        assert_eq!(m, map(1, 1, 3, vec![1.0, 0.0, 0.2]));
        assert_eq!(alpha, Some(vec![7.0 / 255.0]));
        // Gray+alpha 16-bit: one channel.
        raw_png(
            &p,
            2,
            1,
            png::ColorType::GrayscaleAlpha,
            png::BitDepth::Sixteen,
            &[0xff, 0xff, 0, 0, 0, 0, 0xff, 0xff],
            None,
        );
        assert_eq!(read_image(&p).unwrap(), map(2, 1, 1, vec![1.0, 0.0]));
        assert_eq!(read_image_and_alpha(&p).unwrap().1, Some(vec![0.0, 1.0]));
        // Palette 8-bit: expanded to RGB.
        raw_png(
            &p,
            2,
            1,
            png::ColorType::Indexed,
            png::BitDepth::Eight,
            &[1, 0],
            Some(&[0, 0, 0, 255, 51, 0]),
        );
        assert_eq!(
            read_image(&p).unwrap(),
            map(2, 1, 3, vec![1.0, 0.2, 0.0, 0.0, 0.0, 0.0])
        );
        assert_eq!(read_image_and_alpha(&p).unwrap().1, None);
        // 2-bit gray: levels 0..3 scaled to 0..1.
        raw_png(
            &p,
            4,
            1,
            png::ColorType::Grayscale,
            png::BitDepth::Two,
            &[0b0001_1011],
            None,
        );
        assert_eq!(
            read_image(&p).unwrap(),
            map(4, 1, 1, vec![0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
        );
        // RGB 16-bit, two rows (checks the row stride).
        let mut data = Vec::new();
        for v in [0u16, 65535, 32768, 1, 2, 3] {
            data.extend(v.to_be_bytes());
        }
        raw_png(
            &p,
            1,
            2,
            png::ColorType::Rgb,
            png::BitDepth::Sixteen,
            &data,
            None,
        );
        let m = read_image(&p).unwrap();
        assert_eq!((m.width, m.height, m.channels), (1, 2, 3));
        assert_eq!(m.data[2], 32768.0 / 65535.0);
        assert_eq!(m.data[5], 3.0 / 65535.0);
    }

    #[test]
    fn exr_round_trips_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let rgb = map(3, 2, 3, (0..18).map(|i| i as f32 * 0.37 - 1.5).collect());
        let p = dir.path().join("a.EXR");
        write_exr(&p, &rgb).unwrap();
        assert_eq!(read_image(&p).unwrap(), rgb);
        let gray = map(2, 3, 1, vec![0.0, 1e-9, 7.5, -2.0, 0.125, 3e9]);
        let p = dir.path().join("g.exr");
        write_exr(&p, &gray).unwrap();
        assert_eq!(read_image(&p).unwrap(), gray);
        // No temporary files are left next to the outputs.
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 2, "{names:?}");
    }

    /// Writes an EXR with arbitrary channels (names, f16/u32 samples) as other tools would.
    fn raw_exr(path: &Path, w: usize, h: usize, channels: Vec<(&str, exr::prelude::FlatSamples)>) {
        use exr::prelude::{AnyChannel, AnyChannels, Image, WritableImage};
        let list = channels
            .into_iter()
            .map(|(n, s)| AnyChannel::new(n, s))
            .collect();
        Image::from_channels((w, h), AnyChannels::sort(list))
            .write()
            .to_file(path)
            .unwrap();
    }

    #[test]
    fn exr_reader_maps_channel_sets() {
        use exr::prelude::{f16, FlatSamples};
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.exr");
        // RGBA half: alpha dropped, order R, G, B regardless of the file's alphabetical order.
        let h = |v: &[f32]| FlatSamples::F16(v.iter().map(|&x| f16::from_f32(x)).collect());
        raw_exr(
            &p,
            2,
            1,
            vec![
                ("A", h(&[1.0, 1.0])),
                ("B", h(&[0.5, 0.25])),
                ("G", h(&[2.0, 3.0])),
                ("R", h(&[-1.0, 4.0])),
            ],
        );
        assert_eq!(
            read_image(&p).unwrap(),
            map(2, 1, 3, vec![-1.0, 2.0, 0.5, 4.0, 3.0, 0.25])
        );
        // A single channel of any name, u32 samples.
        raw_exr(&p, 2, 1, vec![("roughness", FlatSamples::U32(vec![3, 9]))]);
        assert_eq!(read_image(&p).unwrap(), map(2, 1, 1, vec![3.0, 9.0]));
        // Y plus alpha.
        raw_exr(
            &p,
            1,
            1,
            vec![
                ("Y", FlatSamples::F32(vec![0.75])),
                ("A", FlatSamples::F32(vec![0.0])),
            ],
        );
        assert_eq!(read_image(&p).unwrap(), map(1, 1, 1, vec![0.75]));
        // Two unrelated channels: ambiguous, named in the error.
        raw_exr(
            &p,
            1,
            1,
            vec![
                ("U", FlatSamples::F32(vec![0.0])),
                ("V", FlatSamples::F32(vec![0.0])),
            ],
        );
        let e = read_image(&p).unwrap_err().to_string();
        assert!(e.contains("x.exr") && e.contains("[U, V]"), "{e}");
        // Luminance/chroma is refused rather than read as gray.
        raw_exr(
            &p,
            1,
            1,
            vec![
                ("Y", FlatSamples::F32(vec![0.0])),
                ("RY", FlatSamples::F32(vec![0.0])),
                ("BY", FlatSamples::F32(vec![0.0])),
            ],
        );
        assert!(read_image(&p).unwrap_err().to_string().contains("chroma"));
    }

    /// Encodes `pixels` (gray or RGB, `w`x`h`) as a JPEG at quality 100 without chroma
    /// subsampling, so flat 8x8 blocks decode to within a level or two of the input; `exif` is a
    /// TIFF block to embed as an APP1 Exif segment.
    fn jpeg_bytes(
        w: u16,
        h: u16,
        color: jpeg_encoder::ColorType,
        pixels: &[u8],
        exif: Option<&[u8]>,
        progressive: bool,
    ) -> Vec<u8> {
        let mut bytes = Vec::new();
        let mut enc = jpeg_encoder::Encoder::new(&mut bytes, 100);
        enc.set_sampling_factor(jpeg_encoder::SamplingFactor::F_1_1);
        enc.set_progressive(progressive);
        if let Some(tiff) = exif {
            enc.add_exif_metadata(tiff).unwrap();
        }
        enc.encode(pixels, w, h, color).unwrap();
        bytes
    }

    /// A 16x8 RGB image: the left 8x8 block (200, 100, 50), the right one (10, 240, 128).
    fn two_patches_rgb() -> Vec<u8> {
        let mut px = Vec::new();
        for _y in 0..8 {
            for x in 0..16 {
                px.extend(if x < 8 {
                    [200, 100, 50]
                } else {
                    [10, 240, 128]
                });
            }
        }
        px
    }

    /// Asserts that `m` is `w`x`h`x`c` and every pixel is within `tol` levels (of 255) of
    /// `expect(x)`, the stored value at column `x`.
    fn assert_levels(
        m: &Map,
        (w, h, c): (usize, usize, usize),
        expect: impl Fn(usize) -> Vec<u8>,
        tol: f32,
    ) {
        assert_eq!((m.width, m.height, m.channels), (w, h, c));
        for (i, px) in m.data.chunks_exact(c).enumerate() {
            let want = expect(i % w);
            for (k, (&got, &want)) in px.iter().zip(&want).enumerate() {
                assert!(
                    (got * 255.0 - want as f32).abs() <= tol,
                    "pixel {i} channel {k}: {} vs {want}",
                    got * 255.0
                );
            }
        }
    }

    #[test]
    fn jpeg_colour_reads_as_stored_values() {
        let dir = tempfile::tempdir().unwrap();
        let expect = |x: usize| {
            if x < 8 {
                vec![200, 100, 50]
            } else {
                vec![10, 240, 128]
            }
        };
        for (name, progressive) in [("photo.JPG", false), ("photo.jpeg", true)] {
            let p = dir.path().join(name);
            let bytes = jpeg_bytes(
                16,
                8,
                jpeg_encoder::ColorType::Rgb,
                &two_patches_rgb(),
                None,
                progressive,
            );
            std::fs::write(&p, bytes).unwrap();
            let m = read_image(&p).unwrap();
            // Within JPEG's colour-conversion rounding of the stored levels, not sRGB-decoded
            // (200/255 = 0.784 would be 0.578 decoded).
            assert_levels(&m, (16, 8, 3), expect, 3.0);
            assert!((m.data[0] - 200.0 / 255.0).abs() < 0.012, "{}", m.data[0]);
        }
    }

    #[test]
    fn jpeg_gray_reads_as_one_channel() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("gray.jpg");
        let px: Vec<u8> = (0..16 * 8)
            .map(|i| if i % 16 < 8 { 64 } else { 192 })
            .collect();
        std::fs::write(
            &p,
            jpeg_bytes(16, 8, jpeg_encoder::ColorType::Luma, &px, None, false),
        )
        .unwrap();
        let m = read_image(&p).unwrap();
        assert_levels(&m, (16, 8, 1), |x| vec![if x < 8 { 64 } else { 192 }], 1.0);
    }

    /// A TIFF-structured EXIF block, as it follows `Exif\0\0`: IFD0 holds `ImageWidth` and then
    /// `Orientation` = `orientation`, in the given byte order.
    fn exif_tiff(big_endian: bool, orientation: u16) -> Vec<u8> {
        let u16b = |v: u16| {
            if big_endian {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let u32b = |v: u32| {
            if big_endian {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let mut t = Vec::new();
        t.extend(if big_endian { b"MM" } else { b"II" });
        t.extend(u16b(42));
        t.extend(u32b(8)); // IFD0 right after the header
        t.extend(u16b(2));
        // ImageWidth: LONG, count 1, value 4.
        t.extend(u16b(0x0100));
        t.extend(u16b(4));
        t.extend(u32b(1));
        t.extend(u32b(4));
        // Orientation: SHORT, count 1, value in the first two bytes of the value field.
        t.extend(u16b(0x0112));
        t.extend(u16b(3));
        t.extend(u32b(1));
        t.extend(u16b(orientation));
        t.extend([0, 0]);
        t.extend(u32b(0)); // no IFD1
        t
    }

    #[test]
    fn exif_orientation_parser() {
        assert_eq!(exif_orientation(&exif_tiff(false, 6)), Some(6));
        assert_eq!(exif_orientation(&exif_tiff(true, 6)), Some(6));
        assert_eq!(exif_orientation(&exif_tiff(true, 1)), Some(1));
        // Hand-checked bytes of the little-endian block: the tag sits at offset 22.
        let t = exif_tiff(false, 8);
        assert_eq!(&t[..10], &[b'I', b'I', 42, 0, 8, 0, 0, 0, 2, 0]);
        assert_eq!(&t[22..32], &[0x12, 0x01, 3, 0, 1, 0, 0, 0, 8, 0]);
        assert_eq!(exif_orientation(&t), Some(8));
        // No orientation tag: the second entry renamed to 0x0113.
        let mut t = exif_tiff(false, 6);
        t[22] = 0x13;
        assert_eq!(exif_orientation(&t), None);
        // Malformed: wrong byte-order mark, wrong magic, IFD0 past the end, wrong value type.
        let mut t = exif_tiff(false, 6);
        t[0] = b'X';
        assert_eq!(exif_orientation(&t), None);
        let mut t = exif_tiff(true, 6);
        t[3] = 43;
        assert_eq!(exif_orientation(&t), None);
        let mut t = exif_tiff(false, 6);
        t[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(exif_orientation(&t), None);
        let mut t = exif_tiff(false, 6);
        t[24] = 4;
        assert_eq!(exif_orientation(&t), None);
        // A huge entry count over a short block, and every truncation, end without panicking.
        let mut t = exif_tiff(false, 6);
        t[22] = 0x13;
        t[8..10].copy_from_slice(&u16::MAX.to_le_bytes());
        assert_eq!(exif_orientation(&t), None);
        let t = exif_tiff(true, 6);
        for n in 0..t.len() {
            let got = exif_orientation(&t[..n]);
            assert!(got.is_none() || (n >= 32 && got == Some(6)), "{n}: {got:?}");
        }
        assert_eq!(exif_orientation(&[]), None);
    }

    #[test]
    fn jpeg_exif_orientation_is_reported_not_applied() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rotated.jpg");
        // 16x8 stored; orientation 6 would show it 8x16.
        let bytes = jpeg_bytes(
            16,
            8,
            jpeg_encoder::ColorType::Rgb,
            &two_patches_rgb(),
            Some(&exif_tiff(true, 6)),
            false,
        );
        std::fs::write(&p, &bytes).unwrap();
        let (m, orientation) = decode_jpeg(&p, &bytes).unwrap();
        assert_eq!(orientation, Some(6));
        let expect = |x: usize| {
            if x < 8 {
                vec![200, 100, 50]
            } else {
                vec![10, 240, 128]
            }
        };
        assert_levels(&m, (16, 8, 3), expect, 3.0);
        // The public path reads it the same (and warns).
        assert_eq!(read_image(&p).unwrap(), m);
        // Without EXIF there is no orientation.
        let plain = jpeg_bytes(
            16,
            8,
            jpeg_encoder::ColorType::Rgb,
            &two_patches_rgb(),
            None,
            false,
        );
        assert_eq!(decode_jpeg(&p, &plain).unwrap().1, None);
    }

    #[test]
    fn jpeg_damage_and_cmyk_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        // Noise, so that most of the file is entropy-coded data (a flat image is mostly headers).
        let mut state = 12345u32;
        let noise: Vec<u8> = (0..64 * 48 * 3)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (state >> 24) as u8
            })
            .collect();
        let bytes = jpeg_bytes(64, 48, jpeg_encoder::ColorType::Rgb, &noise, None, false);
        assert!(bytes.len() > 4000, "{}", bytes.len());
        let p = dir.path().join("cut.jpg");
        std::fs::write(&p, &bytes).unwrap();
        assert_eq!(read_image(&p).unwrap().width, 64);
        // Cut in the headers, in the entropy-coded data, in its last row of blocks, and just
        // before the end marker.
        for n in [
            0,
            2,
            20,
            400,
            bytes.len() / 2,
            bytes.len() - 40,
            bytes.len() - 2,
        ] {
            std::fs::write(&p, &bytes[..n]).unwrap();
            let e = read_image(&p).unwrap_err();
            assert!(matches!(e, Error::Format { .. }), "{n}: {e}");
            let e = e.to_string();
            assert!(
                e.contains("cut.jpg") && e.contains("not a readable JPEG"),
                "{n}: {e}"
            );
        }
        // No prefix panics, whatever it decodes to.
        for n in 0..bytes.len() {
            let _ = decode_jpeg(&p, &bytes[..n]);
        }
        let p = dir.path().join("print.jpg");
        let cmyk = [0u8, 128, 255, 10].repeat(8 * 8);
        std::fs::write(
            &p,
            jpeg_bytes(8, 8, jpeg_encoder::ColorType::Cmyk, &cmyk, None, false),
        )
        .unwrap();
        let e = read_image(&p).unwrap_err().to_string();
        assert!(e.contains("print.jpg") && e.contains("CMYK"), "{e}");
    }

    #[test]
    fn image_files_by_extension() {
        for name in [
            "a.png",
            "a.PNG",
            "b.exr",
            "c.jpg",
            "c.Jpg",
            "d.jpeg",
            "d.JPEG",
            "dir/e.JpEg",
        ] {
            assert!(is_image_file(Path::new(name)), "{name}");
        }
        for name in ["a.tif", "a.jpe", "a.png.txt", "png", "a", ""] {
            assert!(!is_image_file(Path::new(name)), "{name}");
        }
    }

    #[test]
    fn errors_name_the_file_and_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("albedo.tif");
        std::fs::write(&p, b"x").unwrap();
        let e = read_image(&p).unwrap_err().to_string();
        assert!(
            e.contains("albedo.tif")
                && e.contains(".png")
                && e.contains(".jpg")
                && e.contains(".exr"),
            "{e}"
        );
        let p = dir.path().join("broken.jpeg");
        std::fs::write(&p, b"not a jpeg at all").unwrap();
        let e = read_image(&p).unwrap_err().to_string();
        assert!(
            e.contains("broken.jpeg") && e.contains("not a readable JPEG"),
            "{e}"
        );
        let p = dir.path().join("broken.png");
        std::fs::write(&p, b"not a png at all").unwrap();
        let e = read_image(&p).unwrap_err().to_string();
        assert!(
            e.contains("broken.png") && e.contains("not a readable PNG"),
            "{e}"
        );
        let p = dir.path().join("broken.exr");
        std::fs::write(&p, b"not an exr at all").unwrap();
        let e = read_image(&p).unwrap_err().to_string();
        assert!(e.contains("broken.exr") && e.contains("OpenEXR"), "{e}");
        let p = dir.path().join("missing.png");
        assert!(matches!(read_image(&p), Err(Error::Io { .. })));
        let e = write_png(&p, &map(1, 1, 2, vec![0.0, 0.0]), PngBits::Eight, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("2-channel"), "{e}");
        assert!(!p.exists());
    }
}
