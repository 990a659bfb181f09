//! `geoid export matspray|nerfstudio|gltf` end to end on three views of the rendered tabletop
//! scene (true geometry, true maps): the trees they write, read back and compared with the
//! scene's own cameras and maps.

mod common;

use std::path::Path;

use common::{copy_dir, err, ok, strs, tabletop_subset};
use geoid_core::geometry::colmap;
use geoid_core::io::image::{linear_to_srgb, read_image};
use geoid_core::predictions::folder;

/// The scene's cameras.json.
fn cameras(scene: &Path) -> serde_json::Map<String, serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(scene.join("cameras.json")).unwrap()).unwrap()
}

/// `export KIND --FLAG VALUE ...`.
fn export(kind: &str, pairs: &[(&str, &str)]) -> Vec<String> {
    let mut v = vec!["export".to_string(), kind.to_string()];
    for (flag, value) in pairs {
        v.push(format!("--{flag}"));
        v.push(value.to_string());
    }
    v
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn matspray_scene_reads_back_as_the_scene_cameras_and_maps() {
    let dir = tempfile::tempdir().unwrap();
    let scene = tabletop_subset(dir.path(), 3);
    let out = dir.path().join("ms");
    let s = scene.to_str().unwrap();
    let (gt, images) = (format!("{s}/gt"), format!("{s}/images"));
    let pairs = [("geometry", s), ("predictions", &gt), ("images", &images)];
    let args = export(
        "matspray",
        &[&pairs[..], &[("out", out.to_str().unwrap())]].concat(),
    );
    ok(&strs(&args));
    let cams = cameras(&scene);
    let names: Vec<&String> = cams.keys().collect();
    assert_eq!(
        files(&out.join("sparse/0")),
        [
            "cameras.bin",
            "cameras.txt",
            "images.bin",
            "images.txt",
            "points3D.bin",
            "points3D.txt"
        ]
    );
    let mut pngs: Vec<String> = names.iter().map(|n| format!("{n}.png")).collect();
    pngs.sort();
    assert_eq!(files(&out.join("images")), pngs);

    // The binary model (read first) has the scene's cameras: COLMAP's cx is K's + 0.5, and the
    // reader takes it back off.
    let back = colmap::read(&out.join("sparse/0"), &out.join("stereo/depth_maps")).unwrap();
    for (v, cam) in back.views.iter().zip(&back.cameras) {
        let c = &cams[&v.name];
        let k: Vec<f64> = c["K"].as_array().unwrap()[0]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!((v.image_width, v.image_height), (384, 288));
        assert!(
            (cam.intrinsic[0][0] - k[0]).abs() < 1e-9,
            "{:?}",
            cam.intrinsic
        );
        assert!(
            (cam.intrinsic[0][2] - k[2]).abs() < 1e-9,
            "{:?}",
            cam.intrinsic
        );
        let e = c["extrinsic"].as_array().unwrap();
        for (i, row) in e.iter().enumerate() {
            for (j, x) in row.as_array().unwrap().iter().enumerate() {
                let d = (cam.extrinsic[i][j] - x.as_f64().unwrap()).abs();
                assert!(d < 1e-6, "{} [{i}][{j}] off by {d}", v.name);
            }
        }
    }

    // The maps: MatSpray's names, on the photo, base colour sRGB-encoded, data linear.
    let truth = folder::read(&scene.join("gt")).unwrap();
    let n = names[0];
    let base = read_image(&out.join(format!("train/geoid_baseColor/{n}_basecolor.png"))).unwrap();
    let rough = read_image(&out.join(format!("train/geoid_roughness/{n}_roughness.png"))).unwrap();
    assert!(out
        .join(format!("train/geoid_metallic/{n}_metallic.png"))
        .is_file());
    let k = truth.views.iter().position(|v| &v.name == n).unwrap();
    let (ta, tr) = (
        &truth.maps[0].as_ref().unwrap()[k],
        &truth.maps[1].as_ref().unwrap()[k],
    );
    assert_eq!((base.width, base.height, base.channels), (384, 288, 3));
    let worst = |a: &[f32], b: &[f32], f: &dyn Fn(f32) -> f32| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - f(y.clamp(0.0, 1.0))).abs())
            .fold(0.0f32, f32::max)
    };
    assert!(worst(&base.data, &ta.data, &linear_to_srgb) <= 0.5 / 255.0 + 1e-5);
    assert!(worst(&rough.data, &tr.data, &|v| v) <= 0.5 / 255.0 + 1e-5);

    // A second export over the first is fine; an output inside an input is refused.
    ok(&strs(&args));
    let inside = format!("{s}/export");
    let e = err(&strs(&export(
        "matspray",
        &[&pairs[..], &[("out", &inside)]].concat(),
    )));
    assert!(e.contains("overwrite an input"), "{e}");
    assert!(!scene.join("export").exists());
}

#[test]
fn nerfstudio_and_gltf_from_a_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    let scene = tabletop_subset(dir.path(), 3);
    // A stand-in for a `geoid run` folder: the true maps as its guided/ predictions.
    let run = dir.path().join("run");
    copy_dir(&scene.join("gt"), &run.join("guided"));
    let s = scene.to_str().unwrap();
    let images = format!("{s}/images");
    let ns = dir.path().join("ns");
    let r = run.to_str().unwrap();
    let pairs = [("run", r), ("geometry", s), ("images", &images)];
    ok(&strs(&export(
        "nerfstudio",
        &[&pairs[..], &[("out", ns.to_str().unwrap())]].concat(),
    )));
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ns.join("transforms.json")).unwrap())
            .unwrap();
    let frames = t["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    let cams = cameras(&scene);
    for f in frames {
        let name = Path::new(f["file_path"].as_str().unwrap())
            .file_stem()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let k = &cams[&name]["K"];
        assert_eq!(f["fl_x"], k[0][0]);
        assert_eq!(f["cx"].as_f64().unwrap(), k[0][2].as_f64().unwrap() + 0.5);
        for key in ["depth", "albedo", "roughness", "metallic"] {
            let file = f[format!("{key}_file_path")].as_str().unwrap();
            assert_eq!(file, format!("{key}/{name}.png"));
            assert!(ns.join(file).is_file(), "{file}");
        }
    }

    let gl = dir.path().join("gltf");
    let g = gl.to_str().unwrap();
    ok(&strs(&export(
        "gltf",
        &[("run", r), ("out", g), ("bits", "16")],
    )));
    let name = cams.keys().next().unwrap();
    let orm = read_image(&gl.join(format!("{name}_orm.png"))).unwrap();
    assert_eq!((orm.width, orm.height, orm.channels), (384, 288, 3));
    assert!(orm.data.chunks(3).all(|p| p[0] == 1.0));
    assert!(gl.join(format!("{name}_baseColor.png")).is_file());

    // Without --run, the maps and cameras must be named.
    let e = err(&strs(&export("gltf", &[("out", g)])));
    assert!(
        e.contains("--run OUT") && e.contains("--predictions"),
        "{e}"
    );
    let h = ok(&["export", "matspray", "--help"]);
    assert!(
        h.contains("--base_color_folder") && h.contains("--split"),
        "{h}"
    );
}
