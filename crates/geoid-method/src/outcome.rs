//! What a run did, for its front end to show: the library prints nothing.

use serde::Serialize;

use crate::evaluation::Summary;
use crate::pass::ShardPass;
use crate::stage::Stage;

/// The result of a run.
#[derive(Clone, Debug, Serialize)]
pub struct RunOutcome {
    /// The stage run alone, if one was.
    pub only: Option<Stage>,
    /// What a shard of a per-view pass computed.
    pub shard: Option<ShardPass>,
    /// The evaluation, when it ran.
    pub summary: Option<Summary>,
}
