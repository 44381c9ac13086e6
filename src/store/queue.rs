//! The training queue, training runs and model rows.
//!
//! A queue row is pending while `done_ms` is NULL; nothing else marks a claim, so rows that a
//! crashed process was working on are simply pending again at the next start (the job must be
//! safe to run twice on the same trials — training on a trial set is, since the model is only
//! written together with the closing of the rows). A batch is "every pending row of one
//! (scene, region) with id ≤ `max_id`", so rows that arrive while a job runs stay pending for
//! the next batch.
use super::{RegionKey, SceneId, Store, StoreError};

/// Why a queue row exists.
#[derive(Clone, Copy, Debug, PartialEq, Eq, sqlx::Type)]
#[sqlx(rename_all = "lowercase")]
pub enum QueueReason {
    /// A trial arrived: learn it.
    Trial,
    /// Re-extract every machine from the trials learnt so far.
    Retrain,
    /// Relearn the scene from all its stored trials.
    Rebuild,
}

impl QueueReason {
    pub fn as_str(self) -> &'static str {
        match self {
            QueueReason::Trial => "trial",
            QueueReason::Retrain => "retrain",
            QueueReason::Rebuild => "rebuild",
        }
    }
}

/// How a training run ended (`training_runs.outcome`, and a closed queue row's).
#[derive(Clone, Copy, Debug, PartialEq, Eq, sqlx::Type, serde::Serialize, serde::Deserialize)]
#[sqlx(rename_all = "lowercase")]
#[serde(rename_all = "lowercase")]
pub enum RunOutcome {
    Ok,
    Failed,
}

/// Pending work of one (scene, region), summarised for the worker's debounce decision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, sqlx::FromRow)]
pub struct PendingGroup {
    pub scene_id: SceneId,
    pub region: RegionKey,
    pub count: i64,
    pub oldest_ms: i64,
    pub newest_ms: i64,
    /// Earliest time a retry may start (0 when no attempt failed).
    pub not_before_ms: i64,
    pub max_id: i64,
    /// Most failed attempts among the rows.
    pub attempts: i64,
}

#[derive(Clone, Debug, PartialEq, Eq, sqlx::FromRow)]
pub struct QueueItem {
    pub id: i64,
    pub trial_id: Option<i64>,
    pub attempts: i64,
    pub reason: QueueReason,
}

/// Rows kept per (scene, region): the newest only. A run's rows and the deletion of the rows
/// they replace are one transaction, so a crash at any point leaves the previous rows serving;
/// older versions would only double the store.
pub const MODELS_KEPT: i64 = 1;

/// A serialised model row (a scene's head or one region) to persist atomically with the
/// closing of its batch.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelArtifact {
    pub region: RegionKey,
    pub version: i64,
    /// What the bytes are, e.g. `pushlearn-region-v1+json`; lets a loader refuse old formats.
    pub format: String,
    pub blob: Vec<u8>,
}

/// A stored model row with its bytes.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct StoredModel {
    pub region: RegionKey,
    pub version: i64,
    pub format: String,
    pub blob: Vec<u8>,
}

/// A model row without its blob.
#[derive(Clone, Debug, PartialEq, serde::Serialize, sqlx::FromRow)]
pub struct ModelRow {
    pub scene_id: SceneId,
    pub region: RegionKey,
    pub version: i64,
    pub format: String,
    pub created_ms: i64,
}

/// What a training run was, for the `training_runs` table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunRecord {
    pub scene_id: SceneId,
    pub region: RegionKey,
    /// Largest queue id of the batch: the run closes the pending rows up to it.
    pub max_id: i64,
    pub items: i64,
    pub started_ms: i64,
    pub finished_ms: i64,
}

#[derive(Clone, Debug, PartialEq)]
pub enum BatchOutcome {
    Done {
        /// The rows the run changed.
        models: Vec<ModelArtifact>,
        /// The rows replace every model row of the scene (a rebuild from scratch).
        replace_all: bool,
        /// The model version the run produced, if any (for `training_runs`).
        version: Option<i64>,
        message: Option<String>,
    },
    Failed {
        message: String,
        /// Rows that reach this many attempts are closed as failed.
        max_attempts: i64,
        retry_at_ms: i64,
    },
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, sqlx::FromRow)]
pub struct TrainingRunRow {
    pub id: i64,
    pub scene_id: SceneId,
    pub region: RegionKey,
    pub items: i64,
    pub started_ms: i64,
    pub finished_ms: i64,
    pub outcome: RunOutcome,
    pub message: Option<String>,
    pub model_version: Option<i64>,
}

