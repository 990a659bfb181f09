//! Phase 1 around the VGGT port: the reference loader's pre-processing (grid sizes, padding,
//! cropping and the grid-to-image maps it records) and the geometry file written from the tiny
//! model, which must hold the model's outputs and read back identically.

mod common;

use std::path::Path;

use common::{tiny_vggt_config as tiny_config, vggt_fixture as fixture};

use geoid_core::geometry::{file, Geometry};
use geoid_core::grid::ViewGrid;
use geoid_core::io::image::{write_png, PngBits};
use geoid_core::map::Map;
use geoid_models::device::Precision;
use geoid_models::pipelines::vggt::{preprocess, Mode, VggtGeometry};
use geoid_models::predict::InputImage;
use tch::{Device, Kind, Tensor};

/// A flat mid-grey image of `w` x `h` saved as a 16-bit PNG.
fn grey(dir: &Path, name: &str, w: usize, h: usize) -> InputImage {
    let path = dir.join(format!("{name}.png"));
    write_png(&path, &Map::filled(w, h, 3, 0.5), PngBits::Sixteen, false).unwrap();
    InputImage {
        name: name.into(),
        path,
    }
}

fn at(t: &Tensor, c: i64, y: i64, x: i64) -> f64 {
    f64::try_from(t.get(0).get(c).get(y).get(x)).unwrap()
}

#[test]
fn pad_mode_keeps_the_whole_image_on_a_white_square() {
    let dir = tempfile::tempdir().unwrap();
    let img = grey(dir.path(), "a", 98, 70);
    // 98 x 70 at 112: width 112, height round(70 * 112 / 98 / 14) * 14 = 84, padded 14 above
    // and below.
    let (t, views) = preprocess(&[img], Mode::Pad, 112, 14).unwrap();
    assert_eq!(t.size(), [1, 3, 112, 112]);
    let v = &views[0];
    assert_eq!((v.image_width, v.image_height), (98, 70));
    assert!((v.scale_x - 112.0 / 98.0).abs() < 1e-12 && (v.scale_y - 84.0 / 70.0).abs() < 1e-12);
    assert_eq!((v.offset_x, v.offset_y), (0.0, 14.0));
    assert_eq!(at(&t, 0, 0, 50), 1.0);
    assert_eq!(at(&t, 1, 111, 50), 1.0);
    assert!((at(&t, 2, 56, 56) - 0.5).abs() < 1e-4);
    // The image centre lands on the grid centre through the recorded map.
    let (u, vv) = v.from_image(48.5, 34.5);
    assert!(
        (u - 55.5).abs() < 1e-9 && (vv - 55.5).abs() < 1e-9,
        "{u} {vv}"
    );
}

#[test]
fn crop_mode_centre_crops_tall_images_and_pads_mixed_heights() {
    let dir = tempfile::tempdir().unwrap();
    // Portrait 70 x 98 at 56: height round(98 * 0.8 / 14) * 14 = 84, cropped to 56 (14 off the
    // top); landscape 98 x 70: height 42, padded to 56 (7 above) to share the batch.
    let tall = grey(dir.path(), "tall", 70, 98);
    let wide = grey(dir.path(), "wide", 98, 70);
    let (t, views) = preprocess(&[tall, wide], Mode::Crop, 56, 14).unwrap();
    assert_eq!(t.size(), [2, 3, 56, 56]);
    assert_eq!((views[0].offset_x, views[0].offset_y), (0.0, -14.0));
    assert!((views[0].scale_y - 84.0 / 98.0).abs() < 1e-12);
    assert_eq!((views[1].offset_x, views[1].offset_y), (0.0, 7.0));
    assert_eq!(f64::try_from(t.get(1).get(0).get(0).get(0)).unwrap(), 1.0);
    assert!(preprocess(&[grey(dir.path(), "x", 10, 10)], Mode::Crop, 50, 14).is_err());
}

/// The tiny model at `precision` on the oracle's case a, and the oracle.
fn tiny_case_a(precision: Precision) -> (Geometry, std::collections::HashMap<String, Tensor>) {
    let o: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(fixture().join("io.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    let images = &o["a.images"];
    let s = images.size();
    let file = fixture().join("weights.safetensors");
    let model = VggtGeometry::load(&file, &tiny_config(), Device::Cpu, precision).unwrap();
    let views: Vec<ViewGrid> = (0..s[0])
        .map(|i| {
            let (w, h) = (s[3] as u32, s[2] as u32);
            ViewGrid::whole_image(format!("f{i}"), w, h, w as usize, h as usize)
        })
        .collect();
    (model.geometry(images, views).unwrap(), o)
}

#[test]
fn geometry_from_the_tiny_model_holds_its_outputs_and_reads_back_identically() {
    let (g, o) = tiny_case_a(Precision::F32);
    let flat = |t: &Tensor| Vec::<f32>::try_from(t.to_kind(Kind::Float).flatten(0, -1)).unwrap();
    // Against the reference: the network bound of `vggt.rs` (256 u of each tensor's range, a
    // random walk of the kernels' rounding differences through the tiny model's ~40 matmuls).
    let range_ulps = |a: &[f32], b: &[f32]| {
        let err = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        let scale = b.iter().map(|y| y.abs()).fold(0.0f32, f32::max);
        err as f64 / (common::U * scale as f64)
    };
    for (name, got) in [
        ("depth", &g.depth),
        ("world_points", &g.world_points),
        ("world_points_conf", &g.world_points_conf),
    ] {
        let e = range_ulps(got, &flat(&o[&format!("a.{name}")]));
        eprintln!("{name}: {e:.1} u of the range");
        assert!(e <= 256.0, "{name}: {e:.1} u of the range");
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("geometry.safetensors");
    file::write(&path, &g).unwrap();
    let back = file::read(&path).unwrap();
    assert_eq!(back.views, g.views);
    assert_eq!((back.width, back.height), (g.width, g.height));
    assert_eq!(back.depth, g.depth);
    assert_eq!(back.depth_conf, g.depth_conf);
    assert_eq!(back.world_points, g.world_points);
    assert_eq!(back.world_points_conf, g.world_points_conf);
    for (a, b) in back.cameras.iter().zip(&g.cameras) {
        assert_eq!(a.extrinsic_f32(), b.extrinsic_f32());
        assert_eq!(a.intrinsic_f32(), b.intrinsic_f32());
    }
}

#[test]
fn bf16_autocast_stays_close_to_the_f32_reference() {
    let (g, o) = tiny_case_a(Precision::Bf16);
    let rel = |a: &[f32], key: &str| {
        let b = Vec::<f32>::try_from(o[key].to_kind(Kind::Float).flatten(0, -1)).unwrap();
        let range = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let err = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        err / range
    };
    let (depth, points) = (
        rel(&g.depth, "a.depth"),
        rel(&g.world_points, "a.world_points"),
    );
    eprintln!(
        "bf16 autocast: depth max error {depth:.2e}, world points {points:.2e} of their range"
    );
    // bf16 keeps 8 bits of mantissa (relative step 2^-8 = 3.9e-3): the outputs move by a few
    // of those steps, and not at all would mean the low precision never ran.
    assert!(depth > 1e-5 && depth < 5e-2, "depth {depth}");
    assert!(points > 1e-5 && points < 5e-2, "points {points}");
}
