//! The loader's contract: fp16 weights load into f32 models, a checkpoint that does not match
//! its config is refused with the tensor names and both shapes, and a model that cannot be
//! found says where it looked and how to get it.

mod common;

use std::path::{Path, PathBuf};

use common::fixture;

use geoid_models::device::Precision;
use geoid_models::hub;
use geoid_models::pipelines::components;
use geoid_models::predictor::Checkpoint;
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
    let files = hub::ModelFiles {
        required: vec![hub::Need::one("model_index.json")],
        optional: Vec::new(),
    };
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

/// `dir/name` (JSON) with `edits` applied to its top-level fields.
fn edit_json(path: &Path, edits: &[(&str, serde_json::Value)]) {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    for (k, x) in edits {
        v[*k] = x.clone();
    }
    std::fs::write(path, v.to_string()).unwrap();
}

#[test]
fn null_config_fields_read_as_diffusers_runs_them() {
    use geoid_models::models::unet::UNetConfig;
    use geoid_models::schedulers::DdimConfig;
    use serde_json::{json, Value};
    let dir = tempfile::tempdir().unwrap();
    let unet = dir.path().join("config.json");
    std::fs::copy(fixture().join("model/unet/config.json"), &unet).unwrap();
    // diffusers 0.43 passes None to __init__: a flag is then false even where its default is
    // true (flip_sin_to_cos), an optional field unset; numeric fields it cannot run with None
    // take their defaults here.
    edit_json(
        &unet,
        &[
            ("flip_sin_to_cos", Value::Null),
            ("upcast_attention", Value::Null),
            ("norm_num_groups", Value::Null),
            ("num_attention_heads", Value::Null),
            ("time_embedding_type", Value::Null),
        ],
    );
    let cfg = UNetConfig::from_file(&unet).unwrap();
    assert!(!cfg.flip_sin_to_cos && !cfg.upcast_attention);
    assert_eq!(cfg.norm_num_groups, 32);
    assert_eq!(cfg.num_attention_heads, None);
    assert_eq!(cfg.time_embedding_type, "positional");
    let sched = dir.path().join("scheduler_config.json");
    std::fs::copy(
        fixture().join("model/scheduler/scheduler_config.json"),
        &sched,
    )
    .unwrap();
    edit_json(
        &sched,
        &[
            ("set_alpha_to_one", Value::Null),
            ("steps_offset", Value::Null),
            ("trained_betas", Value::Null),
            ("beta_end", json!(0.012)),
        ],
    );
    let d = DdimConfig::from_file(&sched).unwrap();
    assert!(!d.set_alpha_to_one);
    assert_eq!(d.steps_offset, 0);
    assert!(d.trained_betas.is_none());
}

#[test]
fn config_fields_that_would_change_the_output_are_refused_by_name() {
    use geoid_models::models::clip::ClipTextConfig;
    use geoid_models::models::unet::UNetConfig;
    use geoid_models::models::vae::VaeConfig;
    use serde_json::json;
    let dir = tempfile::tempdir().unwrap();
    let unet = dir.path().join("unet.json");
    for (field, value, shown) in [
        ("timestep_post_act", json!("silu"), "\"silu\""),
        ("time_embedding_act_fn", json!("mish"), "\"mish\""),
        ("resnet_skip_time_act", json!(true), "true"),
        ("time_embedding_dim", json!(77), "77"),
        ("num_class_embeds", json!(10), "10"),
        ("mid_block_only_cross_attention", json!(true), "true"),
        (
            "cross_attention_norm",
            json!("group_norm"),
            "\"group_norm\"",
        ),
    ] {
        std::fs::copy(fixture().join("model/unet/config.json"), &unet).unwrap();
        edit_json(&unet, &[(field, value)]);
        let msg = UNetConfig::from_file(&unet).unwrap_err().to_string();
        assert!(
            msg.contains(&format!("{field} = {shown} is not supported")),
            "{msg}"
        );
    }
    // time_embedding_dim at its implied value (4 x block_out_channels[0]) changes nothing.
    std::fs::copy(fixture().join("model/unet/config.json"), &unet).unwrap();
    edit_json(&unet, &[("time_embedding_dim", json!(128))]);
    assert!(UNetConfig::from_file(&unet).is_ok());

    let vae = dir.path().join("vae.json");
    std::fs::copy(fixture().join("model/vae/config.json"), &vae).unwrap();
    edit_json(&vae, &[("force_upcast", json!(false))]);
    assert!(VaeConfig::from_file(&vae).is_ok());
    edit_json(&vae, &[("shift_factor", json!(0.0609))]);
    let msg = VaeConfig::from_file(&vae).unwrap_err().to_string();
    assert!(msg.contains("shift_factor = 0.0609"), "{msg}");

    let te = dir.path().join("te.json");
    std::fs::copy(fixture().join("model/text_encoder/config.json"), &te).unwrap();
    edit_json(&te, &[("projection_dim", json!(64))]);
    assert!(ClipTextConfig::from_file(&te).is_ok());
    edit_json(&te, &[("use_attention_mask", json!(true))]);
    let msg = ClipTextConfig::from_file(&te).unwrap_err().to_string();
    assert!(msg.contains("use_attention_mask = true"), "{msg}");

    // A text encoder whose first output is the projected pooled embedding.
    let model = common::model_copy();
    edit_json(
        &model.path().join("model_index.json"),
        &[(
            "text_encoder",
            json!(["transformers", "CLIPTextModelWithProjection"]),
        )],
    );
    let msg = geoid_models::pipelines::marigold::Marigold::load(
        model.path(),
        Device::Cpu,
        Precision::F32,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        msg.contains("text_encoder = CLIPTextModelWithProjection"),
        "{msg}"
    );
}

