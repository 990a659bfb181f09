//! The COLMAP and PLY exports against hand-computed files and COLMAP's own reader.

use super::cameras::quaternion;
use super::points::{keep, select_points, Selected};
use super::*;
use crate::camera::Camera;
use crate::error::Error;
use crate::geometry::colmap;
use crate::geometry::Geometry;
use crate::grid::ViewGrid;
use crate::map::Map;
use crate::stats;
use crate::synthetic::{generate, SyntheticConfig};

fn tiny() -> Geometry {
    generate(&SyntheticConfig {
        views: 3,
        image_width: 48,
        image_height: 36,
        width: 24,
        height: 18,
        pred_width: 16,
        pred_height: 12,
        ..SyntheticConfig::default()
    })
    .geometry
}

fn identity(k: [[f64; 3]; 3]) -> Camera {
    Camera {
        extrinsic: [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ],
        intrinsic: k,
    }
}

fn max_diff<'a>(a: impl IntoIterator<Item = &'a f64>, b: impl IntoIterator<Item = &'a f64>) -> f64 {
    a.into_iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn colmap_export_reads_back_as_the_same_cameras_and_depth() {
    let g = tiny();
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("sparse");
    let sum = write_colmap(&model, &g, &ColmapExport::default()).unwrap();
    let depth_dir = dir.path().join("stereo").join("depth_maps");
    assert_eq!(sum.depth_dir.as_deref(), Some(depth_dir.as_path()));
    assert_eq!(sum.images, 3);
    assert_eq!(sum.depth_map_sizes, vec![[24, 18]; 3]);
    assert!(depth_dir.join("img_002.png.geometric.bin").is_file());

    let back = colmap::read(&model, &depth_dir).unwrap();
    // Names (stems of `img_00i.png`), image sizes, grid maps and grid size.
    assert_eq!(back.views, g.views);
    assert_eq!((back.width, back.height), (24, 18));
    for (a, b) in back.cameras.iter().zip(&g.cameras) {
        let e = max_diff(a.extrinsic.iter().flatten(), b.extrinsic.iter().flatten());
        let k = max_diff(a.intrinsic.iter().flatten(), b.intrinsic.iter().flatten());
        assert!(e < 1e-6 && k < 1e-4, "extrinsic {e}, intrinsic {k}");
    }
    // Every ray of the closed room hits, so every depth is valid and comes back bit-exact.
    assert!(g.depth.iter().all(|z| z.is_finite() && *z > 0.0));
    assert_eq!(back.depth, g.depth);
    // ... and unprojects to the same world points.
    let worst = back
        .world_points
        .iter()
        .zip(&g.world_points)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "{worst}");

    // points3D.txt: the confident 35 % quantile cut, one line per point, grey, error 0.
    let conf: Vec<f32> = g.world_points_conf.to_vec();
    let thr = stats::quantile(&[&conf], 0.35);
    let want = conf.iter().filter(|&&c| c >= thr).count();
    assert_eq!((sum.points, sum.points_confident), (want, want));
    assert_eq!(sum.confidence_threshold, thr);
    let text = std::fs::read_to_string(model.join("points3D.txt")).unwrap();
    let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(lines.len(), want);
    let f: Vec<&str> = lines[0].split(' ').collect();
    assert_eq!(f.len(), 8);
    assert_eq!(
        (f[0], f[4], f[5], f[6], f[7]),
        ("1", "128", "128", "128", "0")
    );
}

