//! Shards of the per-view stages: which views one process handles (`--shard K/N`,
//! `--view-names`), how it writes them so that processes on other machines can write the other
//! views into the same folder, and the merge that checks every view is there before the combined
//! files (`views.json`, `predictions.safetensors`) are written.
//!
//! A pass folder written in shards holds one subfolder per view, each complete or absent: a
//! view is written into a hidden staging folder beside it and renamed into place, so a process
//! killed mid-view leaves no half view behind. Each view folder carries `view.json`, its grid
//! and the fingerprint (`key`) of the inputs and settings it was made from, so a retried shard
//! skips what is already there and a merge refuses views made with other settings. The combined
//! files of the folder are written only by the merge, never by a shard, so shards never write
//! the same file.

use std::collections::BTreeMap;
use std::fmt;
use std::fs;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use anyhow::{bail, Context, Result};
use geoid_core::consensus::Consensus;
use geoid_core::grid::ViewGrid;
use geoid_core::io::image::{write_exr, write_png, PngBits};
use geoid_core::io::manifest::Fingerprint;
use geoid_core::io::views::views_json;
use geoid_core::map::Map;
use geoid_core::predictions::folder::{self, FolderWriteOptions, VIEWS_FILE};
use geoid_core::predictions::{self, Modality, Predictions};
use serde::{Deserialize, Serialize};

/// The per-view record in every view folder of a pass.
pub const VIEW_FILE: &str = "view.json";

/// Prefix of the staging folders a view is written into before it is renamed into place.
const STAGING_PREFIX: &str = ".stage-";

/// Shard K of N (1-based): a contiguous run of the views in their sorted order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Which shard, 1..=count.
    pub index: usize,
    /// How many shards.
    pub count: usize,
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let usage = "write K/N with 1 <= K <= N, e.g. --shard 2/3 for the second of three";
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}` is not K/N; {usage}"))?;
        let parse = |t: &str| {
            t.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{s}`: `{t}` is not a whole number; {usage}"))
        };
        let (index, count) = (parse(k)?, parse(n)?);
        if count == 0 {
            return Err(format!("`{s}`: there must be at least one shard; {usage}"));
        }
        if index == 0 || index > count {
            return Err(format!(
                "`{s}`: shard {index} of {count} does not exist; {usage}"
            ));
        }
        Ok(Shard { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// The indices of this shard's views among `n`: contiguous, so that shards stay balanced
    /// within one view and every view lies in exactly one shard.
    pub fn range(&self, n: usize) -> Range<usize> {
        (self.index - 1) * n / self.count..self.index * n / self.count
    }
}

/// Which of a stage's views this process computes: all (the default), one shard, or a list.
/// A scheduler (the Ray driver, N machines sharing the output folder) splits a pass this way;
/// the next stage, or `geoid merge`, checks every view is there and writes the combined files.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ViewSubset {
    /// Shard K of N of the views (contiguous in name order).
    pub shard: Option<Shard>,
    /// These views (comma-separated image stems).
    pub view_names: Option<String>,
}

impl ViewSubset {
    /// Whether a subset was asked for.
    pub fn is_some(&self) -> bool {
        self.shard.is_some() || self.view_names.is_some()
    }

    /// A short label for file names and messages: `shard-2-of-3` or `views-<fingerprint>`.
    pub fn label(&self) -> String {
        match (&self.shard, &self.view_names) {
            (Some(s), _) => format!("shard-{}-of-{}", s.index, s.count),
            (None, Some(list)) => {
                format!("views-{}", &Fingerprint::new().str(list).hex()[..8])
            }
            (None, None) => "all".into(),
        }
    }

    /// The indices (ascending) of the chosen views among `names`.
    pub fn pick(&self, names: &[String]) -> Result<Vec<usize>> {
        if let Some(s) = self.shard {
            return Ok(s.range(names.len()).collect());
        }
        let Some(list) = &self.view_names else {
            return Ok((0..names.len()).collect());
        };
        let wanted: Vec<&str> = list
            .split(',')
            .map(str::trim)
            .filter(|w| !w.is_empty())
            .collect();
        if wanted.is_empty() {
            bail!("--view-names `{list}` names no view; give image stems separated by commas");
        }
        let unknown: Vec<&str> = wanted
            .iter()
            .copied()
            .filter(|w| !names.iter().any(|n| n == w))
            .collect();
        if !unknown.is_empty() {
            bail!(
                "--view-names: no view named {} among the {} views ({}); views are named by image file stem",
                quoted(&unknown),
                names.len(),
                abbreviated(names)
            );
        }
        Ok((0..names.len())
            .filter(|&i| wanted.contains(&names[i].as_str()))
            .collect())
    }
}

