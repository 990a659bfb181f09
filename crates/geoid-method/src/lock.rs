//! The output lock: one writer of a run's manifest per folder, so that two runs on one folder
//! cannot mix their stages, while the shards of one per-view pass share it.

use std::fs::File;
use std::path::Path;

use anyhow::{bail, Context, Result};

/// The lock file of an output folder.
pub const LOCK_FILE: &str = ".geoid-run.lock";

/// Takes the output folder: an OS lock on OUT/.geoid-run.lock, held until the returned file is
/// dropped or the process ends (a crash or kill releases it too), so a second run on the same
/// folder stops at once. Shards (`shared`) write only their own views and never the manifest,
/// so they share the lock with each other but not with a run that writes the manifest.
pub fn lock_output(out: &Path, shared: bool) -> Result<File> {
    let path = out.join(LOCK_FILE);
    let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
    let locked = if shared {
        file.try_lock_shared()
    } else {
        file.try_lock()
    };
    match locked {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => bail!(
            "{}: another `geoid run` is writing this folder (it holds {LOCK_FILE}{}); wait for it to finish or choose another --out",
            out.display(),
            if shared { "" } else { ", or shards of a stage are running" }
        ),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("locking {}", path.display()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_share_the_lock_and_a_run_does_not() {
        let dir = tempfile::tempdir().unwrap();
        let a = lock_output(dir.path(), true).unwrap();
        let _b = lock_output(dir.path(), true).unwrap();
        let e = lock_output(dir.path(), false).unwrap_err().to_string();
        assert!(e.contains("another `geoid run`"), "{e}");
        drop((a, _b));
        let _run = lock_output(dir.path(), false).unwrap();
        assert!(lock_output(dir.path(), true).is_err());
    }
}
