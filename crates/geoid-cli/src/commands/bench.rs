//! `geoid bench`: performance benchmarks, reported on issues (never timed assertions in tests).

use std::path::PathBuf;
use std::process::Command;

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use geoid_core::consensus::{file, StageSeconds, Summary};
use geoid_core::synthetic::SyntheticConfig;
use serde::Serialize;

use crate::progress::bar;
use geoid_method::inputs::write_json;

/// The benchmarks that need no model (`geoid-torch` adds those of the models).
#[derive(Subcommand)]
pub enum CoreBench {
    /// Phase 2 end to end (load, filter, voxel size, voxels, consensus, visibility, targets)
    /// on synthetic scenes of 518x392 geometry and 512-wide predictions, each run in a fresh
    /// `geoid consensus` process so that peak memory is per run; the table gives the stages'
    /// seconds measured inside the process and the whole process's wall time (start-up, file
    /// reads and writes, exit), which is what a user waits for.
    Consensus(ConsensusBench),
    /// Held-out MAD vs view count on a rendered scene (true and perturbed geometry), with the
    /// consensus values written at their targets and their error against the true maps.
    Consistency(Box<super::bench_consistency::ConsistencyBench>),
}

/// Options of `geoid bench consensus`.
#[derive(clap::Args)]
pub struct ConsensusBench {
    /// View counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "4,8,16,32,64,128")]
    pub views: Vec<usize>,
    /// Runs per view count; the table shows medians.
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Where the synthetic inputs go (default: a folder under the system temp dir, removed after).
    #[arg(long, value_name = "DIR")]
    pub workdir: Option<PathBuf>,
    /// Write the results as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write the table as Markdown.
    #[arg(long, value_name = "FILE")]
    pub markdown: Option<PathBuf>,
    /// Relative depth noise of the synthetic geometry (0 = exact; VGGT-like clouds are noisy,
    /// which makes voxels larger and fewer).
    #[arg(long, default_value_t = 0.0)]
    pub depth_noise: f64,
    /// Report whole processes only: each run's wall time from the spawn of `geoid consensus`
    /// to its exit (reading the inputs, writing the consensus file and its JSON included), the
    /// median, fastest and slowest of --runs, and the peak memory - the figures a user sees.
    #[arg(long)]
    pub end_to_end: bool,
    /// Time these inputs instead of synthetic scenes (with --predictions; --views is then
    /// ignored).
    #[arg(long, value_name = "FILE|DIR", requires = "predictions")]
    pub geometry: Option<PathBuf>,
    /// Predictions that go with --geometry.
    #[arg(long, value_name = "FILE|DIR", requires = "geometry")]
    pub predictions: Option<PathBuf>,
}

#[derive(Serialize)]
struct Row {
    views: usize,
    runs: usize,
    points_in: usize,
    points_kept: usize,
    voxels: usize,
    visible_pairs: usize,
    median_seconds: StageSeconds,
    median_total_seconds: f64,
    all_total_seconds: Vec<f64>,
    /// Wall time of the whole `geoid consensus` process, start-up and exit included: what a
    /// user waits for.
    median_process_seconds: f64,
    all_process_seconds: Vec<f64>,
    median_peak_rss_mb: Option<f64>,
}

