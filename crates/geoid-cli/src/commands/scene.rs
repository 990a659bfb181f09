//! `geoid scene`: a rendered scene as the inputs of the other commands - its true or perturbed
//! geometry as a geometry file, and the simulated predictor's maps as a predictions folder.
//! The true maps need no export: `<scene>/gt` already is a predictions folder (`--gt`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use geoid_core::predictions::folder::{self, FolderWriteOptions};
use geoid_core::{geometry, scene};

use super::options::scene::{PerturbArgs, SimulatedArgs};
use geoid_method::inputs::check_output;

/// Writes OUT/geometry.safetensors (the true geometry: the true depth unprojected with the
/// true cameras, confidence 1; or with --perturb a seeded imitation of an estimated one) and,
/// with --simulate, OUT/simulated/ (the simulated predictor's maps - a simulation, not a model).
#[derive(clap::Args)]
pub struct Args {
    /// A rendered scene folder (scripts/scenes/render_scenes.py).
    #[arg(long, value_name = "DIR")]
    pub scene: PathBuf,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Geometry to write: `gt` (true) or `perturbed`.
    #[arg(long, default_value = "gt", value_parser = ["gt", "perturbed"])]
    pub geometry: String,
    /// Also write the simulated predictor's maps to OUT/simulated/.
    #[arg(long)]
    pub simulate: bool,
    #[command(flatten)]
    pub simulated: SimulatedArgs,
    #[command(flatten)]
    pub perturb: PerturbArgs,
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    check_output(&a.out, &[&a.scene])?;
    let s = scene::read(&a.scene)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let truth = s.geometry();
    let g = if a.geometry == "perturbed" {
        a.perturb.config().apply(&truth)?
    } else {
        truth
    };
    let path = a.out.join("geometry.safetensors");
    geometry::file::write(&path, &g)?;
    println!("{}", path.display());
    if a.simulate {
        let p = a.simulated.config().predict(&s)?;
        let dir = a.out.join("simulated");
        folder::write(&dir, &p, &FolderWriteOptions::default())?;
        println!("{}", dir.display());
    }
    Ok(())
}
