//! `geoid predict`: a base predictor, unguided, over a folder of photos. The model options and
//! the output writing are shared with `geoid guide` and `geoid run`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use geoid_cli::commands::options::Model;
use geoid_core::io::image::PngBits;
use geoid_core::io::manifest::Fingerprint;
use geoid_models::device::{check_precision, parse_device, Precision};
use geoid_models::noise::NoiseFile;
use geoid_models::pipelines::rgbx::Aov;
use geoid_models::predict::{list_images, InputImage, NoiseSource, PredictOutput};
use geoid_models::predictor::{model_root, Checkpoint, Predictor, PredictorKind, PredictorOptions};
use serde::Serialize;

use geoid_cli::inputs::{check_output, write_json};
use geoid_cli::progress::bar;
use geoid_cli::shard::{merge, write_views, ViewSubset};

/// Options that choose and run the predictor (shared by predict, guide and run).
#[derive(clap::Args, Clone)]
pub struct ModelArgs {
    /// The predictor.
    #[arg(long, value_enum, default_value = "marigold-iid-appearance")]
    pub model: Model,
    /// A local folder in the diffusers layout, or a Hugging Face id resolved through the
    /// Hugging Face cache (HF_HOME, HF_HUB_CACHE; downloaded unless HF_HUB_OFFLINE is set).
    /// Default: the model's own id (prs-eth/marigold-iid-appearance-v1-1, zheng95z/rgb-to-x),
    /// or for --model pixel the embedded model (a folder from `geoid train` replaces it).
    #[arg(long, value_name = "DIR|HUB_ID")]
    pub weights: Option<String>,
    /// Prefer `*.<VARIANT>.safetensors` weights (e.g. fp16) where the folder has them.
    #[arg(long)]
    pub variant: Option<String>,
    /// DDIM steps (default: predict takes the model's, 4 for Marigold IID and 50 for RGB<->X;
    /// guide and run the paper's, 10 and 50).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Longer side of the processing grid in pixels (default: predict takes the model's, 768
    /// for Marigold and 512 for RGB<->X; guide and run the paper's 512); 0 processes at the
    /// input size. Outputs are resized back to the input size.
    #[arg(long)]
    pub resolution: Option<i64>,
    /// RGB<->X only: the modalities to predict, one pass each, from albedo, roughness,
    /// metallic (the three the consensus uses; the default), normal, irradiance.
    #[arg(long, value_name = "LIST")]
    pub modalities: Option<String>,
    /// Seed of the per-view initial noise (each view draws from (seed, its name)).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Initial noise from a safetensors file instead: one tensor per view named by its image
    /// stem on the processing grid's latent size - Marigold [8, h/8, w/8] (or [E, 8, h/8, w/8]
    /// with --ensemble E), RGB<->X [5, 4, h/8, w/8] (one per modality in the order albedo,
    /// normal, roughness, metallic, irradiance) - or a single tensor `noise` [S, ...] in sorted
    /// image order.
    #[arg(long, value_name = "FILE")]
    pub noise: Option<PathBuf>,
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

/// The loaded predictor and what it runs on.
pub struct Loaded {
    /// The model.
    pub model: Predictor,
    /// Where its weights are.
    pub root: PathBuf,
    /// The images, sorted by name.
    pub images: Vec<InputImage>,
    /// The noise source.
    pub noise: NoiseSource,
    /// Seconds spent loading.
    pub seconds_load: f64,
    /// Device, for the summary.
    pub device: String,
}

/// The largest processing resolution accepted: 8 x the paper's 512. The first attention
/// layer's scores grow with the fourth power of the side (at 4096, a 512 x 512 latent, 262 k
/// tokens attend to each other), so beyond this no machine holds a pass.
const MAX_RESOLUTION: i64 = 4096;

impl ModelArgs {
    /// The predictor asked for.
    pub fn kind(&self) -> PredictorKind {
        self.model.kind()
    }

    /// The weights asked for, the model's Hub id, or `embedded`.
    pub fn weights(&self) -> &str {
        self.weights
            .as_deref()
            .unwrap_or(self.kind().hub_id().unwrap_or("embedded"))
    }

    /// The model folder: --weights (a folder or a Hub id), else the model's Hub id, else the
    /// embedded model unpacked.
    pub fn root(&self) -> Result<PathBuf> {
        let kind = self.kind();
        model_root(kind, self.weights.as_deref(), self.variant.as_deref())
            .with_context(|| format!("finding the {} weights", kind.name()))
    }

    /// The steps and resolution of the paper's runs of this predictor, unless overridden.
    pub fn paper_steps_and_resolution(&self) -> (usize, i64) {
        (
            self.steps.unwrap_or(self.kind().paper_steps()),
            self.resolution.unwrap_or(self.kind().paper_resolution()),
        )
    }

