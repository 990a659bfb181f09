//! Rendered ground-truth scenes (`scripts/scenes/render_scenes.py`): photos with their true
//! cameras, depth and intrinsic maps, the one input where every answer is known.
//!
//! ```text
//! <dir>/scene.json                 render settings; `depth_unit_m` (metres per depth step)
//! <dir>/cameras.json               per view: width, height, K, OpenCV camera-from-world [R|t]
//! <dir>/images/<view>.png          the render, sRGB 8-bit
//! <dir>/depth/<view>.png           16-bit z-depth along the optical axis, 0 = no surface (sky)
//! <dir>/gt/<view>/albedo.exr       true base colour, linear
//! <dir>/gt/<view>/roughness.png    16-bit, linear
//! <dir>/gt/<view>/metallic.png     16-bit, linear
//! ```
//!
//! `gt/` is a predictions folder as [`crate::predictions::folder`] reads it, so the true maps
//! are fed to the consensus exactly as any predictor's output is; they are scored on the
//! surface only ([`Scene::scored_truth`]).

pub mod simulated;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Deserialize;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::grid::ViewGrid;
use crate::io::image::{read_image, srgb_to_linear};
use crate::map::Map;
use crate::predictions::{folder, Modality, Predictions};

/// The files of one view, relative to the scene folder, in the order they are checked.
pub fn view_files(view: &str) -> [PathBuf; 5] {
    let gt = Path::new("gt").join(view);
    [
        Path::new("images").join(format!("{view}.png")),
        Path::new("depth").join(format!("{view}.png")),
        gt.join("albedo.exr"),
        gt.join("roughness.png"),
        gt.join("metallic.png"),
    ]
}

/// One entry of `cameras.json`.
#[derive(Deserialize)]
struct CameraEntry {
    width: usize,
    height: usize,
    #[serde(rename = "K")]
    k: [[f64; 3]; 3],
    extrinsic: [[f64; 4]; 3],
}

/// The part of `scene.json` the reader needs.
#[derive(Deserialize)]
struct SceneMeta {
    depth_unit_m: f64,
}

/// A rendered scene in memory. Views are in name order (which is not capture order).
#[derive(Clone, Debug)]
pub struct Scene {
    /// The folder it was read from.
    pub dir: PathBuf,
    /// One whole-image grid per view (maps, depth and images share the render's pixel grid).
    pub views: Vec<ViewGrid>,
    /// Render width.
    pub width: usize,
    /// Render height.
    pub height: usize,
    /// True cameras.
    pub cameras: Vec<Camera>,
    /// `[S, H, W]` true z-depth in metres, 0 where a pixel sees no surface.
    pub depth: Vec<f32>,
    /// The renders, decoded to linear RGB.
    pub images: Vec<Map>,
    /// The true maps.
    pub truth: Predictions,
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, format!("not a valid {what}: {e}")))
}

/// Whether `dir` looks like a rendered scene (has `cameras.json` and `depth/`), so commands
/// that take geometry can accept one.
pub fn is_scene_dir(dir: &Path) -> bool {
    dir.join("cameras.json").is_file() && dir.join("depth").is_dir()
}

