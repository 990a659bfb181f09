//! `consensus.safetensors`: the voxels, their per-modality consensus, every visible (voxel,
//! view) pair and the per-view targets (README, "File formats"). Visible pairs are stored in
//! original-image coordinates so that `geoid eval` can score predictions at any resolution
//! without the geometry; targets are on the prediction grids of the views in `views`.

use std::path::Path;

use crate::consensus::{
    Consensus, ConsensusConfig, ModalityConsensus, Summary, Targets, Visibility,
};
use crate::error::{Error, Result};
use crate::io::safetensors::{SafetensorsFile, SafetensorsWriter, TensorData};
use crate::io::views::{parse_views, views_json, VIEWS_KEY};
use crate::predictions::Modality;

/// Value of the `format` metadata entry.
pub const FORMAT: &str = "geoid-consensus-1";

fn to_i32(v: &[u32]) -> Vec<i32> {
    v.iter().map(|&x| x as i32).collect()
}

fn flat2(v: &[[f32; 2]]) -> Vec<f32> {
    v.iter().flatten().copied().collect()
}

/// Writes the consensus atomically (its summary goes into the metadata too; the JSON next to it
/// is [`write_summary`]'s, so a caller can add what it measured after this write).
pub fn write(path: &Path, c: &Consensus) -> Result<()> {
    let n = c.len();
    let index: Vec<i32> = c.voxel_index.iter().flatten().copied().collect();
    let centre: Vec<f32> = (0..n).flat_map(|v| c.centre(v).map(|x| x as f32)).collect();
    let n_views = to_i32(&c.n_views);
    let n_points = to_i32(&c.n_points);
    let heldout: Vec<u8> = c.heldout.iter().map(|&h| h as u8).collect();
    let vis_voxel = to_i32(&c.visibility.voxel);
    let vis_view = to_i32(&c.visibility.view);
    let vis_uv = flat2(&c.visibility.image_uv);
    struct TargetArrays {
        offsets: Vec<i32>,
        voxel: Vec<i32>,
        view: Vec<i32>,
        pixel: Vec<f32>,
    }
    let target_arrays: Vec<TargetArrays> = c
        .targets
        .iter()
        .map(|t| TargetArrays {
            offsets: to_i32(&t.offsets),
            voxel: to_i32(&t.voxel),
            view: (0..t.offsets.len() - 1)
                .flat_map(|i| std::iter::repeat_n(i as i32, t.count(i)))
                .collect(),
            pixel: flat2(&t.pixel),
        })
        .collect();
    let names: Vec<(String, String)> = c
        .modalities
        .iter()
        .map(|m| {
            (
                format!("{}_consensus", m.modality.name()),
                format!("{}_sigma", m.modality.name()),
            )
        })
        .collect();
    let target_names: Vec<[String; 6]> = c
        .targets
        .iter()
        .map(|t| {
            let m = t.modality.name();
            ["offsets", "voxel", "view", "pixel", "value", "weight"]
                .map(|f| format!("{m}_target_{f}"))
        })
        .collect();

    let mut out = SafetensorsWriter::new();
    out.add("voxel_index", &[n, 3], TensorData::I32(&index));
    out.add("voxel_center", &[n, 3], TensorData::F32(&centre));
    out.add("voxel_views", &[n], TensorData::I32(&n_views));
    out.add("voxel_points", &[n], TensorData::I32(&n_points));
    out.add("voxel_heldout", &[n], TensorData::U8(&heldout));
    for (mc, (vn, sn)) in c.modalities.iter().zip(&names) {
        let ch = mc.modality.channels();
        out.add(vn, &[n, ch], TensorData::F32(&mc.value));
        out.add(sn, &[n, ch], TensorData::F32(&mc.sigma));
    }
    let m = vis_voxel.len();
    out.add("visible_voxel", &[m], TensorData::I32(&vis_voxel));
    out.add("visible_view", &[m], TensorData::I32(&vis_view));
    out.add("visible_uv", &[m, 2], TensorData::F32(&vis_uv));
    for ((t, a), tn) in c.targets.iter().zip(&target_arrays).zip(&target_names) {
        let k = t.voxel.len();
        let ch = t.modality.channels();
        out.add(&tn[0], &[a.offsets.len()], TensorData::I32(&a.offsets));
        out.add(&tn[1], &[k], TensorData::I32(&a.voxel));
        out.add(&tn[2], &[k], TensorData::I32(&a.view));
        out.add(&tn[3], &[k, 2], TensorData::F32(&a.pixel));
        out.add(&tn[4], &[k, ch], TensorData::F32(&t.value));
        out.add(&tn[5], &[k], TensorData::F32(&t.weight));
    }
    out.metadata("format", FORMAT.into());
    out.metadata(VIEWS_KEY, views_json(&c.views));
    out.metadata("voxel_size", format!("{:?}", c.voxel_size));
    out.metadata(
        "config",
        serde_json::to_string(&c.config).expect("config serialises"),
    );
    let summary = serde_json::to_string_pretty(&c.summary).expect("summary serialises");
    out.metadata("summary", summary);
    out.write(path)
}

/// Writes the JSON summary next to a consensus file (same path, `.json`), atomically.
pub fn write_summary(path: &Path, summary: &Summary) -> Result<()> {
    let text = serde_json::to_string_pretty(summary).expect("summary serialises");
    crate::io::atomic::write_bytes_atomic(&summary_path(path), text.as_bytes())
}