#[test]
fn padded_grid_converts_intrinsics_by_hand_and_resamples_depth() {
    // A 40x30 image at scale 0.5 (20x15) padded by 3 rows top and bottom: a 20x21 grid.
    let view = ViewGrid {
        name: "v".into(),
        image_width: 40,
        image_height: 30,
        scale_x: 0.5,
        scale_y: 0.5,
        offset_x: 0.0,
        offset_y: 3.0,
    };
    let k = [[50.0, 0.0, 9.75], [0.0, 40.0, 10.25], [0.0, 0.0, 1.0]];
    let (w, h) = (20, 21);
    let depth: Vec<f32> = (0..w * h)
        .map(|i| 1.0 + (i / w) as f32 + 0.01 * (i % w) as f32)
        .collect();
    let g = Geometry::from_depth(vec![view], w, h, depth, None, vec![identity(k)]);
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m");
    let sum = write_colmap(&model, &g, &ColmapExport::default()).unwrap();
    assert_eq!(sum.depth_map_sizes, vec![[20, 15]]);

    // fx = 50 / 0.5 = 100, fy = 40 / 0.5 = 80; cx = (9.75 + 0.5 - 0) / 0.5 = 20.5,
    // cy = (10.25 + 0.5 - 3) / 0.5 = 15.5: COLMAP's centre of image pixel (20, 15), which
    // the padded grid puts at (9.75, 10.25).
    let cams = std::fs::read_to_string(model.join("cameras.txt")).unwrap();
    assert_eq!(
        cams.lines().last(),
        Some("1 PINHOLE 40 30 100 80 20.5 15.5")
    );
    let images = std::fs::read_to_string(model.join("images.txt")).unwrap();
    let data: Vec<&str> = images.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(data, ["1 1 0 0 0 0 0 0 1 v.png", ""]);

    // The depth map covers the image only: its row r is grid row r + 3.
    let back = colmap::read(&model, &dir.path().join("stereo/depth_maps")).unwrap();
    assert_eq!((back.width, back.height), (20, 15));
    assert_eq!(
        back.cameras[0].intrinsic,
        [[50.0, 0.0, 9.75], [0.0, 40.0, 7.25], [0.0, 0.0, 1.0]]
    );
    for r in 0..15 {
        for c in 0..20 {
            assert_eq!(back.depth[r * 20 + c], g.depth[(r + 3) * 20 + c]);
        }
    }
    // The same world point at (5, 0) there and (5, 3) here: depth 4.05.
    let p = &back.world_points[5 * 3..5 * 3 + 3];
    let i = 3 * 20 + 5;
    let q = &g.world_points[i * 3..i * 3 + 3];
    assert!(
        p.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-6),
        "{p:?} {q:?}"
    );
}

