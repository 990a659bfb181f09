//! Parity of the VGGT port with the reference (facebookresearch/vggt at 44b3afb, torch 2.11,
//! float32 on CPU, autocast off) on the tiny random model of `fixtures/vggt-tiny` (its README
//! says how it was made): every intermediate the fixture records, for both cases (3 frames of
//! 70 x 98 and 2 frames of 56 x 56, so the antialiased bicubic position-embedding resize runs).
//! Tolerance 1e-4 max abs per tensor (the bound): the port runs the same libtorch
//! kernels in the same order, so what remains is reduction order and the f64/f32 split of the
//! NumPy unprojection (~1e-6 here). Loading goes through the strict loader, and the full-size
//! VGGT-1B config must build exactly the tensors of the real checkpoint (without the track head).

mod common;

use std::collections::{BTreeMap, HashMap};

use common::{max_abs, tiny_vggt_config as tiny_config, vggt_fixture as fixture};

use geoid_models::models::vggt::geometry::unproject_depth_map_to_point_map;
use geoid_models::models::vggt::{Vggt, VggtConfig};
use geoid_models::weights;
use tch::{nn::VarStore, Device, Kind, Tensor};

const TOL: f64 = 1e-4;

/// Shows the measured error in `cargo test -- --nocapture`.
fn report(name: &str, err: f64) {
    eprintln!("{name}: max abs error {err:.2e}");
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
    for (name, t) in got {
        let err = max_abs(t, get(&name));
        report(&format!("{prefix}.{name}"), err);
        if err.is_nan() || err > TOL {
            failed.push(format!("{name} {err:.2e}"));
        }
    }
    assert!(failed.is_empty(), "case {prefix} over {TOL:e}: {failed:?}");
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
    let err =
        max_abs(&out.depth, &o["a.depth"]).max(max_abs(&out.world_points, &o["a.world_points"]));
    report("a.depth+world_points, chunks of 1", err);
    assert!(err <= TOL);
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
