//! nerfstudio's `transforms.json`, as `nerfstudio/data/dataparsers/nerfstudio_dataparser.py`
//! (nerfstudio 1.1.5) reads it, with the material maps as extra per-frame keys.
//!
//! What the dataparser does with each field, and so what is written:
//! - `transform_matrix`: the 4x4 camera-to-world, taken as it is (no axis flip happens in the
//!   dataparser; nerfstudio's own COLMAP converter, `process_data/colmap_utils.py`, flips
//!   before writing). Cameras are in the OpenGL/Blender convention (x right, y up, z back), so
//!   the OpenCV camera-to-world `[R^T | -R^T t]` of the geometry has its y and z columns
//!   negated. The world frame is the geometry's own, said by an identity `applied_transform`
//!   (without the key the dataparser assumes its old COLMAP axis swap whenever a
//!   `colmap/sparse/0` folder lies beside the file); its `orientation_method` /
//!   `center_method` / `auto_scale_poses` re-centre the poses at load time as for any dataset.
//! - `fl_x, fl_y, cx, cy, w, h` per frame (views may differ in size): nerfstudio puts pixel
//!   centres at `+0.5` (`cameras.py`, `get_image_coords`), as COLMAP does, so they are the
//!   COLMAP export's `PINHOLE` parameters on the original image; `camera_model` is `OPENCV`
//!   with no distortion keys (all zero).
//! - `depth_file_path`: a 16-bit gray PNG, z-depth along the optical axis in millimetres, 0 =
//!   none; the dataparser's `depth_unit_scale_factor` defaults to 1e-3 (it is a dataparser
//!   option, not read from the file: the key written here only documents the unit). The map is
//!   COLMAP's whole-image depth grid, which nerfstudio resizes (nearest) to the image. Depth
//!   beyond 65.535 m does not fit and is written as 0 (counted in the summary).
//! - `ply_file_path`: the confident points as the PLY export writes them, which splatfacto
//!   loads (`load_3D_points`) as its initial Gaussians.
//! - `albedo_file_path`, `roughness_file_path`, `metallic_file_path`: NOT standard keys
//!   (nerfstudio has none for materials; the dataparser ignores unknown keys); albedo sRGB-encoded
//!   RGB, roughness and metallic linear gray, each on the original image.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;
use serde_json::{json, Map as JsonMap, Value};

use super::cameras::pinholes;
use super::check::check_geometry;
use super::colmap::colmap_depth_map;
use super::materials::{modality_on_images, srgb_encoded};
use super::{write_ply, PointOptions};
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::io::atomic::write_bytes_atomic;
use crate::io::image::{write_png, PngBits};
use crate::map::Map;
use crate::predictions::Predictions;

/// Largest depth a 16-bit millimetre PNG holds, in metres.
const MAX_DEPTH_M: f32 = 65.535;

/// Options of [`write_transforms`].
#[derive(Clone, Debug)]
pub struct NerfstudioExport<'a> {
    /// Photo file names under `images/` (already copied there), one per view.
    pub image_names: &'a [String],
    /// The material maps, matched to the geometry's views; `None`: cameras only.
    pub maps: Option<&'a Predictions>,
    /// Sample depth of the material PNGs.
    pub bits: PngBits,
    /// Whether to write the depth maps (`depth/`).
    pub depth: bool,
    /// The points of `sparse_pc.ply`; `None`: no point cloud.
    pub points: Option<PointOptions<'a>>,
}

/// What [`write_transforms`] wrote.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NerfstudioSummary {
    /// `transforms.json`.
    pub transforms: PathBuf,
    /// Frames = views.
    pub frames: usize,
    /// Depth pixels beyond 65.535 m, written as 0.
    pub depth_clipped: usize,
    /// Points in `sparse_pc.ply`, when written.
    pub points: Option<usize>,
}

