//! Atomic output: write next to the destination, then rename, so an interrupted run never leaves
//! a half-written file that a later run would take for a finished one.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::error::{Error, Result};

/// What a finished atomic write promises beyond "the content appears whole or not at all",
/// which the rename gives either way (a writer killed at any point, kill -9 included, leaves
/// the old file or none, and its temp file is removed by the next write).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Durability {
    /// The data is flushed to the disk (`fdatasync`: data and size, not timestamps, which is
    /// all a reader needs) before the rename, so it survives a power loss that follows. For
    /// what is expensive to make again: geometry from a model, predictions, guided results.
    #[default]
    Synced,
    /// The rename without the flush, and the old file removed just before it rather than
    /// renamed over: ext4 (`auto_da_alloc`) starts writing a file out when it is renamed over
    /// another, which cost 0.07-0.15 s for the 147 MB consensus file at 16 views, a tenth of the
    /// whole command. A writer killed between the two steps leaves no file (never a half one),
    /// and after a power loss or kernel crash the file may be missing, empty or short, never a
    /// mix of old and new; the safetensors reader checks every tensor against the file's length,
    /// so a short file is refused, not misread. For outputs that are cheap to make again from
    /// inputs that stay on disk: the consensus file and its summary.
    Renamed,
}

/// Writes `path` through `fill`, atomically and [`Durability::Synced`].
pub fn write_atomic<F>(path: &Path, fill: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<&File>) -> std::io::Result<()>,
{
    write_atomic_with(path, Durability::Synced, fill)
}

/// Writes `path` through `fill`, atomically: the content appears whole or not at all; and as
/// durable as `durability` says.
pub fn write_atomic_with<F>(path: &Path, durability: Durability, fill: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<&File>) -> std::io::Result<()>,
{
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    remove_stale_temps(path);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    // A name unique to this write (several threads of one process may write files of one name
    // in one folder), carrying the PID so that the temp file of a killed writer can be told
    // from a live one's; removed on any error or panic (the guard's drop). Mode 0666 before
    // the umask, as `File::create` gives, not tempfile's private 0600: outputs are for sharing.
    let prefix = format!(".{}.{}.", file_name(path), std::process::id());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(fs::Permissions::from_mode(0o666));
    }
    let tmp = builder.tempfile_in(dir).map_err(|e| Error::io(path, e))?;
    let result = (|| {
        let mut w = BufWriter::with_capacity(1 << 20, tmp.as_file());
        fill(&mut w)?;
        w.flush()?;
        if durability == Durability::Synced {
            w.get_ref().sync_data()?;
        }
        Ok(())
    })();
    result.map_err(|e| Error::io(path, e))?;
    if durability == Durability::Renamed {
        // Whatever stops the removal (a folder of that name, permissions) stops the rename
        // too, which reports it.
        let _ = fs::remove_file(path);
    }
    tmp.persist(path)
        .map(drop)
        .map_err(|e| Error::io(path, e.error))
}

/// Writes bytes atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into())
}

/// Removes the temporary files that earlier writes of `path` left when their process was
/// killed (`.NAME.PID.XXXXXX.tmp` of a PID that no longer runs). Only where /proc tells which
/// processes run; a live process of that PID keeps its file.
fn remove_stale_temps(path: &Path) {
    let proc = Path::new("/proc/self");
    let Some(dir) = path.parent().map(|d| {
        if d.as_os_str().is_empty() {
            Path::new(".")
        } else {
            d
        }
    }) else {
        return;
    };
    if !proc.exists() {
        return;
    }
    let prefix = format!(".{}.", file_name(path));
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = name
            .strip_prefix(&prefix)
            .and_then(|r| r.strip_suffix(".tmp"))
            .and_then(writer_pid)
        else {
            continue;
        };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = fs::remove_file(e.path());
        }
    }
}

