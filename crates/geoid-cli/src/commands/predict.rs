//! `geoid predict`: a base predictor, unguided, over a folder of photos.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use geoid_core::io::image::PngBits;
use geoid_core::predictions::folder::FolderWriteOptions;
use geoid_core::predictions::{self};
use geoid_models::device::{check_precision, parse_device, Precision};
use geoid_models::hub;
use geoid_models::pipelines::marigold::{self, Marigold, MarigoldOptions, MARIGOLD_IID_APPEARANCE};
use geoid_models::pipelines::noise::NoiseFile;
use geoid_models::predict::{list_images, predict_marigold, NoiseSource};
use serde::Serialize;

use crate::inputs::{check_output, write_json};
use crate::progress::bar;

/// The predictors.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Model {
    /// Marigold IID Appearance v1.1: albedo, roughness, metallicity.
    MarigoldIidAppearance,
}

/// Writes `OUT/<view>/{albedo,roughness,metallic}.{exr,png}` (linear EXR; PNG with albedo
/// sRGB-encoded), OUT/views.json, OUT/predictions.safetensors (the same maps in one file, when
/// all images have one size) and OUT/predict.json (settings and timings).
#[derive(clap::Args)]
pub struct Args {
    /// The predictor.
    #[arg(long, value_enum, default_value = "marigold-iid-appearance")]
    pub model: Model,
    /// Folder of photos (.png, .jpg, .jpeg; .exr is sRGB-encoded first), taken in sorted
    /// file-name order; each view is named by its file stem.
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// A local folder in the diffusers layout, or a Hugging Face id resolved through the
    /// Hugging Face cache (HF_HOME, HF_HUB_CACHE; downloaded unless HF_HUB_OFFLINE is set).
    #[arg(long, value_name = "DIR|HUB_ID", default_value = MARIGOLD_IID_APPEARANCE)]
    pub weights: String,
    /// Prefer `*.<VARIANT>.safetensors` weights (e.g. fp16) where the folder has them.
    #[arg(long)]
    pub variant: Option<String>,
    /// DDIM steps (default: the model's, 4 for Marigold IID; the paper uses 10).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Longer side of the processing grid in pixels (default: the model's, 768; the paper uses
    /// 512); 0 processes at the input size. Outputs are resized back to the input size.
    #[arg(long)]
    pub resolution: Option<i64>,
    /// Seed of the per-view initial noise (each view draws from (seed, its name)).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Initial noise from a safetensors file instead: one tensor per view named by its image
    /// stem, [8, h/8, w/8] on the processing grid (or [E, 8, h/8, w/8] with --ensemble E), or a
    /// single tensor `noise` [S, 8, h/8, w/8] in sorted image order.
    #[arg(long, value_name = "FILE")]
    pub noise: Option<PathBuf>,
    /// Predictions per view, combined by the per-pixel median.
    #[arg(long, default_value_t = 1)]
    pub ensemble: usize,
    /// Samples through the UNet at once (views x ensemble members; same-size views share a batch).
    #[arg(long, default_value_t = 1)]
    pub batch_size: usize,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// f32, or f16 / bf16 on a GPU.
    #[arg(long, default_value = "f32")]
    pub precision: String,
    /// PNG depth of the viewable copies (8 or 16; 0 writes EXR only).
    #[arg(long, default_value_t = 16)]
    pub png_bits: u8,
}

#[derive(Serialize)]
struct Summary<'a> {
    model: &'a str,
    weights: String,
    views: usize,
    steps: usize,
    processing_resolution: i64,
    ensemble: usize,
    seed: Option<u64>,
    noise_file: Option<String>,
    device: String,
    precision: &'a str,
    seconds_load: f64,
    seconds_predict: f64,
    seconds_per_view: f64,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let device = parse_device(&a.device)?;
    let precision = Precision::parse(&a.precision)?;
    check_precision(device, precision)?;
    let png = match a.png_bits {
        0 => None,
        8 => Some(PngBits::Eight),
        16 => Some(PngBits::Sixteen),
        b => bail!("--png-bits {b}: use 8, 16 or 0"),
    };
    if a.ensemble == 0 {
        bail!("--ensemble must be at least 1");
    }
    check_output(&a.out, &[&a.images])?;
    let images = list_images(&a.images)?;
    let names: Vec<String> = images.iter().map(|i| i.name.clone()).collect();
    let mut noise = match &a.noise {
        Some(f) => NoiseSource::File(NoiseFile::open(f, &names)?),
        None => NoiseSource::Seeded(a.seed),
    };

    let t0 = Instant::now();
    let root = hub::resolve(&a.weights, &marigold::needed_files())
        .with_context(|| format!("finding the {:?} weights", a.model))?;
    tracing::info!("loading {} onto {device:?} ({precision:?})", root.display());
    let model = Marigold::load(&root, device, precision, a.variant.as_deref())?;
    let seconds_load = t0.elapsed().as_secs_f64();

    let opts = MarigoldOptions {
        steps: a.steps,
        processing_resolution: a.resolution,
        ensemble: a.ensemble,
        batch_size: a.batch_size,
    };
    let steps = opts.steps.unwrap_or(model.default_steps);
    let resolution = model.resolution(&opts);
    tracing::info!(
        "{} views, {steps} steps at {resolution} px, ensemble {}",
        images.len(),
        a.ensemble
    );
    let t1 = Instant::now();
    let pb = bar(images.len() as u64, "predicting");
    let preds = predict_marigold(&model, &images, &opts, &mut noise, |name| {
        pb.set_message(format!("predicting ({name})"));
        pb.inc(1);
    })?;
    pb.finish_and_clear();
    let seconds_predict = t1.elapsed().as_secs_f64();

    predictions::folder::write(&a.out, &preds, &FolderWriteOptions { exr: true, png })?;
    let first = preds.size_of(0);
    if (0..preds.views.len()).all(|i| preds.size_of(i) == first) {
        predictions::file::write(&a.out.join("predictions.safetensors"), &preds)?;
    } else {
        tracing::warn!(
            "the images differ in size, so there is no predictions.safetensors (it holds one grid); the folder form has every view"
        );
    }
    let summary = Summary {
        model: "marigold-iid-appearance",
        weights: root.display().to_string(),
        views: images.len(),
        steps,
        processing_resolution: resolution,
        ensemble: a.ensemble,
        seed: a.noise.is_none().then_some(a.seed),
        noise_file: a.noise.as_ref().map(|p| p.display().to_string()),
        device: format!("{device:?}"),
        precision: &a.precision,
        seconds_load,
        seconds_predict,
        seconds_per_view: seconds_predict / images.len() as f64,
    };
    write_json(&a.out.join("predict.json"), &summary)?;
    eprintln!(
        "{} views in {seconds_predict:.1} s ({:.2} s per view); predictions in {}",
        images.len(),
        summary.seconds_per_view,
        a.out.display()
    );
    Ok(())
}