/// The OpenGL camera-to-world of an OpenCV camera-from-world extrinsic, row-major 4x4.
pub fn opengl_camera_to_world(cam: &Camera) -> [[f64; 4]; 4] {
    let e = &cam.extrinsic;
    let mut m = [[0.0; 4]; 4];
    for i in 0..3 {
        // R^T, and -R^T t.
        for j in 0..3 {
            m[i][j] = e[j][i];
        }
        m[i][3] = -(0..3).map(|j| e[j][i] * e[j][3]).sum::<f64>();
        // OpenCV's y down and z forward become OpenGL's y up and z back.
        m[i][1] = -m[i][1];
        m[i][2] = -m[i][2];
    }
    m[3][3] = 1.0;
    m
}

/// A depth map in metres as the 16-bit millimetre levels [`write_png`] writes (`level / 65535`);
/// returns the map and how many pixels were too far to fit.
fn millimetres(w: usize, h: usize, depth: &[f32]) -> (Map, usize) {
    let mut clipped = 0;
    let data = depth
        .iter()
        .map(|&z| {
            if z > MAX_DEPTH_M {
                clipped += 1;
                0.0
            } else {
                (z * 1000.0).round() / 65535.0
            }
        })
        .collect();
    (
        Map {
            width: w,
            height: h,
            channels: 1,
            data,
        },
        clipped,
    )
}