#[test]
fn the_sd2_tokenizer_pair_pads_with_the_special_tokens_map() {
    let dir = tempfile::tempdir().unwrap();
    common::copy_dir(&common::rgbx_fixture().join("model/tokenizer"), dir.path());
    let config = dir.path().join("tokenizer_config.json");
    edit_json(&config, &[("pad_token", "<|endoftext|>".into())]);
    let tok = geoid_models::text::tokenizer::ClipTokenizer::from_dir(dir.path()).unwrap();
    assert_eq!(tok.pad, 49407);
    std::fs::write(
        dir.path().join("special_tokens_map.json"),
        r#"{"bos_token": {"content": "<|startoftext|>"}, "pad_token": "!"}"#,
    )
    .unwrap();
    let tok = geoid_models::text::tokenizer::ClipTokenizer::from_dir(dir.path()).unwrap();
    assert_eq!((tok.bos, tok.pad), (49406, 0));
    // The fixture's ids were made by transformers with "!" padding.
    let o: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(common::rgbx_fixture().join("oracle.safetensors"))
            .unwrap()
            .into_iter()
            .collect();
    let want = Vec::<i64>::try_from(o["tokens.albedo"].flatten(0, -1)).unwrap();
    assert_eq!(tok.encode_padded("Albedo (diffuse basecolor)"), want);
}

#[test]
fn a_weights_variant_is_fetched_alone_and_falls_back_to_the_plain_file() {
    use geoid_models::predictor::PredictorKind;
    let files = PredictorKind::Marigold.needed_files(Some("fp16"));
    let unet = files
        .required
        .iter()
        .find(|n| n.alternatives[0].starts_with("unet/diffusion"))
        .unwrap();
    assert_eq!(
        unet.alternatives,
        [
            "unet/diffusion_pytorch_model.fp16.safetensors",
            "unet/diffusion_pytorch_model.safetensors"
        ]
    );
    assert!(unet.prefer_first);
    assert!(files
        .optional
        .contains(&"tokenizer/special_tokens_map.json".to_string()));
    let listed = |names: &[&str]| names.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let both = listed(&[
        "unet/diffusion_pytorch_model.safetensors",
        "unet/diffusion_pytorch_model.fp16.safetensors",
    ]);
    let chosen = hub::choose(std::slice::from_ref(unet), &both).unwrap();
    assert_eq!(chosen, ["unet/diffusion_pytorch_model.fp16.safetensors"]);
    let plain = listed(&["unet/diffusion_pytorch_model.safetensors"]);
    let chosen = hub::choose(std::slice::from_ref(unet), &plain).unwrap();
    assert_eq!(chosen, ["unet/diffusion_pytorch_model.safetensors"]);
    let msg = hub::choose(std::slice::from_ref(unet), &listed(&["x"])).unwrap_err();
    assert!(
        msg.contains("none of unet/diffusion_pytorch_model.fp16"),
        "{msg}"
    );
    // Without a variant: the plain file, else the fp16 one (Marigold v1.1 has only that), and
    // either in the cache will do.
    let files = PredictorKind::Marigold.needed_files(None);
    assert!(files.required.iter().all(|n| !n.prefer_first));
    // RGB<->X needs one of the tokenizer's settings files and fetches both.
    let files = PredictorKind::RgbX.needed_files(None);
    assert!(files.required.iter().any(|n| n.alternatives
        == [
            "tokenizer/tokenizer_config.json",
            "tokenizer/special_tokens_map.json"
        ]));
}

#[test]
fn a_vggt_pickle_is_refused_with_the_command_that_converts_it() {
    use geoid_models::pipelines::vggt::{config_beside, weights_file};
    let dir = tempfile::tempdir().unwrap();
    let pt = dir.path().join("model.pt");
    std::fs::write(&pt, b"PK\x03\x04archive/data.pkl").unwrap();
    for spec in [pt.to_str().unwrap(), dir.path().to_str().unwrap()] {
        let msg = weights_file(spec).unwrap_err().to_string();
        assert!(
            msg.contains("PyTorch pickle")
                && msg.contains("torch.load(")
                && msg.contains("weights_only=True")
                && msg.contains("save_file(")
                && msg.contains("model.safetensors"),
            "{msg}"
        );
    }
    // The Hub repo's config.json (PyTorchModelHubMixin's) beside the weights is the config.
    let weights = dir.path().join("model.safetensors");
    std::fs::write(&weights, b"").unwrap();
    assert_eq!(config_beside(&weights), None);
    let config = dir.path().join("config.json");
    std::fs::write(
        &config,
        r#"{"img_size": 518, "patch_size": 14, "embed_dim": 1024}"#,
    )
    .unwrap();
    assert_eq!(config_beside(&weights), Some(config.clone()));
    let cfg = geoid_models::models::vggt::VggtConfig::from_file(&config).unwrap();
    assert_eq!(cfg, geoid_models::models::vggt::VggtConfig::vggt_1b());
    std::fs::write(&config, r#"{"img_size": 518, "enable_depth": false}"#).unwrap();
    let msg = geoid_models::models::vggt::VggtConfig::from_file(&config)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("enable_depth is false"), "{msg}");
}
