//! The guided sampler (phase 3) against torch autograd on the tiny Marigold model:
//! `fixtures/marigold-tiny/guidance_oracle.safetensors`, made by
//! `scripts/fixtures/guidance_tiny.py`. Every bound is relative to the reference's range (max
//! abs error over max abs value), derived as in `parity.rs` (u = 2^-24; libtorch's kernels
//! differ in summation order, ~sqrt(K) u per K-term sum, adding as a random walk over ~30
//! layers of K <= 576: ~130 u a network call): the image latent (one VAE encode) 1e-5 =
//! 168 u; the loss (decode + Huber sum) 1e-5; the gradient (forward and backward through the
//! decoder and UNet) 1e-4 = 1678 u; Adam's steps on the oracle's own gradients are elementwise
//! (a handful of roundings each: 1e-6 = 17 u); the whole guided pass (4 steps of forward and
//! backward) 1e-4. Measured worst over AVX2 and the default kernels (`--nocapture`): image
//! latent 23 u, gradients 38 u, Adam 3.5 u, whole pass 18 u.
//! Also a finite-difference check of the gradient in Rust, and that each guided step lowers the
//! loss it was taken on.

mod common;

use std::collections::HashMap;

use common::{fixture, model_copy};

use geoid_models::device::Precision;
use geoid_models::guidance::sampler::{loss_and_grad, loss_at};
use geoid_models::guidance::{
    guided_sample, GuidanceConfig, LatentOptimizer, OptimizerKind, ViewTargets,
};
use geoid_models::pipelines::marigold::Marigold;
use geoid_models::predictor::{Guided, Pass};
use tch::{Device, Kind, Tensor};

struct Setup {
    _dir: tempfile::TempDir,
    model: Marigold,
    o: HashMap<String, Tensor>,
    pass: Pass,
}

fn setup() -> Setup {
    let dir = model_copy();
    let model = Marigold::load(dir.path(), Device::Cpu, Precision::F32, None).unwrap();
    let o = Tensor::read_safetensors(fixture().join("guidance_oracle.safetensors"))
        .unwrap()
        .into_iter()
        .collect();
    Setup {
        _dir: dir,
        model,
        o,
        pass: Pass::joint(),
    }
}

impl Setup {
    fn get(&self, name: &str) -> &Tensor {
        self.o
            .get(name)
            .unwrap_or_else(|| panic!("oracle has no {name}"))
    }

    fn guided(&self) -> Guided<'_> {
        Guided::new(&self.model, self.get("image_latent"), &self.pass)
    }

    fn targets(&self) -> Vec<Vec<ViewTargets>> {
        let sets = ["albedo", "roughness", "metallic"]
            .iter()
            .map(|m| ViewTargets {
                pixel: self.get(&format!("targets.{m}.pixel")).shallow_clone(),
                value: self.get(&format!("targets.{m}.value")).shallow_clone(),
                weight: self.get(&format!("targets.{m}.weight")).shallow_clone(),
            })
            .collect();
        vec![sets]
    }
}

fn rel_err(a: &Tensor, b: &Tensor) -> f64 {
    let diff = f64::try_from((a - b).abs().max()).unwrap();
    let scale = f64::try_from(b.abs().max()).unwrap();
    eprintln!("max abs error {diff:.2e} (scale {scale:.2e})");
    diff / scale
}

#[test]
fn image_latent_is_the_pipelines() {
    let s = setup();
    let image = Tensor::read_safetensors(fixture().join("oracle.safetensors"))
        .unwrap()
        .into_iter()
        .find(|(n, _)| n == "pipeline.image")
        .unwrap()
        .1
        .narrow(0, 0, 1);
    let (lat, grid) = s.model.image_latents(&image, 32, 1).unwrap();
    assert_eq!(grid.latent, (16, 12));
    assert!(rel_err(&lat, s.get("image_latent")) < 1e-5);
}

#[test]
fn loss_and_gradient_match_torch_autograd() {
    let s = setup();
    let sched = s.model.scheduler(4).unwrap();
    let t = i64::try_from(s.get("timestep")).unwrap();
    let targets = s.targets();
    let m = s.guided();
    for (through, loss_name, grad_name) in [
        (true, "loss", "grad_through_unet"),
        (false, "loss_const_unet", "grad_const_unet"),
    ] {
        let (loss, grad, _) =
            loss_and_grad(&m, &sched, s.get("x_t"), t, &targets, through).unwrap();
        let want = f64::try_from(s.get(loss_name)).unwrap();
        assert!(
            ((loss - want) / want).abs() < 1e-5,
            "{loss_name}: {loss} vs {want}"
        );
        let err = rel_err(&grad, s.get(grad_name));
        assert!(err < 1e-4, "{grad_name}: relative error {err}");
    }
    // The two gradients differ: the UNet's part is not negligible, so each test can fail alone.
    assert!(rel_err(s.get("grad_const_unet"), s.get("grad_through_unet")) > 0.05);
}

