//! RGB<->X against the reference computation on the tiny random model of
//! `fixtures/rgbx-tiny` (made by `scripts/fixtures/rgbx_tiny.py`): the CLIP tokenizer with the
//! real vocabulary, the text embeddings of the five prompts, one UNet call, the 50-step
//! unguided passes of two images, and the guidance gradient of two AOV passes. Max abs error
//! within 1e-4 at f32 (printed with --nocapture).

mod common;

use std::collections::HashMap;

use common::{assert_range_ulps, get, ids, max_abs, model_copy_of, read_oracle, rgbx_fixture, U};

use geoid_models::device::Precision;
use geoid_models::guidance::sampler::loss_and_grad;
use geoid_models::guidance::ViewTargets;
use geoid_models::pipelines::components;
use geoid_models::pipelines::rgbx::{scheduler_config, Aov, RgbX};
use geoid_models::predictor::{Guided, Pass};
use geoid_models::schedulers::{DdimScheduler, TimestepSpacing};
use geoid_models::text::tokenizer::ClipTokenizer;
use tch::{Device, Tensor};

/// One call of a tiny network, in u of the output's range: as in `parity.rs` (K <= 576, ~30
/// layers: ~130 u as a random walk of rounding differences between libtorch's kernels,
/// allowed 4 times).
const NET_ULPS: f64 = 512.0;
/// A 50-step pass: 50 UNet calls and a decode whose differences add as a random walk,
/// sqrt(51) x NET_ULPS.
const PASS_ULPS: f64 = 3700.0;
/// A loss and its gradient through the decoder and the UNet (forward and backward: two
/// network calls' worth), relative to their scale.
const GRAD_ULPS: f64 = 2.0 * NET_ULPS;

fn oracle() -> HashMap<String, Tensor> {
    read_oracle(&rgbx_fixture().join("oracle.safetensors"))
}

#[test]
fn tokens_match_transformers_with_the_real_clip_vocabulary() {
    let o = oracle();
    let tok = ClipTokenizer::from_dir(&rgbx_fixture().join("model/tokenizer")).unwrap();
    assert_eq!(
        (tok.bos, tok.eos, tok.pad, tok.max_length),
        (49406, 49407, 0, 77)
    );
    for aov in Aov::ALL {
        let got = tok.encode_padded(aov.prompt());
        assert_eq!(
            got,
            ids(get(&o, &format!("tokens.{}", aov.name()))),
            "{aov:?}"
        );
    }
    // "Roughness" is two BPE pieces: rough + ness.
    assert_eq!(tok.encode("Roughness"), [49406, 11699, 1294, 49407]);
    let extra = [
        "Hello,   World!! It's 2026 -- don't PANIC.",
        "ünïcode café naïve 東京",
        &"supercalifragilisticexpialidocious".repeat(2),
    ];
    for (i, s) in extra.iter().enumerate() {
        assert_eq!(
            tok.encode(s),
            ids(get(&o, &format!("tokens.extra{i}"))),
            "{s}"
        );
    }
}

#[test]
fn prompt_embeddings_and_one_unet_call_match_the_reference() {
    let o = oracle();
    let root = rgbx_fixture().join("model");
    let tok = ClipTokenizer::from_dir(&root.join("tokenizer")).unwrap();
    let te = components::text_encoder(&root.join("text_encoder"), None, Device::Cpu).unwrap();
    for aov in Aov::ALL {
        let ids = Tensor::from_slice(&tok.encode_padded(aov.prompt())).unsqueeze(0);
        let emb = tch::no_grad(|| te.model.forward(&ids)).unwrap();
        let want = get(&o, &format!("text.{}", aov.name()));
        assert_range_ulps(&format!("text embedding {aov:?}"), &emb, want, NET_ULPS);
    }
    let unet = components::unet(&root.join("unet"), None, Device::Cpu, Precision::F32).unwrap();
    assert!(unet.model.config.upcast_attention);
    let ctx = Tensor::cat(&[get(&o, "text.albedo"), get(&o, "text.roughness")], 0);
    let out = tch::no_grad(|| {
        unet.model
            .forward(get(&o, "unet.sample"), get(&o, "unet.timestep"), &ctx)
    });
    assert_range_ulps("UNet 8 -> 4", &out, get(&o, "unet.out"), NET_ULPS);
}

