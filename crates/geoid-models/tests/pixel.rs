//! geoid's pixel-space model: training learns, the written folder loads, the unguided and the
//! guided pass run through the shared sampler, and guidance pulls the maps to the targets.

use geoid_models::device::Precision;
use geoid_models::guidance::{guided_sample, GuidanceConfig, ViewTargets};
use geoid_models::pipelines::pixel::{
    embedded_root, linear_maps, PixelIid, DEFAULT_RESOLUTION, DEFAULT_STEPS,
};
use geoid_models::predictor::{Guided, IntrinsicModel, Pass};
use geoid_models::training::dataset::{Dataset, Split};
use geoid_models::training::{train, TrainConfig};
use tch::{Device, Kind, Tensor};

/// Smooth random photos whose targets follow from them (albedo = photo, roughness = its mean,
/// metallicity 0), sky-free.
fn split(n: i64, s: i64, seed: i64) -> Split {
    tch::manual_seed(seed);
    let coarse = Tensor::rand([n, 3, 4, 4], (Kind::Float, Device::Cpu));
    let images = coarse.upsample_bilinear2d([s, s], false, None, None) * 2.0 - 1.0;
    let rough = images.mean_dim(1, true, Kind::Float);
    let metal = Tensor::full([n, 1, s, s], -1.0, (Kind::Float, Device::Cpu));
    Split {
        targets: Tensor::cat(&[&images, &rough, &metal], 1),
        images,
        mask: Tensor::ones([n, 1, s, s], (Kind::Float, Device::Cpu)),
    }
}

/// Serialises this file's tests: libtorch's random generator is one per process, and a model
/// load in a test beside the training one draws from it (the variables' initialisation before
/// the weights replace them), which moved the training's losses from run to run.
fn torch_alone() -> std::sync::MutexGuard<'static, ()> {
    static TORCH: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TORCH.lock().unwrap_or_else(|e| e.into_inner())
}

fn config(steps: usize) -> TrainConfig {
    TrainConfig {
        steps,
        minutes: None,
        batch: 4,
        crop: 16,
        lr: 5e-3,
        first_step_share: 0.0,
        warmup: 5,
        ema_decay: 0.9,
        clip_norm: 1.0,
        seed: 3,
        validate_every: 10,
        default_steps: 4,
        default_resolution: 16,
    }
}

