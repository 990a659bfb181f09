//! The folder form of predictions: one subfolder per view holding albedo, roughness, metallic.
//!
//! ```text
//! <dir>/views.json                 optional: JSON list of ViewGrid, the grids of the views
//! <dir>/<view>/albedo.exr|png      RGB
//! <dir>/<view>/roughness.exr|png   one channel (or three equal ones)
//! <dir>/<view>/metallic.exr|png    one channel (or three equal ones)
//! ```
//!
//! This is the form predictors naturally produce (one image per map), so it is forgiving where
//! that costs nothing and strict where a guess could silently change a score:
//!
//! - EXR is preferred over PNG when both exist, because it is lossless and linear; writing both
//!   is how [`write()`] serves viewers and the evaluation at once.
//! - A PNG albedo is taken to be sRGB-encoded (as every 8-bit colour image is unless it says
//!   otherwise) and decoded to linear; PNG roughness/metallic are data and stay linear; EXR is
//!   always linear.
//! - An RGB roughness or metallic image is accepted only when its three channels are equal (a gray
//!   image saved as RGB); otherwise it is an error, since picking a channel would be a guess.
//! - A modality present for some views but not all is an error: scores are per modality over all
//!   views, and a silent partial modality would be scored over a different set of views.
//! - Views are the subfolders that hold at least one map. Without `views.json` they are taken in
//!   name order, each covering its whole image (`grids_assumed`); with it, its grids and its
//!   order are used (so [`write()`] then [`read`] returns the views in the order written) and its
//!   names must be exactly those subfolders.
//!
//! Maps of different views may differ in size; within a view all modalities share one size.

use std::fs;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::grid::ViewGrid;
use crate::io::image::{read_image, srgb_to_linear, write_exr, write_png, PngBits};
use crate::io::views::{check_unique_names, parse_view_list, views_json};
use crate::map::Map;
use crate::predictions::{file, Modality, Predictions};

/// The name of the grid file in a predictions folder.
pub const VIEWS_FILE: &str = "views.json";

/// Which formats [`write()`] produces for every map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FolderWriteOptions {
    /// Write `<modality>.exr` (f32, linear): the lossless form that [`read`] prefers.
    pub exr: bool,
    /// Write `<modality>.png` at this depth (albedo sRGB-encoded, the rest linear), for viewing
    /// or for tools that read only PNG.
    pub png: Option<PngBits>,
}

impl Default for FolderWriteOptions {
    /// EXR only: lossless, and what [`read`] would pick anyway.
    fn default() -> Self {
        FolderWriteOptions {
            exr: true,
            png: None,
        }
    }
}

/// Image formats a map file can have, in order of preference when reading.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Exr,
    Png,
}

impl Kind {
    fn ext(self) -> &'static str {
        match self {
            Kind::Exr => "exr",
            Kind::Png => "png",
        }
    }
}

/// Per modality (by [`Modality::index`]), the file chosen in one view folder and its format.
type ViewFiles = [Option<(Kind, PathBuf)>; 3];

/// One map file found in a view folder.
struct Found {
    modality: Modality,
    kind: Kind,
    path: PathBuf,
}

/// The non-hidden subfolders of `dir`, sorted by name. Hidden ones are skipped so that version
/// control or tool folders (`.git`, `.cache`) are never taken for views.
fn subfolders(dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let path = entry.path();
        if !path.is_dir() {
            continue;
        }
        let Ok(name) = entry.file_name().into_string() else {
            return Err(Error::format(
                dir,
                format!(
                    "subfolder {:?} has a name that is not valid UTF-8; view names must be text",
                    entry.file_name()
                ),
            ));
        };
        if name.starts_with('.') {
            continue;
        }
        out.push((name, path));
    }
    out.sort();
    Ok(out)
}

/// Every `<modality>.{exr,png}` file (extension in any case) in a view folder.
fn map_files(view_dir: &Path) -> Result<Vec<Found>> {
    let mut out = Vec::new();
    for entry in fs::read_dir(view_dir).map_err(|e| Error::io(view_dir, e))? {
        let entry = entry.map_err(|e| Error::io(view_dir, e))?;
        let path = entry.path();
        let Some(name) = entry.file_name().to_str().map(str::to_owned) else {
            continue;
        };
        let Some((stem, ext)) = name.rsplit_once('.') else {
            continue;
        };
        let Some(modality) = Modality::ALL.into_iter().find(|m| m.name() == stem) else {
            continue;
        };
        let kind = match ext.to_ascii_lowercase().as_str() {
            "exr" => Kind::Exr,
            "png" => Kind::Png,
            _ => continue,
        };
        if path.is_file() {
            out.push(Found {
                modality,
                kind,
                path,
            });
        }
    }
    out.sort_by(|a, b| (a.modality, a.kind, &a.path).cmp(&(b.modality, b.kind, &b.path)));
    Ok(out)
}

