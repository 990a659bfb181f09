//! The stage manifest of a run: for every finished stage, a fingerprint of its inputs and
//! settings, and the outputs it wrote with a fingerprint of each. A rerun skips a stage whose
//! input fingerprint is unchanged and whose outputs are all there as it wrote them, so an
//! interrupted run resumes from its finished stages, and a stage whose files were changed or
//! lost one (a deleted map in a folder) is redone instead of handing them on.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use xxhash_rust::xxh3::Xxh3;

use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;

/// Files up to this size are fingerprinted by content; larger ones (model weights, big
/// geometry) by size and modification time, which is what changes when they are replaced.
pub const CONTENT_HASH_LIMIT: u64 = 256 << 20;

/// A 64-bit XXH3 fingerprint, stable across builds and platforms (the algorithm is specified,
/// not Rust's `Hash`), and fast enough to read stage outputs of hundreds of MB at disk speed.
#[derive(Clone, Default)]
pub struct Fingerprint(Xxh3);

impl std::fmt::Debug for Fingerprint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Fingerprint({})", self.hex())
    }
}

impl Fingerprint {
    /// An empty fingerprint.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds bytes.
    pub fn bytes(&mut self, data: &[u8]) -> &mut Self {
        self.0.update(data);
        self
    }

    /// Adds a string, length-prefixed so that ("ab", "c") and ("a", "bc") differ.
    pub fn str(&mut self, s: &str) -> &mut Self {
        self.bytes(&(s.len() as u64).to_le_bytes())
            .bytes(s.as_bytes())
    }

    /// Adds a file (content, or size and mtime above [`CONTENT_HASH_LIMIT`]) or a folder (its
    /// entries' names and fingerprints, sorted, recursively).
    pub fn path(&mut self, path: &Path) -> Result<&mut Self> {
        let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
        if meta.is_dir() {
            let mut entries: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|e| Error::io(path, e))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .collect();
            entries.sort();
            self.str("dir");
            for e in entries {
                let name = e
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                self.str(&name);
                self.path(&e)?;
            }
        } else if !meta.is_file() {
            // A FIFO, a device such as /dev/zero or a socket would block or never end.
            return Err(Error::format(
                path,
                "is not a regular file or folder (a pipe, device or socket); pass a file",
            ));
        } else if meta.len() > CONTENT_HASH_LIMIT {
            let mtime = meta
                .modified()
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_nanos());
            self.str("large")
                .bytes(&meta.len().to_le_bytes())
                .bytes(&mtime.to_le_bytes());
        } else {
            let mut r = BufReader::new(File::open(path).map_err(|e| Error::io(path, e))?);
            let mut buf = vec![0u8; 1 << 16];
            self.str("file");
            loop {
                let n = r.read(&mut buf).map_err(|e| Error::io(path, e))?;
                if n == 0 {
                    break;
                }
                self.bytes(&buf[..n]);
            }
        }
        Ok(self)
    }

    /// The fingerprint as 16 hex digits.
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0.digest())
    }
}

/// One finished stage.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StageRecord {
    /// Fingerprint of its inputs and settings.
    pub key: String,
    /// Its outputs (files or folders), relative to the run folder.
    pub outputs: Vec<String>,
    /// The fingerprint of each output as the stage left it (see [`Fingerprint::path`]); a
    /// record without them (an older manifest) counts as not done.
    #[serde(default)]
    pub output_keys: Vec<String>,
    /// Seconds it took.
    pub seconds: f64,
}

/// The manifest file of a run folder.
#[derive(Debug)]
pub struct Manifest {
    path: PathBuf,
    /// Finished stages by name.
    pub stages: BTreeMap<String, StageRecord>,
}