#[test]
fn the_stored_scheduler_is_overridden_to_zero_snr_trailing() {
    let path = rgbx_fixture().join("model/scheduler/scheduler_config.json");
    let cfg = scheduler_config(&path).unwrap();
    assert!(cfg.rescale_betas_zero_snr);
    assert_eq!(cfg.timestep_spacing, TimestepSpacing::Trailing);
    let mut s = DdimScheduler::new(cfg).unwrap();
    s.set_timesteps(50).unwrap();
    // Trailing: round(arange(1000, 0, -20)) - 1.
    assert_eq!(s.timesteps[..3], [999, 979, 959]);
    assert_eq!(*s.timesteps.last().unwrap(), 19);
}

#[test]
fn fifty_step_passes_match_the_reference_for_every_aov() {
    let o = oracle();
    let dir = model_copy_of(&rgbx_fixture());
    let m = RgbX::load(dir.path(), Device::Cpu, Precision::F32, None).unwrap();
    let scheduler = m.scheduler(50).unwrap();
    for (case, resolution, aovs) in [
        ("a", 32, Aov::ALL.to_vec()),
        ("b", 0, vec![Aov::Albedo, Aov::Roughness]),
    ] {
        let image = get(&o, &format!("{case}.image"));
        // The photo is sRGB; RGB<->X takes it decoded with x^2.2.
        let linear = image.pow_tensor_scalar(2.2);
        let (latent, grid) = m.image_latents(&linear, resolution).unwrap();
        println!("case {case}: grid {grid:?}");
        let want = get(&o, &format!("{case}.image_latent"));
        assert_range_ulps(&format!("{case} image latent"), &latent, want, NET_ULPS);
        let s = image.size();
        for aov in aovs {
            let noise = get(&o, &format!("{case}.noise.{}", aov.name()));
            let x = m.sample(&latent, noise, aov, &scheduler).unwrap();
            let want = get(&o, &format!("{case}.latent.{}", aov.name()));
            assert_range_ulps(&format!("{case} {aov:?} latent"), &x, want, PASS_ULPS);
            let map = tch::no_grad(|| m.decode(&x, aov));
            let map = m.finish(&map, (s[2], s[3])).unwrap();
            let want = get(&o, &format!("{case}.out.{}", aov.name()));
            assert_range_ulps(&format!("{case} {aov:?} map"), &map, want, PASS_ULPS);
        }
    }
    // Portrait 30 x 22 at 32: 32 x int(23.47) = 23, floored to the VAE factor 2: 32 x 22.
    assert_eq!(m.grid(30, 22, 32).unwrap().resized, (32, 22));
    assert_eq!(m.grid(22, 30, 32).unwrap().resized, (22, 32));
    assert!(m.grid(1, 500, 32).is_err());
    // The prompt embeddings were cached next to the weights.
    assert!(dir
        .path()
        .join("text_encoder/geoid_albedo_prompt_embedding.safetensors")
        .is_file());
}

#[test]
fn guidance_gradients_match_torch_autograd() {
    let o = oracle();
    let dir = model_copy_of(&rgbx_fixture());
    let m = RgbX::load(dir.path(), Device::Cpu, Precision::F32, None).unwrap();
    let scheduler = m.scheduler(50).unwrap();
    let t = ids(get(&o, "guide.timestep"))[0];
    for aov in [Aov::Albedo, Aov::Roughness] {
        let k = |f: &str| get(&o, &format!("guide.{}.{f}", aov.name())).shallow_clone();
        let targets = vec![vec![ViewTargets {
            pixel: k("pixel"),
            value: k("value"),
            weight: k("weight"),
        }]];
        let pass = Pass::of(aov);
        let image_latent = get(&o, "a.image_latent").shallow_clone();
        let guided = Guided::new(&m, &image_latent, &pass);
        let (loss, grad, _) =
            loss_and_grad(&guided, &scheduler, &k("x_t"), t, &targets, true).unwrap();
        let want = f64::try_from(k("loss").get(0)).unwrap();
        let err = max_abs(&grad, &k("grad"));
        let scale = f64::try_from(k("grad").abs().max()).unwrap();
        println!(
            "{aov:?}: loss {loss:.6} vs {want:.6}, gradient max abs {err:.2e} (max {scale:.2e})"
        );
        let loss_ulps = (loss - want).abs() / (U * want.abs());
        println!(
            "{aov:?}: loss {loss_ulps:.1} u, gradient {:.1} u of its range",
            err / (U * scale)
        );
        assert!(loss_ulps <= GRAD_ULPS, "{aov:?} loss: {loss_ulps:.1} u");
        assert!(err <= GRAD_ULPS * U * scale, "{aov:?} gradient: {err}");
    }
}