/// `a`, `b`, `c` (and N more).
fn quoted<S: AsRef<str>>(items: &[S]) -> String {
    let shown: Vec<String> = items
        .iter()
        .take(8)
        .map(|s| format!("`{}`", s.as_ref()))
        .collect();
    match items.len().saturating_sub(shown.len()) {
        0 => shown.join(", "),
        more => format!("{} and {more} more", shown.join(", ")),
    }
}

/// The first few names, for a message.
fn abbreviated(names: &[String]) -> String {
    let shown: Vec<&str> = names.iter().take(5).map(String::as_str).collect();
    if names.len() > shown.len() {
        format!("{}, ...", shown.join(", "))
    } else {
        shown.join(", ")
    }
}

/// The record in a view folder: its grid, the key of what it was made from, and the
/// fingerprint of every file the write left, so that a map deleted or changed since makes the
/// view incomplete (to be made again) rather than silently kept.
#[derive(Serialize, Deserialize)]
struct ViewRecord {
    key: String,
    grid: ViewGrid,
    files: BTreeMap<String, String>,
}

/// The key a view folder was written with, `None` when it is absent or not as written.
pub fn view_key(dir: &Path, name: &str) -> Option<String> {
    read_record(dir, name).ok().map(|r| r.key)
}

/// The record of a complete view folder: present, readable, and every file as written.
fn read_record(dir: &Path, name: &str) -> Result<ViewRecord> {
    let view = dir.join(name);
    let path = view.join(VIEW_FILE);
    let text = fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let r: ViewRecord = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a view record", path.display()))?;
    for (file, want) in &r.files {
        if Fingerprint::new().path(&view.join(file))?.hex() != *want {
            bail!("{}: {file} changed since it was written", view.display());
        }
    }
    Ok(r)
}

/// The fingerprints of the files in a finished view folder.
fn file_fingerprints(view: &Path) -> Result<BTreeMap<String, String>> {
    let mut files = BTreeMap::new();
    for entry in fs::read_dir(view).with_context(|| format!("listing {}", view.display()))? {
        let path = entry
            .with_context(|| format!("listing {}", view.display()))?
            .path();
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if path.is_file() && !name.starts_with('.') {
            files.insert(name, Fingerprint::new().path(&path)?.hex());
        }
    }
    Ok(files)
}

/// Writes each view of `p` (and its extra maps, e.g. RGB<->X's normal and irradiance) as
/// `dir/<view>/`, each view whole or not at all, stamped with `key`. Only the given views'
/// folders are touched: shards writing other views into `dir` at the same time are safe.
pub fn write_views(
    dir: &Path,
    p: &Predictions,
    extra: &[(String, Vec<Map>)],
    png: Option<PngBits>,
    key: &str,
) -> Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let modalities = p.modalities();
    for (i, grid) in p.views.iter().enumerate() {
        let stage = staging_dir(dir, &grid.name);
        let staged = stage.join(&grid.name);
        let result = (|| -> Result<()> {
            if modalities.is_empty() {
                fs::create_dir_all(&staged)
                    .with_context(|| format!("creating {}", staged.display()))?;
            } else {
                let mut maps: [Option<Vec<Map>>; 3] = [None, None, None];
                for &m in &modalities {
                    maps[m.index()] = p.get(m).map(|all| vec![all[i].clone()]);
                }
                let one = Predictions {
                    views: vec![grid.clone()],
                    grids_assumed: p.grids_assumed,
                    maps,
                };
                folder::write(&stage, &one, &FolderWriteOptions { exr: true, png })?;
            }
            for (name, list) in extra {
                let map = &list[i];
                write_exr(&staged.join(format!("{name}.exr")), map)?;
                if let Some(bits) = png {
                    // Irradiance is linear light like albedo; the normal is an encoding, kept as is.
                    write_png(
                        &staged.join(format!("{name}.png")),
                        map,
                        bits,
                        name == "irradiance",
                    )?;
                }
            }
            let record = ViewRecord {
                key: key.to_string(),
                grid: grid.clone(),
                files: file_fingerprints(&staged)?,
            };
            let text = serde_json::to_string_pretty(&record)?;
            geoid_core::io::atomic::write_bytes_atomic(&staged.join(VIEW_FILE), text.as_bytes())?;
            install(&staged, &dir.join(&grid.name), &stage)
        })();
        if result.is_err() {
            let _ = fs::remove_dir_all(&stage);
        }
        result.with_context(|| format!("writing view `{}` into {}", grid.name, dir.display()))?;
    }
    Ok(())
}