#[test]
fn ply_header_count_and_first_vertex() {
    // 2x2 grid over a 4x4 image; identity pose; depth 2; confidence 1, 2, 3, 4.
    let k = [[2.0, 0.0, 0.5], [0.0, 2.0, 0.5], [0.0, 0.0, 1.0]];
    let view = ViewGrid::whole_image("p", 4, 4, 2, 2);
    let g = Geometry::from_depth(
        vec![view],
        2,
        2,
        vec![2.0; 4],
        Some(vec![1.0, 2.0, 3.0, 4.0]),
        vec![identity(k)],
    );
    let grid_colors = [Map {
        width: 2,
        height: 2,
        channels: 3,
        data: vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.2, 0.2, 0.2].into(),
    }];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("points.ply");
    let opts = PlyExport {
        colors: Colors::Grid(&grid_colors),
        ..PlyExport::default()
    };
    // quantile(1, 2, 3, 4; 0.35) = 1 + 0.35 * 3 = 2.05: pixels 2 and 3 are kept.
    assert_eq!(write_ply(&path, &g, &opts).unwrap(), 2);
    let bytes = std::fs::read(&path).unwrap();
    let header = "ply\nformat binary_little_endian 1.0\ncomment written by geoid\n\
                  element vertex 2\nproperty float x\nproperty float y\nproperty float z\n\
                  property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
    assert_eq!(&bytes[..header.len()], header.as_bytes());
    assert_eq!(bytes.len(), header.len() + 2 * 15);
    // Pixel (0, 1) at depth 2: ((0 - 0.5) / 2 * 2, (1 - 0.5) / 2 * 2, 2) = (-0.5, 0.5, 2);
    // colour (1, 0.5, 0) -> (255, 128, 0) (127.5 rounds up).
    let v = &bytes[header.len()..header.len() + 15];
    let f = |i: usize| f32::from_le_bytes(v[i * 4..i * 4 + 4].try_into().unwrap());
    assert_eq!((f(0), f(1), f(2)), (-0.5, 0.5, 2.0));
    assert_eq!(&v[12..], &[255, 128, 0]);

    // Colours from the 4x4 image, grey: grid (0, 1) is image (0.5, 2.5), bilinear of
    // 0.1 col + 0.2 row = 0.05 + 0.5 = 0.55 -> round(140.25) = 140.
    let image_colors = [Map {
        width: 4,
        height: 4,
        channels: 1,
        data: (0..16)
            .map(|i| 0.1 * (i % 4) as f32 + 0.2 * (i / 4) as f32)
            .collect(),
    }];
    let opts = PlyExport {
        colors: Colors::Image(&image_colors),
        max_points: 1,
        ..PlyExport::default()
    };
    assert_eq!(write_ply(&path, &g, &opts).unwrap(), 1);
    let bytes = std::fs::read(&path).unwrap();
    let header = header.replace("vertex 2", "vertex 1");
    assert_eq!(bytes.len(), header.len() + 15);
    // With one of two kept, the stride keeps the second: pixel (1, 1), (0.5, 0.5, 2),
    // image (2.5, 2.5) -> 0.25 + 0.5 = 0.75 -> round(191.25) = 191.
    let v = &bytes[header.len()..];
    let f = |i: usize| f32::from_le_bytes(v[i * 4..i * 4 + 4].try_into().unwrap());
    assert_eq!((f(0), f(1), f(2)), (0.5, 0.5, 2.0));
    assert_eq!(&v[12..], &[191, 191, 191]);

    // A colour map of the wrong size names the view.
    let opts = PlyExport {
        colors: Colors::Image(&grid_colors),
        ..PlyExport::default()
    };
    let err = write_ply(&path, &g, &opts).unwrap_err().to_string();
    assert!(err.contains("view `p`") && err.contains("4x4"), "{err}");
}

/// One view of 4x3 pixels with confidence 1..=12; pixel 6 (confidence 7) has no point and
/// pixel 11 has a NaN confidence.
fn hand_confidences(offset_x: f64, image_width: u32) -> Geometry {
    let (w, h) = (4, 3);
    let mut world_points: Vec<f32> = (0..w * h).flat_map(|i| [i as f32, 0.0, 1.0]).collect();
    world_points[6 * 3] = f32::NAN;
    let mut conf: Vec<f32> = (1..=12).map(|c| c as f32).collect();
    conf[11] = f32::NAN;
    let k = [[4.0, 0.0, 1.5], [0.0, 4.0, 1.0], [0.0, 0.0, 1.0]];
    Geometry {
        views: vec![ViewGrid {
            name: "c".into(),
            image_width,
            image_height: 3,
            scale_x: 1.0,
            scale_y: 1.0,
            offset_x,
            offset_y: 0.0,
        }],
        width: w,
        height: h,
        world_points: world_points.into(),
        world_points_conf: conf.clone().into(),
        depth: vec![1.0; w * h].into(),
        depth_conf: conf.into(),
        cameras: vec![identity(k)],
    }
}