impl Manifest {
    /// Reads `path`, or starts empty when it does not exist. An unreadable manifest is set
    /// aside with a warning: it only costs recomputation.
    pub fn load(path: &Path) -> Result<Self> {
        let stages = match std::fs::read_to_string(path) {
            Ok(text) => serde_json::from_str(&text).unwrap_or_else(|e| {
                tracing::warn!(
                    "{}: unreadable ({e}); every stage runs again",
                    path.display()
                );
                BTreeMap::new()
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => BTreeMap::new(),
            Err(e) => return Err(Error::io(path, e)),
        };
        Ok(Self {
            path: path.to_path_buf(),
            stages,
        })
    }

    fn root(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }

    /// The fingerprint of the output `o` as it is now, `None` when it is missing or unreadable.
    fn output_key(&self, o: &str) -> Option<String> {
        let mut f = Fingerprint::new();
        f.path(&self.root().join(o)).ok().map(|f| f.hex())
    }

    /// Whether `stage` finished with this `key` and every output is still as it wrote it.
    pub fn is_done(&self, stage: &str, key: &str) -> bool {
        self.stages.get(stage).is_some_and(|r| {
            r.key == key
                && r.output_keys.len() == r.outputs.len()
                && r.outputs
                    .iter()
                    .zip(&r.output_keys)
                    .all(|(o, k)| self.output_key(o).as_ref() == Some(k))
        })
    }

    /// Records a finished stage with the fingerprints of its outputs and writes the manifest
    /// (atomically). An output the stage did not leave is an error: the stage is not done.
    pub fn record(&mut self, stage: &str, key: &str, outputs: &[&str], seconds: f64) -> Result<()> {
        let output_keys = outputs
            .iter()
            .map(|o| {
                let mut f = Fingerprint::new();
                f.path(&self.root().join(o)).map(|f| f.hex())
            })
            .collect::<Result<Vec<_>>>()?;
        self.stages.insert(
            stage.to_string(),
            StageRecord {
                key: key.to_string(),
                outputs: outputs.iter().map(|s| s.to_string()).collect(),
                output_keys,
                seconds,
            },
        );
        self.save()
    }

    /// Forgets `stage` and writes the manifest: called before a stage is redone, so that an
    /// interruption never leaves its old record next to half-rewritten outputs.
    pub fn forget(&mut self, stage: &str) -> Result<()> {
        if self.stages.remove(stage).is_some() {
            self.save()?;
        }
        Ok(())
    }

    fn save(&self) -> Result<()> {
        let text = serde_json::to_string_pretty(&self.stages)
            .map_err(|e| Error::input(format!("manifest: {e}")))?;
        write_bytes_atomic(&self.path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xxh3_of_known_inputs() {
        // XXH3-64, seed 0, as the reference (Python's `xxhash.xxh3_64_hexdigest`) gives them;
        // the long input crosses the streaming hasher's internal blocks, fed in uneven pieces.
        assert_eq!(Fingerprint::new().hex(), "2d06800538d394c2");
        assert_eq!(Fingerprint::new().bytes(b"a").hex(), "e6c632b61e964e1f");
        let long: Vec<u8> = (0..256_000).map(|i| (i % 256) as u8).collect();
        let mut f = Fingerprint::new();
        for piece in long.chunks(1000 + 17) {
            f.bytes(piece);
        }
        assert_eq!(f.hex(), "776474c39d20f9aa");
        let (mut a, mut b) = (Fingerprint::new(), Fingerprint::new());
        a.str("ab").str("c");
        b.str("a").str("bc");
        assert_ne!(a.hex(), b.hex());
    }

    #[test]
    fn folders_are_fingerprinted_by_names_and_contents() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("x.txt"), "one").unwrap();
        let fp = |p: &Path| Fingerprint::new().path(p).unwrap().hex();
        let first = fp(dir.path());
        assert_eq!(first, fp(dir.path()));
        std::fs::write(dir.path().join("x.txt"), "two").unwrap();
        let second = fp(dir.path());
        assert_ne!(first, second);
        std::fs::rename(dir.path().join("x.txt"), dir.path().join("y.txt")).unwrap();
        assert_ne!(second, fp(dir.path()));
        assert!(Fingerprint::new().path(&dir.path().join("absent")).is_err());
    }

    #[test]
    fn a_stage_is_done_only_with_its_key_and_outputs() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("manifest.json");
        let mut m = Manifest::load(&path).unwrap();
        assert!(!m.is_done("predict", "k1"));
        std::fs::write(dir.path().join("out.txt"), "x").unwrap();
        m.record("predict", "k1", &["out.txt"], 1.5).unwrap();
        let m = Manifest::load(&path).unwrap();
        assert!(m.is_done("predict", "k1"));
        assert!(!m.is_done("predict", "k2"));
        assert_eq!(m.stages["predict"].seconds, 1.5);
        std::fs::remove_file(dir.path().join("out.txt")).unwrap();
        assert!(!m.is_done("predict", "k1"));
        // A folder output: a changed or a lost file in it undoes the stage.
        let maps = dir.path().join("maps");
        std::fs::create_dir(&maps).unwrap();
        std::fs::write(maps.join("a.exr"), "a").unwrap();
        std::fs::write(maps.join("b.exr"), "b").unwrap();
        let mut m = Manifest::load(&path).unwrap();
        m.record("guided", "k", &["maps"], 1.0).unwrap();
        assert!(m.is_done("guided", "k"));
        std::fs::write(maps.join("a.exr"), "changed").unwrap();
        assert!(!m.is_done("guided", "k"));
        std::fs::write(maps.join("a.exr"), "a").unwrap();
        assert!(m.is_done("guided", "k"));
        std::fs::remove_file(maps.join("b.exr")).unwrap();
        assert!(!m.is_done("guided", "k"));
        // A record from before output fingerprints (none stored) is not done.
        let mut old = m.stages["guided"].clone();
        old.output_keys.clear();
        m.stages.insert("old".into(), old);
        assert!(!m.is_done("old", "k"));
        assert!(m.record("absent", "k", &["nothing-here"], 0.0).is_err());
        let mut m = Manifest::load(&path).unwrap();
        m.forget("predict").unwrap();
        m.forget("guided").unwrap();
        assert!(Manifest::load(&path).unwrap().stages.is_empty());
        std::fs::write(&path, "not json").unwrap();
        assert!(Manifest::load(&path).unwrap().stages.is_empty());
    }
}
