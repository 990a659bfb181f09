//! OpenEXR: linear float maps, read and written exactly as stored.

use std::io::Cursor;
use std::path::Path;

use super::limits::{check_pixels, check_writable};
use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;
use crate::map::Map;

pub(super) fn read_exr(path: &Path) -> Result<Map> {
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