#[test]
fn quantile_and_cap_keep_the_hand_counted_points() {
    let g = hand_confidences(0.0, 4);
    let conf_of = |s: &Selected| -> Vec<f32> {
        s.pos.iter().map(|p| p[0] + 1.0).collect() // point x = pixel = confidence - 1
    };
    // Candidates 1..=11 without 7: np.quantile(.., 0.35) at 0.35 * 9 = 3.15 -> 4.15.
    let s = select_points(&g, &PointOptions::default()).unwrap();
    assert!((s.threshold - 4.15).abs() < 1e-6, "{}", s.threshold);
    assert_eq!(s.confident, 6);
    assert_eq!(conf_of(&s), [5.0, 6.0, 8.0, 9.0, 10.0, 11.0]);
    // At most 4: the even stride keeps candidates 1, 2, 4, 5 of 0..6.
    let opts = PointOptions {
        max_points: 4,
        ..PointOptions::default()
    };
    let s = select_points(&g, &opts).unwrap();
    assert_eq!((s.confident, s.pos.len()), (6, 4));
    assert_eq!(conf_of(&s), [6.0, 8.0, 10.0, 11.0]);
    assert!(s.rgb.iter().all(|c| *c == [128; 3]));
    // Quantile 0 keeps every candidate, 1 only the most confident.
    let at = |q: f64| {
        let opts = PointOptions {
            conf_quantile: q,
            ..PointOptions::default()
        };
        select_points(&g, &opts).unwrap().pos.len()
    };
    assert_eq!((at(0.0), at(1.0)), (10, 1));
    assert!(select_points(
        &g,
        &PointOptions {
            conf_quantile: 1.5,
            ..PointOptions::default()
        }
    )
    .is_err());

    // Column 0 on padding (a 3-wide image shifted by one grid pixel): candidates 2, 3, 4,
    // 6, 8, 10, 11; at 0.35 * 6 = 2.1 -> 4.2; kept 6, 8, 10, 11.
    let g = hand_confidences(1.0, 3);
    let s = select_points(&g, &PointOptions::default()).unwrap();
    assert!((s.threshold - 4.2).abs() < 1e-6, "{}", s.threshold);
    assert_eq!(conf_of(&s), [6.0, 8.0, 10.0, 11.0]);
}

#[test]
fn stride_keeps_exactly_k_evenly() {
    for (n, k) in [(10, 3), (7, 7), (1_000_003, 200_000), (5, 0), (1, 1)] {
        let kept: Vec<usize> = (0..n).filter(|&c| keep(c, k, n)).collect();
        assert_eq!(kept.len(), k, "n = {n}, k = {k}");
        if k > 1 {
            let gaps: Vec<usize> = kept.windows(2).map(|w| w[1] - w[0]).collect();
            let (lo, hi) = (n / k, n.div_ceil(k));
            assert!(gaps.iter().all(|&g| g == lo || g == hi), "n = {n}, k = {k}");
        }
    }
}

/// The rotation of a unit quaternion, as COLMAP (and the reader) build it.
fn rotation_of(q: [f64; 4]) -> [[f64; 3]; 3] {
    crate::geometry::colmap::rotation(q).expect("a unit quaternion")
}