/// A staging folder for one view, unique to this process and moment.
fn staging_dir(dir: &Path, name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    dir.join(format!(
        "{STAGING_PREFIX}{name}.{}-{nanos}",
        std::process::id()
    ))
}

/// Renames the finished view folder `staged` to `dest`, replacing an older one (moved aside
/// into `stage` and removed with it). Another process installing the same view at the same time
/// (a retried task whose first attempt still runs) wrote the same bytes, so whichever rename
/// lands last is fine; the loop only rides out that race.
fn install(staged: &Path, dest: &Path, stage: &Path) -> Result<()> {
    for attempt in 0.. {
        let aside = stage.join(format!("old-{attempt}"));
        match fs::rename(dest, &aside) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("moving {} aside", dest.display())),
        }
        match fs::rename(staged, dest) {
            Ok(()) => break,
            Err(_) if dest.exists() && attempt < 8 => continue,
            Err(e) => return Err(e).with_context(|| format!("renaming into {}", dest.display())),
        }
    }
    fs::remove_dir_all(stage).with_context(|| format!("removing {}", stage.display()))
}

/// What a merge found and wrote.
#[derive(Debug, Serialize)]
pub struct Merged {
    /// Views in the folder.
    pub views: usize,
    /// Whether `predictions.safetensors` was written (every view of one size).
    pub safetensors: bool,
}

