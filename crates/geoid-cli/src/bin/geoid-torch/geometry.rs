//! `geoid geometry`: phase 1 - VGGT cameras, depth and world points for a folder of photos,
//! written as geometry.safetensors.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use geoid_core::geometry::{self, Geometry};
use geoid_models::device::{check_precision, parse_device, vggt_default_precision, Precision};
use geoid_models::models::vggt::VggtConfig;
use geoid_models::pipelines::vggt::{
    config_beside, preprocess, weights_file, Mode, VggtGeometry, VGGT_1B, WIDTH,
};
use geoid_models::predict::{list_images, InputImage};
use geoid_models::tch::Device;

use geoid_cli::inputs::check_output;
use geoid_cli::progress::spinner;

/// How images meet the VGGT grid.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum GridMode {
    /// Longer side to --width, padded to a square with white: the whole image is kept.
    Pad,
    /// Width to --width, centre-cropped in height to at most --width (the reference demo's).
    Crop,
}

/// VGGT settings shared by `geoid geometry` and `geoid run`.
#[derive(clap::Args, Clone)]
pub struct VggtArgs {
    /// A VGGT config JSON (the fields of the reference model; `{"config": {...}}` also works).
    /// Default: VGGT-1B.
    #[arg(long, value_name = "FILE")]
    pub vggt_config: Option<PathBuf>,
    /// Grid mode.
    #[arg(long, value_enum, default_value = "pad")]
    pub mode: GridMode,
    /// Grid width in pixels (a multiple of 14).
    #[arg(long, default_value_t = WIDTH)]
    pub width: i64,
    /// VGGT's precision: f32, or bf16 / f16 on a GPU, run as the reference's autocast (the
    /// aggregator's linear layers and attention in low precision, norms, residuals and the
    /// heads in f32). auto: as the reference picks it, bf16 on GPUs of compute capability 8 and
    /// up, f16 below, f32 on the CPU.
    #[arg(long, default_value = "auto")]
    pub vggt_precision: String,
}

impl VggtArgs {
    /// The model config of the weights file `weights`: --vggt-config, else the `config.json`
    /// beside the weights (the Hub repo's), else VGGT-1B's.
    pub fn config(&self, weights: &Path) -> Result<VggtConfig> {
        match self.vggt_config.clone().or_else(|| config_beside(weights)) {
            Some(path) => Ok(VggtConfig::from_file(&path)?),
            None => Ok(VggtConfig::vggt_1b()),
        }
    }

    /// The precision VGGT runs at on `device`.
    pub fn precision(&self, device: Device) -> Result<Precision> {
        let p = match self.vggt_precision.as_str() {
            "auto" => vggt_default_precision(device),
            other => Precision::parse(other)?,
        };
        check_precision(device, p)?;
        Ok(p)
    }

    /// Runs VGGT on `images`.
    pub fn run(&self, weights: &str, device: &str, images: &[InputImage]) -> Result<Geometry> {
        let file = weights_file(weights)
            .with_context(|| format!("finding the VGGT weights ({weights})"))?;
        let cfg = self.config(&file)?;
        let device = parse_device(device)?;
        let precision = self.precision(device)?;
        let pb = spinner("loading VGGT");
        let model = VggtGeometry::load(&file, &cfg, device, precision)?;
        pb.set_message(format!("VGGT on {} views", images.len()));
        let mode = match self.mode {
            GridMode::Pad => Mode::Pad,
            GridMode::Crop => Mode::Crop,
        };
        let (batch, views) = preprocess(images, mode, self.width, cfg.patch_size)?;
        let g = model.geometry(&batch, views)?;
        pb.finish_and_clear();
        Ok(g)
    }
}

/// Writes OUT (geometry.safetensors: world points, confidences, depth, cameras, and the map of
/// every view's VGGT grid to its image).
#[derive(clap::Args)]
pub struct Args {
    /// Folder of photos (.png, .jpg, .jpeg), taken in sorted file-name order.
    #[arg(value_name = "IMAGES")]
    pub images: PathBuf,
    /// Output geometry file.
    #[arg(long, value_name = "FILE", default_value = "geometry.safetensors")]
    pub out: PathBuf,
    /// VGGT weights: a model.safetensors file, a folder holding one, or a Hugging Face id
    /// (CC-BY-NC-4.0; facebook/VGGT-1B-Commercial for commercial use).
    #[arg(long, value_name = "FILE|DIR|HUB_ID", default_value = VGGT_1B)]
    pub weights: String,
    #[command(flatten)]
    pub vggt: VggtArgs,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    check_output(&a.out, &[&a.images])?;
    if a.out.extension().and_then(|e| e.to_str()) != Some("safetensors") {
        bail!(
            "{}: the geometry file must end in .safetensors",
            a.out.display()
        );
    }
    let images = list_images(&a.images)?;
    let t = Instant::now();
    let g = a.vggt.run(&a.weights, &a.device, &images)?;
    write(&a.out, &g)?;
    eprintln!(
        "{} views, {}x{} grid, in {:.1} s: {}",
        g.num_views(),
        g.width,
        g.height,
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// Writes a geometry file.
pub fn write(path: &Path, g: &Geometry) -> Result<()> {
    geometry::file::write(path, g).with_context(|| format!("writing {}", path.display()))
}
