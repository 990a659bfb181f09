//! `consensus.safetensors`: the voxels, their per-modality consensus, the per-view targets, and
//! the cameras and depth maps that eq. 2 needs (README, "File formats"). With those, visibility
//! can be evaluated again anywhere - `geoid eval` scores predictions of any resolution on the
//! held-out voxels without the geometry file - while the file stays linear in the number of views
//! (storing every visible voxel-view pair would grow with views squared).

use std::io::Write;
use std::path::Path;

use rayon::prelude::*;

use crate::camera::Camera;
use crate::consensus::visibility::VisibilityMaps;
use crate::consensus::{
    check_config, Consensus, ConsensusConfig, ModalityConsensus, StageSeconds, Summary, TargetList,
    Targets,
};
use crate::error::{Error, Result};
use crate::io::atomic::Durability;
use crate::io::safetensors::{check_shape, SafetensorsFile, SafetensorsWriter, TensorData};
use crate::io::views::{parse_view_list, views_json, VIEWS_KEY};
use crate::predictions::Modality;

/// Value of the `format` metadata entry. Format 2 dropped `{m}_target_view` (the view of a
/// target follows from `{m}_target_offsets`) and stores `{m}_target_pixel` as u16 when every
/// target sits on an integer pixel (the `pixel` form always does): a quarter less to write.
/// Format 3 stores `{m}_target_voxels` as u16 when every count fits (a merged pixel holds
/// tens of voxels, not 65 536): 8 % less again (1.56 -> 1.44 GB at 128 views).
pub const FORMAT: &str = "geoid-consensus-3";
/// The formats before that, still read.
const FORMAT_1: &str = "geoid-consensus-1";
const FORMAT_2: &str = "geoid-consensus-2";
/// Metadata key of the depth grids.
const GEOMETRY_VIEWS_KEY: &str = "geometry_views";

/// Counts as the i32 the file stores, in place: the same bits as `x as i32` per value.
fn as_i32(v: &[u32]) -> &[i32] {
    bytemuck::cast_slice(v)
}