/// The file to read per modality: EXR over PNG. Two files of one format (`albedo.exr` and
/// `albedo.EXR`) are refused, since which one is meant cannot be known.
fn chosen_files(view_dir: &Path) -> Result<ViewFiles> {
    let mut chosen: ViewFiles = [None, None, None];
    for f in map_files(view_dir)? {
        let slot = &mut chosen[f.modality.index()];
        match slot {
            None => *slot = Some((f.kind, f.path)),
            Some((kind, path)) if *kind == f.kind => {
                return Err(Error::format(
                    view_dir,
                    format!(
                        "holds both {} and {}; keep one",
                        file_name(path),
                        file_name(&f.path)
                    ),
                ));
            }
            // Sorted by kind, so the slot already holds the preferred format.
            Some(_) => tracing::debug!(
                "{}: preferring EXR over {}",
                view_dir.display(),
                f.path.display()
            ),
        }
    }
    Ok(chosen)
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Reads one map file and brings it to the modality's channel count and to linear values.
fn read_map(path: &Path, kind: Kind, m: Modality) -> Result<Map> {
    let mut map = read_image(path)?;
    match (m.channels(), map.channels) {
        (3, 3) => {
            if kind == Kind::Png {
                map.data.iter_mut().for_each(|v| *v = srgb_to_linear(*v));
            }
            Ok(map)
        }
        (3, c) => Err(Error::format(
            path,
            format!(
                "{} must be RGB (3 channels) but this image has {c}",
                m.name()
            ),
        )),
        (1, 1) => Ok(map),
        (1, 3) => {
            let differs = map
                .data
                .chunks_exact(3)
                .position(|px| !(same(px[0], px[1]) && same(px[0], px[2])));
            if let Some(i) = differs {
                return Err(Error::format(
                    path,
                    format!(
                        "{} must be one channel, but this is an RGB image whose channels differ (first at pixel ({}, {})); \
                         save it as a gray PNG or a single-channel (Y) EXR",
                        m.name(),
                        i % map.width,
                        i / map.width
                    ),
                ));
            }
            let data = map.data.chunks_exact(3).map(|px| px[0]).collect();
            Ok(Map {
                channels: 1,
                data,
                ..map
            })
        }
        (_, c) => Err(Error::format(
            path,
            format!("{} must be one channel but this image has {c}", m.name()),
        )),
    }
}

/// Equal as stored values, NaN included (a gray NaN background is still gray).
fn same(a: f32, b: f32) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// Reads and checks `<dir>/views.json`.
fn read_views_file(path: &Path) -> Result<Vec<ViewGrid>> {
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_view_list(path, &text)
}

/// Reads a predictions folder (see the module docs for the layout and the rules).
pub fn read(dir: &Path) -> Result<Predictions> {
    let meta = fs::metadata(dir).map_err(|e| Error::io(dir, e))?;
    if !meta.is_dir() {
        return Err(Error::format(
            dir,
            "is not a folder; a predictions folder holds one subfolder per view",
        ));
    }
    // Views: subfolders holding at least one map, so an unrelated folder next to them is ignored.
    let mut found: Vec<(String, ViewFiles)> = Vec::new();
    for (name, path) in subfolders(dir)? {
        let files = chosen_files(&path)?;
        if files.iter().any(Option::is_some) {
            found.push((name, files));
        }
    }
    if found.is_empty() {
        return Err(Error::format(
            dir,
            "holds no view subfolders with maps; expected <dir>/<view>/albedo.exr|png, roughness.exr|png, metallic.exr|png",
        ));
    }

    let views_path = dir.join(VIEWS_FILE);
    let listed = if views_path.is_file() {
        Some(read_views_file(&views_path)?)
    } else {
        tracing::warn!(
            "{}: no {VIEWS_FILE}; taking each view to cover its whole image, views in name order",
            dir.display()
        );
        None
    };
    // Put the views in their final order (views.json's, when there is one).
    if let Some(grids) = &listed {
        let missing: Vec<&str> = grids
            .iter()
            .filter(|g| !found.iter().any(|(n, _)| *n == g.name))
            .map(|g| g.name.as_str())
            .take(5)
            .collect();
        if !missing.is_empty() {
            return Err(Error::format(
                &views_path,
                format!("lists view(s) {missing:?} but the folder has no subfolder with maps of that name"),
            ));
        }
        let extra: Vec<&str> = found
            .iter()
            .filter(|(n, _)| !grids.iter().any(|g| g.name == *n))
            .map(|(n, _)| n.as_str())
            .take(5)
            .collect();
        if !extra.is_empty() {
            return Err(Error::format(
                &views_path,
                format!(
                    "does not list the view subfolder(s) {extra:?}; add them or remove the folders"
                ),
            ));
        }
        found.sort_by_key(|(n, _)| grids.iter().position(|g| g.name == *n));
    }

    // A modality is all or nothing.
    let mut present = [false; 3];
    for m in Modality::ALL {
        let have = found.iter().filter(|(_, f)| f[m.index()].is_some()).count();
        if have > 0 && have < found.len() {
            let (without, _) = found
                .iter()
                .find(|(_, f)| f[m.index()].is_none())
                .expect("some view lacks it");
            let (with, _) = found
                .iter()
                .find(|(_, f)| f[m.index()].is_some())
                .expect("some view has it");
            return Err(Error::format(
                dir,
                format!(
                    "{} is missing for view `{without}` (but present for `{with}` and {} other(s)); \
                     a modality must be given for every view or for none",
                    m.name(),
                    have - 1
                ),
            ));
        }
        present[m.index()] = have > 0;
    }

    // Decoding dominates, and views are independent.
    let per_view: Vec<[Option<Map>; 3]> = found
        .par_iter()
        .map(|(_, files)| {
            let mut maps: [Option<Map>; 3] = [None, None, None];
            for m in Modality::ALL {
                if let Some((kind, path)) = &files[m.index()] {
                    maps[m.index()] = Some(read_map(path, *kind, m)?);
                }
            }
            Ok(maps)
        })
        .collect::<Result<_>>()?;

    let grids_assumed = listed.is_none();
    let views: Vec<ViewGrid> = match listed {
        Some(mut grids) => {
            grids.sort_by_key(|g| found.iter().position(|(n, _)| *n == g.name));
            grids
        }
        None => found
            .iter()
            .zip(&per_view)
            .map(|((name, _), maps)| {
                let map = maps
                    .iter()
                    .flatten()
                    .next()
                    .expect("every view holds a map");
                ViewGrid::whole_image(
                    name.clone(),
                    map.width as u32,
                    map.height as u32,
                    map.width,
                    map.height,
                )
            })
            .collect(),
    };
    let mut maps: [Option<Vec<Map>>; 3] = [None, None, None];
    for m in Modality::ALL {
        if present[m.index()] {
            maps[m.index()] = Some(Vec::with_capacity(per_view.len()));
        }
    }
    for view_maps in per_view {
        for (slot, map) in maps.iter_mut().zip(view_maps) {
            if let (Some(list), Some(map)) = (slot.as_mut(), map) {
                list.push(map);
            }
        }
    }
    let p = Predictions {
        views,
        grids_assumed,
        maps,
    };
    p.validate(dir)?;
    Ok(p)
}

/// Whether `name` can be a view folder that [`read`] will find again.
fn folder_name_ok(name: &str) -> bool {
    !name.is_empty()
        && !name.starts_with('.')
        && name != VIEWS_FILE
        && !name.contains(['/', '\\', '\0'])
}

/// Writes predictions as a folder, each file atomically.
///
/// Per view and modality, the formats chosen in `opts`; files of the formats not chosen left by
/// an earlier write are removed, since [`read`] would otherwise prefer a stale EXR over the new
/// PNG. `views.json` is written last, and only when the grids are known: writing assumed grids
/// would turn a guess into metadata that later checks would trust. Writing into a folder that
/// holds maps of views these predictions lack is refused, because the folder would then read
/// back as a different set of views.
pub fn write(dir: &Path, p: &Predictions, opts: &FolderWriteOptions) -> Result<()> {
    p.validate(dir)?;
    if !opts.exr && opts.png.is_none() {
        return Err(Error::input(format!(
            "{}: no format chosen; write EXR, PNG or both",
            dir.display()
        )));
    }
    if p.views.is_empty() || p.modalities().is_empty() {
        return Err(Error::input(format!(
            "{}: nothing to write (no views, or no modality)",
            dir.display()
        )));
    }
    if let Some(bad) = p.views.iter().find(|v| !folder_name_ok(&v.name)) {
        return Err(Error::input(format!(
            "{}: view name `{}` cannot be a folder name (empty, hidden, `{VIEWS_FILE}`, or with a path separator)",
            dir.display(),
            bad.name
        )));
    }
    check_unique_names(dir, &p.views)?;
    if dir.is_dir() {
        for (name, path) in subfolders(dir)? {
            if !p.views.iter().any(|v| v.name == name) && !map_files(&path)?.is_empty() {
                return Err(Error::input(format!(
                    "{}: already holds maps of view `{name}`, which these predictions lack; \
                     write into an empty folder or remove that subfolder",
                    dir.display()
                )));
            }
        }
    }

    let modalities = p.modalities();
    (0..p.views.len())
        .into_par_iter()
        .try_for_each(|i| -> Result<()> {
            let view_dir = dir.join(&p.views[i].name);
            fs::create_dir_all(&view_dir).map_err(|e| Error::io(&view_dir, e))?;
            let mut written: Vec<PathBuf> = Vec::new();
            for &m in &modalities {
                let map = &p.get(m).expect("present")[i];
                if opts.exr {
                    let path = view_dir.join(format!("{}.{}", m.name(), Kind::Exr.ext()));
                    write_exr(&path, map)?;
                    written.push(path);
                }
                if let Some(bits) = opts.png {
                    let path = view_dir.join(format!("{}.{}", m.name(), Kind::Png.ext()));
                    write_png(&path, map, bits, m == Modality::Albedo)?;
                    written.push(path);
                }
            }
            for stale in map_files(&view_dir)? {
                if !written.contains(&stale.path) {
                    tracing::info!("removing stale {}", stale.path.display());
                    fs::remove_file(&stale.path).map_err(|e| Error::io(&stale.path, e))?;
                }
            }
            Ok(())
        })?;

    let views_path = dir.join(VIEWS_FILE);
    if p.grids_assumed {
        if views_path.is_file() {
            fs::remove_file(&views_path).map_err(|e| Error::io(&views_path, e))?;
        }
        Ok(())
    } else {
        crate::io::atomic::write_bytes_atomic(&views_path, views_json(&p.views).as_bytes())
    }
}

/// Reads predictions in either form: a folder ([`read`]) or a `.safetensors` file
/// ([`file::read`]), chosen by what `path` is on disk.
pub fn read_any(path: &Path) -> Result<Predictions> {
    let meta = fs::metadata(path).map_err(|e| {
        Error::io(
            path,
            std::io::Error::new(
                e.kind(),
                format!("{e}; expected a predictions folder or a .safetensors file"),
            ),
        )
    })?;
    if meta.is_dir() {
        return read(path);
    }
    if !meta.is_file() {
        return Err(Error::format(
            path,
            "is not a regular file or folder (a pipe, device or socket); pass a predictions folder or a .safetensors file",
        ));
    }
    let is_safetensors = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("safetensors"));
    if is_safetensors {
        file::read(path)
    } else {
        Err(Error::format(
            path,
            "is neither a predictions folder (one subfolder per view) nor a `.safetensors` predictions file",
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize, c: usize, seed: f32) -> Map {
        Map {
            width: w,
            height: h,
            channels: c,
            data: (0..w * h * c)
                .map(|i| ((i as f32 * 0.137 + seed) % 1.0).abs())
                .collect(),
        }
    }

    /// Two views of different sizes, named out of alphabetical order, with real grids.
    fn sample(modalities: &[Modality]) -> Predictions {
        let sizes = [(6usize, 4usize), (3, 5)];
        let views = vec![
            ViewGrid::whole_image("zeta", 12, 8, 6, 4),
            ViewGrid {
                name: "alpha".into(),
                image_width: 6,
                image_height: 10,
                scale_x: 0.5,
                scale_y: 0.5,
                offset_x: 0.0,
                offset_y: 0.0,
            },
        ];
        let mut maps: [Option<Vec<Map>>; 3] = [None, None, None];
        for &m in modalities {
            maps[m.index()] = Some(
                sizes
                    .iter()
                    .enumerate()
                    .map(|(k, &(w, h))| {
                        ramp(
                            w,
                            h,
                            m.channels(),
                            k as f32 * 0.31 + m.index() as f32 * 0.07,
                        )
                    })
                    .collect(),
            );
        }
        Predictions {
            views,
            grids_assumed: false,
            maps,
        }
    }

    fn max_diff(a: &Predictions, b: &Predictions) -> f32 {
        let mut worst = 0f32;
        for m in Modality::ALL {
            if let (Some(x), Some(y)) = (a.get(m), b.get(m)) {
                for (mx, my) in x.iter().zip(y) {
                    assert_eq!(
                        (mx.width, mx.height, mx.channels),
                        (my.width, my.height, my.channels)
                    );
                    for (u, v) in mx.data.iter().zip(&my.data) {
                        worst = worst.max((u - v).abs());
                    }
                }
            }
        }
        worst
    }

    #[test]
    fn exr_round_trip_is_exact_and_keeps_view_order() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample(&Modality::ALL);
        write(dir.path(), &p, &FolderWriteOptions::default()).unwrap();
        assert!(dir.path().join("zeta/albedo.exr").is_file());
        assert!(dir.path().join(VIEWS_FILE).is_file());
        assert_eq!(read(dir.path()).unwrap(), p);
        assert_eq!(read_any(dir.path()).unwrap(), p);
    }

    #[test]
    fn png_round_trip_decodes_srgb_albedo_and_keeps_data_linear() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample(&Modality::ALL);
        let opts = FolderWriteOptions {
            exr: false,
            png: Some(PngBits::Sixteen),
        };
        write(dir.path(), &p, &opts).unwrap();
        let back = read(dir.path()).unwrap();
        assert_eq!(back.views, p.views);
        // 16 bits: half a level in sRGB is at most ~1.7e-5 in linear near 1.
        assert!(max_diff(&p, &back) < 2e-5, "{}", max_diff(&p, &back));

        // 8-bit albedo holds sRGB levels: linear 0.5 is stored as level 188 and reads back as
        // srgb_to_linear(188 / 255) = 0.50289, a linear 8-bit file would give 128/255 = 0.50196.
        let mut q = sample(&[Modality::Albedo, Modality::Roughness]);
        q.maps[0].as_mut().unwrap()[0].data.fill(0.5);
        q.maps[1].as_mut().unwrap()[0].data.fill(0.5);
        let dir = tempfile::tempdir().unwrap();
        let opts = FolderWriteOptions {
            exr: false,
            png: Some(PngBits::Eight),
        };
        write(dir.path(), &q, &opts).unwrap();
        let raw = read_image(&dir.path().join("zeta/albedo.png")).unwrap();
        assert_eq!(raw.data[0], 188.0 / 255.0);
        let back = read(dir.path()).unwrap();
        assert!((back.get(Modality::Albedo).unwrap()[0].data[0] - 0.502_886).abs() < 1e-5);
        assert_eq!(
            back.get(Modality::Roughness).unwrap()[0].data[0],
            128.0 / 255.0
        );
        assert!(back.get(Modality::Metallic).is_none());
    }

    #[test]
    fn exr_is_preferred_and_stale_formats_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample(&Modality::ALL);
        let both = FolderWriteOptions {
            exr: true,
            png: Some(PngBits::Eight),
        };
        write(dir.path(), &p, &both).unwrap();
        assert!(dir.path().join("alpha/metallic.png").is_file());
        // Exact equality: the 8-bit PNGs were not the ones read.
        assert_eq!(read(dir.path()).unwrap(), p);

        // Rewriting as PNG only must not leave the old EXRs to shadow the new PNGs.
        let png_only = FolderWriteOptions {
            exr: false,
            png: Some(PngBits::Sixteen),
        };
        write(dir.path(), &p, &png_only).unwrap();
        assert!(!dir.path().join("alpha/metallic.exr").exists());
        assert!(max_diff(&p, &read(dir.path()).unwrap()) < 2e-5);
    }

    #[test]
    fn without_views_json_grids_are_assumed_in_name_order() {
        let dir = tempfile::tempdir().unwrap();
        let mut p = sample(&[Modality::Roughness]);
        p.grids_assumed = true;
        write(dir.path(), &p, &FolderWriteOptions::default()).unwrap();
        assert!(!dir.path().join(VIEWS_FILE).exists());
        let back = read(dir.path()).unwrap();
        assert!(back.grids_assumed);
        assert_eq!(
            back.views,
            vec![
                ViewGrid::whole_image("alpha", 3, 5, 3, 5),
                ViewGrid::whole_image("zeta", 6, 4, 6, 4)
            ]
        );
        assert_eq!(
            back.get(Modality::Roughness).unwrap()[0],
            p.get(Modality::Roughness).unwrap()[1]
        );
    }

    #[test]
    fn rgb_scalar_maps_need_equal_channels_and_albedo_needs_rgb() {
        let dir = tempfile::tempdir().unwrap();
        let v = dir.path().join("v");
        let gray3 = Map {
            width: 2,
            height: 1,
            channels: 3,
            data: vec![0.25, 0.25, 0.25, 0.5, 0.5, 0.5].into(),
        };
        write_exr(&v.join("roughness.exr"), &gray3).unwrap();
        let p = read(dir.path()).unwrap();
        assert_eq!(
            p.get(Modality::Roughness).unwrap()[0].data,
            vec![0.25, 0.5].into()
        );

        let mut rgb = gray3.clone();
        rgb.data[4] = 0.6;
        write_exr(&v.join("roughness.exr"), &rgb).unwrap();
        let e = read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("roughness.exr") && e.contains("(1, 0)"), "{e}");

        fs::remove_file(v.join("roughness.exr")).unwrap();
        write_png(
            &v.join("albedo.png"),
            &Map::filled(2, 1, 1, 0.5),
            PngBits::Eight,
            false,
        )
        .unwrap();
        let e = read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("albedo.png") && e.contains("RGB"), "{e}");
    }

    #[test]
    fn partial_modalities_and_mismatched_views_json_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample(&[Modality::Albedo, Modality::Metallic]);
        write(dir.path(), &p, &FolderWriteOptions::default()).unwrap();
        fs::remove_file(dir.path().join("alpha/metallic.exr")).unwrap();
        let e = read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("metallic is missing for view `alpha`"), "{e}");

        write(dir.path(), &p, &FolderWriteOptions::default()).unwrap();
        fs::rename(dir.path().join("alpha"), dir.path().join("beta")).unwrap();
        let e = read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("views.json") && e.contains("alpha"), "{e}");

        // Different sizes within one view.
        fs::rename(dir.path().join("beta"), dir.path().join("alpha")).unwrap();
        write_exr(
            &dir.path().join("alpha/metallic.exr"),
            &Map::filled(4, 4, 1, 0.0),
        )
        .unwrap();
        let e = read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("differ in size"), "{e}");
    }

    #[test]
    fn write_refuses_to_mix_with_other_views_and_bad_names() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample(&[Modality::Metallic]);
        write(dir.path(), &p, &FolderWriteOptions::default()).unwrap();
        let mut q = p.clone();
        q.views[1].name = "other".into();
        let e = write(dir.path(), &q, &FolderWriteOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("`alpha`"), "{e}");
        q.views[1].name = "../x".into();
        assert!(write(dir.path(), &q, &FolderWriteOptions::default()).is_err());
        let none = FolderWriteOptions {
            exr: false,
            png: None,
        };
        assert!(write(dir.path(), &p, &none).is_err());
        // The failed writes changed nothing.
        assert_eq!(read(dir.path()).unwrap(), p);
    }

    #[test]
    fn read_any_picks_the_form_by_what_the_path_is() {
        let dir = tempfile::tempdir().unwrap();
        let mut p = sample(&[Modality::Albedo]);
        // The file form needs one size for all views.
        p.maps[0].as_mut().unwrap()[1] = ramp(6, 4, 3, 0.9);
        p.views[1] = ViewGrid::whole_image("alpha", 6, 4, 6, 4);
        let f = dir.path().join("p.SafeTensors");
        file::write(&f, &p).unwrap();
        assert_eq!(read_any(&f).unwrap(), p);
        let other = dir.path().join("p.npz");
        fs::write(&other, b"x").unwrap();
        let e = read_any(&other).unwrap_err().to_string();
        assert!(e.contains("p.npz") && e.contains("neither"), "{e}");
        let e = read_any(&dir.path().join("nope")).unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("safetensors"), "{e}");
        let empty = dir.path().join("empty");
        fs::create_dir(&empty).unwrap();
        assert!(read_any(&empty)
            .unwrap_err()
            .to_string()
            .contains("no view subfolders"));
    }
}
