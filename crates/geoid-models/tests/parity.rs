//! Parity with the reference implementations (diffusers 0.42.1, transformers 5.27, torch 2.11)
//! on the tiny random Marigold IID model of `fixtures/marigold-tiny`, made by
//! `scripts/fixtures/marigold_tiny.py`. Every component is loaded through the same loader users
//! use. Bounds: the ports run the reference's libtorch ops in its order, so what differs is
//! how libtorch's kernels (AVX-512, AVX2, default) order their sums, and the oracle was made on
//! one machine. Two summation orders of a K-term dot product differ by ~sqrt(K) u of its scale
//! (u = 2^-24; random-sign roundings add as a random walk), and normalisations keep layers
//! O(1), so layer differences add. The tiny models have K <= 9 x 64 = 576 (3x3 convolutions
//! of 64 channels) and about 30 such layers per call: sqrt(30) x sqrt(576) ~ 130 u of a
//! tensor's range; [`NET_ULPS`] allows 4 times that for one network call, [`PIPELINE_ULPS`]
//! twice as much for a whole pipeline (encode, 3-4 UNet steps, decode: sqrt(6) calls).
//! Measured worst over AVX2 and the default kernels: see `--nocapture` and issue 15's note.
//! The schedulers' timesteps are integer arithmetic and must match exactly; their alphas get
//! the bound derived at [`alpha_bar_ulps`].

mod common;

use std::collections::HashMap;

use common::{assert_range_ulps, fixture, get, max_abs, model_copy, read_oracle, U};

use geoid_models::device::Precision;
use geoid_models::pipelines::components;
use geoid_models::pipelines::marigold::{Marigold, MarigoldOptions};
use geoid_models::schedulers::{DdimConfig, DdimScheduler};
use geoid_models::text::prompts;
use geoid_models::text::tokenizer::ClipTokenizer;
use tch::{Device, Tensor};

/// One call of a tiny network, in u of the output's range (module docs).
const NET_ULPS: f64 = 512.0;
/// A whole tiny pipeline, in u of the output's range (module docs).
const PIPELINE_ULPS: f64 = 1024.0;

fn oracle() -> HashMap<String, Tensor> {
    read_oracle(&fixture().join("oracle.safetensors"))
}

/// Bound of alpha_bar(t) against the reference: |d alpha_bar(t)| <= 8 sqrt(t + 1) u
/// sqrt(alpha_bar(t)). alpha_bar(t) = prod_{j<=t} (1 - beta_j) in f32 (libtorch's linspace,
/// square, cumprod, as the reference): linspace and square put up to 2 roundings into each
/// beta, 1 - beta and the running product one each, so alpha_bar(t) carries 4 (t + 1) roundings
/// of u relative; of random sign they add as a random walk, ~4 sqrt(t + 1) u (the worst case,
/// all of one sign, would be 4 (t + 1) u), and two implementations differ by up to twice that.
/// The zero-SNR rescale (sqrt, shift by the last, scale, square) makes alpha_bar(t) = s(t)^2
/// with s(t) <= 1 off by as much in absolute terms, so alpha_bar moves by up to 2 s(t) times
/// that: the bound covers both, since alpha_bar <= sqrt(alpha_bar). The timesteps are integer
/// arithmetic and must match exactly.
fn alpha_bar_ulps(got: &[f32], want: &[f32]) -> f64 {
    assert_eq!(got.len(), want.len());
    got.iter()
        .zip(want)
        .enumerate()
        .map(|(t, (&g, &w))| {
            let scale = 8.0 * ((t + 1) as f64).sqrt() * (w as f64).sqrt();
            (g as f64 - w as f64).abs() / (U * scale.max(f64::MIN_POSITIVE))
        })
        .fold(0.0, f64::max)
}

/// The DDIM step against the reference, in u of the sample's range: x_prev = sqrt(a') x0 +
/// sqrt(1 - a') eps with x0 and eps from x and the model output through sqrt(a) and
/// sqrt(1 - a) - a dozen roundings, each within u of a term; plus the alphas' own difference
/// (above: 8 sqrt(t + 1) u relative at most, which the square roots halve). The loop adds one
/// step's bound per step.
fn step_bound(t: i64) -> f64 {
    16.0 + 4.0 * ((t + 1) as f64).sqrt()
}

