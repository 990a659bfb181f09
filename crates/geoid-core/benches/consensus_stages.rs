//! Phase 2 stage by stage, in one process, repeated: the fastest and the median run of each
//! stage on the synthetic room (`geoid bench consensus` times whole fresh processes, with load and
//! peak memory; this one is for comparing changes to a stage on a noisy machine, where the
//! fastest of many in-process repeats moves far less than one fresh run).
//!
//! ```sh
//! cargo bench -p geoid-core --bench consensus_stages -- [VIEWS] [REPEATS]   # 32 7
//! ```

use std::time::Instant;

use geoid_core::consensus::{run, ConsensusConfig, StageSeconds};
use geoid_core::synthetic::{generate, SyntheticConfig};

/// A stage's name and its time in a run's timings.
type Stage = (&'static str, fn(&StageSeconds) -> f64);

fn main() {
    // `cargo bench` passes `--bench`; the numbers are ours.
    let args: Vec<usize> = std::env::args().filter_map(|a| a.parse().ok()).collect();
    let views = args.first().copied().unwrap_or(32);
    let repeats = args.get(1).copied().unwrap_or(7).max(1);
    let t = Instant::now();
    let scene = generate(&SyntheticConfig {
        views,
        ..Default::default()
    });
    eprintln!(
        "{views} views generated in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    let config = ConsensusConfig::default();
    let mut runs: Vec<StageSeconds> = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let geometry = scene.geometry.clone();
        let c = run(geometry, &scene.predictions, &config).expect("the synthetic scene is valid");
        runs.push(c.summary.seconds);
    }
    let stages: [Stage; 6] = [
        ("filter", |s| s.filter),
        ("voxel size", |s| s.voxel_size),
        ("voxels", |s| s.voxels),
        ("consensus", |s| s.consensus),
        ("visibility + targets", |s| s.visibility_targets),
        ("total (no load)", |s| s.total()),
    ];
    println!("{views} views, {repeats} runs: fastest / median seconds");
    for (name, get) in stages {
        let mut t: Vec<f64> = runs.iter().map(get).collect();
        t.sort_by(f64::total_cmp);
        println!("{name:>22}  {:.3} / {:.3}", t[0], t[t.len() / 2]);
    }
}