/// The writer's PID in what lies between `.NAME.` and `.tmp` of a temp file of NAME: `PID.RANDOM`
/// (tempfile's six letters or digits), or the older `PID`. Anything else is another file's temp
/// (`.frame.0042.exr.PID.RANDOM.tmp` is `frame.0042.exr`'s, not `frame`'s) and is left alone.
fn writer_pid(rest: &str) -> Option<u32> {
    let pid = match rest.split_once('.') {
        None => rest,
        Some((pid, random))
            if random.len() == 6 && random.chars().all(|c| c.is_ascii_alphanumeric()) =>
        {
            pid
        }
        Some(_) => return None,
    };
    pid.bytes()
        .all(|b| b.is_ascii_digit())
        .then(|| pid.parse().ok())
        .flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temps_of_dead_writers_are_removed_and_others_kept() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        // PID 1 always runs; 4294967295 never does (above any pid_max).
        let dead = dir.path().join(".a.bin.4294967295.Ab3xYz.tmp");
        let live = dir.path().join(".a.bin.1.Ab3xYz.tmp");
        let other = dir.path().join(".b.bin.4294967295.Ab3xYz.tmp");
        let old_dead = dir.path().join(".a.bin.4294967295.tmp");
        // A live write of `a.bin.0042.exr` beside: its temp is not `a.bin`'s, though its name
        // starts with `.a.bin.` and a number.
        let longer = dir.path().join(".a.bin.0042.exr.4294967295.Ab3xYz.tmp");
        for f in [&dead, &live, &other, &old_dead, &longer] {
            fs::write(f, b"partial").unwrap();
        }
        write_bytes_atomic(&p, b"new").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"new");
        assert!(!dead.exists(), "a dead writer's temp file is left");
        assert!(
            !old_dead.exists(),
            "a dead writer's temp of the older naming is left"
        );
        assert!(live.exists() && other.exists() && longer.exists());
    }

    #[test]
    fn failed_write_leaves_nothing_and_keeps_old_content() {
        for durability in [Durability::Synced, Durability::Renamed] {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("a.txt");
            write_bytes_atomic(&p, b"old").unwrap();
            let err = write_atomic_with(&p, durability, |w| {
                w.write_all(b"new")?;
                Err(std::io::Error::other("interrupted"))
            });
            assert!(err.is_err());
            assert_eq!(fs::read(&p).unwrap(), b"old", "{durability:?}");
            assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
            write_atomic_with(&p, durability, |w| w.write_all(b"newer")).unwrap();
            assert_eq!(fs::read(&p).unwrap(), b"newer", "{durability:?}");
            assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
        }
    }

    /// The removal before a `Renamed` rename must not turn a bad destination into a silent
    /// success: a folder in the way is still reported, and left as it was.
    #[test]
    fn renamed_write_onto_a_folder_fails_and_keeps_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("taken");
        fs::create_dir(&p).unwrap();
        fs::write(p.join("inside"), b"x").unwrap();
        let e = write_atomic_with(&p, Durability::Renamed, |w| w.write_all(b"new")).unwrap_err();
        assert!(e.to_string().contains("taken"), "{e}");
        assert_eq!(fs::read(p.join("inside")).unwrap(), b"x");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_panicking_writer_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        let caught = std::panic::catch_unwind(|| {
            write_atomic(&p, |w| {
                w.write_all(b"half")?;
                panic!("writer bug")
            })
        });
        assert!(caught.is_err());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[cfg(unix)]
    #[test]
    fn outputs_are_created_readable_as_file_create_makes_them() {
        let dir = tempfile::tempdir().unwrap();
        let (ours, plain) = (dir.path().join("a.txt"), dir.path().join("b.txt"));
        write_bytes_atomic(&ours, b"x").unwrap();
        fs::write(&plain, b"x").unwrap();
        use std::os::unix::fs::PermissionsExt;
        let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&ours), mode(&plain));
    }

    #[test]
    fn threads_writing_one_name_never_share_a_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("same.bin");
        std::thread::scope(|s| {
            for t in 0..8u8 {
                let p = &p;
                s.spawn(move || write_bytes_atomic(p, &[t; 4096]).unwrap());
            }
        });
        // Whole content of one writer, never a mix, and no temp file left.
        let got = fs::read(&p).unwrap();
        assert_eq!(got.len(), 4096);
        assert!(got.iter().all(|&b| b == got[0]));
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
