//! Benchmarks of the models, all with random weights so they need no checkpoint:
//! `geoid bench diffusion` (a UNet call and a VAE decode of the full-size Stable Diffusion 2
//! configuration, Marigold's 12 -> 8 channel UNet and the SD2 VAE; `scripts/bench-diffusion.sh`
//! runs diffusers on the same shapes in the same session and reports the ratio),
//! `geoid bench guidance` (unguided vs guided pass per view) and `geoid bench vggt`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use geoid_models::device::{check_precision, parse_device, Precision};
use geoid_models::models::unet::{UNet2DConditionModel, UNetConfig};
use geoid_models::models::vae::{AutoencoderKL, VaeConfig};
use geoid_models::predictor::{Predictor, PredictorKind};

use geoid_models::tch::{self, nn::VarStore, Device, Tensor};
use serde::Serialize;

use geoid_cli::commands::bench::median;
use geoid_method::inputs::write_json;

/// Options of `geoid bench diffusion`.
#[derive(clap::Args)]
pub struct DiffusionBench {
    /// Image sizes (square, pixels); the UNet runs on the latent (size / 8).
    #[arg(long, value_delimiter = ',', default_value = "512")]
    pub sizes: Vec<i64>,
    /// Batch sizes.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub batches: Vec<i64>,
    /// Precisions (f32; f16, bf16 on a GPU).
    #[arg(long, value_delimiter = ',', default_value = "f32")]
    pub precisions: Vec<String>,
    /// Timed calls per case after one warm-up call; the table shows medians.
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Only the UNet, or only the VAE decoder.
    #[arg(long, value_parser = ["unet", "vae", "both"], default_value = "both")]
    pub only: String,
    /// Write the results as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Serialize)]
struct Row {
    component: &'static str,
    precision: String,
    size: i64,
    batch: i64,
    runs: usize,
    median_seconds: f64,
    all_seconds: Vec<f64>,
}

fn sync(device: Device) {
    if let Device::Cuda(i) = device {
        tch::Cuda::synchronize(i as i64);
    }
}

fn time(device: Device, runs: usize, mut f: impl FnMut() -> Tensor) -> Vec<f64> {
    drop(f());
    sync(device);
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            let out = f();
            sync(device);
            drop(out);
            t.elapsed().as_secs_f64()
        })
        .collect()
}

/// Runs the benchmark and prints one line per case.
pub fn run(a: DiffusionBench) -> Result<()> {
    if a.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let device = parse_device(&a.device)?;
    tch::manual_seed(0);
    let mut rows = Vec::new();
    for p in &a.precisions {
        let precision = Precision::parse(p)?;
        check_precision(device, precision)?;
        let kind = precision.kind();
        let mut unet_vs = VarStore::new(device);
        let unet =
            UNet2DConditionModel::new(unet_vs.root(), &UNetConfig::marigold_iid_appearance())?;
        let mut vae_vs = VarStore::new(device);
        let vae = AutoencoderKL::new(vae_vs.root(), &VaeConfig::stable_diffusion_2());
        unet_vs.set_kind(kind);
        vae_vs.set_kind(kind);
        let _guard = tch::no_grad_guard();
        for &size in &a.sizes {
            if size % 8 != 0 || size <= 0 {
                bail!("--sizes {size}: sizes must be positive multiples of 8");
            }
            let l = size / 8;
            for &b in &a.batches {
                let opts = (kind, device);
                if a.only != "vae" {
                    let x = Tensor::randn([b, 12, l, l], opts);
                    let t = Tensor::from(499i64).to_device(device);
                    let ctx = Tensor::randn([b, 2, 1024], opts);
                    let s = time(device, a.runs, || unet.forward(&x, &t, &ctx));
                    rows.push(report("unet", p, size, b, s));
                }
                if a.only != "unet" {
                    let z = Tensor::randn([b, 4, l, l], opts);
                    let s = time(device, a.runs, || vae.decode(&z));
                    rows.push(report("vae_decode", p, size, b, s));
                }
            }
        }
    }
    if let Some(path) = &a.json {
        write_json(path, &rows)?;
    }
    Ok(())
}

fn report(component: &'static str, precision: &str, size: i64, batch: i64, all: Vec<f64>) -> Row {
    let row = Row {
        component,
        precision: precision.to_string(),
        size,
        batch,
        runs: all.len(),
        median_seconds: median(all.clone()),
        all_seconds: all,
    };
    println!(
        "{component:<10} {precision:<4} {size:>4} px (latent {l}x{l}) batch {batch}: {:.3} s (median of {})",
        row.median_seconds,
        row.runs,
        l = size / 8
    );
    row
}

