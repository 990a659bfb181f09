//! The loader's contract: fp16 weights load into f32 models, a checkpoint that does not match
//! its config is refused with the tensor names and both shapes, and a model that cannot be
//! found says where it looked and how to get it.

mod common;

use std::path::{Path, PathBuf};

use common::fixture;

use geoid_models::device::Precision;
use geoid_models::hub;
use geoid_models::pipelines::components;
use geoid_models::weights;
use tch::{Device, Kind, Tensor};

/// A copy of the tiny VAE folder whose weights file the test may rewrite.
fn vae_copy() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let vae = dir.path().join("vae");
    std::fs::create_dir_all(&vae).unwrap();
    for f in ["config.json", "diffusion_pytorch_model.safetensors"] {
        std::fs::copy(fixture().join("model/vae").join(f), vae.join(f)).unwrap();
    }
    (dir, vae)
}

fn stored(vae: &Path) -> Vec<(String, Tensor)> {
    Tensor::read_safetensors(vae.join("diffusion_pytorch_model.safetensors")).unwrap()
}

fn rewrite(vae: &Path, file: &str, tensors: &[(String, Tensor)]) {
    let refs: Vec<(&str, &Tensor)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    Tensor::write_safetensors(&refs, vae.join(file)).unwrap();
}

fn load_error(vae: &Path) -> String {
    components::vae(vae, None, Device::Cpu, Precision::F32)
        .expect_err("the load must fail")
        .to_string()
}

#[test]
fn fp16_variant_loads_and_decodes_close_to_f32() {
    let (_dir, vae) = vae_copy();
    let half: Vec<(String, Tensor)> = stored(&vae)
        .into_iter()
        .map(|(n, t)| (n, t.to_kind(Kind::Half)))
        .collect();
    rewrite(&vae, "diffusion_pytorch_model.fp16.safetensors", &half);
    std::fs::remove_file(vae.join("diffusion_pytorch_model.safetensors")).unwrap();
    let f16 = components::vae(&vae, Some("fp16"), Device::Cpu, Precision::F32).unwrap();
    assert!(f16
        .file
        .ends_with("diffusion_pytorch_model.fp16.safetensors"));
    let f32 = components::vae(
        &fixture().join("model/vae"),
        None,
        Device::Cpu,
        Precision::F32,
    )
    .unwrap();
    let z = Tensor::randn([1, 4, 6, 5], (Kind::Float, Device::Cpu));
    let (a, b) = tch::no_grad(|| (f16.model.decode(&z), f32.model.decode(&z)));
    let err = f64::try_from((a - &b).abs().max()).unwrap();
    let scale = f64::try_from(b.abs().max()).unwrap();
    // Weights rounded to 11 significant bits: a few 1e-3 relative after the network.
    assert!(
        err > 0.0 && err < 2e-2 * scale,
        "fp16 vs f32 decode: {err} (scale {scale})"
    );
}

#[test]
fn wrong_shape_names_the_tensor_and_both_shapes() {
    let (_dir, vae) = vae_copy();
    let tensors: Vec<(String, Tensor)> = stored(&vae)
        .into_iter()
        .map(|(n, t)| {
            if n == "decoder.conv_out.weight" {
                (n, Tensor::zeros([3, 32, 1, 1], (Kind::Float, Device::Cpu)))
            } else {
                (n, t)
            }
        })
        .collect();
    rewrite(&vae, "diffusion_pytorch_model.safetensors", &tensors);
    let msg = load_error(&vae);
    assert!(
        msg.contains("decoder.conv_out.weight: file [3, 32, 1, 1], model [3, 32, 3, 3]"),
        "{msg}"
    );
    assert!(msg.contains("diffusion_pytorch_model.safetensors"), "{msg}");
}

#[test]
fn missing_and_extra_tensors_are_listed() {
    let (_dir, vae) = vae_copy();
    let mut tensors: Vec<(String, Tensor)> = stored(&vae)
        .into_iter()
        .filter(|(n, _)| n != "encoder.conv_in.bias")
        .collect();
    tensors.push((
        "encoder.surplus".into(),
        Tensor::zeros([2, 2], (Kind::Float, Device::Cpu)),
    ));
    rewrite(&vae, "diffusion_pytorch_model.safetensors", &tensors);
    let msg = load_error(&vae);
    assert!(msg.contains("1 missing from the file"), "{msg}");
    assert!(msg.contains("encoder.conv_in.bias [32]"), "{msg}");
    assert!(msg.contains("1 in the file but not in the model"), "{msg}");
    assert!(msg.contains("encoder.surplus [2, 2]"), "{msg}");
}

#[test]
fn a_folder_without_weights_says_what_it_needs() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        fixture().join("model/vae/config.json"),
        dir.path().join("config.json"),
    )
    .unwrap();
    let msg = components::vae(dir.path(), None, Device::Cpu, Precision::F32)
        .err()
        .unwrap()
        .to_string();
    assert!(msg.contains("diffusion_pytorch_model.safetensors"), "{msg}");
    assert!(msg.contains(&dir.path().display().to_string()), "{msg}");
}

#[test]
fn weights_names_reads_the_header_only() {
    let names =
        weights::names(&fixture().join("model/vae/diffusion_pytorch_model.safetensors")).unwrap();
    assert!(names.iter().any(|n| n == "decoder.conv_out.weight"));
    assert!(names.iter().all(|n| n.starts_with("encoder.")
        || n.starts_with("decoder.")
        || n.starts_with("quant_conv.")
        || n.starts_with("post_quant_conv.")));
}

#[test]
fn hub_ids_resolve_through_the_cache_layout_and_offline_says_how_to_download() {
    assert!(hub::is_hub_id("prs-eth/marigold-iid-appearance-v1-1"));
    assert!(!hub::is_hub_id("./models/marigold"));
    assert!(!hub::is_hub_id("/abs/path"));
    assert!(!hub::is_hub_id("a/b/c"));

    let cache = tempfile::tempdir().unwrap();
    let repo = cache.path().join("models--owner--tiny");
    let snap = repo.join("snapshots").join("abc123");
    std::fs::create_dir_all(&snap).unwrap();
    std::fs::create_dir_all(repo.join("refs")).unwrap();
    std::fs::write(repo.join("refs").join("main"), "abc123\n").unwrap();
    std::fs::write(snap.join("model_index.json"), "{}").unwrap();
    assert_eq!(
        hub::cached_snapshot(cache.path(), "owner/tiny"),
        Some(snap.clone())
    );
    assert_eq!(hub::cached_snapshot(cache.path(), "owner/other"), None);

    // Environment: this test is the only one in this binary that reads HF_* variables.
    std::env::set_var("HF_HUB_CACHE", cache.path());
    std::env::set_var("HF_HUB_OFFLINE", "1");
    let files = vec![vec!["model_index.json".to_string()]];
    assert_eq!(hub::resolve("owner/tiny", &files).unwrap(), snap);
    let msg = hub::resolve("owner/absent", &files)
        .err()
        .unwrap()
        .to_string();
    assert!(
        msg.contains("owner/absent") && msg.contains("HF_HUB_OFFLINE"),
        "{msg}"
    );
    assert!(
        msg.contains("huggingface-cli download owner/absent"),
        "{msg}"
    );
    let msg = hub::resolve("no/such/dir", &files)
        .err()
        .unwrap()
        .to_string();
    assert!(msg.contains("no such folder"), "{msg}");
}
