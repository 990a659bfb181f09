//! `geoid run`: the whole method as one command (geoid_method::run does the work: stages,
//! skip by fingerprint, manifest, lock, shards). This file maps the flags onto a
//! [`RunConfig`] and prints what the run did.
//!
//! `--only STAGE` runs one stage, and `--shard K/N` (or `--view-names`) one shard of a per-view
//! pass, so that a scheduler (the Python package's Ray driver) can spread a scene over
//! machines sharing OUT.

use std::path::PathBuf;

use anyhow::Result;
use geoid_cli::commands::options::consensus::Settings;
use geoid_cli::commands::options::model::ModelArgs;
use geoid_cli::commands::options::subset::ViewSubsetArgs;
use geoid_cli::commands::options::vggt::VggtArgs;
use geoid_cli::commands::options::GuideArgs;
use geoid_cli::progress::Bars;
use geoid_method::config::{ModelSettings, RunConfig, VGGT_1B};
use geoid_method::stage::Stage;

/// Writes OUT/geometry.safetensors (the views used), OUT/unguided/ and OUT/guided/ (per-view
/// EXR + PNG and predictions.safetensors), OUT/consensus.safetensors (+ .json),
/// OUT/summary.json (settings, MAD unguided vs guided per modality, counts, seconds per stage),
/// OUT/report.html (the table and every view's photo beside its unguided and guided maps) and
/// OUT/manifest.json (what each stage was computed from).
#[derive(clap::Args)]
pub struct Args {
    /// Folder of photos of one scene (.png, .jpg, .jpeg), each view named by its file stem.
    #[arg(value_name = "IMAGES")]
    pub images: PathBuf,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Geometry of the views instead of running VGGT: geometry.safetensors, a VGGT
    /// predictions.npz or a COLMAP model folder, with views named by image stem.
    #[arg(long, value_name = "FILE|DIR")]
    pub geometry: Option<PathBuf>,
    /// VGGT weights (without --geometry): a model.safetensors file, a folder holding one, or
    /// a Hugging Face id.
    #[arg(long, value_name = "FILE|DIR|HUB_ID", default_value = VGGT_1B)]
    pub vggt_weights: String,
    #[command(flatten)]
    pub vggt: VggtArgs,
    /// Use V of the images, drawn with --view-seed (default: all).
    #[arg(long, value_name = "V")]
    pub views: Option<usize>,
    /// Seed of the view draw.
    #[arg(long, default_value_t = 0)]
    pub view_seed: u64,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub guide: GuideArgs,
    #[command(flatten)]
    pub consensus: Settings,
    /// True maps (a predictions folder or file, e.g. a rendered scene's gt/): the report shows
    /// them beside the unguided and guided maps, with per-view error maps.
    #[arg(long, value_name = "DIR|FILE")]
    pub gt: Option<PathBuf>,
    /// Run only this stage. The stages it reads must be done: the geometry and the consensus
    /// by an earlier run, the unguided and guided passes at least on disk (every view, from
    /// shards), which this run then merges and records.
    #[arg(long, value_enum, value_name = "STAGE")]
    pub only: Option<StageArg>,
    /// With --only unguided or --only guided: compute only these views (see --shard K/N and
    /// --view-names), into OUT beside other shards' views.
    #[command(flatten)]
    pub subset: ViewSubsetArgs,
}

/// The stages of a run, in order.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum StageArg {
    /// Cameras and points of the views.
    Geometry,
    /// The unguided pass (per view).
    Unguided,
    /// The voxel consensus.
    Consensus,
    /// The guided pass (per view).
    Guided,
    /// The held-out consistency of both passes, summary.json and report.html.
    Evaluation,
}

impl From<StageArg> for Stage {
    fn from(s: StageArg) -> Self {
        match s {
            StageArg::Geometry => Stage::Geometry,
            StageArg::Unguided => Stage::Unguided,
            StageArg::Consensus => Stage::Consensus,
            StageArg::Guided => Stage::Guided,
            StageArg::Evaluation => Stage::Evaluation,
        }
    }
}

impl From<Args> for RunConfig {
    fn from(a: Args) -> Self {
        let model: ModelSettings = (&a.model).into();
        let consensus = a.consensus.config_for(Some(model.model));
        RunConfig {
            vggt: a.vggt.settings(&a.vggt_weights),
            model,
            guide: (&a.guide).into(),
            consensus,
            subset: (&a.subset).into(),
            only: a.only.map(Stage::from),
            images: a.images,
            out: a.out,
            geometry: a.geometry,
            views: a.views,
            view_seed: a.view_seed,
            gt: a.gt,
        }
    }
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let cfg = RunConfig::from(a);
    let outcome = geoid_method_models::run::run(&cfg, &mut Bars::default())?;
    geoid_cli::outcome::print(&outcome, &cfg.out);
    Ok(())
}
