//! The service's durable state in SQLite (WAL, bundled SQLite via sqlx): scenes, trials,
//! idempotency keys, the training queue, training runs and model rows.
//!
//! Everything acknowledged to a client is committed before the reply (DESIGN §1): a trial is
//! inserted in one transaction together with its idempotency key and its training-queue row,
//! and a model row is written in the same transaction that closes the queue rows it was
//! trained on. The schema lives in `migrations/`, embedded with `sqlx::migrate!` and applied
//! at start-up. Queries are runtime-checked (`sqlx::query` + `bind`) so a fresh clone builds
//! without a database.
//!
//! Write transactions start with `BEGIN IMMEDIATE`: SQLite has a single writer, and a deferred
//! transaction that reads first and writes later can fail with `SQLITE_BUSY` when another
//! writer committed in between; taking the write lock up front lets the busy timeout queue
//! writers instead.
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

pub mod backup;
mod ids;
pub mod lock;
mod queue;
mod scenes;
mod trials;

pub use ids::{RegionKey, SceneId};
pub use queue::{
    BatchOutcome, ModelArtifact, ModelRow, PendingGroup, QueueItem, QueueReason, RunOutcome,
    RunRecord, StoredModel, TrainingRunRow,
};
pub use scenes::{NewScene, SceneRow};
pub use trials::{InsertOutcome, StoredTrial};

/// The database file inside the data directory.
pub const DB_FILE: &str = "pushlearn.sqlite3";

/// Name of the scene that exists from the first start.
pub const DEFAULT_SCENE: &str = "default";

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations");

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("data directory {path}: {reason}")]
    DataDir {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("cannot open database {path}: {reason}")]
    Open { path: PathBuf, reason: sqlx::Error },
    #[error("database migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("database error: {0}")]
    Db(#[from] sqlx::Error),
    #[error("scene {0:?} already exists")]
    SceneExists(String),
    #[error("stored data is unreadable: {0}")]
    Corrupt(String),
    #[error(transparent)]
    Lock(#[from] lock::LockError),
    #[error(
        "database {path} is locked by another process (still locked after waiting {waited_ms} ms \
         for it); is another program holding a write transaction on it?"
    )]
    Locked { path: PathBuf, waited_ms: u64 },
}

impl StoreError {
    /// The store cannot take writes now: a full disk or size limit (SQLITE_FULL), a read-only
    /// or vanished file (SQLITE_READONLY, SQLITE_CANTOPEN), an I/O error (SQLITE_IOERR).
    /// Nothing half-written stays behind (the transaction rolled back); the service refuses new
    /// work with 503 until the condition clears.
    pub fn is_unwritable(&self) -> bool {
        let db = match self {
            StoreError::Db(e) => e,
            StoreError::Migrate(sqlx::migrate::MigrateError::Execute(e)) => e,
            _ => return false,
        };
        match db {
            sqlx::Error::Io(_) => true,
            sqlx::Error::Database(d) => d
                .code()
                .and_then(|c| c.parse::<i32>().ok())
                .is_some_and(|c| matches!(c & 0xff, 8 | 10 | 13 | 14)),
            _ => false,
        }
    }
}

/// SQLITE_BUSY and its extended codes (BUSY_RECOVERY, BUSY_SNAPSHOT, BUSY_TIMEOUT): another
/// connection held the lock for longer than the busy timeout.
fn is_busy(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Database(db) => db
            .code()
            .and_then(|c| c.parse::<i32>().ok())
            .is_some_and(|c| c & 0xff == 5),
        _ => false,
    }
}

/// How `Store::open_with` opens the database.
#[derive(Clone, Debug)]
pub struct StoreOptions {
    pub max_connections: u32,
    pub default_object_kind: String,
    /// How long a statement waits for another connection's lock before failing.
    pub busy_timeout: Duration,
    /// Largest database file (`PRAGMA max_page_count`); 0 for no limit.
    pub max_size_bytes: u64,
}

/// Milliseconds since the Unix epoch, the time unit of every table.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// A handle on the database; cheap to clone.
#[derive(Clone, Debug)]
pub struct Store {
    pool: SqlitePool,
    /// The data directory's lock, released by `close` (or when the last handle is dropped).
    lock: Arc<Mutex<Option<lock::DataDirLock>>>,
}

impl Store {
    /// Opens (creating if needed) the database under `data_dir`, applies the migrations and
    /// makes sure the `default` scene exists.
    pub async fn open(
        data_dir: &Path,
        max_connections: u32,
        default_object_kind: &str,
    ) -> Result<Store, StoreError> {
        Store::open_with(
            data_dir,
            &StoreOptions {
                max_connections,
                default_object_kind: default_object_kind.to_owned(),
                busy_timeout: Duration::from_secs(10),
                max_size_bytes: 0,
            },
        )
        .await
    }