#[test]
fn quaternions_round_trip_through_every_branch() {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    // 90 degrees about z: (h, 0, 0, h), as in the reader's tests.
    let q = quaternion(&[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).unwrap();
    assert!(max_diff(&q, &[h, 0.0, 0.0, h]) < 1e-15, "{q:?}");
    let mut rs = vec![
        [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]], // 180 about x
        [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]], // 180 about y
        [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]], // 180 about z
        [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],   // 120 about (1,1,1)
    ];
    rs.extend(tiny().cameras.iter().map(|c| {
        let e = c.extrinsic;
        std::array::from_fn(|i| [e[i][0], e[i][1], e[i][2]])
    }));
    for r in &rs {
        let q = quaternion(r).unwrap();
        assert!(q[0] >= 0.0 && (q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
        let back = rotation_of(q);
        assert!(
            max_diff(back.iter().flatten(), r.iter().flatten()) < 1e-12,
            "{r:?}"
        );
    }
    // A reflection and a scaled matrix are not rotations.
    assert!(quaternion(&[[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).is_none());
    assert!(quaternion(&[[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]]).is_none());
}

#[test]
fn bad_inputs_are_refused_naming_the_view_or_file() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("sparse");
    let opts = ColmapExport::default();

    let mut g = tiny();
    g.cameras[1].extrinsic[0][3] = f64::NAN;
    let err = write_colmap(&model, &g, &opts).unwrap_err().to_string();
    assert!(
        err.contains("`img_001`") && err.contains("non-finite"),
        "{err}"
    );
    let err = write_ply(&dir.path().join("p.ply"), &g, &PlyExport::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("`img_001`"), "{err}");
    // Nothing was written.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);

    let mut g = tiny();
    g.cameras[2].intrinsic[0][1] = 0.5;
    let err = write_colmap(&model, &g, &opts).unwrap_err().to_string();
    assert!(err.contains("`img_002`") && err.contains("skew"), "{err}");

    let mut g = tiny();
    g.cameras[0].extrinsic[0][0] *= 1.1;
    let err = write_colmap(&model, &g, &opts).unwrap_err().to_string();
    assert!(
        err.contains("`img_000`") && err.contains("not a rotation"),
        "{err}"
    );

    let g = tiny();
    let names = ["a.png".to_string(), "b c.png".into(), "d.png".into()];
    let bad = ColmapExport {
        image_names: Some(&names),
        ..ColmapExport::default()
    };
    let err = write_colmap(&model, &g, &bad).unwrap_err().to_string();
    assert!(
        err.contains("\"b c.png\"") && err.contains("whitespace"),
        "{err}"
    );
    let names = ["a.png".to_string(), "../b.png".into(), "d.png".into()];
    let bad = ColmapExport {
        image_names: Some(&names),
        ..ColmapExport::default()
    };
    let err = write_colmap(&model, &g, &bad).unwrap_err().to_string();
    assert!(err.contains("\"../b.png\"") && err.contains(".."), "{err}");

    let empty = Geometry {
        views: vec![],
        width: 0,
        height: 0,
        world_points: vec![].into(),
        world_points_conf: vec![].into(),
        depth: vec![].into(),
        depth_conf: vec![].into(),
        cameras: vec![],
    };
    let err = write_colmap(&model, &empty, &opts).unwrap_err().to_string();
    assert!(err.contains("empty"), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);

    // A model folder that cannot be created (under a regular file) names it.
    let file = dir.path().join("file.txt");
    std::fs::write(&file, b"x").unwrap();
    let under = file.join("sparse");
    let err = write_colmap(&under, &g, &opts).unwrap_err();
    assert!(matches!(err, Error::Io { .. }), "{err}");
    assert!(
        err.to_string().contains(&under.display().to_string()),
        "{err}"
    );
    let err = write_ply(&under.join("p.ply"), &g, &PlyExport::default()).unwrap_err();
    assert!(err.to_string().contains("file.txt"), "{err}");
}

#[test]
fn custom_names_and_depth_folder() {
    let g = tiny();
    let dir = tempfile::tempdir().unwrap();
    let names = [
        "x/img_000.jpg".to_string(),
        "img_001.jpg".into(),
        "z.jpg".into(),
    ];
    let depth_dir = dir.path().join("dm");
    let opts = ColmapExport {
        image_names: Some(&names),
        depth_dir: Some(depth_dir.clone()),
        points: PointOptions {
            max_points: 10,
            ..PointOptions::default()
        },
        ..ColmapExport::default()
    };
    let sum = write_colmap(dir.path(), &g, &opts).unwrap();
    assert_eq!(sum.points, 10);
    assert!(depth_dir.join("x/img_000.jpg.geometric.bin").is_file());
    let back = colmap::read(dir.path(), &depth_dir).unwrap();
    // Read back ordered by image name and named by stem.
    let got: Vec<&str> = back.views.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(got, ["img_001", "img_000", "z"]);
    assert_eq!(back.depth[..24 * 18], g.depth[24 * 18..2 * 24 * 18]);

    // Without depth maps, only the model.
    let other = dir.path().join("m2");
    let opts = ColmapExport {
        depth_maps: false,
        ..ColmapExport::default()
    };
    let sum = write_colmap(&other, &g, &opts).unwrap();
    assert!(sum.depth_dir.is_none() && sum.depth_map_sizes.is_empty());
    assert!(!dir.path().join("stereo").exists());
}