/// Reads a scene folder. Every file is checked to exist before any is read, so a missing one is
/// reported by name rather than as a mismatch further on.
pub fn read(dir: &Path) -> Result<Scene> {
    for f in ["scene.json", "cameras.json"] {
        let p = dir.join(f);
        if !p.is_file() {
            return Err(Error::format(
                &p,
                format!(
                    "missing: a scene folder needs {f} (render one with scripts/scenes/render_scenes.py)"
                ),
            ));
        }
    }
    let meta_path = dir.join("scene.json");
    let meta: SceneMeta = read_json(&meta_path, "scene.json (needs `depth_unit_m`)")?;
    if !(meta.depth_unit_m.is_finite() && meta.depth_unit_m > 0.0) {
        return Err(Error::format(
            &meta_path,
            "`depth_unit_m` must be a positive number",
        ));
    }
    let cam_path = dir.join("cameras.json");
    let entries: BTreeMap<String, CameraEntry> = read_json(&cam_path, "cameras.json")?;
    let Some(first) = entries.values().next() else {
        return Err(Error::format(&cam_path, "lists no views"));
    };
    let (width, height) = (first.width, first.height);
    for (name, e) in &entries {
        for f in view_files(name) {
            let p = dir.join(&f);
            if !p.is_file() {
                return Err(Error::format(
                    &p,
                    format!("missing: view `{name}` is listed in cameras.json; re-render the scene or remove the view from cameras.json"),
                ));
            }
        }
        if (e.width, e.height) != (width, height) {
            return Err(Error::format(
                &cam_path,
                format!(
                    "view `{name}` is {}x{}, the others {width}x{height}; a scene has one image size",
                    e.width, e.height
                ),
            ));
        }
    }
    let names: Vec<&String> = entries.keys().collect();
    let cameras: Vec<Camera> = entries
        .values()
        .map(|e| Camera {
            extrinsic: e.extrinsic,
            intrinsic: e.k,
        })
        .collect();
    if let Some(i) = cameras.iter().position(|c| !c.is_valid()) {
        return Err(Error::format(
            &cam_path,
            format!(
                "view `{}` has an unusable camera (non-finite entries or a focal length <= 0)",
                names[i]
            ),
        ));
    }
    let check_size = |p: &Path, m: &Map| {
        if (m.width, m.height) == (width, height) {
            Ok(())
        } else {
            Err(Error::format(
                p,
                format!(
                    "is {}x{}, cameras.json says {width}x{height}",
                    m.width, m.height
                ),
            ))
        }
    };
    let steps = meta.depth_unit_m * 65535.0;
    let per_view: Vec<(Vec<f32>, Map)> = names
        .par_iter()
        .map(|name| {
            let [image, depth, ..] = view_files(name).map(|f| dir.join(f));
            let d = read_depth(&depth)?;
            check_size(&depth, &d)?;
            let mut rgb = read_image(&image)?;
            check_size(&image, &rgb)?;
            if rgb.channels != 3 {
                return Err(Error::format(&image, "the render must be an RGB PNG"));
            }
            rgb.data.iter_mut().for_each(|x| *x = srgb_to_linear(*x));
            Ok((
                d.data.iter().map(|&x| (x as f64 * steps) as f32).collect(),
                rgb,
            ))
        })
        .collect::<Result<_>>()?;
    let gt_dir = dir.join("gt");
    let views: Vec<ViewGrid> = names
        .iter()
        .map(|n| ViewGrid::whole_image(n.as_str(), width as u32, height as u32, width, height))
        .collect();
    let truth = folder::read(&gt_dir)?.matched_to(&views, &gt_dir)?;
    for m in Modality::ALL {
        let Some(maps) = truth.get(m) else {
            return Err(Error::format(
                &gt_dir,
                format!("holds no {} maps", m.name()),
            ));
        };
        if let Some((i, map)) = maps
            .iter()
            .enumerate()
            .find(|(_, map)| (map.width, map.height) != (width, height))
        {
            return Err(Error::format(
                &gt_dir.join(names[i]),
                format!(
                    "{} is {}x{}, cameras.json says {width}x{height}",
                    m.name(),
                    map.width,
                    map.height
                ),
            ));
        }
    }
    let mut depth = Vec::with_capacity(names.len() * width * height);
    let mut images = Vec::with_capacity(names.len());
    for (d, img) in per_view {
        depth.extend(d);
        images.push(img);
    }
    Ok(Scene {
        dir: dir.to_path_buf(),
        views,
        width,
        height,
        cameras,
        depth,
        images,
        truth,
    })
}

impl Scene {
    /// Number of views.
    pub fn num_views(&self) -> usize {
        self.views.len()
    }

    /// The true maps as they are scored: NaN (quality's "no truth here") wherever the view sees
    /// no surface. The renderer writes the background's maps as zeros (albedo black, metallic
    /// 0), which are no material's; scoring them measured what a predictor paints on the sky,
    /// 37 % of the courtyard's pixels, where guidance has no targets to hold it.
    pub fn scored_truth(&self) -> Predictions {
        let n = self.width * self.height;
        let mut truth = self.truth.clone();
        for (i, depth) in self.depth.chunks_exact(n).enumerate() {
            off_surface_to_nan(&mut truth, i, depth);
        }
        truth
    }

    /// The true geometry: every pixel's depth unprojected with its true camera, confidence 1
    /// (pixels without a surface get no point).
    pub fn geometry(&self) -> Geometry {
        Geometry::from_depth(
            self.views.clone(),
            self.width,
            self.height,
            self.depth.clone(),
            None,
            self.cameras.clone(),
        )
    }
}

/// A view's depth PNG, in the file's [0, 1] steps (0 = no surface).
fn read_depth(path: &Path) -> Result<Map> {
    let d = read_image(path)?;
    if d.channels != 1 {
        return Err(Error::format(
            path,
            "depth must be a one-channel (gray) PNG",
        ));
    }
    Ok(d)
}

/// Sets view `i`'s maps to NaN where `depth` (on the maps' grid) sees no surface.
fn off_surface_to_nan(truth: &mut Predictions, i: usize, depth: &[f32]) {
    for maps in truth.maps.iter_mut().flatten() {
        let map = &mut maps[i];
        let c = map.channels;
        for (px, &d) in map.data.chunks_exact_mut(c).zip(depth) {
            if d <= 0.0 {
                px.fill(f32::NAN);
            }
        }
    }
}

