//! `geoid geometry`, `geoid export` and `geoid run` with VGGT, on the tiny random VGGT of
//! geoid-models' fixtures fed with its own oracle images (saved as 16-bit PNGs, so the outputs
//! match the oracle up to that quantisation).

mod common;

use std::path::{Path, PathBuf};

use common::{err, ok, strs, tiny_model};
use geoid_core::geometry::file;
use geoid_core::io::image::{write_png, PngBits};
use geoid_core::io::safetensors::SafetensorsFile;
use geoid_core::map::Map;

fn vggt_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../geoid-models/tests/fixtures/vggt-tiny")
}

/// The oracle's case `a` (3 frames of 98 x 70) as PNGs in `dir`/images; returns its depth.
fn images(dir: &Path) -> (PathBuf, Vec<f32>) {
    let mut io = SafetensorsFile::open(&vggt_fixture().join("io.safetensors")).unwrap();
    let (shape, data) = io.read_f32("a.images").unwrap();
    let (s, h, w) = (shape[0], shape[2], shape[3]);
    let out = dir.join("images");
    for i in 0..s {
        let mut px = Vec::with_capacity(h * w * 3);
        for p in 0..h * w {
            for c in 0..3 {
                px.push(data[((i * 3 + c) * h * w) + p]);
            }
        }
        let map = Map {
            width: w,
            height: h,
            channels: 3,
            data: px.into(),
        };
        write_png(
            &out.join(format!("f{i}.png")),
            &map,
            PngBits::Sixteen,
            false,
        )
        .unwrap();
    }
    (out, io.read_f32("a.depth").unwrap().1)
}

fn vggt_args(f: &Path) -> Vec<String> {
    [
        "--vggt-config",
        f.join("config.json").to_str().unwrap(),
        "--mode",
        "crop",
        "--width",
        "98",
        "--device",
        "cpu",
    ]
    .map(String::from)
    .to_vec()
}

#[test]
fn geometry_then_exports() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (imgs, depth) = images(d);
    let f = vggt_fixture();
    let out = d.join("geometry.safetensors");
    let mut args: Vec<String> = [
        "geometry",
        imgs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--weights",
    ]
    .map(String::from)
    .to_vec();
    args.push(f.join("weights.safetensors").to_str().unwrap().into());
    args.extend(vggt_args(&f));
    ok(&strs(&args));
    let g = file::read(&out).unwrap();
    assert_eq!((g.num_views(), g.width, g.height), (3, 98, 70));
    assert_eq!(g.views[1].name, "f1");
    assert_eq!((g.views[0].scale_x, g.views[0].offset_y), (1.0, 0.0));
    let scale = depth.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let e = g
        .depth
        .iter()
        .zip(&depth)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!("depth through 16-bit PNGs: max abs error {e:.2e} (scale {scale})");
    assert!(e < 1e-3 * scale, "{e}");

    let model = d.join("colmap").join("sparse");
    let g_path = out.to_str().unwrap();
    ok(&[
        "export",
        "colmap",
        "--geometry",
        g_path,
        "--out",
        model.to_str().unwrap(),
        "--images",
        imgs.to_str().unwrap(),
    ]);
    let cams = std::fs::read_to_string(model.join("cameras.txt")).unwrap();
    assert_eq!(
        cams.lines().filter(|l| l.contains("PINHOLE 98 70")).count(),
        3,
        "{cams}"
    );
    let imgs_txt = std::fs::read_to_string(model.join("images.txt")).unwrap();
    assert!(imgs_txt.contains("f2.png"), "{imgs_txt}");
    assert!(d.join("colmap/stereo/depth_maps").is_dir());
    // The COLMAP export is itself a geometry input.
    let again =
        geoid_core::geometry::colmap::read(&model, &d.join("colmap/stereo/depth_maps")).unwrap();
    assert_eq!(again.num_views(), 3);

    let ply = d.join("points.ply");
    ok(&[
        "export",
        "ply",
        "--geometry",
        g_path,
        "--out",
        ply.to_str().unwrap(),
        "--max-points",
        "500",
    ]);
    let bytes = std::fs::read(&ply).unwrap();
    let header = String::from_utf8_lossy(&bytes[..200.min(bytes.len())]).into_owned();
    assert!(
        header.starts_with("ply\nformat binary_little_endian 1.0\n"),
        "{header}"
    );
    assert!(header.contains("\nelement vertex 500\n"), "{header}");

    let msg = err(&[
        "geometry",
        imgs.to_str().unwrap(),
        "--out",
        d.join("g.txt").to_str().unwrap(),
    ]);
    assert!(msg.contains(".safetensors"), "{msg}");
}

#[test]
fn run_without_geometry_runs_vggt_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (imgs, _) = images(d);
    let model = tiny_model(d);
    let f = vggt_fixture();
    let out = d.join("run");
    let mut args: Vec<String> = [
        "-q",
        "run",
        imgs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--weights",
        model.to_str().unwrap(),
        "--resolution",
        "32",
        "--steps",
        "2",
        "--vggt-weights",
    ]
    .map(String::from)
    .to_vec();
    args.push(f.join("weights.safetensors").to_str().unwrap().into());
    args.extend(vggt_args(&f));
    ok(&strs(&args));
    for p in [
        "geometry.safetensors",
        "consensus.safetensors",
        "guided/predictions.safetensors",
        "summary.json",
    ] {
        assert!(out.join(p).is_file(), "{p} missing");
    }
    assert_eq!(
        file::read(&out.join("geometry.safetensors"))
            .unwrap()
            .num_views(),
        3
    );
    ok(&strs(&args));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        s["skipped"],
        serde_json::json!(["geometry", "unguided", "consensus", "guided"])
    );
}
