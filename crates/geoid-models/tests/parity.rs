//! Parity with the reference implementations (diffusers 0.42.1, transformers 5.27, torch 2.11)
//! on the tiny random Marigold IID model of `fixtures/marigold-tiny`, made by
//! `scripts/fixtures/marigold_tiny.py`. Every component is loaded through the same loader users
//! use. Tolerance 1e-4 max abs at f32 (the bound): the ports run the same libtorch
//! kernels in the same order, so what remains is reduction order in matmuls and convolutions
//! (~1e-6 on these sizes). Scheduler timesteps and alphas are computed with the reference's own
//! ops and must match exactly.

mod common;

use std::collections::HashMap;

use common::{fixture, max_abs, model_copy};

use geoid_models::device::Precision;
use geoid_models::pipelines::marigold::{Marigold, MarigoldOptions};
use geoid_models::pipelines::tokenizer::ClipTokenizer;
use geoid_models::pipelines::{components, text_cache};
use geoid_models::schedulers::{DdimConfig, DdimScheduler};
use tch::{Device, Tensor};

const TOL: f64 = 1e-4;

fn oracle() -> HashMap<String, Tensor> {
    Tensor::read_safetensors(fixture().join("oracle.safetensors"))
        .expect("oracle.safetensors")
        .into_iter()
        .collect()
}

fn get<'a>(o: &'a HashMap<String, Tensor>, name: &str) -> &'a Tensor {
    o.get(name)
        .unwrap_or_else(|| panic!("oracle has no {name}"))
}

/// Shows the measured error in `cargo test -- --nocapture`.
fn report(err: f64) {
    eprintln!("max abs error {err:.2e}");
}

fn scheduler_case(o: &HashMap<String, Tensor>, prefix: &str, cfg: DdimConfig) {
    let steps = get(o, &format!("{prefix}.timesteps")).size()[0] as usize;
    let mut s = DdimScheduler::new(cfg).unwrap();
    s.set_timesteps(steps).unwrap();
    let want_t = Vec::<i64>::try_from(get(o, &format!("{prefix}.timesteps"))).unwrap();
    assert_eq!(s.timesteps, want_t, "{prefix} timesteps");
    let want_a = Vec::<f32>::try_from(get(o, &format!("{prefix}.alphas_cumprod"))).unwrap();
    assert_eq!(
        s.alphas_cumprod, want_a,
        "{prefix} alphas_cumprod (bit-exact)"
    );
    let fin = Vec::<f32>::try_from(get(o, &format!("{prefix}.final_alpha_cumprod"))).unwrap();
    assert_eq!(
        s.final_alpha_cumprod, fin[0],
        "{prefix} final_alpha_cumprod"
    );

    let sample = get(o, &format!("{prefix}.step.sample"));
    let out = get(o, &format!("{prefix}.step.model_output"));
    let t = i64::try_from(get(o, &format!("{prefix}.step.timestep"))).unwrap();
    let prev = s.step(out, t, sample).unwrap();
    let err = max_abs(&prev, get(o, &format!("{prefix}.step.prev_sample")));
    assert!(err < 1e-6, "{prefix} step: max abs {err}");

    let mut x = sample.shallow_clone();
    for &t in &s.timesteps {
        x = s.step(out, t, &x).unwrap();
    }
    let err = max_abs(&x, get(o, &format!("{prefix}.loop.out")));
    assert!(err < 1e-5, "{prefix} loop: max abs {err}");
}

#[test]
fn ddim_trailing_v_prediction_zero_snr_matches_diffusers() {
    let o = oracle();
    let cfg =
        DdimConfig::from_file(&fixture().join("model/scheduler/scheduler_config.json")).unwrap();
    scheduler_case(&o, "ddim_trailing", cfg.clone());
    // The preset is the same schedule as the shipped config.
    let preset = DdimScheduler::new(DdimConfig::marigold()).unwrap();
    assert_eq!(
        preset.alphas_cumprod,
        DdimScheduler::new(cfg).unwrap().alphas_cumprod
    );
    // Zero terminal SNR: alpha_bar(999) is exactly 0.
    assert_eq!(preset.alphas_cumprod[999], 0.0);
}

#[test]
fn ddim_leading_epsilon_matches_diffusers() {
    let o = oracle();
    let cfg =
        DdimConfig::from_file(&fixture().join("scheduler-leading/scheduler_config.json")).unwrap();
    scheduler_case(&o, "ddim_leading", cfg);
}

#[test]
fn ddim_linspace_sample_prediction_matches_diffusers() {
    let o = oracle();
    let cfg =
        DdimConfig::from_file(&fixture().join("scheduler-linspace/scheduler_config.json")).unwrap();
    scheduler_case(&o, "ddim_linspace", cfg);
}

