//! Consistent online backups of the database with SQLite's `VACUUM INTO`.
//!
//! `VACUUM INTO` runs inside one read transaction, so under WAL it copies a consistent
//! snapshot — every transaction committed before it started, nothing of the ones after — while
//! a running service keeps writing (WAL readers do not block the writer, nor the writer them).
//! The copy is a compact, self-contained database file (no `-wal` side file) that can be put
//! back as `DATA_DIR/pushlearn.sqlite3` with the service stopped.
//!
//! The copy is first written to a temporary file next to the output and renamed into place
//! only after `PRAGMA integrity_check` passed on it, so a crash or a full disk never leaves a
//! half-written file under the requested name. Without `force` the final step is a hard link,
//! which fails atomically if the output appeared in the meantime (nothing is overwritten).
use std::path::{Path, PathBuf};
use std::time::Duration;

use sqlx::ConnectOptions;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode};

use super::DB_FILE;

#[derive(Debug, thiserror::Error)]
pub enum BackupError {
    #[error("no database at {0}: is this the service's data directory?")]
    NoDatabase(PathBuf),
    #[error("{0} exists; pass --force to overwrite it")]
    OutputExists(PathBuf),
    #[error("output directory {path}: {reason}")]
    OutputDir {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("cannot open database {path}: {reason}")]
    Open { path: PathBuf, reason: sqlx::Error },
    #[error("backup of {path} failed: {reason}")]
    Vacuum { path: PathBuf, reason: sqlx::Error },
    #[error("the backup failed its integrity check: {0}")]
    Integrity(String),
    #[error("cannot move the backup into place at {path}: {reason}")]
    Rename {
        path: PathBuf,
        reason: std::io::Error,
    },
}

/// What a finished backup holds.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct BackupReport {
    pub output: PathBuf,
    pub bytes: u64,
    pub scenes: i64,
    pub trials: i64,
}

/// Removes the temporary copy unless disarmed.
struct TempFile(Option<PathBuf>);

impl Drop for TempFile {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Writes a consistent copy of the database in `data_dir` to `output`.
pub async fn backup(
    data_dir: &Path,
    output: &Path,
    force: bool,
) -> Result<BackupReport, BackupError> {
    let source = data_dir.join(DB_FILE);
    if !source.is_file() {
        return Err(BackupError::NoDatabase(source));
    }
    if !force && output.exists() {
        return Err(BackupError::OutputExists(output.to_owned()));
    }
    let dir = match output.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(BackupError::OutputDir {
            path: dir,
            reason: std::io::Error::new(std::io::ErrorKind::NotFound, "not a directory"),
        });
    }
    let name = output
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "backup".into());
    let temp_path = dir.join(format!(".{name}.partial-{}", std::process::id()));
    // A leftover of an earlier crashed run with our pid would make VACUUM INTO fail.
    let _ = std::fs::remove_file(&temp_path);
    let mut temp = TempFile(Some(temp_path.clone()));

    let options = SqliteConnectOptions::new()
        .filename(&source)
        .create_if_missing(false)
        // The service's database is WAL; naming it keeps this connection from changing it.
        .journal_mode(SqliteJournalMode::Wal)
        // VACUUM INTO only reads the source, but may wait for a checkpoint's brief lock.
        .busy_timeout(Duration::from_secs(10));
    let mut conn = options
        .connect()
        .await
        .map_err(|reason| BackupError::Open {
            path: source.clone(),
            reason,
        })?;
    let target = temp_path.to_string_lossy().into_owned();
    sqlx::query("VACUUM INTO ?")
        .bind(&target)
        .execute(&mut conn)
        .await
        .map_err(|reason| BackupError::Vacuum {
            path: source.clone(),
            reason,
        })?;
    drop(conn);

    let (scenes, trials) = verify(&temp_path).await?;
    let bytes = std::fs::metadata(&temp_path).map(|m| m.len()).unwrap_or(0);
    let placed = if force {
        std::fs::rename(&temp_path, output)
    } else {
        std::fs::hard_link(&temp_path, output).and_then(|_| std::fs::remove_file(&temp_path))
    };
    match placed {
        Ok(()) => temp.0 = None,
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            return Err(BackupError::OutputExists(output.to_owned()));
        }
        Err(reason) => {
            return Err(BackupError::Rename {
                path: output.to_owned(),
                reason,
            });
        }
    }
    Ok(BackupReport {
        output: output.to_owned(),
        bytes,
        scenes,
        trials,
    })
}

/// Integrity check and row counts of a backup file.
async fn verify(path: &Path) -> Result<(i64, i64), BackupError> {
    let open_err = |reason| BackupError::Open {
        path: path.to_owned(),
        reason,
    };
    let mut conn = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(false)
        .connect()
        .await
        .map_err(open_err)?;
    let check: String = sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_one(&mut conn)
        .await
        .map_err(open_err)?;
    if check != "ok" {
        return Err(BackupError::Integrity(check));
    }
    let scenes: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM scenes")
        .fetch_one(&mut conn)
        .await
        .map_err(open_err)?;
    let trials: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM trials")
        .fetch_one(&mut conn)
        .await
        .map_err(open_err)?;
    Ok((scenes, trials))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::Store;

    #[tokio::test]
    async fn backup_refuses_to_overwrite_and_copies_everything() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        let store = Store::open(&data, 2, "box").await.unwrap();
        let out = dir.path().join("b.sqlite3");
        let report = backup(&data, &out, false).await.unwrap();
        assert_eq!((report.scenes, report.trials), (1, 0));
        assert!(report.bytes > 0);
        let e = backup(&data, &out, false).await.unwrap_err();
        assert!(matches!(e, BackupError::OutputExists(_)), "{e}");
        assert!(e.to_string().contains("--force"), "{e}");
        backup(&data, &out, true).await.unwrap();
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 2, "{names:?}");
        store.close().await;

        let e = backup(&dir.path().join("nowhere"), &dir.path().join("x"), false)
            .await
            .unwrap_err();
        assert!(matches!(e, BackupError::NoDatabase(_)), "{e}");
        let e = backup(&data, &dir.path().join("no/such/dir/x"), false)
            .await
            .unwrap_err();
        assert!(matches!(e, BackupError::OutputDir { .. }), "{e}");
    }
}
