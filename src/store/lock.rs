//! One service per data directory: an advisory lock on `DATA_DIR/pushlearn.lock`, taken
//! before the database is opened and held until the store is closed.
//!
//! Two services on one database would both run training workers on the same queue rows and
//! publish models over each other; SQLite's own locking keeps the file consistent but not the
//! service's invariants, so a second `pushlearn serve` must refuse to start. The lock is the
//! operating system's whole-file lock (`flock` on Unix, via `std::fs::File::try_lock`), so
//! it is released by the kernel when the holder dies, even by SIGKILL: a stale lock file never
//! blocks a restart. The holder's pid is written into the file only to name it in the error.
//!
//! Backups (`pushlearn backup`) do not take this lock: they only read the database, which is
//! safe next to a running service.
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The lock file inside the data directory.
pub const LOCK_FILE: &str = "pushlearn.lock";

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error(
        "data directory {dir} is in use by another pushlearn service{holder} (lock file {file}); \
         stop it first, or give this one another --data-dir"
    )]
    Held {
        dir: PathBuf,
        file: PathBuf,
        /// ` (pid N)` when the holder wrote its pid, else empty.
        holder: String,
    },
    #[error("cannot lock data directory {dir} (lock file {file}): {reason}")]
    Io {
        dir: PathBuf,
        file: PathBuf,
        reason: std::io::Error,
    },
}

/// The held lock; dropping it releases it.
#[derive(Debug)]
pub struct DataDirLock {
    _file: File,
    path: PathBuf,
}

impl DataDirLock {
    /// Takes the lock of `data_dir` (which must exist) without waiting.
    pub fn acquire(data_dir: &Path) -> Result<DataDirLock, LockError> {
        let path = data_dir.join(LOCK_FILE);
        let io = |reason| LockError::Io {
            dir: data_dir.to_owned(),
            file: path.clone(),
            reason,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                let holder = text
                    .trim()
                    .parse::<u32>()
                    .map(|pid| format!(" (pid {pid})"))
                    .unwrap_or_default();
                return Err(LockError::Held {
                    dir: data_dir.to_owned(),
                    file: path,
                    holder,
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
        }
        // Only the holder writes, so this cannot interleave with another writer.
        file.set_len(0)
            .and_then(|_| file.seek(SeekFrom::Start(0)))
            .and_then(|_| writeln!(file, "{}", std::process::id()))
            .and_then(|_| file.flush())
            .map_err(io)?;
        Ok(DataDirLock { _file: file, path })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_lock_is_refused_until_the_first_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let first = DataDirLock::acquire(dir.path()).unwrap();
        let e = DataDirLock::acquire(dir.path()).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, LockError::Held { .. }), "{msg}");
        assert!(msg.contains("in use by another pushlearn service"), "{msg}");
        assert!(
            msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        drop(first);
        DataDirLock::acquire(dir.path()).unwrap();
    }
}
