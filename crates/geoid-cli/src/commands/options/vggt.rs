//! VGGT's options (`geoid geometry` and `geoid run`).

use std::path::PathBuf;

use geoid_method::config::{self, VggtSettings};

/// How images meet the VGGT grid.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum GridMode {
    /// Longer side to --width, padded to a square with white: the whole image is kept.
    Pad,
    /// Width to --width, centre-cropped in height to at most --width (the reference demo's).
    Crop,
}

/// VGGT settings.
#[derive(clap::Args, Clone)]
pub struct VggtArgs {
    /// A VGGT config JSON (the fields of the reference model; `{"config": {...}}` also works).
    /// Default: VGGT-1B.
    #[arg(long, value_name = "FILE")]
    pub vggt_config: Option<PathBuf>,
    /// Grid mode.
    #[arg(long, value_enum, default_value = "pad")]
    pub mode: GridMode,
    /// Grid width in pixels (a multiple of 14).
    #[arg(long, default_value_t = config::VGGT_WIDTH)]
    pub width: i64,
    /// VGGT's precision: f32, or bf16 / f16 on a GPU, run as the reference's autocast (the
    /// aggregator's linear layers and attention in low precision, norms, residuals and the
    /// heads in f32). auto: as the reference picks it, bf16 on GPUs of compute capability 8 and
    /// up, f16 below, f32 on the CPU.
    #[arg(long, default_value_t = VggtSettings::default().precision)]
    pub vggt_precision: String,
}

impl VggtArgs {
    /// The library's settings, with the weights given by their own option.
    pub fn settings(&self, weights: &str) -> VggtSettings {
        VggtSettings {
            weights: weights.to_string(),
            config: self.vggt_config.clone(),
            mode: match self.mode {
                GridMode::Pad => config::GridMode::Pad,
                GridMode::Crop => config::GridMode::Crop,
            },
            width: self.width,
            precision: self.vggt_precision.clone(),
        }
    }
}
