//! `predictions.safetensors`: `albedo` `[S,h,w,3]`, `roughness` `[S,h,w]`, `metallic` `[S,h,w]`, all
//! linear, plus the `views` metadata. Absent modalities are absent tensors.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::safetensors::{SafetensorsFile, SafetensorsWriter, TensorData};
use crate::io::views::{parse_views, views_json, VIEWS_KEY};
use crate::map::Map;
use crate::predictions::{Modality, Predictions};

/// Reads a predictions file.
pub fn read(path: &Path) -> Result<Predictions> {
    let mut f = SafetensorsFile::open(path)?;
    let mut maps: [Option<Vec<Map>>; 3] = [None, None, None];
    let mut dims: Option<(usize, usize, usize)> = None;
    for m in Modality::ALL {
        if f.info(m.name()).is_none() {
            continue;
        }
        let (shape, slices) = f.read_f32_split(m.name())?;
        let c = m.channels();
        let ok = match c {
            3 => shape.len() == 4 && shape[3] == 3,
            _ => shape.len() == 3 || (shape.len() == 4 && shape[3] == 1),
        };
        if !ok {
            let want = if c == 3 { "[S, h, w, 3]" } else { "[S, h, w]" };
            return Err(Error::format(
                path,
                format!("tensor `{}` has shape {shape:?}, expected {want}", m.name()),
            ));
        }
        let d = (shape[0], shape[1], shape[2]);
        if let Some(prev) = dims.filter(|p| *p != d) {
            return Err(Error::format(
                path,
                format!(
                    "tensor `{}` is [S, h, w] = {d:?} but an earlier modality is {prev:?}",
                    m.name()
                ),
            ));
        }
        dims = Some(d);
        maps[m.index()] = Some(
            slices
                .into_iter()
                .map(|data| Map {
                    width: d.2,
                    height: d.1,
                    channels: c,
                    data,
                })
                .collect(),
        );
    }
    let Some((s, h, w)) = dims else {
        return Err(Error::format(
            path,
            "holds none of the tensors `albedo`, `roughness`, `metallic`",
        ));
    };
    let parsed = parse_views(path, f.metadata(VIEWS_KEY), s, w, h)?;
    let p = Predictions {
        views: parsed.views,
        grids_assumed: parsed.assumed,
        maps,
    };
    p.validate(path)?;
    Ok(p)
}

/// Writes a predictions file atomically. All views must share one map size.
pub fn write(path: &Path, p: &Predictions) -> Result<()> {
    p.validate(path)?;
    let s = p.views.len();
    let Some((w, h)) = (0..s).map(|i| p.size_of(i)).next().flatten() else {
        return Err(Error::input(
            "predictions: nothing to write (no modality, or no views)",
        ));
    };
    if (0..s).any(|i| p.size_of(i) != Some((w, h))) {
        return Err(Error::input(
            "predictions: views differ in size; write them as a folder, or resample to one grid first",
        ));
    }
    let flat: Vec<(Modality, Vec<f32>)> = p
        .modalities()
        .into_iter()
        .map(|m| {
            (
                m,
                p.get(m)
                    .expect("present")
                    .iter()
                    .flat_map(|map| map.data.iter().copied())
                    .collect(),
            )
        })
        .collect();
    let mut out = SafetensorsWriter::new();
    for (m, data) in &flat {
        let shape: Vec<usize> = if m.channels() == 3 {
            vec![s, h, w, 3]
        } else {
            vec![s, h, w]
        };
        out.add(m.name(), &shape, TensorData::F32(data));
    }
    out.metadata(VIEWS_KEY, views_json(&p.views));
    out.write(path)
}
