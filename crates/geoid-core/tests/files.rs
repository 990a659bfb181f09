//! The file formats: round trips, files without metadata, and the messages of bad files.

use std::path::Path;

use geoid_core::camera::Camera;
use geoid_core::geometry;
use geoid_core::grid::ViewGrid;
use geoid_core::io::safetensors::{SafetensorsWriter, TensorData};
use geoid_core::predictions;
use geoid_core::synthetic::{generate, SyntheticConfig};

fn small() -> geoid_core::synthetic::SyntheticScene {
    generate(&SyntheticConfig {
        views: 3,
        image_width: 64,
        image_height: 48,
        width: 32,
        height: 24,
        pred_width: 40,
        pred_height: 30,
        ..Default::default()
    })
}

#[test]
fn geometry_and_predictions_round_trip() {
    let scene = small();
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("geometry.safetensors");
    geometry::file::write(&g, &scene.geometry).unwrap();
    let back = geometry::file::read(&g).unwrap();
    assert_eq!(back.views, scene.geometry.views);
    assert_eq!(back.world_points.len(), scene.geometry.world_points.len());
    // NaN (no hit) compares unequal; compare bit patterns.
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&back.world_points), bits(&scene.geometry.world_points));
    assert_eq!(bits(&back.depth), bits(&scene.geometry.depth));
    for (a, b) in back.cameras.iter().zip(&scene.geometry.cameras) {
        let (ea, eb) = (a.extrinsic_f32(), b.extrinsic_f32());
        assert_eq!(ea, eb);
    }
    let p = dir.path().join("predictions.safetensors");
    predictions::file::write(&p, &scene.predictions).unwrap();
    assert_eq!(predictions::file::read(&p).unwrap(), scene.predictions);
}

fn write_geometry(
    path: &Path,
    s: usize,
    h: usize,
    w: usize,
    depth_h: usize,
    views: Option<&[ViewGrid]>,
) {
    let n = s * h * w;
    let points = vec![1.0f32; n * 3];
    let conf = vec![2.0f32; n];
    let depth = vec![1.0f32; s * depth_h * w];
    let cam = Camera {
        extrinsic: [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ],
        intrinsic: [[10.0, 0.0, 4.0], [0.0, 10.0, 3.0], [0.0, 0.0, 1.0]],
    };
    let e: Vec<f32> = (0..s).flat_map(|_| cam.extrinsic_f32()).collect();
    let k: Vec<f32> = (0..s).flat_map(|_| cam.intrinsic_f32()).collect();
    let mut out = SafetensorsWriter::new();
    out.add("world_points", &[s, h, w, 3], TensorData::F32(&points));
    out.add("world_points_conf", &[s, h, w], TensorData::F32(&conf));
    out.add("depth", &[s, depth_h, w], TensorData::F32(&depth));
    out.add("depth_conf", &[s, h, w], TensorData::F32(&conf));
    out.add("extrinsic", &[s, 3, 4], TensorData::F32(&e));
    out.add("intrinsic", &[s, 3, 3], TensorData::F32(&k));
    if let Some(v) = views {
        out.metadata("views", serde_json::to_string(v).unwrap());
    }
    out.write(path).unwrap();
}

#[test]
fn a_geometry_file_without_views_covers_whole_images_named_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.safetensors");
    write_geometry(&p, 2, 6, 8, 6, None);
    let g = geometry::file::read(&p).unwrap();
    assert_eq!(g.views[0], ViewGrid::whole_image("view_000", 8, 6, 8, 6));
    assert_eq!(g.views[1].name, "view_001");
}

#[test]
fn shape_mismatches_name_the_file_the_tensor_and_both_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.safetensors");
    write_geometry(&p, 2, 6, 8, 5, None);
    let err = geometry::file::read(&p).unwrap_err().to_string();
    assert!(
        err.contains("bad.safetensors")
            && err.contains("`depth`")
            && err.contains("[2, 5, 8]")
            && err.contains("[2, 6, 8"),
        "{err}"
    );
    // A `views` entry whose count disagrees with the tensors.
    let one = [ViewGrid::whole_image("a", 8, 6, 8, 6)];
    write_geometry(&p, 2, 6, 8, 6, Some(&one));
    let err = geometry::file::read(&p).unwrap_err().to_string();
    assert!(
        err.contains("lists 1 views but the tensors hold 2"),
        "{err}"
    );
}

#[test]
fn predictions_of_other_views_are_refused_with_their_names() {
    let scene = small();
    let mut other = scene.predictions.clone();
    other.views[1].name = "somewhere_else".into();
    let err = other
        .matched_to(&scene.geometry.views, Path::new("p.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("p.safetensors") && err.contains("img_001"),
        "{err}"
    );
    // Without names (assumed grids) views are matched by order and take the geometry's image.
    let mut unnamed = scene.predictions.clone();
    unnamed.grids_assumed = true;
    for (i, v) in unnamed.views.iter_mut().enumerate() {
        *v = ViewGrid::whole_image(ViewGrid::default_name(i), 40, 30, 40, 30);
    }
    let m = unnamed
        .matched_to(&scene.geometry.views, Path::new("p"))
        .unwrap();
    assert_eq!(m.views, scene.predictions.views);
}

#[test]
fn a_projected_point_maps_between_518_and_512_or_768_grids_within_1e3_px() {
    // A VGGT-like 518 x 392 geometry grid of a 1036 x 784 image, predictions at 512 or 768 wide.
    let geo = ViewGrid::whole_image("v", 1036, 784, 518, 392);
    let k = [[466.0, 0.0, 258.5], [0.0, 466.0, 195.5], [0.0, 0.0, 1.0]];
    let cam = Camera::look_at([0.3, -0.2, -1.0], [0.0, 0.0, 2.0], [0.0, -1.0, 0.0], k);
    for (pw, ph) in [(512usize, 387usize), (768, 581)] {
        let pred = ViewGrid::whole_image("v", 1036, 784, pw, ph);
        let a = geo.affine_to(&pred);
        // The same camera with intrinsics on the prediction grid.
        let kp = [
            [k[0][0] * a.a[0], 0.0, k[0][2] * a.a[0] + a.b[0]],
            [0.0, k[1][1] * a.a[1], k[1][2] * a.a[1] + a.b[1]],
            [0.0, 0.0, 1.0],
        ];
        let cam_p = Camera {
            extrinsic: cam.extrinsic,
            intrinsic: kp,
        };
        for p in [[0.1, 0.2, 2.0], [-0.7, 0.4, 3.1], [0.5, -0.6, 1.7]] {
            let (u, v, _) = cam.project(p);
            let (pu, pv) = geo.map_to(&pred, u, v);
            let (du, dv, _) = cam_p.project(p);
            assert!(
                (pu - du).abs() < 1e-3 && (pv - dv).abs() < 1e-3,
                "{pw}: ({pu}, {pv}) vs ({du}, {dv})"
            );
            let (bu, bv) = pred.map_to(&geo, pu, pv);
            assert!((bu - u).abs() < 1e-3 && (bv - v).abs() < 1e-3);
        }
    }
}

#[test]
fn an_intrinsic_matrix_with_another_last_row_is_refused() {
    let mut scene = small();
    scene.geometry.cameras[1].intrinsic[2] = [0.0, 0.0, 2.0];
    let err = scene.geometry.validate().unwrap_err().to_string();
    assert!(
        err.contains("img_001") && err.contains("[0, 0, 1]"),
        "{err}"
    );
}
