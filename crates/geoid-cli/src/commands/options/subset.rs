//! `--shard K/N` and `--view-names`: which of a per-view pass's views one process computes.

use geoid_method::shard::{Shard, ViewSubset};

/// Which of a stage's views this process computes: all (the default), one shard, or a list.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ViewSubsetArgs {
    /// Compute only shard K of N of the views (1-based; contiguous in name order), writing just
    /// their folders, so that N processes - on N machines sharing the output folder - split
    /// the pass. A merge (`geoid merge`, or the next stage of `geoid run`) then checks every
    /// view is there and writes the combined files.
    #[arg(long, value_name = "K/N", conflicts_with = "view_names")]
    pub shard: Option<Shard>,
    /// Compute only these views (comma-separated image stems), like --shard.
    #[arg(long, value_name = "LIST")]
    pub view_names: Option<String>,
}

impl From<&ViewSubsetArgs> for ViewSubset {
    fn from(a: &ViewSubsetArgs) -> Self {
        ViewSubset {
            shard: a.shard,
            view_names: a.view_names.clone(),
        }
    }
}
