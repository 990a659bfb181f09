//! Parity of the VGGT port with the reference (facebookresearch/vggt at 44b3afb, torch 2.11,
//! float32 on CPU, autocast off) on the tiny random model of `fixtures/vggt-tiny` (its README
//! says how it was made): every intermediate the fixture records, for both cases (3 frames of
//! 70 x 98 and 2 frames of 56 x 56, so the antialiased bicubic position-embedding resize runs).
//! Loading goes through the strict loader, and the full-size VGGT-1B config must build exactly
//! the tensors of the real checkpoint (without the track head).
//!
//! Bounds. The port runs the reference's libtorch ops in the reference's order, so what differs
//! is only how libtorch's kernels round: the AVX-512, AVX2 and default kernels sum matmuls,
//! convolutions and softmaxes in different orders, and the fixture was made on one of them.
//! Two summation orders of a dot product of K terms differ by ~sqrt(K) u of its scale
//! (u = 2^-24; rounding errors of random sign add as a random walk, the worst case being K u).
//! LayerNorms and softmaxes keep values O(1), so the differences of successive layers add
//! rather than multiply, again as a random walk: the tiny model has K <= 256 and about 40
//! matmuls from the image to a head output, so sqrt(40) x sqrt(256) u ~ 100 u of a tensor's
//! range, and [`NET_ULPS`] allows 2.5 times that. Two tensors get bounds of their own, derived
//! below: the intrinsics (through tan of the field of view) and the points unprojected from
//! depth (depth x ray: a relative error per point). Measured worst over AVX2 and the default
//! kernels (`--nocapture` prints every figure): 46 u of the range for the network outputs,
//! 37 u for the intrinsics, 33 u per pixel for depth, 148 u per point for the points from
//! depth, 2.7 u for the unprojection alone.

mod common;

use std::collections::{BTreeMap, HashMap};

use common::{
    assert_range_ulps, range_ulps, tiny_vggt_config as tiny_config, vggt_fixture as fixture, U,
};

use geoid_models::models::vggt::geometry::unproject_depth_map_to_point_map;
use geoid_models::models::vggt::{Vggt, VggtConfig};
use geoid_models::weights;
use tch::{nn::VarStore, Device, Kind, Tensor};

/// The bound of every network output, in ulps of the tensor's range (module docs).
const NET_ULPS: f64 = 256.0;

/// The intrinsics are f = (H/2) / tan(fov/2) of the pose encoding's fov: a relative change
/// e of the fov changes f by e x (fov/2) / (sin(fov/2) cos(fov/2)) relative, a factor under 2
/// for any fov below 90 degrees; with fx and fy the largest entries of K, twice the pose
/// encoding's bound covers them.
const INTRINSIC_ULPS: f64 = 2.0 * NET_ULPS;

/// Points from depth: p = d K^-1 (u, v, 1) turned into the world frame. A relative error e_d
/// of a pixel's depth moves its point by e_d |p|, and the cameras (within NET_ULPS of their
/// range) turn and scale the ray by about as much again; so the error per point, relative to
/// the point's own norm, is within the depth's per-pixel relative bound plus the cameras'.
const POINT_REL_ULPS: f64 = DEPTH_REL_ULPS + 2.0 * NET_ULPS;

/// Depth relative to each pixel's own depth: depth = exp(x) of the head output x, so an error
/// of x within NET_ULPS of its range (|x| <= ln 14 < 3 here) is a relative depth error of the
/// same absolute size, exp's rounding adding a u.
const DEPTH_REL_ULPS: f64 = 3.0 * NET_ULPS;

/// The unprojection alone, from the oracle's own depth and cameras: the reference does it in
/// f64 and rounds to f32 once, the port likewise, so they agree to a few roundings per point.
const UNPROJECT_REL_ULPS: f64 = 8.0;

/// max_i |a_i - b_i| / |b_i| over the points (the last axis is x, y, z) or pixels, in u.
fn per_item_rel_ulps(a: &Tensor, b: &Tensor, last_axis_is_vector: bool) -> f64 {
    let (a, b) = (a.to_kind(Kind::Double), b.to_kind(Kind::Double));
    let (err, norm) = if last_axis_is_vector {
        (
            (&a - &b)
                .square()
                .sum_dim_intlist(-1, false, Kind::Double)
                .sqrt(),
            b.square().sum_dim_intlist(-1, false, Kind::Double).sqrt(),
        )
    } else {
        ((&a - &b).abs(), b.abs())
    };
    f64::try_from((err / norm.clamp_min(1e-30)).max()).unwrap() / U
}

fn tiny_model() -> (VarStore, Vggt) {
    let vs = VarStore::new(Device::Cpu);
    let model = Vggt::new(vs.root(), &tiny_config()).unwrap();
    weights::load(&vs, &fixture().join("weights.safetensors"), &[]).unwrap();
    (vs, model)
}

fn oracle() -> HashMap<String, Tensor> {
    Tensor::read_safetensors(fixture().join("io.safetensors"))
        .expect("io.safetensors")
        .into_iter()
        .collect()
}