#[test]
fn empty_prompt_embedding_matches_transformers() {
    let o = oracle();
    let root = fixture().join("model");
    let ids = ClipTokenizer::from_dir(&root.join("tokenizer"))
        .unwrap()
        .encode("");
    let want_ids = Vec::<i64>::try_from(get(&o, "text.input_ids").flatten(0, -1)).unwrap();
    assert_eq!(ids, want_ids);
    let te = components::text_encoder(&root.join("text_encoder"), None, Device::Cpu).unwrap();
    let emb = tch::no_grad(|| te.model.forward(&Tensor::from_slice(&ids).unsqueeze(0))).unwrap();
    let err = max_abs(&emb, get(&o, "text.embedding"));
    report(err);
    assert!(err < TOL, "text embedding: max abs {err}");
}

#[test]
fn vae_encode_and_decode_match_diffusers() {
    let o = oracle();
    let vae = components::vae(
        &fixture().join("model/vae"),
        None,
        Device::Cpu,
        Precision::F32,
    )
    .unwrap();
    let mean = tch::no_grad(|| vae.model.encode_mean(get(&o, "vae.image")));
    let err = max_abs(&mean, get(&o, "vae.posterior_mean"));
    report(err);
    assert!(err < TOL, "VAE encode: max abs {err}");
    let img = tch::no_grad(|| vae.model.decode(get(&o, "vae.latent")));
    let err = max_abs(&img, get(&o, "vae.decoded"));
    report(err);
    assert!(err < TOL, "VAE decode: max abs {err}");
}

#[test]
fn unet_call_matches_diffusers() {
    let o = oracle();
    let (x, t, ctx) = (
        get(&o, "unet.sample"),
        get(&o, "unet.timestep"),
        get(&o, "unet.encoder_hidden_states"),
    );
    for (dir, name) in [
        ("model/unet", "unet.out"),
        ("unet-linear", "unet_linear.out"),
    ] {
        let unet =
            components::unet(&fixture().join(dir), None, Device::Cpu, Precision::F32).unwrap();
        let out = tch::no_grad(|| unet.model.forward(x, t, ctx));
        let err = max_abs(&out, get(&o, name));
        report(err);
        assert!(err < TOL, "{dir}: max abs {err}");
    }
}

#[test]
fn whole_pipeline_matches_diffusers() {
    let o = oracle();
    let model = model_copy();
    let m = Marigold::load(model.path(), Device::Cpu, Precision::F32, None).unwrap();
    let opts = MarigoldOptions {
        steps: Some(4),
        processing_resolution: Some(32),
        ensemble: 1,
        batch_size: 1,
    };
    let out = m
        .predict(
            get(&o, "pipeline.image"),
            get(&o, "pipeline.latents"),
            &opts,
        )
        .unwrap();
    let err = max_abs(&out.prediction, get(&o, "pipeline.prediction"));
    report(err);
    assert!(err < TOL, "pipeline: max abs {err}");
    assert!(out.uncertainty.is_none());
    // The empty-prompt embedding was cached next to the weights and a second load uses it.
    let cache = model
        .path()
        .join("text_encoder")
        .join(text_cache::cache_file("empty"));
    assert!(cache.is_file());
    let again = Marigold::load(model.path(), Device::Cpu, Precision::F32, None).unwrap();
    let out2 = again
        .predict(
            get(&o, "pipeline.image"),
            get(&o, "pipeline.latents"),
            &opts,
        )
        .unwrap();
    assert_eq!(max_abs(&out.prediction, &out2.prediction), 0.0);
}

#[test]
fn ensembled_pipeline_matches_diffusers() {
    let o = oracle();
    let model = model_copy();
    let m = Marigold::load(model.path(), Device::Cpu, Precision::F32, None).unwrap();
    let opts = MarigoldOptions {
        steps: Some(3),
        processing_resolution: Some(24),
        ensemble: 3,
        batch_size: 2,
    };
    let out = m
        .predict(
            get(&o, "pipeline_ens.image"),
            get(&o, "pipeline_ens.latents"),
            &opts,
        )
        .unwrap();
    let err = max_abs(&out.prediction, get(&o, "pipeline_ens.prediction"));
    report(err);
    assert!(err < TOL, "ensembled prediction: max abs {err}");
    let err = max_abs(
        &out.uncertainty.unwrap(),
        get(&o, "pipeline_ens.uncertainty"),
    );
    report(err);
    assert!(err < TOL, "ensemble uncertainty: max abs {err}");
}
