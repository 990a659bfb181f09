//! The stages of a run in the paper's order, and what each reads: a stage run alone (`only`)
//! needs the ones it reads done, which is how a scheduler orders them across machines.

use serde::{Deserialize, Serialize};

/// The stages of a run, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Cameras and points of the views (phase 1).
    Geometry,
    /// The unguided pass (per view).
    Unguided,
    /// The voxel consensus (phase 2).
    Consensus,
    /// The guided pass (per view, phase 3).
    Guided,
    /// The held-out consistency of both passes, summary.json and report.html.
    Evaluation,
}

impl Stage {
    /// The name in the manifest, the output folders and messages.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Geometry => "geometry",
            Stage::Unguided => "unguided",
            Stage::Consensus => "consensus",
            Stage::Guided => "guided",
            Stage::Evaluation => "evaluation",
        }
    }

    /// The stages whose outputs this one reads.
    pub fn reads(self) -> &'static [Stage] {
        match self {
            Stage::Geometry | Stage::Unguided => &[],
            Stage::Consensus => &[Stage::Geometry, Stage::Unguided],
            Stage::Guided => &[Stage::Consensus],
            Stage::Evaluation => &[Stage::Consensus, Stage::Unguided, Stage::Guided],
        }
    }
}

/// What a run does with a stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Compute it (skipped when the manifest says it is done).
    Compute,
    /// Only read it: it must be done (per-view passes: complete on disk, then merged).
    Need,
    /// Leave it alone.
    Skip,
}

impl Role {
    /// The role of `stage` in a run of `only` (`None`: every stage).
    pub fn of(stage: Stage, only: Option<Stage>) -> Role {
        match only {
            None => Role::Compute,
            Some(o) if o == stage => Role::Compute,
            Some(o) if o.reads().contains(&stage) => Role::Need,
            Some(_) => Role::Skip,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stage_alone_needs_what_it_reads_and_skips_the_rest() {
        assert_eq!(Role::of(Stage::Guided, None), Role::Compute);
        assert_eq!(Role::of(Stage::Consensus, Some(Stage::Guided)), Role::Need);
        assert_eq!(Role::of(Stage::Unguided, Some(Stage::Guided)), Role::Skip);
        assert_eq!(Role::of(Stage::Guided, Some(Stage::Guided)), Role::Compute);
    }
}
