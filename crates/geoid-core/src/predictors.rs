//! The base predictors geoid runs, named once: their names on the command line and in
//! summaries, their checkpoints and the settings of the paper's runs (appendix A). Plain
//! data, so the engine-free command line and the Python package can list and describe them
//! without linking the models; geoid-models keeps how each is loaded, keyed by this enum.

/// Which predictor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PredictorKind {
    /// Marigold IID Appearance v1.1: albedo, roughness, metallicity from one joint pass.
    Marigold,
    /// RGB<->X: one text-conditioned pass per AOV.
    RgbX,
    /// geoid's small pixel-space model, trained on procedural renders (embedded in the binary).
    Pixel,
}

/// What geoid knows of one predictor without its weights.
struct Entry {
    name: &'static str,
    aliases: &'static [&'static str],
    about: &'static str,
    hub_id: Option<&'static str>,
    paper_steps: usize,
    paper_lr: f64,
    guide_from: f64,
    estimator: Estimator,
    paper_resolution: i64,
}

use crate::consensus::Estimator;
use crate::guidance::GUIDE_FROM;

/// The Hub id of the Marigold checkpoint the paper uses.
pub const MARIGOLD_IID_APPEARANCE: &str = "prs-eth/marigold-iid-appearance-v1-1";

/// The Hub id of RGB<->X.
pub const RGB_TO_X: &str = "zheng95z/rgb-to-x";

/// The processing resolution of the paper's runs, for both published predictors.
pub const PAPER_RESOLUTION: i64 = 512;

const MARIGOLD: Entry = Entry {
    name: "marigold-iid-appearance",
    aliases: &["marigold"],
    about: "Marigold IID Appearance v1.1 (prs-eth/marigold-iid-appearance-v1-1): albedo, roughness and metallicity from one pass",
    hub_id: Some(MARIGOLD_IID_APPEARANCE),
    paper_steps: 10,
    paper_lr: 50.0,
    guide_from: GUIDE_FROM,
    estimator: Estimator::Median,
    paper_resolution: PAPER_RESOLUTION,
};

const RGBX: Entry = Entry {
    name: "rgbx",
    aliases: &[],
    about: "RGB<->X (zheng95z/rgb-to-x): one text-conditioned pass per modality (--modalities)",
    hub_id: Some(RGB_TO_X),
    paper_steps: 50,
    paper_lr: 10.0,
    guide_from: GUIDE_FROM,
    estimator: Estimator::Median,
    paper_resolution: PAPER_RESOLUTION,
};

/// The pixel model's own defaults (its latent is the maps themselves, in [-1, 1]): 10 steps
/// at its 96 px training scale; Adam at lr 0.02 on the last half of the steps and the mean
/// estimator, chosen on the validation scenes (`scripts/tune-pixel.sh`,
/// docs/bench/pixel/tuning.md and tuning-margin.md): lr 0.05 costs albedo PSNR nearly
/// everywhere, 0.005 leaves the MAD within 20 % of unguided, the early steps guided cost
/// PSNR where the same lr on the later half does not (every validation row within 0.02 dB,
/// against 0.13 dB at lr 0.01 from a fifth), and with this model's few, jointly wrong views
/// the median picks one view's value where the mean averages them (-0.7 dB against -0.04 on
/// the study).
const PIXEL: Entry = Entry {
    name: "pixel",
    aliases: &[],
    about: "geoid's small pixel-space model (2 M parameters, 96 px), trained on procedural renders and embedded in the binary: the whole method with no download, in seconds on a CPU",
    hub_id: None,
    paper_steps: 10,
    paper_lr: 0.02,
    guide_from: 0.5,
    estimator: Estimator::Mean,
    paper_resolution: 96,
};

impl PredictorKind {
    /// Every predictor, in the order `--help` lists them.
    pub const ALL: [PredictorKind; 3] = [
        PredictorKind::Marigold,
        PredictorKind::RgbX,
        PredictorKind::Pixel,
    ];

