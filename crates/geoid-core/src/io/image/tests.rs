//! Every reader and writer on hand-made files, including layouts our writers never produce.

use std::fs::File;

use super::jpeg_file::{decode_jpeg, exif_orientation};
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
        e.contains("albedo.tif") && e.contains(".png") && e.contains(".jpg") && e.contains(".exr"),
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
