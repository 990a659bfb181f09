//! Per-view material maps on the exported cameras, and the folders of them that the 3DGS
//! material pipelines read.
//!
//! Every export writes the cameras on the ORIGINAL images (see the [module docs](super)), so
//! each map is first resampled onto its view's whole original image, `image_width x
//! image_height` pixels, bilinearly through the view's grid map ([`on_image`]): then the photo,
//! the camera and every map of a view agree pixel for pixel, whatever padding, crop or
//! resolution the predictor ran at. Image pixels the prediction grid does not reach (a
//! `--mode crop` prediction) take the nearest border value.
//!
//! [`write_material_folders`] lays the maps out as MatSpray (Langsteiner et al., CVPR 2026,
//! built on Relightable 3DGS) reads them. Read in `cgtuebingen/MatSpray`,
//! `utils/training/intersection_tracing.py` (`_load_modality_images`): the folders are given by
//! `--base_color_folder`, `--roughness_folder` and `--metallic_folder` relative to the scene
//! (its `readme.md`, and `convert_cosmos_to_matspray.py` of the fork `BCaven/MatSpray`, name
//! them `train/<predictor>_baseColor`, `train/<predictor>_roughness`,
//! `train/<predictor>_metallic` and write 8-bit RGB `<stem>_basecolor.png` etc. into them),
//! and the file of image `<name>.<ext>` is `<name>_basecolor.png`, `<name>_roughness.png`,
//! `<name>_metallic.png`, where `<name>` is the image file name up to its FIRST dot
//! (`scene/dataset_readers.py`: `basename.split(".")[0]`). `utils/graphics_utils.py`
//! (`load_and_transform_diffusion_renderer_image`) reads them with `torchvision.io.read_image`
//! and divides by 255, so they must be 8-bit; it raises base colour to the power 1.8 (a
//! display-encoded file) and keeps roughness and metallic as they are (linear); of a 3-channel
//! file it takes roughness from G and metallic from R, so one gray channel serves both.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::grid::ViewGrid;
use crate::io::atomic::write_bytes_atomic;
use crate::io::image::{write_png, PngBits};
use crate::map::Map;
use crate::predictions::{Modality, Predictions};

/// `map` (on the grid `grid`) resampled onto the whole original image of its view: `image_width
/// x image_height` pixels, bilinear, border replicated.
pub fn on_image(map: &Map, grid: &ViewGrid) -> Map {
    let (w, h) = (grid.image_width as usize, grid.image_height as usize);
    let c = map.channels;
    let mut data = vec![0f32; w * h * c];
    data.par_chunks_mut((w * c).max(1))
        .enumerate()
        .for_each(|(y, row)| {
            for x in 0..w {
                let (u, v) = grid.from_image(x as f64, y as f64);
                map.bilinear(u, v, &mut row[x * c..(x + 1) * c]);
            }
        });
    Map {
        width: w,
        height: h,
        channels: c,
        data: data.into(),
    }
}

/// The maps of modality `m` for every view of `p`, each on its view's original image, or `None`
/// when `p` lacks the modality.
pub fn modality_on_images(p: &Predictions, m: Modality) -> Option<Vec<Map>> {
    p.get(m).map(|maps| {
        maps.iter()
            .zip(&p.views)
            .map(|(map, grid)| on_image(map, grid))
            .collect()
    })
}

/// How each modality is stored in an 8- or 16-bit PNG: albedo sRGB-encoded (display colour, as
/// photos and base-colour textures are), roughness and metallic linear (data).
pub fn srgb_encoded(m: Modality) -> bool {
    m == Modality::Albedo
}

/// Copies the photos into `dir` under their own file names (bytes unchanged, so a JPEG stays
/// the JPEG the cameras were estimated from), atomically each; returns the file names.
pub fn copy_images(dir: &Path, photos: &[PathBuf]) -> Result<Vec<String>> {
    photos
        .iter()
        .map(|src| {
            let name = src
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .ok_or_else(|| Error::input(format!("{}: not an image file", src.display())))?;
            let bytes = std::fs::read(src).map_err(|e| Error::io(src, e))?;
            write_bytes_atomic(&dir.join(&name), &bytes)?;
            Ok(name)
        })
        .collect()
}

/// Options of [`write_material_folders`].
#[derive(Clone, Debug)]
pub struct MaterialFolders {
    /// The split folder the maps go under (MatSpray: `train`).
    pub split: String,
    /// The folder prefix naming the predictor (`<predictor>_baseColor`, ...).
    pub predictor: String,
    /// Sample depth; MatSpray divides by 255, so 8 bits for it.
    pub bits: PngBits,
}

impl Default for MaterialFolders {
    fn default() -> Self {
        MaterialFolders {
            split: "train".into(),
            predictor: "geoid".into(),
            bits: PngBits::Eight,
        }
    }
}

/// What [`write_material_folders`] wrote: per modality present, its folder.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MaterialSummary {
    /// `(modality, folder)` in [`Modality::ALL`] order.
    pub folders: Vec<(String, PathBuf)>,
    /// Files per folder (= views).
    pub files: usize,
}

/// MatSpray's folder suffix and file suffix of a modality.
fn matspray_names(m: Modality) -> (&'static str, &'static str) {
    match m {
        Modality::Albedo => ("baseColor", "basecolor"),
        Modality::Roughness => ("roughness", "roughness"),
        Modality::Metallic => ("metallic", "metallic"),
    }
}