/// Writes the consensus atomically (its summary's counts go into the metadata too; the JSON next
/// to it is [`write_summary`]'s, so a caller can add what it measured after this write), without the
/// flush to disk ([`Durability::Renamed`]): it is made again from the geometry and predictions
/// in seconds, and a file cut short by a power loss is refused on reading.
pub fn write(path: &Path, c: &Consensus) -> Result<()> {
    let n = c.len();
    let s = c.views.len();
    let centre: Vec<f32> = (0..n).flat_map(|v| c.centre(v).map(|x| x as f32)).collect();
    let n_views = as_i32(&c.n_views);
    let n_points = as_i32(&c.n_points);
    // A bool is one byte, 0 or 1.
    let heldout: &[u8] = bytemuck::cast_slice(&c.heldout);
    let vis = &c.visibility;
    let extrinsic: Vec<f32> = vis.cameras.iter().flat_map(|k| k.extrinsic_f32()).collect();
    let intrinsic: Vec<f32> = vis.cameras.iter().flat_map(|k| k.intrinsic_f32()).collect();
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
    let target_names: Vec<[String; 5]> = c
        .targets
        .iter()
        .map(|t| {
            ["offsets", "pixel", "value", "weight", "voxels"]
                .map(|f| format!("{}_target_{f}", t.modality.name()))
        })
        .collect();
    let offsets: Vec<Vec<u32>> = c
        .targets
        .iter()
        .map(|t| {
            std::iter::once(0)
                .chain(t.views.iter().scan(0u32, |acc, l| {
                    *acc += l.len() as u32;
                    Some(*acc)
                }))
                .collect()
        })
        .collect();
    // Whether each modality's pixels and counts fit u16: checked here, narrowed as written.
    let pixels_u16: Vec<bool> = c
        .targets
        .iter()
        .map(|t| t.views.par_iter().all(|l| integer_pixels(&l.pixel)))
        .collect();
    let voxels_u16: Vec<bool> = c
        .targets
        .iter()
        .map(|t| t.views.par_iter().all(|l| u16_counts(&l.voxels)))
        .collect();

    let mut out = SafetensorsWriter::new();
    out.durability(Durability::Renamed);
    out.direct_io();
    out.add(
        "voxel_index",
        &[n, 3],
        TensorData::I32(c.voxel_index.as_flattened()),
    );
    out.add("voxel_center", &[n, 3], TensorData::F32(&centre));
    out.add("voxel_views", &[n], TensorData::I32(n_views));
    out.add("voxel_points", &[n], TensorData::I32(n_points));
    out.add("voxel_heldout", &[n], TensorData::U8(heldout));
    for (mc, (vn, sn)) in c.modalities.iter().zip(&names) {
        let ch = mc.modality.channels();
        out.add(vn, &[n, ch], TensorData::F32(&mc.value));
        out.add(sn, &[n, ch], TensorData::F32(&mc.sigma));
    }
    for (k, t) in c.targets.iter().enumerate() {
        let names = &target_names[k];
        let total = t.total();
        let ch = t.modality.channels();
        out.add(&names[0], &[s + 1], TensorData::I32(as_i32(&offsets[k])));
        let pixel_parts = || t.views.iter().map(|l| l.pixel.as_flattened());
        let pixel = match pixels_u16[k] {
            true => TensorData::F32AsU16Parts(pixel_parts().collect()),
            false => TensorData::F32Parts(pixel_parts().collect()),
        };
        out.add(&names[1], &[total, 2], pixel);
        let value = t.views.iter().map(|l| &l.value[..]).collect();
        out.add(&names[2], &[total, ch], TensorData::F32Parts(value));
        let weight = t.views.iter().map(|l| &l.weight[..]).collect();
        out.add(&names[3], &[total], TensorData::F32Parts(weight));
        let voxel_parts = t.views.iter().map(|l| &l.voxels[..]).collect();
        let voxels = match voxels_u16[k] {
            true => TensorData::U32AsU16Parts(voxel_parts),
            false => TensorData::U32Parts(voxel_parts),
        };
        out.add(&names[4], &[total], voxels);
    }
    out.add(
        "depth",
        &[s, vis.height, vis.width],
        TensorData::F32(&vis.depth),
    );
    out.add("extrinsic", &[s, 3, 4], TensorData::F32(&extrinsic));
    out.add("intrinsic", &[s, 3, 3], TensorData::F32(&intrinsic));
    out.metadata("format", FORMAT.into());
    out.metadata(VIEWS_KEY, views_json(&c.views));
    out.metadata(GEOMETRY_VIEWS_KEY, views_json(&vis.grids));
    out.metadata("voxel_size", format!("{:?}", c.voxel_size));
    out.metadata(
        "config",
        serde_json::to_string(&c.config).expect("config serialises"),
    );
    // The run's measurements (seconds, peak memory) go to the JSON beside the file only, so the
    // file is a function of its inputs and settings: the same bytes from the command, from
    // Python, from a rerun or another machine's shard.
    let counts = Summary {
        seconds: StageSeconds::default(),
        peak_rss_bytes: None,
        ..c.summary.clone()
    };
    out.metadata(
        "summary",
        serde_json::to_string(&counts).expect("summary serialises"),
    );
    out.write(path)
}

/// Whether every pixel coordinate is an integer in u16 range (exactly representable, so that
/// reading them back as f32 gives the same numbers).
fn integer_pixels(pixel: &[[f32; 2]]) -> bool {
    // One branch-free test over all: at 5 M targets a per-value early exit cost more than the
    // rare file that needs f32 pixels saves. `as u16` saturates (NaN to 0), so it gives `x`
    // back exactly when `x` is an integer in range; `fract` would be a libm call per value on
    // the x86-64 baseline.
    pixel
        .as_flattened()
        .iter()
        .fold(true, |ok, &x| ok & (x as u16 as f32 == x))
}

/// Whether every count fits u16.
fn u16_counts(counts: &[u32]) -> bool {
    counts.iter().copied().fold(0, u32::max) <= u32::from(u16::MAX)
}