/// Writes `<dir>/transforms.json` and, beside it, `depth/<view>.png`, `albedo/<view>.png`,
/// `roughness/<view>.png`, `metallic/<view>.png` and `sparse_pc.ply` as `opts` asks (see the
/// module docs). The photos are expected under `<dir>/images/` already.
pub fn write_transforms(
    dir: &Path,
    g: &Geometry,
    opts: &NerfstudioExport,
) -> Result<NerfstudioSummary> {
    check_geometry(g)?;
    if opts.image_names.len() != g.num_views() {
        return Err(Error::input(format!(
            "nerfstudio export: {} image names for {} views",
            opts.image_names.len(),
            g.num_views()
        )));
    }
    let pinholes = pinholes(g)?;
    let mut frames: Vec<JsonMap<String, Value>> = g
        .cameras
        .iter()
        .zip(&g.views)
        .zip(&pinholes)
        .zip(opts.image_names)
        .map(|(((cam, v), p), name)| {
            let mut f = JsonMap::new();
            f.insert("file_path".into(), json!(format!("images/{name}")));
            f.insert(
                "transform_matrix".into(),
                json!(opengl_camera_to_world(cam)),
            );
            for (key, value) in ["fl_x", "fl_y", "cx", "cy"].iter().zip(p.k) {
                f.insert((*key).into(), json!(value));
            }
            f.insert("w".into(), json!(v.image_width));
            f.insert("h".into(), json!(v.image_height));
            f
        })
        .collect();

    let mut depth_clipped = 0;
    if opts.depth {
        depth_clipped = (0..g.num_views())
            .into_par_iter()
            .map(|s| -> Result<usize> {
                let (w, h, z) = colmap_depth_map(g, s);
                let (map, clipped) = millimetres(w, h, &z);
                let file = format!("depth/{}.png", g.views[s].name);
                write_png(&dir.join(&file), &map, PngBits::Sixteen, false)?;
                Ok(clipped)
            })
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .sum();
        for (f, v) in frames.iter_mut().zip(&g.views) {
            f.insert(
                "depth_file_path".into(),
                json!(format!("depth/{}.png", v.name)),
            );
        }
    }

    if let Some(p) = opts.maps {
        for m in p.modalities() {
            let maps = modality_on_images(p, m).expect("present");
            maps.par_iter().zip(&g.views).try_for_each(|(map, v)| {
                let file = dir.join(m.name()).join(format!("{}.png", v.name));
                write_png(&file, map, opts.bits, srgb_encoded(m))
            })?;
            for (f, v) in frames.iter_mut().zip(&g.views) {
                f.insert(
                    format!("{}_file_path", m.name()),
                    json!(format!("{}/{}.png", m.name(), v.name)),
                );
            }
        }
    }

    let mut top = JsonMap::new();
    top.insert("camera_model".into(), json!("OPENCV"));
    top.insert(
        "applied_transform".into(),
        json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]),
    );
    if opts.depth {
        top.insert("depth_unit_scale_factor".into(), json!(0.001));
    }
    let points = match &opts.points {
        Some(po) => {
            let n = write_ply(&dir.join("sparse_pc.ply"), g, po)?;
            top.insert("ply_file_path".into(), json!("sparse_pc.ply"));
            Some(n)
        }
        None => None,
    };
    top.insert(
        "frames".into(),
        Value::Array(frames.into_iter().map(Value::Object).collect()),
    );
    let path = dir.join("transforms.json");
    let text = serde_json::to_string_pretty(&Value::Object(top))
        .map_err(|e| Error::input(format!("{}: {e}", path.display())))?;
    write_bytes_atomic(&path, text.as_bytes())?;
    Ok(NerfstudioSummary {
        transforms: path,
        frames: g.num_views(),
        depth_clipped,
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::testing;
    use crate::io::image::read_image;

    /// [`testing::hand`] at depth 2 m except one pixel at 70 m.
    fn hand() -> Geometry {
        let mut depth = vec![2.0; 8];
        depth[7] = 70.0;
        testing::hand(depth)
    }

    #[test]
    fn opengl_pose_of_the_hand_camera() {
        // R^T = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], centre -R^T t = (-2, 1, -3); OpenGL negates
        // the y and z columns.
        let m = opengl_camera_to_world(&hand().cameras[0]);
        assert_eq!(
            m,
            [
                [0.0, -1.0, -0.0, -2.0],
                [-1.0, -0.0, -0.0, 1.0],
                [0.0, -0.0, -1.0, -3.0],
                [0.0, 0.0, 0.0, 1.0]
            ]
        );
    }

    #[test]
    fn transforms_json_frames_depth_and_maps_read_back() {
        let g = hand();
        let p = testing::padded();
        let dir = tempfile::tempdir().unwrap();
        let names = ["a.jpg".to_string()];
        let opts = NerfstudioExport {
            image_names: &names,
            maps: Some(&p),
            bits: PngBits::Eight,
            depth: true,
            points: Some(PointOptions::default()),
        };
        let s = write_transforms(dir.path(), &g, &opts).unwrap();
        assert_eq!((s.frames, s.depth_clipped, s.points), (1, 1, Some(8)));
        let text = std::fs::read_to_string(dir.path().join("transforms.json")).unwrap();
        let v: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["camera_model"], "OPENCV");
        assert_eq!(v["depth_unit_scale_factor"], 0.001);
        assert_eq!(v["ply_file_path"], "sparse_pc.ply");
        let f = &v["frames"][0];
        assert_eq!(f["file_path"], "images/a.jpg");
        assert_eq!(f["transform_matrix"][0], json!([0.0, -1.0, -0.0, -2.0]));
        assert_eq!(f["transform_matrix"][2][3], -3.0);
        // COLMAP's intrinsics: cx = 1.5 + 0.5, cy = 0.5 + 0.5.
        let k: Vec<f64> = ["fl_x", "fl_y", "cx", "cy", "w", "h"]
            .iter()
            .map(|key| f[*key].as_f64().unwrap())
            .collect();
        assert_eq!(k, [2.0, 3.0, 2.0, 1.0, 4.0, 2.0]);
        for (key, file) in [
            ("depth_file_path", "depth/a.png"),
            ("albedo_file_path", "albedo/a.png"),
            ("roughness_file_path", "roughness/a.png"),
            ("metallic_file_path", "metallic/a.png"),
        ] {
            assert_eq!(f[key], file);
            assert!(dir.path().join(file).is_file(), "{file}");
        }
        // 2 m -> 2000 mm; 70 m does not fit 16 bits and is 0.
        let d = read_image(&dir.path().join("depth/a.png")).unwrap();
        let mm: Vec<f32> = d.data.iter().map(|v| (v * 65535.0).round()).collect();
        assert_eq!(
            mm,
            [2000.0, 2000.0, 2000.0, 2000.0, 2000.0, 2000.0, 2000.0, 0.0]
        );
        // Roughness on the photo: image (1, 0) = grid (1, 1): 0.25 -> 64 (63.75 rounds up).
        let r = read_image(&dir.path().join("roughness/a.png")).unwrap();
        assert_eq!(r.pixel(1, 0), [64.0 / 255.0]);
        assert!(dir.path().join("sparse_pc.ply").is_file());
    }
}