/// Options of `geoid bench guidance`.
#[derive(clap::Args)]
pub struct GuidanceBench {
    /// Image size (square, pixels): the latent is size / 8 (paper benchmark: 32x32 on CPU).
    #[arg(long, default_value_t = 256)]
    pub size: i64,
    /// The predictor's architecture: Marigold (one joint pass) or RGB<->X (one pass, of
    /// albedo, timed: its time is per view and modality).
    #[arg(long, value_enum, default_value = "marigold-iid-appearance")]
    pub model: geoid_cli::commands::options::Model,
    /// DDIM steps (default: the paper's, 10 for Marigold, 50 for RGB<->X).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Targets per modality (a 512 px view of a real scene gets a few thousand).
    #[arg(long, default_value_t = 2000)]
    pub targets: i64,
    /// Views timed (one guided and one unguided pass each); the table shows medians.
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// f32, or f16 / bf16 on a GPU.
    #[arg(long, default_value = "f32")]
    pub precision: String,
    /// Gradient through the UNet (the paper's) or not.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub grad_through_unet: bool,
    /// Write the results as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Serialize)]
struct GuidanceRow {
    model: &'static str,
    lr: f64,
    size: i64,
    latent: i64,
    steps: usize,
    targets_per_modality: i64,
    precision: String,
    grad_through_unet: bool,
    unguided_seconds: Vec<f64>,
    guided_seconds: Vec<f64>,
    median_unguided_seconds: f64,
    median_guided_seconds: f64,
    ratio: f64,
    peak_rss_mb: Option<f64>,
}

/// `geoid bench guidance`: seconds per view of the unguided and the guided pass of the full-size
/// architecture (Marigold, or one AOV pass of RGB<->X) with random weights.
pub fn guidance(a: GuidanceBench) -> Result<()> {
    use geoid_models::guidance::{guided_sample, GuidanceConfig, ViewTargets};
    use geoid_models::pipelines::rgbx::Aov;
    use geoid_models::predictor::{Guided, PredictorOptions};

    if a.runs == 0 || a.size % 8 != 0 || a.size <= 0 {
        bail!("--runs must be at least 1 and --size a positive multiple of 8");
    }
    if a.size > 256 && a.model.kind() == PredictorKind::Pixel {
        tracing::warn!(
            "the pixel model was trained at 96 px; {} px times it far from its use",
            a.size
        );
    }
    let device = parse_device(&a.device)?;
    let precision = Precision::parse(&a.precision)?;
    check_precision(device, precision)?;
    tch::manual_seed(0);
    let kind = a.model.kind();
    let steps = a.steps.unwrap_or(kind.paper_steps());
    let predictor = Predictor::random(kind, device, precision)?;
    let model = predictor.model();
    // Marigold's joint pass is pulled by all three modalities, RGB<->X's albedo pass by albedo.
    let opts = PredictorOptions {
        steps: Some(steps),
        resolution: Some(a.size),
        ensemble: 1,
        noise_scale: None,
        batch_size: 1,
        aovs: vec![Aov::Albedo],
    };
    let pass = model.passes(&opts)?.remove(0);
    let scheduler = model.scheduler(steps)?;
    let size = (a.size, a.size);
    let cpu = (tch::Kind::Float, Device::Cpu);
    let latent = model
        .prepare(&Tensor::zeros([1, 3, a.size, a.size], cpu), a.size, 1)?
        .grid
        .latent;
    let cfg = GuidanceConfig {
        grad_through_unet: a.grad_through_unet,
        ..GuidanceConfig::paper(kind.paper_lr())
    };
    let (mut unguided, mut guided) = (Vec::new(), Vec::new());
    for run in 0..a.runs {
        let image = Tensor::rand([1, 3, a.size, a.size], cpu);
        let noise = Tensor::randn([1, model.prediction_channels(), latent.0, latent.1], cpu);
        let targets = vec![pass
            .outputs
            .iter()
            .map(|aov| ViewTargets {
                pixel: (Tensor::rand([a.targets, 2], cpu) * (a.size - 1) as f64).to_device(device),
                value: Tensor::rand([a.targets, aov.channels()], cpu).to_device(device),
                weight: (Tensor::rand([a.targets], cpu) + 0.5).to_device(device),
            })
            .collect::<Vec<_>>()];
        let x_t = noise.to_device(device);
        let t = Instant::now();
        let prepared = model.prepare(&image, a.size, 1)?;
        let x = tch::no_grad(|| model.sample(&prepared, &x_t, &pass, &scheduler, 1))?;
        drop(model.maps(&x, &pass, &prepared, 1, size, 1)?);
        sync(device);
        let u = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let prepared = model.prepare(&image, a.size, 1)?;
        let x_t = x_t.to_kind(model.precision());
        let pulled = Guided::new(model, &prepared.condition, &pass);
        let (x, _) = guided_sample(&pulled, &scheduler, &x_t, &targets, &cfg)?;
        drop(tch::no_grad(|| {
            model.maps(&x.detach(), &pass, &prepared, 1, size, 1)
        })?);
        sync(device);
        let g = t.elapsed().as_secs_f64();
        unguided.push(u);
        guided.push(g);
        println!("view {run}: unguided {u:.2} s, guided {g:.2} s");
    }
    let (mu, mg) = (median(unguided.clone()), median(guided.clone()));
    let row = GuidanceRow {
        model: kind.name(),
        lr: cfg.lr,
        size: a.size,
        latent: latent.0,
        steps,
        targets_per_modality: a.targets,
        precision: a.precision.clone(),
        grad_through_unet: a.grad_through_unet,
        unguided_seconds: unguided,
        guided_seconds: guided,
        median_unguided_seconds: mu,
        median_guided_seconds: mg,
        ratio: mg / mu,
        peak_rss_mb: geoid_method::inputs::peak_rss_bytes().map(|b| b as f64 / 1e6),
    };
    println!(
        "{}, {} px (latent {l}x{l}), {steps} steps: unguided {mu:.2} s, guided {mg:.2} s per view{}, ratio {:.2}, peak RSS {} MB",
        kind.name(),
        a.size,
        if kind == PredictorKind::RgbX { " and modality" } else { "" },
        mg / mu,
        row.peak_rss_mb.map_or("-".into(), |m| format!("{m:.0}")),
        l = latent.0
    );
    if let Some(path) = &a.json {
        write_json(path, &row)?;
    }
    Ok(())
}

/// Options of `geoid bench vggt`.
#[derive(clap::Args)]
pub struct VggtBench {
    /// Frame counts to time, in increasing order (peak memory is the process's high-water mark
    /// after each).
    #[arg(long, value_delimiter = ',', default_value = "2,4")]
    pub frames: Vec<i64>,
    /// Grid width.
    #[arg(long, default_value_t = 518)]
    pub width: i64,
    /// Grid height.
    #[arg(long, default_value_t = 392)]
    pub height: i64,
    /// Timed runs per frame count after one warm-up; the table shows medians.
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// f32, or bf16 / f16 on a GPU (the reference's autocast, as `geoid geometry` runs it).
    #[arg(long, default_value = "f32")]
    pub precision: String,
    /// Write the results as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Serialize)]
struct VggtRow {
    precision: String,
    frames: i64,
    width: i64,
    height: i64,
    runs: usize,
    median_seconds: f64,
    all_seconds: Vec<f64>,
    peak_rss_mb: Option<f64>,
}

/// `geoid bench vggt`: the full-size VGGT-1B architecture with random weights.
pub fn vggt(a: VggtBench) -> Result<()> {
    use geoid_models::models::vggt::{Vggt, VggtConfig};
    if a.runs == 0 || a.width % 14 != 0 || a.height % 14 != 0 {
        bail!("--runs must be at least 1 and --width, --height multiples of 14");
    }
    let device = parse_device(&a.device)?;
    let precision = Precision::parse(&a.precision)?;
    check_precision(device, precision)?;
    tch::manual_seed(0);
    let vs = VarStore::new(device);
    let model = Vggt::new(vs.root(), &VggtConfig::vggt_1b())?;
    if precision != Precision::F32 {
        model.autocast(precision.kind());
    }
    let _guard = tch::no_grad_guard();
    let mut rows = Vec::new();
    for &s in &a.frames {
        let images = Tensor::rand([s, 3, a.height, a.width], (tch::Kind::Float, device));
        let mut err = None;
        let all = time(device, a.runs, || match model.forward(&images) {
            Ok(o) => o.depth,
            Err(e) => {
                err = Some(e);
                Tensor::zeros([1], (tch::Kind::Float, device))
            }
        });
        if let Some(e) = err {
            return Err(e.into());
        }
        let row = VggtRow {
            precision: a.precision.clone(),
            frames: s,
            width: a.width,
            height: a.height,
            runs: all.len(),
            median_seconds: median(all.clone()),
            all_seconds: all,
            peak_rss_mb: geoid_method::inputs::peak_rss_bytes().map(|b| b as f64 / 1e6),
        };
        println!(
            "VGGT-1B, {s} frames of {}x{}: {:.2} s (median of {}), peak RSS {} MB",
            a.width,
            a.height,
            row.median_seconds,
            row.runs,
            row.peak_rss_mb.map_or("-".into(), |m| format!("{m:.0}"))
        );
        rows.push(row);
    }
    if let Some(path) = &a.json {
        write_json(path, &rows)?;
    }
    Ok(())
}