impl Store {
    /// Pending work grouped by (scene, region), oldest group first.
    pub async fn pending_groups(&self) -> Result<Vec<PendingGroup>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT scene_id, region, COUNT(*) AS count, MIN(enqueued_ms) AS oldest_ms,
                    MAX(enqueued_ms) AS newest_ms, MAX(not_before_ms) AS not_before_ms,
                    MAX(id) AS max_id, MAX(attempts) AS attempts
             FROM training_queue WHERE done_ms IS NULL
             GROUP BY scene_id, region ORDER BY MIN(id)",
        )
        .fetch_all(&self.pool)
        .await?)
    }

    /// The pending rows of a batch.
    pub async fn pending_items(
        &self,
        scene_id: SceneId,
        region: RegionKey,
        max_id: i64,
    ) -> Result<Vec<QueueItem>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, trial_id, attempts, reason FROM training_queue
             WHERE scene_id = ? AND region = ? AND done_ms IS NULL AND id <= ? ORDER BY id",
        )
        .bind(scene_id)
        .bind(region)
        .bind(max_id)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Queues work not tied to a trial (`retrain`, `rebuild`); returns the row id.
    pub async fn enqueue(
        &self,
        scene_id: SceneId,
        region: RegionKey,
        reason: QueueReason,
    ) -> Result<i64, StoreError> {
        let mut tx = self.begin_write().await?;
        let id = sqlx::query_scalar(
            "INSERT INTO training_queue (scene_id, region, reason, enqueued_ms)
             VALUES (?, ?, ?, ?) RETURNING id",
        )
        .bind(scene_id)
        .bind(region)
        .bind(reason)
        .bind(super::now_ms())
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(id)
    }

    /// Number of pending queue rows.
    pub async fn queue_depth(&self) -> Result<i64, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT COUNT(*) FROM training_queue WHERE done_ms IS NULL")
                .fetch_one(&self.pool)
                .await?,
        )
    }

    /// Pending queue rows of one scene.
    pub async fn scene_queue_depth(&self, scene_id: SceneId) -> Result<i64, StoreError> {
        Ok(sqlx::query_scalar(
            "SELECT COUNT(*) FROM training_queue WHERE done_ms IS NULL AND scene_id = ?",
        )
        .bind(scene_id)
        .fetch_one(&self.pool)
        .await?)
    }

    /// Records a run and, in the same transaction, its model row (if any) and the new state
    /// of its queue rows. Returns the run id.
    pub async fn finish_batch(
        &self,
        run: &RunRecord,
        outcome: &BatchOutcome,
    ) -> Result<i64, StoreError> {
        let mut tx = self.begin_write().await?;
        let (label, message, version) = match outcome {
            BatchOutcome::Done {
                message, version, ..
            } => (RunOutcome::Ok, message.clone(), *version),
            BatchOutcome::Failed { message, .. } => {
                (RunOutcome::Failed, Some(message.clone()), None)
            }
        };
        let run_id: i64 = sqlx::query_scalar(
            "INSERT INTO training_runs
               (scene_id, region, items, started_ms, finished_ms, outcome, message, model_version)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(run.scene_id)
        .bind(run.region)
        .bind(run.items)
        .bind(run.started_ms)
        .bind(run.finished_ms)
        .bind(label)
        .bind(message)
        .bind(version)
        .fetch_one(&mut *tx)
        .await?;
        const BATCH: &str = "scene_id = ? AND region = ? AND done_ms IS NULL AND id <= ?";
        match outcome {
            BatchOutcome::Done {
                models,
                replace_all,
                ..
            } => {
                if *replace_all {
                    sqlx::query("DELETE FROM models WHERE scene_id = ?")
                        .bind(run.scene_id)
                        .execute(&mut *tx)
                        .await?;
                }
                for m in models {
                    sqlx::query(
                        "INSERT INTO models (scene_id, region, version, format, blob, created_ms)
                         VALUES (?, ?, ?, ?, ?, ?)",
                    )
                    .bind(run.scene_id)
                    .bind(m.region)
                    .bind(m.version)
                    .bind(&m.format)
                    .bind(&m.blob)
                    .bind(run.finished_ms)
                    .execute(&mut *tx)
                    .await?;
                    // Keep the newest MODELS_KEPT rows of the region.
                    sqlx::query(
                        "DELETE FROM models WHERE scene_id = ? AND region = ? AND version <
                           (SELECT MIN(version) FROM (SELECT version FROM models
                              WHERE scene_id = ? AND region = ? ORDER BY version DESC LIMIT ?))",
                    )
                    .bind(run.scene_id)
                    .bind(m.region)
                    .bind(run.scene_id)
                    .bind(m.region)
                    .bind(MODELS_KEPT)
                    .execute(&mut *tx)
                    .await?;
                }
                sqlx::query(&format!(
                    "UPDATE training_queue SET done_ms = ?, outcome = ?, run_id = ? WHERE {BATCH}"
                ))
                .bind(run.finished_ms)
                .bind(RunOutcome::Ok)
                .bind(run_id)
                .bind(run.scene_id)
                .bind(run.region)
                .bind(run.max_id)
                .execute(&mut *tx)
                .await?;
            }
            BatchOutcome::Failed {
                max_attempts,
                retry_at_ms,
                ..
            } => {
                sqlx::query(&format!(
                    "UPDATE training_queue SET attempts = attempts + 1, not_before_ms = ?, run_id = ?
                     WHERE {BATCH}"
                ))
                .bind(retry_at_ms)
                .bind(run_id)
                .bind(run.scene_id)
                .bind(run.region)
                .bind(run.max_id)
                .execute(&mut *tx)
                .await?;
                sqlx::query(&format!(
                    "UPDATE training_queue SET done_ms = ?, outcome = ?
                     WHERE {BATCH} AND attempts >= ?"
                ))
                .bind(run.finished_ms)
                .bind(RunOutcome::Failed)
                .bind(run.scene_id)
                .bind(run.region)
                .bind(run.max_id)
                .bind(max_attempts)
                .execute(&mut *tx)
                .await?;
            }
        }
        tx.commit().await?;
        Ok(run_id)
    }

    /// The newest model version of a region, if it has one.
    pub async fn latest_model_version(
        &self,
        scene_id: SceneId,
        region: RegionKey,
    ) -> Result<Option<i64>, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT MAX(version) FROM models WHERE scene_id = ? AND region = ?")
                .bind(scene_id)
                .bind(region)
                .fetch_one(&self.pool)
                .await?,
        )
    }

    /// The newest model version of a scene (any region).
    pub async fn latest_scene_version(&self, scene_id: SceneId) -> Result<Option<i64>, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT MAX(version) FROM models WHERE scene_id = ?")
                .bind(scene_id)
                .fetch_one(&self.pool)
                .await?,
        )
    }

    /// A scene's model as stored: per region (the head row included), the newest row whose
    /// version is at most the newest version of the scene's head row (every row if the scene
    /// has no head row, e.g. rows of an earlier format), by region.
    pub async fn scene_model_rows(
        &self,
        scene_id: SceneId,
    ) -> Result<Vec<StoredModel>, StoreError> {
        // SQLite's LIMIT -1 is no limit.
        self.scene_model_rows_page(scene_id, RegionKey(i64::MIN), -1)
            .await
    }

    /// A page of [`Store::scene_model_rows`]: the rows of regions above `after` (region keys;
    /// the head is −1), at most `limit`, in region order. Start-up reads a scene's rows this
    /// way so that they are never all in memory at once.
    pub async fn scene_model_rows_page(
        &self,
        scene_id: SceneId,
        after: RegionKey,
        limit: i64,
    ) -> Result<Vec<StoredModel>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT m.region, m.version, m.format, m.blob FROM models m
             WHERE m.scene_id = ?1 AND m.region > ?2 AND m.version = (
               SELECT MAX(version) FROM models
               WHERE scene_id = m.scene_id AND region = m.region AND version <= COALESCE(
                 (SELECT MAX(version) FROM models WHERE scene_id = ?1 AND region = -1),
                 version))
             ORDER BY m.region LIMIT ?3",
        )
        .bind(scene_id)
        .bind(after)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// One stored model row: the region's row of that version, if it is still stored.
    pub async fn model_row(
        &self,
        scene_id: SceneId,
        region: RegionKey,
        version: i64,
    ) -> Result<Option<StoredModel>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT region, version, format, blob FROM models
             WHERE scene_id = ?1 AND region = ?2 AND version = ?3",
        )
        .bind(scene_id)
        .bind(region)
        .bind(version)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Whether a `rebuild` row of the scene is pending.
    pub async fn rebuild_pending(&self, scene_id: SceneId) -> Result<bool, StoreError> {
        let n: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM training_queue
             WHERE scene_id = ? AND reason = ? AND done_ms IS NULL",
        )
        .bind(scene_id)
        .bind(QueueReason::Rebuild)
        .fetch_one(&self.pool)
        .await?;
        Ok(n > 0)
    }

    /// Total bytes of a scene's stored model rows.
    pub async fn model_bytes(&self, scene_id: SceneId) -> Result<i64, StoreError> {
        Ok(sqlx::query_scalar(
            "SELECT COALESCE(SUM(LENGTH(blob)), 0) FROM models WHERE scene_id = ?",
        )
        .bind(scene_id)
        .fetch_one(&self.pool)
        .await?)
    }

    /// The newest model row of every region of a scene (without blobs), by region.
    pub async fn latest_models(&self, scene_id: SceneId) -> Result<Vec<ModelRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT m.scene_id, m.region, m.version, m.format, m.created_ms FROM models m
             WHERE m.scene_id = ? AND m.version =
               (SELECT MAX(version) FROM models WHERE scene_id = m.scene_id AND region = m.region)
             ORDER BY m.region",
        )
        .bind(scene_id)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The bytes of one model row.
    pub async fn model_blob(
        &self,
        scene_id: SceneId,
        region: RegionKey,
        version: i64,
    ) -> Result<Option<(String, Vec<u8>)>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT format, blob FROM models WHERE scene_id = ? AND region = ? AND version = ?",
        )
        .bind(scene_id)
        .bind(region)
        .bind(version)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// The most recent training runs of a scene, newest first.
    pub async fn training_runs(
        &self,
        scene_id: SceneId,
        limit: i64,
    ) -> Result<Vec<TrainingRunRow>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT id, scene_id, region, items, started_ms, finished_ms, outcome, message,
                    model_version
             FROM training_runs WHERE scene_id = ? ORDER BY id DESC LIMIT ?",
        )
        .bind(scene_id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::InsertOutcome;
    use crate::trial::{Step, Trial};

    fn trial(x: f64) -> Trial {
        Trial {
            motor_command: [x, 0.0, 0.05, 0.0, 0.0, 0.0],
            action: None,
            steps: vec![
                Step {
                    finger: [0.0; 6],
                    object: [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
                };
                3
            ],
            behavior: None,
            symbols: None,
        }
    }

    #[tokio::test]
    async fn batches_close_with_their_model_and_failures_back_off() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open_temp(dir.path()).await;
        let scene = store.scene_by_name("default").await.unwrap().unwrap().id;
        for k in 0..3 {
            let r = store
                .insert_trial(scene, RegionKey::ROOT, &trial(k as f64), None)
                .await
                .unwrap();
            assert!(matches!(r, InsertOutcome::Created { .. }));
        }
        let groups = store.pending_groups().await.unwrap();
        assert_eq!(groups.len(), 1);
        assert_eq!(groups[0].count, 3);
        let g = groups[0];
        // A row that arrives after the batch was taken stays pending.
        store
            .insert_trial(scene, RegionKey::ROOT, &trial(9.0), None)
            .await
            .unwrap();
        let items = store
            .pending_items(scene, RegionKey::ROOT, g.max_id)
            .await
            .unwrap();
        assert_eq!(items.len(), 3);
        let run = RunRecord {
            scene_id: scene,
            region: RegionKey::ROOT,
            max_id: g.max_id,
            items: 3,
            started_ms: 1,
            finished_ms: 2,
        };
        let failed = BatchOutcome::Failed {
            message: "boom".into(),
            max_attempts: 2,
            retry_at_ms: 1000,
        };
        store.finish_batch(&run, &failed).await.unwrap();
        assert_eq!(store.queue_depth().await.unwrap(), 4);
        let g2 = store.pending_groups().await.unwrap()[0];
        assert_eq!((g2.attempts, g2.not_before_ms), (1, 1000));
        // Second failure reaches max_attempts: the three rows close as failed.
        store.finish_batch(&run, &failed).await.unwrap();
        assert_eq!(store.queue_depth().await.unwrap(), 1);

        let g3 = store.pending_groups().await.unwrap()[0];
        let done = BatchOutcome::Done {
            models: vec![ModelArtifact {
                region: RegionKey::ROOT,
                version: 1,
                format: "test-bytes".into(),
                blob: vec![1, 2, 3],
            }],
            replace_all: false,
            version: Some(1),
            message: None,
        };
        let run = RunRecord {
            max_id: g3.max_id,
            items: 1,
            ..run
        };
        store.finish_batch(&run, &done).await.unwrap();
        assert_eq!(store.queue_depth().await.unwrap(), 0);
        assert_eq!(
            store
                .latest_model_version(scene, RegionKey::ROOT)
                .await
                .unwrap(),
            Some(1)
        );
        assert_eq!(
            store
                .latest_model_version(scene, RegionKey(1))
                .await
                .unwrap(),
            None
        );
        let models = store.latest_models(scene).await.unwrap();
        assert_eq!(models.len(), 1);
        assert_eq!(
            store.model_blob(scene, RegionKey::ROOT, 1).await.unwrap(),
            Some(("test-bytes".to_string(), vec![1, 2, 3]))
        );
        let runs = store.training_runs(scene, 10).await.unwrap();
        assert_eq!(
            runs.iter().map(|r| r.outcome).collect::<Vec<_>>(),
            vec![RunOutcome::Ok, RunOutcome::Failed, RunOutcome::Failed]
        );
    }
}
