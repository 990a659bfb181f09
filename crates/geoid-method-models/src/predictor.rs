//! The predictor a run's passes use: its settings resolved against the model's and the paper's
//! defaults, checked before the slow load, loaded, and fingerprinted so that views written by
//! different processes can be checked to belong together.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use geoid_core::io::image::PngBits;
use geoid_core::io::manifest::Fingerprint;
use geoid_models::device::{check_precision, parse_device, Precision};
use geoid_models::noise::NoiseFile;
use geoid_models::pipelines::rgbx::Aov;
use geoid_models::predict::{list_images, InputImage, NoiseSource};
use geoid_models::predictor::{Checkpoint, Predictor, PredictorKind, PredictorOptions};

use geoid_method::config::ModelSettings;

/// The largest processing resolution accepted: 8 x the paper's 512. The first attention
/// layer's scores grow with the fourth power of the side (at 4096, a 512 x 512 latent, 262 k
/// tokens attend to each other), so beyond this no machine holds a pass.
const MAX_RESOLUTION: i64 = 4096;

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

/// A run's predictor settings, resolved, checked and loaded.
pub trait Model {
    /// The predictor asked for.
    fn kind(&self) -> PredictorKind;
    /// The weights asked for, the model's Hub id, or `embedded`.
    fn weights(&self) -> &str;
    /// The model folder: the weights asked for (a folder or a Hub id), else the model's Hub
    /// id, else the embedded model unpacked.
    fn root(&self) -> Result<PathBuf>;
    /// The steps and resolution of the paper's runs of this predictor, unless overridden.
    fn paper_steps_and_resolution(&self) -> (usize, i64);
    /// The run options; `paper` takes the paper's steps and resolution as defaults (guide and
    /// run) instead of the model's own, and then needs a modality the consensus has.
    fn options(&self, paper: bool, batch_size: usize) -> Result<PredictorOptions>;
    /// Checks the device options, lists the images and loads the model (callers check
    /// [`ModelSettings::options`] first, so a mistyped option fails before the slow load).
    fn load(&self, images: &Path) -> Result<Loaded>;
    /// The PNG depth asked for.
    fn png(&self) -> Result<Option<PngBits>>;
    /// The fingerprint of the model and its settings: what a view's maps are made from beside
    /// its photo.
    fn fingerprint(
        &self,
        steps: usize,
        resolution: i64,
        opts: &PredictorOptions,
    ) -> Result<Fingerprint>;
}

/// A factor on the initial noise asked for must be a positive number.
pub(crate) fn check_noise_scale(scale: Option<f64>) -> Result<()> {
    if let Some(s) = scale.filter(|s| !(s.is_finite() && *s > 0.0)) {
        bail!("--noise-scale {s}: the factor on the initial noise must be a positive number (1 samples as the model was trained)");
    }
    Ok(())
}

impl Model for ModelSettings {
    /// The predictor asked for.
    fn kind(&self) -> PredictorKind {
        self.model
    }

    /// The weights asked for, the model's Hub id, or `embedded`.
    fn weights(&self) -> &str {
        self.weights
            .as_deref()
            .unwrap_or(self.kind().hub_id().unwrap_or("embedded"))
    }

    /// The model folder: the weights asked for (a folder or a Hub id), else the model's Hub
    /// id, else the embedded model unpacked.
    fn root(&self) -> Result<PathBuf> {
        let kind = self.kind();
        kind.model_root(self.weights.as_deref(), self.variant.as_deref())
            .with_context(|| format!("finding the {} weights", kind.name()))
    }

    /// The steps and resolution of the paper's runs of this predictor, unless overridden.
    fn paper_steps_and_resolution(&self) -> (usize, i64) {
        (
            self.steps.unwrap_or(self.kind().paper_steps()),
            self.resolution.unwrap_or(self.kind().paper_resolution()),
        )
    }

    /// The run options; `paper` takes the paper's steps and resolution as defaults (guide and
    /// run) instead of the model's own, and then needs a modality the consensus has.
    fn options(&self, paper: bool, batch_size: usize) -> Result<PredictorOptions> {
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
        check_noise_scale(self.noise_scale)?;
        Ok(PredictorOptions {
            steps,
            resolution,
            ensemble: self.ensemble,
            noise_scale: self.noise_scale,
            batch_size,
            aovs,
        })
    }

    /// Checks the device options, lists the images and loads the model (callers check
    /// [`ModelSettings::options`] first, so a mistyped option fails before the slow load).
    fn load(&self, images: &Path) -> Result<Loaded> {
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
    fn png(&self) -> Result<Option<PngBits>> {
        Ok(match self.png_bits {
            0 => None,
            8 => Some(PngBits::Eight),
            16 => Some(PngBits::Sixteen),
            b => bail!("--png-bits {b}: use 8, 16 or 0"),
        })
    }

    /// The fingerprint of the model and its settings: what a view's maps are made from beside
    /// its photo.
    fn fingerprint(
        &self,
        steps: usize,
        resolution: i64,
        opts: &PredictorOptions,
    ) -> Result<Fingerprint> {
        let kind = self.kind();
        let mut fp = Fingerprint::new();
        fp.str(env!("CARGO_PKG_VERSION"))
            .str(kind.name())
            .str(&self.png_bits.to_string())
            .str(self.weights())
            .str(self.variant.as_deref().unwrap_or(""))
            .str(&format!(
                "{steps} {resolution} {} {:?} {} {:?}",
                self.seed, self.noise, self.precision, opts.aovs
            ));
        // Only where it is not 1, so that runs from before the option keep their stages.
        if opts.ensemble > 1 {
            fp.str(&format!("ensemble {}", opts.ensemble));
        }
        // The model's own scale is in its fingerprinted files.
        if let Some(s) = opts.noise_scale {
            fp.str(&format!("noise scale {s}"));
        }
        if let Some(n) = &self.noise {
            fp.path(n)?;
        }
        // The model's own files (configs and weights), not whatever else its folder holds (the
        // cached text embedding is written there on first use).
        let root = self.root()?;
        for f in kind
            .needed_files(self.variant.as_deref())
            .names()
            .map(|f| root.join(f))
            .filter(|f| f.is_file())
        {
            fp.str(&f.to_string_lossy()).path(&f)?;
        }
        Ok(fp)
    }
}

/// The fingerprint of the photos, by name and content.
pub fn images_fingerprint(images: &[InputImage]) -> Result<Fingerprint> {
    let mut fp = Fingerprint::new();
    for img in images {
        fp.str(&img.name).path(&img.path)?;
    }
    Ok(fp)
}
