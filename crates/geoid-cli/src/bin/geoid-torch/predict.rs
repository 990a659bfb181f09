//! `geoid predict`: a base predictor, unguided, over a folder of photos. The model options and
//! the output writing are shared with `geoid guide` and `geoid run`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use geoid_cli::commands::options::model::ModelArgs;
use geoid_cli::commands::options::subset::ViewSubsetArgs;
use geoid_cli::progress::bar;
use geoid_core::io::image::PngBits;
use geoid_method::config::ModelSettings;
use geoid_method::inputs::{check_output, write_json};
use geoid_method::shard::{merge, write_views, ViewSubset};
use geoid_method_models::predictor::{images_fingerprint, Model as _};
use geoid_models::predict::{InputImage, PredictOutput};
use serde::Serialize;

/// The images `subset` picks, in their order.
pub fn pick_images(images: &[InputImage], subset: &ViewSubset) -> Result<Vec<InputImage>> {
    let names: Vec<String> = images.iter().map(|i| i.name.clone()).collect();
    Ok(subset
        .pick(&names)?
        .into_iter()
        .map(|i| images[i].clone())
        .collect())
}

/// Writes a pass: every view's folder (see [`geoid_method::shard`]), then - for the whole pass,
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
    /// Samples through the UNet at once (views x ensemble members; same-size views share a batch).
    #[arg(long, default_value_t = 1)]
    pub batch_size: usize,
    #[command(flatten)]
    pub subset: ViewSubsetArgs,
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
    noise_scale: f64,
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
    check_output(&a.out, &[&a.images])?;
    let m = ModelSettings::from(&a.model);
    let subset = ViewSubset::from(&a.subset);
    let png = m.png()?;
    let opts = m.options(false, a.batch_size)?;
    let mut l = m.load(&a.images)?;
    let steps = l.model.steps(&opts);
    let resolution = l.model.resolution(&opts);
    let images = pick_images(&l.images, &subset)?;
    let n = images.len();
    let key = images_fingerprint(&l.images)?
        .str(&m.fingerprint(steps, resolution, &opts)?.hex())
        .str(&format!("{} {}", m.ensemble, a.batch_size))
        .hex();
    tracing::info!(
        "{n} views, {steps} steps at {resolution} px, ensemble {}",
        m.ensemble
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
        (!subset.is_some()).then_some(all.as_slice()),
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
        ensemble: m.ensemble,
        noise_scale: l.model.noise_scale(&opts),
        seed: a.model.noise.is_none().then_some(a.model.seed),
        noise_file: a.model.noise.as_ref().map(|p| p.display().to_string()),
        device: l.device.clone(),
        precision: &a.model.precision,
        seconds_load: l.seconds_load,
        seconds_predict,
        seconds_per_view: seconds_predict / n.max(1) as f64,
    };
    write_json(&a.out.join(summary_name("predict", &subset)), &summary)?;
    eprintln!(
        "{n} views in {seconds_predict:.1} s ({:.2} s per view); predictions in {}",
        summary.seconds_per_view,
        a.out.display()
    );
    if subset.is_some() {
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