    const fn entry(self) -> &'static Entry {
        match self {
            PredictorKind::Marigold => &MARIGOLD,
            PredictorKind::RgbX => &RGBX,
            PredictorKind::Pixel => &PIXEL,
        }
    }

    /// The name in options, summaries and logs.
    pub const fn name(self) -> &'static str {
        self.entry().name
    }

    /// Other names the command line takes for it.
    pub const fn aliases(self) -> &'static [&'static str] {
        self.entry().aliases
    }

    /// One line for `--help`.
    pub const fn about(self) -> &'static str {
        self.entry().about
    }

    /// The predictor of that name or alias.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == name || k.aliases().contains(&name))
    }

    /// The Hub id of the paper's checkpoint (`None`: the model is embedded).
    pub const fn hub_id(self) -> Option<&'static str> {
        self.entry().hub_id
    }

    /// DDIM steps of the paper's runs: 10 for Marigold, 50 for RGB<->X; the pixel model's
    /// own default.
    pub const fn paper_steps(self) -> usize {
        self.entry().paper_steps
    }

    /// Guidance learning rate of the paper's runs: 50 for Marigold, 10 for RGB<->X; the
    /// pixel model's measured choice.
    pub const fn paper_lr(self) -> f64 {
        self.entry().paper_lr
    }

    /// Share of the steps left unguided at the start: the paper's 0.2 (guidance on the last
    /// 80 %) for the published predictors; the pixel model's choice on the validation scenes.
    pub const fn default_guide_from(self) -> f64 {
        self.entry().guide_from
    }

    /// The voxel estimator of a run with this predictor: the paper's weighted median for the
    /// published predictors, the mean for the pixel model (`--estimator median` is the
    /// paper's method with it). A consensus made without a predictor takes the paper's.
    pub const fn default_estimator(self) -> Estimator {
        self.entry().estimator
    }

    /// Processing resolution of the paper's runs (512); the pixel model's training scale.
    pub const fn paper_resolution(self) -> i64 {
        self.entry().paper_resolution
    }
}

/// Written by name, as on the command line, so run configurations read like its flags.
impl serde::Serialize for PredictorKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for PredictorKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        PredictorKind::from_name(&name).ok_or_else(|| {
            let known: Vec<&str> = PredictorKind::ALL.iter().map(|k| k.name()).collect();
            serde::de::Error::custom(format!(
                "unknown predictor '{name}'; geoid knows {}",
                known.join(", ")
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_aliases_find_their_predictor_and_nothing_else() {
        for k in PredictorKind::ALL {
            assert_eq!(PredictorKind::from_name(k.name()), Some(k));
        }
        assert_eq!(
            PredictorKind::from_name("marigold"),
            Some(PredictorKind::Marigold)
        );
        assert_eq!(PredictorKind::from_name("Marigold"), None);
        assert_eq!(PredictorKind::from_name("rgb-to-x"), None);
        // Appendix A: Marigold 10 steps at lr 50, RGB<->X 50 steps at lr 10, both at 512.
        let paper = |k: PredictorKind| (k.paper_steps(), k.paper_lr(), k.paper_resolution());
        assert_eq!(paper(PredictorKind::Marigold), (10, 50.0, 512));
        assert_eq!(paper(PredictorKind::RgbX), (50, 10.0, 512));
        assert_eq!(PredictorKind::Pixel.hub_id(), None);
        // The pixel model's own, chosen on the validation scenes (docs/bench/pixel/tuning.md).
        assert_eq!(paper(PredictorKind::Pixel), (10, 0.02, 96));
        for k in [PredictorKind::Marigold, PredictorKind::RgbX] {
            assert_eq!(k.default_guide_from(), 0.2, "{k:?}");
        }
        assert_eq!(PredictorKind::Pixel.default_guide_from(), 0.5);
        assert_eq!(
            PredictorKind::Marigold.default_estimator(),
            Estimator::Median
        );
        assert_eq!(PredictorKind::RgbX.default_estimator(), Estimator::Median);
        assert_eq!(PredictorKind::Pixel.default_estimator(), Estimator::Mean);
    }

    #[test]
    fn configurations_name_the_predictor_as_the_command_line_does() {
        let text = serde_json::to_string(&PredictorKind::RgbX).unwrap();
        assert_eq!(text, "\"rgbx\"");
        let back: PredictorKind = serde_json::from_str("\"marigold\"").unwrap();
        assert_eq!(back, PredictorKind::Marigold);
        let err = serde_json::from_str::<PredictorKind>("\"sd\"").unwrap_err();
        assert!(
            err.to_string().contains(
                "unknown predictor 'sd'; geoid knows marigold-iid-appearance, rgbx, pixel"
            ),
            "{err}"
        );
    }
}