/// Writes the JSON summary next to a consensus file (same path, `.json`), atomically.
pub fn write_summary(path: &Path, summary: &Summary) -> Result<()> {
    let text = serde_json::to_string_pretty(summary).expect("summary serialises");
    // As durable as the consensus file it describes, and made again with it.
    crate::io::atomic::write_atomic_with(&summary_path(path), Durability::Renamed, |w| {
        w.write_all(text.as_bytes())
    })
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

/// Target pixels, from f32 or (integer pixels, format 2) u16.
fn read_pixels(f: &mut SafetensorsFile, name: &str) -> Result<Vec<f32>> {
    if f.info(name).is_some_and(|i| i.dtype == "U16") {
        return Ok(f.read_i64(name)?.1.into_iter().map(|x| x as f32).collect());
    }
    Ok(f.read_f32(name)?.1)
}

fn views_of(f: &SafetensorsFile, key: &str, path: &Path) -> Result<Vec<crate::grid::ViewGrid>> {
    let Some(meta) = f.metadata(key) else {
        return Err(Error::format(path, format!("has no `{key}` metadata")));
    };
    parse_view_list(path, meta)
}

/// Reads a consensus file.
pub fn read(path: &Path) -> Result<Consensus> {
    let mut f = SafetensorsFile::open(path)?;
    if !matches!(f.metadata("format"), Some(FORMAT | FORMAT_2 | FORMAT_1)) {
        return Err(Error::format(
            path,
            format!("is not a consensus file (metadata `format` is not `{FORMAT}`); make one with `geoid consensus`"),
        ));
    }
    let views = views_of(&f, VIEWS_KEY, path)?;
    let grids = views_of(&f, GEOMETRY_VIEWS_KEY, path)?;
    let s = views.len();
    let (shape, index) = f.read_i64("voxel_index")?;
    let n = shape.first().copied().unwrap_or(0);
    check_shape(path, "voxel_index", &shape, &[Some(n), Some(3)])?;
    let voxel_index: Vec<[i32; 3]> = index
        .chunks_exact(3)
        .map(|c| {
            let i = |x: i64| {
                i32::try_from(x).map_err(|_| {
                    Error::format(path, "tensor `voxel_index` holds an index beyond i32")
                })
            };
            Ok([i(c[0])?, i(c[1])?, i(c[2])?])
        })
        .collect::<Result<_>>()?;
    let n_views = u32s(path, "voxel_views", f.read_i64("voxel_views")?.1)?;
    let n_points = u32s(path, "voxel_points", f.read_i64("voxel_points")?.1)?;
    let heldout: Vec<bool> = f
        .read_i64("voxel_heldout")?
        .1
        .into_iter()
        .map(|h| h != 0)
        .collect();
    let (dshape, depth) = f.read_f32("depth")?;
    if dshape.len() != 3 || dshape[0] != s || grids.len() != s {
        return Err(Error::format(
            path,
            format!("tensor `depth` has shape {dshape:?}, expected [{s}, H, W]"),
        ));
    }
    let (_, extrinsic) = f.read_f32_shaped("extrinsic", &[Some(s), Some(3), Some(4)])?;
    let (_, intrinsic) = f.read_f32_shaped("intrinsic", &[Some(s), Some(3), Some(3)])?;
    let visibility = VisibilityMaps {
        grids,
        width: dshape[2],
        height: dshape[1],
        depth: depth.into(),
        cameras: (0..s)
            .map(|i| {
                Camera::from_f32(
                    &extrinsic[i * 12..(i + 1) * 12],
                    &intrinsic[i * 9..(i + 1) * 9],
                )
            })
            .collect(),
    };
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
        .filter(|v: &f64| v.is_finite() && *v > 0.0)
        .ok_or_else(|| {
            Error::format(
                path,
                "has no valid `voxel_size` metadata (a positive number)",
            )
        })?;
    check_config(&config).map_err(|e| Error::format(path, format!("metadata `config`: {e}")))?;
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
        let offsets = u32s(path, &tn("offsets"), f.read_i64(&tn("offsets"))?.1)?;
        let pixel = pairs(read_pixels(&mut f, &tn("pixel"))?);
        let value = f.read_f32(&tn("value"))?.1;
        let weight = f.read_f32(&tn("weight"))?.1;
        let voxels = u32s(path, &tn("voxels"), f.read_i64(&tn("voxels"))?.1)?;
        let k = weight.len();
        if offsets.len() != s + 1
            || offsets.last().copied() != Some(k as u32)
            || offsets.windows(2).any(|w| w[0] > w[1])
            || pixel.len() != k
            || voxels.len() != k
            || value.len() != k * ch
        {
            return Err(Error::format(
                path,
                format!("is inconsistent: the {name} target tensors do not match each other or the views"),
            ));
        }
        let views = offsets
            .windows(2)
            .map(|w| {
                let (a, b) = (w[0] as usize, w[1] as usize);
                TargetList {
                    pixel: pixel[a..b].to_vec(),
                    value: value[a * ch..b * ch].to_vec(),
                    weight: weight[a..b].to_vec(),
                    voxels: voxels[a..b].to_vec(),
                }
            })
            .collect();
        targets.push(Targets { modality: m, views });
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
        targets,
        visibility,
        summary,
    };
    check(path, &c)?;
    Ok(c)
}