/// The key MatSpray derives from an image file name: up to the first dot.
fn matspray_key(image_name: &str) -> &str {
    image_name.split('.').next().unwrap_or(image_name)
}

/// Writes `<out>/<split>/<predictor>_baseColor/<key>_basecolor.png` (sRGB-encoded),
/// `..._roughness/<key>_roughness.png` and `..._metallic/<key>_metallic.png` (linear, gray),
/// one per view, each on its view's original image, where `<key>` is `image_names[i]` up to
/// its first dot (see the module docs). `p` must be matched to the geometry's views
/// ([`Predictions::matched_to`]) and `image_names` be the file names under `images/`.
pub fn write_material_folders(
    out: &Path,
    p: &Predictions,
    image_names: &[String],
    opts: &MaterialFolders,
) -> Result<MaterialSummary> {
    if image_names.len() != p.views.len() {
        return Err(Error::input(format!(
            "material folders: {} image names for {} views",
            image_names.len(),
            p.views.len()
        )));
    }
    for (what, s) in [("split", &opts.split), ("predictor", &opts.predictor)] {
        if s.is_empty() || s.contains(['/', '\\']) || s == "." || s == ".." {
            return Err(Error::input(format!(
                "material folders: {what} {s:?} must be one plain folder name"
            )));
        }
    }
    let mut seen = HashMap::new();
    for name in image_names {
        let key = matspray_key(name);
        if let Some(other) = seen.insert(key, name) {
            return Err(Error::input(format!(
                "material folders: images {other:?} and {name:?} both give MatSpray the name \
                 {key:?} (it cuts file names at the first dot); rename one of them"
            )));
        }
    }
    let mut folders = Vec::new();
    for m in p.modalities() {
        let (folder, suffix) = matspray_names(m);
        let dir = out
            .join(&opts.split)
            .join(format!("{}_{folder}", opts.predictor));
        let maps = p.get(m).expect("present");
        maps.par_iter()
            .zip(&p.views)
            .zip(image_names)
            .try_for_each(|((map, grid), name)| {
                let file = dir.join(format!("{}_{suffix}.png", matspray_key(name)));
                write_png(&file, &on_image(map, grid), opts.bits, srgb_encoded(m))
            })?;
        folders.push((m.name().to_string(), dir));
    }
    Ok(MaterialSummary {
        folders,
        files: p.views.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::testing;
    use crate::io::image::{linear_to_srgb, read_image};

    #[test]
    fn maps_land_on_the_photo_through_the_grid_map() {
        let p = testing::padded();
        let m = on_image(&p.get(Modality::Metallic).unwrap()[0], &p.views[0]);
        assert_eq!((m.width, m.height, m.channels), (4, 2, 1));
        // Image row 0 is grid row 1 (metallic 0.25), image row 1 grid row 2 (0.5).
        assert_eq!(*m.data, [0.25, 0.25, 0.25, 0.25, 0.5, 0.5, 0.5, 0.5]);
    }

    #[test]
    fn matspray_folders_hold_each_map_by_its_file_key() {
        let p = testing::padded();
        let dir = tempfile::tempdir().unwrap();
        let names = ["a.v2.jpg".to_string()];
        let s =
            write_material_folders(dir.path(), &p, &names, &MaterialFolders::default()).unwrap();
        assert_eq!(s.files, 1);
        let root = dir.path().join("train");
        // MatSpray's key of `a.v2.jpg` is `a` (cut at the first dot).
        let base = read_image(&root.join("geoid_baseColor/a_basecolor.png")).unwrap();
        let rough = read_image(&root.join("geoid_roughness/a_roughness.png")).unwrap();
        let metal = read_image(&root.join("geoid_metallic/a_metallic.png")).unwrap();
        assert_eq!((base.width, base.height, base.channels), (4, 2, 3));
        assert_eq!((rough.channels, metal.channels), (1, 1));
        // Base colour sRGB-encoded: image pixel (3, 1) is grid (3, 2): (0.75, 0.5, 0.5) linear.
        let want = [0.75f32, 0.5, 0.5].map(|v| (linear_to_srgb(v) * 255.0).round() / 255.0);
        assert_eq!(base.pixel(3, 1), want);
        // Roughness and metallic linear, 8-bit: 0.75 -> 191, 0.5 -> 128 (127.5 rounds up).
        assert_eq!(rough.pixel(3, 1), [191.0 / 255.0]);
        assert_eq!(metal.pixel(3, 1), [128.0 / 255.0]);

        let clash = ["a.png".to_string()];
        let two = Predictions {
            views: vec![
                p.views[0].clone(),
                ViewGrid {
                    name: "b".into(),
                    ..p.views[0].clone()
                },
            ],
            grids_assumed: false,
            maps: p
                .maps
                .clone()
                .map(|m| m.map(|v| vec![v[0].clone(), v[0].clone()])),
        };
        let names = [clash[0].clone(), "a.b.png".into()];
        let err = write_material_folders(dir.path(), &two, &names, &MaterialFolders::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("\"a\"") && err.contains("rename"), "{err}");
        let bad = MaterialFolders {
            split: "../x".into(),
            ..MaterialFolders::default()
        };
        let err = write_material_folders(dir.path(), &p, &["a.png".into()], &bad)
            .unwrap_err()
            .to_string();
        assert!(err.contains("split"), "{err}");
    }
}
