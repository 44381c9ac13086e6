//! Trials as the robot sent them, with idempotent insertion.
//!
//! `Idempotency-Key` reading: a key is scoped to its scene; a retry with the same key and the
//! same trial returns the first trial's id and region and stores nothing; the same key with a
//! different trial is a conflict (the API answers 422, as the IETF idempotency-key draft
//! prescribes). "The same trial" means the same canonical JSON of the parsed `Trial`, so a
//! retry that differs only in whitespace or in ignored extra fields counts as the same.
use super::{RegionKey, SceneId, Store, StoreError, now_ms};
use crate::trial::Trial;

#[derive(Clone, Debug, PartialEq)]
pub struct StoredTrial {
    pub id: i64,
    pub scene_id: SceneId,
    pub region: RegionKey,
    pub created_ms: i64,
    pub trial: Trial,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InsertOutcome {
    /// Stored now, with its training-queue row.
    Created { id: i64, region: RegionKey },
    /// The key was seen with the same trial: the first result, nothing stored.
    Replayed { id: i64, region: RegionKey },
    /// The key was seen with a different trial: nothing stored.
    KeyConflict { existing_id: i64 },
}

/// A `trials` row as SQLite holds it (the trial as its JSON text).
#[derive(sqlx::FromRow)]
struct TrialRecord {
    id: i64,
    scene_id: SceneId,
    region: RegionKey,
    created_ms: i64,
    body: String,
}

fn trial_from_row(row: TrialRecord) -> Result<StoredTrial, StoreError> {
    let trial = serde_json::from_str(&row.body)
        .map_err(|e| StoreError::Corrupt(format!("trial {}: {e}", row.id)))?;
    Ok(StoredTrial {
        id: row.id,
        scene_id: row.scene_id,
        region: row.region,
        created_ms: row.created_ms,
        trial,
    })
}

impl Store {
    /// Inserts a validated trial, its idempotency key and its training-queue row in one
    /// transaction.
    pub async fn insert_trial(
        &self,
        scene_id: SceneId,
        region: RegionKey,
        trial: &Trial,
        idempotency_key: Option<&str>,
    ) -> Result<InsertOutcome, StoreError> {
        let body = serde_json::to_string(trial)
            .map_err(|e| StoreError::Corrupt(format!("trial does not serialise: {e}")))?;
        let now = now_ms();
        let mut tx = self.begin_write().await?;
        if let Some(key) = idempotency_key {
            let seen: Option<(i64, RegionKey, String)> = sqlx::query_as(
                "SELECT t.id, t.region, t.body FROM idempotency_keys k
                 JOIN trials t ON t.id = k.trial_id
                 WHERE k.scene_id = ? AND k.key = ?",
            )
            .bind(scene_id)
            .bind(key)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some((id, region, stored)) = seen {
                tx.rollback().await?;
                return Ok(if stored == body {
                    InsertOutcome::Replayed { id, region }
                } else {
                    InsertOutcome::KeyConflict { existing_id: id }
                });
            }
        }
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO trials (scene_id, region, steps, body, created_ms)
             VALUES (?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(scene_id)
        .bind(region)
        .bind(trial.len() as i64)
        .bind(&body)
        .bind(now)
        .fetch_one(&mut *tx)
        .await?;
        if let Some(key) = idempotency_key {
            sqlx::query(
                "INSERT INTO idempotency_keys (scene_id, key, trial_id, created_ms)
                 VALUES (?, ?, ?, ?)",
            )
            .bind(scene_id)
            .bind(key)
            .bind(id)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        }
        // The learner is one per scene (a trial can make its region split), so its work is
        // queued for the whole scene, under the root region.
        sqlx::query(
            "INSERT INTO training_queue (scene_id, region, trial_id, reason, enqueued_ms)
             VALUES (?, 0, ?, 'trial', ?)",
        )
        .bind(scene_id)
        .bind(id)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(InsertOutcome::Created { id, region })
    }

    pub async fn get_trial(
        &self,
        scene_id: SceneId,
        id: i64,
    ) -> Result<Option<StoredTrial>, StoreError> {
        let row = sqlx::query_as::<_, TrialRecord>(
            "SELECT id, scene_id, region, created_ms, body FROM trials WHERE scene_id = ? AND id = ?",
        )
        .bind(scene_id)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(trial_from_row).transpose()
    }

    /// Trials of a scene with id > `after`, in id order, at most `limit`.
    pub async fn list_trials(
        &self,
        scene_id: SceneId,
        after: i64,
        limit: i64,
    ) -> Result<Vec<StoredTrial>, StoreError> {
        let rows = sqlx::query_as::<_, TrialRecord>(
            "SELECT id, scene_id, region, created_ms, body FROM trials
             WHERE scene_id = ? AND id > ? ORDER BY id LIMIT ?",
        )
        .bind(scene_id)
        .bind(after)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(trial_from_row).collect()
    }

    /// Every trial of a scene whose training-queue row has an id up to `max_queue_id`, done
    /// or not, in id order: what a rebuild at that point of the queue must learn.
    pub async fn trials_queued_up_to(
        &self,
        scene_id: SceneId,
        max_queue_id: i64,
    ) -> Result<Vec<StoredTrial>, StoreError> {
        let rows = sqlx::query_as::<_, TrialRecord>(
            "SELECT t.id, t.scene_id, t.region, t.created_ms, t.body FROM trials t
             JOIN training_queue q ON q.trial_id = t.id
             WHERE t.scene_id = ? AND q.id <= ? ORDER BY t.id",
        )
        .bind(scene_id)
        .bind(max_queue_id)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(trial_from_row).collect()
    }

    /// Up to `limit` trials of a scene with id > `after` whose training-queue row has an id up
    /// to `max_queue_id`, in id order: a rebuild reads [`Store::trials_queued_up_to`] in
    /// pages with this.
    pub async fn trials_queued_page(
        &self,
        scene_id: SceneId,
        max_queue_id: i64,
        after: i64,
        limit: i64,
    ) -> Result<Vec<StoredTrial>, StoreError> {
        let rows = sqlx::query_as::<_, TrialRecord>(
            "SELECT t.id, t.scene_id, t.region, t.created_ms, t.body FROM trials t
             WHERE t.scene_id = ? AND t.id > ? AND EXISTS (
               SELECT 1 FROM training_queue q WHERE q.trial_id = t.id AND q.id <= ?)
             ORDER BY t.id LIMIT ?",
        )
        .bind(scene_id)
        .bind(after)
        .bind(max_queue_id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(trial_from_row).collect()
    }

    /// The newest `limit` trials of a scene with an id below `before`, in id order.
    pub async fn trials_before(
        &self,
        scene_id: SceneId,
        before: i64,
        limit: i64,
    ) -> Result<Vec<StoredTrial>, StoreError> {
        let rows = sqlx::query_as::<_, TrialRecord>(
            "SELECT id, scene_id, region, created_ms, body FROM trials
             WHERE scene_id = ? AND id < ? ORDER BY id DESC LIMIT ?",
        )
        .bind(scene_id)
        .bind(before)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        let mut out = rows
            .into_iter()
            .map(trial_from_row)
            .collect::<Result<Vec<_>, _>>()?;
        out.reverse();
        Ok(out)
    }

    /// The trials with the given ids (any scene), in id order; missing ids are skipped.
    pub async fn trials_by_ids(&self, ids: &[i64]) -> Result<Vec<StoredTrial>, StoreError> {
        let mut out = Vec::with_capacity(ids.len());
        // SQLite limits bound parameters per statement; 500 is well below every build's limit.
        for chunk in ids.chunks(500) {
            let marks = vec!["?"; chunk.len()].join(",");
            let sql = format!(
                "SELECT id, scene_id, region, created_ms, body FROM trials WHERE id IN ({marks}) ORDER BY id"
            );
            let mut q = sqlx::query_as::<_, TrialRecord>(&sql);
            for id in chunk {
                q = q.bind(id);
            }
            for row in q.fetch_all(&self.pool).await? {
                out.push(trial_from_row(row)?);
            }
        }
        out.sort_by_key(|t| t.id);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::Step;

    fn trial(n: usize, x: f64) -> Trial {
        Trial {
            motor_command: [x, 0.0, 0.05, 0.0, 0.0, 0.0],
            action: None,
            steps: (0..n)
                .map(|t| Step {
                    finger: [t as f64 * 0.01, 0.0, 0.05, 0.0, 0.0, 0.0],
                    object: [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
                })
                .collect(),
            behavior: None,
            symbols: None,
        }
    }

    #[tokio::test]
    async fn a_scene_s_trial_count_follows_its_stored_trials_without_a_scan() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open_temp(dir.path()).await;
        let a = store.scene_by_name("default").await.unwrap().unwrap();
        let b = store
            .create_scene(&crate::store::NewScene {
                name: "other".into(),
                object_kind: "cylinder".into(),
                settings: serde_json::json!({}),
            })
            .await
            .unwrap();
        let mut ids = Vec::new();
        for i in 0..3 {
            let key = format!("k{i}");
            let t = trial(4, 0.1 * i as f64);
            match store
                .insert_trial(a.id, RegionKey::ROOT, &t, Some(&key))
                .await
                .unwrap()
            {
                InsertOutcome::Created { id, .. } => ids.push(id),
                other => panic!("{other:?}"),
            }
            // The same key again stores nothing, and counts nothing.
            let again = store
                .insert_trial(a.id, RegionKey::ROOT, &t, Some(&key))
                .await;
            assert!(matches!(again.unwrap(), InsertOutcome::Replayed { .. }));
        }
        store
            .insert_trial(b.id, RegionKey::ROOT, &trial(3, 0.2), None)
            .await
            .unwrap();
        let counted = |scene| {
            let store = &store;
            async move {
                let scan: i64 =
                    sqlx::query_scalar("SELECT COUNT(*) FROM trials WHERE scene_id = ?")
                        .bind(scene)
                        .fetch_one(store.pool())
                        .await
                        .unwrap();
                (store.trial_count(scene).await.unwrap(), scan)
            }
        };
        assert_eq!(counted(a.id).await, (3, 3));
        assert_eq!(counted(b.id).await, (1, 1));
        // A trial removed (no route does; a repair by hand might) leaves its scene's count.
        sqlx::query("DELETE FROM idempotency_keys WHERE trial_id = ?")
            .bind(ids[0])
            .execute(store.pool())
            .await
            .unwrap();
        sqlx::query("DELETE FROM training_queue WHERE trial_id = ?")
            .bind(ids[0])
            .execute(store.pool())
            .await
            .unwrap();
        sqlx::query("DELETE FROM trials WHERE id = ?")
            .bind(ids[0])
            .execute(store.pool())
            .await
            .unwrap();
        assert_eq!(counted(a.id).await, (2, 2));
        assert_eq!(counted(b.id).await, (1, 1));
        assert_eq!(store.trial_count(SceneId(999)).await.unwrap(), 0);
    }

    #[tokio::test]
    async fn insert_is_idempotent_per_key_and_queues_work() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open_temp(dir.path()).await;
        let scene = store.scene_by_name("default").await.unwrap().unwrap();
        let a = store
            .insert_trial(scene.id, RegionKey::ROOT, &trial(4, 0.1), Some("k1"))
            .await
            .unwrap();
        let InsertOutcome::Created { id, region } = a else {
            panic!("{a:?}")
        };
        assert_eq!(
            store
                .insert_trial(scene.id, RegionKey::ROOT, &trial(4, 0.1), Some("k1"))
                .await
                .unwrap(),
            InsertOutcome::Replayed { id, region }
        );
        assert_eq!(
            store
                .insert_trial(scene.id, RegionKey::ROOT, &trial(4, 0.2), Some("k1"))
                .await
                .unwrap(),
            InsertOutcome::KeyConflict { existing_id: id }
        );
        let counts = store.row_counts().await.unwrap();
        assert_eq!(
            (
                counts.trials,
                counts.idempotency_keys,
                counts.training_queue
            ),
            (1, 1, 1)
        );
        // Without a key every post is a new trial.
        store
            .insert_trial(scene.id, RegionKey::ROOT, &trial(4, 0.1), None)
            .await
            .unwrap();
        assert_eq!(store.trial_count(scene.id).await.unwrap(), 2);
        let back = store.get_trial(scene.id, id).await.unwrap().unwrap();
        assert_eq!(back.trial, trial(4, 0.1));
        let page = store.list_trials(scene.id, id, 10).await.unwrap();
        assert_eq!(page.len(), 1);
        assert!(page[0].id > id);
        let both = store.trials_by_ids(&[page[0].id, id, 999]).await.unwrap();
        assert_eq!(
            both.iter().map(|t| t.id).collect::<Vec<_>>(),
            vec![id, page[0].id]
        );
    }
}
