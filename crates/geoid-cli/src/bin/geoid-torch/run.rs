//! `geoid run`: the whole method as one command - geometry, unguided predictions, consensus,
//! guided predictions, evaluation of both on the held-out voxels. Every stage records a
//! fingerprint of its inputs and settings in OUT/manifest.json and is skipped on a rerun when
//! that is unchanged and its outputs are there, so an interrupted run resumes.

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
use crate::predict::{write_predictions, Loaded, ModelArgs};
use geoid_cli::commands::consensus::Settings;
use geoid_cli::commands::options::GuideArgs;
use geoid_cli::inputs::{check_output, read_geometry, read_predictions, write_json};
use geoid_cli::progress::{bar, spinner};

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
        if self.manifest.is_done(stage, key) {
            tracing::info!("{stage}: unchanged, skipped");
            self.skipped.push(stage.to_string());
            self.seconds.insert(stage.to_string(), 0.0);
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
}

/// The lock file of an output folder.
const LOCK_FILE: &str = ".geoid-run.lock";

/// Takes the output folder for this run: an OS lock on OUT/.geoid-run.lock, held until the
/// returned file is dropped or the process ends (a crash or kill releases it too), so a second
/// `geoid run` on the same folder stops at once instead of mixing its stages and manifest with
/// this one's.
fn lock_output(out: &Path) -> Result<std::fs::File> {
    let path = out.join(LOCK_FILE);
    let file =
        std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => bail!(
            "{}: another `geoid run` is writing this folder (it holds {LOCK_FILE}); wait for it to finish or choose another --out",
            out.display()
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
    let _lock = lock_output(&a.out)?;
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

    let mut fp_images = Fingerprint::new();
    for img in &images {
        fp_images.str(&img.name).path(&img.path)?;
    }
    let mut fp_model = Fingerprint::new();
    fp_model
        .str(env!("CARGO_PKG_VERSION"))
        .str(kind.name())
        .str(&a.model.png_bits.to_string())
        .str(a.model.weights())
        .str(a.model.variant.as_deref().unwrap_or(""))
        .str(&format!(
            "{steps} {resolution} {} {:?} {} {:?}",
            a.model.seed, a.model.noise, a.model.precision, opts.aovs
        ));
    if let Some(n) = &a.model.noise {
        fp_model.path(n)?;
    }
    // The model's own files (configs and weights), not whatever else its folder holds (the
    // cached text embedding is written there on first use).
    let root = a.model.root()?;
    for f in kind
        .needed_files(a.model.variant.as_deref())
        .names()
        .map(|f| root.join(f))
        .filter(|f| f.is_file())
    {
        fp_model.str(&f.to_string_lossy()).path(&f)?;
    }

    // Geometry: the views used, by name, from the given file or from VGGT.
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
    let geometry_key = fp_geometry.hex();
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

    // The model is loaded once, and only when a pass has to run.
    let mut loaded: Option<Loaded> = None;

    let unguided_key = Fingerprint::new()
        .str(&fp_images.hex())
        .str(&fp_model.hex())
        .hex();
    stages.run("unguided", &unguided_key, &["unguided"], |out| {
        let l = ensure_loaded(&mut loaded, &a.model, &a.images)?;
        let pb = bar(images.len() as u64, "unguided pass");
        let p = l.model.predict(&images, &opts, &mut l.noise, |name| {
            pb.set_message(format!("unguided pass ({name})"));
            pb.inc(1);
        })?;
        pb.finish_and_clear();
        write_predictions(&out.join("unguided"), &p, png)
    })?;

    let settings = &a.consensus;
    let consensus_key = Fingerprint::new()
        .path(&a.out.join("geometry.safetensors"))?
        .path(&a.out.join("unguided"))?
        .str(&format!("{:?}", settings.config()))
        .hex();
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
            let mut c = consensus::run_with_progress(g, &p, &settings.config(), &mut |s| {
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

    let guided_key = Fingerprint::new()
        .path(&a.out.join("consensus.safetensors"))?
        .str(&fp_images.hex())
        .str(&fp_model.hex())
        .str(&format!("{cfg:?}"))
        .hex();
    stages.run("guided", &guided_key, &["guided"], |out| {
        let c = consensus_file::read(&out.join("consensus.safetensors"))?;
        let l = ensure_loaded(&mut loaded, &a.model, &a.images)?;
        let pb = bar(images.len() as u64, "guided pass");
        let (p, _) = l.model.guide(&images, &c, &opts, &cfg, &mut l.noise, |v| {
            pb.set_message(format!("guided pass ({})", v.name));
            pb.inc(1);
        })?;
        pb.finish_and_clear();
        write_predictions(&out.join("guided"), &p, png)
    })?;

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