#[test]
fn training_lowers_the_loss_and_writes_a_model_that_samples_and_is_guided() {
    let _torch = torch_alone();
    // One intra-op thread: the reductions then add in one order, so the losses below are the
    // same on every machine and run (with more threads the margin moved by a few percent).
    tch::set_num_threads(1);
    let data = Dataset {
        train: split(16, 16, 1),
        validation: split(4, 16, 2),
        scenes: 2,
        size: 16,
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("model");
    let report = train(&data, &config(60), &out, None, |_| {}).unwrap();
    assert_eq!(report.steps, 60);
    // The validation loss (fixed noise and timesteps, moving-average weights) falls: 0.5095 at
    // step 10 to 0.4695 at step 60 (ratio 0.9215), the same in every run and, to 5 digits,
    // under AVX-512, AVX2 and the default kernels (they move it by ~1e-5: the kernels' rounding
    // differences are far below the 5 % asked for), every late check below the early ones.
    // Most of the loss is the noise no model can predict, hence the modest ratio.
    let val: Vec<f64> = report.log.iter().filter_map(|r| r.validation).collect();
    assert_eq!(val.len(), 6);
    eprintln!(
        "validation losses {val:?}, last / first {:.4}",
        val[5] / val[0]
    );
    assert!(val[5] < 0.95 * val[0], "validation {val:?}");
    assert!(val[3..].iter().all(|&v| v < val[1]), "validation {val:?}");
    assert!(report.parameters > 1_000_000, "{}", report.parameters);

    let model = PixelIid::load(&out, Device::Cpu, Precision::F32).unwrap();
    assert_eq!((model.default_steps, model.default_resolution), (4, 16));
    // A 20 x 12 photo at resolution 16: processed at 16 x 9 (12 * 16 / 20 = 9.6, floored),
    // framed by the margin of 4 (24 x 17) and padded to a multiple of 4 (24 x 20), returned at
    // 20 x 12 with values in [0, 1].
    let photo = Tensor::rand([1, 3, 12, 20], (Kind::Float, Device::Cpu));
    let (input, grid) = model.image_input(&photo, 16).unwrap();
    assert_eq!(
        (grid.resized, grid.margin, grid.latent),
        ((9, 16), 4, (20, 24))
    );
    assert_eq!(input.size(), [1, 3, 20, 24]);
    let scheduler = model.scheduler(4).unwrap();
    let noise = Tensor::randn([1, 5, 20, 24], (Kind::Float, Device::Cpu));
    let x = model.sample(&input, &noise, &scheduler).unwrap();
    let out_maps = model.finish(&model.decode(&x), grid, (12, 20)).unwrap();
    assert_eq!(out_maps.size(), [1, 5, 12, 20]);
    let (lo, hi) = (
        f64::try_from(out_maps.min()).unwrap(),
        f64::try_from(out_maps.max()).unwrap(),
    );
    assert!(
        (0.0..=1.0).contains(&lo) && (0.0..=1.0).contains(&hi),
        "{lo} {hi}"
    );

    // Guidance to constant targets over the whole image (inside the margin): the guided maps
    // end nearer to them than the unguided ones from the same noise.
    let pixels: Vec<[f32; 2]> = (4..13)
        .flat_map(|v| (4..20).map(move |u| [u as f32, v as f32]))
        .collect();
    let t = pixels.len();
    let targets = vec![vec![
        ViewTargets::new(&pixels, &vec![0.6f32; 3 * t], &vec![1.0; t], Device::Cpu).unwrap(),
        ViewTargets::new(&pixels, &vec![0.2f32; t], &vec![1.0; t], Device::Cpu).unwrap(),
        ViewTargets::new(&pixels, &vec![0.9f32; t], &vec![1.0; t], Device::Cpu).unwrap(),
    ]];
    let pass = Pass::joint();
    let guided_model = Guided::new(&model, &input, &pass);
    let scheduler = model.scheduler(10).unwrap();
    let x = model.sample(&input, &noise, &scheduler).unwrap();
    let cfg = GuidanceConfig::paper(0.3);
    let (xg, log) = guided_sample(&guided_model, &scheduler, &noise, &targets, &cfg).unwrap();
    assert_eq!(log.iter().filter(|s| s.guided).count(), 8);
    let error = |x: &Tensor| -> f64 {
        let maps = linear_maps(&model.decode(x));
        let want = [0.6, 0.2, 0.9];
        maps.iter()
            .zip(want)
            .map(|(m, w)| f64::try_from((grid.crop(m) - w).abs().mean(Kind::Float)).unwrap())
            .sum()
    };
    // Measured 0.390 of the unguided error under AVX2 and the default kernels.
    let (eu, eg) = (error(&x), error(&xg.detach()));
    eprintln!(
        "error to the targets: unguided {eu:.4}, guided {eg:.4}, ratio {:.3}",
        eg / eu
    );
    assert!(eg < 0.7 * eu, "guided error {eg} vs unguided {eu}");
}

#[test]
fn a_wrong_folder_is_named() {
    let _torch = torch_alone();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("model_index.json"),
        r#"{"_class_name": "MarigoldIntrinsicsPipeline"}"#,
    )
    .unwrap();
    let msg = PixelIid::load(dir.path(), Device::Cpu, Precision::F32)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("MarigoldIntrinsicsPipeline") && msg.contains("GeoidPixelIntrinsicsPipeline"),
        "{msg}"
    );
}

#[test]
fn the_embedded_model_unpacks_and_loads() {
    let _torch = torch_alone();
    let root = embedded_root().unwrap();
    // Unpacked once: a second call finds the same folder.
    assert_eq!(embedded_root().unwrap(), root);
    let model = PixelIid::load(&root, Device::Cpu, Precision::F32).unwrap();
    assert_eq!(
        (model.default_steps, model.default_resolution),
        (DEFAULT_STEPS, DEFAULT_RESOLUTION)
    );
}

