//! One run per output folder. `infer generate`, `train`, `sweep` and `benchmark` take a
//! [`FolderLock`] on their `--out` before touching it, so a second run on the same folder is
//! refused with the first one's PID instead of deleting its live work folders (two generates
//! on one folder once killed each other this way).
//!
//! The lock is an advisory `flock` on `OUT/.infer-lock`: the kernel drops it when the holder
//! exits however it exits (a SIGKILL, a crash), so a stale lock file never blocks a rerun.
//! The file names the holder for the error message and is removed when the lock is released.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::Write;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use anyhow::Context;

/// The lock file's name inside the locked folder.
pub const LOCK_FILE: &str = ".infer-lock";

/// A held lock on an output folder; released when dropped.
#[derive(Debug)]
pub struct FolderLock {
    path: PathBuf,
    /// The folder, when this lock created it: removed again if the run left it empty (a run
    /// refused after locking leaves nothing behind).
    created: Option<PathBuf>,
    // Holds the flock; closing it (on drop) releases it.
    _file: File,
}

impl FolderLock {
    /// Locks `dir` (created if missing) for `what` (e.g. `infer generate`), or says which
    /// process holds it.
    pub fn acquire(dir: &Path, what: &str) -> anyhow::Result<Self> {
        let created = (!dir.exists()).then(|| dir.to_path_buf());
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(LOCK_FILE);
        loop {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .with_context(|| format!("{}: cannot write the folder's lock file", path.display()))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    let holder = std::fs::read_to_string(&path).unwrap_or_default();
                    let holder = holder.trim();
                    anyhow::bail!(
                        "{} is in use by {} (lock {}): wait for that run to end, or use another --out",
                        dir.display(),
                        if holder.is_empty() { "another run" } else { holder },
                        path.display()
                    );
                }
                Err(TryLockError::Error(e)) => {
                    return Err(e).with_context(|| format!("{}: locking", path.display()));
                }
            }
            // The previous holder removes the file as it releases the lock; if that happened
            // between our open and our lock, we hold a file nobody else opens: start again on
            // the one now at the path.
            let ours = file.metadata().with_context(|| format!("{}: reading", path.display()))?.ino();
            if std::fs::metadata(&path).is_ok_and(|m| m.ino() == ours) {
                file.set_len(0)
                    .and_then(|()| writeln!(file, "PID {} ({what})", std::process::id()))
                    .with_context(|| format!("{}: writing", path.display()))?;
                return Ok(Self { path, created, _file: file });
            }
        }
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Removed while still held, so no one locks a file that is about to go.
        let _ = std::fs::remove_file(&self.path);
        if let Some(dir) = &self.created {
            // Fails, as it should, unless the folder is empty.
            let _ = std::fs::remove_dir(dir);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_on_a_folder_is_refused_with_the_holders_pid_until_the_first_is_released() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let first = FolderLock::acquire(&out, "infer generate").unwrap();
        let err = FolderLock::acquire(&out, "infer train").unwrap_err().to_string();
        assert!(err.contains(&format!("in use by PID {} (infer generate)", std::process::id())), "{err}");
        drop(first);
        assert!(!out.exists(), "a folder the lock made and nothing filled is removed with it");
        let again = FolderLock::acquire(&out, "infer train").unwrap();
        std::fs::write(out.join("result.json"), "{}").unwrap();
        drop(again);
        assert!(!out.join(LOCK_FILE).exists(), "released locks leave no file");
        assert!(out.join("result.json").exists(), "and a folder with results stays");
    }

    #[test]
    fn a_lock_file_left_by_a_killed_run_does_not_block() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(LOCK_FILE), "PID 999999 (infer generate)\n").unwrap();
        let _lock = FolderLock::acquire(dir.path(), "infer generate").unwrap();
        let text = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert_eq!(text, format!("PID {} (infer generate)\n", std::process::id()));
    }
}