/// Median (NaN for no values); the benchmarks report medians.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Runs `geoid bench consensus`.
pub fn consensus(a: ConsensusBench) -> Result<()> {
    if a.runs == 0 || a.views.is_empty() {
        bail!("--runs and --views must not be empty");
    }
    let exe = crate::forward::engine_free_exe()?;
    let (workdir, remove) = match &a.workdir {
        Some(d) => (d.clone(), false),
        None => (
            std::env::temp_dir().join(format!("geoid-bench-{}", std::process::id())),
            true,
        ),
    };
    let mut rows = Vec::new();
    let given = a.geometry.clone().zip(a.predictions.clone());
    let views = if given.is_some() {
        vec![0]
    } else {
        a.views.clone()
    };
    let pb = bar((views.len() * a.runs) as u64, "bench consensus");
    for &v in &views {
        let dir = workdir.join(format!("views_{v}"));
        let (geometry, predictions) = match &given {
            Some(inputs) => {
                std::fs::create_dir_all(&dir)?;
                inputs.clone()
            }
            None => {
                let config = SyntheticConfig {
                    views: v,
                    depth_noise: a.depth_noise,
                    ..Default::default()
                };
                let [g, p, _] = super::synth::write_scene(&dir, &config, false, false)?;
                (g, p)
            }
        };
        let out = dir.join("consensus.safetensors");
        let mut summaries: Vec<Summary> = Vec::new();
        let mut process_seconds = Vec::new();
        for _ in 0..a.runs {
            let started = std::time::Instant::now();
            let status = Command::new(&exe)
                .args(["-q", "consensus", "--geometry"])
                .arg(&geometry)
                .arg("--predictions")
                .arg(&predictions)
                .arg("--out")
                .arg(&out)
                .stdout(std::process::Stdio::null())
                .status()
                .context("running geoid consensus")?;
            process_seconds.push(started.elapsed().as_secs_f64());
            if !status.success() {
                bail!("geoid consensus failed on {} views", v);
            }
            let text = std::fs::read_to_string(file::summary_path(&out))?;
            summaries.push(serde_json::from_str(&text)?);
            pb.inc(1);
        }
        let col =
            |f: fn(&StageSeconds) -> f64| median(summaries.iter().map(|s| f(&s.seconds)).collect());
        let first = &summaries[0];
        rows.push(Row {
            views: first.views,
            runs: a.runs,
            points_in: first.points_in,
            points_kept: first.points_kept,
            voxels: first.voxels,
            visible_pairs: first.visible_pairs,
            median_seconds: StageSeconds {
                load: col(|s| s.load),
                filter: col(|s| s.filter),
                voxel_size: col(|s| s.voxel_size),
                voxels: col(|s| s.voxels),
                consensus: col(|s| s.consensus),
                visibility_targets: col(|s| s.visibility_targets),
                write: col(|s| s.write),
            },
            median_total_seconds: col(|s| s.total()),
            all_total_seconds: summaries.iter().map(|s| s.seconds.total()).collect(),
            median_process_seconds: median(process_seconds.clone()),
            all_process_seconds: process_seconds,
            median_peak_rss_mb: summaries
                .iter()
                .map(|s| s.peak_rss_bytes.map(|b| b as f64 / 1_048_576.0))
                .collect::<Option<Vec<f64>>>()
                .map(median),
        });
        if remove {
            std::fs::remove_dir_all(&dir).ok();
        }
    }
    pb.finish_and_clear();
    if remove {
        std::fs::remove_dir_all(&workdir).ok();
    }
    let table = if a.end_to_end {
        end_to_end_markdown(&rows)
    } else {
        markdown(&rows)
    };
    print!("{table}");
    if let Some(p) = &a.markdown {
        geoid_core::io::atomic::write_bytes_atomic(p, table.as_bytes())?;
    }
    if let Some(p) = &a.json {
        write_json(p, &rows)?;
    }
    Ok(())
}

/// The table of `--end-to-end`: whole processes only.
fn end_to_end_markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| views | voxels | runs | **process s (median)** | fastest | slowest | peak RSS MB |\n\
         |---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let (lo, hi) = r
            .all_process_seconds
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &t| {
                (lo.min(t), hi.max(t))
            });
        s += &format!(
            "| {} | {} | {} | **{:.3}** | {:.3} | {:.3} | {} |\n",
            r.views,
            r.voxels,
            r.runs,
            r.median_process_seconds,
            lo,
            hi,
            r.median_peak_rss_mb
                .map_or("-".into(), |m| format!("{m:.0}")),
        );
    }
    s
}

fn markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| views | points | kept | voxels | visible pairs | load | filter | voxel size | voxels | consensus | visibility + targets | **total** | write | **process** | peak RSS MB |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let t = &r.median_seconds;
        s += &format!(
            "| {} | {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | **{:.3}** | {:.3} | **{:.3}** | {} |\n",
            r.views,
            r.points_in,
            r.points_kept,
            r.voxels,
            r.visible_pairs,
            t.load,
            t.filter,
            t.voxel_size,
            t.voxels,
            t.consensus,
            t.visibility_targets,
            r.median_total_seconds,
            t.write,
            r.median_process_seconds,
            r.median_peak_rss_mb.map_or("-".into(), |m| format!("{m:.0}")),
        );
    }
    s
}