    /// `open` with every option; takes the data directory's lock (`lock`) first, so a second
    /// service on the same directory is refused before it touches the database.
    pub async fn open_with(data_dir: &Path, options: &StoreOptions) -> Result<Store, StoreError> {
        std::fs::create_dir_all(data_dir).map_err(|reason| StoreError::DataDir {
            path: data_dir.to_owned(),
            reason,
        })?;
        // create_dir_all succeeds on an existing directory we cannot write to; find out now
        // rather than at the first trial.
        let probe = data_dir.join(".pushlearn-write-test");
        std::fs::write(&probe, b"")
            .and_then(|_| std::fs::remove_file(&probe))
            .map_err(|reason| StoreError::DataDir {
                path: data_dir.to_owned(),
                reason,
            })?;
        let dir_lock = lock::DataDirLock::acquire(data_dir)?;
        let path = data_dir.join(DB_FILE);
        let busy_timeout = options.busy_timeout;
        let locked = |e: sqlx::Error| {
            if is_busy(&e) {
                StoreError::Locked {
                    path: path.clone(),
                    waited_ms: busy_timeout.as_millis() as u64,
                }
            } else {
                StoreError::Db(e)
            }
        };
        let mut connect = SqliteConnectOptions::new()
            .filename(&path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            // FULL: a commit is on disk before the reply, even across a power cut.
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(busy_timeout);
        if options.max_size_bytes > 0 {
            // The default page size; a limit below what the file holds fails writes at once.
            let pages = (options.max_size_bytes / 4096).max(1);
            connect = connect.pragma("max_page_count", pages.to_string());
        }
        let pool = SqlitePoolOptions::new()
            .max_connections(options.max_connections)
            .connect_with(connect)
            .await
            .map_err(|reason| {
                if is_busy(&reason) {
                    locked(reason)
                } else {
                    StoreError::Open {
                        path: path.clone(),
                        reason,
                    }
                }
            })?;
        let store = Store {
            pool,
            lock: Arc::new(Mutex::new(Some(dir_lock))),
        };
        let prepared = async {
            MIGRATOR.run(&store.pool).await.map_err(|e| match e {
                sqlx::migrate::MigrateError::Execute(e) if is_busy(&e) => locked(e),
                other => StoreError::Migrate(other),
            })?;
            store
                .ensure_scene(DEFAULT_SCENE, &options.default_object_kind)
                .await
                .map_err(|e| match e {
                    StoreError::Db(e) => locked(e),
                    other => other,
                })
        };
        if let Err(e) = prepared.await {
            store.close().await;
            return Err(e);
        }
        Ok(store)
    }

    /// An in-memory-free temporary handle for unit tests: a fresh database in `dir`.
    #[cfg(test)]
    pub(crate) async fn open_temp(dir: &Path) -> Store {
        Store::open(dir, 4, "box").await.expect("temporary store")
    }

    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// A handle on the same database with a pool of its own of `max_connections`, opened
    /// from the calling thread and never reaped. Each SQLite connection runs its statements on
    /// a thread it starts when it opens, which inherits the opener's priority: so the
    /// statements of a niced caller run niced. Closing it leaves the data directory locked.
    pub async fn with_own_pool(&self, max_connections: u32) -> Result<Store, StoreError> {
        let pool = SqlitePoolOptions::new()
            .max_connections(max_connections)
            .min_connections(0)
            // A connection reopened later would be opened by whichever thread asked first.
            .idle_timeout(None)
            .max_lifetime(None)
            .connect_lazy_with(SqliteConnectOptions::clone(&self.pool.connect_options()));
        let mut opened = Vec::with_capacity(max_connections as usize);
        for _ in 0..max_connections {
            opened.push(pool.acquire().await?);
        }
        drop(opened);
        Ok(Store {
            pool,
            lock: Arc::new(Mutex::new(None)),
        })
    }

    /// Waits for open connections to finish and closes the pool (at shutdown).
    pub async fn close(&self) {
        self.pool.close().await;
        // Only now may another service open the directory.
        if let Ok(mut held) = self.lock.lock() {
            held.take();
        }
    }

    pub(crate) async fn begin_write(
        &self,
    ) -> Result<sqlx::Transaction<'static, sqlx::Sqlite>, StoreError> {
        Ok(self.pool.begin_with("BEGIN IMMEDIATE").await?)
    }

    /// Row counts of every table, for tests that check a refusal stored nothing.
    pub async fn row_counts(&self) -> Result<RowCounts, StoreError> {
        let count = |table: &'static str| {
            let pool = self.pool.clone();
            async move {
                let n: i64 = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM {table}"))
                    .fetch_one(&pool)
                    .await?;
                Ok::<i64, StoreError>(n)
            }
        };
        Ok(RowCounts {
            scenes: count("scenes").await?,
            trials: count("trials").await?,
            idempotency_keys: count("idempotency_keys").await?,
            training_queue: count("training_queue").await?,
        })
    }
}

/// How many rows the ingestion tables hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct RowCounts {
    pub scenes: i64,
    pub trials: i64,
    pub idempotency_keys: i64,
    pub training_queue: i64,
}

fn parse_json(what: &str, text: &str) -> Result<serde_json::Value, StoreError> {
    serde_json::Value::from_str(text).map_err(|e| StoreError::Corrupt(format!("{what}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn open_creates_default_scene_and_is_reopenable() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open_temp(dir.path()).await;
        let scenes = store.list_scenes().await.unwrap();
        assert_eq!(scenes.len(), 1);
        assert_eq!(scenes[0].name, DEFAULT_SCENE);
        assert_eq!(scenes[0].normalisation, None);
        store.close().await;
        // A second start runs no migration twice and creates no second default scene.
        let store = Store::open_temp(dir.path()).await;
        assert_eq!(store.list_scenes().await.unwrap().len(), 1);
    }

    #[tokio::test]
    async fn unwritable_data_dir_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a-file");
        std::fs::write(&file, b"x").unwrap();
        let e = Store::open(&file.join("sub"), 2, "box").await.unwrap_err();
        assert!(matches!(e, StoreError::DataDir { .. }), "{e}");
        assert!(e.to_string().contains("a-file"), "{e}");
    }
}
