//! PNG (8/16-bit) and EXR (linear float) images.
//!
//! Maps live in memory as linear f32 and the two formats differ only in how they get there:
//!
//! - PNG stores integers, so reading scales them to `[0, 1]` and writing clamps and rounds. Whether
//!   those numbers are sRGB-encoded is a property of the *content* (albedo is a colour and is
//!   conventionally sRGB in 8/16-bit files; roughness and metallicity are data and are not), so
//!   [`read_image`] returns the stored values and the caller decodes with [`srgb_to_linear`] where
//!   the content calls for it. `sRGB`/`gAMA`/`iCCP` chunks are deliberately not interpreted:
//!   predictors write them inconsistently, and the meaning of a map is fixed by its modality.
//! - EXR stores floats that are linear by convention, so values are taken exactly as stored.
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
const SUPPORTED: &str = "supported: .png (8/16-bit gray, gray+alpha, RGB, RGBA, palette) and .exr";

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
    Exr,
}

/// The format of `path` by its extension (case-insensitive), if it is one we read and write.
fn format_of(path: &Path) -> Option<Format> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    match ext.as_str() {
        "png" => Some(Format::Png),
        "exr" => Some(Format::Exr),
        _ => None,
    }
}

/// Reads a PNG or EXR image into a map: 1 channel for gray or single-channel images, 3 for colour.
///
/// PNG values are scaled to `[0, 1]` and returned as stored (no sRGB decoding, see the module
/// docs); alpha is dropped because no modality uses it. EXR values are returned as stored.
pub fn read_image(path: &Path) -> Result<Map> {
    match format_of(path) {
        Some(Format::Png) => read_png(path),
        Some(Format::Exr) => read_exr(path),
        None => Err(Error::format(
            path,
            format!("not a supported image file (by its extension); {SUPPORTED}"),
        )),
    }
}

fn read_png(path: &Path) -> Result<Map> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    // EXPAND turns palette images into RGB(A) and 1/2/4-bit gray into 8-bit, so only 8 and 16
    // bits of gray/RGB with or without alpha remain to handle below.
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder
        .read_info()
        .map_err(|e| Error::format(path, format!("not a readable PNG: {e}")))?;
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
    for y in 0..h {
        let row = &buf[y * info.line_size..y * info.line_size + row_bytes];
        if bytes_per_sample == 1 {
            for px in row.chunks_exact(stored) {
                data.extend(px[..keep].iter().map(|&v| v as f32 / 255.0));
            }
        } else {
            for px in row.chunks_exact(stored * 2) {
                data.extend(
                    px[..keep * 2]
                        .chunks_exact(2)
                        .map(|s| u16::from_be_bytes([s[0], s[1]]) as f32 / 65535.0),
                );
            }
        }
    }
    Ok(Map {
        width: w,
        height: h,
        channels: keep,
        data,
    })
}

fn read_exr(path: &Path) -> Result<Map> {
    use exr::prelude::{FlatSamples, ReadChannels, ReadLayers};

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
        data,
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
            data,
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
        assert_eq!(back.data, vec![0.0, 1.0, 0.0, 1.0 / 255.0, 0.0]);
        // sRGB: linear 0.214041 encodes to 0.5 -> level 127.5 -> 128 (nearest, half up).
        let m = map(1, 1, 1, vec![0.214_041_14]);
        write_png(&p, &m, PngBits::Eight, true).unwrap();
        let back = read_image(&p).unwrap();
        assert!(back.data[0] == 128.0 / 255.0 || back.data[0] == 127.0 / 255.0);
        // Linear 0.5 encodes to 0.735357 -> level 187.52 -> 188.
        let m = map(1, 1, 1, vec![0.5]);
        write_png(&p, &m, PngBits::Eight, true).unwrap();
        assert_eq!(read_image(&p).unwrap().data, vec![188.0 / 255.0]);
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

    #[test]
    fn errors_name_the_file_and_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("albedo.jpg");
        std::fs::write(&p, b"x").unwrap();
        let e = read_image(&p).unwrap_err().to_string();
        assert!(
            e.contains("albedo.jpg") && e.contains(".png") && e.contains(".exr"),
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
