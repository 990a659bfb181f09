//! `geoid geometry`: phase 1 - VGGT cameras, depth and world points for a folder of photos,
//! written as geometry.safetensors.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use geoid_cli::commands::options::vggt::VggtArgs;
use geoid_cli::progress::Bars;
use geoid_core::geometry::{self, Geometry};
use geoid_method::config::VGGT_1B;
use geoid_method::inputs::check_output;
use geoid_method_models::geometry::Vggt as _;
use geoid_models::predict::list_images;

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
    let g = a
        .vggt
        .settings(&a.weights)
        .run(&a.device, &images, &mut Bars::default())?;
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
