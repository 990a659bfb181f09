//! The geometry stage (phase 1): the cameras and points of exactly the run's views, from a
//! given file (matched to the images by name) or from VGGT.

use std::path::Path;

use anyhow::{bail, Context, Result};
use geoid_core::geometry::Geometry;
use geoid_core::grid::ViewGrid;
use geoid_core::io::manifest::Fingerprint;
use geoid_core::rng::SplitMix64;
use geoid_models::device::{check_precision, parse_device, vggt_default_precision, Precision};
use geoid_models::models::vggt::VggtConfig;
use geoid_models::pipelines::vggt::{config_beside, preprocess, weights_file, Mode, VggtGeometry};
use geoid_models::predict::InputImage;
use geoid_models::tch::Device;

use geoid_method::config::{GridMode, VggtSettings};
use geoid_method::inputs::read_geometry;
use geoid_method::progress::Progress;

/// VGGT as the settings ask for it.
pub trait Vggt {
    /// The model config of the weights file `weights`: the one asked for, else the
    /// `config.json` beside the weights (the Hub repo's), else VGGT-1B's.
    fn model_config(&self, weights: &Path) -> Result<VggtConfig>;
    /// The precision VGGT runs at on `device`.
    fn precision_on(&self, device: Device) -> Result<Precision>;
    /// Runs VGGT on `images`.
    fn run(
        &self,
        device: &str,
        images: &[InputImage],
        progress: &mut dyn Progress,
    ) -> Result<Geometry>;
}

impl Vggt for VggtSettings {
    /// The model config of the weights file `weights`: the one asked for, else the
    /// `config.json` beside the weights (the Hub repo's), else VGGT-1B's.
    fn model_config(&self, weights: &Path) -> Result<VggtConfig> {
        match self.config.clone().or_else(|| config_beside(weights)) {
            Some(path) => Ok(VggtConfig::from_file(&path)?),
            None => Ok(VggtConfig::vggt_1b()),
        }
    }

    /// The precision VGGT runs at on `device`.
    fn precision_on(&self, device: Device) -> Result<Precision> {
        let p = match self.precision.as_str() {
            "auto" => vggt_default_precision(device),
            other => Precision::parse(other)?,
        };
        check_precision(device, p)?;
        Ok(p)
    }

    /// Runs VGGT on `images`.
    fn run(
        &self,
        device: &str,
        images: &[InputImage],
        progress: &mut dyn Progress,
    ) -> Result<Geometry> {
        let weights = &self.weights;
        let file = weights_file(weights)
            .with_context(|| format!("finding the VGGT weights ({weights})"))?;
        let cfg = self.model_config(&file)?;
        let device = parse_device(device)?;
        let precision = self.precision_on(device)?;
        progress.start("loading VGGT", None);
        let model = VggtGeometry::load(&file, &cfg, device, precision)?;
        progress.message(&format!("VGGT on {} views", images.len()));
        let mode = match self.mode {
            GridMode::Pad => Mode::Pad,
            GridMode::Crop => Mode::Crop,
        };
        let (batch, views) = preprocess(images, mode, self.width, cfg.patch_size)?;
        let g = model.geometry(&batch, views)?;
        progress.finish();
        Ok(g)
    }
}

/// The images to use: all, or `views` drawn with the seed (sorted by name again).
pub fn select(images: Vec<InputImage>, views: Option<usize>, seed: u64) -> Result<Vec<InputImage>> {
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

/// The geometry in `source` of exactly `images`, by name.
pub fn from_file(source: &Path, images: &[InputImage]) -> Result<Geometry> {
    let mut g = read_geometry(source, None)?;
    // A file without view names (a VGGT npz) covers the images in their sorted order.
    let unnamed = g
        .views
        .iter()
        .enumerate()
        .all(|(i, v)| v.name == ViewGrid::default_name(i));
    if unnamed && g.num_views() == images.len() {
        tracing::warn!(
            "{}: views carry no names or grid maps; taken to be the {} images in sorted order, each grid covering its whole image",
            source.display(),
            images.len()
        );
        let (gw, gh) = (g.width, g.height);
        for (v, img) in g.views.iter_mut().zip(images) {
            let photo = geoid_core::io::image::read_image(&img.path)?;
            *v = ViewGrid::whole_image(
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

/// The stage's key: the views used, by name, and the file or the VGGT weights and settings
/// they come from (`images`: the photos' fingerprint; `device`: where VGGT would run).
pub fn key(
    source: Option<&Path>,
    vggt: &VggtSettings,
    device: &str,
    names: &[String],
    images: &Fingerprint,
) -> Result<String> {
    let mut fp = Fingerprint::new();
    fp.str(env!("CARGO_PKG_VERSION")).str(&names.join("\n"));
    match source {
        Some(g) => {
            fp.str("file").path(g)?;
            // A COLMAP model folder brings its dense depth maps from the workspace beside it.
            let depth = g.parent().map(|p| p.join("stereo").join("depth_maps"));
            if let Some(d) = depth.filter(|d| g.is_dir() && d.is_dir()) {
                fp.path(&d)?;
            }
        }
        None => {
            let file = weights_file(&vggt.weights)?;
            fp.str("vggt").str(&images.hex()).path(&file)?.str(&format!(
                "{:?} {:?} {} {:?}",
                vggt.model_config(&file)?,
                vggt.mode,
                vggt.width,
                vggt.precision_on(parse_device(device)?)?
            ));
        }
    }
    Ok(fp.hex())
}

#[cfg(test)]
mod tests {
    use geoid_method::config::{VGGT_1B, VGGT_WIDTH};

    #[test]
    fn the_engine_free_defaults_are_the_pipelines() {
        assert_eq!(VGGT_1B, geoid_models::pipelines::vggt::VGGT_1B);
        assert_eq!(VGGT_WIDTH, geoid_models::pipelines::vggt::WIDTH);
    }
}