/// Cross-checks sizes so that later stages can index without bounds surprises.
fn check(path: &Path, c: &Consensus) -> Result<()> {
    let n = c.len();
    let s = c.views.len();
    let bad = |what: &str| Err(Error::format(path, format!("is inconsistent: {what}")));
    if c.n_views.len() != n || c.n_points.len() != n || c.heldout.len() != n {
        return bad("per-voxel tensors differ in length");
    }
    let v = &c.visibility;
    if v.depth.len() != s * v.width * v.height || v.cameras.len() != s {
        return bad("depth maps or cameras do not match the views");
    }
    if let Some(i) = v.cameras.iter().position(|k| !k.is_valid()) {
        return bad(&format!(
            "the camera of view `{}` has non-finite entries or a focal length <= 0",
            c.views[i].name
        ));
    }
    for t in &c.targets {
        for (view, list) in c.views.iter().zip(&t.views) {
            // On the view's image, with half a pixel to spare for the f32 rounding of
            // sub-pixel (voxel-form) targets at its edge.
            let ([lu, lv], [hu, hv]) = view.image_box();
            let name = t.modality.name();
            let on_grid = |p: &[f32; 2]| {
                let (u, v) = (p[0] as f64, p[1] as f64);
                u >= lu - 0.5 && v >= lv - 0.5 && u <= hu + 0.5 && v <= hv + 0.5
            };
            if let Some(p) = list.pixel.iter().find(|p| !on_grid(p)) {
                return bad(&format!(
                    "a {name} target of view `{}` lies at pixel ({}, {}), off its grid or not a number",
                    view.name, p[0], p[1]
                ));
            }
            if list.value.iter().any(|x| !x.is_finite())
                || list.weight.iter().any(|w| !(w.is_finite() && *w >= 0.0))
            {
                return bad(&format!(
                    "a {name} target of view `{}` has a value that is not a number or a weight that is negative or not a number",
                    view.name
                ));
            }
            if list.voxels.iter().any(|&x| x as usize >= n) {
                return bad(&format!(
                    "a {name} target of view `{}` names a voxel beyond the {n} in the file",
                    view.name
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{integer_pixels, u16_counts};

    #[test]
    fn integer_pixels_only_when_every_one_is_an_integer_in_range() {
        assert!(integer_pixels(&[[0.0, 3.0], [65535.0, -0.0]]));
        for odd in [
            2.5,
            -1.0,
            65536.0,
            f32::NAN,
            f32::INFINITY,
            1.0 + f32::EPSILON,
        ] {
            assert!(!integer_pixels(&[[1.0, 2.0], [odd, 4.0]]), "{odd}");
        }
    }

    #[test]
    fn counts_as_u16_only_when_every_one_fits() {
        assert!(u16_counts(&[1, 17, 65535]));
        assert!(!u16_counts(&[1, 65536]));
        assert!(u16_counts(&[]));
    }
}