    /// The run options; `paper` takes the paper's steps and resolution as defaults (guide and
    /// run) instead of the model's own, and then needs a modality the consensus has.
    pub fn options(
        &self,
        paper: bool,
        ensemble: usize,
        batch_size: usize,
    ) -> Result<PredictorOptions> {
        let kind = self.kind();
        let aovs = match (&self.modalities, kind) {
            (None, _) => Vec::new(),
            (Some(list), PredictorKind::RgbX) => Aov::parse_list(list)?,
            (Some(_), PredictorKind::Marigold | PredictorKind::Pixel) => {
                bail!("--modalities is RGB<->X's (--model rgbx); Marigold and the pixel model predict albedo, roughness and metallic together")
            }
        };
        if paper && !aovs.is_empty() && aovs.iter().all(|a| a.modality().is_none()) {
            bail!("--modalities {}: guidance needs albedo, roughness or metallic (normal and irradiance have no consensus)", self.modalities.as_deref().unwrap_or(""));
        }
        let (steps, resolution) = if paper {
            let (s, r) = self.paper_steps_and_resolution();
            (Some(s), Some(r))
        } else {
            (self.steps, self.resolution)
        };
        if let Some(r) = resolution.filter(|r| !(0..=MAX_RESOLUTION).contains(r)) {
            bail!(
                "--resolution {r}: the processing grid's longer side must lie in 0 (the input size) to \
                 {MAX_RESOLUTION}; the models were trained at 512-768, and the UNet's attention memory grows \
                 with the fourth power of the side"
            );
        }
        if steps == Some(0) {
            bail!("--steps 0: a pass needs at least one DDIM step");
        }
        Ok(PredictorOptions {
            steps,
            resolution,
            ensemble,
            batch_size,
            aovs,
        })
    }

    /// Checks the device options, lists the images and loads the model (callers check
    /// [`ModelArgs::options`] first, so a mistyped option fails before the slow load).
    pub fn load(&self, images: &Path) -> Result<Loaded> {
        let device = parse_device(&self.device)?;
        let precision = Precision::parse(&self.precision)?;
        check_precision(device, precision)?;
        self.png()?;
        let images = list_images(images)?;
        let names: Vec<String> = images.iter().map(|i| i.name.clone()).collect();
        let noise = match &self.noise {
            Some(f) => NoiseSource::File(NoiseFile::open(f, &names)?),
            None => NoiseSource::Seeded(self.seed),
        };
        let t0 = Instant::now();
        let kind = self.kind();
        let root = self.root()?;
        tracing::info!("loading {} onto {device:?} ({precision:?})", root.display());
        let model = Predictor::load(kind, &root, device, precision, self.variant.as_deref())?;
        Ok(Loaded {
            model,
            root,
            images,
            noise,
            seconds_load: t0.elapsed().as_secs_f64(),
            device: format!("{device:?}"),
        })
    }

    /// The PNG depth asked for.
    pub fn png(&self) -> Result<Option<PngBits>> {
        Ok(match self.png_bits {
            0 => None,
            8 => Some(PngBits::Eight),
            16 => Some(PngBits::Sixteen),
            b => bail!("--png-bits {b}: use 8, 16 or 0"),
        })
    }
}

/// The fingerprint of the model and its settings: what a view's maps are made from beside its
/// photo, so that views written by different processes can be checked to belong together.
pub fn model_fingerprint(
    a: &ModelArgs,
    steps: usize,
    resolution: i64,
    opts: &PredictorOptions,
) -> Result<Fingerprint> {
    let kind = a.kind();
    let mut fp = Fingerprint::new();
    fp.str(env!("CARGO_PKG_VERSION"))
        .str(kind.name())
        .str(&a.png_bits.to_string())
        .str(a.weights())
        .str(a.variant.as_deref().unwrap_or(""))
        .str(&format!(
            "{steps} {resolution} {} {:?} {} {:?}",
            a.seed, a.noise, a.precision, opts.aovs
        ));
    if let Some(n) = &a.noise {
        fp.path(n)?;
    }
    // The model's own files (configs and weights), not whatever else its folder holds (the
    // cached text embedding is written there on first use).
    let root = a.root()?;
    for f in kind
        .needed_files(a.variant.as_deref())
        .names()
        .map(|f| root.join(f))
        .filter(|f| f.is_file())
    {
        fp.str(&f.to_string_lossy()).path(&f)?;
    }
    Ok(fp)
}

/// The fingerprint of the photos, by name and content.
pub fn images_fingerprint(images: &[InputImage]) -> Result<Fingerprint> {
    let mut fp = Fingerprint::new();
    for img in images {
        fp.str(&img.name).path(&img.path)?;
    }
    Ok(fp)
}

/// The images `subset` picks, in their order.
pub fn pick_images(images: &[InputImage], subset: &ViewSubset) -> Result<Vec<InputImage>> {
    let names: Vec<String> = images.iter().map(|i| i.name.clone()).collect();
    Ok(subset
        .pick(&names)?
        .into_iter()
        .map(|i| images[i].clone())
        .collect())
}

/// Writes a pass: every view's folder (see [`geoid_cli::shard`]), then - for the whole pass,
/// `names` being all its views in order - the combined views.json and predictions.safetensors
/// (when every view has one size); for a subset only its views' folders.
pub fn write_pass(
    out: &Path,
    output: &PredictOutput,
    png: Option<PngBits>,
    key: &str,
    whole: Option<&[String]>,
) -> Result<()> {
    write_views(out, &output.predictions, &output.extra, png, key)?;
    if let Some(names) = whole {
        merge(out, names, Some(key), &|_| "this command again".into())?;
    }
    Ok(())
}

/// Writes `OUT/<view>/{albedo,roughness,metallic}.{exr,png}` (linear EXR; PNG with albedo
/// sRGB-encoded; RGB<->X's normal and irradiance beside them when asked for) and
/// `OUT/<view>/view.json`, OUT/views.json, OUT/predictions.safetensors (the same maps in one
/// file, when all images have one size) and OUT/predict.json (settings and timings). With
/// --shard or --view-names only those views' folders and `OUT/predict.<shard>.json`; `geoid
/// merge` writes the combined files once every shard is done.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of photos (.png, .jpg, .jpeg; .exr is sRGB-encoded first), taken in sorted
    /// file-name order; each view is named by its file stem.
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Predictions per view, combined by the per-pixel median.
    #[arg(long, default_value_t = 1)]
    pub ensemble: usize,
    /// Samples through the UNet at once (views x ensemble members; same-size views share a batch).
    #[arg(long, default_value_t = 1)]
    pub batch_size: usize,
    #[command(flatten)]
    pub subset: ViewSubset,
}

