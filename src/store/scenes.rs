//! Scenes: one object and robot set-up each (DESIGN §8), with its per-scene settings and the
//! normalisation statistics the learner fits (a JSON blob, NULL until fitted).
use super::{SceneId, Store, StoreError, now_ms, parse_json};

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SceneRow {
    pub id: SceneId,
    pub name: String,
    pub object_kind: String,
    pub settings: serde_json::Value,
    pub normalisation: Option<serde_json::Value>,
    pub created_ms: i64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct NewScene {
    pub name: String,
    pub object_kind: String,
    pub settings: serde_json::Value,
}

const SCENE_COLUMNS: &str = "id, name, object_kind, settings, normalisation, created_ms";

/// A `scenes` row as SQLite holds it (settings and normalisation as JSON text).
#[derive(sqlx::FromRow)]
struct SceneRecord {
    id: SceneId,
    name: String,
    object_kind: String,
    settings: String,
    normalisation: Option<String>,
    created_ms: i64,
}

fn scene_from_row(row: SceneRecord) -> Result<SceneRow, StoreError> {
    Ok(SceneRow {
        id: row.id,
        name: row.name,
        object_kind: row.object_kind,
        settings: parse_json("scenes.settings", &row.settings)?,
        normalisation: row
            .normalisation
            .map(|n| parse_json("scenes.normalisation", &n))
            .transpose()?,
        created_ms: row.created_ms,
    })
}

impl Store {
    /// Creates the scene unless one of that name exists (used for `default` at start-up).
    pub(super) async fn ensure_scene(
        &self,
        name: &str,
        object_kind: &str,
    ) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT INTO scenes (name, object_kind, settings, created_ms) VALUES (?, ?, '{}', ?)
             ON CONFLICT(name) DO NOTHING",
        )
        .bind(name)
        .bind(object_kind)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    pub async fn create_scene(&self, scene: &NewScene) -> Result<SceneRow, StoreError> {
        let settings = serde_json::to_string(&scene.settings)
            .map_err(|e| StoreError::Corrupt(format!("scene settings: {e}")))?;
        let result = sqlx::query_as::<_, SceneRecord>(&format!(
            "INSERT INTO scenes (name, object_kind, settings, created_ms) VALUES (?, ?, ?, ?)
             ON CONFLICT(name) DO NOTHING RETURNING {SCENE_COLUMNS}"
        ))
        .bind(&scene.name)
        .bind(&scene.object_kind)
        .bind(settings)
        .bind(now_ms())
        .fetch_optional(&self.pool)
        .await?;
        match result {
            Some(row) => scene_from_row(row),
            None => Err(StoreError::SceneExists(scene.name.clone())),
        }
    }

    pub async fn list_scenes(&self) -> Result<Vec<SceneRow>, StoreError> {
        let rows = sqlx::query_as::<_, SceneRecord>(&format!(
            "SELECT {SCENE_COLUMNS} FROM scenes ORDER BY id"
        ))
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(scene_from_row).collect()
    }

    pub async fn scene_by_name(&self, name: &str) -> Result<Option<SceneRow>, StoreError> {
        let row = sqlx::query_as::<_, SceneRecord>(&format!(
            "SELECT {SCENE_COLUMNS} FROM scenes WHERE name = ?"
        ))
        .bind(name)
        .fetch_optional(&self.pool)
        .await?;
        row.map(scene_from_row).transpose()
    }

    pub async fn scene_by_id(&self, id: SceneId) -> Result<Option<SceneRow>, StoreError> {
        let row = sqlx::query_as::<_, SceneRecord>(&format!(
            "SELECT {SCENE_COLUMNS} FROM scenes WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(scene_from_row).transpose()
    }

    /// Stores the learner's fitted normalisation statistics for a scene.
    pub async fn set_normalisation(
        &self,
        scene_id: SceneId,
        normalisation: &serde_json::Value,
    ) -> Result<(), StoreError> {
        let text = serde_json::to_string(normalisation)
            .map_err(|e| StoreError::Corrupt(format!("normalisation: {e}")))?;
        sqlx::query("UPDATE scenes SET normalisation = ? WHERE id = ?")
            .bind(text)
            .bind(scene_id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Number of trials stored for a scene: the count the triggers of migration 0003 keep,
    /// not a scan of its trials (0 for an unknown scene).
    pub async fn trial_count(&self, scene_id: SceneId) -> Result<i64, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT trial_count FROM scenes WHERE id = ?")
                .bind(scene_id)
                .fetch_optional(&self.pool)
                .await?
                .unwrap_or(0),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn scenes_are_unique_by_name_and_keep_their_settings() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open_temp(dir.path()).await;
        let new = NewScene {
            name: "cylinder-lab".into(),
            object_kind: "cylinder".into(),
            settings: serde_json::json!({"phi": 10}),
        };
        let created = store.create_scene(&new).await.unwrap();
        assert_eq!(created.settings["phi"], 10);
        assert!(matches!(
            store.create_scene(&new).await,
            Err(StoreError::SceneExists(_))
        ));
        store
            .set_normalisation(created.id, &serde_json::json!({"mean": [0.0]}))
            .await
            .unwrap();
        let back = store.scene_by_name("cylinder-lab").await.unwrap().unwrap();
        assert_eq!(back.normalisation, Some(serde_json::json!({"mean": [0.0]})));
        assert_eq!(store.scene_by_id(back.id).await.unwrap(), Some(back));
        assert_eq!(store.scene_by_name("nope").await.unwrap(), None);
    }
}