fn scheduler_case(o: &HashMap<String, Tensor>, prefix: &str, cfg: DdimConfig) {
    let steps = get(o, &format!("{prefix}.timesteps")).size()[0] as usize;
    let mut s = DdimScheduler::new(cfg).unwrap();
    s.set_timesteps(steps).unwrap();
    let want_t = Vec::<i64>::try_from(get(o, &format!("{prefix}.timesteps"))).unwrap();
    assert_eq!(s.timesteps, want_t, "{prefix} timesteps");
    let want_a = Vec::<f32>::try_from(get(o, &format!("{prefix}.alphas_cumprod"))).unwrap();
    let e = alpha_bar_ulps(&s.alphas_cumprod, &want_a);
    eprintln!("{prefix} alphas_cumprod: {e:.3} of the bound 8 sqrt(t + 1) u sqrt(alpha_bar)");
    assert!(e <= 1.0, "{prefix} alphas_cumprod: {e:.3} of the bound");
    let fin = Vec::<f32>::try_from(get(o, &format!("{prefix}.final_alpha_cumprod"))).unwrap();
    let e = alpha_bar_ulps(&[s.final_alpha_cumprod], &fin);
    assert!(
        e <= 1.0,
        "{prefix} final_alpha_cumprod: {e:.3} of the bound"
    );

    let sample = get(o, &format!("{prefix}.step.sample"));
    let out = get(o, &format!("{prefix}.step.model_output"));
    let t = i64::try_from(get(o, &format!("{prefix}.step.timestep"))).unwrap();
    let prev = s.step(out, t, sample).unwrap();
    let want = get(o, &format!("{prefix}.step.prev_sample"));
    assert_range_ulps(&format!("{prefix} step"), &prev, want, step_bound(t));

    let mut x = sample.shallow_clone();
    for &t in &s.timesteps {
        x = s.step(out, t, &x).unwrap();
    }
    let bound: f64 = s.timesteps.iter().map(|&t| step_bound(t)).sum();
    assert_range_ulps(
        &format!("{prefix} loop"),
        &x,
        get(o, &format!("{prefix}.loop.out")),
        bound,
    );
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
    assert_range_ulps("text embedding", &emb, get(&o, "text.embedding"), NET_ULPS);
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
    assert_range_ulps("VAE encode", &mean, get(&o, "vae.posterior_mean"), NET_ULPS);
    let img = tch::no_grad(|| vae.model.decode(get(&o, "vae.latent")));
    assert_range_ulps("VAE decode", &img, get(&o, "vae.decoded"), NET_ULPS);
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
        assert_range_ulps(dir, &out, get(&o, name), NET_ULPS);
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
    let want = get(&o, "pipeline.prediction");
    assert_range_ulps("pipeline", &out.prediction, want, PIPELINE_ULPS);
    assert!(out.uncertainty.is_none());
    // The empty-prompt embedding was cached next to the weights and a second load uses it.
    let cache = model
        .path()
        .join("text_encoder")
        .join(prompts::cache_file("empty"));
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
    let want = get(&o, "pipeline_ens.prediction");
    assert_range_ulps("ensembled prediction", &out.prediction, want, PIPELINE_ULPS);
    // The uncertainty is a median of |member - median| of the members' predictions, so it is
    // off by at most twice what a member is: the pipeline's bound of the prediction's range.
    let err = max_abs(
        &out.uncertainty.unwrap(),
        get(&o, "pipeline_ens.uncertainty"),
    );
    let scale = f64::try_from(want.abs().max()).unwrap();
    eprintln!(
        "ensemble uncertainty: max abs {err:.2e}, {:.1} u of the prediction's range",
        err / (U * scale)
    );
    assert!(
        err <= 2.0 * PIPELINE_ULPS * U * scale,
        "ensemble uncertainty: max abs {err}"
    );
}
