//! `geoid synth`: a synthetic scene with known answers, for trying the pipeline and for
//! benchmarks. Its "predictions" are the true maps with per-view gains, offsets and noise -
//! a simulated input, not a model.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use geoid_core::io::image::{write_png, PngBits};
use geoid_core::map::Map;
use geoid_core::predictions::folder::FolderWriteOptions;
use geoid_core::predictions::{Modality, Predictions};
use geoid_core::synthetic::{generate, SyntheticConfig};
use geoid_core::{geometry, predictions};

use crate::progress::spinner;

/// Writes OUT/geometry.safetensors, OUT/predictions.safetensors (perturbed) and
/// OUT/truth.safetensors (true maps) for a closed room with a checker floor, striped walls, a
/// metal sphere and a box.
#[derive(clap::Args)]
pub struct Args {
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Number of views.
    #[arg(long, default_value_t = 16)]
    pub views: usize,
    /// Geometry grid width (VGGT: 518).
    #[arg(long, default_value_t = 518)]
    pub width: usize,
    /// Geometry grid height.
    #[arg(long, default_value_t = 392)]
    pub height: usize,
    /// Prediction grid width.
    #[arg(long, default_value_t = 512)]
    pub pred_width: usize,
    /// Prediction grid height.
    #[arg(long, default_value_t = 387)]
    pub pred_height: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Per-view albedo gain spread.
    #[arg(long, default_value_t = 0.05)]
    pub gain_spread: f64,
    /// Per-view roughness / metallicity offset spread.
    #[arg(long, default_value_t = 0.05)]
    pub offset_spread: f64,
    /// Per-pixel noise on the predictions.
    #[arg(long, default_value_t = 0.01)]
    pub pixel_noise: f64,
    /// Relative depth noise on the geometry.
    #[arg(long, default_value_t = 0.0)]
    pub depth_noise: f64,
    /// Also write the predictions and the truth in the folder form (OUT/predictions/,
    /// OUT/truth/: one subfolder per view, EXR plus 16-bit PNG), as other tools would write them.
    #[arg(long)]
    pub folders: bool,
    /// Also write `OUT/images/<view>.png`: "photos" of the views at the original image size (the
    /// true albedo, sRGB-encoded), for running the predictors on the scene.
    #[arg(long)]
    pub photos: bool,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    write_scene(
        &a.out,
        &SyntheticConfig {
            views: a.views,
            width: a.width,
            height: a.height,
            pred_width: a.pred_width,
            pred_height: a.pred_height,
            image_width: (2 * a.width) as u32,
            image_height: (2 * a.height) as u32,
            seed: a.seed,
            gain_spread: a.gain_spread,
            offset_spread: a.offset_spread,
            pixel_noise: a.pixel_noise,
            depth_noise: a.depth_noise,
        },
        a.folders,
        a.photos,
    )?;
    println!("{}", a.out.display());
    Ok(())
}

/// Generates and writes a scene; returns the three file paths.
pub fn write_scene(
    out: &Path,
    config: &SyntheticConfig,
    folders: bool,
    photos: bool,
) -> Result<[PathBuf; 3]> {
    anyhow::ensure!(config.views >= 1, "--views must be at least 1");
    anyhow::ensure!(
        config.width >= 2
            && config.height >= 2
            && config.pred_width >= 2
            && config.pred_height >= 2,
        "grids must be at least 2x2"
    );
    let pb = spinner(&format!("rendering {} synthetic views", config.views));
    let scene = generate(config);
    pb.set_message("writing");
    let paths = [
        out.join("geometry.safetensors"),
        out.join("predictions.safetensors"),
        out.join("truth.safetensors"),
    ];
    geometry::file::write(&paths[0], &scene.geometry)?;
    predictions::file::write(&paths[1], &scene.predictions)?;
    predictions::file::write(&paths[2], &scene.truth)?;
    if folders {
        let opts = FolderWriteOptions {
            exr: true,
            png: Some(PngBits::Sixteen),
        };
        predictions::folder::write(&out.join("predictions"), &scene.predictions, &opts)?;
        predictions::folder::write(&out.join("truth"), &scene.truth, &opts)?;
    }
    if photos {
        write_photos(&out.join("images"), &scene.truth)?;
    }
    pb.finish_and_clear();
    Ok(paths)
}

/// The true albedo of every view at its original image size (nearest sample of its grid),
/// sRGB-encoded in an 8-bit PNG named by the view.
fn write_photos(dir: &Path, truth: &Predictions) -> Result<()> {
    let albedo = truth
        .get(Modality::Albedo)
        .context("the synthetic truth has albedo")?;
    for (view, map) in truth.views.iter().zip(albedo) {
        let (w, h) = (view.image_width as usize, view.image_height as usize);
        let mut data = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                let (u, v) = view.from_image(x as f64, y as f64);
                let gx = (u.round().max(0.0) as usize).min(map.width - 1);
                let gy = (v.round().max(0.0) as usize).min(map.height - 1);
                data.extend_from_slice(map.pixel(gx, gy));
            }
        }
        let photo = Map {
            width: w,
            height: h,
            channels: 3,
            data: data.into(),
        };
        write_png(
            &dir.join(format!("{}.png", view.name)),
            &photo,
            PngBits::Eight,
            true,
        )?;
    }
    Ok(())
}
