//! `geoid run`: the whole method as one command - geometry, unguided predictions, consensus,
//! guided predictions, evaluation of both on the held-out voxels. Every stage records a
//! fingerprint of its inputs and settings in OUT/manifest.json and is skipped on a rerun when
//! that is unchanged and its outputs are there, so an interrupted run resumes.
//!
//! `--only STAGE` runs one stage, and `--shard K/N` (or `--view-names`) one shard of a per-view
//! pass, so that a scheduler (the Python package's Ray driver) can spread a scene over
//! machines sharing OUT: geometry, then the unguided shards, then the consensus (which merges
//! the unguided views after checking that every one is there), then the guided shards, then
//! the evaluation. Every view folder records the key it was made with, so a retried or resumed
//! shard only computes the views that are missing.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use geoid_core::consensus::{self, file as consensus_file};
use geoid_core::evaluation::consistency::{consistency, VoxelSet};
use geoid_core::geometry::{self, Geometry};
use geoid_core::io::manifest::{Fingerprint, Manifest};
use geoid_core::rng::SplitMix64;
use geoid_models::pipelines::vggt::{weights_file, VGGT_1B};
use geoid_models::predict::{list_images, InputImage};
use serde::Serialize;

use crate::geometry::VggtArgs;
use crate::guide::GuideConfig;
use crate::predict::{images_fingerprint, model_fingerprint, Loaded, ModelArgs};
use geoid_cli::commands::consensus::Settings;
use geoid_cli::commands::options::GuideArgs;
use geoid_cli::inputs::{check_output, read_geometry, read_predictions, write_json};
use geoid_cli::progress::{bar, spinner};
use geoid_cli::shard::{merge, restrict_consensus, view_key, write_views, ViewSubset};
use geoid_core::io::image::PngBits;
use geoid_models::predict::PredictOutput;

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
    pub only: Option<Stage>,
    /// With --only unguided or --only guided: compute only these views (see --shard K/N and
    /// --view-names), into OUT beside other shards' views.
    #[command(flatten)]
    pub subset: ViewSubset,
}

/// The stages of a run, in order.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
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

impl Stage {
    fn name(self) -> &'static str {
        match self {
            Stage::Geometry => "geometry",
            Stage::Unguided => "unguided",
            Stage::Consensus => "consensus",
            Stage::Guided => "guided",
            Stage::Evaluation => "evaluation",
        }
    }

    /// The stages whose outputs this one reads.
    fn reads(self) -> &'static [Stage] {
        match self {
            Stage::Geometry | Stage::Unguided => &[],
            Stage::Consensus => &[Stage::Geometry, Stage::Unguided],
            Stage::Guided => &[Stage::Consensus],
            Stage::Evaluation => &[Stage::Consensus, Stage::Unguided, Stage::Guided],
        }
    }
}

/// What this run does with a stage.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    /// Compute it (skipped when the manifest says it is done).
    Compute,
    /// Only read it: it must be done (per-view passes: complete on disk, then merged).
    Need,
    /// Leave it alone.
    Skip,
}

fn role(only: Option<Stage>, s: Stage) -> Role {
    match only {
        None => Role::Compute,
        Some(o) if o == s => Role::Compute,
        Some(o) if o.reads().contains(&s) => Role::Need,
        Some(_) => Role::Skip,
    }
}

#[derive(Serialize)]
struct ModalityRow {
    unguided_mad: f64,
    guided_mad: f64,
    change_percent: f64,
}

#[derive(Serialize)]
struct Summary {
    views: Vec<String>,
    model: &'static str,
    weights: String,
    steps: usize,
    processing_resolution: i64,
    optimizer: String,
    lr: f64,
    guide_from: f64,
    grad_through_unet: bool,
    seed: u64,
    voxels: usize,
    heldout_voxels: usize,
    voxels_scored: usize,
    consistency: BTreeMap<String, ModalityRow>,
    seconds: BTreeMap<String, f64>,
    skipped: Vec<String>,
}

