//! The two predictors as published, at full size with random weights (issue 20): folders made
//! by `scripts/fixtures/published_random.py` in the layouts and with the configs of
//! `prs-eth/marigold-iid-appearance-v1-1` (fp16 variant files only) and `zheng95z/rgb-to-x`
//! (plain names, fp32), loaded through the loader users use and compared with diffusers /
//! transformers in fp32 on the same stored weights. The folders are 7 GB and take minutes to
//! make, so the tests are ignored by default; CI makes them and runs
//! `GEOID_PUBLISHED=DIR cargo test -p geoid-models --test published -- --ignored`.
//!
//! Bounds, derived as in `parity.rs` (two summation orders of a K-term dot product differ by
//! ~sqrt(K) u of its scale, layer differences add as a random walk), for the full-size nets:
//! the UNet's widest sums are 3x3 convolutions over 2560 channels (K = 23040, sqrt ~ 152) in
//! about 100 layers (x10): ~1500 u of the output's range, allowed 4 times; the text encoder's
//! are K = 4096 (64) in 46 sublayers (x7): ~450 u, allowed 4 times; the one-step pipeline
//! (encode, one UNet call, decode) twice the UNet's.

mod common;

use std::collections::HashMap;
use std::path::PathBuf;

use common::{assert_range_ulps, copy_dir, get, ids, read_oracle};

use geoid_models::device::Precision;
use geoid_models::pipelines::components;
use geoid_models::pipelines::marigold::{Marigold, MarigoldOptions};
use geoid_models::pipelines::rgbx::{Aov, RgbX};
use geoid_models::text::tokenizer::ClipTokenizer;
use tch::{Device, Kind, Tensor};

const UNET_ULPS: f64 = 6000.0;
const TEXT_ULPS: f64 = 1800.0;
const PIPELINE_ULPS: f64 = 2.0 * UNET_ULPS;

fn folder() -> PathBuf {
    PathBuf::from(
        std::env::var("GEOID_PUBLISHED")
            .expect("set GEOID_PUBLISHED to a folder made by scripts/fixtures/published_random.py"),
    )
}

fn oracle() -> HashMap<String, Tensor> {
    read_oracle(&folder().join("oracle.safetensors"))
}

/// Token ids, text hidden states and one UNet call of the model in `dir` against the oracle.
fn components_match(model: &str, variant: Option<&str>, prompts: &[(&str, &str)]) {
    let o = oracle();
    let root = folder().join(model);
    let tok = ClipTokenizer::from_dir(&root.join("tokenizer")).unwrap();
    // The published pair: the config pads with end-of-text, the special-tokens map with "!".
    assert_eq!((tok.pad, tok.max_length), (0, 77));
    let te = components::text_encoder(&root.join("text_encoder"), variant, Device::Cpu).unwrap();
    for (name, prompt) in prompts {
        let got = tok.encode_padded(prompt);
        assert_eq!(got, ids(get(&o, &format!("{model}.ids.{name}"))), "{name}");
        let emb =
            tch::no_grad(|| te.model.forward(&Tensor::from_slice(&got).unsqueeze(0))).unwrap();
        let want = get(&o, &format!("{model}.text.{name}"));
        assert_range_ulps(&format!("{model} text {name}"), &emb, want, TEXT_ULPS);
    }
    let unet = components::unet(&root.join("unet"), variant, Device::Cpu, Precision::F32).unwrap();
    assert_eq!(unet.model.config.block_out_channels, [320, 640, 1280, 1280]);
    let ctx = get(&o, &format!("{model}.text.{}", prompts[0].0));
    let out = tch::no_grad(|| {
        unet.model.forward(
            get(&o, &format!("{model}.unet.sample")),
            get(&o, &format!("{model}.unet.timestep")),
            ctx,
        )
    });
    assert_range_ulps(
        &format!("{model} UNet"),
        &out,
        get(&o, &format!("{model}.unet.out")),
        UNET_ULPS,
    );
}

/// A private copy of a model folder (the pipelines cache their prompt embeddings beside the
/// weights), by hard links where the file system allows, so that 7 GB are not copied.
fn private_copy(model: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir_in(folder()).unwrap();
    let from = folder().join(model);
    let linked = std::process::Command::new("cp")
        .args(["-al"])
        .arg(from.join("."))
        .arg(dir.path())
        .status()
        .is_ok_and(|s| s.success());
    if !linked {
        copy_dir(&from, dir.path());
    }
    dir
}

#[test]
#[ignore = "needs GEOID_PUBLISHED (7 GB made by scripts/fixtures/published_random.py)"]
fn marigold_v1_1_as_published_loads_and_matches_diffusers() {
    components_match("marigold", Some("fp16"), &[("empty", "")]);
    let o = oracle();
    let dir = private_copy("marigold");
    // Only the fp16 variant is there: asked for, or found without asking.
    for variant in [Some("fp16"), None] {
        let m = Marigold::load(dir.path(), Device::Cpu, Precision::F32, variant).unwrap();
        let opts = MarigoldOptions {
            steps: Some(1),
            processing_resolution: Some(64),
            ensemble: 1,
            batch_size: 1,
        };
        let out = m
            .predict(
                get(&o, "marigold.pipeline.image"),
                get(&o, "marigold.pipeline.latents"),
                &opts,
            )
            .unwrap();
        let want = get(&o, "marigold.pipeline.prediction");
        assert_range_ulps("Marigold one step", &out.prediction, want, PIPELINE_ULPS);
    }
}

#[test]
#[ignore = "needs GEOID_PUBLISHED (7 GB made by scripts/fixtures/published_random.py)"]
fn rgb_to_x_as_published_loads_and_matches_the_reference() {
    let prompts: Vec<(&str, &str)> = Aov::ALL.iter().map(|a| (a.name(), a.prompt())).collect();
    components_match("rgbx", None, &prompts);
    let dir = private_copy("rgbx");
    let m = RgbX::load(dir.path(), Device::Cpu, Precision::F32, None).unwrap();
    let scheduler = m.scheduler(1).unwrap();
    let image = Tensor::rand([1, 3, 48, 64], (Kind::Float, Device::Cpu));
    let (latent, _) = m.image_latents(&image, 64).unwrap();
    let noise = Tensor::randn(latent.size(), (Kind::Float, Device::Cpu));
    let x = m.sample(&latent, &noise, Aov::Albedo, &scheduler).unwrap();
    let map = tch::no_grad(|| m.decode(&x, Aov::Albedo));
    let map = m.finish(&map, (48, 64)).unwrap();
    assert_eq!(map.size(), [1, 3, 48, 64]);
    let (lo, hi) = (
        f64::try_from(map.min()).unwrap(),
        f64::try_from(map.max()).unwrap(),
    );
    assert!(
        (0.0..=1.0).contains(&lo) && (0.0..=1.0).contains(&hi) && lo < hi,
        "{lo} {hi}"
    );
}
