//! How each predictor of [`PredictorKind`] (listed, with its names and the paper's settings,
//! in geoid-core) is found and loaded. A new predictor is a file implementing
//! [`IntrinsicModel`], a row in geoid-core's list and one here.

use std::path::{Path, PathBuf};

pub use geoid_core::predictors::{PredictorKind, PAPER_RESOLUTION};
use tch::Device;

use super::model::IntrinsicModel;
use crate::device::Precision;
use crate::error::Result;
use crate::hub::ModelFiles;
use crate::pipelines::marigold::{self, Marigold};
use crate::pipelines::pixel::{self, PixelIid};
use crate::pipelines::rgbx::{self, RgbX};

type Load = fn(&Path, Device, Precision, Option<&str>) -> Result<Box<dyn IntrinsicModel>>;
type Random = fn(Device, Precision) -> Result<Box<dyn IntrinsicModel>>;

/// How one predictor's folder is checked and loaded.
struct Loader {
    needed_files: fn(Option<&str>) -> ModelFiles,
    load: Load,
    random: Random,
}

fn boxed<M: IntrinsicModel + 'static>(m: M) -> Box<dyn IntrinsicModel> {
    Box::new(m)
}

const MARIGOLD: Loader = Loader {
    needed_files: marigold::needed_files,
    load: |root, device, precision, variant| {
        Marigold::load(root, device, precision, variant).map(boxed)
    },
    random: |device, precision| Marigold::random(device, precision).map(boxed),
};

const RGBX: Loader = Loader {
    needed_files: rgbx::needed_files,
    load: |root, device, precision, variant| {
        RgbX::load(root, device, precision, variant).map(boxed)
    },
    random: |device, precision| RgbX::random(device, precision).map(boxed),
};

/// The pixel model has no random variant: its embedded weights stand in.
const PIXEL: Loader = Loader {
    needed_files: |_| pixel::needed_files(),
    load: |root, device, precision, _| PixelIid::load(root, device, precision).map(boxed),
    random: |device, precision| {
        PixelIid::load(&pixel::embedded_root()?, device, precision).map(boxed)
    },
};

fn loader(kind: PredictorKind) -> &'static Loader {
    match kind {
        PredictorKind::Marigold => &MARIGOLD,
        PredictorKind::RgbX => &RGBX,
        PredictorKind::Pixel => &PIXEL,
    }
}

/// A predictor's checkpoint: the files of its folder, where the folder is, how it loads.
pub trait Checkpoint {
    /// The files a model folder must have, with the weights `variant` asked for.
    fn needed_files(self, variant: Option<&str>) -> ModelFiles;
    /// The model folder: `weights` (a folder or a Hub id through the Hugging Face cache),
    /// else the model's Hub id, else the embedded pixel model unpacked.
    fn model_root(self, weights: Option<&str>, variant: Option<&str>) -> Result<PathBuf>;
    /// Loads the model folder `root` onto `device` at `precision`, preferring weights of
    /// `variant` (e.g. `fp16`) where the model has such files.
    fn load(
        self,
        root: &Path,
        device: Device,
        precision: Precision,
        variant: Option<&str>,
    ) -> Result<Box<dyn IntrinsicModel>>;
    /// The full-size architecture with random weights, for benchmarks (the pixel model: its
    /// embedded weights).
    fn random(self, device: Device, precision: Precision) -> Result<Box<dyn IntrinsicModel>>;
}

impl Checkpoint for PredictorKind {
    fn needed_files(self, variant: Option<&str>) -> ModelFiles {
        (loader(self).needed_files)(variant)
    }

    fn model_root(self, weights: Option<&str>, variant: Option<&str>) -> Result<PathBuf> {
        match weights.or(self.hub_id()) {
            Some(spec) => crate::hub::resolve(spec, &self.needed_files(variant)),
            None => pixel::embedded_root(),
        }
    }

    fn load(
        self,
        root: &Path,
        device: Device,
        precision: Precision,
        variant: Option<&str>,
    ) -> Result<Box<dyn IntrinsicModel>> {
        (loader(self).load)(root, device, precision, variant)
    }

    fn random(self, device: Device, precision: Precision) -> Result<Box<dyn IntrinsicModel>> {
        (loader(self).random)(device, precision)
    }
}