#[test]
fn an_ensemble_is_the_per_pixel_median_of_its_members_and_each_member_is_guided_alone() {
    let _torch = torch_alone();
    tch::set_num_threads(1);
    tch::manual_seed(7);
    let mut model = PixelIid::load(&embedded_root().unwrap(), Device::Cpu, Precision::F32).unwrap();
    // The median alone: the embedded model's output filter averages neighbouring pixels of
    // the median afterwards, which no member's value equals.
    assert!(model.output_filter.is_some());
    model.output_filter = None;
    let pass = Pass::joint();
    // 16 x 12 at resolution 16: processed at its size (no resize; the margin of 4 frames it
    // to 24 x 20, a multiple of 4, so no padding), so the maps are the processing grid's
    // inside the margin and the median of members' maps is exactly a member's value (a
    // resize would interpolate between the medians of neighbouring pixels).
    let photo = Tensor::rand([1, 3, 12, 16], (Kind::Float, Device::Cpu));
    let prepared = IntrinsicModel::prepare(&model, &photo, 16, 1).unwrap();
    assert_eq!(
        (prepared.grid.resized, prepared.grid.latent),
        ((12, 16), (20, 24))
    );
    let (h, w) = prepared.grid.latent;
    let scheduler = IntrinsicModel::scheduler(&model, 3).unwrap();
    let noise = Tensor::randn([3, 5, h, w], (Kind::Float, Device::Cpu));
    let maps = |x: &Tensor, members: usize| -> Vec<Vec<f32>> {
        let m = model
            .maps(x, &pass, &prepared, members, (12, 16), 1)
            .unwrap();
        assert_eq!(m.len(), 1, "one view");
        m[0].iter().map(|m| m.data.to_vec()).collect()
    };
    let sample = |start: &Tensor| -> Tensor {
        tch::no_grad(|| IntrinsicModel::sample(&model, &prepared, start, &pass, &scheduler, 1))
            .unwrap()
    };
    let ensemble = maps(&sample(&noise), 3);
    let alone: Vec<Vec<Vec<f32>>> = (0..3)
        .map(|k| maps(&sample(&noise.narrow(0, k, 1)), 1))
        .collect();
    // The batch of three through the UNet and each member alone differ only in the order of
    // f32 sums inside the kernels (a relative 1e-7 per operation, a few 1e-6 through the
    // three steps); the median picks one member's value, so it moves by as much. 1e-4 on maps
    // in [0, 1] is far above that and far below a wrong pick (members differ by ~0.1).
    // Measured: 8.3e-7 / 1.1e-6 here and 1.2e-5 / 1.7e-5 for the guided pair below, under the
    // AVX2 / the default kernels.
    let (mut spread, mut worst) = (0f32, 0f32);
    for (map, ens) in ensemble.iter().enumerate() {
        for (px, &e) in ens.iter().enumerate() {
            let mut v = [alone[0][map][px], alone[1][map][px], alone[2][map][px]];
            v.sort_by(f32::total_cmp);
            assert!(
                (e - v[1]).abs() < 1e-4,
                "map {map} pixel {px}: {e} vs {v:?}"
            );
            spread = spread.max(v[2] - v[0]);
            worst = worst.max((e - v[1]).abs());
        }
    }
    eprintln!("ensemble vs the median of the members alone: max abs difference {worst:e}");
    assert!(
        spread > 0.05,
        "the members differ ({spread}), so the median is tested"
    );

    // Guided as a batch of two members, each by the same targets: the first member's result
    // is its result guided alone (the loss is a sum over members and Adam moves each
    // coordinate by its own gradient), within the same rounding bound.
    let pixels: Vec<[f32; 2]> = (4..16)
        .flat_map(|v| (4..20).map(move |u| [u as f32, v as f32]))
        .collect();
    let t = pixels.len();
    let view = || {
        vec![
            ViewTargets::new(&pixels, &vec![0.6f32; 3 * t], &vec![1.0; t], Device::Cpu).unwrap(),
            ViewTargets::new(&pixels, &vec![0.2f32; t], &vec![1.0; t], Device::Cpu).unwrap(),
            ViewTargets::new(&pixels, &vec![0.9f32; t], &vec![1.0; t], Device::Cpu).unwrap(),
        ]
    };
    let cfg = GuidanceConfig::paper(0.3);
    let two = prepared.condition.repeat_interleave_self_int(2, 0, None);
    let (both, _) = guided_sample(
        &Guided::new(&model, &two, &pass),
        &scheduler,
        &noise.narrow(0, 0, 2),
        &[view(), view()],
        &cfg,
    )
    .unwrap();
    let (first, _) = guided_sample(
        &Guided::new(&model, &prepared.condition, &pass),
        &scheduler,
        &noise.narrow(0, 0, 1),
        &[view()],
        &cfg,
    )
    .unwrap();
    let diff = f64::try_from((both.get(0) - first.get(0)).abs().max()).unwrap();
    eprintln!("member 0 guided in a pair vs alone: max abs difference {diff:e}");
    assert!(diff < 1e-4, "member 0 guided in a pair vs alone: {diff}");
    let moved = f64::try_from((both.get(0) - both.get(1)).abs().max()).unwrap();
    assert!(moved > 0.05, "the two members differ ({moved})");
}