#[test]
fn gradient_matches_finite_differences() {
    let s = setup();
    let sched = s.model.scheduler(4).unwrap();
    let t = i64::try_from(s.get("timestep")).unwrap();
    let targets = s.targets();
    let m = s.guided();
    let x = s.get("x_t");
    let (_, grad, _) = loss_and_grad(&m, &sched, x, t, &targets, true).unwrap();
    tch::manual_seed(3);
    for _ in 0..3 {
        let d = Tensor::randn(x.size(), (Kind::Float, Device::Cpu));
        let d = &d / f64::try_from(d.norm()).unwrap();
        let eps = 1e-2;
        let plus = loss_at(&m, &sched, &(x + &d * eps), t, &targets).unwrap();
        let minus = loss_at(&m, &sched, &(x - &d * eps), t, &targets).unwrap();
        let fd = (plus - minus) / (2.0 * eps);
        let analytic = f64::try_from((&grad * &d).sum(Kind::Double)).unwrap();
        eprintln!("directional derivative: finite differences {fd:.5}, autograd {analytic:.5}");
        // f32 losses near 7 resolve differences to about 1e-6 / (2 eps): 2 % of the larger of the
        // derivative and 0.01.
        assert!(
            (fd - analytic).abs() < 0.02 * analytic.abs().max(0.01),
            "{fd} vs {analytic}"
        );
    }
}

#[test]
fn adam_matches_torch_optim_adam() {
    let s = setup();
    let mut opt = LatentOptimizer::new(OptimizerKind::Adam, 50.0);
    let x1 = opt.step(s.get("x_t"), s.get("grad_through_unet"));
    assert!(rel_err(&x1, s.get("adam.step1")) < 1e-6);
    let x2 = opt.step(&x1, s.get("adam.g2"));
    assert!(rel_err(&x2, s.get("adam.step2")) < 1e-6);
    // SGD is eq. 4 as written.
    let mut sgd = LatentOptimizer::new(OptimizerKind::Sgd, 0.5);
    let g = Tensor::from_slice(&[2.0f32, -4.0]);
    let x = sgd.step(&Tensor::from_slice(&[1.0f32, 1.0]), &g);
    assert_eq!(Vec::<f32>::try_from(&x).unwrap(), [0.0, 3.0]);
}

#[test]
fn whole_guided_pass_matches_the_reference_loop() {
    let s = setup();
    let sched = s.model.scheduler(4).unwrap();
    let cfg = GuidanceConfig {
        optimizer: OptimizerKind::Sgd,
        lr: 0.05,
        guide_from: 0.2,
        grad_through_unet: true,
    };
    let (x, log) =
        guided_sample(&s.guided(), &sched, s.get("run.noise"), &s.targets(), &cfg).unwrap();
    let guided: Vec<bool> = log.iter().map(|l| l.guided).collect();
    assert_eq!(guided, [false, true, true, true]);
    let losses: Vec<f64> = log.iter().filter_map(|l| l.loss).collect();
    let want = Vec::<f32>::try_from(s.get("run.losses")).unwrap();
    for (a, b) in losses.iter().zip(&want) {
        assert!(
            ((a - *b as f64) / *b as f64).abs() < 1e-4,
            "{losses:?} vs {want:?}"
        );
    }
    assert!(rel_err(&x, s.get("run.final_latent")) < 1e-4);
}

#[test]
fn each_guided_step_lowers_its_loss() {
    let s = setup();
    let sched = s.model.scheduler(4).unwrap();
    let t = i64::try_from(s.get("timestep")).unwrap();
    let targets = s.targets();
    let m = s.guided();
    let x = s.get("x_t");
    for (kind, lr) in [(OptimizerKind::Sgd, 0.5), (OptimizerKind::Adam, 0.01)] {
        for through in [true, false] {
            let (before, grad, _) = loss_and_grad(&m, &sched, x, t, &targets, through).unwrap();
            let mut opt = LatentOptimizer::new(kind, lr);
            let after = loss_at(&m, &sched, &opt.step(x, &grad), t, &targets).unwrap();
            eprintln!("{kind:?} lr {lr}, through UNet {through}: {before:.4} -> {after:.4}");
            assert!(after < before, "{kind:?}: {before} -> {after}");
        }
    }
}