#[derive(Serialize)]
struct Summary<'a> {
    model: &'a str,
    weights: String,
    modalities: Vec<&'a str>,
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
    if a.ensemble == 0 {
        bail!("--ensemble must be at least 1");
    }
    check_output(&a.out, &[&a.images])?;
    let png = a.model.png()?;
    let opts = a.model.options(false, a.ensemble, a.batch_size)?;
    let mut l = a.model.load(&a.images)?;
    let steps = l.model.steps(&opts);
    let resolution = l.model.resolution(&opts);
    let images = pick_images(&l.images, &a.subset)?;
    let n = images.len();
    let key = images_fingerprint(&l.images)?
        .str(&model_fingerprint(&a.model, steps, resolution, &opts)?.hex())
        .str(&format!("{} {}", a.ensemble, a.batch_size))
        .hex();
    tracing::info!(
        "{n} views, {steps} steps at {resolution} px, ensemble {}",
        a.ensemble
    );
    let t1 = Instant::now();
    let pb = bar(n as u64, "predicting");
    let out = l.model.predict(&images, &opts, &mut l.noise, |name| {
        pb.set_message(format!("predicting ({name})"));
        pb.inc(1);
    })?;
    pb.finish_and_clear();
    let seconds_predict = t1.elapsed().as_secs_f64();
    let all: Vec<String> = l.images.iter().map(|i| i.name.clone()).collect();
    write_pass(
        &a.out,
        &out,
        png,
        &key,
        (!a.subset.is_some()).then_some(all.as_slice()),
    )?;
    let mut modalities: Vec<&str> = out
        .predictions
        .modalities()
        .iter()
        .map(|m| m.name())
        .collect();
    modalities.extend(out.extra.iter().map(|(n, _)| n.as_str()));
    let summary = Summary {
        model: l.model.kind().name(),
        weights: l.root.display().to_string(),
        modalities,
        views: n,
        steps,
        processing_resolution: resolution,
        ensemble: a.ensemble,
        seed: a.model.noise.is_none().then_some(a.model.seed),
        noise_file: a.model.noise.as_ref().map(|p| p.display().to_string()),
        device: l.device.clone(),
        precision: &a.model.precision,
        seconds_load: l.seconds_load,
        seconds_predict,
        seconds_per_view: seconds_predict / n.max(1) as f64,
    };
    write_json(&a.out.join(summary_name("predict", &a.subset)), &summary)?;
    eprintln!(
        "{n} views in {seconds_predict:.1} s ({:.2} s per view); predictions in {}",
        summary.seconds_per_view,
        a.out.display()
    );
    if a.subset.is_some() {
        eprintln!(
            "once every shard is done: geoid merge {} --images {}",
            a.out.display(),
            a.images.display()
        );
    }
    Ok(())
}

/// The summary file of a command: `<command>.json`, or `<command>.<subset>.json` for a subset,
/// so that shards writing into one folder keep their own.
pub fn summary_name(command: &str, subset: &ViewSubset) -> String {
    if subset.is_some() {
        format!("{command}.{}.json", subset.label())
    } else {
        format!("{command}.json")
    }
}
