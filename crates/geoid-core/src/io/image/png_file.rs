//! PNG: 8/16-bit gray, gray+alpha, RGB, RGBA and palette files read as stored values in
//! `[0, 1]`; gray and RGB maps written at 8 or 16 bits.

use std::fs::File;
use std::io::BufReader;
use std::path::Path;

use super::limits::{check_pixels, check_writable};
use super::srgb::linear_to_srgb;
use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;
use crate::map::Map;

/// Sample depth of a written PNG.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PngBits {
    /// 8 bits per sample: small files, enough for sRGB-encoded colour.
    Eight,
    /// 16 bits per sample: for linear data, where 8 bits band visibly in the darks.
    Sixteen,
}

pub(super) fn read_png(path: &Path) -> Result<(Map, Option<Vec<f32>>)> {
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