/// The images to use: all, or V drawn with the seed (sorted by name again).
fn select(images: Vec<InputImage>, views: Option<usize>, seed: u64) -> Result<Vec<InputImage>> {
    let Some(v) = views else { return Ok(images) };
    if v < 2 {
        bail!("--views {v}: the consensus needs at least 2 views");
    }
    if v >= images.len() {
        return Ok(images);
    }
    // `choose` returns the indices sorted, so the views keep their name order.
    let picked = SplitMix64::new(seed).choose(images.len(), v);
    Ok(picked.into_iter().map(|i| images[i].clone()).collect())
}

/// The geometry of exactly `images`, by name.
fn geometry_of(mut g: Geometry, images: &[InputImage], source: &Path) -> Result<Geometry> {
    // A file without view names (a VGGT npz) covers the images in their sorted order.
    let unnamed = g
        .views
        .iter()
        .enumerate()
        .all(|(i, v)| v.name == geoid_core::grid::ViewGrid::default_name(i));
    if unnamed && g.num_views() == images.len() {
        tracing::warn!(
            "{}: views carry no names or grid maps; taken to be the {} images in sorted order, each grid covering its whole image",
            source.display(),
            images.len()
        );
        let (gw, gh) = (g.width, g.height);
        for (v, img) in g.views.iter_mut().zip(images) {
            let photo = geoid_core::io::image::read_image(&img.path)?;
            *v = geoid_core::grid::ViewGrid::whole_image(
                img.name.clone(),
                photo.width as u32,
                photo.height as u32,
                gw,
                gh,
            );
        }
    }
    let idx = images
        .iter()
        .map(|img| {
            g.views
                .iter()
                .position(|v| v.name == img.name)
                .with_context(|| {
                    format!(
                        "{}: no view named '{}' (views are matched to images by file stem)",
                        source.display(),
                        img.name
                    )
                })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(g.select(&idx))
}

/// The fingerprint of the geometry stage: the views used, by name, and the file or the VGGT
/// weights and settings they come from.
fn geometry_key(a: &Args, names: &[String], fp_images: &Fingerprint) -> Result<String> {
    let mut fp_geometry = Fingerprint::new();
    fp_geometry
        .str(env!("CARGO_PKG_VERSION"))
        .str(&names.join("\n"));
    match &a.geometry {
        Some(g) => {
            fp_geometry.str("file").path(g)?;
            // A COLMAP model folder brings its dense depth maps from the workspace beside it.
            let depth = g.parent().map(|p| p.join("stereo").join("depth_maps"));
            if let Some(d) = depth.filter(|d| g.is_dir() && d.is_dir()) {
                fp_geometry.path(&d)?;
            }
        }
        None => {
            let file = weights_file(&a.vggt_weights)?;
            fp_geometry
                .str("vggt")
                .str(&fp_images.hex())
                .path(&file)?
                .str(&format!(
                    "{:?} {:?} {} {:?}",
                    a.vggt.config(&file)?,
                    a.vggt.mode,
                    a.vggt.width,
                    a.vggt
                        .precision(geoid_models::device::parse_device(&a.model.device)?)?
                ));
        }
    }
    Ok(fp_geometry.hex())
}

/// The model, loaded on first use.
fn ensure_loaded<'a>(
    loaded: &'a mut Option<Loaded>,
    args: &ModelArgs,
    images: &Path,
) -> Result<&'a mut Loaded> {
    if loaded.is_none() {
        *loaded = Some(args.load(images)?);
    }
    loaded.as_mut().context("the model is loaded")
}

struct Stages {
    manifest: Manifest,
    out: PathBuf,
    seconds: BTreeMap<String, f64>,
    skipped: Vec<String>,
}