fn case(model: &Vggt, o: &HashMap<String, Tensor>, prefix: &str) {
    let get = |name: &str| {
        o.get(&format!("{prefix}.{name}"))
            .unwrap_or_else(|| panic!("oracle has no {prefix}.{name}"))
    };
    let out = tch::no_grad(|| model.forward(get("images"))).unwrap();
    let points =
        unproject_depth_map_to_point_map(&out.depth, &out.extrinsic, &out.intrinsic).unwrap();
    let mut got: Vec<(String, &Tensor)> =
        vec![("dino_patch_tokens".into(), &out.dino_patch_tokens)];
    for (i, t) in &out.aggregator_layers {
        got.push((format!("aggregator_layer{i}"), t));
    }
    for (i, t) in out.pose_enc_list.iter().enumerate() {
        got.push((format!("pose_enc_iter{i}"), t));
    }
    got.extend([
        ("pose_enc".to_string(), &out.pose_enc),
        ("extrinsic".into(), &out.extrinsic),
        ("intrinsic".into(), &out.intrinsic),
        ("depth".into(), &out.depth),
        ("depth_conf".into(), &out.depth_conf),
        ("world_points".into(), &out.world_points),
        ("world_points_conf".into(), &out.world_points_conf),
        ("points_from_depth".into(), &points),
    ]);
    assert_eq!(got.len(), 17, "every oracle tensor is compared");
    let mut failed = Vec::new();
    let mut check = |name: &str, e: f64, bound: f64, unit: &str| {
        eprintln!("{prefix}.{name}: {e:.1} u {unit} (bound {bound})");
        if e.is_nan() || e > bound {
            failed.push(format!("{name} {e:.1} u {unit} > {bound}"));
        }
    };
    for (name, t) in got {
        let want = get(&name);
        let of_range = "of the range";
        match name.as_str() {
            "intrinsic" => check(&name, range_ulps(t, want), INTRINSIC_ULPS, of_range),
            "points_from_depth" => {
                check(
                    &name,
                    per_item_rel_ulps(t, want, true),
                    POINT_REL_ULPS,
                    "per point",
                );
            }
            "depth" => {
                check(&name, range_ulps(t, want), NET_ULPS, of_range);
                check(
                    "depth per pixel",
                    per_item_rel_ulps(t, want, false),
                    DEPTH_REL_ULPS,
                    "per pixel",
                );
            }
            _ => check(&name, range_ulps(t, want), NET_ULPS, of_range),
        }
    }
    // The unprojection alone, on the oracle's own depth and cameras.
    let alone =
        unproject_depth_map_to_point_map(get("depth"), get("extrinsic"), get("intrinsic")).unwrap();
    let e = per_item_rel_ulps(&alone, get("points_from_depth"), true);
    check(
        "unprojection of the oracle's depth",
        e,
        UNPROJECT_REL_ULPS,
        "per point",
    );
    assert!(failed.is_empty(), "case {prefix}: {failed:?}");
}

#[test]
fn vggt_tiny_case_a() {
    let (_vs, model) = tiny_model();
    case(&model, &oracle(), "a");
}

#[test]
fn vggt_tiny_case_b() {
    let (_vs, model) = tiny_model();
    case(&model, &oracle(), "b");
}

#[test]
fn vggt_tiny_heads_in_chunks() {
    // Chunks of one frame give what one chunk of all frames gives.
    let mut cfg = tiny_config();
    cfg.dpt.frames_chunk_size = 1;
    let vs = VarStore::new(Device::Cpu);
    let model = Vggt::new(vs.root(), &cfg).unwrap();
    weights::load(&vs, &fixture().join("weights.safetensors"), &[]).unwrap();
    let o = oracle();
    let out = tch::no_grad(|| model.forward(&o["a.images"])).unwrap();
    // The same kernels as one chunk, but convolutions over fewer frames may take other
    // blockings: the network bound.
    assert_range_ulps("a.depth, chunks of 1", &out.depth, &o["a.depth"], NET_ULPS);
    assert_range_ulps(
        "a.world_points, chunks of 1",
        &out.world_points,
        &o["a.world_points"],
        NET_ULPS,
    );
}

#[test]
fn vggt_rejects_bad_inputs() {
    let (_vs, model) = tiny_model();
    for size in [vec![2, 3, 57, 56], vec![2, 4, 56, 56], vec![3, 56, 56]] {
        let x = Tensor::zeros(size.as_slice(), (Kind::Float, Device::Cpu));
        assert!(model.forward(&x).is_err(), "{size:?} accepted");
    }
}

#[test]
fn vggt_1b_builds_the_checkpoint_tensors() {
    let text = std::fs::read_to_string(fixture().join("vggt_1b_keys.json")).unwrap();
    let want: BTreeMap<String, Vec<i64>> = serde_json::from_str(&text).unwrap();
    let vs = VarStore::new(Device::Cpu);
    let _model = tch::no_grad(|| Vggt::new(vs.root(), &VggtConfig::vggt_1b())).unwrap();
    let got: BTreeMap<String, Vec<i64>> = vs
        .variables()
        .into_iter()
        .map(|(n, t)| (n, t.size()))
        .collect();
    let missing: Vec<_> = want.keys().filter(|k| !got.contains_key(*k)).collect();
    let extra: Vec<_> = got.keys().filter(|k| !want.contains_key(*k)).collect();
    let wrong: Vec<_> = want
        .iter()
        .filter(|(k, s)| got.get(*k).is_some_and(|g| g != *s))
        .collect();
    assert!(
        missing.is_empty() && extra.is_empty() && wrong.is_empty(),
        "missing {missing:?}\nextra {extra:?}\nwrong shape {wrong:?}"
    );
    let params: i64 = got.values().map(|s| s.iter().product::<i64>()).sum();
    eprintln!("VGGT-1B: {} tensors, {params} parameters", got.len());
    assert_eq!(got.len(), 1403);
}