/// True maps read from `gt` as they are scored: when `gt` is a rendered scene's `gt/` folder,
/// with [`Scene::scored_truth`]'s NaN wherever the scene's depth map sees no surface (each
/// view's `depth/<view>.png`, which must match its maps' size); any other truth as it is (a
/// truth of its own says "no truth here" with NaN itself).
pub fn surface_only(mut truth: Predictions, gt: &Path) -> Result<Predictions> {
    let Some(dir) = gt
        .parent()
        .filter(|d| gt.file_name() == Some("gt".as_ref()) && is_scene_dir(d))
    else {
        return Ok(truth);
    };
    for i in 0..truth.views.len() {
        let path = dir.join(&view_files(&truth.views[i].name)[1]);
        let depth = read_depth(&path)?;
        let size = truth
            .maps
            .iter()
            .flatten()
            .map(|maps| (maps[i].width, maps[i].height))
            .find(|&size| size != (depth.width, depth.height));
        if let Some((w, h)) = size {
            return Err(Error::format(
                &path,
                format!(
                    "is {}x{}, the view's true maps in {} are {w}x{h}",
                    depth.width,
                    depth.height,
                    gt.display()
                ),
            ));
        }
        off_surface_to_nan(&mut truth, i, &depth.data);
    }
    Ok(truth)
}

/// The views at `indices` of predictions on a scene's views (in that order), for a subset.
pub fn select_predictions(p: &Predictions, indices: &[usize]) -> Predictions {
    Predictions {
        views: indices.iter().map(|&i| p.views[i].clone()).collect(),
        grids_assumed: p.grids_assumed,
        maps: std::array::from_fn(|m| {
            p.maps[m]
                .as_ref()
                .map(|list| indices.iter().map(|&i| list[i].clone()).collect())
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(w: usize, c: usize, v: &[f32]) -> Map {
        Map {
            width: w,
            height: 1,
            channels: c,
            data: v.to_vec().into(),
        }
    }

    /// One view `a` of 3x1 pixels whose middle pixel sees no surface: albedo and roughness.
    fn truth() -> Predictions {
        Predictions {
            views: vec![ViewGrid::whole_image("a", 3, 1, 3, 1)],
            grids_assumed: false,
            maps: [
                Some(vec![map(
                    3,
                    3,
                    &[0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 0.7, 0.8, 0.9],
                )]),
                Some(vec![map(3, 1, &[0.4, 0.0, 0.6])]),
                None,
            ],
        }
    }

    fn assert_middle_unscored(scored: &Predictions) {
        let albedo = &scored.get(Modality::Albedo).unwrap()[0].data;
        assert_eq!(albedo[..3], [0.1, 0.2, 0.3]);
        assert!(albedo[3..6].iter().all(|x| x.is_nan()));
        assert_eq!(albedo[6..], [0.7, 0.8, 0.9]);
        let rough = &scored.get(Modality::Roughness).unwrap()[0].data;
        assert_eq!((rough[0], rough[2]), (0.4, 0.6));
        assert!(rough[1].is_nan());
        assert!(scored.get(Modality::Metallic).is_none());
    }

    #[test]
    fn scored_truth_is_nan_off_the_surface_and_the_truth_on_it() {
        let (w, h) = (3, 1);
        let truth = truth();
        let views = truth.views.clone();
        let scene = Scene {
            dir: PathBuf::new(),
            views,
            width: w,
            height: h,
            cameras: vec![Camera {
                extrinsic: [
                    [1.0, 0.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, 1.0, 0.0],
                ],
                intrinsic: [[1.0, 0.0, 1.0], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]],
            }],
            depth: vec![2.0, 0.0, 3.5],
            images: Vec::new(),
            truth,
        };
        assert_middle_unscored(&scene.scored_truth());
        // The scene's own truth, which the consensus and the simulated predictor read, keeps
        // its zeros.
        assert_eq!(scene.truth.get(Modality::Albedo).unwrap()[0].data[3], 0.0);
    }

    #[test]
    fn surface_only_masks_a_scenes_gt_folder_by_its_depth_and_nothing_else() {
        use crate::io::image::{write_png, PngBits};
        let dir = tempfile::tempdir().unwrap();
        let scene = dir.path().join("scene");
        std::fs::create_dir_all(scene.join("depth")).unwrap();
        std::fs::write(scene.join("cameras.json"), "{}").unwrap();
        let depth = scene.join("depth").join("a.png");
        write_png(
            &depth,
            &map(3, 1, &[0.25, 0.0, 1.0]),
            PngBits::Sixteen,
            false,
        )
        .unwrap();
        assert_middle_unscored(&surface_only(truth(), &scene.join("gt")).unwrap());
        // A truth folder that is not a scene's gt/ (or not named gt) is scored as it is.
        for other in [dir.path().join("gt"), scene.join("truth")] {
            let kept = surface_only(truth(), &other).unwrap();
            assert_eq!(kept.get(Modality::Albedo).unwrap()[0].data[3], 0.0);
        }
        // A depth map of another size is refused by name.
        write_png(&depth, &map(2, 1, &[0.25, 0.0]), PngBits::Sixteen, false).unwrap();
        let e = surface_only(truth(), &scene.join("gt"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a.png") && e.contains("2x1") && e.contains("3x1"),
            "{e}"
        );
    }
}
