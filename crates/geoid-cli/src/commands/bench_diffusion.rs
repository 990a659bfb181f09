//! `geoid bench diffusion`: seconds per UNet call and per VAE decode of the full-size Stable
//! Diffusion 2 configuration (Marigold's 12 -> 8 channel UNet, the SD2 VAE) with random weights,
//! so it needs no checkpoint. `scripts/bench-diffusion.sh` runs diffusers on the same shapes in
//! the same session and reports the ratio.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use geoid_models::device::{check_precision, parse_device, Precision};
use geoid_models::models::unet::{UNet2DConditionModel, UNetConfig};
use geoid_models::models::vae::{AutoencoderKL, VaeConfig};
use geoid_models::tch::{self, nn::VarStore, Device, Tensor};
use serde::Serialize;

use crate::inputs::write_json;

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

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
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