impl Stages {
    /// Runs `f` unless `stage` is done with `key`; records it after.
    fn run(
        &mut self,
        stage: &str,
        key: &str,
        outputs: &[&str],
        f: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<()> {
        if self.done(stage, key) {
            return Ok(());
        }
        // A stage being redone is not done: if this run is interrupted, the next one must not
        // take the half-rewritten outputs for the old ones.
        self.manifest.forget(stage)?;
        let t = Instant::now();
        f(&self.out).with_context(|| format!("stage {stage}"))?;
        let s = t.elapsed().as_secs_f64();
        self.manifest.record(stage, key, outputs, s)?;
        self.seconds.insert(stage.to_string(), s);
        Ok(())
    }

    /// Whether `stage` is done with `key` (then counted as skipped).
    fn done(&mut self, stage: &str, key: &str) -> bool {
        if self.manifest.is_done(stage, key) {
            tracing::info!("{stage}: unchanged, skipped");
            self.skipped.push(stage.to_string());
            self.seconds.insert(stage.to_string(), 0.0);
            return true;
        }
        false
    }

    /// A one-step stage this run reads but does not compute: it must be done.
    fn require(&mut self, stage: Stage, key: &str, images: &Path) -> Result<()> {
        if self.done(stage.name(), key) {
            return Ok(());
        }
        bail!(not_done(stage, images, &self.out))
    }

    /// A per-view pass into `OUT/<stage>`: every view not already there with `key` is computed
    /// by `compute` (given view indices into `names`) and written, then the folder is merged
    /// and the stage recorded. With a subset, only its missing views are computed and written:
    /// no merge, no record, since other shards are still writing. As a stage only read, it is
    /// merged from what shards wrote, or refused naming the missing views.
    #[allow(clippy::too_many_arguments)]
    fn pass(
        &mut self,
        stage: Stage,
        key: &str,
        role: Role,
        subset: &ViewSubset,
        names: &[String],
        images: &Path,
        png: Option<PngBits>,
        compute: impl FnOnce(&[usize]) -> Result<PredictOutput>,
    ) -> Result<()> {
        let name = stage.name();
        let dir = self.out.join(name);
        let out = self.out.clone();
        let produce = |missing: &[String]| {
            format!(
                "geoid run {} --out {} --only {name} --view-names {} (with this run's other options)",
                images.display(),
                out.display(),
                missing.join(",")
            )
        };
        let todo = |picked: Vec<usize>| -> Vec<usize> {
            picked
                .into_iter()
                .filter(|&i| view_key(&dir, &names[i]).as_deref() != Some(key))
                .collect()
        };
        match role {
            Role::Skip => Ok(()),
            Role::Need => self.run(name, key, &[name], |_| {
                merge(&dir, names, Some(key), &produce).map(|_| ())
            }),
            Role::Compute if subset.is_some() => {
                if self.done(name, key) {
                    return Ok(());
                }
                let picked = subset.pick(names)?;
                let missing = todo(picked.clone());
                let t = Instant::now();
                write_missing(&dir, &missing, key, png, compute)
                    .with_context(|| format!("stage {name}"))?;
                self.seconds
                    .insert(name.to_string(), t.elapsed().as_secs_f64());
                eprintln!(
                    "{name}: {} of the shard's {} views computed, {} were there; merged by the next stage",
                    missing.len(),
                    picked.len(),
                    picked.len() - missing.len()
                );
                Ok(())
            }
            Role::Compute => self.run(name, key, &[name], |_| {
                write_missing(&dir, &todo((0..names.len()).collect()), key, png, compute)?;
                merge(&dir, names, Some(key), &produce).map(|_| ())
            }),
        }
    }
}

/// The message for a stage that should have been run before.
fn not_done(stage: Stage, images: &Path, out: &Path) -> String {
    format!(
        "stage {0} is not done (or its inputs changed); run it first: geoid run {1} --out {2} --only {0} (with this run's other options)",
        stage.name(),
        images.display(),
        out.display()
    )
}

/// Computes the views `idx` (none: nothing to do) and writes their folders into `dir`.
fn write_missing(
    dir: &Path,
    idx: &[usize],
    key: &str,
    png: Option<PngBits>,
    compute: impl FnOnce(&[usize]) -> Result<PredictOutput>,
) -> Result<()> {
    if idx.is_empty() {
        return Ok(());
    }
    let p = compute(idx)?;
    write_views(dir, &p.predictions, &p.extra, png, key)
}

/// The lock file of an output folder.
const LOCK_FILE: &str = ".geoid-run.lock";

/// Takes the output folder for this run: an OS lock on OUT/.geoid-run.lock, held until the
/// returned file is dropped or the process ends (a crash or kill releases it too), so a second
/// `geoid run` on the same folder stops at once instead of mixing its stages and manifest with
/// this one's. Shards (`shared`) write only their own views and never the manifest, so they
/// share the lock with each other but not with a run that writes the manifest.
fn lock_output(out: &Path, shared: bool) -> Result<std::fs::File> {
    let path = out.join(LOCK_FILE);
    let file =
        std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    let locked = if shared {
        file.try_lock_shared()
    } else {
        file.try_lock()
    };
    match locked {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => bail!(
            "{}: another `geoid run` is writing this folder (it holds {LOCK_FILE}{}); wait for it to finish or choose another --out",
            out.display(),
            if shared { "" } else { ", or shards of a stage are running" }
        ),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("locking {}", path.display()))
        }
    }
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    let mut inputs = vec![a.images.as_path()];
    inputs.extend(a.geometry.as_deref());
    inputs.extend(a.gt.as_deref());
    check_output(&a.out, &inputs)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let sharded = a.subset.is_some();
    if sharded && !matches!(a.only, Some(Stage::Unguided | Stage::Guided)) {
        bail!(
            "--shard and --view-names split a per-view pass: give --only unguided or --only guided \
             (the geometry, the consensus and the evaluation are one step each per scene)"
        );
    }
    let _lock = lock_output(&a.out, sharded)?;
    let roles = |s: Stage| role(a.only, s);
    let kind = a.model.kind();
    let (steps, resolution) = a.model.paper_steps_and_resolution();
    let cfg = a.guide.config(kind, steps)?;
    let png = a.model.png()?;
    let images = select(list_images(&a.images)?, a.views, a.view_seed)?;
    let names: Vec<String> = images.iter().map(|i| i.name.clone()).collect();
    let opts = a.model.options(true, 1, 1)?;
    let mut stages = Stages {
        manifest: Manifest::load(&a.out.join("manifest.json"))?,
        out: a.out.clone(),
        seconds: BTreeMap::new(),
        skipped: Vec::new(),
    };

    let fp_images = images_fingerprint(&images)?;
    let fp_model = model_fingerprint(&a.model, steps, resolution, &opts)?;

    // Geometry: the views used, by name, from the given file or from VGGT.
    if roles(Stage::Geometry) != Role::Skip {
        let geometry_key = geometry_key(&a, &names, &fp_images)?;
        if roles(Stage::Geometry) == Role::Need {
            stages.require(Stage::Geometry, &geometry_key, &a.images)?;
        } else {
            stages.run(
                "geometry",
                &geometry_key,
                &["geometry.safetensors"],
                |out| {
                    let g = match &a.geometry {
                        Some(src) => {
                            let pb = spinner("geometry");
                            let g = geometry_of(read_geometry(src, None)?, &images, src)?;
                            pb.finish_and_clear();
                            g
                        }
                        None => a.vggt.run(&a.vggt_weights, &a.model.device, &images)?,
                    };
                    geometry::file::write(&out.join("geometry.safetensors"), &g)?;
                    Ok(())
                },
            )?;
        }
    }

    // The model is loaded once, and only when a pass has to run.
    let mut loaded: Option<Loaded> = None;

    let unguided_key = Fingerprint::new()
        .str(&fp_images.hex())
        .str(&fp_model.hex())
        .hex();
    stages.pass(
        Stage::Unguided,
        &unguided_key,
        roles(Stage::Unguided),
        &a.subset,
        &names,
        &a.images,
        png,
        |idx| {
            let l = ensure_loaded(&mut loaded, &a.model, &a.images)?;
            let chosen: Vec<InputImage> = idx.iter().map(|&i| images[i].clone()).collect();
            let pb = bar(chosen.len() as u64, "unguided pass");
            let p = l.model.predict(&chosen, &opts, &mut l.noise, |name| {
                pb.set_message(format!("unguided pass ({name})"));
                pb.inc(1);
            })?;
            pb.finish_and_clear();
            Ok(p)
        },
    )?;

    let settings = &a.consensus;
    // The guided pass's key takes the consensus stage's (what the consensus is computed from)
    // rather than the consensus file's bytes, which hold its timings: so the views of a pass
    // carry the same key whichever run, retried or not, wrote its consensus file.
    let mut consensus_stage_key = String::new();
    if roles(Stage::Consensus) != Role::Skip {
        let consensus_key = Fingerprint::new()
            .path(&a.out.join("geometry.safetensors"))
            .and_then(|f| f.path(&a.out.join("unguided")))
            .map(|f| f.str(&format!("{:?}", settings.config())).hex());
        // A stage that only reads the consensus needs it there, inputs and all.
        let consensus_key = match consensus_key {
            Ok(k) => k,
            Err(e) if roles(Stage::Consensus) == Role::Need => {
                return Err(anyhow::Error::from(e).context(not_done(
                    Stage::Consensus,
                    &a.images,
                    &a.out,
                )))
            }
            Err(e) => return Err(e.into()),
        };
        consensus_stage_key.clone_from(&consensus_key);
        if roles(Stage::Consensus) == Role::Need {
            stages.require(Stage::Consensus, &consensus_key, &a.images)?;
        } else {
            stages.run(
                "consensus",
                &consensus_key,
                &["consensus.safetensors", "consensus.json"],
                |out| {
                    let pb = spinner("consensus");
                    let g = geometry::file::read(&out.join("geometry.safetensors"))?;
                    // The folder form: it holds every view whatever their sizes.
                    let p = read_predictions(&out.join("unguided"))?
                        .matched_to(&g.views, &out.join("unguided"))?;
                    let mut c =
                        consensus::run_with_progress(g, &p, &settings.config(), &mut |s| {
                            pb.set_message(s.to_string())
                        })?;
                    let path = out.join("consensus.safetensors");
                    consensus_file::write(&path, &c)?;
                    c.summary.peak_rss_bytes = geoid_cli::inputs::peak_rss_bytes();
                    consensus_file::write_summary(&path, &c.summary)?;
                    pb.finish_and_clear();
                    Ok(())
                },
            )?;
        }
    }

    if roles(Stage::Guided) != Role::Skip {
        let consensus_path = a.out.join("consensus.safetensors");
        let guided_key = Fingerprint::new()
            .str(&consensus_stage_key)
            .str(&fp_images.hex())
            .str(&fp_model.hex())
            .str(&format!("{cfg:?}"))
            .hex();
        stages.pass(
            Stage::Guided,
            &guided_key,
            roles(Stage::Guided),
            &a.subset,
            &names,
            &a.images,
            png,
            |idx| {
                let c = consensus_file::read(&consensus_path)?;
                let mut keep = idx
                    .iter()
                    .map(|&i| {
                        c.views
                            .iter()
                            .position(|v| v.name == names[i])
                            .with_context(|| format!("the consensus has no view `{}`", names[i]))
                    })
                    .collect::<Result<Vec<_>>>()?;
                keep.sort_unstable();
                let c = restrict_consensus(c, &keep);
                let l = ensure_loaded(&mut loaded, &a.model, &a.images)?;
                let pb = bar(keep.len() as u64, "guided pass");
                let (p, _) = l.model.guide(&images, &c, &opts, &cfg, &mut l.noise, |v| {
                    pb.set_message(format!("guided pass ({})", v.name));
                    pb.inc(1);
                })?;
                pb.finish_and_clear();
                Ok(p)
            },
        )?;
    }

    if roles(Stage::Evaluation) != Role::Compute {
        eprintln!(
            "stage {} done in {}",
            a.only.map_or("run", Stage::name),
            a.out.display()
        );
        return Ok(());
    }
    // Evaluation is cheap: always run.
    let t = Instant::now();
    let c = consensus_file::read(&a.out.join("consensus.safetensors"))?;
    let load_pass = |dir: &str| -> Result<_> {
        let path = a.out.join(dir);
        Ok(read_predictions(&path)?.matched_to(&c.views, &path)?)
    };
    let (unguided, guided) = (load_pass("unguided")?, load_pass("guided")?);
    let before = consistency(&c, &unguided, VoxelSet::Heldout)?;
    let after = consistency(&c, &guided, VoxelSet::Heldout)?;
    stages
        .seconds
        .insert("evaluation".into(), t.elapsed().as_secs_f64());
    let rows: BTreeMap<String, ModalityRow> = before
        .modalities
        .iter()
        .filter_map(|(m, b)| {
            after.modalities.get(m).map(|g| {
                (
                    m.clone(),
                    ModalityRow {
                        unguided_mad: b.mad,
                        guided_mad: g.mad,
                        change_percent: 100.0 * (g.mad - b.mad) / b.mad.max(f64::MIN_POSITIVE),
                    },
                )
            })
        })
        .collect();
    println!(
        "{:<10} {:>12} {:>12} {:>9}",
        "modality", "unguided MAD", "guided MAD", "change"
    );
    for (m, r) in &rows {
        println!(
            "{m:<10} {:>12.5} {:>12.5} {:>8.1}%",
            r.unguided_mad, r.guided_mad, r.change_percent
        );
    }
    let summary = Summary {
        views: names,
        model: kind.name(),
        weights: a.model.weights().to_string(),
        steps,
        processing_resolution: resolution,
        optimizer: format!("{:?}", cfg.optimizer),
        lr: cfg.lr,
        guide_from: cfg.guide_from,
        grad_through_unet: cfg.grad_through_unet,
        seed: a.model.seed,
        voxels: c.len(),
        heldout_voxels: c.heldout.iter().filter(|&&h| h).count(),
        voxels_scored: after.voxels_scored,
        consistency: rows,
        seconds: stages.seconds,
        skipped: stages.skipped,
    };
    write_json(&a.out.join("summary.json"), &summary)?;
    let table: Vec<geoid_cli::report::TableRow> = summary
        .consistency
        .iter()
        .map(|(m, r)| (m.clone(), r.unguided_mad, r.guided_mad, r.change_percent))
        .collect();
    let settings = format!(
        "{} views, {} steps at {} px, {} lr {}, guidance from {} of the steps, {} voxels ({} held out, {} scored)",
        summary.views.len(),
        summary.steps,
        summary.processing_resolution,
        summary.optimizer,
        summary.lr,
        summary.guide_from,
        summary.voxels,
        summary.heldout_voxels,
        summary.voxels_scored
    );
    let by_name: Vec<InputImage> = c
        .views
        .iter()
        .filter_map(|v| images.iter().find(|i| i.name == v.name).cloned())
        .collect();
    let truth = match &a.gt {
        Some(path) => Some(read_predictions(path)?.matched_to(&c.views, path)?),
        None => None,
    };
    let passes = geoid_cli::report::Passes {
        unguided: &unguided,
        guided: &guided,
        truth: truth.as_ref(),
    };
    geoid_cli::report::write(&a.out, &by_name, &passes, &table, &settings)?;
    eprintln!(
        "outputs in {}: guided/, unguided/, consensus.safetensors, summary.json, report.html",
        a.out.display()
    );
    Ok(())
}