/// Where the JSON summary of a consensus file goes: the same path with `.json`.
pub fn summary_path(path: &Path) -> std::path::PathBuf {
    path.with_extension("json")
}

fn u32s(path: &Path, name: &str, v: Vec<i64>) -> Result<Vec<u32>> {
    v.into_iter()
        .map(|x| {
            u32::try_from(x)
                .map_err(|_| Error::format(path, format!("tensor `{name}` holds a negative index")))
        })
        .collect()
}

fn pairs(v: Vec<f32>) -> Vec<[f32; 2]> {
    v.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

/// Reads a consensus file.
pub fn read(path: &Path) -> Result<Consensus> {
    let mut f = SafetensorsFile::open(path)?;
    if f.metadata("format") != Some(FORMAT) {
        return Err(Error::format(
            path,
            format!("is not a consensus file (metadata `format` is not `{FORMAT}`); make one with `geoid consensus`"),
        ));
    }
    let (shape, index) = f.read_i64("voxel_index")?;
    let n = shape.first().copied().unwrap_or(0);
    let voxel_index: Vec<[i32; 3]> = index
        .chunks_exact(3)
        .map(|c| [c[0] as i32, c[1] as i32, c[2] as i32])
        .collect();
    let n_views = u32s(path, "voxel_views", f.read_i64("voxel_views")?.1)?;
    let n_points = u32s(path, "voxel_points", f.read_i64("voxel_points")?.1)?;
    let heldout: Vec<bool> = f
        .read_i64("voxel_heldout")?
        .1
        .into_iter()
        .map(|h| h != 0)
        .collect();
    let visibility = Visibility {
        voxel: u32s(path, "visible_voxel", f.read_i64("visible_voxel")?.1)?,
        view: u32s(path, "visible_view", f.read_i64("visible_view")?.1)?,
        image_uv: pairs(f.read_f32("visible_uv")?.1),
    };
    let Some(views_meta) = f.metadata(VIEWS_KEY) else {
        return Err(Error::format(path, "has no `views` metadata"));
    };
    let count = serde_json::from_str::<Vec<serde_json::Value>>(views_meta).map_or(0, |v| v.len());
    let views = parse_views(path, Some(views_meta), count, 0, 0)?.views;
    let config: ConsensusConfig = f
        .metadata("config")
        .and_then(|s| serde_json::from_str(s).ok())
        .ok_or_else(|| Error::format(path, "has no valid `config` metadata"))?;
    let summary: Summary = f
        .metadata("summary")
        .and_then(|s| serde_json::from_str(s).ok())
        .unwrap_or_default();
    let voxel_size: f64 = f
        .metadata("voxel_size")
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| Error::format(path, "has no valid `voxel_size` metadata"))?;
    let mut modalities = Vec::new();
    let mut targets = Vec::new();
    for m in Modality::ALL {
        let name = m.name();
        if f.info(&format!("{name}_consensus")).is_none() {
            continue;
        }
        let ch = m.channels();
        let value = f
            .read_f32_shaped(&format!("{name}_consensus"), &[Some(n), Some(ch)])?
            .1;
        let sigma = f
            .read_f32_shaped(&format!("{name}_sigma"), &[Some(n), Some(ch)])?
            .1;
        modalities.push(ModalityConsensus {
            modality: m,
            value,
            sigma,
        });
        let tn = |f: &str| format!("{name}_target_{f}");
        targets.push(Targets {
            modality: m,
            offsets: u32s(path, &tn("offsets"), f.read_i64(&tn("offsets"))?.1)?,
            voxel: u32s(path, &tn("voxel"), f.read_i64(&tn("voxel"))?.1)?,
            pixel: pairs(f.read_f32(&tn("pixel"))?.1),
            value: f.read_f32(&tn("value"))?.1,
            weight: f.read_f32(&tn("weight"))?.1,
        });
    }
    let c = Consensus {
        config,
        views,
        voxel_size,
        voxel_index,
        n_views,
        n_points,
        heldout,
        modalities,
        visibility,
        targets,
        summary,
    };
    check(path, &c)?;
    Ok(c)
}

/// Cross-checks sizes and indices so that later stages can index without bounds surprises.
fn check(path: &Path, c: &Consensus) -> Result<()> {
    let n = c.len();
    let s = c.views.len();
    let bad = |what: &str| Err(Error::format(path, format!("is inconsistent: {what}")));
    if c.n_views.len() != n || c.n_points.len() != n || c.heldout.len() != n {
        return bad("per-voxel tensors differ in length");
    }
    let v = &c.visibility;
    if v.view.len() != v.voxel.len() || v.image_uv.len() != v.voxel.len() {
        return bad("visible_* tensors differ in length");
    }
    if v.voxel.iter().any(|&x| x as usize >= n) || v.view.iter().any(|&x| x as usize >= s) {
        return bad("a visible pair points past the voxels or views");
    }
    for t in &c.targets {
        let k = t.voxel.len();
        if t.offsets.len() != s + 1
            || t.offsets.last().copied() != Some(k as u32)
            || t.offsets.windows(2).any(|w| w[0] > w[1])
        {
            return bad("target offsets do not match the views");
        }
        if t.pixel.len() != k || t.weight.len() != k || t.value.len() != k * t.modality.channels() {
            return bad("target tensors differ in length");
        }
        if t.voxel.iter().any(|&x| x as usize >= n) {
            return bad("a target points past the voxels");
        }
    }
    Ok(())
}