/// Checks that `dir` holds a complete view folder for every name in `names` (made with `key`,
/// or when `key` is `None` all with one key) and no other views, then writes `views.json` (the
/// views in the order of `names`) and, when every view has one size, `predictions.safetensors`.
/// `produce` is the command line that makes the given missing views, for the error message.
pub fn merge(
    dir: &Path,
    names: &[String],
    key: Option<&str>,
    produce: &dyn Fn(&[String]) -> String,
) -> Result<Merged> {
    if !dir.is_dir() {
        bail!(
            "{}: no such folder; produce the views with: {}",
            dir.display(),
            produce(names)
        );
    }
    let mut records = Vec::with_capacity(names.len());
    let mut missing = Vec::new();
    let mut other = Vec::new();
    for name in names {
        match read_record(dir, name) {
            Ok(r) if key.is_some_and(|k| k != r.key) => other.push(name.clone()),
            Ok(r) => records.push(r),
            Err(_) => missing.push(name.clone()),
        }
    }
    if !other.is_empty() {
        tracing::warn!(
            "{}: views {} were made from other inputs or settings and are redone",
            dir.display(),
            quoted(&other)
        );
        missing.extend(other);
    }
    if !missing.is_empty() {
        missing.sort_by_key(|m| names.iter().position(|n| n == m));
        bail!(
            "{}: {} of the {} views are missing (or changed since written): {}; produce them with: {}",
            dir.display(),
            missing.len(),
            names.len(),
            quoted(&missing),
            produce(&missing)
        );
    }
    if key.is_none() {
        let first = &records[0];
        let differ: Vec<&str> = names
            .iter()
            .zip(&records)
            .filter(|(_, r)| r.key != first.key)
            .map(|(n, _)| n.as_str())
            .collect();
        if !differ.is_empty() {
            bail!(
                "{}: views {} were made with other inputs or settings than `{}`; redo them with the same settings",
                dir.display(),
                quoted(&differ),
                names[0]
            );
        }
    }
    let mut extra = Vec::new();
    for entry in fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let entry = entry.with_context(|| format!("listing {}", dir.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let path = entry.path();
        if !path.is_dir() {
            continue;
        }
        // A staging folder left by a writer that was killed: the merge runs once the shards
        // are done, so nothing writes there any more.
        if name.starts_with(STAGING_PREFIX) {
            fs::remove_dir_all(&path).with_context(|| format!("removing {}", path.display()))?;
        } else if !name.starts_with('.') && !names.contains(&name) && path.join(VIEW_FILE).is_file()
        {
            extra.push(name);
        }
    }
    if !extra.is_empty() {
        extra.sort();
        bail!(
            "{}: holds view(s) {} that are not among the {} views of this stage; remove them or write into an empty folder",
            dir.display(),
            quoted(&extra),
            names.len()
        );
    }
    let has_maps = names.iter().any(|n| {
        Modality::ALL.iter().any(|m| {
            ["exr", "png"]
                .iter()
                .any(|e| dir.join(n).join(format!("{}.{e}", m.name())).is_file())
        })
    });
    let combined = dir.join("predictions.safetensors");
    if !has_maps {
        return Ok(Merged {
            views: names.len(),
            safetensors: false,
        });
    }
    let grids: Vec<ViewGrid> = records.into_iter().map(|r| r.grid).collect();
    geoid_core::io::atomic::write_bytes_atomic(
        &dir.join(VIEWS_FILE),
        views_json(&grids).as_bytes(),
    )?;
    let p = folder::read(dir)?;
    let first = p.size_of(0);
    let same = (0..p.views.len()).all(|i| p.size_of(i) == first);
    if same {
        predictions::file::write(&combined, &p)?;
    } else {
        tracing::warn!(
            "the images differ in size, so there is no predictions.safetensors (it holds one grid); the folder form has every view"
        );
        if combined.is_file() {
            fs::remove_file(&combined)
                .with_context(|| format!("removing the stale {}", combined.display()))?;
        }
    }
    Ok(Merged {
        views: names.len(),
        safetensors: same,
    })
}

/// The consensus with only the views `keep` (ascending indices): a shard's guided pass needs
/// those views' targets, grids and depth maps; the voxels stay whole.
pub fn restrict_consensus(mut c: Consensus, keep: &[usize]) -> Consensus {
    fn pick<T>(list: Vec<T>, keep: &[usize]) -> Vec<T> {
        list.into_iter()
            .enumerate()
            .filter(|(i, _)| keep.binary_search(i).is_ok())
            .map(|(_, t)| t)
            .collect()
    }
    let views = c.views.len();
    c.views = pick(c.views, keep);
    for t in &mut c.targets {
        t.views = pick(std::mem::take(&mut t.views), keep);
    }
    let vis = &mut c.visibility;
    let plane = vis.width * vis.height;
    // Depth maps are sliced only where there is one per view (the reader checks that).
    if vis.grids.len() == views && vis.depth.len() == plane * views {
        vis.depth = keep
            .iter()
            .flat_map(|&i| vis.depth[i * plane..(i + 1) * plane].iter().copied())
            .collect();
    }
    vis.grids = pick(std::mem::take(&mut vis.grids), keep);
    vis.cameras = pick(std::mem::take(&mut vis.cameras), keep);
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_cover_every_view_once() {
        let s: Shard = "2/3".parse().unwrap();
        assert_eq!(s, Shard { index: 2, count: 3 });
        assert_eq!(s.to_string(), "2/3");
        for n in [0usize, 1, 5, 6, 7, 200] {
            for count in 1..=8 {
                let covered: Vec<usize> = (1..=count)
                    .flat_map(|index| Shard { index, count }.range(n))
                    .collect();
                assert_eq!(
                    covered,
                    (0..n).collect::<Vec<_>>(),
                    "{n} views, {count} shards"
                );
            }
        }
        assert_eq!(Shard { index: 3, count: 3 }.range(6), 4..6);
        for bad in ["3/2", "0/0", "0/3", "1", "a/2", "1/-2", ""] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.contains("K/N"), "{bad}: {e}");
        }
    }

    #[test]
    fn view_lists_pick_by_name_and_name_the_unknown() {
        let names: Vec<String> = ["a", "b", "c", "d"].map(String::from).to_vec();
        let list = |s: &str| ViewSubset {
            shard: None,
            view_names: Some(s.into()),
        };
        assert_eq!(list("d, b").pick(&names).unwrap(), vec![1, 3]);
        let e = list("b,zz,yy").pick(&names).unwrap_err().to_string();
        assert!(e.contains("`zz`, `yy`") && e.contains("4 views"), "{e}");
        assert!(list(" , ").pick(&names).is_err());
        assert_eq!(
            ViewSubset::default().pick(&names).unwrap(),
            vec![0, 1, 2, 3]
        );
        assert_eq!(list("b").label(), list("b").label());
        assert_ne!(list("b").label(), list("c").label());
    }

    fn two_views() -> Predictions {
        let grid = |n: &str| ViewGrid::whole_image(n, 3, 2, 3, 2);
        let map = |c: usize, v: f32| Map {
            width: 3,
            height: 2,
            channels: c,
            data: (0..6 * c).map(|i| v + i as f32 / 16.0).collect(),
        };
        Predictions {
            views: vec![grid("a"), grid("b")],
            grids_assumed: false,
            maps: [
                Some(vec![map(3, 0.0), map(3, 0.5)]),
                Some(vec![map(1, 0.25), map(1, 0.75)]),
                Some(vec![map(1, 0.125), map(1, 0.375)]),
            ],
        }
    }

    fn one_view(p: &Predictions, i: usize) -> Predictions {
        Predictions {
            views: vec![p.views[i].clone()],
            grids_assumed: false,
            maps: p.maps.clone().map(|m| m.map(|l| vec![l[i].clone()])),
        }
    }

    #[test]
    fn views_written_apart_merge_to_the_bytes_of_one_write() {
        let p = two_views();
        let names: Vec<String> = vec!["a".into(), "b".into()];
        let hint = |m: &[String]| format!("make {}", m.join(","));
        let whole = tempfile::tempdir().unwrap();
        write_views(whole.path(), &p, &[], Some(PngBits::Eight), "k").unwrap();
        merge(whole.path(), &names, Some("k"), &hint).unwrap();

        let split = tempfile::tempdir().unwrap();
        write_views(
            split.path(),
            &one_view(&p, 1),
            &[],
            Some(PngBits::Eight),
            "k",
        )
        .unwrap();
        let e = merge(split.path(), &names, Some("k"), &hint)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("1 of the 2 views are missing (or changed since written): `a`; produce them with: make a"),
            "{e}"
        );
        // A retried shard rewrites its view in place.
        for _ in 0..2 {
            write_views(
                split.path(),
                &one_view(&p, 0),
                &[],
                Some(PngBits::Eight),
                "k",
            )
            .unwrap();
        }
        let m = merge(split.path(), &names, Some("k"), &hint).unwrap();
        assert!(m.safetensors);
        for f in [
            "predictions.safetensors",
            "views.json",
            "a/albedo.exr",
            "a/albedo.png",
            "b/metallic.exr",
            "b/view.json",
        ] {
            assert_eq!(
                fs::read(whole.path().join(f)).unwrap(),
                fs::read(split.path().join(f)).unwrap(),
                "{f}"
            );
        }
        let read = predictions::file::read(&split.path().join("predictions.safetensors")).unwrap();
        assert_eq!(read.maps, p.maps);
        // Views of other settings are refused, and so is a folder with views of another stage.
        let e = merge(split.path(), &names, Some("other"), &hint)
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 of the 2 views are missing"), "{e}");
        let e = merge(split.path(), &names[..1], Some("k"), &hint)
            .unwrap_err()
            .to_string();
        assert!(e.contains("holds view(s) `b`"), "{e}");
    }

    #[test]
    fn merge_without_a_key_wants_one_key_and_clears_dead_staging() {
        let p = two_views();
        let names: Vec<String> = vec!["a".into(), "b".into()];
        let hint = |_: &[String]| String::new();
        let dir = tempfile::tempdir().unwrap();
        write_views(dir.path(), &one_view(&p, 0), &[], None, "k1").unwrap();
        write_views(dir.path(), &one_view(&p, 1), &[], None, "k2").unwrap();
        let e = merge(dir.path(), &names, None, &hint)
            .unwrap_err()
            .to_string();
        assert!(e.contains("views `b` were made with other"), "{e}");
        write_views(dir.path(), &one_view(&p, 1), &[], None, "k1").unwrap();
        let dead = dir.path().join(".stage-a.1-2");
        fs::create_dir_all(dead.join("a")).unwrap();
        merge(dir.path(), &names, None, &hint).unwrap();
        assert!(!dead.exists());
        assert_eq!(view_key(dir.path(), "b").as_deref(), Some("k1"));
        assert_eq!(view_key(dir.path(), "zz"), None);
        // A map changed or lost since the write makes its view incomplete.
        fs::write(dir.path().join("b/roughness.exr"), b"edited").unwrap();
        assert_eq!(view_key(dir.path(), "b"), None);
        fs::remove_file(dir.path().join("a/albedo.exr")).unwrap();
        assert_eq!(view_key(dir.path(), "a"), None);
        let e = merge(dir.path(), &names, None, &hint)
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 of the 2 views are missing"), "{e}");
    }
}
